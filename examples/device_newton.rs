//! Newton on the device, counted: one batch of realizations through `gpu::newton`, against CPU
//! Newton on the same networks, with what the device did per Newton iteration.
//!
//!   cargo run --release --example device_newton -- [R2] [COUNT] [ND] [FACTOR] > results/gpu/device-newton-R2.md
//!
//! FACTOR: `band` (the default, `gpu::newton`) or `sparse` (the device's sparse factor,
//! `gpu::newton_sparse`). Defaults: R2 = 10 (r1 = 0.4 R2), 16 realizations (placements and annuli 0..COUNT), N_d = 2,
//! p = 0.55, kappa 1e-6, model 1, the default Newton protocol (predictor, step control, force
//! 1e-12). Needs an f64 adapter (lavapipe counts: its times are the CPU emulating a GPU).

use fibernet::gpu::newton::relax_newton_on;
use fibernet::gpu::newton_sparse::relax_newton_sparse;
use fibernet::gpu::{Gpu, GpuOptions};
use fibernet::model::energy::Terms;
use fibernet::model::network::Network;
use fibernet::model::observe::observe;
use fibernet::model::scene::Scene;
use fibernet::solve::basin::{max_tension_difference, tensions};
use fibernet::solve::{relax_terms, Method, Relaxed, SolveOptions};
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let arg = |i: usize, d: f64| args.get(i).and_then(|a| a.parse().ok()).unwrap_or(d);
    let (r2, count, nd) = (arg(0, 10.0), arg(1, 16.0) as usize, arg(2, 2.0) as usize);
    let factor = args.get(3).map_or("band", String::as_str);
    assert!(
        matches!(factor, "band" | "sparse"),
        "FACTOR is band or sparse, not {factor}"
    );
    let gpu = Gpu::open().expect("a GPU adapter");
    let nets: Vec<Network> = (0..count as u64)
        .map(|i| {
            Network::build(&Scene {
                r2,
                r1: (0.4 * r2).floor(),
                nd,
                placement: i,
                annulus: i,
                ..Scene::default()
            })
            .expect("scene builds")
        })
        .collect();
    let opts = SolveOptions::default_for::<f64>(Method::Newton);
    let refs: Vec<&Network> = nets.iter().collect();
    let t0 = Instant::now();
    let (dev, st) = if factor == "sparse" {
        let (out, st) = relax_newton_sparse(&gpu, &refs, &opts, &GpuOptions::default());
        if let Some(e) = out.error {
            panic!("device Newton: {e}");
        }
        let dev: Vec<Relaxed<f64>> = out.results.into_iter().map(Option::unwrap).collect();
        (dev, st)
    } else {
        relax_newton_on(&gpu, &refs, &opts).expect("device Newton")
    };
    let dev_s = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let cpu: Vec<_> = nets
        .iter()
        .map(|n| relax_terms::<f64>(n, &Terms::new(n), &opts))
        .collect();
    let cpu_s = t1.elapsed().as_secs_f64();
    let its = |r: &Relaxed<f64>| r.steps.iter().map(|s| s.iterations).sum::<usize>();
    let dev_its: usize = dev.iter().map(its).sum();
    let cpu_its: usize = cpu.iter().map(its).sum();
    let (mut dt, mut dd, mut conv) = (0.0f64, 0.0f64, 0);
    for ((n, d), c) in nets.iter().zip(&dev).zip(&cpu) {
        let t = Terms::<f64>::new(n);
        dt = dt.max(max_tension_difference(
            &tensions(&t, &c.u),
            &tensions(&t, &d.u),
            n.force_scale(),
        ));
        let (a, b) = (observe(n, &t, &c.u), observe(n, &t, &d.u));
        dd = dd.max((a.d_far - b.d_far).abs() / a.d_far.abs().max(1e-3 * n.force_scale()));
        conv += d.converged() as usize;
    }
    println!("# Newton on the device: counts\n");
    println!(
        "Made by `cargo run --release --example device_newton -- {r2} {count} {nd} {factor}` on {} (the device's {factor} factor).\n",
        gpu.desc
    );
    println!("One batch of {count} realizations (R2 = {r2}, r1 = {}, N_d = {nd}, p = 0.55, kappa 1e-6, model 1, placements and annuli 0..{count}), the default Newton protocol; the same networks with CPU Newton (its default factorisation) one after another on one thread.\n", (0.4 * r2).floor());
    println!("| quantity | value |\n|---|---:|");
    println!("| Newton iterations, device (all realizations) | {dev_its} |");
    println!("| Newton iterations, CPU | {cpu_its} |");
    println!(
        "| assemblies (iterations, predictor and error-estimate solves) | {} |",
        st.assemblies
    );
    println!("| factorisation attempts | {} |", st.factorizations);
    println!(
        "| of them failed (not positive definite: the shift ladder's lower rungs) | {} |",
        st.failed_factorizations
    );
    println!(
        "| **factorisation attempts per Newton iteration** | **{:.2}** |",
        st.factorizations as f64 / dev_its.max(1) as f64
    );
    println!(
        "| failed attempts per iteration | {:.2} |",
        st.failed_factorizations as f64 / dev_its.max(1) as f64
    );
    println!("| solves | {} |", st.solves);
    println!(
        "| server rounds (submissions with a readback) | {} |",
        st.rounds
    );
    println!("| converged on the device | {conv} of {count} |");
    println!("| largest tension difference to CPU Newton (force scale) | {dt:.1e} |");
    println!("| largest D_far difference to CPU Newton (relative) | {dd:.1e} |");
    println!("| wall time, device batch, s | {dev_s:.2} |");
    println!("| wall time, CPU Newton, s | {cpu_s:.2} |");
    if gpu.desc.software {
        println!("\nThe adapter is a software one: its wall time is the CPU emulating a GPU and says nothing about a GPU's speed.");
    }
}
