//! Tests of the analysis layer: the EMT (src/analysis/emt.rs) against its reference and regression
//! values and its physical limits, the bootstrap and fit routines against known answers, and the
//! SVG/PNG plotting.

use std::sync::OnceLock;
use std::time::Instant;

use fibernet::analysis::emt::{
    p_eff_interval, Emt, EmtError, GTable, StiffnessCurve, P_BENDING_THRESHOLD, P_CENTRAL_FORCE,
};
use fibernet::analysis::stats::{
    bootstrap_mean_ci, bootstrap_ratio_ci, constraints_per_dipole, packing_fraction,
    weighted_linear_fit, StatsError, DEFAULT_LEVEL, DEFAULT_RESAMPLES,
};
use fibernet::report::plot::{Figure, Legend, LineStyle, Marker, Panel, Scale, Series};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use resvg::usvg;

fn emt() -> &'static Emt {
    static E: OnceLock<Emt> = OnceLock::new();
    E.get_or_init(Emt::default)
}

fn rel(a: f64, b: f64) -> f64 {
    ((a - b) / b).abs()
}

// ---------------------------------------------------------------- EMT

#[test]
fn emt_sum_rule_a_plus_b_is_two_thirds() {
    for r in [0.0, 1e-8, 1e-4, 0.01, 0.1, 1.0, 10.0, 100.0, 1e4, 1e8] {
        let av = emt().averages(r);
        assert!(
            (av.a_star + av.b_star - 2.0 / 3.0).abs() < 1e-6,
            "r = {r}: a* + b* = {}",
            av.a_star + av.b_star
        );
    }
}

#[test]
fn emt_a_star_matches_reference_values() {
    // reference values of the EMT: a*(0) = 2/3, a*(0.01) = 0.64287, a*(1) = 0.24032, a*(100) = 0.00985.
    assert!((emt().a_star(0.0) - 2.0 / 3.0).abs() < 1e-12);
    for (r, want) in [(0.01, 0.64287), (1.0, 0.24032), (100.0, 0.00985)] {
        let got = emt().a_star(r);
        assert!((got - want).abs() < 5e-6, "a*({r}) = {got}, want {want}");
    }
}

#[test]
fn emt_a_star_is_converged_in_node_count() {
    let fine = Emt::new(400);
    for r in [0.01, 0.2, 1.0, 100.0] {
        let (a, b) = (emt().averages(r), fine.averages(r));
        assert!(rel(a.a_star, b.a_star) < 1e-6, "a*({r}) not converged");
        assert!(rel(a.b_star, b.b_star) < 1e-6, "b*({r}) not converged");
    }
}

#[test]
fn emt_a_star_decreases_with_r() {
    let mut prev = 2.0 / 3.0 + 1e-12;
    for k in -12..=8 {
        let a = emt().a_star(10f64.powi(k));
        assert!(a < prev, "a* not decreasing at r = 1e{k}");
        prev = a;
    }
}

#[test]
fn emt_regression_table_of_mu_ratio() {
    // regression values of mu_m/mu of this EMT.
    let table = [
        (0.50, 8.98e-7, 8.98e-6),
        (0.55, 3.22e-6, 3.22e-5),
        (0.60, 9.88e-6, 9.88e-5),
        (0.65, 6.01e-5, 5.93e-4),
        (0.80, 0.4000, 0.4001),
        (1.00, 1.0, 1.0),
    ];
    for (p, m6, m5) in table {
        let g6 = emt().mu_ratio(p, 1e-6);
        let g5 = emt().mu_ratio(p, 1e-5);
        println!("p = {p}: mu_m/mu = {g6:.5e} (1e-6, reference {m6:e}), {g5:.5e} (1e-5, {m5:e})");
        assert!(rel(g6, m6) < 0.01, "p = {p}, kappa 1e-6: {g6} vs {m6}");
        assert!(rel(g5, m5) < 0.01, "p = {p}, kappa 1e-5: {g5} vs {m5}");
    }
}

