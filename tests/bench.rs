//! The benchmark harness: warm-up budget, series cut-off, error against the reference and the
//! per-target table, on tiny domains (no timing is asserted).

use fibernet::model::scene::Scene;
use fibernet::run::Precision;
use fibernet::solve::{Method, Stop};
use fibernet::tools::bench::{
    conventional, measure, run_batch_cpu, run_plan, target_rows, BenchPlan, Setting, Workload,
};
use std::cell::RefCell;

fn tiny() -> Scene {
    Scene {
        r2: 6.0,
        r1: 2.0,
        nd: 1,
        ..Scene::default()
    }
}

fn setting(method: Method, precision: Precision, stop: Stop) -> Setting {
    Setting {
        backend: "cpu".into(),
        method,
        precision,
        stop,
        max_iter: 200_000,
        predictor: false,
        step_control: false,
        presolve: None,
    }
}

#[test]
fn measure_warms_up_on_one_realization_and_respects_the_budget() {
    let jobs = Workload::new("t", &tiny(), 3).networks().unwrap();
    let newton = setting(Method::Newton, Precision::F64, Stop::Force(1e-12));
    let reference: Vec<(f64, Vec<f64>)> = run_batch_cpu(&jobs, &newton)
        .iter()
        .map(|r| (r.d_far, r.tensions.clone().unwrap()))
        .collect();
    let sizes = RefCell::new(Vec::new());
    let run = |j: &[fibernet::tools::bench::Job], s: &Setting| {
        sizes.borrow_mut().push(j.len());
        std::thread::sleep(std::time::Duration::from_millis(5));
        run_batch_cpu(j, s)
    };
    let m = measure("t", &jobs, &newton, 2, &reference, &run, None).unwrap();
    assert_eq!(
        *sizes.borrow(),
        vec![1, 3, 3],
        "warm-up on one, then two full repeats"
    );
    assert_eq!(m.err_worst, 0.0, "the reference setting reproduces itself");
    assert_eq!(m.basin_fraction, 1.0);
    assert_eq!(m.err_worst_in_basin, 0.0);
    assert_eq!(m.realizations, 3);
    assert_eq!(m.ran_on, "cpu 3", "the row says where its records ran");
    assert!(m.wall_s_min <= m.wall_s_median && m.wall_s_median <= m.wall_s_max);

    sizes.borrow_mut().clear();
    let over = measure("t", &jobs, &newton, 2, &reference, &run, Some(0.001));
    let warm = over.expect_err("a 5 ms warm-up is over a 1 ms budget");
    assert!(warm >= 0.005);
    assert_eq!(
        *sizes.borrow(),
        vec![1],
        "nothing runs after an over-budget warm-up"
    );
}

#[test]
fn a_plan_skips_over_budget_ladders_but_always_runs_newton_and_the_conventional_rule() {
    let settings = vec![
        conventional("cpu"),
        setting(Method::Newton, Precision::F64, Stop::Force(1e-12)),
        setting(Method::Fire, Precision::F64, Stop::Force(1e-6)),
        setting(Method::Fire, Precision::F64, Stop::Force(1e-8)),
    ];
    let plan = BenchPlan {
        workloads: vec![Workload::new("tiny", &tiny(), 2)],
        settings,
        repeats: 2,
        scaling_r2: vec![],
        batch_sizes: vec![],
        peak_gbs: None,
        checkpoint: None,
        warmup_budget_s: Some(0.0),
        thread_scaling: true,
        batch_settings: Vec::new(),
        deadline_s: None,
    };
    let rep = run_plan(&plan, None, "test").unwrap();
    let timed: Vec<&str> = rep
        .measurements
        .iter()
        .map(|m| m.setting.as_str())
        .collect();
    assert_eq!(
        timed,
        vec!["cpu cg f64 energy-rel:1e-7", "cpu newton f64 force:1e-12"]
    );
    assert_eq!(rep.skipped.len(), 2);
    assert!(rep.skipped[0].reason.contains("over the plan's budget"));
    assert!(rep.skipped[1].reason.contains("looser tolerance"));
    // On this small network plain Newton at 1e-12 ends in the quasi-static reference's minimum:
    // every realization in its basin, a D_far error at the level its force tolerance allows
    // (D_far moves by up to ~5e4 times the relative force residual, docs/accuracy.md), fastest at
    // every target.
    let newton = &rep.measurements[1];
    assert!(newton.err_worst < 1e-8, "{}", newton.err_worst);
    assert_eq!(newton.basin_fraction, 1.0);
    let rows = target_rows(&rep.measurements);
    assert_eq!(rows.len(), 3);
    for r in &rows {
        assert_eq!(r.fastest.as_deref(), Some("cpu newton f64 force:1e-12"));
        let ratio = r.speedup_vs_conventional.unwrap();
        let expect = newton.realizations_per_s / rep.measurements[0].realizations_per_s;
        assert!((ratio - expect).abs() <= 1e-12 * expect);
    }
    // The markdown says what was not timed.
    let md = fibernet::tools::bench::markdown(&rep);
    assert!(md.contains("## Settings not timed"));
}
