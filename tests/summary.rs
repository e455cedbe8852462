//! The summary on synthetic records: counts, exclusion of non-converged realizations, the
//! bending/all selections, mu_m/mu against p = 1, p_eff by EMT, the n_c^d fit recovering a known
//! slope, order independence, CSV shape, and the packing fraction.

use fibernet::analysis::emt::Emt;
use fibernet::ensemble::summary::{summarize, SummaryOptions};
use fibernet::run::record::Record;
use serde_json::{json, Value};

#[allow(clippy::too_many_arguments)]
fn rec(
    p: f64,
    nd: usize,
    placement: u64,
    annulus: u64,
    d_far: f64,
    regime: &str,
    converged: bool,
) -> Record {
    // The keys the summary reads, and the rest of a record at fixed values.
    serde_json::from_value(json!({
        "source": "lattice", "r2": 25.0, "r1": 12.0, "dr": 0.5, "p": p, "kappa": 1e-6, "model": 1,
        "nd": nd, "rest": 0.9, "seed": 0, "inner": 0, "placement": placement, "annulus": annulus,
        "n_domain": 2347, "d_far": d_far, "d_loc": 0.54 * nd as f64, "e_stretch": 1e-9,
        "e_bend": if regime == "bending" { 1e-7 } else { 1e-10 }, "regime": regime,
        "converged": converged, "residual": if converged { 1e-12 } else { 1e-3 },
        "wall_s": 1.0 + placement as f64,
        "steps": 10, "dropped_nodes": 0, "dropped_bonds": 0, "dropped_dipoles": 0,
        "n_nodes": 2347, "n_bonds": 0, "n_triplets": 0, "n_dipoles": nd, "backend": "cpu",
        "adapter": "cpu", "method": "newton", "precision": "f64", "stop": "force:1e-10",
        "status": if converged { "converged" } else { "stalled" }, "iterations": [],
        "force_evals": 0,
        // An exact D_far (the summary averages only records whose estimated error is within
        // the accuracy target).
        "d_far_err_est": 0.0
    }))
    .unwrap()
}

fn opts() -> SummaryOptions {
    SummaryOptions {
        resamples: 2000,
        ..SummaryOptions::default()
    }
}

#[test]
fn counts_selections_and_exclusion_of_non_converged() {
    let mut r = Vec::new();
    for (i, d) in [1.0, 2.0, 3.0, 4.0].iter().enumerate() {
        r.push(rec(0.55, 1, i as u64, 0, *d, "bending", true));
    }
    r.push(rec(0.55, 1, 4, 0, 100.0, "stretching", true));
    r.push(rec(0.55, 1, 5, 0, 1e6, "bending", false));
    let s = summarize(&r, &opts());
    let q = &s.points[0];
    assert_eq!((q.n_all, q.n_not_converged, q.n_used), (6, 1, 5));
    assert_eq!((q.n_bending, q.n_stretching), (4, 1));
    assert!((q.frac_stretching - 0.2).abs() < 1e-15);
    let b = q.bending.unwrap().d_far;
    assert!((b.mean - 2.5).abs() < 1e-12 && b.n == 4);
    assert!(b.lo <= b.mean && b.mean <= b.hi && b.lo >= 1.0 && b.hi <= 4.0);
    let a = q.all.unwrap().d_far;
    assert!((a.mean - 22.0).abs() < 1e-12 && a.n == 5);
    // Asking for the non-converged one includes it.
    let s = summarize(
        &r,
        &SummaryOptions {
            include_unconverged: true,
            ..opts()
        },
    );
    assert_eq!(s.points[0].n_used, 6);
    assert_eq!(s.points[0].bending.unwrap().d_far.n, 5);
    // No p = 1 point: the ratio is missing, with a note.
    assert!(s.points[0].mu_ratio_bending.is_none());
    assert!(s.points[0].note.as_deref().unwrap().contains("p = 1"));
}

