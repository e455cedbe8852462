//! The host's share of the device Newton, measured on the CPU: what each realization's worker
//! thread does itself when the device does its linear algebra (`gpu::newton_sparse`).
//!
//!   cargo run --release --example host_share -- [COUNT] > results/gpu/host-share.md
//!
//! Each W realization (R2 = 25, p = 0.55, kappa 1e-6, model 1, N_d = 20; placement = annulus =
//! k for k < COUNT, default 8) runs the default Newton through a `Linear` that does the CPU's
//! own assembly, factorisation and solves and times them; the realization's time on its
//! thread (wall time on an otherwise idle core: this machine's per-thread CPU clock,
//! `gpu::newton::thread_cpu_ns`, ticks in 4 ms steps) less that time is what the device path
//! leaves on the host
//! (line searches and their evaluations, the predictor's and the step control's bookkeeping),
//! to which the device path adds the symbolic analysis and slot image that its room pass makes
//! (timed here as the device path makes them), and for a realization that takes a slot after
//! the first ones (refill) a second, its worker's: the first slots' workers take the room
//! pass's. One thread, no device: no
//! contention with an emulated GPU (on lavapipe the same per-thread time is inflated by the
//! emulator's threads on the same cores).

use fibernet::gpu::sparse::SlotImage;
use fibernet::model::energy::Terms;
use fibernet::model::network::Network;
use fibernet::model::scene::Scene;
use fibernet::solve::newton::{solve_in_place, Factor, Factorization, Linear, Pattern};
use fibernet::solve::{relax_prepared, Method, Prepared, SolveOptions, Start};
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// The CPU's linear algebra behind the `Linear` seam, timed.
struct Timed {
    pat: Pattern,
    terms: Terms<f64>,
    st: Mutex<(Vec<f64>, Vec<f64>, Factor, f64)>,
}

impl Timed {
    fn timed<R>(&self, f: impl FnOnce(&mut (Vec<f64>, Vec<f64>, Factor, f64)) -> R) -> R {
        let mut st = self.st.lock().expect("lock");
        let t0 = Instant::now();
        let r = f(&mut st);
        st.3 += t0.elapsed().as_secs_f64();
        r
    }
}

impl Linear for Timed {
    fn dofs(&self) -> &[u32] {
        self.pat.dofs()
    }
    fn n(&self) -> usize {
        self.pat.n()
    }
    fn assemble(&self, u: Vec<f64>, frac: f64) -> f64 {
        self.timed(|(vals, _, _, _)| {
            let rest = self.terms.rest_at_fraction(frac);
            self.pat.assemble(&self.terms, &rest, &u, vals);
            self.pat.diag_scale(vals)
        })
    }
    fn factor(&self, mu: f64) -> bool {
        self.timed(|(vals, work, f, _)| self.pat.factor_into(vals, mu, work, f))
    }
    fn solve(&self, rhs: &mut [f64]) {
        self.timed(|(_, _, f, _)| solve_in_place(f, rhs))
    }
}

fn main() {
    let count: u64 = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(8);
    let opts = SolveOptions::default_for::<f64>(Method::Newton);
    println!("# The device Newton's host share, measured on the CPU\n");
    println!(
        "Made by `cargo run --release --example host_share -- {count}` (one thread; W realizations placement = annulus = k). Per realization: its time on one thread (wall time, the machine otherwise idle) through the default Newton with the CPU's linear algebra behind the `Linear` seam, the time inside that linear algebra (assembly, factorisations, solves), the difference (what the device path leaves on the worker), and one symbolic analysis with its slot image as the device path makes them (one per realization that takes a slot at the start, whose worker takes the room pass's; two per realization that takes a slot later, whose worker makes its own). Milliseconds.\n"
    );
    println!("| k | iterations | Newton, all | linear algebra | host Newton | symbolic + image | host share, first slots (Newton + 1 image) | host share, refilled (Newton + 2 images) |\n|---|---|---|---|---|---|---|---|");
    let (mut shares, mut first, mut cpu_total) = (Vec::new(), Vec::new(), 0.0);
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
        drop(im);
        let f = pat.new_factor().expect("a factor");
        let lin = Arc::new(Timed {
            pat,
            terms: terms.clone(),
            st: Mutex::new((Vec::new(), Vec::new(), f, 0.0)),
        });
        let c0 = Instant::now();
        let prep = Prepared::with_linear(&terms, &opts, lin.clone());
        let r = relax_prepared(&net, &terms, &prep, &opts, Start::Reference, &mut |_, _| {});
        let cpu_s = c0.elapsed().as_secs_f64();
        assert!(r.converged(), "realization {k} converged");
        let lin_s = lin.st.lock().expect("lock").3;
        let host = cpu_s - lin_s;
        let share = host + 2.0 * image_s;
        cpu_total += cpu_s + image_s;
        shares.push(share);
        first.push(host + image_s);
        let its: usize = r.steps.iter().map(|s| s.iterations).sum();
        println!(
            "| {k} | {its} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} |",
            1e3 * cpu_s,
            1e3 * lin_s,
            1e3 * host,
            1e3 * image_s,
            1e3 * (host + image_s),
            1e3 * share
        );
    }
    shares.sort_by(f64::total_cmp);
    let median = shares[shares.len() / 2];
    let mean = shares.iter().sum::<f64>() / shares.len() as f64;
    let cpu_mean = cpu_total / shares.len() as f64;
    let first_mean = first.iter().sum::<f64>() / first.len() as f64;
    println!(
        "\nHost share per realization, refilled: median {:.1} ms, mean {:.1} ms; the CPU Newton's own time per realization (its linear algebra included, without the device path's second symbolic analysis): mean {:.1} ms. Host cores running only these shares cap the device path at about {:.0} W realizations/s on 16 cores (16 / mean), whatever the device's speed: {:.1}x what the same 16 cores give running CPU Newton at this mean ({:.0}/s), if both scale linearly.",
        1e3 * median,
        1e3 * mean,
        1e3 * cpu_mean,
        16.0 / mean,
        cpu_mean / mean,
        16.0 / cpu_mean
    );
    println!(
        "\nFor realizations that take a slot at the start (a batch that fits in the slots at once): mean {:.1} ms, capping 16 cores at about {:.0}/s, {:.1}x.",
        1e3 * first_mean,
        16.0 / first_mean,
        cpu_mean / first_mean
    );
}
