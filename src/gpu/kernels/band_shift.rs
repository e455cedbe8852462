//! Twin of `shaders/band_shift.wgsl`.

use super::*;
use crate::gpu::band::{BandCtl, BandPlan, BandScal};

/// Twin of `band_shift.wgsl`: `fac` = `hess` + shift I for every realization whose op has
/// `BAND_OP_FACTOR`, and its flag set to 1.
pub fn band_shift<T: GpuReal>(
    plan: &BandPlan,
    hess: &[f64],
    scal: &[BandScal<T>],
    ctl: &mut [BandCtl],
    fac: &mut [f64],
) {
    for ((info, sc), c) in plan.info.iter().zip(scal).zip(ctl) {
        if c.op & BAND_OP_FACTOR == 0 {
            continue;
        }
        c.stat = 1;
        let (n, bw) = (info.n as usize, info.bw as usize);
        let (o, len) = (info.band_off as usize, n * (bw + 1));
        fac[o..o + len].copy_from_slice(&hess[o..o + len]);
        for j in 0..n {
            fac[o + j * (bw + 1)] += sc.shift.to_f64();
        }
    }
}
