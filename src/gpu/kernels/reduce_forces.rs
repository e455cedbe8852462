//! Twin of `shaders/reduce_forces.wgsl`.

use super::*;

/// Twin of `reduce_forces.wgsl` for realization `r`.
pub(crate) fn reduce_forces_one<T: GpuReal>(b: &Batch<T>, s: &mut State<T>, r: usize) {
    let mode = s.ctl[r].mode;
    if mode == MODE_DONE || mode == MODE_INIT {
        return;
    }
    let p = &b.params;
    let rg = b.ranges[r];
    let cg = p.method == METHOD_CG;
    let wg = p.wg as usize;
    let z = vec![T::zero(); wg];
    let (mut a1, mut a2, mut am, mut a3, mut a4) = (z.clone(), z.clone(), z.clone(), z.clone(), z);
    for lid in 0..wg {
        let (mut s1, mut s2, mut m, mut s3, mut s4) =
            (T::zero(), T::zero(), T::zero(), T::zero(), T::zero());
        let mut q = lid;
        while q < rg.n_nodes as usize {
            let n = rg.node_off as usize + q;
            let (fx, fy) = (s.f[2 * n], s.f[2 * n + 1]);
            let (vx, vy) = (s.v[2 * n], s.v[2 * n + 1]);
            s1 += fx * vx;
            s1 += fy * vy;
            s2 += fx * fx;
            s2 += fy * fy;
            m = wmax(m, fx * fx + fy * fy);
            if cg {
                let ox = s.work[p.o_fo as usize + 2 * n];
                let oy = s.work[p.o_fo as usize + 2 * n + 1];
                s3 += fx * (fx - ox);
                s3 += fy * (fy - oy);
                s4 += ox * ox;
                s4 += oy * oy;
            }
            q += wg;
        }
        (a1[lid], a2[lid], am[lid], a3[lid], a4[lid]) = (s1, s2, m, s3, s4);
    }
    let sc = &mut s.scal[r];
    sc.f_dot_v = tree(a1, |x, y| x + y);
    sc.f_dot_f = tree(a2, |x, y| x + y);
    sc.f_max2 = tree(am, wmax);
    sc.pr_num = tree(a3, |x, y| x + y);
    sc.fo_dot_fo = tree(a4, |x, y| x + y);
}

/// Twin of `reduce_forces.wgsl` (all realizations).
pub fn reduce_forces<T: GpuReal>(b: &Batch<T>, s: &mut State<T>) {
    for r in 0..b.n_real() {
        reduce_forces_one(b, s, r);
    }
}
