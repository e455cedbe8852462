//! [`super::forces`] and [`super::energy`] in f64 with four bonds or four hinges at a time in
//! 256-bit registers, where the CPU has AVX2. Per lane they compute [`super::bond_term`]'s and
//! [`super::triplet_term`]'s products, sums, quotients and square roots in the same order, with
//! no fused multiply-add (each is correctly rounded either way), and the energies and forces are
//! added to the totals and scattered to the nodes term by term in the portable loop's order:
//! the results are the portable build's bit for bit
//! (`the_avx2_forces_are_the_portable_ones_bit_for_bit`). Branches become masks: a degenerate
//! term (zero length) gives +0.0, as the portable code does. The divisions and square roots
//! were most of a force evaluation's time (three or four per term, one after another in a
//! scalar loop).

use super::{scatter_bond, scatter_triplet, Energy, Terms};
use crate::simd::{
    add, bonds4, cross, div, dot, du_chunk, hinges4, mul, store, sub, Bonds4, Hinges4, CHUNK,
};
use std::arch::x86_64::{
    _mm256_and_pd, _mm256_blendv_pd, _mm256_cmp_pd, _mm256_set1_pd, _mm256_setzero_pd,
    _mm256_sqrt_pd, _CMP_GT_OQ, _CMP_LE_OQ,
};

/// Energies and (where `FORCES`) forces on end j of the bonds `b..b + CHUNK`
/// ([`super::bond_term`]) into `out`.
#[target_feature(enable = "avx2")]
fn bond_chunk<const FORCES: bool>(
    t: &Terms<f64>,
    rest: &[f64],
    u: &[f64],
    b: usize,
    out: &mut [[f64; CHUNK]; 3],
) {
    let dus = du_chunk(u, &t.bi[b..], &t.bj[b..]);
    let (zero, half) = (_mm256_setzero_pd(), _mm256_set1_pd(0.5));
    for o in (0..CHUNK).step_by(4) {
        let Bonds4 { d, len, s, k } = bonds4(t, rest, &dus, b, o);
        // bond_term
        store(&mut out[0][o..], mul(mul(mul(half, k), s), s));
        if FORCES {
            let m = div(mul(sub(zero, k), s), len);
            let on = _mm256_cmp_pd::<_CMP_GT_OQ>(len, zero);
            store(&mut out[1][o..], _mm256_and_pd(mul(m, d[0]), on));
            store(&mut out[2][o..], _mm256_and_pd(mul(m, d[1]), on));
        }
    }
}

/// Energies and (where `FORCES`) forces on the outer nodes j and k of the hinges
/// `m..m + CHUNK` ([`super::triplet_term`]) into `out`.
#[target_feature(enable = "avx2")]
fn triplet_chunk<const FORCES: bool>(
    t: &Terms<f64>,
    u: &[f64],
    m: usize,
    out: &mut [[f64; CHUNK]; 5],
) {
    let das = du_chunk(u, &t.ti[m..], &t.tj[m..]);
    let dbs = du_chunk(u, &t.ti[m..], &t.tk[m..]);
    let (zero, one) = (_mm256_setzero_pd(), _mm256_set1_pd(1.0));
    for o in (0..CHUNK).step_by(4) {
        let Hinges4 {
            da,
            db,
            e0a,
            e0b,
            a,
            b,
            aa,
            bb,
            c,
            on,
        } = hinges4(t, (&das, &dbs), m, o);
        let cr = add(
            add(add(cross(e0a, e0b), cross(e0a, db)), cross(da, e0b)),
            cross(da, db),
        );
        let inv = div(one, _mm256_sqrt_pd(mul(aa, bb)));
        let s = mul(cr, inv);
        let g = mul(dot(a, b), inv);
        // 1 + g, or s^2 / (1 - g) where g <= 0 (the lane's other branch is computed and
        // dropped).
        let small = _mm256_cmp_pd::<_CMP_LE_OQ>(g, zero);
        let bend = _mm256_blendv_pd(add(one, g), div(mul(s, s), sub(one, g)), small);
        store(&mut out[0][o..], _mm256_and_pd(mul(c, bend), on));
        if FORCES {
            let mj = div(mul(sub(zero, c), s), aa);
            let mk = div(mul(c, s), bb);
            let f = [
                mul(sub(zero, mj), a[1]),
                mul(mj, a[0]),
                mul(sub(zero, mk), b[1]),
                mul(mk, b[0]),
            ];
            for (row, v) in out[1..].iter_mut().zip(f) {
                store(&mut row[o..], _mm256_and_pd(v, on));
            }
        }
    }
}

/// [`super::forces`] for f64 without the precision study's or rule `sign-error`'s variants.
#[target_feature(enable = "avx2")]
pub(super) fn forces(t: &Terms<f64>, rest: &[f64], u: &[f64], f: &mut [f64]) -> Energy<f64> {
    f.iter_mut().for_each(|v| *v = 0.0);
    let mut en = Energy::default();
    let nb = t.n_bonds();
    let mut b = 0;
    let mut out = [[0.0; CHUNK]; 3];
    while b + CHUNK <= nb {
        bond_chunk::<true>(t, rest, u, b, &mut out);
        let [e, fx, fy] = &out;
        for l in 0..CHUNK {
            en.stretch += e[l];
            scatter_bond(f, t.bi[b + l], t.bj[b + l], [fx[l], fy[l]]);
        }
        b += CHUNK;
    }
    for b in b..nb {
        let (e, fj) = super::bond_term(t.e0[b], t.len0[b], rest[b], t.k[b], bond_du(t, u, b));
        en.stretch += e;
        scatter_bond(f, t.bi[b], t.bj[b], fj);
    }
    let nt = t.n_triplets();
    let mut m = 0;
    let mut out = [[0.0; CHUNK]; 5];
    while m + CHUNK <= nt {
        triplet_chunk::<true>(t, u, m, &mut out);
        let [e, fjx, fjy, fkx, fky] = &out;
        for l in 0..CHUNK {
            en.bend += e[l];
            let (fj, fk) = ([fjx[l], fjy[l]], [fkx[l], fky[l]]);
            scatter_triplet(f, t.ti[m + l], t.tj[m + l], t.tk[m + l], fj, fk);
        }
        m += CHUNK;
    }
    for m in m..nt {
        let (e, fj, fk) = triplet(t, u, m);
        en.bend += e;
        scatter_triplet(f, t.ti[m], t.tj[m], t.tk[m], fj, fk);
    }
    en
}