#[test]
fn emt_mu_ratio_is_proportional_to_kappa_in_bending_regime() {
    for p in [0.48, 0.5, 0.55, 0.6] {
        let a = emt().mu_ratio(p, 1e-7);
        let b = emt().mu_ratio(p, 1e-6);
        let c = emt().mu_ratio(p, 1e-5);
        assert!(rel(b / a, 10.0) < 2e-3, "p = {p}: ratio {}", b / a);
        assert!(rel(c / b, 10.0) < 2e-3, "p = {p}: ratio {}", c / b);
    }
}

#[test]
fn emt_mu_ratio_scales_as_sqrt_kappa_at_isostatic_point() {
    let p = P_CENTRAL_FORCE;
    let lo = emt().mu_ratio(p, 1e-10);
    let hi = emt().mu_ratio(p, 1e-8);
    let exponent = (hi / lo).log10() / 2.0;
    println!("d ln mu / d ln kappa at p = 2/3: {exponent:.4}");
    assert!((exponent - 0.5).abs() < 0.02, "exponent {exponent}");
}

#[test]
fn emt_limits_threshold_and_central_force() {
    assert_eq!(emt().mu_ratio(0.3, 1e-6), 0.0);
    assert_eq!(emt().mu_ratio(P_BENDING_THRESHOLD, 1e-6), 0.0);
    assert!(emt().mu_ratio(P_BENDING_THRESHOLD + 1e-3, 1e-6) > 0.0);
    assert_eq!(emt().mu_ratio(1.0, 1e-4), 1.0);
    // kappa = 0: Feng-Thorpe-Garboczi, mu_m/mu = 3p - 2 above 2/3, 0 below.
    assert_eq!(emt().mu_ratio(0.6, 0.0), 0.0);
    assert!((emt().mu_ratio(0.8, 0.0) - 0.4).abs() < 1e-12);
    // Small kappa approaches the central-force line above 2/3.
    assert!((emt().mu_ratio(0.8, 1e-9) - 0.4).abs() < 1e-5);
    // Outside the domain: NaN, not a number that looks like an answer.
    assert!(emt().mu_ratio(1.2, 1e-6).is_nan());
    assert!(emt().mu_ratio(0.6, -1.0).is_nan());
    let s = emt().solve(0.6, 1e-6).unwrap().unwrap();
    assert!((s.mu_ratio - (0.6 - s.a_star) / (1.0 - s.a_star)).abs() < 1e-9);
    assert!((s.r - 1e-6 * s.kappa_ratio / s.mu_ratio).abs() < 1e-9 * s.r);
}

#[test]
fn emt_mu_ratio_increases_with_p() {
    for kappa in [1e-6, 1e-4] {
        let mut prev = 0.0;
        for i in 1..=54 {
            let p = P_BENDING_THRESHOLD + i as f64 * 0.01;
            let m = emt().mu_ratio(p.min(1.0), kappa);
            assert!(m > prev, "kappa {kappa}: not increasing at p = {p}");
            prev = m;
        }
    }
}

#[test]
fn emt_p_eff_round_trips() {
    for kappa in [1e-6, 1e-5, 1e-4] {
        for p in [0.47, 0.5, 0.55, 0.6, 0.65, 0.667, 0.68, 0.75, 0.9, 0.999] {
            let m = emt().mu_ratio(p, kappa);
            let back = emt().p_eff(m, kappa).unwrap();
            assert!((back - p).abs() < 1e-8, "kappa {kappa}, p {p}: got {back}");
        }
    }
    assert_eq!(emt().p_eff(1.0, 1e-6).unwrap(), 1.0);
}

#[test]
fn emt_p_eff_rejects_unreachable_ratios_naming_them() {
    for bad in [0.0, -0.5, 1.5] {
        match emt().p_eff(bad, 1e-6) {
            Err(e @ EmtError::RatioOutOfRange { .. }) => {
                let msg = e.to_string();
                assert!(msg.contains(&format!("{bad:e}")), "message {msg:?}");
            }
            other => panic!("ratio {bad}: {other:?}"),
        }
    }
    assert!(matches!(
        emt().p_eff(f64::NAN, 1e-6),
        Err(EmtError::InvalidArgument { name: "ratio", .. })
    ));
    assert!(emt().p_eff(0.1, -1.0).is_err());
}

