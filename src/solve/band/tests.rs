use super::*;
use crate::model::network::Network;
use crate::model::scene::Scene;
use crate::solve::newton::{hess_vec, solve_in_place, Pattern};
use faer::prelude::Solve;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn net(r2: f64, p: f64, kappa: f64, nd: usize) -> Network {
    Network::build(&Scene {
        r2,
        r1: (r2 / 2.0).floor(),
        p,
        kappa,
        nd,
        ..Scene::default()
    })
    .unwrap()
}

fn random(n: usize, amp: f64, seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n).map(|_| amp * (rng.random::<f64>() - 0.5)).collect()
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().map(|x| x.abs()).fold(0.0, f64::max)
}

fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// A random symmetric positive definite band matrix: random entries in the band, the diagonal
/// raised to `dominance` times its row's off-diagonal sum (below 1 it may be indefinite).
fn random_spd(n: usize, bw: usize, dominance: f64, seed: u64) -> Band {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut b = Band::zeros(n, bw);
    let mut row = vec![0.0; n];
    for j in 0..n {
        for i in j + 1..(j + bw + 1).min(n) {
            let v = rng.random::<f64>() - 0.5;
            let s = b.slot(i, j);
            b.a[s] = v;
            row[i] += v.abs();
            row[j] += v.abs();
        }
    }
    for (j, r) in row.iter().enumerate() {
        let s = b.slot(j, j);
        b.a[s] = dominance * r + 1e-3;
    }
    b
}

#[test]
fn band_cholesky_solves_random_spd_band_matrices_as_faer_does() {
    for (n, bw, seed) in [(1, 1, 0), (7, 3, 1), (50, 1, 2), (120, 17, 3), (400, 60, 4)] {
        let a = random_spd(n, bw, 1.05, seed);
        let rhs = random(n, 2.0, seed + 100);
        let mut f = a.clone();
        assert!(factor(&mut f), "n {n} bw {bw}: SPD matrix refused");
        let mut x = rhs.clone();
        solve(&f, &mut x);
        let mut ax = vec![0.0; n];
        a.mul(&x, &mut ax);
        let res = max_diff(&ax, &rhs) / max_abs(&rhs);
        assert!(res < 1e-12, "n {n} bw {bw}: residual {res:e}");
        // faer's dense Cholesky of the same matrix.
        let dense = faer::Mat::<f64>::from_fn(n, n, |i, j| a.get(i, j));
        let llt = dense.llt(faer::Side::Lower).expect("faer: SPD");
        let mut y = faer::Mat::<f64>::from_fn(n, 1, |i, _| rhs[i]);
        llt.solve_in_place(y.as_mut());
        let yv: Vec<f64> = (0..n).map(|i| y[(i, 0)]).collect();
        let d = max_diff(&x, &yv) / max_abs(&yv);
        assert!(d < 1e-10, "n {n} bw {bw}: band and faer differ by {d:e}");
    }
}

#[test]
fn band_cholesky_refuses_indefinite_and_non_finite_matrices() {
    let mut a = random_spd(30, 4, 1.05, 9);
    let s = a.slot(17, 17);
    a.a[s] = -1.0;
    assert!(!factor(&mut a.clone()));
    a.a[s] = f64::NAN;
    assert!(!factor(&mut a));
    // A zero row (a node without terms) needs the shift.
    let mut z = random_spd(10, 2, 1.05, 3);
    for j in 0..10 {
        for i in j..(j + 3).min(10) {
            if i == 4 || j == 4 {
                let s = z.slot(i, j);
                z.a[s] = 0.0;
            }
        }
    }
    assert!(!factor(&mut z.clone()));
    let mut f = z.clone();
    shift_into(&z, 1e-8 * z.diag_scale(), &mut f);
    assert!(factor(&mut f));
}

#[test]
fn multiply_add_count_matches_the_loops() {
    // n = 4, bw = 2: columns with m = 2, 2, 1, 0 window rows: 2+3, 2+3, 1+1, 0.
    assert_eq!(factor_multiply_adds(4, 2), 12);
    assert_eq!(factor_multiply_adds(1, 5), 0);
}

/// The assembled band is the free block of the Hessian: B v equals (H v) on the free DOFs.
fn check_assembly(n: &Network, ordering: BandOrdering, amp: f64, seed: u64) {
    let t = Terms::<f64>::new(n);
    let rest = t.rest_at(6, 10);
    let l = BandLayout::new(&n.nodes, &t, ordering);
    let u = random(2 * t.n_nodes, amp, seed);
    let mut b = Band::zeros(l.n, l.bw);
    assemble(&l, &t, &rest, &u, &mut b);
    let vf = random(l.n, 1.0, seed + 1);
    let mut v = vec![0.0; 2 * t.n_nodes];
    l.scatter(&vf, &mut v);
    let mut hv = vec![0.0; v.len()];
    hess_vec(&t, &rest, &u, &v, &mut hv);
    let mut want = vec![0.0; l.n];
    l.gather(&hv, &mut want);
    let mut got = vec![0.0; l.n];
    b.mul(&vf, &mut got);
    let err = max_diff(&got, &want) / max_abs(&want);
    assert!(err < 1e-12, "{}: assembly error {err:e}", ordering.name());
}

