//! Newton's linear algebra on the workload W (R2 = 25, p = 0.55, kappa_tilde = 1e-6, model 1,
//! N_d = 20), per factorisation variant: the one-off cost of the pattern and its symbolic
//! analysis, the fill of L, and per iteration the numeric factorisation, the triangular solves,
//! the Hessian assembly and one force evaluation. A fully occupied lattice (p = 1, the pattern
//! every W realization's pattern is a subset of) stands for one symbolic analysis shared by all
//! realizations of a size: its numeric factorisation is what each iteration would then cost.
//!
//!   cargo run --release --example factor -- [N] > results/accuracy/factorization.md
//!
//! N realizations (default 10; placement k, annulus k). Each is first relaxed (Newton with the
//! tangent predictor, force 1e-12) and the Hessian is taken at its final state, where the last
//! iterations of a solve are; timings are medians of repeats on one thread.

use fibernet::model::energy::{forces, Terms};
use fibernet::model::network::Network;
use fibernet::model::observe::observe;
use fibernet::model::scene::Scene;
use fibernet::solve::basin::{max_tension_difference, tensions, BASIN_DT};
use fibernet::solve::newton::{solve_in_place, Factorization, Pattern};
use fibernet::solve::{relax, Method, SolveOptions};
use std::time::Instant;

