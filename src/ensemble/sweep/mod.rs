//! Sweeps: a scene file (JSON, `docs/scene-format.md`) or the equivalent flags, expanded into
//! sweep points x realizations, run in parallel over realizations, recorded one JSON line each
//! in `DIR/records.jsonl`, resumable after a kill, shardable, with optional adaptive sampling
//! (`target_ci`), and summarised at the end (`summary.rs`).
//!
//! This file holds the running: a sweep folder (`scene.json`, `shard.txt`, `records.jsonl`)
//! claimed or read back, the realizations still to do, relaxed in parallel on the CPU or in
//! batches on the GPU and appended to the record log, the adaptive rounds, and the refusal to
//! resume a folder made with other solver settings; one writer per folder (`lock.rs`). The scene
//! file format with its validation and normalisation is in `spec.rs`, the `fibernet sweep` flags
//! in `args.rs`, the merging of shard folders (`fibernet merge`) in `merge.rs`, and the check and
//! repair of a folder's record log (`fibernet check-folder`) in `check.rs`.

mod spec;
mod args;
mod lock;
mod merge;
mod check;

pub use args::{cmd_sweep, SweepArgs};
pub use check::{
    check_folder, cmd_check_folder, CheckFolderArgs, FolderCheck, Problem, REJECTED_FILE,
};
pub use lock::{lock_folder, writer_of, FolderLock, LOCK_FILE};
pub use merge::{cmd_merge, merge, MergeArgs};
pub use spec::{first_difference, SweepSpec};

use crate::analysis::stats::{bootstrap_mean_ci, DEFAULT_LEVEL};
use crate::ensemble::{self, grid, job_key, Point, RealizationId, RecordLog, Shard};
use crate::gpu::Backend;
use crate::model::network::Network;
use crate::run::record::{Provenance, Record};
use crate::run::run_cpu;
use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use rayon::prelude::*;
use std::collections::BTreeSet;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

/// File name of the scene inside a sweep folder.
pub const SCENE_FILE: &str = "scene.json";

/// How to run a sweep.
#[derive(Clone, Debug)]
pub struct RunConfig {
    pub out: PathBuf,
    pub shard: Shard,
    /// Worker threads (0: rayon's default).
    pub threads: usize,
    /// Never draw the progress bar.
    pub quiet: bool,
}

/// Relaxes one realization on the sweep's backend.
pub fn run_one(spec: &SweepSpec, point: &Point, id: &RealizationId) -> Result<String> {
    let scene = id.scene(point, &spec.template())?;
    let net = Network::build(&scene).map_err(|e| anyhow::anyhow!("{}: {e}", job_key(point, id)))?;
    let prov = Provenance::cpu("lattice", Some(scene));
    let mut rec = run_cpu(&net, &prov, &spec.solve_options()?, spec.precision()?);
    rec.judge(spec.accuracy());
    Ok(rec.to_json())
}

/// Writes `DIR/scene.json`, or checks that the one there describes the same records.
pub fn claim_dir(dir: &Path, spec: &SweepSpec, shard: Shard) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let path = dir.join(SCENE_FILE);
    if path.exists() {
        let old = SweepSpec::from_file(&path)?;
        if old.identity() != spec.identity() {
            bail!(
                "{} holds a sweep of a different scene ({}); use another --out folder",
                dir.display(),
                first_difference(&old.identity(), &spec.identity())
            );
        }
        check_same_accuracy(dir, &old, spec)?;
        check_same_factorization(dir, &old, spec)?;
    }
    let text = serde_json::to_string_pretty(spec)? + "\n";
    crate::io::write(&path, text.as_bytes())?;
    let shard_path = dir.join("shard.txt");
    if shard_path.exists() {
        let old = std::fs::read_to_string(&shard_path)?;
        if old.trim() != shard.to_string() {
            bail!(
                "{} holds shard {} of this sweep, not {shard}; use another --out folder",
                dir.display(),
                old.trim()
            );
        }
    }
    crate::io::write(&shard_path, format!("{shard}\n").as_bytes())
}

