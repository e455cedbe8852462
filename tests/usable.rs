//! The verdict "usable": a record counts in an ensemble only when it converged and its estimated
//! D_far error is within the accuracy target. The judge's edge cases, the reading of records
//! made before the verdict existed, the summary's counts of each kind of failure, the scene
//! field's validation and resume check, and, on the GPU (lavapipe), the f32 FIRE speed demonstration of docs/solvers.md
//! example on R2 = 10 networks against CPU Newton on the same networks.

use fibernet::ensemble::summary::{summarize, verdict_counts, SummaryOptions};
use fibernet::ensemble::sweep::{claim_dir, SweepSpec};
use fibernet::ensemble::Shard;
use fibernet::gpu::{open_for_test, run_records, GpuOptions};
use fibernet::model::network::Network;
use fibernet::model::scene::Scene;
use fibernet::run::record::{
    judge, Provenance, Record, Unusable, DEFAULT_ACCURACY, D_FAR_ERROR_FLOOR,
};
use fibernet::run::{run_cpu, Precision};
use fibernet::solve::{Method, SolveOptions};
use serde_json::json;

#[test]
fn judge_tests_in_order_and_handles_zero_and_nan() {
    let a = 1e-6;
    // Converged, error within the target (at the boundary too), of either sign.
    assert_eq!(judge(true, 2.0, Some(1e-6), a), None);
    assert_eq!(judge(true, 2.0, Some(2e-6), a), None);
    assert_eq!(judge(true, -2.0, Some(-2e-6), a), None);
    assert_eq!(judge(true, 2.0, Some(2.1e-6), a), Some(Unusable::DFarError));
    assert_eq!(judge(true, -2.0, Some(3e-6), a), Some(Unusable::DFarError));
    // The stop rule is tested first: a good estimate does not save a non-converged record.
    assert_eq!(
        judge(false, 2.0, Some(0.0), a),
        Some(Unusable::NotConverged)
    );
    assert_eq!(
        judge(false, f64::NAN, None, a),
        Some(Unusable::NotConverged)
    );
    // No estimate, or one that is not a number.
    assert_eq!(judge(true, 2.0, None, a), Some(Unusable::NoErrorEstimate));
    assert_eq!(
        judge(true, 2.0, Some(f64::NAN), a),
        Some(Unusable::NoErrorEstimate)
    );
    assert_eq!(
        judge(true, 2.0, Some(f64::INFINITY), a),
        Some(Unusable::NoErrorEstimate)
    );
    // D_far not a number: its error cannot be bounded.
    assert_eq!(
        judge(true, f64::NAN, Some(0.0), a),
        Some(Unusable::NoErrorEstimate)
    );
    // D_far = 0: only an error within the round-off floor passes.
    assert_eq!(judge(true, 0.0, Some(0.0), a), None);
    assert_eq!(judge(true, 0.0, Some(D_FAR_ERROR_FLOOR), a), None);
    assert_eq!(
        judge(true, 0.0, Some(10.0 * D_FAR_ERROR_FLOOR), a),
        Some(Unusable::DFarError)
    );
    // A D_far that is zero up to round-off (estimate equal to the value) is usable.
    assert_eq!(judge(true, 4.3e-14, Some(4.3e-14), a), None);
    // The target matters.
    assert_eq!(judge(true, 1.0, Some(1e-4), 1e-3), None);
    assert_eq!(
        judge(true, 1.0, Some(1e-4), 1e-5),
        Some(Unusable::DFarError)
    );
}

/// A record with the keys the summary reads (R2 = 25, p = 0.55, N_d = 1).
fn rec(placement: u64, d_far: f64, err: Option<f64>, converged: bool) -> serde_json::Value {
    let mut v = json!({
        "source": "lattice", "r2": 25.0, "r1": 12.0, "dr": 0.5, "p": 0.55, "kappa": 1e-6,
        "model": 1, "nd": 1, "rest": 0.9, "seed": 0, "inner": 0, "placement": placement,
        "annulus": 0, "n_domain": 2347, "d_far": d_far, "d_loc": 0.5, "e_stretch": 1e-9,
        "e_bend": 1e-7, "regime": "bending", "converged": converged,
        "residual": if converged { 1e-12 } else { 1e-3 }, "wall_s": 1.0, "steps": 10,
        "dropped_nodes": 0, "dropped_bonds": 0, "dropped_dipoles": 0, "n_nodes": 2347,
        "n_bonds": 0, "n_triplets": 0, "n_dipoles": 1, "backend": "cpu", "adapter": "cpu",
        "method": "newton", "precision": "f64", "stop": "force:1e-10",
        "status": if converged { "converged" } else { "stalled" }, "iterations": [],
        "force_evals": 0
    });
    if let Some(e) = err {
        v["d_far_err_est"] = json!(e);
    }
    v
}

