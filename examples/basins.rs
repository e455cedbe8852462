//! Basin identity on the workload W (R2 = 25, p = 0.55, kappa_tilde = 1e-6, model 1, N_d = 20):
//! which solver settings end in the same minimum as the reference, the floor of that comparison,
//! and the D_far error within the basin.
//!
//!   cargo run --release --example basins -- [N] [SETTINGS] > results/accuracy/basins.md
//!
//! N realizations (default 100: the committed W grid, placements 0..9 x annuli 0..9); SETTINGS a
//! comma-separated subset of the names below (default all but cg and fire, which take a minute
//! or more per realization on W).
//!
//! Every solved realization is kept in `target/basins-cache/SETTING-K.json`, so a killed run
//! resumes; the cache is keyed by the setting's name only, so delete it after changing a setting
//! or the solver.
//!
//! Two states of one network at the same final rest lengths are the same minimum when every
//! bond's tension agrees within `BASIN_DT` of the dipole force scale (`fibernet::solve::basin`).

use fibernet::analysis::stats::{bootstrap_mean_ci, DEFAULT_LEVEL};
use fibernet::model::energy::Terms;
use fibernet::model::network::Network;
use fibernet::model::observe::observe;
use fibernet::model::scene::Scene;
use fibernet::solve::basin::{compare, BASIN_DT};
use fibernet::solve::{relax_from, Method, Presolve, SolveOptions, Start, Stop};
use rand::{Rng, SeedableRng};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::time::Instant;

struct Setting {
    name: &'static str,
    what: &'static str,
    method: Method,
    stop: Stop,
    steps: u32,
    predictor: bool,
    /// Newton only: protocol step control (`SolveOptions::step_control`).
    control: bool,
    /// Perturb the start by this much (uniform in [-a, a] per free coordinate).
    perturb: f64,
    /// Newton only: a loose FIRE/CG stage before Newton in every protocol step (the hybrid
    /// path's numerics).
    presolve: Option<Presolve>,
}

