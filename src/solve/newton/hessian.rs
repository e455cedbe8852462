//! The exact Hessian of the energy of [`crate::model::energy`]: the 2x2 second derivatives of
//! one bond ([`bond_hessian`]) and of one hinge ([`triplet_hessian`]), their 4x4 and 6x6 blocks
//! over a term's nodes at a displacement field, and the full Hessian-vector product over all nodes
//! ([`hess_vec`]). The derivation is in the docs of [`super`]; [`super::Pattern`] assembles the
//! same blocks into the sparse free-DOF matrix.

use crate::model::energy::{bond_stretch, Terms};
use crate::real::Real;

pub(crate) type M2 = [[f64; 2]; 2];

#[cfg(target_arch = "x86_64")]
pub(crate) mod avx2;

fn f2<T: Real>(v: [T; 2]) -> [f64; 2] {
    [v[0].to_f64(), v[1].to_f64()]
}

/// d2E/dd2 of one bond (2x2) at relative displacement `du`.
pub fn bond_hessian(e0: [f64; 2], len0: f64, rest: f64, k: f64, du: [f64; 2]) -> M2 {
    let (s, d, len) = bond_stretch(e0, len0, rest, du);
    if !(len > 0.0) {
        // Coincident ends: no direction; an isotropic stiffness keeps the block harmless.
        return [[k, 0.0], [0.0, k]];
    }
    let n = [d[0] / len, d[1] / len];
    let t = s / len;
    let mut h = [[0.0; 2]; 2];
    for p in 0..2 {
        for q in 0..2 {
            let nn = n[p] * n[q];
            let id = if p == q { 1.0 } else { 0.0 };
            h[p][q] = k * (nn + t * (id - nn));
        }
    }
    h
}

/// Second derivatives of one hinge's energy with respect to a and b: (H_aa, H_ab, H_bb), with
/// H_ab[p][q] = d2E/(da_p db_q). Zero when an arm has zero length (the energy term is then off).
pub fn triplet_hessian(
    e0a: [f64; 2],
    e0b: [f64; 2],
    c: f64,
    da: [f64; 2],
    db: [f64; 2],
) -> [M2; 3] {
    let a = [e0a[0] + da[0], e0a[1] + da[1]];
    let b = [e0b[0] + db[0], e0b[1] + db[1]];
    let aa = a[0] * a[0] + a[1] * a[1];
    let bb = b[0] * b[0] + b[1] * b[1];
    let z = [[0.0; 2]; 2];
    if !(aa > 0.0 && bb > 0.0) {
        return [z; 3];
    }
    let (la, lb) = (aa.sqrt(), bb.sqrt());
    let ah = [a[0] / la, a[1] / la];
    let bh = [b[0] / lb, b[1] / lb];
    let g = ah[0] * bh[0] + ah[1] * bh[1];
    let (mut haa, mut hab, mut hbb) = (z, z, z);
    for p in 0..2 {
        for q in 0..2 {
            let id = if p == q { 1.0 } else { 0.0 };
            let mixed = ah[p] * bh[q] + bh[p] * ah[q];
            haa[p][q] = c * (3.0 * g * ah[p] * ah[q] - mixed - g * id) / aa;
            hbb[p][q] = c * (3.0 * g * bh[p] * bh[q] - mixed - g * id) / bb;
            hab[p][q] = c * (id - ah[p] * ah[q] - bh[p] * bh[q] + g * ah[p] * bh[q]) / (la * lb);
        }
    }
    [haa, hab, hbb]
}

fn neg(m: M2) -> M2 {
    [[-m[0][0], -m[0][1]], [-m[1][0], -m[1][1]]]
}

fn tr(m: M2) -> M2 {
    [[m[0][0], m[1][0]], [m[0][1], m[1][1]]]
}

fn addm(a: M2, b: M2) -> M2 {
    [
        [a[0][0] + b[0][0], a[0][1] + b[0][1]],
        [a[1][0] + b[1][0], a[1][1] + b[1][1]],
    ]
}

/// The 4x4 block of bond `b` over nodes (i, j), as 2x2 blocks [[ii, ij], [ji, jj]].
pub(crate) fn bond_block<T: Real>(t: &Terms<T>, rest: &[T], u: &[T], b: usize) -> [[M2; 2]; 2] {
    let (i, j) = (t.bi[b] as usize, t.bj[b] as usize);
    let du = [
        u[2 * j].to_f64() - u[2 * i].to_f64(),
        u[2 * j + 1].to_f64() - u[2 * i + 1].to_f64(),
    ];
    let h = bond_hessian(
        f2(t.e0[b]),
        t.len0[b].to_f64(),
        rest[b].to_f64(),
        t.k[b].to_f64(),
        du,
    );
    [[h, neg(h)], [neg(h), h]]
}

/// The 6x6 block of hinge `m` over nodes (j, i, k), as 2x2 blocks.
pub(crate) fn triplet_block<T: Real>(t: &Terms<T>, u: &[T], m: usize) -> [[M2; 3]; 3] {
    let (j, i, k) = (t.tj[m] as usize, t.ti[m] as usize, t.tk[m] as usize);
    let rel = |p: usize| {
        [
            u[2 * p].to_f64() - u[2 * i].to_f64(),
            u[2 * p + 1].to_f64() - u[2 * i + 1].to_f64(),
        ]
    };
    hinge_blocks(triplet_hessian(
        f2(t.e0a[m]),
        f2(t.e0b[m]),
        t.c[m].to_f64(),
        rel(j),
        rel(k),
    ))
}