/// Refuses a folder pinned to another factorisation than `spec`'s (a folder begun before the
/// factorisation was pinned holds none and takes `spec`'s).
fn check_same_factorization(dir: &Path, old: &SweepSpec, spec: &SweepSpec) -> Result<()> {
    let want = spec.solve_options()?.factorization.name();
    match old.factorization.as_deref() {
        Some(f) if f != want => bail!(
            "{} holds records made with the factorisation {f}, not {want}; set \"factorization\": \"{f}\" in the scene to resume it, or use another --out folder",
            dir.display()
        ),
        _ => Ok(()),
    }
}

/// Refuses a folder whose records were judged at another accuracy target than `spec`'s (a folder
/// made before the target existed pins none and takes `spec`'s).
pub(crate) fn check_same_accuracy(dir: &Path, old: &SweepSpec, spec: &SweepSpec) -> Result<()> {
    if let Some(a) = old.accuracy {
        if a != spec.accuracy() {
            bail!(
                "{} holds records judged at accuracy {a:e}, not {:e}: set \"accuracy\": {a:e} (or --accuracy {a:e}) to resume it, re-judge it with `fibernet summarize {} --accuracy {:e}`, or use another --out folder",
                dir.display(),
                spec.accuracy(),
                dir.display(),
                spec.accuracy()
            );
        }
    }
    Ok(())
}

fn progress(total: u64, quiet: bool) -> ProgressBar {
    let pb = ProgressBar::with_draw_target(
        Some(total),
        if quiet || !std::io::stderr().is_terminal() {
            ProgressDrawTarget::hidden()
        } else {
            ProgressDrawTarget::stderr()
        },
    );
    pb.set_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {pos}/{len} realizations, {per_sec}, ETA {eta} {msg}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    pb
}

/// Realizations relaxed together per GPU batch in a sweep (a killed sweep loses at most the
/// batch in flight).
pub const GPU_SWEEP_BATCH: usize = 256;

/// Relaxes a batch of realizations on the GPU; one record line each, in order.
fn run_gpu_batch(
    spec: &SweepSpec,
    gpu: &crate::gpu::Gpu,
    batch: &[(Point, RealizationId)],
) -> Result<Vec<String>> {
    let jobs: Vec<(Network, Provenance)> = batch
        .par_iter()
        .map(|(point, id)| -> Result<(Network, Provenance)> {
            let scene = id.scene(point, &spec.template())?;
            let net = Network::build(&scene)
                .map_err(|e| anyhow::anyhow!("{}: {e}", job_key(point, id)))?;
            let prov = Provenance {
                source: "lattice".into(),
                scene: Some(scene),
                backend: spec.backend.clone(),
                adapter: gpu.desc.name.clone(),
                factorization: None,
            };
            Ok((net, prov))
        })
        .collect::<Result<_>>()?;
    let recs = crate::gpu::run_records(
        gpu,
        &jobs,
        &spec.solve_options()?,
        spec.precision()?,
        &crate::gpu::GpuOptions::default(),
    );
    Ok(recs
        .into_iter()
        .map(|mut r| {
            r.judge(spec.accuracy());
            r.to_json()
        })
        .collect())
}

/// Runs `jobs` (skipping those in `done`) in parallel, appending each record to `log`.
fn run_jobs(
    spec: &SweepSpec,
    gpu: Option<&crate::gpu::Gpu>,
    jobs: Vec<(Point, RealizationId)>,
    log: &RecordLog,
    done: &mut BTreeSet<String>,
    all: &mut Vec<Record>,
    pb: &ProgressBar,
) -> Result<()> {
    let todo: Vec<(Point, RealizationId)> = jobs
        .into_iter()
        .filter(|(p, id)| !done.contains(&job_key(p, id)))
        .collect();
    let lines: Vec<Result<String>> = match gpu {
        Some(g) => {
            let mut out = Vec::with_capacity(todo.len());
            for batch in todo.chunks(GPU_SWEEP_BATCH) {
                for line in run_gpu_batch(spec, g, batch)? {
                    log.append(&line)?;
                    pb.inc(1);
                    out.push(Ok(line));
                }
            }
            out
        }
        None => todo
            .par_iter()
            .map(|(p, id)| {
                let line = run_one(spec, p, id)?;
                log.append(&line)?;
                pb.inc(1);
                Ok(line)
            })
            .collect(),
    };
    for line in lines {
        let line = line?;
        let v = Record::from_json(&line)?;
        if let Some(k) = ensemble::record_key(&v) {
            done.insert(k);
        }
        all.push(v);
    }
    Ok(())
}

