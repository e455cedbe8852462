//! Twin of `shaders/band_factor.wgsl`.

use super::*;
use crate::gpu::band::BandPlan;
use crate::solve::band::factor_values;

/// Twin of `band_factor.wgsl` (all its dispatches): `fac` (from [`band_shift`]) = L with
/// L L^T = `fac` for every realization; returns whether each factorisation succeeded.
pub fn band_factor<T: GpuReal>(plan: &BandPlan, fac: &mut [T]) -> Vec<bool> {
    plan.info
        .iter()
        .map(|info| {
            let (n, bw) = (info.n as usize, info.bw as usize);
            let (o, len) = (info.band_off as usize, n * (bw + 1));
            let mut f: Vec<f64> = fac[o..o + len].iter().map(|v| v.to_f64()).collect();
            let ok = factor_values(n, bw, &mut f);
            for (d, s) in fac[o..o + len].iter_mut().zip(f) {
                *d = T::from_f64(s);
            }
            ok
        })
        .collect()
}
