//! The device's sparse factorisation (`gpu::sparse`) timed on W networks: factorisations and
//! solves of whole batches per second at several batch sizes, against the CPU Newton's own
//! factorisation of the same matrices on this machine (one thread, and that rate times the
//! machine's cores as the all-core estimate). What the device Newton's factor would cost there,
//! measured before it is wired into the device Newton.
//!
//!   cargo run --release --example sparse_factor -- [BATCH ...] > results/gpu/<device>/sparse-factor.md
//!
//! Defaults: batches of 64, 256 and 1,024 (a batch that does not fit the adapter's binding
//! limit is reported and skipped). Networks: 16 distinct W realizations (R2 = 25, p = 0.55,
//! kappa 1e-6, N_d = 20, placements and annuli 0..16), repeated to fill a batch; each Hessian at
//! the reference state with step 1's rest lengths, shifted by 1e-6 of its largest diagonal
//! entry (every one factors). Each time is the median of 5 rounds after one warm-up round. On a
//! software adapter (lavapipe) the device's times are the CPU emulating a GPU.

use fibernet::gpu::sparse::SparseBatch;
use fibernet::gpu::Gpu;
use fibernet::model::energy::Terms;
use fibernet::model::network::Network;
use fibernet::model::scene::Scene;
use fibernet::solve::newton::{solve_in_place, Factorization, Pattern};
use std::time::Instant;

fn median_s(mut f: impl FnMut()) -> f64 {
    f();
    let mut t: Vec<f64> = (0..5)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64()
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[2]
}

fn main() {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let cmd = std::iter::once("cargo run --release --example sparse_factor".to_string())
        .chain((!args.is_empty()).then(|| "--".to_string()))
        .chain(args.iter().map(|a| a.to_string()))
        .collect::<Vec<_>>()
        .join(" ");
    let batches = if args.is_empty() {
        vec![64, 256, 1024]
    } else {
        args
    };
    let gpu = Gpu::open().expect("a GPU adapter");
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let w: Vec<(Pattern, Vec<f64>, f64)> = (0..16u64)
        .map(|i| {
            let net = Network::build(&Scene {
                placement: i,
                annulus: i,
                ..Scene::default()
            })
            .expect("W builds");
            let t = Terms::<f64>::new(&net);
            let pat = Pattern::with_factorization(&t, Factorization::NodeBlockSimplicial);
            let mut vals = Vec::new();
            pat.assemble(&t, &t.rest_at(1, 10), &vec![0.0; 2 * t.n_nodes], &mut vals);
            let mu = 1e-6 * pat.diag_scale(&vals);
            (pat, vals, mu)
        })
        .collect();
    // The CPU Newton's factorisation and solve of the same matrices, one thread.
    let mut cpu_factor = 0.0;
    let mut cpu_solve = 0.0;
    for (pat, vals, mu) in &w {
        let mut f = pat.new_factor().expect("symbolic");
        let mut work = Vec::new();
        cpu_factor += median_s(|| {
            assert!(pat.factor_into(vals, *mu, &mut work, &mut f));
        });
        let mut x = vec![1.0; pat.n()];
        cpu_solve += median_s(|| solve_in_place(&mut f, &mut x));
    }
    let (cpu_factor, cpu_solve) = (cpu_factor / w.len() as f64, cpu_solve / w.len() as f64);
    println!("# The device's sparse factorisation on W\n");
    println!(
        "Made by `{cmd}` on {} ({cores} CPU cores). The CPU Newton's own factorisation of the same matrices: {:.3} ms per factorisation and {:.3} ms per solve on one thread, so about {:.0} factorisations/s on {cores} cores if they scale linearly (an estimate, not a measurement of all cores).\n",
        gpu.desc,
        1e3 * cpu_factor,
        1e3 * cpu_solve,
        cores as f64 / cpu_factor
    );
    println!("| batch | device factorisation round ms | factorisations/s | x all-core CPU estimate | device solve round ms | solves/s | dispatches per factorisation |");
    println!("|---:|---:|---:|---:|---:|---:|---:|");
    for b in batches {
        let pats: Vec<&Pattern> = (0..b).map(|i| &w[i % w.len()].0).collect();
        let mut dev = match SparseBatch::new(&gpu, &pats) {
            Ok(d) => d,
            Err(e) => {
                println!("| {b} | skipped: {e} | | | | | |");
                continue;
            }
        };
        let vals: Vec<&[f64]> = (0..b).map(|i| w[i % w.len()].1.as_slice()).collect();
        let shifts: Vec<f64> = (0..b).map(|i| w[i % w.len()].2).collect();
        dev.set_values(&vals);
        let fact = median_s(|| {
            let ok = dev.factor(&shifts).expect("the device factorises");
            assert!(ok.iter().all(|&o| o), "a W Hessian did not factor");
        });
        let rhs: Vec<Vec<f64>> = pats.iter().map(|p| vec![1.0; p.n()]).collect();
        let refs: Vec<&[f64]> = rhs.iter().map(|v| v.as_slice()).collect();
        let solve = median_s(|| {
            dev.solve(&refs).expect("the device solves");
        });
        let rate = b as f64 / fact;
        println!(
            "| {b} | {:.2} | {rate:.0} | {:.2} | {:.2} | {:.0} | {} |",
            1e3 * fact,
            rate * cpu_factor / cores as f64,
            1e3 * solve,
            b as f64 / solve,
            dev.factor_dispatches()
        );
    }
    println!("\nA round is one submission for the whole batch and its read-back (the factorisations' flags; for the solves every realization's solution). The Hessians' values are uploaded once, outside the timed rounds; the device Newton assembles them on the device, in the same submission as the factorisation (`sparse_assemble`).");
}
