//! Newton on the device (`gpu::newton`: the CPU Newton's iteration with the band kernels doing
//! its linear algebra for the whole batch) against CPU Newton (faer's sparse Cholesky) on 16
//! small varied realizations in one batch: R2 = 6..9, p = 0.5 to 1 (floppy parts and nodes
//! without bonds at low p), kappa 0 to 1e-3, models 1-3, N_d 1-2, the default protocol (tangent
//! predictor, step control, force 1e-12). Every realization must end in the CPU's minimum: bond
//! tensions within 1e-9 of the force scale, D_far within 1e-9 relative to |D_far|, converged.
//! Where |D_far| is below 1e-3 of the force scale times R2 (the branch suite's unit: networks
//! that transmit nothing, whose D_far is round-off of its own) the difference must stay below
//! 1e-8 of that unit: the floppy kappa = 0 realization's D_far (about 5e-12) moves by 2e-12 with
//! the rounding of the factorisation (the CPU's 2x2-block Cholesky against the device's band).
//!
//! The same with the device's sparse factor (`gpu::newton_sparse`, the CPU Newton's own
//! 2x2-block Cholesky on the device): the same minimum, the CPU's Newton iterations on at least
//! 12 of the 16 and within 2 % in all (rounding steers a floppy network's path slightly).
//!
//! Refill: realizations that pass through fewer slots than they are (a slot takes the next one
//! when its own finishes) end exactly where they end in a batch of their own.
//!
//! A GPU test: with `FIBERNET_REQUIRE_GPU=1` a missing f64 adapter fails.

use fibernet::gpu::newton::relax_newton_on;
use fibernet::gpu::newton_sparse::relax_newton_sparse;
use fibernet::gpu::{open_for_test, DeviceFactor, GpuOptions};
use fibernet::model::energy::Terms;
use fibernet::model::network::Network;
use fibernet::model::observe::observe;
use fibernet::model::scene::{Model, Scene};
use fibernet::solve::basin::{max_tension_difference, tensions};
use fibernet::solve::{relax_terms, Method, Relaxed, SolveOptions};

/// `run_records`'s jobs: each network with the provenance of a lattice built on the CPU.
fn lattice_jobs(nets: Vec<Network>) -> Vec<(Network, fibernet::run::record::Provenance)> {
    nets.into_iter()
        .map(|n| (n, fibernet::run::record::Provenance::cpu("lattice", None)))
        .collect()
}

fn cases() -> Vec<Network> {
    let ps = [0.5, 0.55, 0.6, 0.7, 0.8, 1.0, 0.58, 0.65];
    let kappas = [0.0, 1e-6, 1e-4, 1e-3];
    let models = [Model::M1, Model::M2, Model::M3];
    (0..16)
        .map(|i| {
            let r2 = 6.0 + (i % 4) as f64;
            Network::build(&Scene {
                r2,
                r1: 3.0,
                p: ps[i % ps.len()],
                kappa: kappas[(i / 2) % kappas.len()],
                model: models[i % 3],
                nd: 1 + i % 2,
                seed: i as u64,
                placement: (i / 4) as u64,
                ..Scene::default()
            })
            .expect("scene builds")
        })
        .collect()
}

