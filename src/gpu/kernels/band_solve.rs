//! Twin of `shaders/band_solve.wgsl`.

use super::*;
use crate::gpu::band::{BandCtl, BandPlan};
use crate::solve::band::solve_values;

/// Twin of `band_solve.wgsl`: `x` = (L L^T)^-1 `x` for every realization whose op has
/// `BAND_OP_SOLVE` and whose factorisation succeeded, with its factor in `fac`. The kernel's
/// blocks (one thread solves each block's triangle, the others update the rows beyond it) keep
/// every value's operations and their order, so the column-by-column `solve_values` is the twin
/// at every block width.
pub fn band_solve<T: GpuReal>(plan: &BandPlan, ctl: &[BandCtl], fac: &[T], x: &mut [T]) {
    for (info, c) in plan.info.iter().zip(ctl) {
        if c.op & BAND_OP_SOLVE == 0 || c.stat == 0 {
            continue;
        }
        let (n, bw) = (info.n as usize, info.bw as usize);
        let o = info.band_off as usize;
        let l: Vec<f64> = fac[o..o + n * (bw + 1)]
            .iter()
            .map(|v| v.to_f64())
            .collect();
        let v = info.vec_off as usize;
        let mut y: Vec<f64> = x[v..v + n].iter().map(|v| v.to_f64()).collect();
        solve_values(n, bw, &l, &mut y);
        for (d, s) in x[v..v + n].iter_mut().zip(y) {
            *d = T::from_f64(s);
        }
    }
}
