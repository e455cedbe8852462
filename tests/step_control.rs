//! Protocol step control and Newton on hard networks: the default follows the quasi-static
//! branch where ten whole steps leave it, records count the sub-steps, and the two networks of an
//! independent generator (`tests/data/networks/`) relax fast and count as converged.

use fibernet::model::netjson;
use fibernet::model::network::Network;
use fibernet::run::record::{Provenance, Record};
use fibernet::run::{run_cpu, Precision};
use fibernet::solve::{Method, SolveOptions, Status};

fn newton() -> SolveOptions {
    SolveOptions::default_for::<f64>(Method::Newton)
}

fn record(net: &Network, opts: &SolveOptions) -> Record {
    run_cpu(net, &Provenance::cpu("test", None), opts, Precision::F64)
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

/// The branch suite's case 0: ten whole steps with the predictor end in another minimum
/// (D_far 2.711497e-2) than 20, 40, 80 or 160 steps do (2.713384e-2).
fn example() -> Network {
    Network::build(&fibernet::tools::branch::example_scene()).unwrap()
}

/// The defaults without step control: the plain protocol.
fn plain() -> SolveOptions {
    SolveOptions {
        step_control: false,
        ..newton()
    }
}

/// `net` relaxed by the plain protocol 8x finer: the branch suite's reference.
fn reference(net: &Network) -> Record {
    let fine = Network {
        steps: 8 * net.steps,
        ..net.clone()
    };
    record(&fine, &plain())
}

/// Relaxes `net` with step control, without it, and without it on a protocol 8x finer (the
/// reference); asserts that step control ends at the reference's D_far (to 1e-9) and ten whole
/// steps more than `miss` away from it, so that a control that does nothing fails. Returns the
/// controlled and the whole-step records.
fn follows_the_finer_protocol(what: &str, net: &Network, miss: f64) -> (Record, Record) {
    let reference = reference(net);
    let controlled = record(net, &newton());
    let whole = record(net, &plain());
    assert!(reference.converged && controlled.converged && whole.converged);
    assert!(
        rel(controlled.d_far, reference.d_far) < 1e-9,
        "{what}: step control {:e}, 80 steps {:e}",
        controlled.d_far,
        reference.d_far
    );
    assert!(
        rel(whole.d_far, reference.d_far) > miss,
        "{what}: ten whole steps {:e}, 80 steps {:e}",
        whole.d_far,
        reference.d_far
    );
    (controlled, whole)
}

#[test]
fn step_control_follows_the_branch_that_finer_protocols_follow() {
    // Without it the same ten steps snap elsewhere.
    let (controlled, whole) = follows_the_finer_protocol("the example", &example(), 1e-5);
    let sub = controlled
        .substeps
        .as_ref()
        .expect("substeps with step control");
    assert_eq!(sub.len(), 10);
    assert!(
        sub.iter().all(|&s| s >= 1) && sub.iter().any(|&s| s > 1),
        "{sub:?}"
    );
    assert!(controlled.step_control);
    assert!(whole.substeps.is_none() && !whole.step_control);
    // The check's work is counted: the controlled run spent more iterations.
    let its = |r: &Record| r.iterations.iter().sum::<usize>();
    assert!(its(&controlled) > its(&whole));
}

/// Branch-suite cases where ten whole steps end in another minimum than the plain 80-step
/// protocol, each for another reason (`results/accuracy/branch.md`): case 9 jumps in its first
/// step, from the stress-free state; case 64 in a step whose halves agree with it but do not
/// follow the branch themselves; case 273 slides along a soft mechanism (κ̃ = 1e-6) while the
/// tensions hardly change.
fn suite_case(id: usize) -> Network {
    use fibernet::model::scene::{Model, Scene};
    let s = |r2: f64, dr: f64, p: f64, kappa: f64, model: Model, nd: usize, rest: f64| Scene {
        r2,
        r1: r2 / 2.0,
        dr,
        p,
        kappa,
        model,
        nd,
        rest,
        ..Scene::default()
    };
    let scene = match id {
        9 => Scene {
            seed: 114,
            inner: 3,
            placement: 3,
            annulus: 25,
            ..s(10.0, 0.5, 0.62, 1e-6, Model::M2, 3, 0.93)
        },
        64 => Scene {
            seed: 563,
            inner: 2,
            placement: 1,
            annulus: 45,
            ..s(8.0, 0.1, 0.57, 1e-5, Model::M2, 2, 0.89)
        },
        273 => Scene {
            seed: 886,
            inner: 3,
            placement: 13,
            annulus: 17,
            ..s(6.0, 0.1, 0.65, 1e-6, Model::M1, 3, 0.93)
        },
        266 => Scene {
            seed: 882,
            inner: 15,
            placement: 16,
            annulus: 24,
            ..s(11.0, 0.5, 0.59, 1e-8, Model::M3, 3, 0.84)
        },
        326 => Scene {
            seed: 531,
            inner: 8,
            placement: 25,
            annulus: 25,
            ..s(10.0, 0.5, 0.55, 1e-8, Model::M1, 4, 0.89)
        },
        _ => unreachable!(),
    };
    Network::build(&scene).unwrap()
}

#[test]
fn step_control_follows_the_branch_where_whole_steps_jump_first_slide_or_snap() {
    for id in [9, 64, 273] {
        follows_the_finer_protocol(&format!("case {id}"), &suite_case(id), 1e-6);
    }
}

/// Rule 3 solves a checked step to the check's tolerance and polishes only what stands: where
/// steps are checked and subdivided it ends in rule 2's minimum in fewer iterations. On the
/// creeping network (a near-zero-energy mechanism) any change of path moves D_far along the
/// mechanism: there to the accuracy target, 1e-6 (rule 3 lands 1.5e-7 from rule 2).
#[test]
fn rule_3_ends_where_rule_2_does_in_fewer_iterations() {
    let its = |r: &Record| r.iterations.iter().sum::<usize>();
    for (what, net, tol) in [
        ("case 64", suite_case(64), 1e-9),
        ("hard-dr01-nd10", shared("hard-dr01-nd10.json"), 1e-6),
    ] {
        let r3 = record(
            &net,
            &SolveOptions {
                step_rule: 3,
                ..newton()
            },
        );
        let r2 = record(
            &net,
            &SolveOptions {
                step_rule: 2,
                ..newton()
            },
        );
        assert!(r2.converged && r3.converged, "{what}");
        assert!(
            rel(r3.d_far, r2.d_far) < tol,
            "{what}: rule 3 {:e}, rule 2 {:e}",
            r3.d_far,
            r2.d_far
        );
        assert!(
            its(&r3) < its(&r2),
            "{what}: {} against {}",
            its(&r3),
            its(&r2)
        );
    }
}

/// Rule 4 (the first step in three parts, the quadratic predictor where the branch is smooth)
/// on the two nearly floppy branch-suite cases (κ̃ = 1e-8) where rule 3 settles in a
/// neighbouring minimum: 2.7e-6 and 3.9e-6 of the suite's unit away from the 8x protocol's D_far
/// (case 266 decided in the first step, 326 in the last); rule 4 within 1e-6 of it, the suite's
/// test (unit max(|D_far|, 1e-3 x force scale x R2)).
#[test]
fn rule_4_follows_the_branch_where_rule_3_settles_in_a_neighbouring_minimum() {
    for (id, r2) in [(266, 11.0), (326, 10.0)] {
        let net = suite_case(id);
        let reference = reference(&net);
        let r4 = record(&net, &newton());
        let r3 = record(
            &net,
            &SolveOptions {
                step_rule: 3,
                ..newton()
            },
        );
        assert!(
            reference.converged && r4.converged && r3.converged,
            "case {id}"
        );
        let unit = reference.d_far.abs().max(1e-3 * net.force_scale() * r2);
        let off = |r: &Record| (r.d_far - reference.d_far).abs() / unit;
        assert!(off(&r4) < 1e-6, "case {id}: rule 4 {:e}", off(&r4));
        assert!(off(&r3) > 1e-6, "case {id}: rule 3 {:e}", off(&r3));
        assert_eq!(r4.step_rule, Some(4));
    }
}

fn shared(name: &str) -> Network {
    let path = format!("{}/tests/data/networks/{name}", env!("CARGO_MANIFEST_DIR"));
    netjson::from_json(&std::fs::read_to_string(&path).unwrap()).unwrap()
}

#[test]
fn the_creeping_network_converges_in_a_few_hundred_iterations() {
    // 5,625 Newton iterations (3,797 in step 1) before the creep gate.
    let net = shared("hard-dr01-nd10.json");
    let r = record(&net, &newton());
    assert!(r.converged, "{:?} {:?}", r.status, r.iterations);
    assert!(
        r.iterations[0] <= 380,
        "step 1: {} iterations",
        r.iterations[0]
    );
    let total: usize = r.iterations.iter().sum();
    assert!(total <= 2000, "{total} iterations: {:?}", r.iterations);
    // Within the spread of two other programs (3e-5 relative).
    assert!(rel(r.d_far, 1.36662e-5) < 3e-5, "{:e}", r.d_far);
    assert!(r.usable, "{:?}", r.unusable);
}

#[test]
fn a_step_that_stops_at_the_round_off_floor_does_not_discard_the_realization() {
    // An intermediate step of this network cannot get below 1e-12 of the force scale (its
    // round-off floor lies just above); the final state meets the tolerance.
    let net = shared("hard-dr01-nd1.json");
    let r = record(&net, &newton());
    assert!(r.converged, "{:?} {:?}", r.status, r.iterations);
    assert!(matches!(r.status, Status::Converged | Status::Floor));
    assert!(r.residual <= 1e-12, "{:e}", r.residual);
    assert!(rel(r.d_far, 8.4567e-7) < 7e-4, "{:e}", r.d_far);
    assert!(r.usable, "{:?}", r.unusable);
}
