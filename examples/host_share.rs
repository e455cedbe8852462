//! The host's share of the device Newton, measured on the CPU: what each realization's worker
//! thread does itself when the device does its linear algebra (`gpu::newton_sparse`).
//!
//!   cargo run --release --example host_share -- [COUNT] > results/gpu/host-share.md
//!
//! Each W realization (R2 = 25, p = 0.55, kappa 1e-6, model 1, N_d = 20; placement = annulus =
//! k for k < COUNT, default 8) runs the default Newton through `solve::newton::CpuLinear` (the
//! CPU's own assembly, factorisation and solves behind the `Linear` seam, timed), twice: with
//! every line-search evaluation on the host, and with the full steps' and curves' first trial
//! points evaluated by the linear algebra in the request that solves for them, as the device
//! does (`sparse_eval`). The realization's time on its thread (wall time on an otherwise idle
//! core: this machine's per-thread CPU clock, `gpu::newton::thread_cpu_ns`, ticks in 4 ms
//! steps) less the linear algebra's is what the device path leaves on the host (the rest of
//! the line searches, the predictor's and the step control's bookkeeping), to which the
//! device path adds the symbolic analysis and slot image, made once per realization (by the
//! room pass for the first slots, by its worker for a realization that takes a slot later),
//! timed here as the device path makes them. One thread, no device: no contention with an
//! emulated GPU (on lavapipe the same per-thread time is inflated by the emulator's threads on
//! the same cores).

use fibernet::gpu::sparse::{SlotImage, SlotRoom};
use fibernet::model::energy::Terms;
use fibernet::model::network::Network;
use fibernet::model::scene::Scene;
use fibernet::solve::newton::{CpuLinear, Factorization, Pattern};
use fibernet::solve::{relax_prepared, Method, Prepared, SolveOptions, Start};
use std::sync::Arc;
use std::time::Instant;

/// Realization `net`'s Newton through the CPU's linear algebra behind the `Linear` seam,
/// evaluating the full steps' and curves' first trial points there where `evaluate`: its
/// iterations, its time on this thread and the time inside the linear algebra.
fn timed(
    net: &Network,
    terms: &Terms<f64>,
    opts: &SolveOptions,
    evaluate: bool,
) -> (usize, f64, f64, usize, usize) {
    let lin = Arc::new(CpuLinear::new(terms, evaluate));
    let c0 = Instant::now();
    let prep = Prepared::with_linear(terms, opts, lin.clone());
    let r = relax_prepared(net, terms, &prep, opts, Start::Reference, &mut |_, _| {});
    let all = c0.elapsed().as_secs_f64();
    assert!(r.converged(), "converged");
    let its = r.steps.iter().map(|s| s.iterations).sum();
    let evals = r.steps.iter().map(|s| s.force_evals).sum();
    (its, all, lin.seconds(), evals, lin.evaluations())
}

fn main() {
    let count: u64 = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(8);
    let opts = SolveOptions::default_for::<f64>(Method::Newton);
    println!("# The device Newton's host share, measured on the CPU\n");
    println!(
        "Made by `cargo run --release --example host_share -- {count}` (one thread; W realizations placement = annulus = k). Per realization: its time on one thread (wall time, the machine otherwise idle) through the default Newton with the CPU's linear algebra behind the `Linear` seam (`solve::newton::CpuLinear`), the time inside that linear algebra, and the difference: what the device path leaves on the worker. Twice: with every line-search evaluation on the host (`host evals`), and with the full step's and the curve's first trial points evaluated by the linear algebra in the same request, as the device does (`device evals`; timed inside the linear algebra). Then the symbolic analysis with its slot image, as the device path makes it once per realization. The host share is the host Newton with the device's evaluations plus that image. Milliseconds (after one untimed run of realization 0); `evals` is all the trial points' evaluations, `by device` those the linear algebra made.\n"
    );
    println!("| k | iterations | evals | by device | Newton, all | host Newton, host evals | host Newton, device evals | symbolic + image | host share | slot MB |\n|---|---|---|---|---|---|---|---|---|---|");
    let (mut before, mut shares, mut cpu_total) = (Vec::new(), Vec::new(), 0.0);
    let mut largest = SlotRoom::default();
    // One untimed run first: the first realization would pay the process's page faults.
    let warm = Network::build(&Scene {
        nd: 20,
        ..Scene::default()
    })
    .expect("W builds");
    timed(&warm, &Terms::new(&warm), &opts, true);
    for k in 0..count {
        let scene = Scene {
            nd: 20,
            placement: k,
            annulus: k,
            ..Scene::default()
        };
        let net = Network::build(&scene).expect("W builds");
        let terms = Terms::<f64>::new(&net);
        let t0 = Instant::now();
        let pat = Pattern::with_factorization(&terms, Factorization::NodeBlockSimplicial);
        let im = SlotImage::with_assembly(&pat, &terms, 64).expect("an image");
        let image_s = t0.elapsed().as_secs_f64();
        let room = SlotRoom::of(&im);
        largest = largest.max(room);
        drop((im, pat));
        let (its, cpu_s, lin_s, evals, _) = timed(&net, &terms, &opts, false);
        let (its_d, all_d, lin_d, evals_d, by_dev) = timed(&net, &terms, &opts, true);
        assert_eq!(
            (its, evals),
            (its_d, evals_d),
            "realization {k}: the same path"
        );
        let (host, host_d) = (cpu_s - lin_s, all_d - lin_d);
        cpu_total += cpu_s + image_s;
        before.push(host + image_s);
        shares.push(host_d + image_s);
        println!(
            "| {k} | {its} | {evals} | {by_dev} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.2} |",
            1e3 * cpu_s,
            1e3 * host,
            1e3 * host_d,
            1e3 * image_s,
            1e3 * (host_d + image_s),
            room.bytes() as f64 / 1e6,
        );
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let (mean_d, mean_h) = (mean(&shares), mean(&before));
    shares.sort_by(f64::total_cmp);
    let median = shares[shares.len() / 2];
    let cpu_mean = cpu_total / shares.len() as f64;
    println!(
        "\nHost share per realization: median {:.1} ms, mean {:.1} ms (with every evaluation on the host: mean {:.1} ms); the CPU Newton's own time per realization (its linear algebra and one symbolic analysis included): mean {:.1} ms. Host cores running only these shares cap the device path at about {:.0} W realizations/s on 16 cores (16 / mean; {:.0}/s with every evaluation on the host), whatever the device's speed: {:.1}x what the same 16 cores give running CPU Newton at this mean ({:.0}/s), if both scale linearly ({:.1}x with every evaluation on the host).",
        1e3 * median,
        1e3 * mean_d,
        1e3 * mean_h,
        1e3 * cpu_mean,
        16.0 / mean_d,
        16.0 / mean_h,
        cpu_mean / mean_d,
        16.0 / cpu_mean,
        cpu_mean / mean_h
    );
    let binding = 4u64 << 30;
    let grown = largest.grown(1.0 / 16.0);
    println!(
        "\n`slot MB` is the f64 storage the realization takes in the device Newton's sparse batch (`SlotRoom::bytes`: the Hessian's values, L, the solves' vectors, the terms, the assembly's scratch and the evaluation's arrays): the largest here, {:.2} MB, puts {} slots in a 4 GiB binding ({} with the 1/16 margin the slots get where later realizations refill them, {:.2} MB).",
        largest.bytes() as f64 / 1e6,
        binding / largest.bytes().max(1),
        binding / grown.bytes().max(1),
        grown.bytes() as f64 / 1e6
    );
}
