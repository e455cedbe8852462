//! The tangent predictor and the basin rule on small cases (R2 = 10): the predictor lands in the
//! same minimum as plain Newton and as a four times finer protocol, with fewer iterations; the
//! basin rule puts rounding-level differences in one minimum although zero-energy mechanisms move
//! positions.

use fibernet::model::energy::Terms;
use fibernet::model::network::Network;
use fibernet::model::observe::observe;
use fibernet::model::scene::Scene;
use fibernet::solve::basin::{compare, BASIN_DT};
use fibernet::solve::newton::{solve_in_place, Factorization, Pattern};
use fibernet::solve::{relax_from, Method, Presolve, SolveOptions, Start, Stop};

fn scene(placement: u64, steps: u32) -> Scene {
    Scene {
        r2: 10.0,
        r1: 5.0,
        nd: 4,
        placement,
        steps,
        ..Scene::default()
    }
}

struct Solved {
    u: Vec<f64>,
    d_far: f64,
    iterations: usize,
    presolve_iterations: usize,
}

fn solve(s: &Scene, predictor: bool, start: Option<Vec<f64>>) -> Solved {
    let mut opts = SolveOptions::default_for::<f64>(Method::Newton);
    opts.stop = Stop::Force(1e-12);
    opts.predictor = predictor;
    solve_with(s, &opts, start)
}

fn solve_with(s: &Scene, opts: &SolveOptions, start: Option<Vec<f64>>) -> Solved {
    let net = Network::build(s).unwrap();
    let terms = Terms::<f64>::new(&net);
    let start = start.map_or(Start::Reference, |u| Start::At {
        step: 1,
        u,
        prev: None,
    });
    let r = relax_from(&net, &terms, opts, start, &mut |_, _| {});
    assert!(r.converged());
    Solved {
        d_far: observe(&net, &terms, &r.u).d_far,
        iterations: r.steps.iter().map(|s| s.iterations).sum(),
        presolve_iterations: r.steps.iter().map(|s| s.presolve_iterations).sum(),
        u: r.u,
    }
}

#[test]
fn every_factorisation_solves_the_same_system_and_finds_the_same_minimum() {
    let s = scene(1, 10);
    let net = Network::build(&s).unwrap();
    let terms = Terms::<f64>::new(&net);
    let plain = solve(&s, false, None);
    let rest = terms.rest_at(net.steps, net.steps);
    // A well-conditioned system (H + 1e-3 h I) at the minimum, solved by every variant. The
    // node-block variants number the degrees of freedom in their elimination order and store
    // the other triangle, so each assembles its own values and the solutions are compared as
    // all-node vectors.
    let b_full: Vec<f64> = (0..2 * net.nodes.len())
        .map(|i| ((i * 37) % 11) as f64 - 5.0)
        .collect();
    let solve_by = |pat: &Pattern| {
        let mut vals = Vec::new();
        pat.assemble(&terms, &rest, &plain.u, &mut vals);
        let mu = 1e-3 * pat.diag_scale(&vals);
        let mut work = Vec::new();
        let mut x = Vec::new();
        pat.gather(&b_full, &mut x);
        solve_in_place(&mut pat.factor(&vals, mu, &mut work).unwrap(), &mut x);
        let mut full = vec![0.0; b_full.len()];
        pat.scatter(&x, &mut full);
        full
    };
    let auto = Pattern::with_factorization(&terms, Factorization::Auto);
    let x_auto = solve_by(&auto);
    let norm = x_auto.iter().map(|v| v * v).sum::<f64>().sqrt();
    for kind in Factorization::ALL {
        let pat = Pattern::with_factorization(&terms, kind);
        assert_eq!(
            pat.nnz(),
            auto.nnz(),
            "{kind:?}: the pattern does not depend on it"
        );
        let x = solve_by(&pat);
        let diff = x
            .iter()
            .zip(&x_auto)
            .map(|(p, q)| (p - q) * (p - q))
            .sum::<f64>()
            .sqrt();
        assert!(
            diff < 1e-10 * norm,
            "{kind:?}: solutions differ by {}",
            diff / norm
        );
        // The whole protocol lands in the same minimum.
        let opts = SolveOptions {
            factorization: kind,
            ..SolveOptions::default_for::<f64>(Method::Newton)
        };
        let r = solve_with(&s, &opts, None);
        let c = compare(
            &terms,
            net.force_scale(),
            &r.u,
            &plain.u,
            r.d_far,
            plain.d_far,
        );
        assert!(c.same && c.rel_d_far < 1e-9, "{kind:?}: {c:?}");
    }
}