/// Every device result `dev[i]` ends in CPU Newton's minimum of `nets[i]` (the module's
/// tolerances).
fn assert_in_cpu_minimum(nets: &[Network], dev: &[Relaxed<f64>], opts: &SolveOptions) {
    let mut worst = (0.0f64, 0.0f64);
    for (i, (net, d)) in nets.iter().zip(dev).enumerate() {
        let t = Terms::<f64>::new(net);
        let cpu = relax_terms::<f64>(net, &t, opts);
        let dt = max_tension_difference(
            &tensions(&t, &cpu.u),
            &tensions(&t, &d.u),
            net.force_scale(),
        );
        let (a, b) = (observe(net, &t, &cpu.u), observe(net, &t, &d.u));
        // Relative to |D_far|, floored at the branch suite's unit: a floppy network without
        // tension (p = 0.5, kappa = 0) has D_far about 1e-11, round-off of its own.
        let r2 = net
            .nodes
            .iter()
            .map(|p| p[0].hypot(p[1]))
            .fold(0.0, f64::max);
        let unit = 1e-3 * net.force_scale() * r2;
        let tiny = a.d_far.abs() < unit;
        let dd = (a.d_far - b.d_far).abs() / a.d_far.abs().max(unit);
        worst = (worst.0.max(dt), worst.1.max(dd));
        eprintln!(
            "realization {i}: D_far cpu {:.6e} device {:.6e}, tensions {dt:.1e}, D_far {dd:.1e}, residual {:.1e}",
            a.d_far, b.d_far, b.residual
        );
        assert!(
            d.converged(),
            "realization {i}: device Newton did not converge"
        );
        assert!(dt < 1e-9, "realization {i}: tensions differ by {dt:e}");
        let tol = if tiny { 1e-8 } else { 1e-9 };
        assert!(dd < tol, "realization {i}: D_far differs by {dd:e}");
    }
    eprintln!(
        "worst tension difference {:.1e}, worst D_far difference {:.1e}",
        worst.0, worst.1
    );
}

#[test]
fn device_newton_lands_in_cpu_newtons_minimum() {
    let gpu = open_for_test(true).expect("an f64 adapter");
    let nets = cases();
    let opts = SolveOptions::default_for::<f64>(Method::Newton);
    let refs: Vec<&Network> = nets.iter().collect();
    let (dev, stats) = relax_newton_on(&gpu, &refs, &opts).expect("device Newton");
    eprintln!("{stats:?}");
    assert!(stats.rounds > 0 && stats.factorizations > 0);
    assert_in_cpu_minimum(&nets, &dev, &opts);
}

#[test]
fn device_newton_on_the_sparse_factor_lands_in_cpu_newtons_minimum() {
    // The same 16 realizations, through 6 refilled slots.
    let gpu = open_for_test(true).expect("an f64 adapter");
    let nets = cases();
    let opts = SolveOptions::default_for::<f64>(Method::Newton);
    let refs: Vec<&Network> = nets.iter().collect();
    let gopts = GpuOptions {
        slots: Some(6),
        ..GpuOptions::default()
    };
    let (out, stats) = relax_newton_sparse(&gpu, &refs, &opts, &gopts);
    eprintln!("{stats:?}");
    assert!(out.error.is_none(), "{:?}", out.error);
    assert!(stats.rounds > 0 && stats.factorizations > 0 && stats.solves > 0);
    // Every live slot has one request a round; the slot-rounds count the room.
    assert_eq!(stats.slot_rounds, 6 * stats.rounds);
    assert_eq!(out.passes.iter().sum::<u64>(), stats.requests);
    // A Newton step's factorisation and solve go as one request.
    assert!(stats.requests < stats.factorizations + stats.solves);
    let dev: Vec<Relaxed<f64>> = out
        .results
        .into_iter()
        .map(|r| r.expect("every realization ran"))
        .collect();
    // Most trial points are evaluated on the device, in the request that solves for them
    // (the full steps' and the curves' first; the rest, and the protocol's own, on the host).
    let evals: usize = dev
        .iter()
        .flat_map(|r| &r.steps)
        .map(|s| s.force_evals)
        .sum();
    eprintln!(
        "evaluations: {} of {evals} on the device",
        stats.evaluations
    );
    assert!(
        2 * stats.evaluations as usize > evals,
        "{} of {evals} evaluations on the device",
        stats.evaluations
    );
    assert_in_cpu_minimum(&nets, &dev, &opts);
    // The CPU's own factorisation on the device: the CPU's Newton iterations, but for rounding
    // (a device may fuse multiply-adds) that can steer a floppy network's path slightly.
    let its = |r: &Relaxed<f64>| r.steps.iter().map(|s| s.iterations).sum::<usize>();
    let (mut same, mut d_its, mut c_its) = (0, 0, 0);
    for (net, d) in nets.iter().zip(&dev) {
        let cpu = relax_terms::<f64>(net, &Terms::new(net), &opts);
        same += usize::from(its(d) == its(&cpu));
        d_its += its(d);
        c_its += its(&cpu);
    }
    eprintln!("iterations: device {d_its}, CPU {c_its}; equal on {same} of 16");
    assert!(same >= 12, "equal iterations on {same} of 16");
    assert!(
        d_its.abs_diff(c_its) * 50 <= c_its,
        "{d_its} against {c_its}"
    );
}

