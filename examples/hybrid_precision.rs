//! The hybrid's loose stage in f32 against f64 on W (R2 = 25, p = 0.55, kappa_tilde = 1e-6,
//! model 1, N_d = 20): on the device in use (`WGPU_BACKEND`; lavapipe counts: this measures
//! numerics, not speed), the hybrid with FIRE to force 1e-4 in each precision, against CPU Newton
//! with the tangent predictor (the hybrid's own setting) as the reference.
//!
//!   WGPU_BACKEND=vulkan cargo run --release --example hybrid_precision -- [N] > results/hybrid/f32-loose.md
//!
//! N realizations (default 8: placements and annuli 0..N).

use fibernet::gpu::{relax_batch_gpu, Gpu, GpuOptions};
use fibernet::model::energy::Terms;
use fibernet::model::network::Network;
use fibernet::model::observe::observe;
use fibernet::model::scene::Scene;
use fibernet::run::Precision;
use fibernet::solve::basin::compare;
use fibernet::solve::{relax, Method, Presolve, Relaxed, SolveOptions, Stop};
use rayon::prelude::*;
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        f64::NAN
    } else {
        v[v.len() / 2]
    }
}

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(8);
    let gpu = Gpu::open().expect("a GPU adapter (WGPU_BACKEND=vulkan for lavapipe)");
    let nets: Vec<Network> = (0..n as u64)
        .map(|i| {
            Network::build(&Scene {
                nd: 20,
                placement: i,
                annulus: i,
                ..Scene::default()
            })
            .expect("W builds")
        })
        .collect();
    let refs: Vec<&Network> = nets.iter().collect();
    let newton = SolveOptions::default_for::<f64>(Method::Newton);
    let t0 = Instant::now();
    let reference: Vec<Relaxed<f64>> = nets.par_iter().map(|n| relax(n, &newton)).collect();
    eprintln!("reference: {:.1} s", t0.elapsed().as_secs_f64());
    let hybrid = SolveOptions {
        presolve: Some(Presolve {
            method: Method::Fire,
            stop: Stop::Force(1e-4),
        }),
        ..newton
    };
    println!("# The hybrid's loose stage in f32 and in f64 (W, {n} realizations)\n");
    println!(
        "Made by `WGPU_BACKEND=vulkan cargo run --release --example hybrid_precision -- {n}` on {}. \
         The hybrid: FIRE to force 1e-4 on the device, then f64 Newton to 1e-12 on the host, the \
         tangent predictor between steps; the reference: CPU Newton with the predictor. Same \
         minimum: every bond tension within `basin::BASIN_DT` of the force scale. Medians over \
         realizations of the per-step medians.\n",
        gpu.desc
    );
    println!("| loose stage | finished | in the reference's minimum | worst D_far difference | loose iterations per step | Newton iterations per step | wall s |");
    println!("|---|---|---|---|---|---|---|");
    for precision in [Precision::F64, Precision::F32] {
        let t0 = Instant::now();
        let out = relax_batch_gpu(&gpu, &refs, &hybrid, precision, &GpuOptions::default());
        let wall = t0.elapsed().as_secs_f64();
        if let Some(e) = &out.error {
            eprintln!("{precision:?}: {e}");
        }
        let (mut finished, mut same, mut worst) = (0, 0, 0.0f64);
        let (mut loose, mut polish) = (Vec::new(), Vec::new());
        for ((net, r), h) in nets.iter().zip(&reference).zip(&out.results) {
            let Some(h) = h else { continue };
            finished += 1;
            let t = Terms::<f64>::new(net);
            let (dh, dr) = (observe(net, &t, &h.u).d_far, observe(net, &t, &r.u).d_far);
            let c = compare(&t, net.force_scale(), &h.u, &r.u, dh, dr);
            same += c.same as usize;
            worst = worst.max(c.rel_d_far);
            loose.push(median(
                h.steps
                    .iter()
                    .map(|s| s.presolve_iterations as f64)
                    .collect(),
            ));
            polish.push(median(
                h.steps.iter().map(|s| s.iterations as f64).collect(),
            ));
        }
        println!(
            "| {} | {finished}/{n} | {same}/{n} | {worst:.1e} | {} | {} | {wall:.1} |",
            precision.name(),
            median(loose),
            median(polish)
        );
    }
}