/// D_far values of the usable, bending-dominated records of a point at the sweep's accuracy
/// target (the summary's default selection, `summary::selected_d_far`).
fn bending_d_far(spec: &SweepSpec, records: &[Record], point: &Point) -> Vec<(RealizationId, f64)> {
    crate::ensemble::summary::selected_d_far(
        records,
        point,
        &crate::ensemble::summary::SummaryOptions {
            accuracy: spec.accuracy(),
            ..Default::default()
        },
        true,
    )
}

/// Whether a point's <D_far> is known to `target` relative half-width from these values.
pub fn precise_enough(values: &[f64], target: f64) -> bool {
    if values.len() < 2 {
        return false;
    }
    match bootstrap_mean_ci(values, 2_000, DEFAULT_LEVEL, 0) {
        Ok(ci) => ci.half_width() < target * ci.mean.abs(),
        Err(_) => false,
    }
}

/// Refuses to resume a folder whose records were made with other solver settings (method, stop
/// rule, presolve, predictor, step control) than `spec`'s.
fn check_same_solver(spec: &SweepSpec, records: &[Record], out: &Path) -> Result<()> {
    let opts = spec.solve_options()?;
    let stop = opts.stop.describe();
    for r in records {
        let (m, s) = (r.method.as_str(), r.stop.as_str());
        if m != spec.method || s != stop {
            bail!(
                "{} holds records made with method {m} and stop {s}, not {} and {stop}; use another --out folder",
                out.display(),
                spec.method
            );
        }
        let pre = r.presolve.as_deref();
        if pre != spec.presolve.as_deref() {
            bail!(
                "{} holds records made with presolve {}, not {}; use another --out folder",
                out.display(),
                pre.unwrap_or("none"),
                spec.presolve.as_deref().unwrap_or("none"),
            );
        }
        let with = r.predictor;
        if with != opts.predictor {
            bail!(
                "{} holds records made {} the tangent predictor; set \"predictor\": {with} in the scene to resume it, or use another --out folder",
                out.display(),
                if with { "with" } else { "without" },
            );
        }
        let with = r.step_control;
        if with != opts.step_control {
            bail!(
                "{} holds records made {} protocol step control; set \"step_control\": {with} in the scene to resume it, or use another --out folder",
                out.display(),
                if with { "with" } else { "without" },
            );
        }
        if let Some(f) = r
            .factorization
            .as_deref()
            .filter(|&f| f != opts.factorization.name())
        {
            bail!(
                "{} holds records made with the factorisation {f}; set \"factorization\": \"{f}\" in the scene to resume it, or use another --out folder",
                out.display(),
            );
        }
        if let Some(rule) = r.step_rule_followed().filter(|&x| x != opts.step_rule) {
            bail!(
                "{} holds records made with step-control rule {rule}; set \"step_rule\": {rule} in the scene to resume it, or use another --out folder",
                out.display(),
            );
        }
    }
    Ok(())
}

