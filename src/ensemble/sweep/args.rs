//! The `fibernet sweep` command: its flags, each of which overrides the scene file's field of
//! the same name (N_d lists with inclusive ranges `A..B`, sizes as `R1:R2`), the spec they make,
//! validated, and the command itself: run the sweep, report the records, write the summary.

use super::{run_sweep, RunConfig, SweepSpec};
use crate::ensemble::Shard;
use crate::model::rules::Rules;
use anyhow::Result;
use std::path::PathBuf;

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
    /// Bond probabilities, comma-separated (default 0.55).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub p: Option<Vec<f64>>,
    /// Reduced bending stiffnesses, comma-separated (default 1e-6).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub kappa: Option<Vec<f64>>,
    /// Dipole models (1, 2, 3), comma-separated (default 1).
    #[arg(long, value_delimiter = ',')]
    pub model: Option<Vec<u32>>,
    /// Dipole numbers, comma-separated; A..B is an inclusive range (e.g. 1..40) (default 1).
    #[arg(long, value_delimiter = ',')]
    pub nd: Option<Vec<String>>,
    /// System size R1:R2 (repeatable), e.g. --size 12:25 --size 24:50 (default 12:25).
    #[arg(long)]
    pub size: Vec<String>,
    /// Inner networks per point (default 1). Realizations per point: inner x placements x
    /// annuli (default 1 x 10 x 10 = 100); the sweep prints the total before it starts.
    #[arg(long)]
    pub inner: Option<u64>,
    /// Dipole placements per inner network (default 10).
    #[arg(long)]
    pub placements: Option<u64>,
    /// Outer-annulus networks per placement (default 10).
    #[arg(long)]
    pub annuli: Option<u64>,
    /// Master seed (default 0).
    #[arg(long)]
    pub seed: Option<u64>,
    /// newton, cg or fire (default newton).
    #[arg(long)]
    pub method: Option<String>,
    /// f64 or f32 (default f64).
    #[arg(long)]
    pub precision: Option<String>,
    /// cpu (default), gpu or auto: where the realizations are relaxed (as `fibernet run
    /// --backend`).
    #[arg(long)]
    pub backend: Option<String>,
    /// Stop rule force:TOL or energy-rel:TOL (default force:1e-12 for f64 Newton; see
    /// `fibernet run --help` for the others).
    #[arg(long)]
    pub stop: Option<String>,
    /// Newton: true (the default) or false, whether each protocol step starts from the tangent
    /// predictor (scene field `predictor`).
    #[arg(long)]
    pub predictor: Option<bool>,
    /// Newton: true (the default) or false, whether a protocol step too big for the quasi-static
    /// branch is subdivided (scene field `step_control`).
    #[arg(long)]
    pub step_control: Option<bool>,
    /// Newton with step control: its rule, 4 (the default, the current one: rule 3 with the
    /// first protocol step in three parts and the quadratic predictor), 3 (the rule of folders
    /// begun before 2026-12-22's second change), 2 (before 2026-12-22) or 1 (before
    /// 2026-12-17); scene field `step_rule`.
    #[arg(long)]
    pub step_rule: Option<u32>,
    /// Newton: the CPU's factorisation, node-block-auto (the default) or another of `fibernet
    /// run --factorization` (scene field `factorization`; a folder keeps the one it began with).
    #[arg(long, value_name = "NAME")]
    pub factorization: Option<String>,
    /// Newton: a loose FIRE/CG stage before Newton in every step, e.g. fire:force:1e-4 (scene
    /// field `presolve`; on the GPU backend this is the hybrid).
    #[arg(long, value_name = "METHOD:STOP")]
    pub presolve: Option<String>,
    /// Iteration cap per protocol step (default 2000000).
    #[arg(long)]
    pub max_iter: Option<usize>,
    /// Final dipole rest length (default 0.9).
    #[arg(long, allow_hyphen_values = true)]
    pub rest: Option<f64>,
    /// Protocol steps (default 10).
    #[arg(long)]
    pub steps: Option<u32>,
    /// Half-width of the clamped ring (default 0.5).
    #[arg(long, allow_hyphen_values = true)]
    pub dr: Option<f64>,
    /// Adaptive sampling: add placements until the 95% CI half-width of <D_far> is below this
    /// fraction of the mean (e.g. 0.05).
    #[arg(long, allow_hyphen_values = true)]
    pub target_ci: Option<f64>,
    /// Cap on realizations per point under --target-ci (default 1000).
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
        if self.step_control.is_some() {
            s.step_control = self.step_control;
        }
        if self.step_rule.is_some() {
            s.step_rule = self.step_rule;
        }
        if self.factorization.is_some() {
            s.factorization = self.factorization.clone();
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
        if self.summary.accuracy.is_some() {
            s.accuracy = self.summary.accuracy;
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
    let o = a.summary.options_at(spec.accuracy())?;
    eprintln!(
        "{}: {} records ({})",
        cfg.out.display(),
        records.len(),
        crate::ensemble::summary::verdict_counts(&records, &o)
    );
    if !a.no_summary {
        let s = crate::ensemble::summary::summarize(&records, &o);
        s.write(&cfg.out)?;
        eprintln!(
            "wrote {}/summary.json, summary.csv, fits.csv",
            cfg.out.display()
        );
        for line in crate::ensemble::summary::explain_missing(&s) {
            eprintln!("note: {line}");
        }
    }
    Ok(())
}
