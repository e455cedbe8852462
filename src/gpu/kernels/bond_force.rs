//! Twin of `shaders/bond_force.wgsl`.

use super::*;

/// Twin of `bond_force.wgsl`.
pub fn bond_force<T: GpuReal>(b: &Batch<T>, s: &mut State<T>) {
    let p = &b.params;
    for bond in 0..p.nb as usize {
        let r = b.idx[p.o_bown as usize + bond] as usize;
        if s.ctl[r].eval == 0 {
            continue;
        }
        let i = b.idx[p.o_bi as usize + bond];
        let j = b.idx[p.o_bj as usize + bond];
        let o = p.o_e0 as usize + 2 * bond;
        let e0 = [b.stat[o], b.stat[o + 1]];
        let len0 = b.stat[p.o_len0 as usize + bond];
        let k = b.stat[p.o_k as usize + bond];
        let rest = rest_of(b, s, bond, r);
        let du = sub(ld2(&s.u, j), ld2(&s.u, i));
        let d = add(e0, du);
        let len = dot2(d, d).sqrt();
        let ext = (real::<T>(2.0) * dot2(e0, du) + dot2(du, du)) / (len + len0);
        let st = ext + (len0 - rest);
        let mut fb = [T::zero(); 2];
        if len > T::zero() {
            let m = -k * st / len;
            fb = [m * d[0], m * d[1]];
        }
        let w = p.o_fb as usize + 2 * bond;
        s.work[w] = fb[0];
        s.work[w + 1] = fb[1];
    }
}
