//! Timing and error of settings: relaxing a batch ([`run_batch_cpu`], or any [`BatchRunner`]),
//! one timed [`Measurement`] of a setting against the workload's quasi-static references (D_far
//! errors and basin agreement), and the scaling studies' points and fits: CPU threads
//! ([`thread_scaling`]), GPU batch size with the modelled memory traffic ([`batch_scaling`]) and
//! system size ([`growth_exponent`]).

use super::plan::{Job, Setting, Workload};
use crate::model::network::Network;
use crate::model::scene::Scene;
use crate::run::record::{Provenance, Record};
use crate::run::{run_cpu, Precision};
use rayon::prelude::*;
use serde::Serialize;
use std::time::Instant;

/// Something that relaxes a batch with a setting and returns one record per job.
pub type BatchRunner<'a> = dyn Fn(&[Job], &Setting) -> Vec<Record> + 'a;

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
pub(crate) fn relative_errors(records: &[Record], reference: &[f64]) -> Vec<f64> {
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
pub(crate) fn basin_columns(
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

/// Scaling of cost with system size.
#[derive(Clone, Debug, Serialize, serde::Deserialize)]
pub struct SizePoint {
    pub r2: f64,
    pub n_nodes: usize,
    pub wall_s: f64,
    pub iterations: usize,
}

/// Least-squares slope of log(wall) against log(N): the growth exponent.
pub(crate) fn growth_exponent(points: &[SizePoint]) -> f64 {
    let xs: Vec<f64> = points.iter().map(|p| (p.n_nodes as f64).ln()).collect();
    let ys: Vec<f64> = points.iter().map(|p| p.wall_s.ln()).collect();
    let n = xs.len() as f64;
    let (mx, my) = (xs.iter().sum::<f64>() / n, ys.iter().sum::<f64>() / n);
    let sxy: f64 = xs.iter().zip(&ys).map(|(x, y)| (x - mx) * (y - my)).sum();
    let sxx: f64 = xs.iter().map(|x| (x - mx) * (x - mx)).sum();
    sxy / sxx
}

/// Growth exponent of the wall time per iteration in N (NaN with fewer than two points).
pub(crate) fn per_iteration_exponent(points: &[SizePoint]) -> f64 {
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
pub(crate) fn modelled_bytes_per_iteration(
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
pub(crate) fn known_peak_gbs(adapter: &str) -> Option<f64> {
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
pub(crate) const BATCH_SCALING_BUDGET_S: f64 = 60.0;

/// GPU throughput of `setting` for each batch size: `batch` realizations of `base` (placement
/// and annulus indices 0..batch) relaxed together, after a warm-up of the smallest batch. The
/// points so far are handed to `saved` (the checkpoint) after each is measured; no size starts
/// once `stop()` says so.
pub(crate) fn batch_scaling(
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
