//! Whole relaxations on the GPU against the CPU solver (`solve::relax`), realization by
//! realization: a batch of 64 mixed realizations (R2 = 6..8, models 1-3, N_d = 1-3, p = 0.8-1)
//! in f32 (FIRE, persistent layout) and in f64 (CG, persistent layout), smaller batches in the
//! multi-dispatch layout, batch splitting at small adapter limits, and the layouts' cost.
//!
//! Tolerances (per precision, on D_far, E_stretch, E_bend): `Tolerance::SOLVE_F64` (1e-7
//! relative) and `Tolerance::SOLVE_F32` (2e-3 relative); converged flags must be equal. The
//! device runs the same FIRE/CG arithmetic as the CPU, but its reductions are summed in a tree,
//! so trajectories part in the last bits and both end anywhere inside the force-tolerance ball.

use fibernet::gpu::batch::{BatchItem, BatchLimits};
use fibernet::gpu::types::Tolerance;
use fibernet::gpu::{open_for_test, relax_batch_gpu, relax_items_on, GpuOptions, Layout};
use fibernet::model::energy::Terms;
use fibernet::model::network::Network;
use fibernet::model::observe::observe;
use fibernet::model::scene::{Model, Scene};
use fibernet::run::{displacements_f64, Precision};
use fibernet::solve::{relax, Method, Relaxed, SolveOptions};
use rayon::prelude::*;
use std::time::Instant;

fn mixed(n: usize) -> Vec<Network> {
    let models = [Model::M1, Model::M2, Model::M3];
    (0..n)
        .map(|i| {
            let s = Scene {
                r2: 6.0 + (i % 3) as f64,
                r1: 3.0,
                p: [1.0, 0.9, 0.8][i % 3],
                kappa: 1e-2,
                model: models[(i / 3) % 3],
                nd: 1 + (i / 9) % 3,
                placement: i as u64,
                annulus: i as u64,
                inner: i as u64,
                ..Scene::default()
            };
            Network::build(&s).expect("test scene builds")
        })
        .collect()
}

/// The default options of precision `T`, but f64 stops at force:1e-8 (not 1e-10) to keep the
/// lavapipe run short, and an iteration cap.
fn opts<T: fibernet::real::Real>(method: Method) -> SolveOptions {
    let mut o = SolveOptions {
        max_iter: 20_000,
        ..SolveOptions::default_for::<T>(method)
    };
    if T::NAME == "f64" {
        o.stop = fibernet::solve::Stop::Force(1e-8);
    }
    o
}

fn cpu<T: fibernet::real::Real>(nets: &[Network], o: &SolveOptions) -> Vec<Relaxed<f64>> {
    nets.par_iter()
        .map(|n| {
            let r = relax::<T>(n, o);
            Relaxed {
                u: displacements_f64(&r),
                steps: r.steps,
            }
        })
        .collect()
}

/// Compares GPU and CPU results; returns the largest relative differences (D_far, energies).
fn compare(
    nets: &[Network],
    gpu: &[Option<Relaxed<f64>>],
    cpu: &[Relaxed<f64>],
    tol: Tolerance,
) -> (f64, f64) {
    let (mut wd, mut we): (f64, f64) = (0.0, 0.0);
    for (r, net) in nets.iter().enumerate() {
        let g = gpu[r]
            .as_ref()
            .unwrap_or_else(|| panic!("realization {r} not finished on the GPU"));
        let c = &cpu[r];
        assert_eq!(
            g.converged(),
            c.converged(),
            "realization {r}: converged flags differ"
        );
        assert!(
            c.converged(),
            "realization {r} did not converge on the CPU: test setup"
        );
        assert_eq!(
            g.steps.len(),
            c.steps.len(),
            "realization {r}: protocol steps"
        );
        let t = Terms::<f64>::new(net);
        let (og, oc) = (observe(net, &t, &g.u), observe(net, &t, &c.u));
        for (what, a, b) in [
            ("D_far", og.d_far, oc.d_far),
            ("E_stretch", og.e_stretch, oc.e_stretch),
            ("E_bend", og.e_bend, oc.e_bend),
        ] {
            assert!(tol.check(a, b), "realization {r}: {what} gpu {a} cpu {b}");
            let d = Tolerance::rel_diff(a, b);
            if what == "D_far" {
                wd = wd.max(d);
            } else {
                we = we.max(d);
            }
        }
    }
    (wd, we)
}

