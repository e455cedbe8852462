//! Minimiser parameters are handed to the minimisers at construction (`SolveOptions::params`):
//! a changed FIRE time step, CG line search or Newton curved-step shift changes the run (and still
//! reaches the same minimum), and the GPU, whose kernels are compiled with the defaults, refuses
//! other FIRE/CG parameters instead of silently running the defaults.

use fibernet::model::network::Network;
use fibernet::model::scene::Scene;
use fibernet::run::Precision;
use fibernet::solve::{relax, Method, SolveOptions, Stop};

fn net() -> Network {
    Network::build(&Scene {
        r2: 8.0,
        r1: 3.0,
        p: 0.7,
        kappa: 1e-4,
        nd: 1,
        ..Scene::default()
    })
    .expect("test scene builds")
}

fn opts(method: Method) -> SolveOptions {
    SolveOptions {
        stop: Stop::Force(1e-9),
        predictor: false,
        ..SolveOptions::default_for::<f64>(method)
    }
}

#[test]
fn changed_parameters_reach_the_minimisers() {
    let net = net();
    let mut changed = Vec::new();
    for method in [Method::Fire, Method::Cg, Method::Newton] {
        let base = opts(method);
        let mut other = base;
        match method {
            Method::Fire => other.params.fire.dt_max /= 4.0,
            Method::Cg => other.params.cg.sigma = 0.1,
            Method::Newton => other.params.newton.correction_shift = 0.0,
        }
        let (a, b) = (relax::<f64>(&net, &base), relax::<f64>(&net, &other));
        assert!(a.converged() && b.converged(), "{method:?}");
        let its = |r: &fibernet::solve::Relaxed<f64>| -> Vec<usize> {
            r.steps.iter().map(|s| s.force_evals).collect()
        };
        changed.push((method, its(&a) != its(&b) || a.u != b.u));
        let dmax =
            a.u.iter()
                .zip(&b.u)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0, f64::max);
        assert!(dmax < 1e-5, "{method:?}: the minimum moved by {dmax:e}");
    }
    for (method, differs) in changed {
        assert!(differs, "{method:?}: the changed parameter had no effect");
    }
}

#[test]
fn the_gpu_refuses_parameters_it_was_not_compiled_with() {
    let Some(gpu) = fibernet::gpu::open_for_test(false) else {
        return;
    };
    let net = net();
    let mut o = SolveOptions::default_for::<f32>(Method::Fire);
    o.params.fire.dt_max /= 4.0;
    let out = fibernet::gpu::relax_batch_gpu(
        &gpu,
        &[&net],
        &o,
        Precision::F32,
        &fibernet::gpu::GpuOptions::default(),
    );
    assert!(
        matches!(out.error, Some(fibernet::gpu::GpuError::Params(_))),
        "{:?}",
        out.error
    );
    assert!(out.results[0].is_none());
    let why = fibernet::gpu::select(fibernet::gpu::Backend::Gpu, &o, Precision::F32).err();
    assert!(why.is_some_and(|w| w.contains("default fire parameters")));
}