#[test]
fn old_records_are_judged_on_reading_and_new_ones_keep_their_verdict() {
    // No `usable` key: judged from the fields at the default target.
    let old = Record::from_json(&rec(0, 1.0, Some(1e-4), true).to_string()).unwrap();
    assert!(!old.usable);
    assert_eq!(old.unusable, Some(Unusable::DFarError));
    assert_eq!(old.accuracy, Some(DEFAULT_ACCURACY));
    let old = Record::from_json(&rec(0, 1.0, Some(1e-9), true).to_string()).unwrap();
    assert!(old.usable && old.unusable.is_none());
    // A record judged at another target keeps that verdict, and writes it back.
    let mut r = old.clone();
    r.judge(1e-10);
    assert_eq!(r.unusable, Some(Unusable::DFarError));
    let line = r.to_json();
    let v: serde_json::Value = serde_json::from_str(&line).unwrap();
    assert_eq!(v["usable"], json!(false));
    assert_eq!(v["unusable"], json!("d_far_error"));
    assert_eq!(v["accuracy"], json!(1e-10));
    let back = Record::from_json(&line).unwrap();
    assert_eq!(
        (back.usable, back.unusable, back.accuracy),
        (false, Some(Unusable::DFarError), Some(1e-10))
    );
    r.judge(1e-6);
    let v: serde_json::Value = serde_json::from_str(&r.to_json()).unwrap();
    assert_eq!(v["usable"], json!(true));
    assert!(v.get("unusable").is_none(), "no failure key when usable");
}

#[test]
fn summary_counts_each_failure_and_averages_usable_records_only() {
    // Two usable (D_far 1 and 3), one D_far error (100 with error 1), one without an estimate
    // (200), one not converged (300).
    let recs: Vec<Record> = [
        rec(0, 1.0, Some(1e-9), true),
        rec(1, 3.0, Some(-1e-9), true),
        rec(2, 100.0, Some(1.0), true),
        rec(3, 200.0, None, true),
        rec(4, 300.0, Some(0.0), false),
    ]
    .iter()
    .map(|v| Record::from_json(&v.to_string()).unwrap())
    .collect();
    let o = SummaryOptions {
        resamples: 500,
        ..SummaryOptions::default()
    };
    let s = summarize(&recs, &o);
    let q = &s.points[0];
    assert_eq!(
        (
            q.n_all,
            q.n_not_converged,
            q.n_no_error_estimate,
            q.n_d_far_error,
            q.n_used
        ),
        (5, 1, 1, 1, 2)
    );
    assert_eq!(q.all.unwrap().d_far.mean, 2.0);
    assert_eq!(s.accuracy, DEFAULT_ACCURACY);
    // The CSV carries the counts.
    let csv = s.points_csv();
    let head: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let row: Vec<&str> = csv.lines().nth(1).unwrap().split(',').collect();
    let col = |k: &str| row[head.iter().position(|h| *h == k).unwrap()];
    assert_eq!(
        (
            col("n_not_converged"),
            col("n_no_error_estimate"),
            col("n_d_far_error"),
            col("n_used")
        ),
        ("1", "1", "1", "2")
    );
    assert_eq!(
        verdict_counts(&recs, &o),
        "1 not converged, 1 D_far error above 1e-6, 1 no error estimate; 2 usable"
    );
    // A looser target lets the D_far error record in (error 1 of 100 = 1e-2).
    let loose = SummaryOptions {
        accuracy: 0.05,
        ..SummaryOptions {
            resamples: 500,
            ..SummaryOptions::default()
        }
    };
    let q = summarize(&recs, &loose).points[0].clone();
    assert_eq!((q.n_d_far_error, q.n_used), (0, 3));
    // --include-unconverged waives the stop rule only (the not-converged record's estimate is
    // 0, so it enters); --include-unusable waives both tests.
    let inc = |unconverged: bool, unusable: bool| {
        let o = SummaryOptions {
            resamples: 500,
            include_unconverged: unconverged,
            include_unusable: unusable,
            ..SummaryOptions::default()
        };
        summarize(&recs, &o).points[0].n_used
    };
    assert_eq!(inc(true, false), 3);
    assert_eq!(inc(false, true), 5);
}

