//! Newton on the device, counted: realizations through the device Newton, against CPU Newton on
//! the same networks, with what the device did per Newton iteration and how full its slots were.
//!
//!   cargo run --release --example device_newton -- [R2] [COUNT] [ND] [FACTOR] [SLOTS] [refill|norefill] [chord=RHO] > results/gpu/device-newton-R2.md
//!
//! FACTOR: `sparse` (the default, the device's copy of the CPU's factor, `gpu::newton_sparse`)
//! or `band` (`gpu::newton`). SLOTS: realizations on the device at once (default COUNT: one
//! batch), refilled as they finish unless `norefill` is given (the sparse factor then runs
//! batches of SLOTS one after another; the band always refills). `chord=RHO` turns on chord
//! steps (`NewtonParams::chord`: the last factor reused after a full step that cut the residual
//! to RHO of what it was) on the device and the CPU alike. Defaults: R2 = 10 (r1 = 0.4 R2), 16 realizations (placements and annuli 0..COUNT), N_d = 2,
//! p = 0.55, kappa 1e-6, model 1, the default Newton protocol (predictor, step control, force
//! 1e-12). Needs an f64 adapter (lavapipe counts: its times are the CPU emulating a GPU).

use fibernet::gpu::newton::relax_newton_with;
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
    let factor = args.get(3).map_or("sparse", String::as_str);
    assert!(
        matches!(factor, "band" | "sparse"),
        "FACTOR is band or sparse, not {factor}"
    );
    let slots = (arg(4, count as f64) as usize).max(1);
    let refill = match args.get(5).map(String::as_str) {
        None | Some("refill") => true,
        Some("norefill") => false,
        Some(x) => panic!("the sixth argument is refill, norefill or nothing, not {x}"),
    };
    let chord: f64 = match args.get(6) {
        None => 0.0,
        Some(a) => a
            .strip_prefix("chord=")
            .and_then(|x| x.parse().ok())
            .unwrap_or_else(|| panic!("the seventh argument is chord=RHO, not {a}")),
    };
    assert!(refill || factor == "sparse", "the band always refills");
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
    let mut opts = SolveOptions::default_for::<f64>(Method::Newton);
    opts.params.newton.chord = chord;
    let refs: Vec<&Network> = nets.iter().collect();
    let t0 = Instant::now();
    let (dev, st) = if factor == "sparse" {
        let gopts = GpuOptions {
            slots: Some(slots),
            refill,
            ..GpuOptions::default()
        };
        let (out, st) = relax_newton_sparse(&gpu, &refs, &opts, &gopts);
        if let Some(e) = out.error {
            panic!("device Newton: {e}");
        }
        let dev: Vec<Relaxed<f64>> = out.results.into_iter().map(Option::unwrap).collect();
        (dev, st)
    } else {
        relax_newton_with(&gpu, &refs, &opts, slots, &|| gpu.failure()).expect("device Newton")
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
        "Made by `cargo run --release --example device_newton -- {r2} {count} {nd} {factor} {slots}{}{}` on {} (the device's {factor} factor).\n",
        if refill { "" } else { " norefill" },
        if chord > 0.0 { format!("{} chord={chord}", if refill { " refill" } else { "" }) } else { String::new() },
        gpu.desc
    );
    let how = if slots >= count {
        "in one batch".to_string()
    } else if refill {
        format!("through {slots} slots, each taking the next realization as its own finishes")
    } else {
        format!("in batches of {slots}, one after another")
    };
    let protocol = if chord > 0.0 {
        format!("the default Newton protocol with chord steps at {chord}")
    } else {
        "the default Newton protocol".to_string()
    };
    println!("{count} realizations {how} (R2 = {r2}, r1 = {}, N_d = {nd}, p = 0.55, kappa 1e-6, model 1, placements and annuli 0..{count}), {protocol}; the same networks with CPU Newton (its default factorisation, the same protocol) one after another on one thread.\n", (0.4 * r2).floor());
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
    let evals: usize = dev
        .iter()
        .flat_map(|r| &r.steps)
        .map(|s| s.force_evals)
        .sum();
    println!("| trial-point evaluations (energy and forces), all | {evals} |");
    if factor == "sparse" {
        println!(
            "| of them on the device (the full steps' and curves' first, in the request that solves for them) | {} |",
            st.evaluations
        );
        println!(
            "| host CPU per realization (its Newton without the linear algebra, its symbolic analyses; per-thread CPU time) | {:.1} ms |",
            1e3 * st.host_cpu_s / count.max(1) as f64
        );
    }
    if factor == "sparse" {
        println!(
            "| realizations that waited for slots of their own (an image larger than the slots' room) | {} |",
            st.deferred
        );
        println!(
            "| server thread CPU (uploads, submissions, read-backs, replies; per-thread CPU time) per request | {:.1} us |",
            1e6 * st.server_cpu_s / st.requests.max(1) as f64
        );
    }
    println!(
        "| server rounds (submissions with a readback) | {} |",
        st.rounds
    );
    let requests = st.requests;
    println!(
        "| requests (on the sparse factor a factorisation and its solve are one) | {requests} |"
    );
    println!(
        "| slot-rounds (rounds times the slots on the device) | {} |",
        st.slot_rounds
    );
    println!(
        "| **occupancy** (requests over slot-rounds) | **{:.1} %** |",
        100.0 * requests as f64 / st.slot_rounds.max(1) as f64
    );
    println!(
        "| the longest realization's requests (no schedule takes fewer rounds) | {} |",
        st.longest
    );
    println!(
        "| rounds at best: the longer of that and requests over slots | {} |",
        st.longest.max(requests.div_ceil(slots.min(count) as u64))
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