/// The sparse factor's device Newton on a device that fails mid-protocol. In batches
/// (`refill: false`) the batch ends with the failure at once (every worker joined: the call
/// returns), the batch that had finished keeps its results and the failed one gives none.
/// Through refilled slots the run ends likewise, and what came back is what the healthy run
/// gave, bit for bit.
#[test]
fn a_device_lost_under_the_sparse_factor_keeps_the_finished_realizations_only() {
    use std::sync::atomic::{AtomicUsize, Ordering};
    let gpu = open_for_test(true).expect("an f64 adapter");
    let nets: Vec<Network> = cases().into_iter().take(4).collect();
    let refs: Vec<&Network> = nets.iter().collect();
    let opts = SolveOptions::default_for::<f64>(Method::Newton);
    let batches = GpuOptions {
        slots: Some(2),
        refill: false,
        ..GpuOptions::default()
    };
    // The first batch's rounds, counted on a healthy run: fail a few rounds into the second.
    let (healthy, st) = relax_newton_sparse(&gpu, &refs[..2], &opts, &batches);
    assert!(healthy.error.is_none());
    let calls = AtomicUsize::new(0);
    let limit = st.rounds as usize + 1 + 5;
    let failure =
        || (calls.fetch_add(1, Ordering::SeqCst) > limit).then(|| "device lost (test)".to_string());
    let (out, _) = fibernet::gpu::newton_sparse::relax_newton_sparse_with(
        &gpu, &refs, &opts, &batches, &failure,
    );
    assert!(
        matches!(out.error, Some(fibernet::gpu::GpuError::Lost(_))),
        "{:?}",
        out.error
    );
    assert!(out.results[0].is_some() && out.results[1].is_some());
    assert!(out.results[2].is_none() && out.results[3].is_none());

    let slots = GpuOptions {
        slots: Some(2),
        ..GpuOptions::default()
    };
    let (whole, st) = relax_newton_sparse(&gpu, &refs, &opts, &slots);
    assert!(whole.error.is_none());
    calls.store(0, Ordering::SeqCst);
    let (out, _) =
        fibernet::gpu::newton_sparse::relax_newton_sparse_with(&gpu, &refs, &opts, &slots, &|| {
            (calls.fetch_add(1, Ordering::SeqCst) + 2 > st.rounds as usize)
                .then(|| "device lost (test)".to_string())
        });
    assert!(matches!(out.error, Some(fibernet::gpu::GpuError::Lost(_))));
    // Failing in one of the last two rounds: at most the two slots' realizations were still
    // running, and the last one to finish was.
    let kept = out.results.iter().flatten().count();
    assert!(
        (2..4).contains(&kept),
        "{kept} of 4 came back from a run that failed in its last rounds"
    );
    for (r, w) in out.results.iter().zip(&whole.results) {
        if let Some(r) = r {
            assert!(r.u == w.as_ref().expect("healthy").u);
        }
    }
}

