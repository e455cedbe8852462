//! Twin of `shaders/band_assemble.wgsl`.

use super::*;
use crate::gpu::band::{BandCtl, BandPlan, BandScal};
use crate::solve::band::add_block;
use crate::solve::newton::{bond_hessian, hinge_blocks, triplet_hessian};

fn f64x2<T: Real>(v: [T; 2]) -> [f64; 2] {
    [v[0].to_f64(), v[1].to_f64()]
}

fn neg(h: [[f64; 2]; 2]) -> [[f64; 2]; 2] {
    [[-h[0][0], -h[0][1]], [-h[1][0], -h[1][1]]]
}

/// The rest length of bond `bond` at ramp fraction `f` (`band_rest` in WGSL).
fn band_rest<T: GpuReal>(b: &Batch<T>, bond: usize, f: T) -> T {
    let p = &b.params;
    let rf = b.stat[p.o_rest as usize + bond];
    if f >= T::one() {
        return rf;
    }
    let l = b.stat[p.o_len0 as usize + bond];
    l + (rf - l) * f
}

/// Twin of `band_assemble.wgsl`: the Hessians at `s.u` of the realizations whose op has
/// `BAND_OP_ASSEMBLE`, at their ramp fraction, into `hess` (laid out by `plan`), each free node
/// adding its incident terms' blocks to its own two columns in CSR order.
pub fn band_assemble<T: GpuReal>(
    b: &Batch<T>,
    s: &State<T>,
    plan: &BandPlan,
    scal: &[BandScal<T>],
    ctl: &[BandCtl],
    hess: &mut [f64],
) {
    let p = &b.params;
    let at = |o: u32, i: u32| o as usize + i as usize;
    let stat2 = |o: usize| [b.stat[o], b.stat[o + 1]];
    for nd in 0..p.nn {
        let col = plan.dofs[nd as usize];
        if col == u32::MAX {
            continue;
        }
        let r = b.idx[at(p.o_nown, nd)] as usize;
        if ctl[r].op & BAND_OP_ASSEMBLE == 0 {
            continue;
        }
        let info = plan.info[r];
        let (bw, o) = (info.bw as usize, info.band_off as usize);
        let a = &mut hess[o..o + info.n as usize * (bw + 1)];
        let col = col as usize;
        a[col * (bw + 1)..(col + 2) * (bw + 1)].fill(0.0);
        let mut add = |q: u32, h| {
            let row = plan.dofs[q as usize];
            if row != u32::MAX {
                add_block(a, bw, row as usize, col, h);
            }
        };
        for e in b.idx[at(p.o_csr, nd)]..b.idx[at(p.o_csr, nd + 1)] {
            let ent = b.idx[at(p.o_inc, e)];
            let (id, role) = (ent >> 3, ent & 7);
            if role == ROLE_BOND_J || role == ROLE_BOND_I {
                let (i, j) = (b.idx[at(p.o_bi, id)], b.idx[at(p.o_bj, id)]);
                let du = sub(ld2(&s.u, j), ld2(&s.u, i));
                let h = bond_hessian(
                    f64x2(stat2(at(p.o_e0, 2 * id))),
                    b.stat[at(p.o_len0, id)].to_f64(),
                    band_rest(b, id as usize, scal[r].frac).to_f64(),
                    b.stat[at(p.o_k, id)].to_f64(),
                    f64x2(du),
                );
                let on_i = role == ROLE_BOND_I;
                add(i, if on_i { h } else { neg(h) });
                add(j, if on_i { neg(h) } else { h });
            } else {
                let (j, i, k) = (
                    b.idx[at(p.o_tj, id)],
                    b.idx[at(p.o_ti, id)],
                    b.idx[at(p.o_tk, id)],
                );
                let ui = ld2(&s.u, i);
                let blk = hinge_blocks(triplet_hessian(
                    f64x2(stat2(at(p.o_e0a, 2 * id))),
                    f64x2(stat2(at(p.o_e0b, 2 * id))),
                    b.stat[at(p.o_c, id)].to_f64(),
                    f64x2(sub(ld2(&s.u, j), ui)),
                    f64x2(sub(ld2(&s.u, k), ui)),
                ));
                let pos = match role {
                    ROLE_TRIP_J => 0,
                    ROLE_TRIP_K => 2,
                    _ => 1,
                };
                add(j, blk[0][pos]);
                add(i, blk[1][pos]);
                add(k, blk[2][pos]);
            }
        }
    }
}
