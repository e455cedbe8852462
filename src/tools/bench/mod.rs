//! Speed against error: throughput of each (backend, method, precision, tolerance) setting on a
//! workload, and the D_far error of its records against an f64 reference solve of the same
//! networks. Timing excludes a warm-up run, repeats several times, and reports median and spread.

use crate::model::network::Network;
use crate::model::scene::Scene;
use crate::run::record::{Provenance, Record};
use crate::run::{run_cpu, Precision};
use crate::solve::{Method, Presolve, SolveOptions, Stop};
use rayon::prelude::*;
use serde::Serialize;
use std::time::Instant;

/// A job of a batch: a network and where it came from.
pub type Job = (Network, Provenance);

/// Something that relaxes a batch with a setting and returns one record per job.
pub type BatchRunner<'a> = dyn Fn(&[Job], &Setting) -> Vec<Record> + 'a;

/// One way of solving.
#[derive(Clone, Debug, Serialize)]
pub struct Setting {
    pub backend: String,
    pub method: Method,
    pub precision: Precision,
    pub stop: Stop,
    pub max_iter: usize,
    /// Newton with the tangent predictor between protocol steps.
    pub predictor: bool,
    /// Newton after a loose FIRE/CG stage in every protocol step (the hybrid path's numerics).
    pub presolve: Option<Presolve>,
}

impl Setting {
    pub fn label(&self) -> String {
        format!(
            "{} {}{}{} {} {}",
            self.backend,
            self.presolve
                .map(|p| format!("{}>", p.describe()))
                .unwrap_or_default(),
            self.method.name(),
            if self.predictor { "+predictor" } else { "" },
            self.precision.name(),
            self.stop.describe()
        )
    }

    pub fn options(&self) -> SolveOptions {
        SolveOptions {
            method: self.method,
            stop: self.stop,
            max_iter: self.max_iter,
            predictor: self.predictor,
            presolve: self.presolve,
            factorization: Default::default(),
            params: Default::default(),
        }
    }
}

/// A named set of realizations.
#[derive(Clone, Debug)]
pub struct Workload {
    pub name: String,
    pub scenes: Vec<Scene>,
}

impl Workload {
    /// `count` realizations of `base`, placement and annulus indices 0..count.
    pub fn new(name: &str, base: &Scene, count: usize) -> Workload {
        let scenes = (0..count as u64)
            .map(|i| Scene {
                placement: base.placement + i,
                annulus: base.annulus + i,
                ..base.clone()
            })
            .collect();
        Workload {
            name: name.to_string(),
            scenes,
        }
    }

    /// The realizations' networks (built in parallel) with their provenance.
    pub fn networks(&self) -> crate::error::Result<Vec<(Network, Provenance)>> {
        self.scenes
            .par_iter()
            .map(|s| {
                Ok((
                    Network::build(s)?,
                    Provenance::cpu("lattice", Some(s.clone())),
                ))
            })
            .collect()
    }
}

/// Relaxes every network of a batch with `setting` on the CPU (rayon over realizations).
pub fn run_batch_cpu(jobs: &[(Network, Provenance)], setting: &Setting) -> Vec<Record> {
    let opts = setting.options();
    jobs.par_iter()
        .map(|(net, prov)| run_cpu(net, prov, &opts, setting.precision))
        .collect()
}

/// The result of timing one setting on one workload.
#[derive(Clone, Debug, Serialize, serde::Deserialize)]
pub struct Measurement {
    pub workload: String,
    pub setting: String,
    pub backend: String,
    pub method: String,
    pub precision: String,
    pub stop: String,
    pub realizations: usize,
    pub repeats: usize,
    pub wall_s_median: f64,
    pub wall_s_min: f64,
    pub wall_s_max: f64,
    /// Realizations per second of wall time (whole batch, all cores).
    pub realizations_per_s: f64,
    /// Sum over realizations of (nodes x iterations), per second.
    pub node_iterations_per_s: f64,
    /// |D_far - D_far_ref| / |D_far_ref|: median and worst over the batch.
    pub err_median: f64,
    pub err_worst: f64,
    pub converged_fraction: f64,
    /// Fraction of the realizations in the reference's basin (bond tensions within
    /// `basin::BASIN_DT` of the force scale).
    #[serde(default)]
    pub basin_fraction: f64,
    /// Worst relative D_far error over the realizations in the reference's basin.
    #[serde(default)]
    pub err_worst_in_basin: f64,
    /// (ensemble mean of D_far - the reference's) / the half-width of the reference mean's 95%
    /// bootstrap interval.
    #[serde(default)]
    pub mean_err_over_ci: f64,
    /// Where the timed records ran, from their `backend` field: e.g. `gpu 8`, or `gpu 6, cpu 2`
    /// when the device left realizations to the CPU (their time is in the row).
    #[serde(default)]
    pub ran_on: String,
}