#[test]
fn emt_timing_per_evaluation() {
    let e = emt();
    let t = Instant::now();
    let n = 20;
    let mut acc = 0.0;
    for i in 0..n {
        acc += e.mu_ratio(0.5 + 0.01 * i as f64, 1e-6);
    }
    let per_mu = t.elapsed().as_secs_f64() / n as f64;
    let t = Instant::now();
    acc += e.p_eff(3e-3, 1e-6).unwrap();
    let per_peff = t.elapsed().as_secs_f64();
    println!(
        "Emt({} nodes/axis): {:.3} ms per mu_ratio, {:.1} ms per p_eff ({acc:.3})",
        e.nodes_per_axis(),
        per_mu * 1e3,
        per_peff * 1e3
    );
    assert!(per_mu < 0.5, "mu_ratio far too slow: {per_mu} s");
}

#[test]
fn emt_p_eff_interval_is_ordered() {
    let iv = p_eff_interval(emt(), 3e-3, 2e-3, 5e-3, 1e-6).unwrap();
    assert!(iv.lo < iv.p_eff && iv.p_eff < iv.hi, "{iv:?}");
    // the EMT: ratios from 1e-3 to 3e-2 all map to p_eff of 0.66-0.68.
    for r in [1e-3, 3e-2] {
        let p = emt().p_eff(r, 1e-6).unwrap();
        assert!((0.655..0.685).contains(&p), "ratio {r} -> p_eff {p}");
    }
    assert!(p_eff_interval(emt(), 3e-3, 4e-3, 5e-3, 1e-6).is_err());
}

// ---------------------------------------------------------------- GTable

#[test]
fn gtable_parses_interpolates_and_inverts() {
    let csv = "# digitised curve\np,mu_ratio\n0.50, 1e-6\n\n0.60,1e-5\n0.66,1e-3\n0.70,0.1\n0.80,0.4\n1.0,1\n";
    let t = GTable::from_csv(csv).unwrap();
    assert_eq!(t.p_range(), (0.5, 1.0));
    // Interpolates the nodes exactly.
    for (p, m) in [(0.6, 1e-5), (0.66, 1e-3), (0.8, 0.4)] {
        assert!(rel(t.mu_ratio(p, 1e-6), m) < 1e-12);
    }
    // Between nodes the value lies between the neighbours (monotone interpolation).
    let mid = t.mu_ratio(0.63, 1e-6);
    assert!(mid > 1e-5 && mid < 1e-3);
    // Out of the table: NaN, no extrapolation.
    assert!(t.mu_ratio(0.45, 1e-6).is_nan());
    // Inverse round-trips.
    for p in [0.5, 0.55, 0.63, 0.69, 0.95, 1.0] {
        let m = t.mu_ratio(p, 1e-6);
        // Where the interpolant is flat (zero end slope at p = 1) p is fixed less sharply
        // than mu: check both.
        let back = t.p_eff(m, 1e-6).unwrap();
        assert!((back - p).abs() < 1e-6, "p = {p}: mu {m:e} back {back}");
        assert!(rel(t.mu_ratio(back, 1e-6), m) < 1e-12, "p = {p}");
    }
    assert!(matches!(
        t.p_eff(1e-7, 1e-6),
        Err(EmtError::RatioOutOfRange { .. })
    ));
    // CSV round-trip.
    let again = GTable::from_csv(&t.to_csv()).unwrap();
    assert!(rel(again.mu_ratio(0.63, 0.0), mid) < 1e-12);
}