#[test]
fn band_assembly_is_the_free_block_of_the_hessian() {
    for (i, ordering) in BandOrdering::ALL.into_iter().enumerate() {
        check_assembly(&net(8.0, 0.7, 1e-3, 2), ordering, 0.1, i as u64);
        check_assembly(&net(10.0, 0.55, 0.0, 3), ordering, 0.05, 10 + i as u64);
    }
}

#[test]
fn half_bandwidth_covers_every_coupling_and_rows_beat_rcm_on_the_disk() {
    let n = net(10.0, 1.0, 1e-3, 1);
    let t = Terms::<f64>::new(&n);
    let rows = BandLayout::new(&n.nodes, &t, BandOrdering::Rows);
    let rcm = BandLayout::new(&n.nodes, &t, BandOrdering::Rcm);
    for l in [&rows, &rcm] {
        assert_eq!(l.n, 2 * t.free.iter().filter(|&&f| f).count());
        for m in 0..t.n_triplets() {
            let (j, k) = (t.tj[m] as usize, t.tk[m] as usize);
            if let (Some(a), Some(b)) = (l.dof(j), l.dof(k)) {
                assert!(a.abs_diff(b) < l.bw);
            }
        }
    }
    // Two lattice rows of about 2 R2 nodes each, x and y: about 8 R2 DOFs.
    assert!(rows.bw <= 90, "rows: bw {}", rows.bw);
    assert!(rows.bw <= rcm.bw, "rows {} rcm {}", rows.bw, rcm.bw);
}

#[test]
fn band_solve_matches_faer_on_real_w_hessians() {
    // W (R2 = 25, p = 0.55, kappa 1e-6, N_d = 20) at the reference state and at a perturbed one,
    // both shifted as Newton shifts them.
    let n = net(25.0, 0.55, 1e-6, 20);
    let t = Terms::<f64>::new(&n);
    let pat = Pattern::new(&t);
    let l = BandLayout::new(&n.nodes, &t, BandOrdering::Rows);
    let mut work = Vec::new();
    for (step, amp, lambda) in [(1, 0.0, 1e-6), (5, 1e-3, 1e-4)] {
        let rest = t.rest_at(step, 10);
        let u = random(2 * t.n_nodes, amp, step as u64);
        let mut vals = Vec::new();
        pat.assemble(&t, &rest, &u, &mut vals);
        let mut h = Band::zeros(l.n, l.bw);
        assemble(&l, &t, &rest, &u, &mut h);
        assert!((pat.diag_scale(&vals) - h.diag_scale()).abs() <= 1e-14 * h.diag_scale());
        // Both climb the same shift ladder to the same rung.
        let mut f = h.clone();
        let (lam, _) = factor_shifted(&h, lambda, &mut f);
        let lam = lam.expect("band ladder");
        let (mut lf, lam_faer) = pat.factor_shifted(&vals, lambda, &mut work).expect("faer");
        assert_eq!(
            lam, lam_faer,
            "step {step}: the ladders stop at different shifts"
        );
        let mu = lam * h.diag_scale();
        let full = random(2 * t.n_nodes, 1.0, 50 + step as u64);
        let mut x = vec![0.0; l.n];
        l.gather(&full, &mut x);
        let rhs = x.clone();
        solve(&f, &mut x);
        let mut y = Vec::new();
        pat.gather(&full, &mut y);
        solve_in_place(&mut lf, &mut y);
        let mut yfull = vec![0.0; full.len()];
        pat.scatter(&y, &mut yfull);
        let mut yb = vec![0.0; l.n];
        l.gather(&yfull, &mut yb);
        let mut hs = h.clone();
        shift_into(&h, mu, &mut hs);
        // The relative residual |A x - b| / (|A| |x| + |b|) in the max norm (the backward
        // error a stable Cholesky keeps at round-off whatever the condition number).
        let norm_a = (0..l.n)
            .map(|i| (0..l.n).map(|j| hs.get(i, j).abs()).sum::<f64>())
            .fold(0.0, f64::max);
        let residual = |x: &[f64]| {
            let mut ax = vec![0.0; l.n];
            hs.mul(x, &mut ax);
            max_diff(&ax, &rhs) / (norm_a * max_abs(x) + max_abs(&rhs))
        };
        let (res, res_faer) = (residual(&x), residual(&yb));
        // The shift is 1e-6 of the diagonal at most, so the condition number is up to about 1e7:
        // both solutions have a residual at round-off, and they differ by up to cond * eps.
        let d = max_diff(&x, &yb) / max_abs(&yb);
        eprintln!("step {step}: residual band {res:e}, faer {res_faer:e}; solutions differ {d:e}");
        assert!(d < 1e-8, "step {step}: band and faer differ by {d:e}");
        assert!(res_faer < 1e-10, "step {step}: faer residual {res_faer:e}");
        assert!(res < 1e-10, "step {step}: residual {res:e}");
    }
}