/// `backend count` per distinct record backend, in first-seen order.
pub fn ran_on(records: &[Record]) -> String {
    let mut seen: Vec<(&str, usize)> = Vec::new();
    for r in records {
        match seen.iter_mut().find(|(b, _)| *b == r.backend) {
            Some((_, n)) => *n += 1,
            None => seen.push((&r.backend, 1)),
        }
    }
    seen.iter()
        .map(|(b, n)| format!("{b} {n}"))
        .collect::<Vec<_>>()
        .join(", ")
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Relative D_far errors of `records` against `reference` D_far values.
pub fn relative_errors(records: &[Record], reference: &[f64]) -> Vec<f64> {
    records
        .iter()
        .zip(reference)
        .map(|(r, &d)| {
            if r.d_far.is_finite() {
                (r.d_far - d).abs() / d.abs().max(f64::MIN_POSITIVE)
            } else {
                f64::INFINITY
            }
        })
        .collect()
}

/// The reference of one realization: its quasi-static D_far and bond tensions
/// ([`crate::run::quasi_static_reference`]).
pub type Reference = (f64, Vec<f64>);

/// Basin agreement of `records` with `reference`: (fraction in the basin, worst relative D_far
/// error within it, ensemble-mean error over the reference mean's 95% half-width).
pub fn basin_columns(
    jobs: &[(Network, Provenance)],
    records: &[Record],
    reference: &[Reference],
) -> (f64, f64, f64) {
    let mut same = 0;
    let mut worst: f64 = 0.0;
    for ((rec, (d_ref, t_ref)), (net, _)) in records.iter().zip(reference).zip(jobs) {
        let Some(t) = &rec.tensions else { continue };
        let dt = crate::solve::basin::max_tension_difference(t, t_ref, net.force_scale());
        if crate::solve::basin::same_basin(dt) && rec.d_far.is_finite() {
            same += 1;
            worst = worst.max((rec.d_far - d_ref).abs() / d_ref.abs());
        }
    }
    let refs: Vec<f64> = reference.iter().map(|r| r.0).collect();
    let mean_err = match crate::analysis::stats::bootstrap_mean_ci(&refs, 2000, 0.95, 3) {
        Ok(ci) if records.iter().all(|r| r.d_far.is_finite()) => {
            let m = records.iter().map(|r| r.d_far).sum::<f64>() / records.len() as f64;
            (m - ci.mean) / ci.half_width()
        }
        _ => f64::NAN,
    };
    (same as f64 / records.len().max(1) as f64, worst, mean_err)
}

/// Times `run` and measures its error: a warm-up on the first realization alone, then `repeats`
/// timed runs of the whole batch. When the warm-up took longer than `budget_s`, nothing more is
/// run and `Err(warm-up seconds)` comes back: the setting is too slow for this plan.
pub fn measure(
    workload: &str,
    jobs: &[(Network, Provenance)],
    setting: &Setting,
    repeats: usize,
    reference: &[Reference],
    run: &BatchRunner,
    budget_s: Option<f64>,
) -> Result<Measurement, f64> {
    let t0 = Instant::now();
    run(&jobs[..1.min(jobs.len())], setting);
    let warm = t0.elapsed().as_secs_f64();
    if budget_s.is_some_and(|b| warm > b) {
        return Err(warm);
    }
    let mut records = Vec::new();
    let mut walls = Vec::with_capacity(repeats);
    for _ in 0..repeats.max(1) {
        let t0 = Instant::now();
        records = run(jobs, setting);
        walls.push(t0.elapsed().as_secs_f64());
    }
    let ref_d: Vec<f64> = reference.iter().map(|r| r.0).collect();
    let mut errs = relative_errors(&records, &ref_d);
    let worst = errs.iter().copied().fold(0.0, f64::max);
    let (basin_fraction, err_worst_in_basin, mean_err_over_ci) =
        basin_columns(jobs, &records, reference);
    let node_iters: f64 = records
        .iter()
        .map(|r| r.n_nodes as f64 * r.iterations.iter().sum::<usize>() as f64)
        .sum();
    let wmin = walls.iter().copied().fold(f64::INFINITY, f64::min);
    let wmax = walls.iter().copied().fold(0.0, f64::max);
    let wmed = median(&mut walls);
    Ok(Measurement {
        workload: workload.to_string(),
        setting: setting.label(),
        backend: setting.backend.clone(),
        method: setting.method.name().to_string(),
        precision: setting.precision.name().to_string(),
        stop: setting.stop.describe(),
        realizations: jobs.len(),
        repeats,
        wall_s_median: wmed,
        wall_s_min: wmin,
        wall_s_max: wmax,
        realizations_per_s: jobs.len() as f64 / wmed,
        node_iterations_per_s: node_iters / wmed,
        err_median: median(&mut errs),
        err_worst: worst,
        converged_fraction: records.iter().filter(|r| r.converged).count() as f64
            / records.len().max(1) as f64,
        basin_fraction,
        err_worst_in_basin,
        mean_err_over_ci,
        ran_on: ran_on(&records),
    })
}

/// CSV of measurements (one header line, one line per measurement).
pub fn to_csv(ms: &[Measurement]) -> String {
    let mut s = String::from(
        "workload,backend,method,precision,stop,realizations,repeats,wall_s_median,wall_s_min,\
         wall_s_max,realizations_per_s,node_iterations_per_s,err_median,err_worst,converged_fraction,\
         setting,basin_fraction,err_worst_in_basin,mean_err_over_ci,ran_on\n",
    );
    for m in ms {
        s += &format!(
            "{},{},{},{},{},{},{},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e},{:.3e},{:.3e},{:.3},{},{:.3},{:.3e},{:.3},\"{}\"\n",
            m.workload,
            m.backend,
            m.method,
            m.precision,
            m.stop,
            m.realizations,
            m.repeats,
            m.wall_s_median,
            m.wall_s_min,
            m.wall_s_max,
            m.realizations_per_s,
            m.node_iterations_per_s,
            m.err_median,
            m.err_worst,
            m.converged_fraction,
            m.setting,
            m.basin_fraction,
            m.err_worst_in_basin,
            m.mean_err_over_ci,
            m.ran_on
        );
    }
    s
}

/// The fastest setting with every realization in the reference's basin and a worst error within
/// it of at most `target`, if any.
pub fn fastest_within(ms: &[Measurement], target: f64) -> Option<&Measurement> {
    ms.iter()
        .filter(|m| {
            m.basin_fraction >= 1.0 && m.err_worst_in_basin <= target && m.converged_fraction > 0.0
        })
        .max_by(|a, b| a.realizations_per_s.total_cmp(&b.realizations_per_s))
}

/// What `fibernet bench` runs.
#[derive(Clone, Debug)]
pub struct BenchPlan {
    pub workloads: Vec<Workload>,
    pub settings: Vec<Setting>,
    pub repeats: usize,
    /// Domain radii of the size-scaling study (Newton f64, one realization each).
    pub scaling_r2: Vec<f64>,
    /// GPU batch sizes of the batch-scaling study (first workload's scene).
    pub batch_sizes: Vec<usize>,
    /// Peak memory bandwidth of the GPU in GB/s for the roofline (None: by adapter name).
    pub peak_gbs: Option<f64>,
    /// Where to rewrite the report after every measurement (None: only at the end).
    pub checkpoint: Option<std::path::PathBuf>,
    /// A setting whose warm-up realization takes longer than this (seconds) is not timed on that
    /// workload, and neither are the tighter tolerances of its series (None: no limit).
    pub warmup_budget_s: Option<f64>,
    /// Measure CPU thread scaling on the first workload.
    pub thread_scaling: bool,
    /// The GPU settings of the batch-size study, each over `batch_sizes` (empty: FIRE f32 at
    /// its default tolerance).
    pub batch_settings: Vec<Setting>,
    /// No measurement starts after this many seconds of the plan (None: no limit): a
    /// time-limited loan ends with a report of what fitted, each skip listed.
    pub deadline_s: Option<f64>,
}

fn setting(backend: &str, method: Method, precision: Precision, stop: Stop) -> Setting {
    Setting {
        backend: backend.to_string(),
        method,
        precision,
        stop,
        max_iter: 2_000_000,
        predictor: false,
        presolve: None,
    }
}

/// The conventional approach: CG stopped on a relative energy change of 1e-7 (the rule of the
/// paper's code).
pub fn conventional(backend: &str) -> Setting {
    setting(backend, Method::Cg, Precision::F64, Stop::EnergyRel(1e-7))
}

/// The settings compared on one backend: every iterative method at four force tolerances in f32
/// and at `f64_tols` in f64, Newton at three, and the conventional rule. GPU settings are
/// included only when `gpu` is true (f64 ones only when `gpu_f64`). Within a series (backend,
/// method, precision) the tolerances tighten.
pub fn settings(cpu: bool, gpu: bool, gpu_f64: bool, f64_tols: &[f64]) -> Vec<Setting> {
    let mut v = Vec::new();
    let iterative = |backend: &str, v: &mut Vec<Setting>, f64_ok: bool| {
        for method in [Method::Fire, Method::Cg] {
            for tol in [1e-3, 1e-4, 1e-5, 1e-6] {
                v.push(setting(backend, method, Precision::F32, Stop::Force(tol)));
            }
            if f64_ok {
                for &tol in f64_tols {
                    v.push(setting(backend, method, Precision::F64, Stop::Force(tol)));
                }
            }
        }
    };
    if cpu {
        v.push(conventional("cpu"));
        for tol in [1e-6, 1e-9, 1e-12] {
            v.push(setting(
                "cpu",
                Method::Newton,
                Precision::F64,
                Stop::Force(tol),
            ));
        }
        for tol in [1e-9, 1e-12] {
            v.push(Setting {
                predictor: true,
                ..setting("cpu", Method::Newton, Precision::F64, Stop::Force(tol))
            });
        }
        iterative("cpu", &mut v, true);
    }
    if gpu {
        iterative("gpu", &mut v, gpu_f64);
    }
    v
}

/// Scaling of cost with system size.
#[derive(Clone, Debug, Serialize, serde::Deserialize)]
pub struct SizePoint {
    pub r2: f64,
    pub n_nodes: usize,
    pub wall_s: f64,
    pub iterations: usize,
}

/// Least-squares slope of log(wall) against log(N): the growth exponent.
pub fn growth_exponent(points: &[SizePoint]) -> f64 {
    let xs: Vec<f64> = points.iter().map(|p| (p.n_nodes as f64).ln()).collect();
    let ys: Vec<f64> = points.iter().map(|p| p.wall_s.ln()).collect();
    let n = xs.len() as f64;
    let (mx, my) = (xs.iter().sum::<f64>() / n, ys.iter().sum::<f64>() / n);
    let sxy: f64 = xs.iter().zip(&ys).map(|(x, y)| (x - mx) * (y - my)).sum();
    let sxx: f64 = xs.iter().map(|x| (x - mx) * (x - mx)).sum();
    sxy / sxx
}

/// Growth exponent of the wall time per iteration in N (NaN with fewer than two points).
pub fn per_iteration_exponent(points: &[SizePoint]) -> f64 {
    if points.len() < 2 {
        return f64::NAN;
    }
    let per: Vec<SizePoint> = points
        .iter()
        .map(|p| SizePoint {
            wall_s: p.wall_s / p.iterations.max(1) as f64,
            ..p.clone()
        })
        .collect();
    growth_exponent(&per)
}

/// Modelled device memory traffic of one FIRE iteration of a realization, in bytes: each bond
/// reads two indices, its reference vector, length, stiffness and rest length and both end
/// displacements and writes its force; each hinge reads three indices, two reference vectors,
/// its constant and three displacements and writes two forces; each node reads its incidence
/// list (about 9 entries of index plus role) and the force slots they name, and reads and
/// writes u, v and f. Floats are `float_bytes` wide, indices 4. A model, not a counter reading.
pub fn modelled_bytes_per_iteration(
    nodes: usize,
    bonds: usize,
    triplets: usize,
    float_bytes: usize,
) -> f64 {
    let w = float_bytes as f64;
    let bond = 8.0 + 5.0 * w + 4.0 * w + 2.0 * w;
    let hinge = 12.0 + 5.0 * w + 6.0 * w + 4.0 * w;
    let node = 9.0 * (8.0 + 2.0 * w) + 12.0 * w;
    bond * bonds as f64 + hinge * triplets as f64 + node * nodes as f64
}

/// Everything `fibernet bench` measured.
#[derive(Clone, Debug, Serialize, serde::Deserialize)]
pub struct BenchReport {
    pub command: String,
    pub cpu_threads: usize,
    pub gpu: Option<String>,
    pub measurements: Vec<Measurement>,
    pub size_scaling: Vec<SizePoint>,
    /// NaN (written as null) when no size was measured.
    #[serde(deserialize_with = "null_as_nan")]
    pub size_exponent: f64,
    pub targets: Vec<TargetRow>,
    /// Settings not timed on a workload (over the warm-up budget), with the reason.
    #[serde(default)]
    pub skipped: Vec<Skipped>,
    /// CPU throughput of the default Newton setting against the number of threads.
    #[serde(default)]
    pub thread_scaling: Vec<ThreadPoint>,
    /// GPU throughput against the number of realizations relaxed together.
    #[serde(default)]
    pub batch_scaling: Vec<BatchPoint>,
}

/// A setting that a plan did not time on a workload, and why.
#[derive(Clone, Debug, Serialize, serde::Deserialize)]
pub struct Skipped {
    pub workload: String,
    pub setting: String,
    pub reason: String,
}

/// One point of the CPU thread scaling.
#[derive(Clone, Debug, Serialize, serde::Deserialize)]
pub struct ThreadPoint {
    pub threads: usize,
    pub wall_s: f64,
    pub realizations_per_s: f64,
    /// Against one thread, same run.
    pub speedup: f64,
}

/// One point of the GPU batch-size scaling, with the modelled memory traffic (the roofline).
#[derive(Clone, Debug, Serialize, serde::Deserialize)]
pub struct BatchPoint {
    pub batch: usize,
    pub setting: String,
    pub wall_s: f64,
    pub realizations_per_s: f64,
    pub node_iterations_per_s: f64,
    /// [`modelled_bytes_per_iteration`] summed over the realizations' iterations, per second.
    pub modelled_gb_per_s: f64,
    /// The device's peak memory bandwidth, when known (`--peak-gbs` or the adapter's name).
    pub peak_gb_per_s: Option<f64>,
}

/// Peak DRAM bandwidth in GB/s of a few datacentre GPUs, by adapter name (vendor sheets; the
/// SXM figure for H100). None for anything else: pass `--peak-gbs`.
pub fn known_peak_gbs(adapter: &str) -> Option<f64> {
    let a = adapter.to_ascii_uppercase();
    [
        ("H200", 4800.0),
        ("H100 PCIE", 2000.0),
        ("H100", 3350.0),
        ("A100-SXM4-80GB", 2039.0),
        ("A100", 1555.0),
        ("L40S", 864.0),
    ]
    .iter()
    .find(|(k, _)| a.contains(k))
    .map(|x| x.1)
}

/// The fastest setting that reaches an error target, and its ratio to the conventional
/// approach measured in the same run.
#[derive(Clone, Debug, Serialize, serde::Deserialize)]
pub struct TargetRow {
    pub workload: String,
    pub target: f64,
    pub fastest: Option<String>,
    pub realizations_per_s: Option<f64>,
    pub speedup_vs_conventional: Option<f64>,
    pub conventional_err_worst: f64,
}

/// Builds the per-target table of a set of measurements.
pub fn target_rows(ms: &[Measurement]) -> Vec<TargetRow> {
    let mut rows = Vec::new();
    let mut names: Vec<&str> = ms.iter().map(|m| m.workload.as_str()).collect();
    names.dedup();
    for w in names {
        let here: Vec<Measurement> = ms.iter().filter(|m| m.workload == w).cloned().collect();
        let conv = here
            .iter()
            .find(|m| m.backend == "cpu" && m.method == "cg" && m.stop.starts_with("energy-rel"));
        for target in [1e-3, 1e-6, 1e-9] {
            let best = fastest_within(&here, target);
            rows.push(TargetRow {
                workload: w.to_string(),
                target,
                fastest: best.map(|b| b.setting.clone()),
                realizations_per_s: best.map(|b| b.realizations_per_s),
                speedup_vs_conventional: match (best, conv) {
                    (Some(b), Some(c)) => Some(b.realizations_per_s / c.realizations_per_s),
                    _ => None,
                },
                conventional_err_worst: conv.map_or(f64::NAN, |c| c.err_worst),
            });
        }
    }
    rows
}

/// The Pareto plot: throughput against worst D_far error, one series per (backend, method,
/// precision), points along the tolerance.
pub fn pareto_figure(ms: &[Measurement], workload: &str) -> crate::report::plot::Figure {
    use crate::report::plot::{Figure, LineStyle, Panel, Scale, Series};
    let mut panel = Panel::new()
        .title(format!("Speed against error ({workload})"))
        .x_label("worst relative D_far error vs f64 Newton")
        .y_label("realizations per second")
        .x_scale(Scale::Log10)
        .y_scale(Scale::Log10)
        .legend(crate::report::plot::Legend::TopLeft);
    // Head-room above the data for the legend.
    let rates = ms
        .iter()
        .filter(|m| m.workload == workload)
        .map(|m| m.realizations_per_s);
    let (lo, hi) = rates.fold((f64::INFINITY, 0.0f64), |(l, h), r| (l.min(r), h.max(r)));
    if lo.is_finite() && hi > 0.0 {
        panel = panel.y_range(lo / 2.0, hi * 1e3);
    }
    let mut keys: Vec<(String, String, String, bool)> = Vec::new();
    for m in ms.iter().filter(|m| m.workload == workload) {
        let conv = m.stop.starts_with("energy-rel");
        let k = (
            m.backend.clone(),
            m.method.clone(),
            m.precision.clone(),
            conv,
        );
        if !keys.contains(&k) {
            keys.push(k);
        }
    }
    for (backend, method, precision, conv) in keys {
        let pts: Vec<&Measurement> = ms
            .iter()
            .filter(|m| {
                m.workload == workload
                    && m.backend == backend
                    && m.method == method
                    && m.precision == precision
                    && m.stop.starts_with("energy-rel") == conv
            })
            .collect();
        // Errors of exactly zero (the reference itself) sit at the round-off floor.
        let x = pts.iter().map(|m| m.err_worst.max(1e-16)).collect();
        let y = pts.iter().map(|m| m.realizations_per_s).collect();
        let label = if conv {
            format!("{backend} {method} energy-rel 1e-7 (conventional)")
        } else {
            format!("{backend} {method} {precision}")
        };
        panel = panel.series(Series::new(label, x, y).line(LineStyle::Solid));
    }
    Figure::new(panel)
}

/// The markdown summary written to results/bench/README.md.
pub fn markdown(rep: &BenchReport) -> String {
    let mut s = String::new();
    s += "# Speed against error\n\n";
    s += &format!("Produced by `{}`", rep.command);
    s += &format!(
        " on {} CPU thread(s){}.\n\n",
        rep.cpu_threads,
        rep.gpu
            .as_ref()
            .map_or(String::from(", no GPU"), |g| format!(" and GPU {g}"))
    );
    s += "The reference of every realization is its quasi-static minimum: f64 Newton with the \
          tangent predictor on a protocol four times finer, force tolerance 1e-12 (the branch \
          finer protocols converge to; `results/accuracy/basins.md`). A setting's realization is \
          in the reference's basin when every bond tension agrees within 1e-6 of the dipole \
          force scale (`src/solve/basin.rs`). Errors are |D_far - D_far(reference)| / |D_far(reference)|; \
          the fastest setting per target has every realization in the basin and its worst error \
          there within the target. Mean error is (ensemble mean - reference mean) over the \
          half-width of the reference mean's 95% bootstrap interval. Throughput is whole-batch \
          realizations per second (median of the repeats, after a warm-up run of the first \
          realization).\n\n";
    s += "## Fastest setting per error target\n\n";
    s += "| workload | target | fastest setting | realizations/s | x conventional (same run) | conventional worst error |\n|---|---|---|---|---|---|\n";
    for r in &rep.targets {
        s += &format!(
            "| {} | {:.0e} | {} | {} | {} | {:.1e} |\n",
            r.workload,
            r.target,
            r.fastest.as_deref().unwrap_or("none reached it"),
            r.realizations_per_s
                .map_or("-".into(), |v| format!("{v:.3}")),
            r.speedup_vs_conventional
                .map_or("-".into(), |v| format!("{v:.1}")),
            r.conventional_err_worst
        );
    }
    s += "\n## All settings\n\n| workload | setting | realizations/s | node-iterations/s | median error | worst error | in the reference basin | worst error in the basin | mean error / 95% half-width | converged | ran on (records) |\n|---|---|---|---|---|---|---|---|---|---|---|\n";
    for m in &rep.measurements {
        s += &format!(
            "| {} | {} | {:.4} | {:.3e} | {:.1e} | {:.1e} | {:.2} | {:.1e} | {:+.2} | {:.2} | {} |\n",
            m.workload,
            m.setting,
            m.realizations_per_s,
            m.node_iterations_per_s,
            m.err_median,
            m.err_worst,
            m.basin_fraction,
            m.err_worst_in_basin,
            m.mean_err_over_ci,
            m.converged_fraction,
            if m.ran_on.is_empty() { "—" } else { &m.ran_on }
        );
    }
    if !rep.skipped.is_empty() {
        s += "\n## Settings not timed\n\n| workload | setting | reason |\n|---|---|---|\n";
        for k in &rep.skipped {
            s += &format!("| {} | {} | {} |\n", k.workload, k.setting, k.reason);
        }
    }
    if !rep.size_scaling.is_empty() {
        s += &format!(
        "\n## Cost against system size (Newton f64, one realization each)\n\nGrowth exponent of wall time in N: {:.2}; of wall time per Newton iteration: {:.2} (the iteration count depends on the realization's conditioning as much as on its size).\n\n| R2 | nodes | wall s | iterations | ms per iteration |\n|---|---|---|---|---|\n",
        rep.size_exponent,
        per_iteration_exponent(&rep.size_scaling)
    );
        for p in &rep.size_scaling {
            s += &format!(
                "| {} | {} | {:.3} | {} | {:.2} |\n",
                p.r2,
                p.n_nodes,
                p.wall_s,
                p.iterations,
                1e3 * p.wall_s / p.iterations.max(1) as f64
            );
        }
    }
    if !rep.thread_scaling.is_empty() {
        s += "\n## CPU thread scaling (Newton f64, default tolerance, first workload)\n\n| threads | wall s | realizations/s | speed-up vs 1 thread |\n|---|---|---|---|\n";
        for t in &rep.thread_scaling {
            s += &format!(
                "| {} | {:.3} | {:.4} | {:.2} |\n",
                t.threads, t.wall_s, t.realizations_per_s, t.speedup
            );
        }
    }
    if !rep.batch_scaling.is_empty() {
        s += "\n## GPU batch-size scaling and roofline (first workload)\n\nModelled traffic: `bench::modelled_bytes_per_iteration` (every term reads its constants and displacements and writes its forces once per iteration, every node gathers its incident forces) times the iterations, over the wall time. A model, not a counter reading.\n\n| batch | setting | wall s | realizations/s | node-iterations/s | modelled GB/s | peak GB/s | fraction of peak |\n|---|---|---|---|---|---|---|---|\n";
        for b in &rep.batch_scaling {
            s += &format!(
                "| {} | {} | {:.3} | {:.3} | {:.3e} | {:.1} | {} | {} |\n",
                b.batch,
                b.setting,
                b.wall_s,
                b.realizations_per_s,
                b.node_iterations_per_s,
                b.modelled_gb_per_s,
                b.peak_gb_per_s.map_or("-".into(), |p| format!("{p:.0}")),
                b.peak_gb_per_s
                    .map_or("-".into(), |p| format!("{:.3}", b.modelled_gb_per_s / p)),
            );
        }
    }
    s
}

/// CPU throughput of `setting` on `jobs` with 1, 2, 4, ... threads up to all of them.
pub fn thread_scaling(jobs: &[Job], setting: &Setting) -> Vec<ThreadPoint> {
    let all = rayon::current_num_threads();
    let mut counts: Vec<usize> = std::iter::successors(Some(1usize), |t| Some(t * 2))
        .take_while(|&t| t < all)
        .collect();
    counts.push(all);
    let mut out: Vec<ThreadPoint> = Vec::new();
    for t in counts {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build()
            .expect("a thread pool");
        let t0 = Instant::now();
        pool.install(|| run_batch_cpu(jobs, setting));
        let wall = t0.elapsed().as_secs_f64();
        let base = out.first().map_or(wall, |p| p.wall_s);
        eprintln!("  threads {t}: {wall:.3} s");
        out.push(ThreadPoint {
            threads: t,
            wall_s: wall,
            realizations_per_s: jobs.len() as f64 / wall,
            speedup: base / wall,
        });
    }
    out
}

/// A batch size is not attempted once the previous one took longer than this (seconds).
pub const BATCH_SCALING_BUDGET_S: f64 = 60.0;

/// GPU throughput of `setting` for each batch size: `batch` realizations of `base` (placement
/// and annulus indices 0..batch) relaxed together, after a warm-up of the smallest batch. The
/// points so far are handed to `saved` (the checkpoint) after each is measured; no size starts
/// once `stop()` says so.
pub fn batch_scaling(
    gpu: &crate::gpu::Gpu,
    base: &Scene,
    sizes: &[usize],
    setting: &Setting,
    peak_gbs: Option<f64>,
    stop: &dyn Fn() -> bool,
    saved: &mut dyn FnMut(&[BatchPoint]) -> crate::error::Result<()>,
) -> crate::error::Result<Vec<BatchPoint>> {
    let mut out = Vec::new();
    let float_bytes = match setting.precision {
        Precision::F32 => 4,
        Precision::F64 => 8,
    };
    let run = |jobs: &[Job]| {
        crate::gpu::run_records(
            gpu,
            jobs,
            &setting.options(),
            setting.precision,
            &crate::gpu::GpuOptions::default(),
        )
    };
    let mut warmed = false;
    let mut last: Option<f64> = None;
    for &b in sizes {
        if stop() {
            eprintln!("  batch {b}: skipped (past the plan's deadline)");
            break;
        }
        if last.is_some_and(|w| w > BATCH_SCALING_BUDGET_S) {
            eprintln!(
                "  batch {b}: skipped (the previous size took over {BATCH_SCALING_BUDGET_S} s)"
            );
            break;
        }
        let jobs = Workload::new("batch", base, b).networks()?;
        if !warmed {
            run(&jobs[..1]);
            warmed = true;
        }
        let t0 = Instant::now();
        let recs = run(&jobs);
        let wall = t0.elapsed().as_secs_f64();
        let (mut node_its, mut bytes) = (0.0, 0.0);
        for ((net, _), r) in jobs.iter().zip(&recs) {
            // The device's iterations: the loose stage's for the hybrid.
            let its: usize = r
                .presolve_iterations
                .as_ref()
                .unwrap_or(&r.iterations)
                .iter()
                .sum();
            node_its += (net.nodes.len() * its) as f64;
            bytes += its as f64
                * modelled_bytes_per_iteration(
                    net.nodes.len(),
                    net.bonds.len(),
                    net.triplets.len(),
                    float_bytes,
                );
        }
        eprintln!("  batch {b}: {wall:.3} s ({})", ran_on(&recs));
        last = Some(wall);
        out.push(BatchPoint {
            batch: b,
            setting: setting.label(),
            wall_s: wall,
            realizations_per_s: b as f64 / wall,
            node_iterations_per_s: node_its / wall,
            modelled_gb_per_s: bytes / wall / 1e9,
            peak_gb_per_s: peak_gbs,
        });
        saved(&out)?;
    }
    Ok(out)
}

/// The adapter as the report names it, with the limits that size its batches.
fn gpu_line(g: &crate::gpu::Gpu) -> String {
    let l = &g.limits;
    format!(
        "{} [workgroup {}; max storage binding {} B, max buffer {} B, {} workgroups per dimension, {} B workgroup memory]",
        g.desc,
        g.wg,
        l.max_storage_buffer_binding_size,
        l.max_buffer_size,
        l.max_compute_workgroups_per_dimension,
        l.max_compute_workgroup_storage_size
    )
}

/// What a plan has measured so far, and the settings it left out with the reason.
#[derive(Default)]
struct Measured {
    measurements: Vec<Measurement>,
    skipped: Vec<Skipped>,
}

/// Where a plan rewrites its report after every measurement, so that a run cut short (a
/// time-limited GPU loan) keeps what it measured.
struct Checkpoint<'a> {
    /// None: the report is written only at the end.
    dir: Option<&'a std::path::Path>,
    command: &'a str,
    gpu: Option<&'a crate::gpu::Gpu>,
}

