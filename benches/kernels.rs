//! `cargo bench --bench kernels [-- OUT.md]`: the per-term kernels of a Newton iteration on W
//! realizations, in f64: one energy-and-forces evaluation, one energy-only evaluation (the line
//! search's) and one Hessian assembly, each by the build that `forces`, `energy` and
//! `Pattern::assemble` dispatch to on this CPU (four terms at a time with AVX2 where it has
//! it) against the portable build, one after the other in one run; the two are checked to
//! agree bit for bit. Writes markdown to OUT.md (default `target/kernels.md`); the committed
//! run is `results/bench/kernels.md`.

use fibernet::model::energy::{energy, energy_portable, forces, forces_portable, Terms};
use fibernet::model::network::Network;
use fibernet::model::scene::Scene;
use fibernet::solve::newton::{Factorization, Pattern};
use fibernet::solve::{relax, Method, SolveOptions};
use std::fmt::Write as _;
use std::time::Instant;

/// Median over `rounds` of the mean time of `reps` calls of `f`, in microseconds.
fn time_us(rounds: usize, reps: usize, mut f: impl FnMut()) -> f64 {
    let mut t: Vec<f64> = (0..rounds)
        .map(|_| {
            let t0 = Instant::now();
            for _ in 0..reps {
                f();
            }
            t0.elapsed().as_secs_f64() * 1e6 / reps as f64
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[rounds / 2]
}

fn main() {
    let out = std::env::args()
        .skip(1)
        .find(|a| a.ends_with(".md"))
        .unwrap_or_else(|| "target/kernels.md".into());
    let avx2 = cfg!(target_arch = "x86_64") && {
        #[cfg(target_arch = "x86_64")]
        {
            std::is_x86_feature_detected!("avx2")
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            false
        }
    };
    let mut md = String::new();
    writeln!(
        md,
        "# Per-term kernels on W\n\nMade by `cargo bench --bench kernels -- \
         results/bench/kernels.md` (one thread; W realizations placement = annulus = k, each \
         relaxed by the default Newton first and evaluated at its final state and final rest \
         lengths). Times are medians of 15 rounds of 400 calls, in microseconds; `dispatched` \
         is what `forces`, `energy` and `Pattern::assemble` (the default node-block pattern) run \
         on this CPU (AVX2: {avx2}), `portable` the build for \
         CPUs without it, timed one after the other per realization. Every result agreed bit \
         for bit.\n\n| k | bonds | hinges | forces, portable | forces, dispatched | x | \
         energy, portable | energy, dispatched | x | assembly, portable | assembly, dispatched | x \
         |\n|---|---|---|---|---|---|---|---|---|---|---|---|"
    )
    .unwrap();
    let (mut sf, mut se, mut sa) = (Vec::new(), Vec::new(), Vec::new());
    for k in 0..4u64 {
        let scene = Scene {
            nd: 20,
            placement: k,
            annulus: k,
            ..Scene::default()
        };
        let net = Network::build(&scene).expect("W builds");
        let r = relax::<f64>(&net, &SolveOptions::default_for::<f64>(Method::Newton));
        let terms = Terms::<f64>::new(&net);
        let rest = terms.rest_at(net.steps, net.steps);
        let (mut fa, mut fb) = (vec![0.0; r.u.len()], vec![0.0; r.u.len()]);
        let (ea, eb) = (
            forces(&terms, &rest, &r.u, &mut fa),
            forces_portable(&terms, &rest, &r.u, &mut fb),
        );
        let same = fa.iter().zip(&fb).all(|(a, b)| a.to_bits() == b.to_bits())
            && ea.total().to_bits() == eb.total().to_bits()
            && energy(&terms, &rest, &r.u).total().to_bits()
                == energy_portable(&terms, &rest, &r.u).total().to_bits();
        let pat = Pattern::with_factorization(&terms, Factorization::NodeBlockSimplicial);
        let (mut va, mut vb) = (Vec::new(), vec![0.0; pat.nnz()]);
        pat.assemble(&terms, &rest, &r.u, &mut va);
        pat.assemble_portable(&terms, &rest, &r.u, &mut vb);
        let same = same && va.iter().zip(&vb).all(|(a, b)| a.to_bits() == b.to_bits());
        assert!(same, "the builds disagree on realization {k}");
        let fp = time_us(15, 400, || {
            forces_portable(&terms, &rest, &r.u, &mut fb);
        });
        let fd = time_us(15, 400, || {
            forces(&terms, &rest, &r.u, &mut fa);
        });
        let ep = time_us(15, 400, || {
            std::hint::black_box(energy_portable(&terms, &rest, &r.u));
        });
        let ed = time_us(15, 400, || {
            std::hint::black_box(energy(&terms, &rest, &r.u));
        });
        let ap = time_us(15, 400, || {
            vb.iter_mut().for_each(|v| *v = 0.0);
            pat.assemble_portable(&terms, &rest, &r.u, &mut vb);
        });
        let ad = time_us(15, 400, || {
            pat.assemble(&terms, &rest, &r.u, &mut va);
        });
        sa.push(ap / ad);
        sf.push(fp / fd);
        se.push(ep / ed);
        writeln!(
            md,
            "| {k} | {} | {} | {fp:.1} | {fd:.1} | {:.2} | {ep:.1} | {ed:.1} | {:.2} | {ap:.1} \
             | {ad:.1} | {:.2} |",
            terms.n_bonds(),
            terms.n_triplets(),
            fp / fd,
            ep / ed,
            ap / ad
        )
        .unwrap();
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    writeln!(
        md,
        "\nMean speed-up: forces {:.2}x, energy {:.2}x, assembly {:.2}x.",
        mean(&sf),
        mean(&se),
        mean(&sa)
    )
    .unwrap();
    std::fs::write(&out, &md).expect("writes the report");
    print!("{md}");
}
