//! Speed against error: throughput of each (backend, method, precision, tolerance) setting on a
//! workload, and the D_far error of its records against an f64 reference solve of the same
//! networks. Timing excludes a warm-up run, repeats several times, and reports median and spread.

use crate::network::Network;
use crate::record::{Provenance, Record};
use crate::run::{run_cpu, Precision};
use crate::scene::Scene;
use crate::solve::{Method, SolveOptions, Stop};
use rayon::prelude::*;
use serde::Serialize;
use std::time::Instant;

/// One way of solving.
#[derive(Clone, Debug, Serialize)]
pub struct Setting {
    pub backend: String,
    pub method: Method,
    pub precision: Precision,
    pub stop: Stop,
    pub max_iter: usize,
}

impl Setting {
    pub fn label(&self) -> String {
        format!(
            "{} {} {} {}",
            self.backend,
            self.method.name(),
            self.precision.name(),
            self.stop.describe()
        )
    }

    pub fn options(&self) -> SolveOptions {
        SolveOptions {
            method: self.method,
            stop: self.stop,
            max_iter: self.max_iter,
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

    pub fn networks(&self) -> crate::error::Result<Vec<(Network, Provenance)>> {
        self.scenes
            .iter()
            .map(|s| {
                Ok((
                    Network::build(s)?,
                    Provenance {
                        source: "lattice".into(),
                        scene: Some(s.clone()),
                        backend: "cpu".into(),
                        adapter: "cpu".into(),
                    },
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
#[derive(Clone, Debug, Serialize)]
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

/// Times `run` (one warm-up, then `repeats` timed runs) and measures its error.
pub fn measure(
    workload: &str,
    jobs: &[(Network, Provenance)],
    setting: &Setting,
    repeats: usize,
    reference: &[f64],
    run: &dyn Fn(&[(Network, Provenance)], &Setting) -> Vec<Record>,
) -> Measurement {
    let mut records = run(jobs, setting);
    let mut walls = Vec::with_capacity(repeats);
    for _ in 0..repeats {
        let t0 = Instant::now();
        records = run(jobs, setting);
        walls.push(t0.elapsed().as_secs_f64());
    }
    let mut errs = relative_errors(&records, reference);
    let worst = errs.iter().copied().fold(0.0, f64::max);
    let node_iters: f64 = records
        .iter()
        .map(|r| r.n_nodes as f64 * r.iterations.iter().sum::<usize>() as f64)
        .sum();
    let wmin = walls.iter().copied().fold(f64::INFINITY, f64::min);
    let wmax = walls.iter().copied().fold(0.0, f64::max);
    let wmed = median(&mut walls);
    Measurement {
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
    }
}

/// CSV of measurements (one header line, one line per measurement).
pub fn to_csv(ms: &[Measurement]) -> String {
    let mut s = String::from(
        "workload,backend,method,precision,stop,realizations,repeats,wall_s_median,wall_s_min,\
         wall_s_max,realizations_per_s,node_iterations_per_s,err_median,err_worst,converged_fraction\n",
    );
    for m in ms {
        s += &format!(
            "{},{},{},{},{},{},{},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e},{:.3e},{:.3e},{:.3}\n",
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
            m.converged_fraction
        );
    }
    s
}

/// The fastest setting whose worst error is at most `target`, if any.
pub fn fastest_within(ms: &[Measurement], target: f64) -> Option<&Measurement> {
    ms.iter()
        .filter(|m| m.err_worst <= target && m.converged_fraction > 0.0)
        .max_by(|a, b| a.realizations_per_s.total_cmp(&b.realizations_per_s))
}