const SETTINGS: [Setting; 19] = [
    Setting {
        name: "default",
        what: "Newton with the tangent predictor and protocol step control, 10 steps, force 1e-12 (the defaults)",
        method: Method::Newton,
        stop: Stop::Force(1e-12),
        steps: 10,
        predictor: true,
        control: true,
        perturb: 0.0,
        presolve: None,
    },
    Setting {
        name: "newton",
        what: "Newton, 10 steps, force 1e-12 (the reference of every error fibernet reported so far)",
        method: Method::Newton,
        stop: Stop::Force(1e-12),
        steps: 10,
        predictor: false,
        control: false,
        perturb: 0.0,
        presolve: None,
    },
    Setting {
        name: "newton-perturbed",
        what: "the same from a start perturbed by 1e-13 (the floor: rounding-level differences)",
        method: Method::Newton,
        stop: Stop::Force(1e-12),
        steps: 10,
        predictor: false,
        control: false,
        perturb: 1e-13,
        presolve: None,
    },
    Setting {
        name: "newton-1e-9",
        what: "Newton, 10 steps, force 1e-9",
        method: Method::Newton,
        stop: Stop::Force(1e-9),
        steps: 10,
        predictor: false,
        control: false,
        perturb: 0.0,
        presolve: None,
    },
    Setting {
        name: "predictor",
        what: "Newton with the tangent predictor, 10 steps, force 1e-12",
        method: Method::Newton,
        stop: Stop::Force(1e-12),
        steps: 10,
        predictor: true,
        control: false,
        perturb: 0.0,
        presolve: None,
    },
    Setting {
        name: "predictor-1e-9",
        what: "Newton with the tangent predictor, 10 steps, force 1e-9",
        method: Method::Newton,
        stop: Stop::Force(1e-9),
        steps: 10,
        predictor: true,
        control: false,
        perturb: 0.0,
        presolve: None,
    },
    Setting {
        name: "newton-40-steps",
        what: "plain Newton on a protocol four times finer (40 steps), force 1e-12",
        method: Method::Newton,
        stop: Stop::Force(1e-12),
        steps: 40,
        predictor: false,
        control: false,
        perturb: 0.0,
        presolve: None,
    },
    Setting {
        name: "quasi-static",
        what: "Newton with the tangent predictor, 40 steps, force 1e-12 (the branch a finer protocol follows)",
        method: Method::Newton,
        stop: Stop::Force(1e-12),
        steps: 40,
        predictor: true,
        control: false,
        perturb: 0.0,
        presolve: None,
    },
    Setting {
        name: "cg",
        what: "CG f64, 10 steps, force 1e-8",
        method: Method::Cg,
        stop: Stop::Force(1e-8),
        steps: 10,
        predictor: false,
        control: false,
        perturb: 0.0,
        presolve: None,
    },
    Setting {
        name: "fire",
        what: "FIRE f64, 10 steps, force 1e-8",
        method: Method::Fire,
        stop: Stop::Force(1e-8),
        steps: 10,
        predictor: false,
        control: false,
        perturb: 0.0,
        presolve: None,
    },
    Setting {
        name: "cg-conventional",
        what: "CG f64, 10 steps, the conventional stop energy-rel:1e-7 (the authors' rule)",
        method: Method::Cg,
        stop: Stop::EnergyRel(1e-7),
        steps: 10,
        predictor: false,
        control: false,
        perturb: 0.0,
        presolve: None,
    },
    Setting {
        name: "cg-1e-6",
        what: "CG f64, 10 steps, force 1e-6",
        method: Method::Cg,
        stop: Stop::Force(1e-6),
        steps: 10,
        predictor: false,
        control: false,
        perturb: 0.0,
        presolve: None,
    },
    Setting {
        name: "fire-1e-6",
        what: "FIRE f64, 10 steps, force 1e-6",
        method: Method::Fire,
        stop: Stop::Force(1e-6),
        steps: 10,
        predictor: false,
        control: false,
        perturb: 0.0,
        presolve: None,
    },
    hybrid("hybrid-fire-1e-3", "FIRE f64 to force 1e-3, then Newton to 1e-12, in every one of 10 steps", Method::Fire, 1e-3),
    hybrid("hybrid-fire-1e-4", "FIRE f64 to force 1e-4, then Newton to 1e-12, in every one of 10 steps", Method::Fire, 1e-4),
    hybrid("hybrid-fire-1e-5", "FIRE f64 to force 1e-5, then Newton to 1e-12, in every one of 10 steps", Method::Fire, 1e-5),
    hybrid("hybrid-cg-1e-4", "CG f64 to force 1e-4, then Newton to 1e-12, in every one of 10 steps", Method::Cg, 1e-4),
    Setting {
        predictor: true,
        ..hybrid("hybrid-fire-1e-3-predictor", "the tangent predictor, then FIRE f64 to force 1e-3, then Newton to 1e-12, in every one of 10 steps (the hybrid's default)", Method::Fire, 1e-3)
    },
    Setting {
        predictor: true,
        ..hybrid("hybrid-fire-1e-4-predictor", "the tangent predictor, then FIRE f64 to force 1e-4, then Newton to 1e-12, in every one of 10 steps (the hybrid's default)", Method::Fire, 1e-4)
    },
];

const fn hybrid(name: &'static str, what: &'static str, method: Method, tol: f64) -> Setting {
    Setting {
        name,
        what,
        method: Method::Newton,
        stop: Stop::Force(1e-12),
        steps: 10,
        predictor: false,
        control: false,
        perturb: 0.0,
        presolve: Some(Presolve {
            method,
            stop: Stop::Force(tol),
        }),
    }
}

#[derive(Serialize, Deserialize)]
struct Out {
    u: Vec<f64>,
    /// The minimum the state belongs to: `u` itself when it is force-converged to 1e-9,
    /// otherwise where Newton (force 1e-12, final rest lengths) goes from `u`.
    basin_u: Vec<f64>,
    d_far: f64,
    converged: bool,
    iterations: usize,
    presolve_iterations: usize,
    /// Newton iterations that classifying a loose end state took (0 for a converged one).
    polish_iterations: usize,
    wall: f64,
}

