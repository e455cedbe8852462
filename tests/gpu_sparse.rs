//! The device's 2x2-block sparse Cholesky (`gpu::sparse`, `shaders/sparse/factor.wgsl`) against
//! its twin, the CPU Newton's own factorisation (`solve::newton::block` through `Pattern`), in
//! one batch of realizations with different patterns: small varied networks (R2 = 6..10, p 0.55
//! to 1, kappa 0 to 1e-3, models 1-3) at random displacements, and one W network (R2 = 25, p =
//! 0.55, N_d = 20), which on a software adapter takes several dispatches per factorisation.
//!
//! Checked: the factorisation's verdict (positive definite or not) agrees on every realization,
//! at a shift where both factor and at a negative one where neither does; the solves agree
//! norm-wise within 1e-12 of the solution's largest value (the twin does the same operations in
//! the same order, except that a level whose rows a team shares in the solves adds the lanes'
//! partial sums by a tree; a device may fuse multiply-adds). The W network's plans use both
//! kinds of level, a thread per row and teams, in the factorisation and in the solves. A GPU test: with `FIBERNET_REQUIRE_GPU=1` a
//! missing f64 adapter fails.

mod support;
use fibernet::gpu::open_for_test;
use fibernet::gpu::sparse::SparseBatch;
use fibernet::model::energy::Terms;
use fibernet::model::network::Network;
use fibernet::model::scene::{Model, Scene};
use fibernet::solve::newton::{solve_in_place, Factorization, Pattern};
use support::{net, normwise, random};

/// Each network's block pattern and Hessian values at small random displacements (amplitude
/// `amp`, step 1's rest lengths), with its largest diagonal entry.
fn hessians(nets: &[Network], amp: f64) -> Vec<(Terms<f64>, Pattern, Vec<f64>, f64)> {
    nets.iter()
        .enumerate()
        .map(|(m, n)| {
            let t = Terms::<f64>::new(n);
            let pat = Pattern::with_factorization(&t, Factorization::NodeBlockSimplicial);
            let rest = t.rest_at(1, 10);
            let u = random(2 * t.n_nodes, amp, 11 + m as u64);
            let mut vals = Vec::new();
            pat.assemble(&t, &rest, &u, &mut vals);
            let scale = pat.diag_scale(&vals);
            (t, pat, vals, scale)
        })
        .collect()
}

/// Factorises every realization (Hessian at displacements of amplitude `amp`) at shift `rel` x
/// its diagonal scale on the device and on the CPU; checks the verdicts agree and, where both
/// factor, the solves of a random right-hand side. Returns how many factored.
fn check(nets: &[Network], amp: f64, rel: f64) -> usize {
    check_with(nets, amp, rel, None)
}

/// [`check`] with the factorisation's loop budget per dispatch (`SparseBatch::with_budget`).
fn check_with(nets: &[Network], amp: f64, rel: f64, budget: Option<u32>) -> usize {
    let gpu = open_for_test(true).expect("an f64 adapter");
    let hs = hessians(nets, amp);
    let pats: Vec<&Pattern> = hs.iter().map(|h| &h.1).collect();
    let mut dev = SparseBatch::with_budget(&gpu, &pats, budget).expect("the sparse batch");
    if budget.is_some() {
        assert!(dev.factor_dispatches() > 10, "{}", dev.factor_dispatches());
    }
    let vals: Vec<&[f64]> = hs.iter().map(|h| h.2.as_slice()).collect();
    let shifts: Vec<f64> = hs.iter().map(|h| rel * h.3).collect();
    dev.set_values(&vals);
    let ok = dev.factor(&shifts).expect("the device factorises");
    let rhs: Vec<Vec<f64>> = hs
        .iter()
        .enumerate()
        .map(|(m, h)| random(h.1.n(), 1.0, 100 + m as u64))
        .collect();
    let rhs_refs: Vec<&[f64]> = rhs.iter().map(|v| v.as_slice()).collect();
    let solved = dev.solve(&rhs_refs).expect("the device solves");
    let mut factored = 0;
    for (m, h) in hs.iter().enumerate() {
        let mut f = h.1.new_factor().expect("symbolic");
        let mut work = Vec::new();
        let cpu_ok = h.1.factor_into(&h.2, shifts[m], &mut work, &mut f);
        assert_eq!(
            ok[m], cpu_ok,
            "realization {m}: device {} CPU {cpu_ok}",
            ok[m]
        );
        if cpu_ok {
            factored += 1;
            let mut x = rhs[m].clone();
            solve_in_place(&mut f, &mut x);
            let e = normwise(&solved[m], &x);
            assert!(e <= 1e-12, "realization {m}: solve differs by {e:e}");
        }
    }
    factored
}

