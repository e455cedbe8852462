//! Accuracy studies of issue 3, reproducible by one command each (tables in Markdown on stdout):
//!
//!   cargo run --release --example accuracy -- tolerances [ND] [TOL,TOL,...]
//!   cargo run --release --example accuracy -- stopping-rules [SEEDS] [ND,ND,...] [ENERGY_REL]
//!   cargo run --release --example accuracy -- precision [ND] [MAX_ITER]
//!
//! Every error is measured against the f64 Newton reference (force tolerance 1e-12) of the same
//! network: rel = (D_far - D_far_newton) / |D_far_newton|. `est` is the record's d_far_err_est
//! (minus one Newton correction) relative to |D_far_newton|.

use fibernet::model::energy::Terms;
use fibernet::model::network::Network;
use fibernet::model::observe::observe;
use fibernet::model::scene::Scene;
use fibernet::run::newton_reference;
use fibernet::solve::newton::d_far_correction;
use fibernet::solve::{relax, relax_terms, Method, Relaxed, SolveOptions, Stop};
use rayon::prelude::*;
use std::time::Instant;

fn scene(nd: usize, seed: u64) -> Scene {
    Scene {
        nd,
        seed,
        ..Scene::default()
    }
}

struct Row {
    d_far: f64,
    rel: f64,
    est: f64,
    residual: f64,
    iters: usize,
    status: String,
    wall: f64,
}

fn status_of<T>(r: &Relaxed<T>) -> String {
    let mut s: Vec<String> = r
        .steps
        .iter()
        .map(|s| format!("{:?}", s.status).to_lowercase())
        .collect();
    s.dedup();
    s.join("+")
}

fn solve_row<T: fibernet::real::Real>(
    net: &Network,
    terms: Option<&Terms<T>>,
    opts: &SolveOptions,
    d_ref: f64,
) -> Row {
    let t0 = Instant::now();
    let r: Relaxed<T> = match terms {
        Some(t) => relax_terms(net, t, opts),
        None => relax(net, opts),
    };
    let wall = t0.elapsed().as_secs_f64();
    let t64 = Terms::<f64>::new(net);
    let u: Vec<f64> = r.u.iter().map(|x| x.to_f64()).collect();
    let o = observe(net, &t64, &u);
    let est = d_far_correction(net, &t64, &u).map_or(f64::NAN, |c| -c);
    Row {
        d_far: o.d_far,
        rel: (o.d_far - d_ref) / d_ref.abs(),
        est: est / d_ref.abs(),
        residual: o.residual,
        iters: r.steps.iter().map(|s| s.iterations).sum(),
        status: status_of(&r),
        wall,
    }
}

fn opts(method: Method, stop: Stop, max_iter: usize) -> SolveOptions {
    SolveOptions {
        method,
        stop,
        max_iter,
        predictor: false,
        step_control: false,
        step_rule: fibernet::solve::STEP_RULE,
        presolve: None,
        factorization: Default::default(),
        params: Default::default(),
    }
}

fn list<T: std::str::FromStr>(s: Option<&String>, default: &str) -> Vec<T> {
    s.map_or(default, |s| s.as_str())
        .split(',')
        .map(|x| x.parse().ok().expect("bad list"))
        .collect()
}

fn reference(net: &Network) -> (f64, f64) {
    let t0 = Instant::now();
    let d = newton_reference(net).expect("Newton reference converges");
    (d, t0.elapsed().as_secs_f64())
}

fn tolerances(args: &[String]) {
    let nd: usize = args.first().map_or(20, |s| s.parse().unwrap());
    let tols: Vec<f64> = list(args.get(1), "1e-5,1e-6,1e-7,1e-8");
    let net = Network::build(&scene(nd, 0)).unwrap();
    let (d_ref, w_ref) = reference(&net);
    println!("W: R2=25, p=0.55, kappa=1e-6, model 1, N_d={nd}, seed 0; D_far(Newton) = {d_ref:.12e} ({w_ref:.1} s)\n");
    println!("| method | stop | status | residual | iterations | rel. D_far error | est. (rel.) | wall s |");
    println!("|---|---|---|---|---|---|---|---|");
    let mut cases = vec![];
    for m in [Method::Cg, Method::Fire] {
        for &t in &tols {
            cases.push((m, t));
        }
    }
    let rows: Vec<_> = cases
        .par_iter()
        .map(|&(m, t)| {
            (
                m,
                t,
                solve_row::<f64>(&net, None, &opts(m, Stop::Force(t), 2_000_000), d_ref),
            )
        })
        .collect();
    for (m, t, r) in rows {
        println!(
            "| {} | force:{t:e} | {} | {:.2e} | {} | {:+.2e} | {:+.2e} | {:.1} |",
            m.name(),
            r.status,
            r.residual,
            r.iters,
            r.rel,
            r.est,
            r.wall
        );
    }
}

