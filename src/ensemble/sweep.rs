//! Sweeps: a scene file (JSON, `docs/scene-format.md`) or the equivalent flags, expanded into
//! sweep points x realizations, run in parallel over realizations, recorded one JSON line each
//! in `DIR/records.jsonl`, resumable after a kill, shardable, with optional adaptive sampling
//! (`target_ci`), and summarised at the end (`summary.rs`).

use crate::analysis::stats::{bootstrap_mean_ci, DEFAULT_LEVEL};
use crate::ensemble::{self, grid, job_key, Point, RealizationId, RecordLog, Shard};
use crate::error::choice;
use crate::gpu::Backend;
use crate::model::network::Network;
use crate::model::rules::Rules;
use crate::model::scene::{Model, Scene};
use crate::run::record::{Provenance, Record};
use crate::run::{run_cpu, Precision};
use crate::solve::{Method, Presolve, SolveOptions, Stop};
use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::collections::BTreeSet;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

/// File name of the scene inside a sweep folder.
pub const SCENE_FILE: &str = "scene.json";

/// What a sweep simulates. Every list is swept as a Cartesian product; each product point gets
/// `inner x placements x annuli` realizations (more with `target_ci`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SweepSpec {
    /// Bond probabilities.
    pub p: Vec<f64>,
    /// Reduced bending stiffnesses kappa_tilde.
    pub kappa: Vec<f64>,
    /// Dipole models (1, 2, 3).
    pub model: Vec<u32>,
    /// Dipole numbers N_d.
    pub nd: Vec<usize>,
    /// System sizes as [R1, R2] pairs.
    pub sizes: Vec<[f64; 2]>,
    /// Number of inner networks.
    pub inner: u64,
    /// Number of dipole placements per inner network.
    pub placements: u64,
    /// Number of outer-annulus networks per placement.
    pub annuli: u64,
    /// Master seed of every random stream.
    pub seed: u64,
    /// Minimiser: "newton", "cg" or "fire".
    pub method: String,
    /// "f64" or "f32".
    pub precision: String,
    /// "cpu", "gpu" (cg and fire; fails if no adapter can run the solve) or "auto" (a hardware
    /// GPU when there is one and the method has a GPU version, else the CPU).
    pub backend: String,
    /// Stop rule, `force:TOL` or `energy-rel:TOL`; null for the precision's default.
    pub stop: Option<String>,
    /// Iteration cap per protocol step.
    pub max_iter: usize,
    /// Newton: start each protocol step from the tangent predictor (`SolveOptions::predictor`);
    /// null for the solver's default (on for Newton), pinned when the sweep starts. Folders made
    /// before the predictor existed hold `false`.
    #[serde(default)]
    pub predictor: Option<bool>,
    /// Newton: a loose FIRE/CG stage before Newton in every protocol step, `fire:force:TOL` or
    /// `cg:force:TOL`; with backend `gpu` (or `auto` on a hardware GPU) the device runs it and
    /// the host's cores polish (the hybrid). Null: none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub presolve: Option<String>,
    /// Final rest length of the dipole bonds.
    pub rest: f64,
    /// Steps of the contraction protocol.
    pub steps: u32,
    /// Half-width of the clamped ring.
    pub dr: f64,
    /// Adaptive sampling: add placements to a point until the 95% CI half-width of <D_far>
    /// (bending-dominated, converged) is below `target_ci` times the mean. Null: off.
    pub target_ci: Option<f64>,
    /// Cap on realizations per point under adaptive sampling.
    pub max_realizations: u64,
    /// Rule set (`paper`, `authors-code`, or rule names joined by `+`; `docs/rules.md`). A
    /// folder holds records of one rule set only.
    #[serde(skip_serializing_if = "Rules::is_paper")]
    pub rules: Rules,
}

impl Default for SweepSpec {
    fn default() -> SweepSpec {
        SweepSpec {
            p: vec![0.55],
            kappa: vec![1e-6],
            model: vec![1],
            nd: vec![1],
            sizes: vec![[12.0, 25.0]],
            inner: 1,
            placements: 10,
            annuli: 10,
            seed: 0,
            method: "newton".into(),
            precision: "f64".into(),
            backend: "cpu".into(),
            stop: None,
            max_iter: 2_000_000,
            predictor: None,
            presolve: None,
            rest: 0.9,
            steps: 10,
            dr: 0.5,
            target_ci: None,
            max_realizations: 1000,
            rules: Rules::PAPER,
        }
    }
}

