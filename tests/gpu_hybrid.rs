//! The GPU–CPU hybrid (`gpu::hybrid`) on small cases (R2 = 6..8): the device's loose FIRE/CG
//! stage, paused after every protocol step for the host's Newton polish, ends in the same minimum
//! as pure Newton on the CPU (bond tensions within `BASIN_DT`, D_far within 1e-9), with Newton's
//! tolerance met in every step; the device did the loose iterations; fewer slots than realizations
//! (refilled as they finish) give the same results bit for bit; the device's loose stage is the CPU's
//! `--presolve` stage (same minimum, with the tangent predictor between steps on both); a device
//! lost after a step returns nothing half done, and records say where each part ran.

use fibernet::gpu::batch::{BatchItem, BatchLimits};
use fibernet::gpu::hybrid::relax_hybrid_on;
use fibernet::gpu::{is_hybrid, open_for_test, relax_batch_gpu, GpuOptions, Layout};
use fibernet::model::energy::Terms;
use fibernet::model::network::Network;
use fibernet::model::observe::observe;
use fibernet::model::scene::{Model, Scene};
use fibernet::run::Precision;
use fibernet::solve::basin::{max_tension_difference, tensions, BASIN_DT};
use fibernet::solve::{relax, Method, Presolve, Relaxed, SolveOptions, Stop};

/// Mixed small networks, N_d = 1 and 3, bending-held (p = 0.7, kappa 1e-4: several Newton
/// iterations per step).
fn nets(n: usize) -> Vec<Network> {
    (0..n)
        .map(|i| {
            Network::build(&Scene {
                r2: 6.0 + (i % 3) as f64,
                r1: 3.0,
                p: 0.7,
                kappa: 1e-4,
                model: [Model::M1, Model::M3][i % 2],
                nd: if i % 2 == 0 { 1 } else { 3 },
                placement: i as u64,
                annulus: i as u64,
                ..Scene::default()
            })
            .expect("test scene builds")
        })
        .collect()
}

fn hybrid_opts(method: Method) -> SolveOptions {
    SolveOptions {
        presolve: Some(Presolve {
            method,
            stop: Stop::Force(1e-4),
        }),
        predictor: false,
        max_iter: 50_000,
        ..SolveOptions::default_for::<f64>(Method::Newton)
    }
}

/// Pure Newton on the CPU: from each step's previous minimum, no predictor (as the hybrid).
fn newton(net: &Network) -> Relaxed<f64> {
    let o = SolveOptions {
        predictor: false,
        ..SolveOptions::default_for::<f64>(Method::Newton)
    };
    relax::<f64>(net, &o)
}

fn same_minimum(net: &Network, a: &Relaxed<f64>, b: &Relaxed<f64>, what: &str) {
    let t = Terms::<f64>::new(net);
    let dt = max_tension_difference(&tensions(&t, &a.u), &tensions(&t, &b.u), net.force_scale());
    assert!(dt <= BASIN_DT, "{what}: tensions differ by {dt:e}");
    let (da, db) = (observe(net, &t, &a.u).d_far, observe(net, &t, &b.u).d_far);
    assert!(
        ((da - db) / db).abs() < 1e-9,
        "{what}: D_far {da} against {db}"
    );
}

#[test]
fn hybrid_lands_in_newtons_minimum_with_the_loose_stage_on_the_device() {
    let Some(gpu) = open_for_test(true) else {
        return;
    };
    let nets = nets(6);
    let refs: Vec<&Network> = nets.iter().collect();
    // The loose stage in f64 with FIRE and CG, and in f32 with FIRE (its floor, about 1e-6 of
    // the force scale, is below the loose tolerance 1e-4).
    for (method, precision) in [
        (Method::Fire, Precision::F64),
        (Method::Cg, Precision::F64),
        (Method::Fire, Precision::F32),
    ] {
        let o = hybrid_opts(method);
        assert!(is_hybrid(&o));
        let out = relax_batch_gpu(&gpu, &refs, &o, precision, &GpuOptions::default());
        assert!(out.error.is_none(), "{method:?}: {:?}", out.error);
        assert!(out.iterations > 0, "the device ran the loose stage");
        for (r, net) in nets.iter().enumerate() {
            let h = out.results[r].as_ref().expect("every realization finishes");
            assert_eq!(
                h.steps.len(),
                net.steps as usize,
                "{method:?} {r}: every step"
            );
            assert!(
                h.converged(),
                "{method:?} {r}: Newton's tolerance in every step"
            );
            assert!(
                h.steps.iter().all(|s| s.residual <= 1e-12),
                "{method:?} {r}: {:?}",
                h.steps
            );
            assert!(
                h.steps.iter().all(|s| s.presolve_iterations > 0),
                "{method:?} {r}: a loose stage in every step: {:?}",
                h.steps
            );
            same_minimum(
                net,
                h,
                &newton(net),
                &format!("{method:?} {precision:?} realization {r}"),
            );
        }
    }
}

