//! Twin of `shaders/triplet_force.wgsl`.

use super::*;

/// Twin of `triplet_force.wgsl`.
pub fn triplet_force<T: GpuReal>(b: &Batch<T>, s: &mut State<T>) {
    let p = &b.params;
    for m in 0..p.nt as usize {
        let r = b.idx[p.o_town as usize + m] as usize;
        if s.ctl[r].eval == 0 {
            continue;
        }
        let j = b.idx[p.o_tj as usize + m];
        let i = b.idx[p.o_ti as usize + m];
        let k = b.idx[p.o_tk as usize + m];
        let oa = p.o_e0a as usize + 2 * m;
        let ob = p.o_e0b as usize + 2 * m;
        let e0a = [b.stat[oa], b.stat[oa + 1]];
        let e0b = [b.stat[ob], b.stat[ob + 1]];
        let cc = b.stat[p.o_c as usize + m];
        let ui = ld2(&s.u, i);
        let da = sub(ld2(&s.u, j), ui);
        let db = sub(ld2(&s.u, k), ui);
        let a = add(e0a, da);
        let bv = add(e0b, db);
        let cr = cross2(e0a, e0b) + cross2(e0a, db) + cross2(da, e0b) + cross2(da, db);
        let aa = dot2(a, a);
        let bb = dot2(bv, bv);
        let mut fj = [T::zero(); 2];
        let mut fk = [T::zero(); 2];
        if aa > T::zero() && bb > T::zero() {
            let inv = T::one() / (aa * bb).sqrt();
            let sn = cr * inv;
            let mj = -cc * sn / aa;
            let mk = cc * sn / bb;
            fj = [-mj * a[1], mj * a[0]];
            fk = [-mk * bv[1], mk * bv[0]];
        }
        let o = p.o_ft as usize + 4 * m;
        s.work[o] = fj[0];
        s.work[o + 1] = fj[1];
        s.work[o + 2] = fk[0];
        s.work[o + 3] = fk[1];
    }
}