/// The small varied networks and W, with their terms and block patterns.
fn varied_and_w() -> (Vec<Network>, Vec<Terms<f64>>, Vec<Pattern>) {
    let mut nets = small_varied();
    nets.push(Network::build(&Scene::default()).expect("W builds"));
    let ts: Vec<Terms<f64>> = nets.iter().map(Terms::new).collect();
    let pats = ts
        .iter()
        .map(|t| Pattern::with_factorization(t, Factorization::NodeBlockSimplicial))
        .collect();
    (nets, ts, pats)
}

/// A batch of `pats`'s slot images with their terms `ts` (assembly and evaluation on the
/// device).
fn assembling_batch<'g>(
    gpu: &'g fibernet::gpu::Gpu,
    ts: &[Terms<f64>],
    pats: &[Pattern],
) -> SparseBatch<'g> {
    use fibernet::gpu::sparse::SlotImage;
    let images: Vec<SlotImage> = pats
        .iter()
        .zip(ts)
        .map(|(p, t)| SlotImage::with_assembly(p, t, gpu.wg).expect("a block pattern"))
        .collect();
    SparseBatch::of_images(gpu, &images, None).expect("the sparse batch")
}

fn small_varied() -> Vec<Network> {
    vec![
        net(6.0, 0.55, 1e-6, Model::M1, 1, 1),
        net(8.0, 0.6, 0.0, Model::M2, 2, 2),
        net(8.0, 1.0, 1e-3, Model::M3, 3, 3),
        net(10.0, 0.55, 1e-4, Model::M1, 4, 4),
        net(10.0, 0.65, 0.0, Model::M3, 2, 5),
    ]
}

#[test]
fn sparse_factor_and_solve_match_the_cpu_factor_on_small_varied_networks() {
    let nets = small_varied();
    // At the reference state the Hessian is positive semidefinite: a small shift factors it.
    assert_eq!(
        check(&nets, 0.0, 1e-3),
        nets.len(),
        "every shifted Hessian factors"
    );
    // Displaced, some are indefinite at a tiny shift: the verdicts must still agree.
    let displaced = check(&nets, 0.05, 1e-9);
    assert!(displaced < nets.len(), "{displaced}");
    // Far below zero no Hessian is positive definite: both sides refuse every one.
    assert_eq!(check(&nets, 0.0, -2.0), 0);
}

#[test]
fn sparse_factor_and_solve_match_the_cpu_factor_on_a_w_network() {
    let w = Network::build(&Scene::default()).expect("W builds");
    let nets = vec![w, net(6.0, 0.55, 0.0, Model::M2, 1, 7)];
    // What the adapter runs for W: levels of a thread per row and levels of teams.
    let gpu = open_for_test(true).expect("an f64 adapter");
    let im = hessians(&nets[..1], 0.0)[0]
        .1
        .block_image()
        .expect("W's image");
    let (factor, solve) = (im.level_plan(gpu.wg), im.solve_plan(gpu.wg));
    for teams in [&factor.team, &solve.forward, &solve.backward] {
        assert!(
            teams.contains(&1) && teams.iter().any(|&t| t > 1),
            "{teams:?}"
        );
    }
    assert_eq!(check(&nets, 0.0, 1e-6), 2);
}

#[test]
fn a_factorisation_split_over_many_dispatches_resumes_where_it_stopped() {
    // A budget of 300 loop iterations per dispatch: every factorisation stops at a level
    // boundary and resumes dozens of times (on any adapter), the refusals included.
    let nets = small_varied();
    assert_eq!(check_with(&nets, 0.0, 1e-3, Some(300)), nets.len());
    assert_eq!(check_with(&nets, 0.0, -2.0, Some(300)), 0);
}

/// Batches made one after another on one adapter (`--gpu-no-refill`) share the sparse kernels it
/// compiled for their loop budget: one set per budget, however many batches.
#[test]
fn batches_on_one_adapter_share_its_compiled_sparse_kernels() {
    let gpu = open_for_test(true).expect("an f64 adapter");
    let nets = small_varied();
    let hs = hessians(&nets[..2], 0.0);
    let pats: Vec<&Pattern> = hs.iter().map(|h| &h.1).collect();
    assert_eq!(gpu.sparse_kernels_compiled(), 0);
    for budget in [None, None, Some(300), None, Some(300)] {
        SparseBatch::with_budget(&gpu, &pats, budget).expect("the sparse batch");
    }
    assert_eq!(gpu.sparse_kernels_compiled(), 2);
}