fn stopping_rules(args: &[String]) {
    let seeds: u64 = args.first().map_or(3, |s| s.parse().unwrap());
    let nds: Vec<usize> = list(args.get(1), "1,5,20");
    let tol: f64 = args.get(2).map_or(1e-7, |s| s.parse().unwrap());
    println!("R2=25, p=0.55, kappa=1e-6, model 1; CG with --stop energy-rel:{tol:e} against f64 Newton (force 1e-12)\n");
    println!("| N_d | seed | D_far (Newton) | D_far (CG energy-rel) | rel. error | est. (rel.) | final residual | CG iterations | CG wall s | Newton wall s |");
    println!("|---|---|---|---|---|---|---|---|---|---|");
    let cases: Vec<(usize, u64)> = nds
        .iter()
        .flat_map(|&nd| (0..seeds).map(move |s| (nd, s)))
        .collect();
    let rows: Vec<_> = cases
        .par_iter()
        .map(|&(nd, seed)| {
            let net = Network::build(&scene(nd, seed)).unwrap();
            let (d_ref, w_ref) = reference(&net);
            let r = solve_row::<f64>(
                &net,
                None,
                &opts(Method::Cg, Stop::EnergyRel(tol), 2_000_000),
                d_ref,
            );
            (nd, seed, d_ref, w_ref, r)
        })
        .collect();
    let mut worst: Vec<(usize, f64)> = vec![];
    for (nd, seed, d_ref, w_ref, r) in rows {
        println!(
            "| {nd} | {seed} | {d_ref:.6e} | {:.6e} | {:+.2e} | {:+.2e} | {:.1e} | {} | {:.1} | {w_ref:.1} |",
            r.d_far, r.rel, r.est, r.residual, r.iters, r.wall
        );
        match worst.iter_mut().find(|w| w.0 == nd) {
            Some(w) => w.1 = w.1.max(r.rel.abs()),
            None => worst.push((nd, r.rel.abs())),
        }
    }
    println!();
    for (nd, w) in worst {
        println!("worst |rel. error| at N_d = {nd}: {w:.2e}");
    }
}

fn precision(args: &[String]) {
    let nd: usize = args.first().map_or(20, |s| s.parse().unwrap());
    let max_iter: usize = args.get(1).map_or(200_000, |s| s.parse().unwrap());
    let net = Network::build(&scene(nd, 0)).unwrap();
    let (d_ref, _) = reference(&net);
    println!(
        "R2=25, p=0.55, kappa=1e-6, model 1, N_d={nd}, seed 0; D_far(f64 Newton) = {d_ref:.12e}"
    );
    println!("cap {max_iter} iterations per protocol step\n");
    println!("| method | precision | formulation | stop | status | residual | iterations | rel. D_far error | wall s |");
    println!("|---|---|---|---|---|---|---|---|---|");
    let mut cases = vec![];
    for m in [Method::Cg, Method::Fire] {
        for naive in [false, true] {
            for tol in [2e-5, 1e-6] {
                cases.push((m, naive, tol));
            }
        }
    }
    let rows: Vec<_> = cases
        .par_iter()
        .map(|&(m, naive, tol)| {
            let mut t = Terms::<f32>::new(&net);
            t.naive = naive;
            let r = solve_row(&net, Some(&t), &opts(m, Stop::Force(tol), max_iter), d_ref);
            (m, naive, tol, r)
        })
        .collect();
    for (m, naive, tol, r) in rows {
        println!(
            "| {} | f32 | {} | force:{tol:e} | {} | {:.2e} | {} | {:+.2e} | {:.1} |",
            m.name(),
            if naive {
                "naive (absolute positions)"
            } else {
                "displacement"
            },
            r.status,
            r.residual,
            r.iters,
            r.rel,
            r.wall
        );
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.first().map(String::as_str) {
        Some("tolerances") => tolerances(&args[1..]),
        Some("stopping-rules") => stopping_rules(&args[1..]),
        Some("precision") => precision(&args[1..]),
        _ => {
            eprintln!("usage: accuracy tolerances|stopping-rules|precision [ARGS] (see the file's header)");
            std::process::exit(2);
        }
    }
}
