//! Twin of `shaders/reduce_velocity.wgsl`.

use super::*;

/// Twin of `reduce_velocity.wgsl`.
pub fn reduce_velocity<T: GpuReal>(b: &Batch<T>, s: &mut State<T>) {
    for r in 0..b.n_real() {
        if !(s.ctl[r].mode == MODE_STEP && s.ctl[r].eval != 0) {
            continue;
        }
        let rg = b.ranges[r];
        let wg = b.params.wg as usize;
        let mut part = vec![T::zero(); wg];
        for (lid, pv) in part.iter_mut().enumerate() {
            let mut q = lid;
            let mut acc = T::zero();
            while q < rg.n_nodes as usize {
                let n = rg.node_off as usize + q;
                let (vx, vy) = (s.v[2 * n], s.v[2 * n + 1]);
                acc += vx * vx;
                acc += vy * vy;
                q += wg;
            }
            *pv = acc;
        }
        let vv = tree(part, |x, y| x + y);
        let sc = &mut s.scal[r];
        let vnorm = vv.sqrt();
        let fnorm = sc.f_dot_f.sqrt();
        let a = sc.alpha;
        sc.vv = vv;
        sc.mix = if fnorm > T::zero() {
            a * vnorm / fnorm
        } else {
            T::zero()
        };
        sc.keep = T::one() - a;
        s.ctl[r].iter += 1;
        s.ctl[r].evals += 1;
    }
}
