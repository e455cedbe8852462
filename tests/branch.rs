//! The machinery of the branch suite (`fibernet check-branch`, `fibernet::tools::branch`) on a
//! few small cases (R2 = 6..8): the comparison flags an off-branch result, unsettled references
//! are excluded from the counts, the report names every setting and its lines reproduce a run.

use fibernet::model::network::Network;
use fibernet::model::scene::{Model, Scene};
use fibernet::solve::Status;
use fibernet::tools::branch::{
    cases, example_scene, failures, judge, report, run_case, run_line, settings, solve, Case,
    CaseResult, BRANCH_TOL,
};

fn case(id: usize, scene: Scene) -> Case {
    Case {
        id,
        net: Network::build(&scene).expect("the scene builds"),
        scene,
    }
}

fn small() -> Case {
    case(
        1,
        Scene {
            r2: 6.0,
            r1: 3.0,
            nd: 2,
            p: 0.65,
            kappa: 1e-5,
            model: Model::M3,
            rest: 0.85,
            seed: 4,
            ..Scene::default()
        },
    )
}

fn results() -> Vec<CaseResult> {
    let st = settings();
    vec![
        run_case(&case(0, example_scene()), &st),
        run_case(&small(), &st),
    ]
}

#[test]
fn the_cases_are_deterministic_varied_and_start_with_the_example() {
    let (a, skipped) = cases(40, 7);
    let (b, _) = cases(40, 7);
    assert_eq!(a.len(), 40, "skipped: {skipped:?}");
    assert_eq!(a[0].scene, example_scene());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x.scene, y.scene);
    }
    let (c, _) = cases(40, 8);
    assert!(a.iter().zip(&c).skip(1).any(|(x, y)| x.scene != y.scene));
    for c in &a[1..] {
        let s = &c.scene;
        assert!((6.0..=12.0).contains(&s.r2) && s.r1 == s.r2 / 2.0);
        assert!((1..=6).contains(&s.nd) && !c.net.dipoles.is_empty());
        assert!((0.8..=0.95).contains(&s.rest) && (s.p == 1.0 || (0.5..=0.7).contains(&s.p)));
    }
    let kappas: std::collections::BTreeSet<String> =
        a.iter().map(|c| format!("{:e}", c.scene.kappa)).collect();
    assert_eq!(kappas.len(), 6, "{kappas:?}");
    assert!(a.iter().any(|c| c.scene.dr == 0.1) && a.iter().any(|c| c.scene.model == Model::M3));
}

#[test]
fn the_comparison_flags_an_off_branch_result() {
    let rs = results();
    for r in &rs {
        assert!(r.ref8.converged() && r.ref16.converged() && r.ref32.converged());
        // Both references' D_far is determined to the default accuracy target by their own
        // error estimates.
        assert!(r.ref8.usable() && r.ref16.usable(), "case {}", r.case.id);
        assert!(
            r.unsettled().is_none(),
            "case {}: {:?}",
            r.case.id,
            r.unsettled()
        );
        // The reference against itself, and the finer one against it, are on the branch.
        let same = judge(&r.case.net, &r.ref8, &r.ref8);
        assert!(!same.off_branch && !same.other_basin && same.rel_d_far == 0.0);
        // A D_far perturbed by 10x the tolerance is off-branch; the tensions still agree.
        let mut moved = r.ref8.clone();
        moved.d_far *= 1.0 + 10.0 * BRANCH_TOL;
        let j = judge(&r.case.net, &moved, &r.ref8);
        assert!(j.off_branch && !j.other_basin, "{j:?}");
        // One bond's tension moved by 1e-3 of the force scale is another basin.
        let mut snapped = r.ref8.clone();
        snapped.tensions[0] += 1e-3 * r.case.net.force_scale();
        assert!(judge(&r.case.net, &snapped, &r.ref8).other_basin);
    }
    // A real off-branch run: on the example, the tangent predictor on ten steps without
    // step control ends in another minimum (D_far 2.711497e-2 against 2.713384e-2).
    let ex = &rs[0];
    let k = settings()
        .iter()
        .position(|s| s.name == "no step control")
        .unwrap();
    let j = ex.judgement(k).expect("converged");
    assert!(j.off_branch && j.other_basin, "{j:?}");
    // Another minimum is invisible to the run's own error estimate (it is converged there): a
    // silent error, which is what the suite exists to find.
    assert!(ex.runs[k].usable());
    assert!(
        (ex.ref8.d_far - 2.713384e-2).abs() < 1e-8,
        "{}",
        ex.ref8.d_far
    );
    assert!((ex.runs[k].d_far - 2.711497e-2).abs() < 1e-8);
}

#[test]
fn a_run_whose_d_far_is_not_determined_is_flagged_not_usable() {
    // Case 217 of the committed suite: a κ̃ = 0 network that transmits almost nothing (D_far
    // about 1e-8 against a unit of 4e-4); its converged default run estimates its own D_far error
    // at about 40 % of D_far, so its record says not usable.
    let c = case(
        217,
        Scene {
            r2: 6.0,
            r1: 3.0,
            p: 0.59,
            kappa: 0.0,
            nd: 3,
            rest: 0.93,
            seed: 827,
            inner: 2,
            placement: 15,
            annulus: 17,
            ..Scene::default()
        },
    );
    let run = solve(&c.net, &settings()[0].opts, 1);
    assert!(run.converged(), "{:?}", run.status);
    assert!(!run.usable(), "D_far {}", run.d_far);
    // A run that did not converge is never usable.
    let mut opts = settings()[0].opts;
    opts.max_iter = 1;
    let cut = solve(&small().net, &opts, 1);
    assert!(!cut.converged() && !cut.usable(), "{:?}", cut.status);
}

