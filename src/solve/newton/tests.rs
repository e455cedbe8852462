//! Newton's unit tests: the curved step, chord steps, convergence to round-off against CG.

use super::*;
use crate::model::energy::Terms;
use crate::model::network::Network;
use crate::model::scene::Scene;
use crate::solve::{Method, Status, Stop};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub(super) fn small(kappa: f64) -> Network {
    let s = Scene {
        r2: 8.0,
        r1: 4.0,
        p: 0.8,
        kappa,
        nd: 2,
        ..Scene::default()
    };
    Network::build(&s).unwrap()
}

pub(super) fn random(n: usize, amp: f64, seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n).map(|_| amp * (rng.random::<f64>() - 0.5)).collect()
}

/// Newton under `params` from the reference state of `p`, stepped until its residual is at most
/// 1e-12 or `cap` iterations are done (every step must make progress).
fn stepped<'a>(
    p: &Problem<f64>,
    pat: &'a Pattern,
    params: NewtonParams,
    cap: usize,
) -> NewtonState<'a, f64> {
    let mut m = NewtonState::init(p, pat, vec![0.0; 2 * p.terms.n_nodes], params);
    while p.residual(m.forces()) > 1e-12 && m.iter < cap {
        assert!(
            m.step(p),
            "stopped at residual {:e}",
            p.residual(m.forces())
        );
    }
    m
}

/// Chord steps (the last factor reused after a full step that contracted enough) are
/// taken, save factorisations per iteration and land in Newton's minimum.
#[test]
fn chord_steps_reuse_the_factor_and_find_the_same_minimum() {
    let net = small(1e-4);
    let t = Terms::<f64>::new(&net);
    let rest = t.rest_at(1, net.steps);
    let p = Problem {
        terms: &t,
        rest: &rest,
        scale: net.force_scale(),
    };
    let pat = Pattern::new(&t);
    let run = |chord: f64| {
        let params = NewtonParams {
            chord,
            ..NewtonParams::default()
        };
        let m = stepped(&p, &pat, params, 500);
        (m.iter, m.factorizations, m.chords, m.u.clone())
    };
    let (it, fac, none, u) = run(0.0);
    let (it_c, fac_c, chords, u_c) = run(0.5);
    assert_eq!(none, 0);
    assert!(chords > 0, "no chord step");
    assert!(
        fac_c < it_c,
        "{fac_c} factorisations in {it_c} iterations with {chords} chord steps ({fac} without)"
    );
    let d = u
        .iter()
        .zip(&u_c)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(d <= 1e-9, "minima {d:e} apart");
    eprintln!(
        "iterations {it} and {it_c} with {chords} chord steps; factorisations {fac} and {fac_c}"
    );
}

#[test]
fn curved_step_is_taken_and_finds_the_same_minimum() {
    // Bending-held network (p = 0.55, kappa = 1e-6): the regime the correction is for.
    let s = Scene {
        r2: 10.0,
        r1: 5.0,
        nd: 3,
        ..Scene::default()
    };
    let net = Network::build(&s).unwrap();
    let t = Terms::<f64>::new(&net);
    // The whole contraction in one step: far from the minimum, strongly nonlinear.
    let rest = t.rest_at(net.steps, net.steps);
    let p = Problem {
        terms: &t,
        rest: &rest,
        scale: net.force_scale(),
    };
    let pat = Pattern::new(&t);
    let run = |params: NewtonParams| {
        let m = stepped(&p, &pat, params, 5000);
        (m.iter, m.curved, m.u.clone())
    };
    let (it_c, curved, u_c) = run(NewtonParams::default());
    let (it_p, none, u_p) = run(NewtonParams {
        correction_shift: 0.0,
        ..NewtonParams::default()
    });
    assert!(curved > 0, "the curved step was never taken");
    assert_eq!(none, 0);
    let dc = crate::model::observe::observe(&net, &t, &u_c).d_far;
    let dp = crate::model::observe::observe(&net, &t, &u_p).d_far;
    assert!(
        (dc - dp).abs() <= 1e-8 * dp.abs(),
        "curved {dc:e} ({it_c} its) plain {dp:e} ({it_p} its)"
    );
    eprintln!("iterations: curved {it_c} ({curved} curved steps), plain {it_p}");
}

#[test]
fn newton_converges_to_round_off_and_agrees_with_cg() {
    let net = small(1e-4);
    let mut newton = SolveOptions::default_for::<f64>(Method::Newton);
    newton.stop = Stop::Force(1e-12);
    let rn = crate::solve::relax::<f64>(&net, &newton);
    assert!(rn.converged(), "{:?}", rn.steps);
    assert!(rn.steps.iter().all(|s| s.residual <= 1e-12));
    let mut cg = SolveOptions::default_for::<f64>(Method::Cg);
    cg.stop = Stop::Force(1e-11);
    let rc = crate::solve::relax::<f64>(&net, &cg);
    assert!(rc.converged());
    let t = Terms::<f64>::new(&net);
    let on = crate::model::observe::observe(&net, &t, &rn.u);
    let oc = crate::model::observe::observe(&net, &t, &rc.u);
    let rel = (on.d_far - oc.d_far).abs() / on.d_far.abs();
    assert!(
        rel < 1e-6,
        "newton {} cg {} rel {rel:e}",
        on.d_far,
        oc.d_far
    );
    // The first-order error estimate of the CG answer predicts the measured difference.
    let est = d_far_correction(&net, &t, &rc.u).unwrap();
    let meas = on.d_far - oc.d_far;
    assert!(
        (est - meas).abs() <= 0.2 * meas.abs() + 1e-12 * on.d_far.abs(),
        "estimate {est:e} measured {meas:e}"
    );
    let _ = Status::Converged;
}