fn run_case<T: fibernet::real::Real>(
    n: usize,
    method: Method,
    precision: Precision,
    layout: Layout,
) {
    let Some(gpu) = open_for_test(precision == Precision::F64) else {
        return;
    };
    let nets = mixed(n);
    let o = opts::<T>(method);
    let t0 = Instant::now();
    let c = cpu::<T>(&nets, &o);
    let t_cpu = t0.elapsed().as_secs_f64();
    let refs: Vec<&Network> = nets.iter().collect();
    let gopts = GpuOptions {
        layout,
        check_every: 128,
        ..GpuOptions::default()
    };
    let t0 = Instant::now();
    let out = relax_batch_gpu(&gpu, &refs, &o, precision, &gopts);
    let t_gpu = t0.elapsed().as_secs_f64();
    assert!(out.error.is_none(), "GPU error: {:?}", out.error);
    let tol = match precision {
        Precision::F32 => Tolerance::SOLVE_F32,
        Precision::F64 => Tolerance::SOLVE_F64,
    };
    let (wd, we) = compare(&nets, &out.results, &c, tol);
    eprintln!(
        "{n} realizations, {} {} {}: largest relative difference D_far {wd:.2e}, energies {we:.2e}; \
         gpu {t_gpu:.2} s ({} iterations), cpu {t_cpu:.2} s",
        method.name(),
        precision.name(),
        layout.name(),
        out.iterations
    );
}

#[test]
fn batch_of_64_mixed_realizations_f32_fire_matches_cpu_reference() {
    run_case::<f32>(64, Method::Fire, Precision::F32, Layout::Persistent);
}

#[test]
fn batch_of_64_mixed_realizations_f64_cg_matches_cpu_reference() {
    run_case::<f64>(64, Method::Cg, Precision::F64, Layout::Persistent);
}

#[test]
fn multi_dispatch_f32_cg_matches_cpu_reference() {
    run_case::<f32>(8, Method::Cg, Precision::F32, Layout::MultiDispatch);
}

#[test]
fn multi_dispatch_f64_fire_matches_cpu_reference() {
    run_case::<f64>(6, Method::Fire, Precision::F64, Layout::MultiDispatch);
}

/// Limits small enough to force several sub-batches (or fewer refilled slots than realizations)
/// give the same results as one batch.
#[test]
fn split_batches_match_one_batch() {
    let Some(gpu) = open_for_test(false) else {
        return;
    };
    let nets = mixed(6);
    let terms: Vec<Terms<f32>> = nets.iter().map(Terms::new).collect();
    let items: Vec<BatchItem<f32>> = BatchItem::all(&nets, &terms);
    let o = opts::<f32>(Method::Fire);
    let small = BatchLimits {
        max_binding_bytes: 40_000,
        max_workgroups: 65535,
        wg: 16,
    };
    let plan = fibernet::gpu::batch::plan(&items, &small).unwrap();
    assert!(plan.len() >= 2, "expected a split, got {plan:?}");
    let failure = || gpu.failure();
    let on = gpu.ctx::<f32>(&failure).unwrap();
    let run = |l: &BatchLimits, refill: bool| {
        relax_items_on(
            &on.with_limits(*l),
            &items,
            &o,
            &GpuOptions {
                refill,
                ..GpuOptions::default()
            },
        )
    };
    // Sub-batches at the small limits, refilled slots at the small limits (fewer slots than
    // realizations), one batch at the adapter's.
    let b = run(&gpu.batch_limits(), true);
    assert!(b.error.is_none());
    for (what, a) in [
        ("sub-batches", run(&small, false)),
        ("refilled slots", run(&small, true)),
    ] {
        assert!(a.error.is_none());
        for (x, y) in a.results.iter().zip(&b.results) {
            let (x, y) = (x.as_ref().unwrap(), y.as_ref().unwrap());
            assert_eq!(x.u, y.u, "{what} and one batch differ");
            assert_eq!(x.steps, y.steps);
        }
    }
    let too_small = BatchLimits {
        max_binding_bytes: 100,
        max_workgroups: 65535,
        wg: 16,
    };
    assert!(fibernet::gpu::batch::plan(&items, &too_small).is_err());
}