fn field_err(field: String, msg: impl std::fmt::Display) -> anyhow::Error {
    anyhow::anyhow!("scene field `{field}`: {msg}")
}

impl SweepSpec {
    /// Reads and validates a scene file.
    pub fn from_file(path: &Path) -> Result<SweepSpec> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let spec: SweepSpec =
            serde_json::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        spec.validate()
            .with_context(|| format!("{}", path.display()))?;
        Ok(spec)
    }

    /// The scene of every parameter but the sweep lists (first value of each list).
    pub fn template(&self) -> Scene {
        Scene {
            dr: self.dr,
            rest: self.rest,
            steps: self.steps,
            seed: self.seed,
            rules: self.rules,
            ..Scene::default()
        }
    }

    pub fn method(&self) -> Result<Method> {
        choice(&self.method).map_err(|e| field_err("method".into(), e))
    }

    pub fn precision(&self) -> Result<Precision> {
        choice(&self.precision).map_err(|e| field_err("precision".into(), e))
    }

    pub fn backend(&self) -> Result<Backend> {
        choice(&self.backend).map_err(|e| field_err("backend".into(), e))
    }

    /// Solver options from method, precision, stop and max_iter.
    pub fn solve_options(&self) -> Result<SolveOptions> {
        let method = self.method()?;
        let mut opts = match self.precision()? {
            Precision::F32 => SolveOptions::default_for::<f32>(method),
            Precision::F64 => SolveOptions::default_for::<f64>(method),
        };
        if let Some(s) = &self.stop {
            opts.stop = Stop::parse(s).map_err(|e| field_err("stop".into(), e))?;
        }
        opts.max_iter = self.max_iter;
        if let Some(p) = self.predictor {
            if p && method != Method::Newton {
                return Err(field_err(
                    "predictor".into(),
                    "true needs method newton (the tangent predictor uses its Hessian)",
                ));
            }
            opts.predictor = p;
        }
        if let Some(p) = &self.presolve {
            if method != Method::Newton {
                return Err(field_err(
                    "presolve".into(),
                    "needs method newton (it is the loose stage before Newton)",
                ));
            }
            opts.presolve = Some(Presolve::parse(p).map_err(|e| field_err("presolve".into(), e))?);
        }
        Ok(opts)
    }

    /// Checks every field; the error names the first bad one (`p[1]`, `sizes[0]`, ...).
    pub fn validate(&self) -> Result<()> {
        for (name, empty) in [
            ("p", self.p.is_empty()),
            ("kappa", self.kappa.is_empty()),
            ("model", self.model.is_empty()),
            ("nd", self.nd.is_empty()),
            ("sizes", self.sizes.is_empty()),
        ] {
            if empty {
                return Err(field_err(name.into(), "must list at least one value"));
            }
        }
        for (name, n) in [
            ("inner", self.inner),
            ("placements", self.placements),
            ("annuli", self.annuli),
        ] {
            if n == 0 {
                return Err(field_err(name.into(), "must be >= 1"));
            }
        }
        let method = self.method()?;
        let precision = self.precision()?;
        if method == Method::Newton && precision == Precision::F32 {
            return Err(field_err(
                "precision".into(),
                "method newton runs in f64 only",
            ));
        }
        match self.backend()? {
            Backend::Cpu | Backend::Auto => {}
            Backend::Gpu if method == Method::Newton && self.presolve.is_none() => {
                return Err(field_err(
                    "backend".into(),
                    "\"gpu\": method newton runs on the GPU only as the hybrid (set presolve, e.g. \"fire:force:1e-4\"); or use method cg or fire",
                ))
            }
            Backend::Gpu
                if self
                    .stop
                    .as_deref()
                    .is_some_and(|s| s.starts_with("energy-rel")) =>
            {
                return Err(field_err(
                    "backend".into(),
                    "\"gpu\": the GPU solver supports only the force:TOL stop rule",
                ))
            }
            Backend::Gpu if self.rules.sign_error => {
                return Err(field_err(
                    "backend".into(),
                    "\"gpu\": rule sign-error runs on the CPU only",
                ))
            }
            Backend::Gpu => {}
        }
        if self.max_iter == 0 {
            return Err(field_err("max_iter".into(), "must be >= 1"));
        }
        self.solve_options()?;
        if let Some(t) = self.target_ci {
            if !(t > 0.0 && t < 1.0) {
                return Err(field_err(
                    "target_ci".into(),
                    format!("{t}: must lie in (0, 1), e.g. 0.05"),
                ));
            }
        }
        if self.max_realizations == 0 {
            return Err(field_err("max_realizations".into(), "must be >= 1"));
        }
        let t = self.template();
        t.validate().map_err(|e| field_err("scene".into(), e))?;
        let check = |field: String, s: Scene| s.validate().map_err(|e| field_err(field, e));
        for (i, &p) in self.p.iter().enumerate() {
            check(format!("p[{i}]"), Scene { p, ..t.clone() })?;
        }
        for (i, &kappa) in self.kappa.iter().enumerate() {
            check(format!("kappa[{i}]"), Scene { kappa, ..t.clone() })?;
        }
        for (i, &m) in self.model.iter().enumerate() {
            Model::from_number(m).map_err(|e| field_err(format!("model[{i}]"), e))?;
        }
        for (i, &[r1, r2]) in self.sizes.iter().enumerate() {
            check(
                format!("sizes[{i}]"),
                Scene {
                    r1,
                    r2,
                    ..t.clone()
                },
            )?;
        }
        // N_d must fit every size: build the largest once per size and model.
        let nd_max = *self.nd.iter().max().expect("non-empty");
        for (i, &[r1, r2]) in self.sizes.iter().enumerate() {
            for &m in &self.model {
                let s = Scene {
                    r1,
                    r2,
                    nd: nd_max,
                    model: Model::from_number(m)?,
                    p: 1.0,
                    ..t.clone()
                };
                Network::build(&s).map_err(|e| field_err(format!("nd (with sizes[{i}])"), e))?;
            }
        }
        Ok(())
    }

    /// Pins the stop rule and the predictor: a null `stop` or `predictor` becomes the solver's
    /// current default for the method and precision, written out, so that a later change of
    /// defaults cannot mix rules in one folder.
    pub fn normalize(&mut self) -> Result<()> {
        let opts = self.solve_options()?;
        if self.stop.is_none() {
            self.stop = Some(opts.stop.describe());
        }
        if self.predictor.is_none() {
            self.predictor = Some(opts.predictor);
        }
        Ok(())
    }

    /// The sweep points in their canonical order.
    pub fn points(&self) -> Vec<Point> {
        let mut v = Vec::new();
        for &m in &self.model {
            for &[r1, r2] in &self.sizes {
                for &kappa in &self.kappa {
                    for &p in &self.p {
                        for &nd in &self.nd {
                            v.push(Point {
                                p,
                                kappa,
                                model: m,
                                nd,
                                r1,
                                r2,
                            });
                        }
                    }
                }
            }
        }
        v.sort_by(|a, b| a.cmp_key(b));
        v.dedup_by(|a, b| a.cmp_key(b).is_eq());
        v
    }

    /// The base realizations of every point.
    pub fn base_ids(&self) -> Vec<RealizationId> {
        grid(self.inner, 0, self.placements, self.annuli)
    }

    /// The spec with the fields that do not change any record blanked out (adaptive-sampling
    /// settings): two folders whose specs agree here hold compatible records.
    ///
    /// The sample size (`inner`, `placements`, `annuli`) is not part of it either: records are
    /// keyed by realization, so a folder may grow (rerun with more placements) and keeps what
    /// it has.
    pub fn identity(&self) -> SweepSpec {
        SweepSpec {
            target_ci: None,
            max_realizations: 0,
            inner: 0,
            placements: 0,
            annuli: 0,
            ..self.clone()
        }
    }
}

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
    Ok(run_cpu(&net, &prov, &spec.solve_options()?, spec.precision()?).to_json())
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

