//! Speed against error: throughput of each (backend, method, precision, tolerance) setting on a
//! workload, and the D_far error of its records against an f64 reference solve of the same
//! networks. Timing excludes a warm-up run, repeats several times, and reports median and spread.
//!
//! The code follows the data flow: a plan (`plan.rs`: settings, workloads, the plans of
//! `fibernet bench`) is run by [`run_plan`] (here: references, every setting on every workload,
//! the scaling studies, checkpoints), which times each setting (`measure.rs`) and collects a
//! report (`report.rs`: tables, CSV, JSON, plots).

use crate::model::network::Network;
use crate::model::scene::Scene;
use crate::run::Precision;
use crate::solve::{Method, SolveOptions, Stop};
use rayon::prelude::*;
use std::time::Instant;

mod plan;
mod measure;
mod report;

pub use measure::*;
pub use plan::*;
pub use report::*;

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