fn median_time(reps: usize, mut f: impl FnMut()) -> f64 {
    let mut t: Vec<f64> = (0..reps)
        .map(|_| {
            let t0 = Instant::now();
            f();
            t0.elapsed().as_secs_f64()
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[reps / 2]
}

#[derive(Default, Clone)]
struct Row {
    setup: Vec<f64>,
    fill: Vec<f64>,
    factor: Vec<f64>,
    solve: Vec<f64>,
    assemble: Vec<f64>,
    forces: Vec<f64>,
    /// Largest |x - x_auto| / |x_auto| of the solution against the default variant.
    agree: f64,
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// Times every piece of one Newton iteration of `terms` at `u` (rest lengths `rest`) with
/// pattern variant `kind`; returns the row entries and the solution of H x = F.
fn measure(
    terms: &Terms<f64>,
    rest: &[f64],
    u: &[f64],
    kind: Factorization,
    reps: usize,
    row: &mut Row,
) -> Vec<f64> {
    let mut pat = None;
    row.setup.push(median_time(3, || {
        pat = Some(Pattern::with_factorization(terms, kind))
    }));
    let pat = pat.expect("pattern");
    let mut vals = Vec::new();
    row.assemble.push(median_time(reps, || {
        pat.assemble(terms, rest, u, &mut vals)
    }));
    let mut work = Vec::new();
    // A tiny shift makes the factorisation succeed at a state where H is singular (floppy
    // modes); the cost does not depend on it.
    let mu = 1e-12 * pat.diag_scale(&vals);
    // The numeric factorisation into storage allocated once, as Newton's iterations do.
    let mut l = pat.new_factor().expect("a symbolic factorisation");
    assert!(pat.factor_into(&vals, mu, &mut work, &mut l), "factorises");
    row.fill.push(l.nnz() as f64);
    row.factor.push(median_time(reps, || {
        assert!(pat.factor_into(&vals, mu, &mut work, &mut l));
    }));
    let mut f = vec![0.0; u.len()];
    row.forces.push(median_time(reps, || {
        let _ = forces(terms, rest, u, &mut f);
    }));
    let mut rhs0 = Vec::new();
    pat.gather(&f, &mut rhs0);
    let mut x = rhs0.clone();
    row.solve.push(median_time(reps, || {
        x.copy_from_slice(&rhs0);
        solve_in_place(&mut l, &mut x);
    }));
    x
}

/// What the study measures, over all realizations.
struct Study {
    /// Per variant: the pieces of one Newton iteration.
    rows: Vec<Row>,
    /// The shared p = 1 pattern (`auto`).
    full: Row,
    /// Free degrees of freedom of each realization.
    dofs: Vec<f64>,
    /// Whole solves per variant: wall s, iterations, |dD_far|/D_far and max tension difference
    /// against `auto`.
    solves: Vec<Vec<[f64; 4]>>,
}

impl Study {
    fn new() -> Study {
        let kinds = Factorization::ALL.len();
        Study {
            rows: vec![Row::default(); kinds],
            full: Row::default(),
            dofs: Vec::new(),
            solves: vec![Vec::new(); kinds],
        }
    }

    /// Realization `k` of W (placement = annulus = k): relaxed, then solved whole by every
    /// variant, then one iteration's pieces timed at its final state, for every variant and for
    /// the shared pattern.
    fn add(&mut self, k: u64, reps: usize, p: f64) {
        let scene = Scene {
            nd: 20,
            p,
            placement: k,
            annulus: k,
            ..Scene::default()
        };
        let net = Network::build(&scene).expect("W builds");
        let mut opts = SolveOptions::default_for::<f64>(Method::Newton);
        opts.predictor = true;
        let r = relax::<f64>(&net, &opts);
        let terms = Terms::<f64>::new(&net);
        let rest = terms.rest_at(net.steps, net.steps);
        self.dofs
            .push(2.0 * (net.nodes.len() - net.fixed.len()) as f64);
        self.whole_solves(&net, &terms, &opts);
        self.iteration_pieces(&terms, &rest, &r.u, reps);
        // The shared pattern: the same scene at p = 1 (every lattice bond and hinge), at its
        // reference state.
        let full_net = Network::build(&Scene { p: 1.0, ..scene }).expect("p = 1 builds");
        let ft = Terms::<f64>::new(&full_net);
        let frest = ft.rest_at(1, full_net.steps);
        let fu = vec![0.0; 2 * full_net.nodes.len()];
        measure(&ft, &frest, &fu, Factorization::Auto, reps, &mut self.full);
    }

    /// One whole solve of `net` per variant, compared with the first (`auto`).
    fn whole_solves(&mut self, net: &Network, terms: &Terms<f64>, opts: &SolveOptions) {
        let mut ref_t: Vec<f64> = Vec::new();
        let mut ref_d = 0.0;
        for (j, kind) in Factorization::ALL.iter().enumerate() {
            let o = SolveOptions {
                factorization: *kind,
                ..*opts
            };
            let t1 = Instant::now();
            let rk = relax::<f64>(net, &o);
            let wall = t1.elapsed().as_secs_f64();
            let it: usize = rk.steps.iter().map(|s| s.iterations).sum();
            let t = tensions(terms, &rk.u);
            let d = observe(net, terms, &rk.u).d_far;
            if j == 0 {
                ref_t = t.clone();
                ref_d = d;
            }
            let dt = max_tension_difference(&t, &ref_t, net.force_scale());
            self.solves[j].push([wall, it as f64, ((d - ref_d) / ref_d).abs(), dt]);
        }
    }

    /// One Newton iteration's pieces at `u` per variant, and each solution against `auto`'s.
    fn iteration_pieces(&mut self, terms: &Terms<f64>, rest: &[f64], u: &[f64], reps: usize) {
        let mut x_auto: Vec<f64> = Vec::new();
        for (kind, row) in Factorization::ALL.iter().zip(self.rows.iter_mut()) {
            let x = measure(terms, rest, u, *kind, reps, row);
            if *kind == Factorization::Auto {
                x_auto = x;
            } else {
                let norm = x_auto.iter().map(|v| v * v).sum::<f64>().sqrt();
                let diff = x
                    .iter()
                    .zip(&x_auto)
                    .map(|(a, b)| (a - b) * (a - b))
                    .sum::<f64>()
                    .sqrt();
                row.agree = row.agree.max(diff / norm);
            }
        }
    }

    /// The table of one iteration's pieces per variant and for the shared pattern.
    fn print_pieces(&self, n: usize, p: f64, reps: usize, secs: f64) {
        println!("# Newton's linear algebra on W, per factorisation variant\n");
        println!(
            "Made by `cargo run --release --example factor -- {n}{}` ({:.0} s; one thread; {n} W realizations{}, placement = annulus = k; {:.0} free degrees of freedom on average). \
             Each realization is relaxed first (Newton with the tangent predictor, force 1e-12) and the Hessian taken at its final state. \
             Times are medians of {reps} repeats, then averaged over realizations, in milliseconds. \
             The shared pattern is the p = 1 network of the same scene: every lattice bond and hinge, the pattern each W realization's pattern is contained in, so one symbolic analysis could serve every realization of the size; its numeric factorisation is what an iteration would cost with it.\n",
            if p == Scene::default().p { String::new() } else { format!(" {p}") },
            secs,
            if p == Scene::default().p { String::new() } else { format!(" at p = {p}") },
            mean(&self.dofs)
        );
        println!("| variant | pattern + symbolic analysis (once per realization) | entries of L | numeric factorisation | two triangular solves | Hessian assembly | one force evaluation | solution against `auto` (max relative) |");
        println!("|---|---|---|---|---|---|---|---|");
        let ms = |v: &[f64]| format!("{:.2}", 1e3 * mean(v));
        for (kind, row) in Factorization::ALL.iter().zip(&self.rows) {
            println!(
                "| `{}` | {} | {:.0} | {} | {} | {} | {} | {} |",
                kind.name(),
                ms(&row.setup),
                mean(&row.fill),
                ms(&row.factor),
                ms(&row.solve),
                ms(&row.assemble),
                ms(&row.forces),
                if *kind == Factorization::Auto {
                    "—".to_string()
                } else {
                    format!("{:.1e}", row.agree)
                }
            );
        }
        let full = &self.full;
        println!(
            "| shared p = 1 pattern (`auto`) | {} (once per size) | {:.0} | {} | {} | {} | {} | — |",
            ms(&full.setup),
            mean(&full.fill),
            ms(&full.factor),
            ms(&full.solve),
            ms(&full.assemble),
            ms(&full.forces),
        );
    }

    /// The table of whole solves per variant.
    fn print_solves(&self, n: usize) {
        println!("\n## Whole W solves per variant\n");
        println!(
            "Newton with the tangent predictor, 10 steps, force 1e-12, on the same {n} realizations, variants run one after another per realization. \
             Same minimum: every bond tension within {BASIN_DT:e} of the force scale of `auto`'s (`src/solve/basin.rs`).\n"
        );
        println!("| variant | time per realization (mean, s) | x `auto` | iterations (mean) | same minimum as `auto` | worst \\|ΔD_far\\|/D_far in it |");
        println!("|---|---|---|---|---|---|");
        let base = mean(&self.solves[0].iter().map(|r| r[0]).collect::<Vec<_>>());
        for (kind, v) in Factorization::ALL.iter().zip(&self.solves) {
            let wall = mean(&v.iter().map(|r| r[0]).collect::<Vec<_>>());
            let same: Vec<&[f64; 4]> = v.iter().filter(|r| r[3] <= BASIN_DT).collect();
            println!(
                "| `{}` | {:.3} | {:.2} | {:.0} | {}/{} | {:.1e} |",
                kind.name(),
                wall,
                base / wall,
                mean(&v.iter().map(|r| r[1]).collect::<Vec<_>>()),
                same.len(),
                v.len(),
                same.iter().map(|r| r[2]).fold(0.0, f64::max),
            );
        }
    }
}

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(10);
    // Bond occupation (default W's, the scene default; 1 measures the undiluted lattice, whose fill is largest).
    let p: f64 = std::env::args()
        .nth(2)
        .and_then(|s| s.parse().ok())
        .unwrap_or(Scene::default().p);
    let reps = 15;
    let mut study = Study::new();
    let t0 = Instant::now();
    for k in 0..n as u64 {
        study.add(k, reps, p);
        eprintln!("realization {k} done ({:.0} s)", t0.elapsed().as_secs_f64());
    }
    study.print_pieces(n, p, reps, t0.elapsed().as_secs_f64());
    study.print_solves(n);
}