/// Names the first top-level field in which two specs differ.
pub fn first_difference(a: &SweepSpec, b: &SweepSpec) -> String {
    let va = serde_json::to_value(a).expect("spec serialises");
    let vb = serde_json::to_value(b).expect("spec serialises");
    if let (Value::Object(ma), Value::Object(mb)) = (&va, &vb) {
        for (k, x) in ma {
            if mb.get(k) != Some(x) {
                return format!("field `{k}`: {x} vs {}", mb.get(k).unwrap_or(&Value::Null));
            }
        }
    }
    "no field".into()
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

/// Runs `jobs` (skipping those in `done`) in parallel, appending each record to `log`.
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
    Ok(recs.iter().map(|r| r.to_json()).collect())
}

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
        let v: Record = serde_json::from_str(&line)?;
        if let Some(k) = ensemble::record_key(&v) {
            done.insert(k);
        }
        all.push(v);
    }
    Ok(())
}

/// D_far values of the converged, bending-dominated records of a point (the summary's default
/// selection, `summary::selected_d_far`).
fn bending_d_far(records: &[Record], point: &Point) -> Vec<(RealizationId, f64)> {
    crate::ensemble::summary::selected_d_far(
        records,
        point,
        &crate::ensemble::summary::SummaryOptions::default(),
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
/// rule, presolve, predictor) than `spec`'s.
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
                        let vals: Vec<f64> = bending_d_far(&all, p)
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
    let spec = SweepSpec::from_file(&dir.join(SCENE_FILE))
        .with_context(|| format!("{} is not a sweep folder", dir.display()))?;
    let shard = match std::fs::read_to_string(dir.join("shard.txt")) {
        Ok(s) => Shard::parse(s.trim()).map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?,
        Err(_) => Shard::ALL,
    };
    let records = ensemble::read_records(&dir.join(ensemble::RECORDS_FILE))?;
    Ok((spec, shard, records))
}

/// Combines shard folders into `out`, refusing different scenes and duplicate realizations.
/// Returns the merged records.
pub fn merge(inputs: &[PathBuf], out: &Path) -> Result<Vec<Record>> {
    if inputs.is_empty() {
        bail!("merge needs at least one input folder");
    }
    let mut spec0: Option<(PathBuf, SweepSpec)> = None;
    let mut seen = BTreeSet::new();
    let mut lines = Vec::new();
    let mut all = Vec::new();
    for dir in inputs {
        let spec = SweepSpec::from_file(&dir.join(SCENE_FILE))
            .with_context(|| format!("{} is not a sweep folder", dir.display()))?;
        let records = ensemble::read_record_lines(&dir.join(ensemble::RECORDS_FILE))?;
        match &spec0 {
            None => spec0 = Some((dir.clone(), spec)),
            Some((d0, s0)) => {
                if s0.identity() != spec.identity() {
                    bail!(
                        "{} and {} hold different scenes ({}): refusing to merge",
                        d0.display(),
                        dir.display(),
                        first_difference(&s0.identity(), &spec.identity())
                    );
                }
            }
        }
        for (line, r) in records {
            let key = ensemble::record_key(&r)
                .ok_or_else(|| anyhow::anyhow!("{}: a record has no scene keys", dir.display()))?;
            if !seen.insert(key.clone()) {
                bail!(
                    "duplicate realization {key} (again in {}): refusing to merge",
                    dir.display()
                );
            }
            lines.push((key, line));
            all.push(r);
        }
    }
    let (_, spec) = spec0.expect("at least one input");
    if out.join(ensemble::RECORDS_FILE).exists() {
        bail!(
            "{} already holds records: merge into a new folder",
            out.display()
        );
    }
    claim_dir(out, &spec, Shard::ALL)?;
    lines.sort();
    let mut text = String::new();
    for (_, l) in &lines {
        text.push_str(l);
        text.push('\n');
    }
    crate::io::write(&out.join(ensemble::RECORDS_FILE), text.as_bytes())?;
    Ok(all)
}

/// Parses an N_d list item: `5` or an inclusive range `1..40`.
fn parse_nd(s: &str) -> Result<Vec<usize>, String> {
    let bad = || format!("invalid --nd {s:?}: expected N or A..B");
    match s.split_once("..") {
        Some((a, b)) => {
            let a: usize = a.trim().parse().map_err(|_| bad())?;
            let b: usize = b.trim().parse().map_err(|_| bad())?;
            if a > b {
                return Err(bad());
            }
            Ok((a..=b).collect())
        }
        None => Ok(vec![s.trim().parse().map_err(|_| bad())?]),
    }
}

/// Parses `R1:R2`.
fn parse_size(s: &str) -> Result<[f64; 2], String> {
    let bad = || format!("invalid --size {s:?}: expected R1:R2, e.g. 12:25");
    let (a, b) = s.split_once(':').ok_or_else(bad)?;
    Ok([
        a.trim().parse().map_err(|_| bad())?,
        b.trim().parse().map_err(|_| bad())?,
    ])
}

/// `fibernet sweep`: flags override the scene file's fields.
#[derive(clap::Args, Debug, Clone)]
pub struct SweepArgs {
    /// Scene file (JSON, docs/scene-format.md). Without one, the defaults and the flags below.
    pub scene: Option<PathBuf>,
    /// Output folder: scene.json, records.jsonl, summary.{json,csv}, fits.csv. Rerunning the same
    /// command resumes.
    #[arg(long)]
    pub out: PathBuf,
    /// Bond probabilities, comma-separated.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub p: Option<Vec<f64>>,
    /// Reduced bending stiffnesses, comma-separated.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub kappa: Option<Vec<f64>>,
    /// Dipole models (1, 2, 3), comma-separated.
    #[arg(long, value_delimiter = ',')]
    pub model: Option<Vec<u32>>,
    /// Dipole numbers, comma-separated; A..B is an inclusive range (e.g. 1..40).
    #[arg(long, value_delimiter = ',')]
    pub nd: Option<Vec<String>>,
    /// System size R1:R2 (repeatable), e.g. --size 12:25 --size 24:50.
    #[arg(long)]
    pub size: Vec<String>,
    /// Inner networks per point.
    #[arg(long)]
    pub inner: Option<u64>,
    /// Dipole placements per inner network.
    #[arg(long)]
    pub placements: Option<u64>,
    /// Outer-annulus networks per placement.
    #[arg(long)]
    pub annuli: Option<u64>,
    /// Master seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// newton, cg or fire.
    #[arg(long)]
    pub method: Option<String>,
    /// f64 or f32.
    #[arg(long)]
    pub precision: Option<String>,
    /// cpu.
    #[arg(long)]
    pub backend: Option<String>,
    /// Stop rule force:TOL or energy-rel:TOL.
    #[arg(long)]
    pub stop: Option<String>,
    /// Newton: true (the default) or false, whether each protocol step starts from the tangent
    /// predictor (scene field `predictor`).
    #[arg(long)]
    pub predictor: Option<bool>,
    /// Newton: a loose FIRE/CG stage before Newton in every step, e.g. fire:force:1e-4 (scene
    /// field `presolve`; on the GPU backend this is the hybrid).
    #[arg(long, value_name = "METHOD:STOP")]
    pub presolve: Option<String>,
    /// Iteration cap per protocol step.
    #[arg(long)]
    pub max_iter: Option<usize>,
    /// Final dipole rest length.
    #[arg(long, allow_hyphen_values = true)]
    pub rest: Option<f64>,
    /// Protocol steps.
    #[arg(long)]
    pub steps: Option<u32>,
    /// Half-width of the clamped ring.
    #[arg(long, allow_hyphen_values = true)]
    pub dr: Option<f64>,
    /// Adaptive sampling: add placements until the 95% CI half-width of <D_far> is below this
    /// fraction of the mean (e.g. 0.05).
    #[arg(long, allow_hyphen_values = true)]
    pub target_ci: Option<f64>,
    /// Cap on realizations per point under --target-ci.
    #[arg(long)]
    pub max_realizations: Option<u64>,
    /// Rule set: paper (the text, default), authors-code (every rule of the authors' code), or
    /// rule names joined by + (second-shell, prune-all, p1-transverse, outer-patch, ring-dfar,
    /// sign-error); docs/rules.md says what each does.
    #[arg(long)]
    pub rules: Option<Rules>,
    /// Run the deterministic slice I/N of the realizations (Slurm arrays: docs/slurm-array.sh).
    #[arg(long)]
    pub shard: Option<String>,
    /// Worker threads (default: all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// No progress bar (it is also off when stderr is not a terminal).
    #[arg(long)]
    pub quiet: bool,
    /// Do not summarise at the end.
    #[arg(long)]
    pub no_summary: bool,
    #[command(flatten)]
    pub summary: crate::ensemble::summary::SummaryArgs,
}

impl SweepArgs {
    /// The scene file (or defaults) with the flags applied, validated.
    pub fn spec(&self) -> Result<SweepSpec> {
        let mut s = match &self.scene {
            Some(p) => SweepSpec::from_file(p)?,
            None => SweepSpec::default(),
        };
        if let Some(v) = &self.p {
            s.p = v.clone();
        }
        if let Some(v) = &self.kappa {
            s.kappa = v.clone();
        }
        if let Some(v) = &self.model {
            s.model = v.clone();
        }
        if let Some(v) = &self.nd {
            let mut nd = Vec::new();
            for x in v {
                nd.extend(parse_nd(x).map_err(|e| anyhow::anyhow!(e))?);
            }
            s.nd = nd;
        }
        if !self.size.is_empty() {
            s.sizes = self
                .size
                .iter()
                .map(|x| parse_size(x))
                .collect::<Result<_, _>>()
                .map_err(|e| anyhow::anyhow!(e))?;
        }
        macro_rules! set {
            ($($f:ident),*) => { $( if let Some(v) = &self.$f { s.$f = v.clone(); } )* };
        }
        set!(
            inner,
            placements,
            annuli,
            seed,
            method,
            precision,
            backend,
            max_iter,
            rest,
            steps,
            dr,
            max_realizations
        );
        if self.stop.is_some() {
            s.stop = self.stop.clone();
        }
        if self.predictor.is_some() {
            s.predictor = self.predictor;
        }
        if self.presolve.is_some() {
            s.presolve = self.presolve.clone();
        }
        if self.target_ci.is_some() {
            s.target_ci = self.target_ci;
        }
        if let Some(r) = self.rules {
            s.rules = r;
        }
        s.validate()?;
        Ok(s)
    }
}

/// Runs `fibernet sweep`.
pub fn cmd_sweep(a: &SweepArgs) -> Result<()> {
    let spec = a.spec()?;
    let shard = match &a.shard {
        Some(s) => Shard::parse(s).map_err(|e| anyhow::anyhow!(e))?,
        None => Shard::ALL,
    };
    let cfg = RunConfig {
        out: a.out.clone(),
        shard,
        threads: a.threads,
        quiet: a.quiet,
    };
    let records = run_sweep(&spec, &cfg)?;
    let n_bad = records.iter().filter(|r| !r.converged).count();
    eprintln!(
        "{}: {} records ({} not converged)",
        cfg.out.display(),
        records.len(),
        n_bad
    );
    if !a.no_summary {
        let s = crate::ensemble::summary::summarize(&records, &a.summary.options()?);
        s.write(&cfg.out)?;
        eprintln!(
            "wrote {}/summary.json, summary.csv, fits.csv",
            cfg.out.display()
        );
    }
    Ok(())
}

/// `fibernet merge`.
#[derive(clap::Args, Debug, Clone)]
pub struct MergeArgs {
    /// Shard folders written by `fibernet sweep --shard I/N`.
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    /// New folder for the merged records (and their summary).
    #[arg(long)]
    pub out: PathBuf,
    /// Do not summarise the merged records.
    #[arg(long)]
    pub no_summary: bool,
    #[command(flatten)]
    pub summary: crate::ensemble::summary::SummaryArgs,
}

/// Runs `fibernet merge`.
pub fn cmd_merge(a: &MergeArgs) -> Result<()> {
    let records = merge(&a.inputs, &a.out)?;
    eprintln!(
        "merged {} records from {} folders into {}",
        records.len(),
        a.inputs.len(),
        a.out.display()
    );
    if !a.no_summary {
        crate::ensemble::summary::summarize(&records, &a.summary.options()?).write(&a.out)?;
    }
    Ok(())
}