#[test]
fn hybrid_refilled_slots_and_the_cpu_presolve_agree() {
    let Some(gpu) = open_for_test(true) else {
        return;
    };
    let nets = nets(5);
    let refs: Vec<&Network> = nets.iter().collect();
    // With the tangent predictor between steps (the default), on both paths.
    let o = SolveOptions {
        predictor: true,
        ..hybrid_opts(Method::Fire)
    };
    let terms: Vec<Terms<f64>> = nets.iter().map(Terms::<f64>::new).collect();
    let items: Vec<BatchItem<f64>> = BatchItem::all(&nets, &terms);
    // Limits that split the batch (f64 buffers of ~5 kB per realization).
    let full = gpu.batch_limits();
    let small = BatchLimits {
        max_binding_bytes: 40_000,
        max_workgroups: 65535,
        wg: 16,
    };
    let room = fibernet::gpu::batch::Sizes::slot(&items);
    let fit = fibernet::gpu::batch::slots_that_fit::<f64>(&room, &small);
    assert!(
        (1..nets.len()).contains(&fit),
        "expected fewer slots than realizations, got {fit}"
    );
    let no_failure = || None;
    let on = gpu.ctx::<f64>(&no_failure).expect("f64 kernels");
    let [whole, split] = [full, small].map(|limits| {
        relax_hybrid_on(
            &on.with_limits(limits),
            &refs,
            &items,
            &o,
            &GpuOptions {
                layout: Layout::MultiDispatch,
                check_every: 64,
                ..GpuOptions::default()
            },
        )
    });
    assert!(whole.error.is_none() && split.error.is_none());
    for (r, net) in nets.iter().enumerate() {
        let (a, b) = (
            whole.results[r].as_ref().unwrap(),
            split.results[r].as_ref().unwrap(),
        );
        // A realization's arithmetic does not depend on its slot or on when it is polished.
        assert_eq!(a.u, b.u, "refilled slots: realization {r}");
        assert_eq!(a.steps, b.steps, "refilled slots: realization {r}");
        assert_eq!(whole.passes[r], split.passes[r]);
        same_minimum(net, a, b, &format!("split realization {r}"));
        // The CPU's presolve path: CPU FIRE to the same loose stop, then Newton.
        let cpu = relax::<f64>(net, &o);
        same_minimum(net, a, &cpu, &format!("cpu presolve realization {r}"));
    }
}

/// A device that fails after the first protocol step: the realizations of that sub-batch come
/// back unfinished with the error set (`run_records` reruns them on the CPU), and records of a
/// working hybrid say where each part ran.
#[test]
fn hybrid_failure_mid_protocol_leaves_nothing_half_done() {
    let Some(gpu) = open_for_test(true) else {
        return;
    };
    let nets = nets(3);
    let refs: Vec<&Network> = nets.iter().collect();
    let o = hybrid_opts(Method::Fire);
    let terms: Vec<Terms<f64>> = nets.iter().map(Terms::<f64>::new).collect();
    let items: Vec<BatchItem<f64>> = BatchItem::all(&nets, &terms);
    let calls = std::sync::atomic::AtomicUsize::new(0);
    // Asked before the device work and after every protocol step: fail after the first step.
    let failure = || {
        (calls.fetch_add(1, std::sync::atomic::Ordering::SeqCst) >= 2)
            .then(|| "device lost (test)".to_string())
    };
    let out = relax_hybrid_on(
        &gpu.ctx::<f64>(&failure).unwrap(),
        &refs,
        &items,
        &o,
        &GpuOptions::default(),
    );
    assert!(
        matches!(out.error, Some(fibernet::gpu::GpuError::Lost(_))),
        "{:?}",
        out.error
    );
    assert!(
        out.results.iter().all(Option::is_none),
        "no half-done protocol comes back"
    );
    let jobs: Vec<(Network, fibernet::run::record::Provenance)> = nets
        .iter()
        .map(|n| {
            (
                n.clone(),
                fibernet::run::record::Provenance::cpu("lattice", None),
            )
        })
        .collect();
    let recs = fibernet::gpu::run_records(&gpu, &jobs, &o, Precision::F64, &GpuOptions::default());
    for r in &recs {
        assert_eq!(
            r.backend, "gpu+cpu",
            "the loose stage on the device, Newton on the host"
        );
        assert!(r.converged);
        assert_eq!(r.presolve.as_deref(), Some("fire:force:1e-4"));
        let pre = r
            .presolve_iterations
            .as_ref()
            .expect("per-step loose iterations");
        assert_eq!(pre.len(), r.iterations.len());
        assert!(
            r.d_far_err_est.is_some(),
            "the error estimate of a GPU record"
        );
    }
}