impl Checkpoint<'_> {
    /// Writes the partial report of what has been measured so far (no size scaling yet).
    fn write(
        &self,
        m: &Measured,
        thread_scaling: &[ThreadPoint],
        batch_scaling: Vec<BatchPoint>,
    ) -> crate::error::Result<()> {
        let Some(dir) = self.dir else {
            return Ok(());
        };
        let partial = BenchReport {
            command: format!("{} (partial: written after each measurement)", self.command),
            cpu_threads: rayon::current_num_threads(),
            gpu: self.gpu.map(gpu_line),
            targets: target_rows(&m.measurements),
            measurements: m.measurements.clone(),
            skipped: m.skipped.clone(),
            size_scaling: Vec::new(),
            size_exponent: f64::NAN,
            thread_scaling: thread_scaling.to_vec(),
            batch_scaling,
        };
        write_report(&partial, dir)
    }
}

/// Runs a plan: references, every setting on every workload, the size and thread scaling.
/// `gpu` runs the GPU settings (skipped, with a note on stderr, when None). Progress goes to
/// stderr, one line per measurement.
pub fn run_plan(
    plan: &BenchPlan,
    gpu: Option<&crate::gpu::Gpu>,
    command: &str,
) -> crate::error::Result<BenchReport> {
    let t_plan = Instant::now();
    let past_deadline = || {
        plan.deadline_s
            .is_some_and(|d| t_plan.elapsed().as_secs_f64() > d)
    };
    let ck = Checkpoint {
        dir: plan.checkpoint.as_deref(),
        command,
        gpu,
    };
    let mut measured = Measured::default();
    for w in &plan.workloads {
        measure_workload(plan, w, gpu, &ck, &past_deadline, &mut measured)?;
    }
    let thread_scaling_pts = match (plan.workloads.first(), plan.thread_scaling) {
        (Some(w), true) => thread_scaling_study(w)?,
        _ => Vec::new(),
    };
    let batch_scaling_pts = match (gpu, plan.workloads.first().and_then(|w| w.scenes.first())) {
        (Some(g), Some(base)) => batch_scaling_study(
            plan,
            g,
            base,
            &ck,
            &past_deadline,
            &measured,
            &thread_scaling_pts,
        )?,
        _ => Vec::new(),
    };
    let (size_scaling, size_exponent) = size_scaling_study(plan)?;
    Ok(BenchReport {
        command: command.to_string(),
        cpu_threads: rayon::current_num_threads(),
        gpu: gpu.map(gpu_line),
        targets: target_rows(&measured.measurements),
        measurements: measured.measurements,
        size_scaling,
        size_exponent,
        skipped: measured.skipped,
        thread_scaling: thread_scaling_pts,
        batch_scaling: batch_scaling_pts,
    })
}