/// Residual below which a state is its own minimum for the basin test (the tension error of a
/// state is about its residual; `BASIN_DT` is 1e-6).
const OWN_MINIMUM: f64 = 1e-9;

fn solve(scene: &Scene, s: &Setting, seed: u64) -> Out {
    let net = Network::build(&Scene {
        steps: s.steps,
        ..scene.clone()
    })
    .expect("W builds");
    let mut opts = SolveOptions::default_for::<f64>(s.method);
    opts.stop = s.stop;
    opts.predictor = s.predictor;
    opts.step_control = s.control;
    opts.presolve = s.presolve;
    let terms = Terms::<f64>::new(&net);
    let start = if s.perturb > 0.0 {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let fixed = net.fixed_mask();
        let u: Vec<f64> = (0..2 * net.nodes.len())
            .map(|q| {
                if fixed[q / 2] {
                    0.0
                } else {
                    s.perturb * (2.0 * rng.random::<f64>() - 1.0)
                }
            })
            .collect();
        Start::At {
            step: 1,
            u,
            prev: None,
        }
    } else {
        Start::Reference
    };
    let t0 = Instant::now();
    let r = relax_from(&net, &terms, &opts, start, &mut |_, _| {});
    let wall = t0.elapsed().as_secs_f64();
    let o = observe(&net, &terms, &r.u);
    let residual = r.steps.last().map_or(f64::NAN, |st| st.residual);
    let (basin_u, polish_iterations) = if residual <= OWN_MINIMUM {
        (r.u.clone(), 0)
    } else {
        let newton = SolveOptions::default_for::<f64>(Method::Newton);
        let start = Start::At {
            step: net.steps,
            u: r.u.clone(),
            prev: None,
        };
        let p = relax_from(&net, &terms, &newton, start, &mut |_, _| {});
        let it = p.steps.iter().map(|st| st.iterations).sum();
        (p.u, it)
    };
    Out {
        d_far: o.d_far,
        converged: r.converged(),
        iterations: r.steps.iter().map(|s| s.iterations).sum(),
        presolve_iterations: r.steps.iter().map(|s| s.presolve_iterations).sum(),
        polish_iterations,
        u: r.u,
        basin_u,
        wall,
    }
}

