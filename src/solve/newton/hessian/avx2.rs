//! [`super::super::Pattern::assemble`] in f64 with four bonds or four hinges at a time in
//! 256-bit registers, where the CPU has AVX2: per lane [`super::bond_hessian`]'s and
//! [`super::triplet_hessian`]'s operations in their order (no fused multiply-add), then each
//! term's block added to the stored values term by term in the portable loop's order, so the
//! values are the portable build's bit for bit (`pattern.rs`,
//! `the_avx2_assembly_is_the_portable_one_bit_for_bit`). The square roots and the divisions
//! (five per bond, eighteen per hinge) were most of an assembly's time.

use super::super::pattern::{add_bond_block, add_triplet_block};
use super::{hinge_blocks, M2};
use crate::model::energy::Terms;
use crate::simd::{
    add, bonds4, div, dot, du_chunk, hinges4, mul, store, sub, Bonds4, Hinges4, CHUNK, V,
};
use std::arch::x86_64::{
    _mm256_and_pd, _mm256_blendv_pd, _mm256_cmp_pd, _mm256_set1_pd, _mm256_setzero_pd,
    _mm256_sqrt_pd, _CMP_GT_OQ,
};

/// The 2x2 second derivatives (h00, h01, h10, h11) of the bonds `b..b + CHUNK` into `out`.
#[target_feature(enable = "avx2")]
fn bond_chunk(t: &Terms<f64>, rest: &[f64], u: &[f64], b: usize, out: &mut [[f64; CHUNK]; 4]) {
    let dus = du_chunk(u, &t.bi[b..], &t.bj[b..]);
    let (zero, one) = (_mm256_setzero_pd(), _mm256_set1_pd(1.0));
    for o in (0..CHUNK).step_by(4) {
        let Bonds4 { d, len, s, k } = bonds4(t, rest, &dus, b, o);
        // bond_hessian; coincident ends give k I.
        let n = [div(d[0], len), div(d[1], len)];
        let tt = div(s, len);
        let on = _mm256_cmp_pd::<_CMP_GT_OQ>(len, zero);
        for (x, (p, q)) in [(0, 0), (0, 1), (1, 0), (1, 1)].into_iter().enumerate() {
            let nn = mul(n[p], n[q]);
            let id = if p == q { one } else { zero };
            let h = mul(k, add(nn, mul(tt, sub(id, nn))));
            let off = if p == q { k } else { zero };
            store(&mut out[x][o..], _mm256_blendv_pd(off, h, on));
        }
    }
}

/// The second derivatives (H_aa, H_ab, H_bb, each h00, h01, h10, h11) of the hinges
/// `m..m + CHUNK` into `out`.
#[target_feature(enable = "avx2")]
fn triplet_chunk(t: &Terms<f64>, u: &[f64], m: usize, out: &mut [[f64; CHUNK]; 12]) {
    let das = du_chunk(u, &t.ti[m..], &t.tj[m..]);
    let dbs = du_chunk(u, &t.ti[m..], &t.tk[m..]);
    let (zero, one, three) = (
        _mm256_setzero_pd(),
        _mm256_set1_pd(1.0),
        _mm256_set1_pd(3.0),
    );
    for o in (0..CHUNK).step_by(4) {
        let Hinges4 {
            a,
            b,
            aa,
            bb,
            c,
            on,
            ..
        } = hinges4(t, (&das, &dbs), m, o);
        let (la, lb) = (_mm256_sqrt_pd(aa), _mm256_sqrt_pd(bb));
        let ah: [V; 2] = [div(a[0], la), div(a[1], la)];
        let bh: [V; 2] = [div(b[0], lb), div(b[1], lb)];
        let g = dot(ah, bh);
        let (g3, lab) = (mul(three, g), mul(la, lb));
        for (x, (p, q)) in [(0, 0), (0, 1), (1, 0), (1, 1)].into_iter().enumerate() {
            let id = if p == q { one } else { zero };
            let mixed = add(mul(ah[p], bh[q]), mul(bh[p], ah[q]));
            let gid = mul(g, id);
            let haa = div(mul(c, sub(sub(mul(mul(g3, ah[p]), ah[q]), mixed), gid)), aa);
            let hbb = div(mul(c, sub(sub(mul(mul(g3, bh[p]), bh[q]), mixed), gid)), bb);
            let hab = div(
                mul(
                    c,
                    add(
                        sub(sub(id, mul(ah[p], ah[q])), mul(bh[p], bh[q])),
                        mul(mul(g, ah[p]), bh[q]),
                    ),
                ),
                lab,
            );
            store(&mut out[x][o..], _mm256_and_pd(haa, on));
            store(&mut out[4 + x][o..], _mm256_and_pd(hab, on));
            store(&mut out[8 + x][o..], _mm256_and_pd(hbb, on));
        }
    }
}

/// Lane `l` of four rows of a chunk as a 2x2 matrix.
#[inline(always)]
fn m2(rows: &[[f64; CHUNK]], l: usize) -> M2 {
    [[rows[0][l], rows[1][l]], [rows[2][l], rows[3][l]]]
}

/// Adds every term's block of `t` at `u` (rest lengths `rest`) to `vals` (zeroed, the
/// pattern's length) through the bonds' and hinges' stored-value slots, term by term in the
/// portable loop's order; the last terms, fewer than a chunk, by the portable blocks.
#[target_feature(enable = "avx2")]
pub(crate) fn assemble(
    t: &Terms<f64>,
    rest: &[f64],
    u: &[f64],
    (bond_slots, tri_slots): (&[[u32; 16]], &[[u32; 36]]),
    vals: &mut [f64],
) {
    let nb = t.n_bonds();
    let mut b = 0;
    let mut hb = [[0.0; CHUNK]; 4];
    while b + CHUNK <= nb {
        bond_chunk(t, rest, u, b, &mut hb);
        for l in 0..CHUNK {
            let h = m2(&hb, l);
            let n = super::neg(h);
            add_bond_block(vals, &bond_slots[b + l], &[[h, n], [n, h]]);
        }
        b += CHUNK;
    }
    for b in b..nb {
        add_bond_block(vals, &bond_slots[b], &super::bond_block(t, rest, u, b));
    }
    let nt = t.n_triplets();
    let mut m = 0;
    let mut ht = [[0.0; CHUNK]; 12];
    while m + CHUNK <= nt {
        triplet_chunk(t, u, m, &mut ht);
        for l in 0..CHUNK {
            let hs = [m2(&ht[0..4], l), m2(&ht[4..8], l), m2(&ht[8..12], l)];
            add_triplet_block(vals, &tri_slots[m + l], &hinge_blocks(hs));
        }
        m += CHUNK;
    }
    for m in m..nt {
        add_triplet_block(vals, &tri_slots[m], &super::triplet_block(t, u, m));
    }
}
