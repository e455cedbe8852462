//! The hard-case suite on small domains (R2 = 10..12): every method and precision either
//! converges and agrees with the f64 Newton reference within its tolerance, or stops with an
//! explicit status and reason; never NaN, never a panic (see `fibernet::tools::hard`). The full-size
//! suite is `fibernet check-hard --full` (results/accuracy/hard-cases-full.md; this one is
//! results/accuracy/hard-cases-small.md).

use fibernet::tools::hard::{cases, run_case, table, Verdict};

fn check(name: &str) {
    let case = cases(false)
        .into_iter()
        .find(|c| c.name == name)
        .expect("case exists");
    assert!(case.net.is_ok(), "{name}: {:?}", case.net.as_ref().err());
    let rows = run_case(&case, false);
    println!("{}", table(&rows));
    // Newton, the reference, must converge on every small case.
    assert_eq!(rows[0].method, "newton");
    assert_eq!(
        rows[0].verdict,
        Verdict::Agrees,
        "{name}: Newton: {}",
        rows[0].reason
    );
    for r in &rows {
        assert!(
            r.verdict.ok(),
            "{name} {} {}: {} ({})",
            r.method,
            r.precision,
            r.verdict.name(),
            r.reason
        );
        assert!(!r.status.is_empty() && !r.reason.is_empty());
        if r.verdict == Verdict::Agrees {
            assert!(r.d_far.is_finite() && r.residual.is_finite());
        }
    }
}

#[test]
fn kappa_zero_is_floppy_but_terminates() {
    check("kappa0");
}

#[test]
fn kappa_1e_8() {
    check("kappa1e-8");
}

#[test]
fn near_rigidity_threshold() {
    check("p0.45");
}

#[test]
fn isostatic() {
    check("p2/3");
}

#[test]
fn full_lattice() {
    check("p1");
}

#[test]
fn many_dipoles_model_3() {
    check("nd40-model3");
}

#[test]
fn strong_contraction_buckles() {
    check("rest0.5");
}

#[test]
fn dipoles_at_the_clamped_ring() {
    check("r1=r2-2");
}

#[test]
fn json_network_with_a_nearly_zero_bond() {
    check("json-short-bond");
}