/// How a setting's batches are relaxed: on the GPU for a GPU setting (None without an
/// adapter), else on the CPU.
fn batch_runner<'a>(s: &Setting, gpu: Option<&'a crate::gpu::Gpu>) -> Option<Box<BatchRunner<'a>>> {
    match (s.backend.as_str(), gpu) {
        ("gpu", Some(g)) => Some(Box::new(move |jobs: &[Job], s: &Setting| {
            crate::gpu::run_records(
                g,
                jobs,
                &s.options(),
                s.precision,
                &crate::gpu::GpuOptions::default(),
            )
        })),
        ("gpu", None) => None,
        _ => Some(Box::new(run_batch_cpu)),
    }
}

/// One workload of a plan: its quasi-static references, then every setting against them, in
/// order; a series (backend, method, precision) whose warm-up was over budget or that hit the
/// iteration cap runs none of its tighter tolerances, and nothing starts past the deadline.
fn measure_workload(
    plan: &BenchPlan,
    w: &Workload,
    gpu: Option<&crate::gpu::Gpu>,
    ck: &Checkpoint,
    past_deadline: &dyn Fn() -> bool,
    measured: &mut Measured,
) -> crate::error::Result<()> {
    let jobs = w.networks()?;
    eprintln!(
        "bench {}: {} realizations; f64 Newton reference ...",
        w.name,
        jobs.len()
    );
    let reference: Vec<Reference> = jobs
        .par_iter()
        .map(|(net, _)| crate::run::quasi_static_reference(net).unwrap_or((f64::NAN, Vec::new())))
        .collect();
    // Series (backend, method, precision) cut short on this workload, with the reason.
    let mut cut: Vec<((String, Method, Precision, bool), String)> = Vec::new();
    for s in &plan.settings {
        let Some(run) = batch_runner(s, gpu) else {
            continue;
        };
        let energy_rule = matches!(s.stop, Stop::EnergyRel(_));
        let series = (s.backend.clone(), s.method, s.precision, energy_rule);
        // The budget is for the CG/FIRE tolerance ladders: Newton (the reference method)
        // and the conventional rule (the denominator of the ratios) always run.
        let budget = if energy_rule || s.method == Method::Newton {
            None
        } else {
            plan.warmup_budget_s
        };
        let outcome = match cut.iter().find(|(k, _)| *k == series) {
            _ if past_deadline() => Err(format!(
                "not run: past the plan's deadline of {:.0} s",
                plan.deadline_s.unwrap_or(0.0)
            )),
            Some((_, why)) => Err(format!("not run: {why}")),
            None => measure(&w.name, &jobs, s, plan.repeats, &reference, &*run, budget).map_err(
                |warm| {
                    cut.push((
                        series.clone(),
                        format!("a looser tolerance of {} was over budget", s.label()),
                    ));
                    format!(
                        "warm-up realization took {warm:.1} s, over the plan's budget of {:.0} s",
                        budget.unwrap_or(f64::INFINITY)
                    )
                },
            ),
        };
        let m = match outcome {
            Ok(m) => m,
            Err(reason) => {
                eprintln!("  {:<40} {reason}", s.label());
                measured.skipped.push(Skipped {
                    workload: w.name.clone(),
                    setting: s.label(),
                    reason,
                });
                continue;
            }
        };
        eprintln!(
            "  {:<40} {:>10.4} real/s  worst err {:.1e}  converged {:.2}",
            m.setting, m.realizations_per_s, m.err_worst, m.converged_fraction
        );
        if m.converged_fraction < 1.0 {
            cut.push((series, format!("{} hit the iteration cap", s.label())));
        }
        measured.measurements.push(m);
        ck.write(measured, &[], Vec::new())?;
    }
    Ok(())
}