/// The Hessian assembled on the device (`sparse_assemble`) against its twin, the CPU's
/// `Pattern::assemble`, at random displacements and three ramp fractions, in one batch of
/// different networks (the small varied ones and W): every stored value within 1e-12 of the
/// largest norm-wise (the same entries summed in the same order; a device may fuse
/// multiply-adds), the diagonal scale likewise. Then a factorisation whose shift is a multiple of
/// that scale, in the same submission as the assembly, gives the CPU's verdicts at the CPU's
/// shift (rel x its own scale) and, where both factor, its solves within 1e-12.
#[test]
fn the_hessian_assembled_on_the_device_matches_the_cpus() {
    let gpu = open_for_test(true).expect("an f64 adapter");
    let (nets, ts, pats) = varied_and_w();
    let mut dev = assembling_batch(&gpu, &ts, &pats);
    let (mut worst_v, mut worst_x) = (0.0f64, 0.0f64);
    for (round, (frac, amp)) in [(0.0, 0.0), (0.37, 0.02), (1.0, 0.05)]
        .into_iter()
        .enumerate()
    {
        let us: Vec<Vec<f64>> = ts
            .iter()
            .enumerate()
            .map(|(m, t)| random(2 * t.n_nodes, amp, 40 + 7 * round as u64 + m as u64))
            .collect();
        for (m, u) in us.iter().enumerate() {
            dev.set_state(m, u, frac);
        }
        // The assembly alone: values and scales read back.
        dev.assemble();
        let mut cpu = Vec::new();
        for (m, ((t, p), u)) in ts.iter().zip(&pats).zip(&us).enumerate() {
            let mut vals = Vec::new();
            p.assemble(t, &t.rest_at_fraction(frac), u, &mut vals);
            let (dv, ds) = dev.values_of(m).expect("read back");
            let e = normwise(&dv, &vals);
            assert!(
                e <= 1e-12,
                "frac {frac}, realization {m}: values differ by {e:e}"
            );
            worst_v = worst_v.max(e);
            let h = p.diag_scale(&vals);
            assert!(
                (ds - h).abs() <= 1e-12 * h,
                "realization {m}: scale {ds} against {h}"
            );
            cpu.push((vals, h));
        }
        // Assembly and a scaled factorisation in one submission, then solves.
        for (m, u) in us.iter().enumerate() {
            dev.set_state(m, u, frac);
        }
        let rel = 1e-6;
        let ok = dev
            .factor_some_scaled(&vec![Some(rel); nets.len()])
            .expect("the device factorises");
        let rhs: Vec<Vec<f64>> = pats
            .iter()
            .enumerate()
            .map(|(m, p)| random(p.n(), 1.0, 90 + m as u64))
            .collect();
        let refs: Vec<Option<&[f64]>> = rhs.iter().map(|v| Some(v.as_slice())).collect();
        let solved = dev.solve_some(&refs).expect("the device solves");
        for (m, (p, (vals, h))) in pats.iter().zip(&cpu).enumerate() {
            let mut f = p.new_factor().expect("symbolic");
            let cpu_ok = p.factor_into(vals, rel * h, &mut Vec::new(), &mut f);
            assert_eq!(ok[m], Some(cpu_ok), "frac {frac}, realization {m}");
            if cpu_ok {
                let mut x = rhs[m].clone();
                solve_in_place(&mut f, &mut x);
                let e = normwise(solved[m].as_ref().expect("solved"), &x);
                assert!(
                    e <= 1e-12,
                    "frac {frac}, realization {m}: solve differs by {e:e}"
                );
                worst_x = worst_x.max(e);
            }
        }
    }
    eprintln!("largest differences: values {worst_v:e}, solves {worst_x:e}");
}