/// One realization under one setting, read from the cache folder when a previous (possibly
/// killed) run already solved it, else solved and written there atomically.
fn solve_cached(cache: &Path, scene: &Scene, s: &Setting, k: usize) -> Out {
    let file = cache.join(format!("{}-{k}.json", s.name));
    if let Some(o) = std::fs::read_to_string(&file)
        .ok()
        .and_then(|t| serde_json::from_str::<Out>(&t).ok())
    {
        return o;
    }
    let o = solve(scene, s, 1000 + k as u64);
    let tmp = file.with_extension("tmp");
    std::fs::write(&tmp, serde_json::to_string(&o).expect("serialises")).expect("cache writes");
    std::fs::rename(&tmp, &file).expect("cache renames");
    o
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        f64::NAN
    } else {
        v[v.len() / 2]
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(100);
    let names: Vec<String> = args.get(2).map_or_else(
        || {
            SETTINGS
                .iter()
                .filter(|s| s.method == Method::Newton)
                .map(|s| s.name.to_string())
                .collect()
        },
        |s| s.split(',').map(str::to_string).collect(),
    );
    let settings: Vec<&Setting> = SETTINGS
        .iter()
        .filter(|s| names.iter().any(|n| n == s.name))
        .collect();
    let scenes: Vec<Scene> = (0..n as u64)
        .map(|k| Scene {
            nd: 20,
            placement: k / 10,
            annulus: k % 10,
            ..Scene::default()
        })
        .collect();
    // Every solved realization is kept here, so a killed run resumes where it stopped.
    let cache = Path::new("target/basins-cache");
    std::fs::create_dir_all(cache).expect("cache folder");
    let t0 = Instant::now();
    // results[realization][setting]
    let results: Vec<Vec<Out>> = scenes
        .par_iter()
        .enumerate()
        .map(|(k, sc)| {
            settings
                .iter()
                .map(|s| solve_cached(cache, sc, s, k))
                .collect()
        })
        .collect();
    let total: f64 = results.iter().flatten().map(|o| o.wall).sum();
    let this_run = t0.elapsed().as_secs_f64();
    println!("# Basin identity on W\n");
    println!(
        "Made by `cargo run --release --example basins -- {n} {}` ({total:.0} s of solving in all, summed over realizations, one thread each; this invocation {this_run:.0} s, the rest read back from `target/basins-cache`).\n",
        names.join(",")
    );
    println!(
        "A state whose final residual is above {OWN_MINIMUM:e} (CG, FIRE at loose stops) is classified by the minimum Newton reaches from it at the final rest lengths; its D_far error is its own, unpolished.\n"
    );
    println!(
        "W = R2 = 25, p = 0.55, κ̃ = 1e-6, model 1, N_d = 20; realizations placement k/10, annulus k%10 (k < {n}), the committed W grid. \
         Two converged states are **the same minimum** when every bond's tension k (L − r) agrees within {BASIN_DT:e} of the dipole force scale (0.1); see `src/solve/basin.rs` for why tensions and not positions (zero-energy mechanisms leave positions undetermined: the max |Δu| column shows it).\n"
    );
    for s in &settings {
        println!("- `{}`: {}", s.name, s.what);
    }
    for (ri, reference) in ["newton", "quasi-static"].iter().enumerate() {
        let Some(r) = settings.iter().position(|s| s.name == *reference) else {
            continue;
        };
        println!(
            "\n## Against `{reference}`{}\n",
            if ri == 0 {
                ""
            } else {
                " (the branch a four times finer protocol follows)"
            }
        );
        println!("| setting | converged | same minimum | max tension difference / force scale (median, max) | max \\|Δu\\| (median, max) | worst \\|ΔD_far\\|/D_far within the basin | ensemble ⟨D_far⟩ error / 95% half-width | iterations (median) | presolve iterations (median) | time per realization (median, s) |");
        println!("|---|---|---|---|---|---|---|---|---|---|");
        let ref_d: Vec<f64> = results.iter().map(|v| v[r].d_far).collect();
        let ref_ci = bootstrap_mean_ci(&ref_d, 10_000, DEFAULT_LEVEL, 1).ok();
        for (j, s) in settings.iter().enumerate() {
            let mut same = 0;
            let mut conv = 0;
            let mut dx = Vec::new();
            let mut dt = Vec::new();
            let mut worst: f64 = 0.0;
            let mut d = Vec::new();
            for (v, sc) in results.iter().zip(&scenes) {
                let net = Network::build(sc).expect("W builds");
                let terms = Terms::<f64>::new(&net);
                let scale = net.force_scale();
                let (a, b) = (&v[j], &v[r]);
                conv += a.converged as usize;
                let c = compare(&terms, scale, &a.basin_u, &b.basin_u, a.d_far, b.d_far);
                dx.push(c.max_dx);
                dt.push(c.max_dt);
                if c.same {
                    same += 1;
                    worst = worst.max(c.rel_d_far);
                }
                d.push(a.d_far);
            }
            let mean_err = ref_ci.as_ref().map_or(f64::NAN, |ci| {
                (d.iter().sum::<f64>() / d.len() as f64 - ci.mean) / ci.half_width()
            });
            let maxdx = dx.iter().cloned().fold(0.0, f64::max);
            let maxdt = dt.iter().cloned().fold(0.0, f64::max);
            println!(
                "| `{}` | {conv}/{n} | {same}/{n} | {:.1e}, {:.1e} | {:.1e}, {:.1e} | {:.1e} | {:+.3} | {:.0} | {:.0} | {:.2} |",
                s.name,
                median(dt.clone()),
                maxdt,
                median(dx.clone()),
                maxdx,
                worst,
                mean_err,
                median(results.iter().map(|v| v[j].iterations as f64).collect()),
                median(results.iter().map(|v| v[j].presolve_iterations as f64).collect()),
                median(results.iter().map(|v| v[j].wall).collect()),
            );
        }
    }
}