#[test]
fn scene_field_accuracy_is_validated_pinned_and_checked_on_resume() {
    let bad = SweepSpec {
        accuracy: Some(0.0),
        ..SweepSpec::default()
    };
    let e = bad.validate().unwrap_err().to_string();
    assert!(
        e.contains("scene field `accuracy`") && e.contains("(0, 1]"),
        "{e}"
    );
    let bad = SweepSpec {
        accuracy: Some(f64::NAN),
        ..SweepSpec::default()
    };
    assert!(bad.validate().is_err());
    let mut s = SweepSpec::default();
    s.normalize().unwrap();
    assert_eq!(s.accuracy, Some(DEFAULT_ACCURACY));
    // The target is not part of the identity (it changes no record), but a folder refuses to be
    // resumed at another one.
    let other = SweepSpec {
        accuracy: Some(1e-3),
        ..s.clone()
    };
    assert_eq!(s.identity(), other.identity());
    let dir = std::env::temp_dir().join(format!("fibernet-usable-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    claim_dir(&dir, &s, Shard::ALL).unwrap();
    let e = claim_dir(&dir, &other, Shard::ALL).unwrap_err().to_string();
    assert!(
        e.contains("accuracy 0.000001") || e.contains("accuracy 1e-6"),
        "{e}"
    );
    assert!(e.contains("fibernet summarize"), "{e}");
    claim_dir(&dir, &s, Shard::ALL).unwrap();
    // A folder made before the field existed takes the resuming sweep's.
    let old = SweepSpec {
        accuracy: None,
        ..s.clone()
    };
    let dir2 = dir.with_extension("old");
    let _ = std::fs::remove_dir_all(&dir2);
    claim_dir(&dir2, &old, Shard::ALL).unwrap();
    claim_dir(&dir2, &other, Shard::ALL).unwrap();
    let pinned = SweepSpec::from_file(&dir2.join("scene.json")).unwrap();
    assert_eq!(pinned.accuracy, Some(1e-3));
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&dir2);
}

/// The GPU speed demonstration of docs/solvers.md (f32 FIRE at its default stop, R2 = 10, R1 = 4) on four networks:
/// every record whose estimated D_far error exceeds the target is unusable and says
/// `d_far_error`, and CPU Newton on the same networks is usable.
#[test]
fn gpu_f32_fire_records_above_the_target_are_not_usable() {
    let Some(gpu) = open_for_test(false) else {
        return;
    };
    let jobs: Vec<(Network, Provenance)> = (0..4u64)
        .map(|i| {
            let s = Scene {
                r2: 10.0,
                r1: 4.0,
                placement: i,
                annulus: i,
                ..Scene::default()
            };
            (
                Network::build(&s).unwrap(),
                Provenance::cpu("lattice", Some(s)),
            )
        })
        .collect();
    let fire = SolveOptions::default_for::<f32>(Method::Fire);
    let recs = run_records(&gpu, &jobs, &fire, Precision::F32, &GpuOptions::default());
    let newton = SolveOptions::default_for::<f64>(Method::Newton);
    let mut above = 0;
    for (r, (net, prov)) in recs.iter().zip(&jobs) {
        assert_eq!(r.backend, "gpu");
        let est = r.d_far_err_est.expect("GPU records carry d_far_err_est");
        assert_eq!(r.accuracy, Some(DEFAULT_ACCURACY));
        if est.abs() > DEFAULT_ACCURACY * r.d_far.abs() {
            above += 1;
            assert!(!r.usable, "{}", r.to_json());
            assert_eq!(r.unusable, Some(Unusable::DFarError), "{}", r.to_json());
        }
        // The same verdict comes back from the written line.
        let back = Record::from_json(&r.to_json()).unwrap();
        assert_eq!((back.usable, back.unusable), (r.usable, r.unusable));
        let reference = run_cpu(net, prov, &newton, Precision::F64);
        assert!(reference.usable, "{}", reference.to_json());
        if !r.usable {
            // The estimate says what the reference shows: D_far is off by more than the target.
            let err = (r.d_far - reference.d_far).abs();
            assert!(err > DEFAULT_ACCURACY * reference.d_far.abs());
        }
    }
    // f32 FIRE at its default stop (2e-5) cannot reach 1e-6 on these networks: the test is not
    // vacuous.
    assert!(above > 0, "no GPU record above the target");
}