#[test]
fn gtable_errors_name_the_line() {
    let cases = [
        ("p,mu_ratio\n0.5,1e-6\n0.6,abc\n", 3, "not a number"),
        ("p,mu_ratio\n0.5,1e-6\n0.6,1e-7\n", 3, "does not increase"),
        ("0.5,1e-6\n0.5,1e-5\n", 2, "does not increase"),
        ("0.5,1e-6\n0.6,1e-5,7\n", 2, "2 comma-separated"),
        ("0.5,0\n0.6,1e-5\n", 1, "> 0"),
        ("1.5,0.1\n1.6,0.2\n", 1, "[0, 1]"),
    ];
    for (csv, line, needle) in cases {
        match GTable::from_csv(csv) {
            Err(EmtError::Table {
                line: l, message, ..
            }) => {
                assert_eq!(l, line, "{csv:?}");
                assert!(message.contains(needle), "{message:?} lacks {needle:?}");
            }
            other => panic!("{csv:?}: {other:?}"),
        }
    }
    assert!(matches!(
        GTable::from_csv("p,mu_ratio\n0.5,1e-6\n"),
        Err(EmtError::TableShape(_))
    ));
}

#[test]
fn gtable_of_emt_agrees_with_emt_and_checks_kappa() {
    // Fine spacing: the curve turns sharply near p = 2/3 at small kappa.
    let ps: Vec<f64> = (0..=212).map(|i| 0.47 + 0.0025 * i as f64).collect();
    let t = GTable::tabulate(emt(), &ps, 1e-6).unwrap();
    for r in [1e-5, 1e-3, 3e-2, 0.3] {
        let a = t.p_eff(r, 1e-6).unwrap();
        let b = emt().p_eff(r, 1e-6).unwrap();
        assert!((a - b).abs() < 1e-3, "ratio {r}: table {a}, emt {b}");
    }
    assert!(matches!(
        t.p_eff(1e-3, 1e-5),
        Err(EmtError::KappaMismatch { .. })
    ));
    assert!(t.mu_ratio(0.6, 1e-5).is_nan());
    // Both curves behind the trait object.
    let curves: [&dyn StiffnessCurve; 2] = [emt(), &t];
    for c in curves {
        assert!(c.mu_ratio(0.6, 1e-6) > 0.0);
    }
}

// ---------------------------------------------------------------- stats

fn normal(rng: &mut ChaCha8Rng) -> f64 {
    // Box-Muller.
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

#[test]
fn bootstrap_of_a_constant_is_degenerate() {
    let v = vec![0.1; 17];
    let ci = bootstrap_mean_ci(&v, DEFAULT_RESAMPLES, DEFAULT_LEVEL, 7).unwrap();
    assert_eq!((ci.lo, ci.hi), (ci.mean, ci.mean));
    assert!((ci.mean - 0.1).abs() < 1e-15);
    assert_eq!(ci.n, 17);
    let one = bootstrap_mean_ci(&[3.0], 100, 0.95, 1).unwrap();
    assert_eq!((one.lo, one.mean, one.hi), (3.0, 3.0, 3.0));
}

#[test]
fn bootstrap_is_deterministic_and_seed_dependent() {
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let v: Vec<f64> = (0..50).map(|_| normal(&mut rng)).collect();
    let a = bootstrap_mean_ci(&v, 2000, 0.95, 11).unwrap();
    let b = bootstrap_mean_ci(&v, 2000, 0.95, 11).unwrap();
    let c = bootstrap_mean_ci(&v, 2000, 0.95, 12).unwrap();
    assert_eq!(a, b);
    assert_ne!((a.lo, a.hi), (c.lo, c.hi));
    assert!(a.lo < a.mean && a.mean < a.hi);
}

#[test]
fn bootstrap_width_matches_normal_theory() {
    // Half-width of a 95% interval of a mean of n N(0, 1) draws is about 1.96 / sqrt(n).
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let n = 400;
    let v: Vec<f64> = (0..n).map(|_| 2.0 + normal(&mut rng)).collect();
    let ci = bootstrap_mean_ci(&v, DEFAULT_RESAMPLES, 0.95, 5).unwrap();
    let sd = {
        let m = ci.mean;
        (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n as f64 - 1.0)).sqrt()
    };
    let want = 1.96 * sd / (n as f64).sqrt();
    assert!(
        rel(ci.half_width(), want) < 0.08,
        "{} vs {want}",
        ci.half_width()
    );
    assert!(rel(ci.sigma_equivalent(), sd / (n as f64).sqrt()) < 0.08);
}

