//! Twin of `shaders/band_diag.wgsl`.

use super::*;
use crate::gpu::band::{BandCtl, BandPlan, BandScal};

/// Twin of `band_diag.wgsl`: the largest |diagonal entry| of each assembled Hessian (at least
/// the smallest positive normal number, as `Pattern::diag_scale`) into `scal.diag`, for the
/// realizations whose op has `BAND_OP_ASSEMBLE`.
pub fn band_diag<T: GpuReal>(
    plan: &BandPlan,
    hess: &[T],
    ctl: &[BandCtl],
    scal: &mut [BandScal<T>],
) {
    for ((info, c), sc) in plan.info.iter().zip(ctl).zip(scal) {
        if c.op & BAND_OP_ASSEMBLE == 0 {
            continue;
        }
        let w = info.bw as usize + 1;
        let o = info.band_off as usize;
        let m = (0..info.n as usize)
            .map(|j| hess[o + j * w].to_f64().abs())
            .fold(0.0, f64::max);
        sc.diag = T::from_f64(m.max(T::MIN_POSITIVE_F64));
    }
}
