//! Twin of `shaders/band_factor.wgsl`.

use super::*;
use crate::gpu::band::{BandCtl, BandPlan};
use crate::solve::band::factor_values;

/// Twin of `band_factor.wgsl` (all its dispatches, either path): `fac` (from [`band_shift`]) =
/// L with L L^T = `fac` for every realization whose op has `BAND_OP_FACTOR` and whose flag is
/// set; the flag is cleared when a pivot is not positive. The kernel's panels and tiles change
/// where each entry lives while it is updated (workgroup memory, registers), not the operations
/// on it or their order, so one twin, `solve::band::factor_values`, serves every panel width.
pub fn band_factor<T: GpuReal>(plan: &BandPlan, ctl: &mut [BandCtl], fac: &mut [T]) {
    for (info, c) in plan.info.iter().zip(ctl) {
        if c.op & BAND_OP_FACTOR == 0 || c.stat == 0 {
            continue;
        }
        let (n, bw) = (info.n as usize, info.bw as usize);
        let (o, len) = (info.band_off as usize, n * (bw + 1));
        let mut f: Vec<f64> = fac[o..o + len].iter().map(|v| v.to_f64()).collect();
        if !factor_values(n, bw, &mut f) {
            c.stat = 0;
        }
        for (d, s) in fac[o..o + len].iter_mut().zip(f) {
            *d = T::from_f64(s);
        }
    }
}