#[test]
fn bootstrap_interval_covers_the_true_mean_at_about_the_nominal_rate() {
    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    let trials = 400;
    let mut covered = 0;
    for t in 0..trials {
        let v: Vec<f64> = (0..40).map(|_| 5.0 + 2.0 * normal(&mut rng)).collect();
        let ci = bootstrap_mean_ci(&v, 1000, 0.95, t).unwrap();
        covered += usize::from(ci.contains(5.0));
    }
    let rate = covered as f64 / trials as f64;
    println!("coverage of nominal 95% percentile bootstrap, n = 40: {rate:.3}");
    // Percentile intervals undercover slightly at n = 40 (about 0.93-0.94).
    assert!((0.89..=0.98).contains(&rate), "coverage {rate}");
}

#[test]
fn bootstrap_rejects_empty_and_non_finite() {
    assert_eq!(
        bootstrap_mean_ci(&[], 100, 0.95, 0),
        Err(StatsError::Empty { what: "values" })
    );
    assert!(matches!(
        bootstrap_mean_ci(&[1.0, f64::NAN], 100, 0.95, 0),
        Err(StatsError::NonFinite { index: 1, .. })
    ));
    assert_eq!(
        bootstrap_mean_ci(&[1.0], 100, 1.0, 0),
        Err(StatsError::InvalidLevel(1.0))
    );
    assert_eq!(
        bootstrap_mean_ci(&[1.0], 0, 0.95, 0),
        Err(StatsError::ZeroResamples)
    );
}

#[test]
fn ratio_bootstrap_known_answers_and_coverage() {
    let r = bootstrap_ratio_ci(&[2.0; 5], &[4.0; 3], 500, 0.95, 1).unwrap();
    assert_eq!((r.lo, r.ratio, r.hi), (0.5, 0.5, 0.5));
    assert_eq!((r.n_num, r.n_den), (5, 3));
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let trials = 200;
    let mut covered = 0;
    for t in 0..trials {
        let num: Vec<f64> = (0..60).map(|_| 1.0 + 0.2 * normal(&mut rng)).collect();
        let den: Vec<f64> = (0..30).map(|_| 4.0 + 0.5 * normal(&mut rng)).collect();
        let ci = bootstrap_ratio_ci(&num, &den, 1000, 0.95, t).unwrap();
        covered += usize::from(ci.lo <= 0.25 && 0.25 <= ci.hi);
    }
    let rate = covered as f64 / trials as f64;
    assert!((0.88..=0.99).contains(&rate), "coverage {rate}");
    assert!(matches!(
        bootstrap_ratio_ci(&[1.0], &[0.0, 0.0], 10, 0.95, 0),
        Err(StatsError::ZeroDenominator(_))
    ));
}

#[test]
fn weighted_fit_of_exact_line_is_exact() {
    let x: Vec<f64> = (0..8).map(f64::from).collect();
    let y: Vec<f64> = x.iter().map(|x| 0.55 + 2.44e-3 * x).collect();
    let sigma: Vec<f64> = (0..8).map(|i| 1e-3 * (1.0 + f64::from(i))).collect();
    let f = weighted_linear_fit(&x, &y, &sigma).unwrap();
    assert!((f.slope - 2.44e-3).abs() < 1e-15);
    assert!((f.intercept - 0.55).abs() < 1e-14);
    assert!(f.chi2 < 1e-20);
    assert!(f.slope_se_scaled.unwrap() < 1e-12);
    assert!(f.intercept_se_scaled.unwrap() < 1e-12);
    assert_eq!(f.dof, 6);
    assert!(f.slope_se > 0.0);
}