/// CPU thread scaling of f64 Newton at its default tolerance on workload `w`.
fn thread_scaling_study(w: &Workload) -> crate::error::Result<Vec<ThreadPoint>> {
    let jobs = w.networks()?;
    eprintln!("bench {}: CPU thread scaling (newton f64)", w.name);
    let newton = setting(
        "cpu",
        Method::Newton,
        Precision::F64,
        SolveOptions::default_for::<f64>(Method::Newton).stop,
    );
    Ok(thread_scaling(&jobs, &newton))
}

/// GPU batch-size scaling of every batch setting of the plan (FIRE f32 when it names none) on
/// the scene `base`, checkpointed after every batch size.
fn batch_scaling_study(
    plan: &BenchPlan,
    g: &crate::gpu::Gpu,
    base: &Scene,
    ck: &Checkpoint,
    past_deadline: &dyn Fn() -> bool,
    measured: &Measured,
    thread_scaling_pts: &[ThreadPoint],
) -> crate::error::Result<Vec<BatchPoint>> {
    let batch_settings = if plan.batch_settings.is_empty() {
        vec![setting(
            "gpu",
            Method::Fire,
            Precision::F32,
            SolveOptions::default_for::<f32>(Method::Fire).stop,
        )]
    } else {
        plan.batch_settings.clone()
    };
    let peak = plan.peak_gbs.or_else(|| known_peak_gbs(&g.desc.name));
    let mut batch_scaling_pts = Vec::new();
    for bs in &batch_settings {
        if plan.batch_sizes.is_empty() {
            break;
        }
        eprintln!("bench: GPU batch-size scaling, {}", bs.label());
        let mut saved = |pts: &[BatchPoint]| -> crate::error::Result<()> {
            let mut all = batch_scaling_pts.clone();
            all.extend_from_slice(pts);
            ck.write(measured, thread_scaling_pts, all)
        };
        let pts = batch_scaling(
            g,
            base,
            &plan.batch_sizes,
            bs,
            peak,
            past_deadline,
            &mut saved,
        )?;
        batch_scaling_pts.extend(pts);
    }
    Ok(batch_scaling_pts)
}