#[test]
fn a_stalled_step_with_a_final_residual_below_tolerance_can_be_accepted() {
    let mut r = vec![
        rec(0.55, 1, 0, 0, 1.0, "bending", true),
        rec(0.55, 1, 1, 0, 3.0, "bending", false),
        rec(0.55, 1, 2, 0, 5.0, "bending", false),
    ];
    r[1].residual = 5e-11;
    let strict = summarize(&r, &opts());
    assert_eq!(strict.points[0].n_used, 1);
    let s = summarize(
        &r,
        &SummaryOptions {
            accept_residual: Some(1e-10),
            ..opts()
        },
    );
    let q = &s.points[0];
    assert_eq!(
        (q.n_not_converged, q.n_accepted_by_residual, q.n_used),
        (2, 1, 2)
    );
    assert!((q.bending.unwrap().d_far.mean - 2.0).abs() < 1e-12);
}

#[test]
fn summary_ignores_record_order_duplicates_and_wall_time() {
    let mut r: Vec<Record> = (0..12)
        .map(|i| {
            rec(
                0.55,
                1 + i % 3,
                i as u64,
                0,
                1.0 + (i * 7 % 5) as f64,
                "bending",
                true,
            )
        })
        .collect();
    let a = serde_json::to_string(&summarize(&r, &opts())).unwrap();
    r.reverse();
    r.push(r[0].clone());
    for x in r.iter_mut() {
        x.wall_s = 99.0;
    }
    let b = serde_json::to_string(&summarize(&r, &opts())).unwrap();
    assert_eq!(a, b);
}

#[test]
fn mu_ratio_p_eff_and_n_c_recover_a_known_slope() {
    // p_eff(N_d) = 0.62 + 0.001 N_d exactly in the mean: D_far(p) = G(p_eff) * D_far(p = 1),
    // with a symmetric +-2% scatter so the intervals are finite.
    let emt = Emt::default();
    let d1 = 0.1;
    let mut r = Vec::new();
    let nds = [1usize, 5, 10, 20, 30];
    for &nd in &nds {
        let target = emt.mu_ratio(0.62 + 0.001 * nd as f64, 1e-6);
        for (k, f) in [0.98, 1.0, 1.02, 0.99, 1.01].iter().enumerate() {
            r.push(rec(
                0.55,
                nd,
                k as u64,
                0,
                target * d1 * nd as f64 * f,
                "bending",
                true,
            ));
            r.push(rec(
                1.0,
                nd,
                k as u64,
                0,
                d1 * nd as f64,
                "stretching",
                true,
            ));
        }
    }
    let s = summarize(&r, &opts());
    for &nd in &nds {
        let q = s.point(0.55, 1e-6, 1, nd, 25.0).unwrap();
        let mu = q.mu_ratio_bending.unwrap();
        let want = emt.mu_ratio(0.62 + 0.001 * nd as f64, 1e-6);
        assert!(
            (mu.value / want - 1.0).abs() < 1e-9,
            "N_d = {nd}: {mu:?} vs {want}"
        );
        assert!(mu.lo < mu.value && mu.value < mu.hi);
        let pe = q.p_eff_bending.unwrap();
        assert!(
            (pe.value - (0.62 + 0.001 * nd as f64)).abs() < 1e-6,
            "{pe:?}"
        );
        assert!(pe.lo < pe.value && pe.value < pe.hi);
        assert!((q.phi - fibernet::analysis::stats::packing_fraction(nd, 12.0)).abs() < 1e-15);
    }
    let f = s
        .fits
        .iter()
        .find(|f| f.over == "bending")
        .expect("a fit over bending-dominated points");
    assert_eq!(f.n_points, nds.len());
    assert!((f.slope - 0.001).abs() < 1e-6, "{f:?}");
    assert_eq!(f.n_domain, 2347);
    assert!((f.n_c - 3.0 * 2347.0 * 0.001).abs() < 0.05, "{f:?}");
    assert!(f.n_c_se > 0.0 && f.n_c_se.is_finite());
    // The fit range is honoured.
    let s = summarize(
        &r,
        &SummaryOptions {
            fit_nd: Some((5, 20)),
            ..opts()
        },
    );
    assert_eq!(s.fits[0].n_points, 3);
    assert_eq!((s.fits[0].nd_min, s.fits[0].nd_max), (5, 20));
}