#[test]
fn weighted_fit_hand_computed_case() {
    // x = 0, 1, 2; y = 0, 1, 3; sigma = 1: slope 3/2, intercept -1/6, chi2 1/6,
    // se(slope) = 1/sqrt(2), se(intercept) = sqrt(1/3 + 1/2) = sqrt(5/6).
    let f = weighted_linear_fit(&[0.0, 1.0, 2.0], &[0.0, 1.0, 3.0], &[1.0; 3]).unwrap();
    assert!((f.slope - 1.5).abs() < 1e-14);
    assert!((f.intercept + 1.0 / 6.0).abs() < 1e-14);
    assert!((f.chi2 - 1.0 / 6.0).abs() < 1e-14);
    assert!((f.slope_se - 0.5f64.sqrt()).abs() < 1e-14);
    assert!((f.intercept_se - (5.0f64 / 6.0).sqrt()).abs() < 1e-14);
    assert!((f.slope_se_scaled.unwrap() - 0.5f64.sqrt() * (1.0f64 / 6.0).sqrt()).abs() < 1e-14);
    assert!((f.predict(2.0) - (3.0 - 1.0 / 6.0)).abs() < 1e-14);
}

#[test]
fn weighted_fit_downweights_noisy_points_and_se_matches_scatter() {
    // A wild point with a huge sigma barely moves the line.
    let f = weighted_linear_fit(
        &[0.0, 1.0, 2.0, 3.0],
        &[1.0, 2.0, 3.0, 100.0],
        &[0.1, 0.1, 0.1, 1e6],
    )
    .unwrap();
    assert!((f.slope - 1.0).abs() < 1e-6 && (f.intercept - 1.0).abs() < 1e-6);
    // The absolute slope_se is the spread of fitted slopes under the stated noise.
    let mut rng = ChaCha8Rng::seed_from_u64(77);
    let x: Vec<f64> = (0..10).map(f64::from).collect();
    let sigma: Vec<f64> = (0..10).map(|i| 0.05 * (1.0 + 0.3 * f64::from(i))).collect();
    let mut slopes = Vec::new();
    let mut se = 0.0;
    for _ in 0..3000 {
        let y: Vec<f64> = x
            .iter()
            .zip(&sigma)
            .map(|(x, s)| 0.3 - 0.7 * x + s * normal(&mut rng))
            .collect();
        let f = weighted_linear_fit(&x, &y, &sigma).unwrap();
        slopes.push(f.slope);
        se = f.slope_se;
    }
    let m = slopes.iter().sum::<f64>() / slopes.len() as f64;
    let sd = (slopes.iter().map(|s| (s - m) * (s - m)).sum::<f64>() / (slopes.len() as f64 - 1.0))
        .sqrt();
    assert!((m + 0.7).abs() < 3.0 * se / (slopes.len() as f64).sqrt() + 1e-12);
    assert!(rel(sd, se) < 0.05, "scatter {sd} vs se {se}");
}

#[test]
fn weighted_fit_rejects_bad_input() {
    assert!(matches!(
        weighted_linear_fit(&[1.0, 1.0], &[1.0, 2.0], &[1.0, 1.0]),
        Err(StatsError::DegenerateX(_))
    ));
    assert!(matches!(
        weighted_linear_fit(&[1.0, 2.0], &[1.0, 2.0], &[1.0, 0.0]),
        Err(StatsError::NonPositiveSigma { index: 1, .. })
    ));
    assert!(matches!(
        weighted_linear_fit(&[1.0, 2.0], &[1.0], &[1.0, 1.0]),
        Err(StatsError::LengthMismatch { .. })
    ));
    assert!(matches!(
        weighted_linear_fit(&[1.0], &[1.0], &[1.0]),
        Err(StatsError::TooFewPoints(1))
    ));
    let two = weighted_linear_fit(&[0.0, 1.0], &[1.0, 3.0], &[1.0, 1.0]).unwrap();
    assert_eq!((two.dof, two.slope_se_scaled), (0, None));
    assert!((two.slope - 2.0).abs() < 1e-15);
}