/// Newton f64's cost against system size (one N_d = 1 realization per radius of the plan) and
/// the growth exponent of its wall time in N (NaN with fewer than two sizes).
fn size_scaling_study(plan: &BenchPlan) -> crate::error::Result<(Vec<SizePoint>, f64)> {
    let mut size_scaling = Vec::new();
    for &r2 in &plan.scaling_r2 {
        let scene = Scene {
            r2,
            r1: (0.48 * r2).floor(),
            nd: 1,
            ..Scene::default()
        };
        let net = Network::build(&scene)?;
        let opts = SolveOptions::default_for::<f64>(Method::Newton);
        let t0 = Instant::now();
        let rel = crate::solve::relax::<f64>(&net, &opts);
        let wall = t0.elapsed().as_secs_f64();
        eprintln!("  size R2 = {r2}: {} nodes, {wall:.3} s", net.nodes.len());
        size_scaling.push(SizePoint {
            r2,
            n_nodes: net.nodes.len(),
            wall_s: wall,
            iterations: rel.steps.iter().map(|s| s.iterations).sum(),
        });
    }
    let size_exponent = if size_scaling.len() >= 2 {
        growth_exponent(&size_scaling)
    } else {
        f64::NAN
    };
    Ok((size_scaling, size_exponent))
}

