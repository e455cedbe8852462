//! Per-iteration trace of the Newton reference solver over the protocol of one realization:
//!
//!   cargo run --release --example newton_trace -- R2 ND SEED [STEP] [MAXIT] [R1]
//!
//! R1 is scaled with R2 (12 at R2 = 25) unless given, p = 0.55, kappa = 1e-6, model 1; SEED sets the placement
//! and annulus streams. STEP = 0 traces every protocol step, otherwise only that one. Each line:
//! residual (relative to the force scale), energy decrease, Levenberg–Marquardt lambda after the
//! iteration, force evaluations, and whether the stretch-restoring curved step was taken; one
//! summary line per protocol step on stderr.
use fibernet::model::energy::Terms;
use fibernet::model::network::Network;
use fibernet::model::scene::Scene;
use fibernet::solve::newton::{NewtonState, Pattern};
use fibernet::solve::{Minimizer, Problem};

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let num = |i: usize, d: f64| a.get(i).and_then(|s| s.parse().ok()).unwrap_or(d);
    let r2 = num(1, 25.0);
    let scene = Scene {
        r2,
        r1: num(6, (r2 * 12.0 / 25.0).round()),
        nd: num(2, 1.0) as usize,
        placement: num(3, 0.0) as u64,
        annulus: num(3, 0.0) as u64,
        ..Scene::default()
    };
    let only = num(4, 0.0) as u32;
    let maxit = num(5, 20000.0) as usize;
    let net = Network::build(&scene).unwrap();
    let t = Terms::<f64>::new(&net);
    let pat = Pattern::new(&t);
    eprintln!(
        "nodes {} free dofs {} Hessian nnz {}",
        net.nodes.len(),
        pat.n(),
        pat.nnz()
    );
    let mut u = vec![0.0; 2 * net.nodes.len()];
    let t0 = std::time::Instant::now();
    for s in 1..=net.steps {
        let rest = t.rest_at(s, net.steps);
        let p = Problem {
            terms: &t,
            rest: &rest,
            scale: net.force_scale(),
        };
        let mut m = NewtonState::init(&p, &pat, u, Default::default());
        let mut stop = "iteration cap";
        while m.iter < maxit {
            let (e0, ev0, c0) = (m.energy, m.evals, m.curved);
            let go = m.step(&p);
            let r = p.residual(m.forces());
            if only == 0 || only == s {
                println!(
                    "step {s} it {} res {r:.3e} dE {:.3e} lambda {:.1e} evals {} curved {}",
                    m.iter,
                    e0 - m.energy,
                    m.lambda,
                    m.evals - ev0,
                    m.curved - c0
                );
            }
            if r < 1e-12 {
                stop = "converged";
                break;
            }
            if !go {
                stop = "stopped";
                break;
            }
        }
        eprintln!(
            "step {s}: {stop} after {} its ({} curved), res {:.3e}, E {:.6e}, {:.2}s",
            m.iter,
            m.curved,
            p.residual(m.forces()),
            m.energy,
            t0.elapsed().as_secs_f64()
        );
        u = m.into_u();
        if only == s {
            break;
        }
    }
}