/// Cost of the two layouts on the same batch (run with --ignored; lavapipe numbers are for
/// relative cost only).
#[test]
#[ignore]
fn layout_timing() {
    let Some(gpu) = open_for_test(false) else {
        return;
    };
    let n: usize = std::env::var("FIBERNET_TIMING_N")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(64);
    let nets = mixed(n);
    let refs: Vec<&Network> = nets.iter().collect();
    for (method, precision) in [
        (Method::Fire, Precision::F32),
        (Method::Cg, Precision::F32),
        (Method::Fire, Precision::F64),
    ] {
        let o = match precision {
            Precision::F32 => opts::<f32>(method),
            Precision::F64 => opts::<f64>(method),
        };
        // Warm-up: pipeline creation.
        let _ = relax_batch_gpu(&gpu, &refs[..1], &o, precision, &GpuOptions::default());
        for layout in [Layout::MultiDispatch, Layout::Persistent] {
            for check_every in [64, 256] {
                let t0 = Instant::now();
                let out = relax_batch_gpu(
                    &gpu,
                    &refs,
                    &o,
                    precision,
                    &GpuOptions {
                        layout,
                        check_every,
                        ..GpuOptions::default()
                    },
                );
                let t = t0.elapsed().as_secs_f64();
                assert!(out.error.is_none());
                eprintln!(
                    "timing {} {} {:>10} K={check_every:>3}: {t:.3} s for {n} realizations ({} iterations)",
                    method.name(),
                    precision.name(),
                    layout.name(),
                    out.iterations
                );
            }
        }
        let t0 = Instant::now();
        let _ = cpu_time(&nets, &o, precision);
        eprintln!(
            "timing {} {} cpu (rayon, 2 cores): {:.3} s",
            method.name(),
            precision.name(),
            t0.elapsed().as_secs_f64()
        );
    }
}

fn cpu_time(nets: &[Network], o: &SolveOptions, p: Precision) -> usize {
    match p {
        Precision::F32 => cpu::<f32>(nets, o).len(),
        Precision::F64 => cpu::<f64>(nets, o).len(),
    }
}

/// A device lost before or during the run: the failure is reported and every unfinished
/// realization is rerun on the CPU, so no record is lost.
#[test]
fn device_lost_realizations_rerun_on_cpu() {
    let Some(gpu) = open_for_test(false) else {
        return;
    };
    let nets = mixed(2);
    let jobs: Vec<(Network, fibernet::run::record::Provenance)> = nets
        .into_iter()
        .map(|n| (n, fibernet::run::record::Provenance::cpu("lattice", None)))
        .collect();
    gpu.device.destroy();
    let o = opts::<f32>(Method::Fire);
    let recs = fibernet::gpu::run_records(&gpu, &jobs, &o, Precision::F32, &GpuOptions::default());
    assert_eq!(recs.len(), 2);
    for r in &recs {
        assert_eq!(r.backend, "cpu");
        assert!(r.converged);
    }
}

/// A realization whose forces are not finite (a NaN or infinite bond stiffness) is reported
/// diverged by the device, as by the CPU, in both precisions; its batch neighbours are not
/// affected. The device's test reads the bit pattern (WGSL may assume floats are finite).
#[test]
fn non_finite_forces_end_diverged_on_the_device() {
    for precision in [Precision::F32, Precision::F64] {
        let Some(gpu) = open_for_test(precision == Precision::F64) else {
            return;
        };
        let mut nets = mixed(3);
        for (r, bad) in [(0, f64::NAN), (1, f64::INFINITY)] {
            // A bond between two free nodes, so that its force is not masked.
            let fixed = nets[r].fixed_mask();
            let b = nets[r]
                .bonds
                .iter()
                .position(|b| !fixed[b.i as usize] && !fixed[b.j as usize])
                .expect("an inner bond");
            nets[r].bonds[b].k = bad;
        }
        let refs: Vec<&Network> = nets.iter().collect();
        let o = match precision {
            Precision::F32 => opts::<f32>(Method::Fire),
            Precision::F64 => opts::<f64>(Method::Cg),
        };
        let out = relax_batch_gpu(&gpu, &refs, &o, precision, &GpuOptions::default());
        assert!(out.error.is_none(), "{:?}", out.error);
        for r in 0..2 {
            let g = out.results[r].as_ref().expect("finished");
            assert_eq!(
                g.worst_status(),
                fibernet::solve::Status::Diverged,
                "{precision:?} realization {r}: {:?}",
                g.steps
            );
            assert_eq!(g.steps.len(), 1, "stops at the first step");
        }
        let ok = out.results[2].as_ref().expect("finished");
        assert!(
            ok.converged(),
            "{precision:?}: the healthy realization converges"
        );
    }
}