/// A device that fails mid-protocol: the batch ends with the failure, at once and without a
/// panic, and no half-done result comes back; `run_records` then reruns every realization on
/// the CPU (records say backend "cpu").
#[test]
fn a_device_lost_mid_protocol_ends_the_batch_and_the_cpu_reruns_it() {
    use std::sync::atomic::{AtomicUsize, Ordering};
    let gpu = open_for_test(true).expect("an f64 adapter");
    let nets: Vec<Network> = cases().into_iter().take(3).collect();
    let refs: Vec<&Network> = nets.iter().collect();
    let opts = SolveOptions::default_for::<f64>(Method::Newton);
    let calls = AtomicUsize::new(0);
    // Asked once before the batch and once per round: fail from the 20th round on.
    let failure =
        || (calls.fetch_add(1, Ordering::SeqCst) > 20).then(|| "device lost (test)".to_string());
    // Returning at all means every worker was joined: none waits for an answer.
    let out = fibernet::gpu::newton::relax_newton_with(&gpu, &refs, &opts, 3, &failure);
    assert!(
        matches!(out, Err(fibernet::gpu::GpuError::Lost(_))),
        "{:?}",
        out.as_ref().map(|r| r.1)
    );

    let jobs = lattice_jobs(nets);
    gpu.device.destroy();
    let recs = fibernet::gpu::run_records(
        &gpu,
        &jobs,
        &opts,
        fibernet::run::Precision::F64,
        &fibernet::gpu::GpuOptions::default(),
    );
    assert_eq!(recs.len(), 3);
    for r in &recs {
        assert_eq!(r.backend, "cpu");
        // Rerun on the CPU, a record names the CPU's factorisation, not the device's.
        assert_eq!(r.factorization.as_deref(), Some(opts.factorization.name()));
        assert!(r.converged);
    }
}

/// Eight varied realizations (the largest band first, so later ones fit smaller into a slot)
/// through 3 slots, refilled as they finish, against the same eight each in a batch of one:
/// the same displacements bit for bit, the same iterations. Then `run_records` with two slots:
/// records of backend gpu, converged, the D_far of the batch.
#[test]
fn refilled_slots_give_each_realization_its_own_result() {
    let gpu = open_for_test(true).expect("an f64 adapter");
    let mut nets: Vec<Network> = cases().into_iter().take(8).collect();
    nets.sort_by_key(|n| std::cmp::Reverse(n.nodes.len()));
    let refs: Vec<&Network> = nets.iter().collect();
    let opts = SolveOptions::default_for::<f64>(Method::Newton);
    let failure = || gpu.failure();
    let (slotted, st) = fibernet::gpu::newton::relax_newton_with(&gpu, &refs, &opts, 3, &failure)
        .expect("device Newton through 3 slots");
    eprintln!("{st:?}");
    for (i, (net, r)) in refs.iter().zip(&slotted).enumerate() {
        let (alone, _) = relax_newton_on(&gpu, &[*net], &opts).expect("device Newton alone");
        assert!(r.converged(), "realization {i} did not converge");
        let its = |x: &fibernet::solve::Relaxed<f64>| -> Vec<usize> {
            x.steps.iter().map(|s| s.iterations).collect()
        };
        assert_eq!(its(r), its(&alone[0]), "realization {i}: iterations");
        assert!(
            r.u == alone[0].u,
            "realization {i}: a refilled slot changed the result"
        );
    }
    let jobs = lattice_jobs(nets.clone());
    let gopts = fibernet::gpu::GpuOptions {
        slots: Some(2),
        factor: DeviceFactor::Band,
        ..fibernet::gpu::GpuOptions::default()
    };
    let recs =
        fibernet::gpu::run_records(&gpu, &jobs, &opts, fibernet::run::Precision::F64, &gopts);
    for ((r, net), s) in recs.iter().zip(&nets).zip(&slotted) {
        assert_eq!(r.backend, "gpu");
        assert_eq!(r.factorization.as_deref(), Some("device-band"));
        assert!(r.converged);
        let t = Terms::<f64>::new(net);
        assert_eq!(r.d_far, observe(net, &t, &s.u).d_far);
    }
}

/// `net` alone through one slot of the sparse factor's device Newton.
fn alone(gpu: &fibernet::gpu::Gpu, net: &Network, opts: &SolveOptions) -> Relaxed<f64> {
    let gopts = GpuOptions {
        slots: Some(1),
        ..GpuOptions::default()
    };
    let (out, _) = relax_newton_sparse(gpu, &[net], opts, &gopts);
    out.results.into_iter().next().flatten().expect("alone")
}

