//! Twin of `shaders/node_gather.wgsl`.

use super::*;

/// Twin of `node_gather.wgsl`.
pub fn node_gather<T: GpuReal>(b: &Batch<T>, s: &mut State<T>) {
    let p = &b.params;
    let (fb, ft) = (p.o_fb as usize, p.o_ft as usize);
    for n in 0..p.nn as usize {
        if s.ctl[b.idx[p.o_nown as usize + n] as usize].eval == 0 {
            continue;
        }
        let (mut fx, mut fy) = (T::zero(), T::zero());
        let q0 = b.idx[p.o_csr as usize + n] as usize;
        let q1 = b.idx[p.o_csr as usize + n + 1] as usize;
        for q in q0..q1 {
            let ent = b.idx[p.o_inc as usize + q];
            let id = (ent >> 3) as usize;
            let w = &s.work;
            match ent & 7 {
                ROLE_BOND_J => {
                    fx += w[fb + 2 * id];
                    fy += w[fb + 2 * id + 1];
                }
                ROLE_BOND_I => {
                    fx -= w[fb + 2 * id];
                    fy -= w[fb + 2 * id + 1];
                }
                ROLE_TRIP_J => {
                    fx += w[ft + 4 * id];
                    fy += w[ft + 4 * id + 1];
                }
                ROLE_TRIP_K => {
                    fx += w[ft + 4 * id + 2];
                    fy += w[ft + 4 * id + 3];
                }
                _ => {
                    let o = ft + 4 * id;
                    fx -= w[o] + w[o + 2];
                    fy -= w[o + 1] + w[o + 3];
                }
            }
        }
        if b.idx[p.o_free as usize + n] == 0 {
            fx = T::zero();
            fy = T::zero();
        }
        s.f[2 * n] = fx;
        s.f[2 * n + 1] = fy;
    }
}