/// A float that JSON may hold as null (serde_json writes NaN so).
fn null_as_nan<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    use serde::Deserialize;
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// Reads the report that [`write_report`] wrote into `dir` (to redraw it).
pub fn read_report(dir: &std::path::Path) -> crate::error::Result<BenchReport> {
    let path = dir.join("speed-vs-error.json");
    let text = std::fs::read_to_string(&path).map_err(|e| io(&path, e))?;
    serde_json::from_str(&text).map_err(|e| io(&path, std::io::Error::other(e.to_string())))
}

/// Writes speed-vs-error.json/.csv, the Pareto plot and README.md into `dir`.
pub fn write_report(rep: &BenchReport, dir: &std::path::Path) -> crate::error::Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
    let json = serde_json::to_string_pretty(rep).expect("reports serialise");
    crate::io::write_atomic(&dir.join("speed-vs-error.json"), (json + "\n").as_bytes())
        .map_err(|e| io(dir, e))?;
    crate::io::write_atomic(
        &dir.join("speed-vs-error.csv"),
        to_csv(&rep.measurements).as_bytes(),
    )
    .map_err(|e| io(dir, e))?;
    let mut names: Vec<&str> = rep
        .measurements
        .iter()
        .map(|m| m.workload.as_str())
        .collect();
    names.dedup();
    for w in names {
        pareto_figure(&rep.measurements, w)
            .save(dir.join(format!("pareto-{w}")))
            .map_err(|e| crate::error::Error::Io {
                path: dir.display().to_string(),
                source: std::io::Error::other(e.to_string()),
            })?;
    }
    crate::io::write_atomic(&dir.join("README.md"), markdown(rep).as_bytes())
        .map_err(|e| io(dir, e))?;
    Ok(())
}

fn io(dir: &std::path::Path, source: std::io::Error) -> crate::error::Error {
    crate::error::Error::Io {
        path: dir.display().to_string(),
        source,
    }
}

/// Iteration cap per protocol step of the GPU settings of the GPU-session plan.
pub const GPU_SESSION_MAX_ITER: usize = 20_000;

/// Seconds after which the GPU-session plan starts no new measurement: with the tests before
/// it, the kit (`benches/gpu-run.sh`) stays within 8 minutes of a loan.
pub const GPU_SESSION_DEADLINE_S: f64 = 360.0;

/// The deadline of the small GPU-session plan (a software adapter, tests included in 8 minutes).
pub const GPU_SESSION_SMALL_DEADLINE_S: f64 = 240.0;

/// The hybrid setting of `backend` (Newton after a loose `method` stage to force `tol`).
pub fn hybrid(backend: &str, method: Method, tol: f64) -> Setting {
    Setting {
        presolve: Some(Presolve {
            method,
            stop: Stop::Force(tol),
        }),
        predictor: true,
        ..setting(
            backend,
            Method::Newton,
            Precision::F64,
            SolveOptions::default_for::<f64>(Method::Newton).stop,
        )
    }
}