/// Runs a sweep into `cfg.out`; returns every record of the folder afterwards.
pub fn run_sweep(spec: &SweepSpec, cfg: &RunConfig) -> Result<Vec<Record>> {
    spec.validate()?;
    let mut pinned = spec.clone();
    pinned.normalize()?;
    let spec = &pinned;
    if spec.target_ci.is_some() && cfg.shard.count > 1 {
        bail!("--target-ci needs every record of a point and cannot run on a --shard: run it unsharded");
    }
    std::fs::create_dir_all(&cfg.out).with_context(|| format!("creating {}", cfg.out.display()))?;
    // One writer per folder, for the whole sweep.
    let _lock = lock_folder(&cfg.out)?;
    claim_dir(&cfg.out, spec, cfg.shard)?;
    let (log, mut all) = RecordLog::open(&cfg.out.join(ensemble::RECORDS_FILE))?;
    // Records already there must come from the same solver settings.
    check_same_solver(spec, &all, &cfg.out)?;
    let mut done = ensemble::done_keys(&all);
    let points = spec.points();
    let base: Vec<(Point, RealizationId)> = points
        .iter()
        .flat_map(|p| spec.base_ids().into_iter().map(move |id| (*p, id)))
        .filter(|(p, id)| cfg.shard.owns(&job_key(p, id)))
        .collect();
    let pending = base
        .iter()
        .filter(|(p, id)| !done.contains(&job_key(p, id)))
        .count() as u64;
    if !cfg.quiet {
        eprintln!(
            "sweep: {} point(s) x {} realization(s) = {}{}; {} already in {}, {pending} to run",
            points.len(),
            spec.base_ids().len(),
            base.len(),
            if cfg.shard == crate::ensemble::Shard::ALL {
                ""
            } else {
                " in this shard"
            },
            base.len() as u64 - pending,
            cfg.out.display()
        );
    }
    // The authors' bending gradient has no GPU version (validate refuses backend "gpu").
    let backend = if spec.rules.sign_error {
        Backend::Cpu
    } else {
        spec.backend()?
    };
    let gpu = crate::gpu::select(backend, &spec.solve_options()?, spec.precision()?)
        .map_err(|e| anyhow::anyhow!("scene field `backend`: \"gpu\": {e}"))?;
    let pb = progress(pending, cfg.quiet);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(cfg.threads)
        .build()
        .context("starting worker threads")?;
    pool.install(|| -> Result<()> {
        run_jobs(spec, gpu.as_ref(), base, &log, &mut done, &mut all, &pb)?;
        if let Some(target) = spec.target_ci {
            // One more placement (inner x annuli realizations) per round for every point that
            // is not yet precise enough; decisions depend only on earlier rounds' records,
            // which are deterministic, so a resumed run takes the same decisions.
            let per_round = spec.inner * spec.annuli;
            let mut next = spec.placements;
            loop {
                let open: Vec<Point> = points
                    .iter()
                    .filter(|p| {
                        let vals: Vec<f64> = bending_d_far(spec, &all, p)
                            .into_iter()
                            .filter(|(id, _)| id.placement < next)
                            .map(|x| x.1)
                            .collect();
                        !precise_enough(&vals, target)
                    })
                    .copied()
                    .collect();
                if open.is_empty() || (next + 1) * per_round > spec.max_realizations {
                    break;
                }
                let ids = grid(spec.inner, next, next + 1, spec.annuli);
                let jobs: Vec<(Point, RealizationId)> = open
                    .iter()
                    .flat_map(|p| ids.iter().map(move |id| (*p, *id)))
                    .collect();
                pb.inc_length(
                    jobs.iter()
                        .filter(|(p, id)| !done.contains(&job_key(p, id)))
                        .count() as u64,
                );
                pb.set_message(format!("adaptive round {}", next + 1 - spec.placements));
                run_jobs(spec, gpu.as_ref(), jobs, &log, &mut done, &mut all, &pb)?;
                next += 1;
            }
        }
        Ok(())
    })?;
    pb.finish_and_clear();
    Ok(all)
}

/// Reads a sweep folder: its scene, shard and records.
pub fn read_dir(dir: &Path) -> Result<(SweepSpec, Shard, Vec<Record>)> {
    let spec = SweepSpec::from_folder(dir)
        .with_context(|| format!("{} is not a sweep folder", dir.display()))?;
    let shard = match std::fs::read_to_string(dir.join("shard.txt")) {
        Ok(s) => Shard::parse(s.trim()).map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?,
        Err(_) => Shard::ALL,
    };
    let records = ensemble::read_records(&dir.join(ensemble::RECORDS_FILE))?;
    Ok((spec, shard, records))
}