#[test]
fn presolve_then_newton_lands_in_newtons_minimum_with_fewer_newton_iterations() {
    let (mut hybrid_newton, mut plain_newton) = (0, 0);
    for placement in 0..3 {
        let s = scene(placement, 10);
        let net = Network::build(&s).unwrap();
        let terms = Terms::<f64>::new(&net);
        let plain = solve(&s, false, None);
        for method in [Method::Fire, Method::Cg] {
            let opts = SolveOptions {
                presolve: Some(Presolve {
                    method,
                    stop: Stop::Force(1e-4),
                }),
                ..SolveOptions::default_for::<f64>(Method::Newton)
            };
            let h = solve_with(&s, &opts, None);
            let c = compare(
                &terms,
                net.force_scale(),
                &h.u,
                &plain.u,
                h.d_far,
                plain.d_far,
            );
            assert!(
                c.same && c.rel_d_far < 1e-9,
                "{method:?} placement {placement}: {c:?}"
            );
            assert!(h.presolve_iterations > 0, "the loose stage ran");
            hybrid_newton += h.iterations;
            plain_newton += plain.iterations;
        }
    }
    assert!(
        hybrid_newton < plain_newton,
        "Newton after the loose stage: {hybrid_newton} iterations against {plain_newton}"
    );
}

#[test]
fn presolve_parses_and_refuses_with_the_allowed_values() {
    let p = Presolve::parse("fire:force:1e-4").unwrap();
    assert_eq!(p.method, Method::Fire);
    assert_eq!(p.stop, Stop::Force(1e-4));
    assert_eq!(Presolve::parse(&p.describe()).unwrap(), p);
    let e = Presolve::parse("newton:force:1e-4").unwrap_err();
    assert!(e.contains("fire and cg"), "{e}");
    assert!(Presolve::parse("fire").is_err());
    assert!(Presolve::parse("cg:force:-1").is_err());
}

#[test]
fn predictor_lands_in_the_same_minimum_with_fewer_iterations() {
    let (mut with, mut without) = (0, 0);
    for placement in 0..4 {
        let s = scene(placement, 10);
        let net = Network::build(&s).unwrap();
        let terms = Terms::<f64>::new(&net);
        let scale = net.force_scale();
        let plain = solve(&s, false, None);
        let pred = solve(&s, true, None);
        // The finer protocol ends at the same rest lengths: its states compare directly.
        let fine = solve(&scene(placement, 40), true, None);
        for other in [&pred, &fine] {
            let c = compare(&terms, scale, &other.u, &plain.u, other.d_far, plain.d_far);
            assert!(c.same, "placement {placement}: {c:?}");
            assert!(c.rel_d_far < 1e-9, "placement {placement}: {c:?}");
        }
        with += pred.iterations;
        without += plain.iterations;
    }
    assert!(
        2 * with < without,
        "predictor {with} iterations against {without}"
    );
}

#[test]
fn basin_rule_sees_through_zero_energy_mechanisms() {
    let s = scene(2, 10);
    let net = Network::build(&s).unwrap();
    let terms = Terms::<f64>::new(&net);
    let fixed = net.fixed_mask();
    let plain = solve(&s, false, None);
    // A start perturbed by 1e-13 on the free nodes: the same minimum by tensions and D_far.
    let u0: Vec<f64> = (0..2 * net.nodes.len())
        .map(|q| {
            if fixed[q / 2] {
                0.0
            } else {
                1e-13 * (((q * 7919) % 13) as f64 - 6.0)
            }
        })
        .collect();
    let pert = solve(&s, false, Some(u0));
    let c = compare(
        &terms,
        net.force_scale(),
        &pert.u,
        &plain.u,
        pert.d_far,
        plain.d_far,
    );
    assert!(c.same && c.max_dt < 1e-3 * BASIN_DT, "{c:?}");
    // A state off the minimum by a tension change above the bound is another state.
    let mut moved = plain.u.clone();
    let d = &net.dipoles[0];
    let o = d.outer[0] as usize;
    moved[2 * o] += 1e-3;
    let c = compare(
        &terms,
        net.force_scale(),
        &moved,
        &plain.u,
        plain.d_far,
        plain.d_far,
    );
    assert!(!c.same, "{c:?}");
}