/// The plan of `fibernet bench --gpu-session`: what a short loan of a GPU machine should
/// measure, in at most [`GPU_SESSION_DEADLINE_S`]. Workload W (16 realizations, errors against
/// the quasi-static Newton reference computed on that machine's CPU); on the CPU, with all its
/// cores, Newton with the predictor (the baseline) and the conventional approach; on the GPU
/// the hybrid (FIRE or CG to force 1e-4, then Newton) and f64 FIRE/CG at force 1e-6 and 1e-8
/// (capped at [`GPU_SESSION_MAX_ITER`] per step; f32 at 1e-4 and 2e-5 without f64); then the
/// batch sizes 256, 1024 and 4096 for the hybrid and f64 FIRE at 1e-6. `small` (for a software
/// adapter): R2 = 10 networks, 4 realizations, FIRE/CG at 1e-4 and 1e-6, batches 4, 16 and 32.
pub fn gpu_session_plan(gpu_f64: bool, small: bool) -> BenchPlan {
    let w = if small {
        Scene {
            r2: 10.0,
            r1: 5.0,
            nd: 4,
            ..Scene::default()
        }
    } else {
        Scene {
            nd: 20,
            ..Scene::default()
        }
    };
    let mut settings = vec![
        Setting {
            predictor: true,
            ..setting(
                "cpu",
                Method::Newton,
                Precision::F64,
                SolveOptions::default_for::<f64>(Method::Newton).stop,
            )
        },
        conventional("cpu"),
    ];
    let mut batch_settings = Vec::new();
    if gpu_f64 {
        settings.push(hybrid("gpu", Method::Fire, 1e-4));
        settings.push(hybrid("gpu", Method::Cg, 1e-4));
        batch_settings.push(hybrid("gpu", Method::Fire, 1e-4));
    }
    // The small plan's tolerances are looser: a software adapter takes minutes per setting at
    // 1e-8.
    let (loose, tight) = if small { (1e-4, 1e-6) } else { (1e-6, 1e-8) };
    for method in [Method::Fire, Method::Cg] {
        if gpu_f64 {
            for tol in [loose, tight] {
                settings.push(setting("gpu", method, Precision::F64, Stop::Force(tol)));
            }
        } else {
            for tol in [1e-4, 2e-5] {
                settings.push(setting("gpu", method, Precision::F32, Stop::Force(tol)));
            }
        }
    }
    batch_settings.push(if gpu_f64 {
        setting("gpu", Method::Fire, Precision::F64, Stop::Force(loose))
    } else {
        setting("gpu", Method::Fire, Precision::F32, Stop::Force(1e-4))
    });
    // Bounded: the tightest tolerances may not be reachable in reasonable time.
    for st in settings
        .iter_mut()
        .chain(batch_settings.iter_mut())
        .filter(|s| s.backend == "gpu" && s.presolve.is_none())
    {
        st.max_iter = GPU_SESSION_MAX_ITER;
    }
    BenchPlan {
        workloads: vec![Workload::new(
            if small { "W-small" } else { "W" },
            &w,
            if small { 4 } else { 16 },
        )],
        settings,
        repeats: 1,
        scaling_r2: vec![],
        batch_sizes: if small {
            vec![4, 16, 32]
        } else {
            vec![256, 1024, 4096]
        },
        peak_gbs: None,
        checkpoint: None,
        warmup_budget_s: None,
        thread_scaling: false,
        batch_settings,
        deadline_s: Some(if small {
            GPU_SESSION_SMALL_DEADLINE_S
        } else {
            GPU_SESSION_DEADLINE_S
        }),
    }
}

/// Per-step iteration cap of the CG and FIRE settings of the full plan: a setting that cannot
/// reach its tolerance stops there (its converged fraction says so) instead of running for hours.
pub const FULL_PLAN_MAX_ITER: usize = 50_000;

/// Warm-up budget of `fibernet bench --quick` (seconds for one realization): a CG/FIRE setting
/// over it is not timed, nor the tighter tolerances of its series. It keeps the quick plan within
/// a few minutes on 2 cores.
pub const QUICK_WARMUP_BUDGET_S: f64 = 10.0;

/// Warm-up budget of the full plan: about an hour on 2 cores, CG and FIRE reaching force 1e-8
/// on W.
pub const FULL_WARMUP_BUDGET_S: f64 = 60.0;

/// The plan of `fibernet bench`: `quick` fits in a few minutes on 2 cores (R2 = 10, four
/// realizations, two repeats, f64 tolerances down to 1e-10); the full plan runs the paper's
/// workload W (R2 = 25, p = 0.55, kappa = 1e-6, model 1, N_d = 20; four realizations) and its
/// N_d = 1, N_d = 40 model 3 and p = 1 variants (two realizations each), f64 tolerances down to
/// 1e-12. They skip settings over [`QUICK_WARMUP_BUDGET_S`] and [`FULL_WARMUP_BUDGET_S`].
pub fn plan(quick: bool, cpu: bool, gpu: bool, gpu_f64: bool) -> BenchPlan {
    let w = Scene {
        nd: 20,
        ..Scene::default()
    };
    if quick {
        let small = Scene {
            r2: 10.0,
            r1: 4.0,
            nd: 3,
            ..Scene::default()
        };
        BenchPlan {
            workloads: vec![Workload::new("quick-R2-10", &small, 4)],
            settings: settings(cpu, gpu, gpu_f64, &[1e-6, 1e-7, 1e-8, 1e-10]),
            repeats: 2,
            scaling_r2: vec![8.0, 10.0, 16.0, 25.0],
            batch_sizes: vec![1, 4, 16],
            peak_gbs: None,
            checkpoint: None,
            warmup_budget_s: Some(QUICK_WARMUP_BUDGET_S),
            thread_scaling: true,
            batch_settings: Vec::new(),
            deadline_s: None,
        }
    } else {
        let mut settings = settings(cpu, gpu, gpu_f64, &[1e-6, 1e-8, 1e-10, 1e-12]);
        for s in settings
            .iter_mut()
            .filter(|s| matches!(s.method, Method::Cg | Method::Fire))
        {
            s.max_iter = FULL_PLAN_MAX_ITER;
        }
        BenchPlan {
            workloads: vec![
                Workload::new("W", &w, 4),
                Workload::new("W-nd1", &Scene { nd: 1, ..w.clone() }, 2),
                Workload::new(
                    "W-nd40-model3",
                    &Scene {
                        nd: 40,
                        model: crate::model::scene::Model::M3,
                        ..w.clone()
                    },
                    2,
                ),
                Workload::new(
                    "W-p1",
                    &Scene {
                        p: 1.0,
                        ..w.clone()
                    },
                    2,
                ),
            ],
            settings,
            repeats: 2,
            scaling_r2: vec![10.0, 16.0, 25.0, 35.0, 50.0],
            batch_sizes: vec![1, 4, 16, 64, 256, 1024, 4096],
            peak_gbs: None,
            checkpoint: None,
            warmup_budget_s: Some(FULL_WARMUP_BUDGET_S),
            thread_scaling: true,
            batch_settings: Vec::new(),
            deadline_s: None,
        }
    }
}