/// [`super::energy`] for f64 without the precision study's variant.
#[target_feature(enable = "avx2")]
pub(super) fn energy(t: &Terms<f64>, rest: &[f64], u: &[f64]) -> Energy<f64> {
    let mut en = Energy::default();
    let nb = t.n_bonds();
    let mut b = 0;
    let mut out = [[0.0; CHUNK]; 3];
    while b + CHUNK <= nb {
        bond_chunk::<false>(t, rest, u, b, &mut out);
        out[0].iter().for_each(|&e| en.stretch += e);
        b += CHUNK;
    }
    for b in b..nb {
        en.stretch += super::bond_term(t.e0[b], t.len0[b], rest[b], t.k[b], bond_du(t, u, b)).0;
    }
    let nt = t.n_triplets();
    let mut m = 0;
    let mut out = [[0.0; CHUNK]; 5];
    while m + CHUNK <= nt {
        triplet_chunk::<false>(t, u, m, &mut out);
        out[0].iter().for_each(|&e| en.bend += e);
        m += CHUNK;
    }
    for m in m..nt {
        en.bend += triplet(t, u, m).0;
    }
    en
}

/// Bond `b`'s relative displacement u_j - u_i.
#[inline(always)]
fn bond_du(t: &Terms<f64>, u: &[f64], b: usize) -> [f64; 2] {
    super::du_of(u, t.bi[b], t.bj[b])
}

/// Hinge `m` by the portable [`super::triplet_term`] (the last, fewer than a chunk).
#[inline(always)]
fn triplet(t: &Terms<f64>, u: &[f64], m: usize) -> (f64, [f64; 2], [f64; 2]) {
    let (j, i, k) = (t.tj[m], t.ti[m], t.tk[m]);
    let (da, db) = (super::du_of(u, i, j), super::du_of(u, i, k));
    super::triplet_term(t.e0a[m], t.e0b[m], t.c[m], da, db)
}

#[cfg(test)]
mod tests {
    use super::super::{energy_portable, forces_portable, Terms};
    use crate::model::network::Network;
    use crate::model::scene::{Model, Scene};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Both builds' energies and forces, bit for bit, on small varied networks at random
    /// displacements of three sizes (a degenerate zero-length bond included) and rest lengths
    /// along the ramp.
    #[test]
    fn the_avx2_forces_are_the_portable_ones_bit_for_bit() {
        if !std::is_x86_feature_detected!("avx2") {
            // Nothing to compare: the portable build is the only one that runs here.
            return;
        }
        let mut compared = 0;
        for (seed, (p, kappa, model)) in [
            (0.55, 1e-6, Model::M1),
            (0.8, 1e-3, Model::M2),
            (1.0, 0.0, Model::M3),
        ]
        .into_iter()
        .enumerate()
        {
            let scene = Scene {
                r2: 8.0,
                r1: 4.0,
                nd: 3,
                p,
                kappa,
                model,
                seed: seed as u64,
                ..Scene::default()
            };
            let net = Network::build(&scene).expect("the network builds");
            let terms = Terms::<f64>::new(&net);
            let mut rng = ChaCha8Rng::seed_from_u64(seed as u64 + 17);
            for (amp, frac) in [(1e-9, 0.1), (1e-3, 0.5), (0.3, 1.0)] {
                let rest = terms.rest_at_fraction(frac);
                let mut u: Vec<f64> = (0..2 * terms.n_nodes)
                    .map(|_| amp * (2.0 * rng.random::<f64>() - 1.0))
                    .collect();
                // A zero-length bond: its end j on its end i.
                let (i, j) = (terms.bi[0] as usize, terms.bj[0] as usize);
                u[2 * j] = u[2 * i] - terms.e0[0][0];
                u[2 * j + 1] = u[2 * i + 1] - terms.e0[0][1];
                let (mut fa, mut fb) = (vec![0.0; u.len()], vec![0.0; u.len()]);
                // SAFETY: AVX2 checked above.
                let ea = unsafe { super::forces(&terms, &rest, &u, &mut fa) };
                let eb = forces_portable(&terms, &rest, &u, &mut fb);
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&fa), bits(&fb), "forces, seed {seed}, amplitude {amp}");
                assert_eq!(ea.stretch.to_bits(), eb.stretch.to_bits());
                assert_eq!(ea.bend.to_bits(), eb.bend.to_bits());
                // SAFETY: AVX2 checked above.
                let ga = unsafe { super::energy(&terms, &rest, &u) };
                let gb = energy_portable(&terms, &rest, &u);
                assert_eq!(ga.stretch.to_bits(), gb.stretch.to_bits());
                assert_eq!(ga.bend.to_bits(), gb.bend.to_bits());
                assert_eq!(ga.stretch.to_bits(), ea.stretch.to_bits());
                assert!(ea.bend > 0.0 || kappa == 0.0, "the hinges were exercised");
                compared += 1;
            }
        }
        assert_eq!(compared, 9);
    }
}