/// The sparse factor's refill with the smallest realizations first: the slots are sized from
/// the first slots' images (and a margin), so the larger realizations that come later need more
/// room than the slots have; they wait and go through slots of their own afterwards, each with
/// the result it has alone, bit for bit.
#[test]
fn realizations_larger_than_the_first_slots_wait_for_slots_of_their_own() {
    let gpu = open_for_test(true).expect("an f64 adapter");
    let mut nets: Vec<Network> = cases().into_iter().take(6).collect();
    nets.sort_by_key(|n| n.nodes.len());
    let refs: Vec<&Network> = nets.iter().collect();
    let opts = SolveOptions::default_for::<f64>(Method::Newton);
    let gopts = GpuOptions {
        slots: Some(2),
        ..GpuOptions::default()
    };
    let (out, st) = relax_newton_sparse(&gpu, &refs, &opts, &gopts);
    eprintln!("{st:?}");
    assert!(out.error.is_none(), "{:?}", out.error);
    assert!(st.deferred > 0, "none waited: {st:?}");
    for (i, (net, r)) in refs.iter().zip(&out.results).enumerate() {
        let r = r.as_ref().expect("every realization ran");
        let alone = &alone(&gpu, net, &opts);
        assert!(r.converged(), "realization {i} did not converge");
        assert!(
            r.u == alone.u,
            "realization {i}: waiting changed the result"
        );
    }
    assert_eq!(out.passes.iter().sum::<u64>(), st.requests);
}

/// The sparse factor's refill: eight varied realizations (the largest first) through 3
/// refilled slots against each through one slot: the same displacements bit for bit and the
/// same iterations, so a slot's earlier occupant leaves nothing behind. Without refill
/// (batches of 3) the same again, with more slot-rounds for the same requests. Then
/// `run_records` on the default factor through two slots: records of backend gpu, converged,
/// factorization device-sparse, the D_far of the refilled run.
#[test]
fn the_sparse_factors_refilled_slots_give_each_realization_its_own_result() {
    let gpu = open_for_test(true).expect("an f64 adapter");
    let mut nets: Vec<Network> = cases().into_iter().take(8).collect();
    nets.sort_by_key(|n| std::cmp::Reverse(n.nodes.len()));
    let refs: Vec<&Network> = nets.iter().collect();
    let opts = SolveOptions::default_for::<f64>(Method::Newton);
    let through = |slots: usize, refill: bool| {
        let gopts = GpuOptions {
            slots: Some(slots),
            refill,
            ..GpuOptions::default()
        };
        let (out, st) = relax_newton_sparse(&gpu, &refs, &opts, &gopts);
        assert!(out.error.is_none(), "{:?}", out.error);
        let res: Vec<Relaxed<f64>> = out.results.into_iter().map(|r| r.unwrap()).collect();
        (res, st)
    };
    let (slotted, st) = through(3, true);
    let (batched, sb) = through(3, false);
    eprintln!("refilled {st:?}\nbatched {sb:?}");
    let its = |x: &Relaxed<f64>| -> Vec<usize> { x.steps.iter().map(|s| s.iterations).collect() };
    for (i, ((net, r), b)) in refs.iter().zip(&slotted).zip(&batched).enumerate() {
        let alone = &alone(&gpu, net, &opts);
        assert!(r.converged(), "realization {i} did not converge");
        assert_eq!(its(r), its(alone), "realization {i}: iterations");
        assert!(
            r.u == alone.u,
            "realization {i}: a refilled slot changed the result"
        );
        assert!(
            b.u == alone.u,
            "realization {i}: batching changed the result"
        );
    }
    assert_eq!(st.requests, sb.requests);
    assert!(st.slot_rounds < sb.slot_rounds, "{st:?} against {sb:?}");
    let recs = fibernet::gpu::run_records(
        &gpu,
        &lattice_jobs(nets.clone()),
        &opts,
        fibernet::run::Precision::F64,
        &GpuOptions {
            slots: Some(2),
            ..GpuOptions::default()
        },
    );
    for ((r, net), s) in recs.iter().zip(&nets).zip(&slotted) {
        assert_eq!(r.backend, "gpu");
        assert_eq!(r.factorization.as_deref(), Some("device-sparse"));
        assert!(r.converged);
        let t = Terms::<f64>::new(net);
        assert_eq!(r.d_far, observe(net, &t, &s.u).d_far);
    }
}