#[test]
fn a_floppy_mode_that_converges_linearly_is_not_called_the_floor() {
    // Case 85 of the committed suite (κ̃ = 0, model 3): below the energy's resolution a floppy
    // mode's residual falls by about 0.55 per Newton iteration; a floor test that asked for
    // halving stopped it at 2e-9 of the force scale on three protocol steps.
    let c = case(
        85,
        Scene {
            r2: 11.0,
            r1: 5.5,
            p: 0.6,
            kappa: 0.0,
            model: Model::M3,
            nd: 5,
            rest: 0.93,
            seed: 309,
            inner: 9,
            placement: 28,
            annulus: 25,
            ..Scene::default()
        },
    );
    // Under step-control rule 3, the rule the case was found with, every step converges.
    let mut rule3 = settings()[0].clone();
    rule3.opts.step_rule = 3;
    let r = run_case(&c, &[rule3]);
    assert_eq!(r.runs[0].status, Status::Converged);
    assert!(r.unsettled().is_none(), "{:?}", r.unsettled());
    let j = r.judgement(0).expect("converged");
    assert!(!j.off_branch && !j.other_basin, "{j:?}");
    // Under rule 4 (the default) steps 3 and 5, started from the quadratic predictor, stop at
    // the floor (2.5e-11 and 2.7e-11 of the force scale, inside `FLOOR_ACCEPT`; the steps
    // after them converge to 1e-12 from there): counted as converged, on the branch, and
    // never stalled above the floor band as the old floor test stalled at 2e-9.
    let r = run_case(&c, &settings()[..1]);
    assert!(
        matches!(r.runs[0].status, Status::Converged | Status::Floor),
        "{:?}",
        r.runs[0].status
    );
    let j = r.judgement(0).expect("converged");
    assert!(!j.off_branch && !j.other_basin, "{j:?}");
}

#[test]
fn unsettled_and_non_converged_cases_are_reported_not_counted() {
    let st = settings();
    let mut rs = results();
    // Case 0 made unsettled: its 16x reference moved off the 8x one; its default made off-branch.
    rs[0].ref16.d_far *= 1.0 + 1e-4;
    rs[0].runs[0].d_far *= 1.0 + 1e-3;
    assert!(rs[0].unsettled().is_some());
    // The 32x reference moved alone, or the 8x reference's own error estimate above the
    // tolerance, also leave a case unsettled (case 1 kept settled for the counts below).
    let mut fine = rs[1].clone();
    assert!(fine.unsettled().is_none());
    fine.ref32.d_far *= 1.0 + 1e-4;
    assert!(fine.unsettled().unwrap().contains("8x and 32x differ"));
    let mut vague = rs[1].clone();
    vague.ref8.d_far_err_est = 1e-5 * vague.ref8.d_far;
    assert!(vague
        .unsettled()
        .unwrap()
        .contains("own D_far error estimate"));
    vague.ref8.d_far_err_est = f64::NAN;
    assert!(vague.unsettled().is_some());
    // Case 1: the default did not converge; a failure of the default, not an off-branch count.
    rs[1].runs[0].status = Status::MaxIter;
    assert!(rs[1].judgement(0).is_none());
    assert_eq!(failures(&rs, 0), vec![1]);
    let md = report("fibernet check-branch --cases 2", 1.0, &st, &rs, &[]);
    assert!(
        md.contains("2 cases: 1 counted, 1 with an unsettled reference"),
        "{md}"
    );
    assert!(md.contains("| another basin | flagged |"), "{md}");
    assert!(
        md.contains("## Unsettled references (not counted)\n\n- case 0:"),
        "{md}"
    );
    assert!(
        md.contains("- case 1, `default`: MaxIter: `fibernet run --r2 6"),
        "{md}"
    );
    // A reference that did not converge makes the case unsettled too.
    rs[1].ref8.status = Status::Stalled;
    assert!(rs[1].unsettled().is_some());
    assert!(failures(&rs, 0).is_empty());
}

#[test]
fn the_report_names_every_setting_and_its_lines_reproduce_a_run() {
    let st = settings();
    let rs = results();
    let md = report(
        "fibernet check-branch --cases 2 --seed 0",
        1.0,
        &st,
        &rs,
        &[],
    );
    assert!(md.starts_with("# "));
    assert!(md.contains("Made by `fibernet check-branch --cases 2 --seed 0`"));
    for s in &st {
        assert!(
            md.contains(&format!("\n| `{}` | ", s.name)),
            "{}: {md}",
            s.name
        );
    }
    let k = st.iter().position(|s| s.name == "no step control").unwrap();
    let line = run_line(&rs[0].case.scene, st[k].factor, st[k].flags);
    assert!(md.contains(&format!("`{line}`")), "{md}");
    // The line, run by the binary, gives the suite's D_far bit for bit.
    let args: Vec<&str> = line.split(' ').skip(2).collect();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_fibernet"))
        .arg("run")
        .args(&args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rec: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(rec["d_far"].as_f64().unwrap(), rs[0].runs[k].d_far);
    // The 20-step setting's line asks for 20 steps, and solving that protocol agrees.
    let k20 = st.iter().position(|s| s.name == "20 steps").unwrap();
    assert!(run_line(&rs[1].case.scene, st[k20].factor, st[k20].flags).ends_with("--steps 20"));
    let again = solve(&rs[1].case.net, &st[k20].opts, 2);
    assert_eq!(again.d_far, rs[1].runs[k20].d_far);
}
