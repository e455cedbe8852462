//! The four-at-a-time build of [`super::branch_nonlinearity`]'s pass over the bonds: each lane
//! does the scalar pass's operations on its bond (`simd::bonds4` is `bond_stretch` lane by
//! lane), and the largest misses and changes are kept as `f64::max` keeps them (a NaN lane is
//! passed over), so the result is the scalar pass's bit for bit.

use crate::model::energy::Terms;
use crate::simd::{add, bonds4, div, du_chunk, load, mul, sub, CHUNK};
use std::arch::x86_64::{
    _mm256_and_pd, _mm256_andnot_pd, _mm256_cmp_pd, _mm256_max_pd, _mm256_set1_pd,
    _mm256_setzero_pd, _mm256_storeu_pd, _CMP_GT_OQ,
};

/// The largest |t1 - lin| and |t1 - t0| over the bonds of the whole chunks from bond 0, and the
/// first bond after them (the caller's scalar pass does the rest).
#[target_feature(enable = "avx2")]
pub(super) fn miss_change(
    t: &Terms<f64>,
    rest_from: &[f64],
    rest_to: &[f64],
    u0: &[f64],
    tangent: &[f64],
    u1: &[f64],
) -> (f64, f64, usize) {
    let whole = t.n_bonds() - t.n_bonds() % CHUNK;
    let zero = _mm256_setzero_pd();
    let sign = _mm256_set1_pd(-0.0);
    let (mut miss, mut change) = (zero, zero);
    for b in (0..whole).step_by(CHUNK) {
        let (bi, bj) = (&t.bi[b..], &t.bj[b..]);
        let (d0, d1) = (du_chunk(u0, bi, bj), du_chunk(u1, bi, bj));
        // The predicted move of the bond, (tangent - u0)_j - (tangent - u0)_i.
        let mut w = [[0.0; CHUNK]; 2];
        for (l, (&i, &j)) in bi[..CHUNK].iter().zip(&bj[..CHUNK]).enumerate() {
            let (i, j) = (2 * i as usize, 2 * j as usize);
            w[0][l] = (tangent[j] - u0[j]) - (tangent[i] - u0[i]);
            w[1][l] = (tangent[j + 1] - u0[j + 1]) - (tangent[i + 1] - u0[i + 1]);
        }
        for o in (0..CHUNK).step_by(4) {
            let g0 = bonds4(t, rest_from, &d0, b, o);
            let g1 = bonds4(t, rest_to, &d1, b, o);
            let (t0, t1) = (mul(g0.k, g0.s), mul(g0.k, g1.s));
            let along = add(
                mul(g0.d[0], load(&w[0][o..])),
                mul(g0.d[1], load(&w[1][o..])),
            );
            // 0 where the bond has no length (the scalar pass's `len > 0` test).
            let dn = _mm256_and_pd(
                div(along, g0.len),
                _mm256_cmp_pd::<_CMP_GT_OQ>(g0.len, zero),
            );
            let dr = sub(load(&rest_to[b + o..]), load(&rest_from[b + o..]));
            let lin = add(t0, mul(g0.k, sub(dn, dr)));
            // max(x, acc) returns acc where x is NaN, as f64::max(acc, x) does.
            miss = _mm256_max_pd(_mm256_andnot_pd(sign, sub(t1, lin)), miss);
            change = _mm256_max_pd(_mm256_andnot_pd(sign, sub(t1, t0)), change);
        }
    }
    let lanes = |v| {
        let mut a = [0.0f64; 4];
        // SAFETY: four f64; an unaligned store.
        unsafe { _mm256_storeu_pd(a.as_mut_ptr(), v) };
        a.into_iter().fold(0.0f64, f64::max)
    };
    (lanes(miss), lanes(change), whole)
}

#[cfg(test)]
mod tests {
    use crate::model::energy::Terms;
    use crate::model::network::Network;
    use crate::model::scene::Scene;
    use crate::solve::control::branch_nonlinearity;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The four-at-a-time pass gives the scalar pass's nonlinearity bit for bit: on random
    /// states of a few networks, with a step that moves the rest lengths, and with a NaN in one
    /// bond's displacements (passed over by both, as `f64::max` passes it).
    #[test]
    fn the_vector_pass_gives_the_scalar_nonlinearity_bit_for_bit() {
        for (k, amp) in [(0u64, 1e-3), (1, 0.05), (2, 0.3)] {
            let net = Network::build(&Scene::small_test(8.0, k)).expect("a network");
            let t = Terms::<f64>::new(&net);
            // `naive` terms have no four-at-a-time build: the scalar pass alone.
            let scalar = Terms {
                naive: true,
                ..t.clone()
            };
            assert!(
                t.n_bonds() > 2 * crate::simd::CHUNK,
                "whole chunks and a tail"
            );
            let mut rng = ChaCha8Rng::seed_from_u64(k);
            let mut v = |n: usize| -> Vec<f64> {
                (0..n).map(|_| amp * (rng.random::<f64>() - 0.5)).collect()
            };
            let n = 2 * t.n_nodes;
            let (u0, tangent, mut u1) = (v(n), v(n), v(n));
            let (from, to) = (t.rest_at_fraction(0.2), t.rest_at_fraction(0.3));
            for nan in [false, true] {
                if nan {
                    u1[2 * t.bj[3] as usize] = f64::NAN;
                }
                let a = branch_nonlinearity(&t, 0.1, &from, &to, &u0, &tangent, &u1);
                let b = branch_nonlinearity(&scalar, 0.1, &from, &to, &u0, &tangent, &u1);
                assert_eq!(
                    a.to_bits(),
                    b.to_bits(),
                    "network {k}, NaN {nan}: {a} against {b}"
                );
                assert!(a > 0.0, "network {k}: a nonlinearity to compare ({a})");
            }
        }
    }
}
