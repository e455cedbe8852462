//! Twin of `shaders/band_shift.wgsl`.

use super::*;
use crate::gpu::band::{BandCtl, BandPlan, BandScal};

/// Twin of `band_shift.wgsl`: `fac` = `hess` + mu I (the shift, or shift x diag with
/// `BAND_OP_RELATIVE`) for every realization whose op has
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
        let mu = if c.op & BAND_OP_RELATIVE != 0 {
            sc.shift * sc.diag
        } else {
            sc.shift
        };
        for j in 0..n {
            fac[o + j * (bw + 1)] += mu.to_f64();
        }
    }
}