#[test]
fn packing_fraction_and_constraint_count_match_paper() {
    // Appendix A: N_d hexagons of side 1.5 over the inner disk pi R1^2.
    let phi1 = packing_fraction(1, 12.0);
    assert!((phi1 - 5.84567 / (std::f64::consts::PI * 144.0)).abs() < 1e-8);
    assert!((packing_fraction(40, 12.0) - 40.0 * phi1).abs() < 1e-14);
    // Same N_d / R1^2 gives the same phi: 4 dipoles at R1 = 24 equal 1 at R1 = 12.
    assert!((packing_fraction(4, 24.0) - phi1).abs() < 1e-15);
    assert!(packing_fraction(3, 0.0).is_nan());
    // Paper: dp_eff/dN_d = 2.44e-3, N = 2347 -> n_c = 17.2; 6e-4 and 9271 -> 16.7.
    let (nc, se) = constraints_per_dipole(2.44e-3, 1.4e-5, 2347);
    assert!(
        (nc - 17.18).abs() < 0.01 && (se - 0.0986).abs() < 1e-3,
        "{nc} {se}"
    );
    let (nc, _) = constraints_per_dipole(6e-4, 0.0, 9271);
    assert!((nc - 16.69).abs() < 0.01, "{nc}");
}

// ---------------------------------------------------------------- plot

fn sample_figure() -> Figure {
    let nd = vec![1.0, 5.0, 10.0, 20.0, 30.0, 40.0];
    let d: Vec<f64> = nd.iter().map(|n: &f64| 1e-4 * n.powf(1.8)).collect();
    let lo: Vec<f64> = d.iter().map(|v| 0.8 * v).collect();
    let hi: Vec<f64> = d.iter().map(|v| 1.3 * v).collect();
    let a = Panel::new()
        .title("D_far vs N_d")
        .x_label("N_d")
        .y_label("<D_far>")
        .y_scale(Scale::Log10)
        .series(
            Series::new("kappa = 1e-6 <model 1> & co", nd.clone(), d.clone())
                .error_bars(lo, hi)
                .line(LineStyle::Solid),
        )
        .series(
            Series::new(
                "kappa = 1e-5",
                nd.clone(),
                d.iter().map(|v| 10.0 * v).collect(),
            )
            .marker(Marker::Square)
            .hollow()
            .line(LineStyle::Dashed),
        );
    let b = Panel::new()
        .x_label("N_d")
        .y_label("p_eff")
        .legend(Legend::BottomRight)
        .series(
            Series::new(
                "p_eff",
                nd.clone(),
                nd.iter().map(|n| 0.55 + 2.44e-3 * n).collect(),
            )
            .marker(Marker::Triangle),
        );
    Figure::with_panels(vec![a, b]).title("test figure")
}

#[test]
fn svg_is_well_formed_and_parses() {
    let svg = sample_figure().to_svg();
    let doc = usvg::roxmltree::Document::parse(&svg).expect("well-formed XML");
    assert_eq!(doc.root_element().tag_name().name(), "svg");
    usvg::Tree::from_str(&svg, &usvg::Options::default()).expect("usvg parses it");
    assert!(svg.contains("&lt;model 1&gt; &amp; co"));
    assert!(svg.contains(">(a)<") && svg.contains(">(b)<"));
}

/// x coordinates of the `<line class="{class}" x1="...">` elements, in document order.
fn tick_positions(svg: &str, class: &str, attr: &str) -> Vec<f64> {
    let doc = usvg::roxmltree::Document::parse(svg).unwrap();
    doc.descendants()
        .filter(|n| n.attribute("class") == Some(class))
        .map(|n| n.attribute(attr).unwrap().parse().unwrap())
        .collect()
}