/// The 3x3 node blocks over (j, i, k) of a hinge whose second derivatives with respect to its
/// arms are `[haa, hab, hbb]` ([`triplet_hessian`]).
pub(crate) fn hinge_blocks([haa, hab, hbb]: [M2; 3]) -> [[M2; 3]; 3] {
    let hba = tr(hab);
    let ji = neg(addm(haa, hab));
    let ki = neg(addm(hba, hbb));
    let ii = addm(addm(haa, hab), addm(hba, hbb));
    [[haa, ji, hab], [tr(ji), ii, tr(ki)], [hba, ki, hbb]]
}

/// Full Hessian-vector product H v over all nodes (clamped ones included), flat vectors.
pub fn hess_vec<T: Real>(t: &Terms<T>, rest: &[T], u: &[T], v: &[f64], out: &mut [f64]) {
    out.iter_mut().for_each(|x| *x = 0.0);
    let mut apply = |nodes: &[usize], blk: &dyn Fn(usize, usize) -> M2| {
        for (p, &np) in nodes.iter().enumerate() {
            for (q, &nq) in nodes.iter().enumerate() {
                let h = blk(p, q);
                for r in 0..2 {
                    out[2 * np + r] += h[r][0] * v[2 * nq] + h[r][1] * v[2 * nq + 1];
                }
            }
        }
    };
    for b in 0..t.n_bonds() {
        let blk = bond_block(t, rest, u, b);
        apply(&[t.bi[b] as usize, t.bj[b] as usize], &|p, q| blk[p][q]);
    }
    for m in 0..t.n_triplets() {
        let blk = triplet_block(t, u, m);
        apply(
            &[t.tj[m] as usize, t.ti[m] as usize, t.tk[m] as usize],
            &|p, q| blk[p][q],
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::energy::forces;
    use crate::solve::newton::tests::{random, small};

    /// H v from the exact Hessian against the central difference -(F(u + h v) - F(u - h v))/2h.
    fn check_hess_vec(t: &Terms<f64>, rest: &[f64], u: &[f64], seed: u64) -> f64 {
        let v = random(u.len(), 1.0, seed);
        let mut hv = vec![0.0; u.len()];
        hess_vec(t, rest, u, &v, &mut hv);
        let h = 1e-6;
        let up: Vec<f64> = u.iter().zip(&v).map(|(a, b)| a + h * b).collect();
        let um: Vec<f64> = u.iter().zip(&v).map(|(a, b)| a - h * b).collect();
        let (mut fp, mut fm) = (vec![0.0; u.len()], vec![0.0; u.len()]);
        forces(t, rest, &up, &mut fp);
        forces(t, rest, &um, &mut fm);
        let fd: Vec<f64> = fp
            .iter()
            .zip(&fm)
            .map(|(p, m)| -(p - m) / (2.0 * h))
            .collect();
        let scale = hv.iter().map(|x| x.abs()).fold(0.0, f64::max);
        assert!(scale > 0.0);
        hv.iter()
            .zip(&fd)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max)
            / scale
    }

    #[test]
    fn hessian_matches_finite_differences_of_forces() {
        let net = small(1e-2);
        let base = Terms::<f64>::new(&net);
        let rest = base.rest_at(7, 10);
        // Stretching only, bending only, and both; displacements up to 0.3 so that bonds are
        // compressed and hinges strongly bent (the indefinite parts are exercised).
        let mut bonds_only = base.clone();
        bonds_only.c.iter_mut().for_each(|c| *c = 0.0);
        let mut hinges_only = base.clone();
        hinges_only.k.iter_mut().for_each(|k| *k = 0.0);
        for (name, t) in [
            ("bonds", &bonds_only),
            ("hinges", &hinges_only),
            ("all", &base),
        ] {
            for seed in 0..3 {
                let u = random(2 * t.n_nodes, 0.3, 10 + seed);
                let err = check_hess_vec(t, &rest, &u, 20 + seed);
                assert!(err < 1e-7, "{name} seed {seed}: relative error {err:e}");
            }
        }
    }

    #[test]
    fn local_hessians_are_symmetric_and_match_gradients() {
        // Hinge: d2E/dadb from differences of the analytic forces on j and k.
        let e0a = [-1.0, 0.0];
        let e0b = [1.0, 0.0];
        let c = 0.7;
        for (da, db) in [
            ([0.0, 0.0], [0.0, 0.0]),
            ([0.1, 0.2], [-0.05, 0.3]),
            ([0.4, -0.9], [-0.6, 0.2]),
        ] {
            let [haa, hab, hbb] = triplet_hessian(e0a, e0b, c, da, db);
            for p in 0..2 {
                assert!((haa[p][1 - p] - haa[1 - p][p]).abs() < 1e-14);
                assert!((hbb[p][1 - p] - hbb[1 - p][p]).abs() < 1e-14);
            }
            let h = 1e-6;
            for q in 0..2 {
                let (mut bp, mut bm) = (db, db);
                bp[q] += h;
                bm[q] -= h;
                let (_, fjp, fkp) = crate::model::energy::triplet_term(e0a, e0b, c, da, bp);
                let (_, fjm, fkm) = crate::model::energy::triplet_term(e0a, e0b, c, da, bm);
                for p in 0..2 {
                    // F_j = -dE/da, F_k = -dE/db.
                    let fd_ab = -(fjp[p] - fjm[p]) / (2.0 * h);
                    let fd_bb = -(fkp[p] - fkm[p]) / (2.0 * h);
                    assert!((fd_ab - hab[p][q]).abs() < 1e-7, "ab {p}{q}");
                    assert!((fd_bb - hbb[p][q]).abs() < 1e-7, "bb {p}{q}");
                }
            }
        }
    }
}
