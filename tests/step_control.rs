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

#[test]
fn step_control_follows_the_branch_that_finer_protocols_follow() {
    let net = example();
    let fine = Network {
        steps: 8 * net.steps,
        ..net.clone()
    };
    let plain = SolveOptions {
        step_control: false,
        ..newton()
    };
    let reference = record(&fine, &plain);
    let controlled = record(&net, &newton());
    let whole = record(&net, &plain);
    assert!(reference.converged && controlled.converged && whole.converged);
    assert!(
        rel(controlled.d_far, reference.d_far) < 1e-9,
        "step control {:e}, 80 steps {:e}",
        controlled.d_far,
        reference.d_far
    );
    // Without it the same ten steps snap elsewhere: the test would catch a control that does
    // nothing.
    assert!(
        rel(whole.d_far, reference.d_far) > 1e-5,
        "ten whole steps {:e}, 80 steps {:e}",
        whole.d_far,
        reference.d_far
    );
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