#[test]
fn log_axis_places_decades_evenly_and_where_the_map_says() {
    let panel = Panel::new()
        .x_scale(Scale::Log10)
        .x_range(1e-3, 1e2)
        .y_scale(Scale::Log10)
        .y_range(1e-6, 1e-1)
        .series(Series::new("", vec![1e-2, 1.0], vec![1e-5, 1e-2]));
    let fig = Figure::new(panel.clone());
    let svg = fig.to_svg();
    let (xpx, ypx) = fig.plot_area(0);
    let (xm, ym) = panel.axis_maps(xpx, ypx);
    let xs = tick_positions(&svg, "xtick-major", "x1");
    assert_eq!(xs.len(), 6, "decades 1e-3..1e2");
    let step = xs[1] - xs[0];
    for (k, w) in xs.windows(2).enumerate() {
        assert!(
            (w[1] - w[0] - step).abs() < 0.02,
            "decade {k} uneven: {xs:?}"
        );
    }
    assert!((xs[0] - xpx.0).abs() < 0.01 && (xs[5] - xpx.1).abs() < 0.01);
    assert!((xm.to_px(1.0).unwrap() - xs[3]).abs() < 0.01);
    // Minor tick 2e-3 sits log10(2) of a decade to the right of 1e-3.
    let minors = tick_positions(&svg, "xtick-minor", "x1");
    let want = xs[0] + 2f64.log10() * step;
    assert!(minors.iter().any(|m| (m - want).abs() < 0.02));
    // y decades run upwards: 1e-6 at the bottom.
    let ys = tick_positions(&svg, "ytick-major", "y1");
    assert!((ys[0] - ypx.0).abs() < 0.01 && ys.windows(2).all(|w| w[1] < w[0]));
    assert!((ym.to_px(1e-2).unwrap() - ys[4]).abs() < 0.01);
    assert!(svg.contains("10<tspan dy=\"-5\" font-size=\"8\">\u{2212}3</tspan>"));
    // Non-positive values have no place on a log axis.
    assert!(xm.to_px(0.0).is_none() && xm.to_px(-1.0).is_none());
}

#[test]
fn nan_and_empty_series_are_skipped_without_panic() {
    let panel = Panel::new()
        .y_scale(Scale::Log10)
        .series(Series::new("empty", vec![], vec![]))
        .series(
            Series::new(
                "gappy",
                vec![1.0, 2.0, f64::NAN, 4.0, 5.0],
                vec![1.0, -3.0, 2.0, f64::INFINITY, 5.0],
            )
            .line(LineStyle::Solid)
            .error_bars(
                vec![0.5, 1.0, 1.0, 1.0, -1.0],
                vec![2.0, 1.0, 1.0, 1.0, f64::NAN],
            ),
        );
    let svg = Figure::new(panel).to_svg();
    usvg::roxmltree::Document::parse(&svg).unwrap();
    assert!(!svg.contains("NaN") && !svg.contains("inf"));
    // Only (1, 1) and (5, 5) are drawable: two markers, and the line breaks between them.
    assert_eq!(svg.matches("class=\"marker\"").count(), 2);
    let doc = usvg::roxmltree::Document::parse(&svg).unwrap();
    let line = doc
        .descendants()
        .find(|n| n.attribute("class") == Some("line"))
        .unwrap();
    assert_eq!(line.attribute("d").unwrap().matches('M').count(), 2);
    // A panel with nothing at all still renders.
    let blank = Figure::new(Panel::new().x_scale(Scale::Log10)).to_svg();
    usvg::roxmltree::Document::parse(&blank).unwrap();
}

#[test]
fn save_writes_svg_and_valid_png() {
    let dir = std::env::temp_dir().join(format!("fibernet-plot-{}", std::process::id()));
    let saved = sample_figure()
        .png_scale(1.0)
        .save(dir.join("sub").join("fig"))
        .unwrap();
    let svg = std::fs::read_to_string(&saved.svg).unwrap();
    assert!(svg.starts_with("<svg"));
    let png = std::fs::read(&saved.png).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    // IHDR: width and height match the figure at scale 1.
    let w = u32::from_be_bytes(png[16..20].try_into().unwrap());
    let h = u32::from_be_bytes(png[20..24].try_into().unwrap());
    assert_eq!((w, h), (880, 354));
    std::fs::remove_dir_all(&dir).unwrap();
}
