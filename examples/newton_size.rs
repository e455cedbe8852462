//! Newton before and after the tangent predictor and the node-block supernodal factorisation,
//! on R2 = 25 and R2 = 50 (R1 = 0.48 R2 as in the size study of `fibernet bench`; p = 0.55,
//! kappa_tilde = 1e-6, model 1, N_d = 1 and 20).
//!
//!   cargo run --release --example newton_size -- [SEEDS] > results/accuracy/newton-size.md
//!
//! SEEDS realizations per row (default 3; placement = annulus = k). "Before" is plain Newton with
//! faer's automatic (simplicial, scalar AMD) factorisation, the solver before these changes;
//! "after" is the tangent predictor with the default factorisation. Both stop at force 1e-12.
//! The two end states are compared by bond tensions (`src/solve/basin.rs`).

use fibernet::model::energy::Terms;
use fibernet::model::network::Network;
use fibernet::model::observe::observe;
use fibernet::model::scene::Scene;
use fibernet::solve::basin::{max_tension_difference, tensions, BASIN_DT};
use fibernet::solve::newton::Factorization;
use fibernet::solve::{relax, Method, SolveOptions};
use std::time::Instant;

struct Run {
    wall: f64,
    iterations: usize,
    d_far: f64,
    tensions: Vec<f64>,
    converged: bool,
    /// Worst step status when not converged.
    status: String,
}

fn run(net: &Network, opts: &SolveOptions) -> Run {
    let t0 = Instant::now();
    let r = relax::<f64>(net, opts);
    let wall = t0.elapsed().as_secs_f64();
    let terms = Terms::<f64>::new(net);
    Run {
        wall,
        iterations: r.steps.iter().map(|s| s.iterations).sum(),
        d_far: observe(net, &terms, &r.u).d_far,
        tensions: tensions(&terms, &r.u),
        converged: r.converged(),
        status: format!("{:?}", r.worst_status()).to_lowercase(),
    }
}

fn main() {
    let seeds: u64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(3);
    let before = SolveOptions {
        factorization: Factorization::Auto,
        predictor: false,
        ..SolveOptions::default_for::<f64>(Method::Newton)
    };
    let after = SolveOptions::default_for::<f64>(Method::Newton);
    let t0 = Instant::now();
    let mut lines = Vec::new();
    for r2 in [25.0, 50.0] {
        for nd in [1usize, 20] {
            let (mut wb, mut wa, mut ib, mut ia) = (0.0, 0.0, 0usize, 0usize);
            let (mut same, mut worst) = (0, 0.0f64);
            let (mut conv_b, mut conv_a) = (0, 0);
            let mut notes = Vec::new();
            let mut nodes = 0;
            for k in 0..seeds {
                let scene = Scene {
                    r2,
                    // As the size study of `fibernet bench`: R1 = 0.48 R2, rounded down.
                    r1: (0.48 * r2).floor(),
                    nd,
                    placement: k,
                    annulus: k,
                    ..Scene::default()
                };
                let net = Network::build(&scene).expect("scene builds");
                nodes = net.nodes.len();
                let b = run(&net, &before);
                let a = run(&net, &after);
                wb += b.wall;
                wa += a.wall;
                ib += b.iterations;
                ia += a.iterations;
                conv_b += b.converged as usize;
                conv_a += a.converged as usize;
                for (what, x) in [("before", &b), ("after", &a)] {
                    if !x.converged {
                        notes.push(format!("k = {k} {what}: {}", x.status));
                    }
                }
                let dt = max_tension_difference(&a.tensions, &b.tensions, net.force_scale());
                if dt <= BASIN_DT {
                    same += 1;
                    worst = worst.max(((a.d_far - b.d_far) / b.d_far).abs());
                }
                eprintln!(
                    "R2 {r2} N_d {nd} k {k}: before {:.1} s {} it, after {:.1} s {} it",
                    b.wall, b.iterations, a.wall, a.iterations
                );
            }
            let s = seeds as f64;
            lines.push(format!(
                "| {r2} | {nodes} | {nd} | {:.2} | {:.0} | {:.2} | {:.0} | {:.2} | {conv_b}/{seeds}, {conv_a}/{seeds} | {same}/{seeds} | {worst:.1e} | {} |",
                wb / s,
                ib as f64 / s,
                wa / s,
                ia as f64 / s,
                wb / wa,
                if notes.is_empty() {
                    "—".to_string()
                } else {
                    notes.join("; ")
                }
            ));
        }
    }
    println!("# Newton on R2 = 25 and 50, before and after\n");
    println!(
        "Made by `cargo run --release --example newton_size -- {seeds}` ({:.0} s, one thread). R1 = 0.48 R2 rounded down (the size study's), p = 0.55, κ̃ = 1e-6, model 1, 10 steps, force 1e-12, {seeds} realizations per row (placement = annulus = k). \
         Before: plain Newton, faer's automatic factorisation (simplicial on these networks). After: the tangent predictor and the node-block supernodal factorisation (both the defaults now). \
         Same minimum: bond tensions within {BASIN_DT:e} of the force scale (`src/solve/basin.rs`); where they differ, one of the two left the branch (`results/accuracy/basins.md`).\n",
        t0.elapsed().as_secs_f64()
    );
    println!("| R2 | nodes | N_d | before: s per realization | before: iterations | after: s per realization | after: iterations | speed-up | converged (before, after) | same minimum | worst \\|ΔD_far\\|/D_far in it | not converged |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
    for l in lines {
        println!("{l}");
    }
}