/// The trial points' energy and forces evaluated on the device (`sparse_eval`, in the round
/// that solves for the step) against their twin, `Problem::eval` on the CPU at the same point
/// (the base plus the device's solution scattered to the free DOFs) and the rest lengths of the
/// state's ramp fraction: in one batch of the small varied networks and W, at the state's
/// displacements and at a base of the host's, at two fractions. The forces within 1e-13 of
/// their largest norm-wise (each term's arithmetic and each node's order of sums are the CPU's;
/// a device may fuse multiply-adds), the energy within 1e-12 relative (the device sums the
/// terms by a workgroup's partial sums, the CPU one after another). A slot asked for no
/// evaluation gets none.
#[test]
fn the_trial_points_evaluated_on_the_device_match_the_cpus() {
    use fibernet::solve::newton::EvalBase;
    use fibernet::solve::Problem;
    let gpu = open_for_test(true).expect("an f64 adapter");
    let (nets, ts, pats) = varied_and_w();
    let mut dev = assembling_batch(&gpu, &ts, &pats);
    let (mut worst_f, mut worst_e) = (0.0f64, 0.0f64);
    for (round, (frac, amp)) in [(0.3, 0.02), (1.0, 0.05)].into_iter().enumerate() {
        let seed = |m: usize, k: u64| 60 + 11 * round as u64 + 3 * m as u64 + k;
        let us: Vec<Vec<f64>> = ts
            .iter()
            .enumerate()
            .map(|(m, t)| random(2 * t.n_nodes, amp, seed(m, 0)))
            .collect();
        for (m, u) in us.iter().enumerate() {
            dev.set_state(m, u, frac);
        }
        let rhs: Vec<Vec<f64>> = pats
            .iter()
            .enumerate()
            .map(|(m, p)| random(p.n(), 0.01, seed(m, 1)))
            .collect();
        // Realization m: at the state (m even), at a base of the host's (m odd, but the last),
        // none (the last).
        let bases: Vec<Option<EvalBase>> = ts
            .iter()
            .enumerate()
            .map(|(m, t)| match m {
                _ if m + 1 == ts.len() && round == 0 => None,
                _ if m % 2 == 0 => Some(EvalBase::State),
                _ => Some(EvalBase::At(random(2 * t.n_nodes, amp, seed(m, 2)))),
            })
            .collect();
        let shifts = vec![Some(1.0); nets.len()];
        let refs: Vec<Option<&[f64]>> = rhs.iter().map(|v| Some(v.as_slice())).collect();
        let at: Vec<Option<&EvalBase>> = bases.iter().map(Option::as_ref).collect();
        let r = dev
            .round_eval(&shifts, &refs, &at, true)
            .expect("the device factorises, solves and evaluates");
        for (m, ((t, p), base)) in ts.iter().zip(&pats).zip(&bases).enumerate() {
            assert_eq!(r.verdicts[m], Some(true), "realization {m} factors");
            let Some(base) = base else {
                assert!(r.evaluated[m].is_none(), "realization {m}: not asked");
                continue;
            };
            let ev = r.evaluated[m].as_ref().expect("evaluated");
            let mut x = match base {
                EvalBase::State => us[m].clone(),
                EvalBase::At(b) => b.clone(),
            };
            let mut d = vec![0.0; x.len()];
            p.scatter(r.solved[m].as_ref().expect("solved"), &mut d);
            x.iter_mut().zip(&d).for_each(|(x, d)| *x += d);
            let rest = t.rest_at_fraction(frac);
            let prob = Problem {
                terms: t,
                rest: &rest,
                scale: 1.0,
            };
            let mut f = vec![0.0; x.len()];
            let e = prob.eval(&x, &mut f).total();
            let mut free = Vec::new();
            p.gather(&f, &mut free);
            let ef = normwise(&ev.forces, &free);
            let ee = (ev.energy - e).abs() / e.abs();
            assert!(
                ef <= 1e-13,
                "frac {frac}, realization {m}: forces differ by {ef:e}"
            );
            assert!(
                ee <= 1e-12,
                "frac {frac}, realization {m}: energy {} against {e}",
                ev.energy
            );
            (worst_f, worst_e) = (worst_f.max(ef), worst_e.max(ee));
        }
        // The evaluation's scratch shares L's room: a solve with the same factor after the
        // evaluation gives the same solution, bit for bit.
        let none = vec![None; nets.len()];
        let again = dev
            .round_eval(&none, &refs, &vec![None; nets.len()], true)
            .expect("the device solves again");
        for m in 0..nets.len() {
            assert!(
                again.solved[m] == r.solved[m],
                "frac {frac}, realization {m}: the solve after the evaluation differs"
            );
        }
    }
    eprintln!("largest differences: forces {worst_f:e}, energy {worst_e:e} relative");
}