#[test]
fn csv_has_one_row_per_point_and_a_stable_header() {
    let r: Vec<Record> = (0..6)
        .map(|i| {
            rec(
                0.55,
                1 + i % 2,
                i as u64,
                0,
                1.0 + i as f64,
                "bending",
                true,
            )
        })
        .collect();
    let s = summarize(&r, &opts());
    let csv = s.points_csv();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 3);
    let head: Vec<&str> = lines[0].split(',').collect();
    for col in [
        "p",
        "kappa",
        "model",
        "nd",
        "n_bending",
        "n_not_converged",
        "frac_stretching",
        "d_far_bending_mean",
        "d_far_all_lo",
        "e_bend_all_hi",
        "mu_ratio_bending",
        "p_eff_all_hi",
        "phi",
    ] {
        assert!(head.contains(&col), "missing column {col}");
    }
    for l in &lines[1..] {
        assert_eq!(l.split(',').count(), head.len());
    }
    assert!(s.fits_csv().starts_with("p,kappa,model"));
}

/// The one selection rule: on a committed sweep folder, for every point, the records the summary
/// counts (`n_used`, `n_bending`) are exactly those `selected_d_far` returns, which the sweep's
/// adaptive sampling and the figures use; also with non-converged records accepted by residual,
/// and with duplicated and unconverged records added.
#[test]
fn summary_sweep_and_figures_select_the_same_records() {
    use fibernet::ensemble::read_records;
    use fibernet::ensemble::summary::selected_d_far;
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("results/data-quick/m1-p055");
    let mut records = read_records(&dir.join("records.jsonl")).unwrap();
    assert!(records.len() > 50, "the committed folder");
    // A duplicate and an unconverged copy of the first record: neither may be counted twice.
    records.push(records[0].clone());
    let mut bad = records[1].clone();
    bad.converged = false;
    bad.residual = 1e-3;
    bad.scene.as_mut().unwrap().placement = 999;
    records.push(bad);
    for o in [
        SummaryOptions::default(),
        SummaryOptions {
            accept_residual: Some(1e-2),
            ..SummaryOptions::default()
        },
    ] {
        let s = summarize(&records, &o);
        assert!(!s.points.is_empty());
        for p in &s.points {
            let pt = p.point();
            assert_eq!(
                selected_d_far(&records, &pt, &o, true).len(),
                p.n_bending,
                "{pt:?}"
            );
            assert_eq!(
                selected_d_far(&records, &pt, &o, false).len(),
                p.n_used,
                "{pt:?}"
            );
        }
    }
}

/// Records are typed both ways: every committed record line reads back into `Record` and writes
/// out as the same JSON (records of earlier versions, lacking later keys, gain exactly those
/// keys at their implied values).
#[test]
fn every_committed_record_reads_back_into_a_record() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("results");
    let mut files = Vec::new();
    let mut stack = vec![root];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.file_name().is_some_and(|n| n == "records.jsonl") {
                files.push(p);
            }
        }
    }
    assert!(files.len() > 10, "the committed folders: {files:?}");
    // The verdict (`usable`, `unusable`, `accuracy`) of a record made before it existed is
    // judged on reading.
    let implied = [
        "rules",
        "d_far_other",
        "dropped_dipole_bonds",
        "usable",
        "unusable",
        "accuracy",
    ];
    let mut n = 0;
    for f in &files {
        for (i, line) in std::fs::read_to_string(f).unwrap().lines().enumerate() {
            let rec = Record::from_json(line)
                .unwrap_or_else(|e| panic!("{}:{}: {e}", f.display(), i + 1));
            let mut back: Value = serde_json::from_str(&rec.to_json()).unwrap();
            let orig: Value = serde_json::from_str(line).unwrap();
            for k in implied {
                if orig.get(k).is_none() {
                    back.as_object_mut().unwrap().remove(k);
                }
            }
            assert_eq!(back, orig, "{}:{}", f.display(), i + 1);
            n += 1;
        }
    }
    assert!(n > 1000, "{n} records");
}
