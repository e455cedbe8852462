//! Twin of `shaders/band_shift.wgsl`.

use super::*;
use crate::gpu::band::BandPlan;

/// Twin of `band_shift.wgsl`: `fac` = `hess` + `shift[r]` I for every realization r.
pub fn band_shift<T: GpuReal>(plan: &BandPlan, hess: &[f64], shift: &[T], fac: &mut [f64]) {
    for (info, &mu) in plan.info.iter().zip(shift) {
        let (n, bw) = (info.n as usize, info.bw as usize);
        let (o, len) = (info.band_off as usize, n * (bw + 1));
        fac[o..o + len].copy_from_slice(&hess[o..o + len]);
        for j in 0..n {
            fac[o + j * (bw + 1)] += mu.to_f64();
        }
    }
}
