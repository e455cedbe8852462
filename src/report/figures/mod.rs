//! The paper's figures from one command (`fibernet reproduce fig2|fig3|fig4|fig5|fig6|figA1|all
//! [--quick]`): runs (or resumes) the sweeps each figure needs under `results/data[-quick]/`,
//! summarises them, draws `results/figures/*.svg|png` and writes `results/REPORT.md` with our
//! numbers beside the paper's, each with the command that made it.
//!
//! This file holds the command and its arguments, the plan (realization counts and N_d lists of
//! the quick and the full reproduction), the datasets (which sweeps each figure needs, with
//! their pinned settings), and [`Data`], the pooled records and summary that the figures
//! (`figs.rs`: one drawing function per figure) and the report (`report.rs`: REPORT.md and its
//! tables) read.

mod figs;
mod report;

pub use figs::loglog_slope;

use crate::ensemble::summary::{summarize, PointSummary, Summary, SummaryOptions};
use crate::ensemble::sweep::{run_sweep, RunConfig, SweepSpec};
use crate::ensemble::Point;
use crate::model::scene::{BASE_P, BASE_R1, BASE_R2};
use crate::run::record::Record;
use anyhow::{bail, Result};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The figures `reproduce` knows.
pub const FIGURES: [&str; 6] = ["fig2", "fig3", "fig4", "fig5", "fig6", "figA1"];

/// The realization counts and N_d lists of a reproduction.
#[derive(Clone, Debug)]
pub struct Plan {
    pub quick: bool,
    /// N_d of the R2 = 25 sweeps.
    pub nd: Vec<usize>,
    /// placements x annuli for p = 0.55 (inner networks: 1).
    pub grid: (u64, u64),
    /// placements x annuli for p = 1 (the denominator of mu_m/mu).
    pub grid_p1: (u64, u64),
    /// kappa_tilde values of Figs. 2–4.
    pub kappas: Vec<f64>,
    /// placements x annuli of the N_d = 5 histograms (Fig. 5).
    pub grid_hist: (u64, u64),
    /// N_d of the R2 = 50 sweep (Fig. A1).
    pub nd_large: Vec<usize>,
    pub grid_large: (u64, u64),
    /// p_eff fit range for n_c^d.
    pub fit_nd: (usize, usize),
}

impl Plan {
    /// The paper's counts (10 x 10 per point, 40 x 25 for the histograms) or a quick subset
    /// sized for 10 minutes on 2 cores.
    pub fn new(quick: bool) -> Plan {
        if quick {
            Plan {
                quick,
                nd: vec![1, 5, 10, 20, 40],
                grid: (1, 4),
                grid_p1: (1, 1),
                kappas: vec![1e-6, 1e-5, 1e-4],
                grid_hist: (2, 5),
                nd_large: vec![4, 40],
                grid_large: (1, 1),
                fit_nd: (1, 40),
            }
        } else {
            Plan {
                quick,
                nd: (1..=40).collect(),
                grid: (10, 10),
                grid_p1: (10, 10),
                kappas: vec![1e-6, 1e-5, 1e-4],
                grid_hist: (40, 25),
                nd_large: vec![4, 8, 16, 24, 40, 60, 80, 120, 160],
                grid_large: (10, 10),
                fit_nd: (1, 40),
            }
        }
    }
}

/// One sweep a figure reads.
struct Dataset {
    name: &'static str,
    spec: SweepSpec,
}

fn spec(
    p: f64,
    kappa: Vec<f64>,
    model: Vec<u32>,
    nd: Vec<usize>,
    size: [f64; 2],
    g: (u64, u64),
) -> SweepSpec {
    SweepSpec {
        p: vec![p],
        kappa,
        model,
        nd,
        sizes: vec![size],
        inner: 1,
        placements: g.0,
        annuli: g.1,
        // The committed reproductions were made before the tangent predictor and step control
        // existed; pinned so that they resume and read back as they are.
        predictor: Some(false),
        step_control: Some(false),
        accuracy: Some(COMMITTED_ACCURACY),
        ..SweepSpec::default()
    }
}

/// The accuracy target of the committed reproductions (`reproduce` figures and ablation). Their
/// records were made at force 1e-10 before the verdict existed and averaged every converged
/// realization; their estimated D_far errors reach 1.3e-4 (1.2e-6 in the quick data), so at the
/// default 1e-6 target 125 of their converged records would leave the means (1 of the quick
/// reproduction's 2 R2 = 50 ones, emptying its N_d = 4 point; 49 of the full model-1 run's
/// 3,980; 75 of the ablation's Newton arms). Pinned here so that every one stays usable and the
/// committed summaries keep meaning what they meant; a tighter study sets `accuracy` in its own
/// scene.
pub const COMMITTED_ACCURACY: f64 = 1e-3;

/// The stop rule of a plan: the quick reproduction keeps force:1e-10 (the rule its committed
/// records were made with); the full one takes the solver's default (Newton: 1e-12).
fn stop_rule(plan: &Plan) -> Option<String> {
    plan.quick.then(|| "force:1e-10".to_string())
}

fn datasets(plan: &Plan, figs: &[&str]) -> Vec<Dataset> {
    let need = |f: &[&str]| figs.iter().any(|x| f.contains(x));
    let small = [BASE_R1, BASE_R2];
    let mut v = Vec::new();
    if need(&["fig2", "fig3", "fig4", "fig6"]) {
        v.push(Dataset {
            name: "m1-p055",
            spec: spec(
                BASE_P,
                plan.kappas.clone(),
                vec![1],
                plan.nd.clone(),
                small,
                plan.grid,
            ),
        });
        v.push(Dataset {
            name: "m1-p1",
            spec: spec(
                1.0,
                plan.kappas.clone(),
                vec![1],
                plan.nd.clone(),
                small,
                plan.grid_p1,
            ),
        });
    }
    if !plan.quick && plan.nd.contains(&1) && need(&["fig2", "fig3", "fig4"]) {
        // The paper averages N_d = 1 over 1000 realizations (the normaliser of Figs. 2b and 4);
        // the summary pools them with m1-p055's own N_d = 1 realizations (duplicates dropped).
        v.push(Dataset {
            name: "m1-nd1",
            spec: spec(
                BASE_P,
                plan.kappas.clone(),
                vec![1],
                vec![1],
                small,
                plan.grid_hist,
            ),
        });
    }
    if need(&["fig6"]) {
        v.push(Dataset {
            name: "m23-p055",
            spec: spec(
                BASE_P,
                vec![1e-6],
                vec![2, 3],
                plan.nd.clone(),
                small,
                plan.grid,
            ),
        });
        v.push(Dataset {
            name: "m23-p1",
            spec: spec(
                1.0,
                vec![1e-6],
                vec![2, 3],
                plan.nd.clone(),
                small,
                plan.grid_p1,
            ),
        });
    }
    if need(&["fig5"]) {
        v.push(Dataset {
            name: "hist-nd5",
            spec: spec(
                BASE_P,
                vec![1e-6],
                vec![1, 2, 3],
                vec![5],
                small,
                plan.grid_hist,
            ),
        });
    }
    if need(&["figA1"]) {
        let large = [24.0, 50.0];
        v.push(Dataset {
            name: "large-p055",
            spec: spec(
                BASE_P,
                vec![1e-6],
                vec![1],
                plan.nd_large.clone(),
                large,
                plan.grid_large,
            ),
        });
        v.push(Dataset {
            name: "large-p1",
            spec: spec(
                1.0,
                vec![1e-6],
                vec![1],
                plan.nd_large.clone(),
                large,
                (1, 1),
            ),
        });
    }
    v
}

/// Records and summary of the pooled datasets, with provenance for the report.
pub struct Data {
    pub records: Vec<Record>,
    pub summary: Summary,
    /// The selection rules of the summary.
    pub opts: SummaryOptions,
    /// (dataset, folder, realizations, wall seconds of this invocation, sum of the records'
    /// solve times).
    pub runs: Vec<Run>,
}

impl Data {
    fn point(&self, p: f64, kappa: f64, model: u32, nd: usize, r2: f64) -> Option<&PointSummary> {
        self.summary.point(p, kappa, model, nd, r2)
    }

    /// D_far of the used realizations of a point (bending-dominated only if `bending`), sorted by
    /// realization.
    fn d_far(&self, pt: &Point, bending: bool) -> Vec<f64> {
        crate::ensemble::summary::selected_d_far(&self.records, pt, &self.opts, bending)
            .into_iter()
            .map(|x| x.1)
            .collect()
    }
}

/// The summary settings of a reproduction: the fit range of the plan, the accuracy target
/// [`COMMITTED_ACCURACY`], and realizations whose final residual meets the stop tolerance
/// (1e-10) are averaged even when an intermediate protocol step stalled (they are counted as
/// `n_accepted_by_residual`).
pub fn summary_options(plan: &Plan) -> SummaryOptions {
    SummaryOptions {
        fit_nd: Some(plan.fit_nd),
        accept_residual: Some(1e-10),
        accuracy: COMMITTED_ACCURACY,
        ..SummaryOptions::default()
    }
}

/// `fibernet reproduce`.
#[derive(clap::Args, Debug, Clone)]
pub struct ReproduceArgs {
    /// fig2, fig3, fig4, fig5, fig6, figA1 or all; or ablation: the rules of the authors' code
    /// one at a time on identical realizations, and the inner-network spread of n_c^d
    /// (DIR/ablation/REPORT.md; several core-hours, resumable; --quick: a small version); or
    /// ncd-map: n_c^d against p, kappa_tilde and rules with three inversions and inner-network
    /// intervals, and the base point at other sizes and dipole strengths (DIR/ncd-map/REPORT.md;
    /// some 30 core-hours in all, resumable; --quick: seconds).
    pub which: String,
    /// Fewer realizations and N_d values (about 10 minutes on 2 cores); the report says how many.
    #[arg(long)]
    pub quick: bool,
    /// Root of the outputs: DIR/data[-quick]/, DIR/figures/, DIR/REPORT.md.
    #[arg(long, default_value = "results")]
    pub out: PathBuf,
    /// Worker threads (default: all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
    /// Run no sweep: draw from whatever records the data folders already hold (e.g. merged from
    /// a Slurm array, or a sweep still in progress).
    #[arg(long)]
    pub plot_only: bool,
    /// ablation only: every arm at the paper's sizes (1,000 realizations at N_d = 1, 100 per
    /// other N_d) instead of fewer for the single-rule arms.
    #[arg(long)]
    pub full: bool,
}

/// Runs `fibernet reproduce`.
pub fn cmd_reproduce(a: &ReproduceArgs) -> Result<()> {
    if a.which == "ablation" {
        return reproduce_ablation(a);
    }
    if a.which == "ncd-map" {
        return reproduce_ncd_map(a);
    }
    let figs = figures_of(&a.which)?;
    let mut plan = Plan::new(a.quick);
    let t0 = Instant::now();
    let data_root = a.out.join(if a.quick { "data-quick" } else { "data" });
    let fig_dir = a.out.join("figures");
    let (records, runs) = load_datasets(&plan, &figs, a, &data_root)?;
    if a.plot_only {
        // Draw what the folders hold: a partial or reduced run (e.g. N_d in steps of 5) should
        // not fill the tables with empty rows for the plan's other values.
        retain_recorded(&mut plan, &records);
        if plan.nd.is_empty() || plan.kappas.is_empty() {
            let dirs: Vec<String> = runs.iter().map(|r| r.1.display().to_string()).collect();
            anyhow::bail!(
                "--plot-only: {} holds no records of the paper's plan for {} (looked in {}). \
                 --plot-only draws the paper's figures from the folders `fibernet reproduce` \
                 writes; for a sweep of your own, `fibernet summarize DIR` gives its statistics",
                a.out.display(),
                a.which,
                dirs.join(", ")
            );
        }
    }
    let opts = summary_options(&plan);
    let summary = summarize(&records, &opts);
    // The combined summary covers every dataset only when every figure was asked for; a single
    // figure leaves the combined one (and the other figures' report) as they were.
    if a.which == "all" {
        summary.write(&data_root)?;
    }
    let data = Data {
        records,
        summary,
        opts,
        runs,
    };
    let strained = figs::draw(&data, &plan, &figs, &fig_dir)?;
    let total = t0.elapsed().as_secs_f64();
    let report = report::report(&data, &plan, &figs, &strained, total, a);
    let path = a
        .out
        .join(report_name(if a.which == "all" { "all" } else { figs[0] }));
    crate::io::write(&path, report.as_bytes())?;
    eprintln!(
        "wrote {} and {} ({total:.0} s)",
        fig_dir.display(),
        path.display()
    );
    Ok(())
}

/// `fibernet reproduce ablation`: the study's plan and folder.
fn reproduce_ablation(a: &ReproduceArgs) -> Result<()> {
    let plan = if a.quick {
        crate::report::ablation::Plan::quick()
    } else {
        crate::report::ablation::Plan::paper(a.full)
    };
    crate::report::ablation::run(
        &plan,
        &crate::report::ablation::Options {
            out: a.out.join(if a.quick {
                "ablation-quick"
            } else {
                "ablation"
            }),
            plot_only: a.plot_only,
            threads: a.threads,
            quiet: a.quiet,
        },
    )
}

/// `fibernet reproduce ncd-map`: n_c^d against p, kappa_tilde and rules (DIR/ncd-map/).
fn reproduce_ncd_map(a: &ReproduceArgs) -> Result<()> {
    let plan = if a.quick {
        crate::report::ncdmap::Plan::quick()
    } else {
        crate::report::ncdmap::Plan::full()
    };
    crate::report::ncdmap::run(
        &plan,
        &crate::report::ncdmap::Options {
            out: a
                .out
                .join(if a.quick { "ncd-map-quick" } else { "ncd-map" }),
            plot_only: a.plot_only,
            threads: a.threads,
            quiet: a.quiet,
        },
    )
}

/// The figures `which` names: one of [`FIGURES`] (any case) or all of them.
fn figures_of(which: &str) -> Result<Vec<&'static str>> {
    if which == "all" {
        Ok(FIGURES.to_vec())
    } else if let Some(f) = FIGURES.iter().find(|f| f.eq_ignore_ascii_case(which)) {
        Ok(vec![*f])
    } else {
        bail!(
            "unknown figure {:?}: allowed are {}, all, ablation and ncd-map",
            which,
            FIGURES.join(", ")
        );
    }
}

/// A dataset's line in the report's Runs table: (dataset, folder, realizations, wall seconds of
/// this invocation, sum of the records' solve times).
pub type Run = (String, PathBuf, usize, f64, f64);

/// Runs (or, with --plot-only, reads) every dataset the figures need and writes each folder's
/// summary; returns the pooled records and each dataset's line of the Runs table.
fn load_datasets(
    plan: &Plan,
    figs: &[&str],
    a: &ReproduceArgs,
    data_root: &Path,
) -> Result<(Vec<Record>, Vec<Run>)> {
    let mut records = Vec::new();
    let mut runs = Vec::new();
    for mut ds in datasets(plan, figs) {
        ds.spec.stop = stop_rule(plan);
        let dir = data_root.join(ds.name);
        let t = Instant::now();
        eprintln!("sweep {} -> {}", ds.name, dir.display());
        let recs = if a.plot_only {
            crate::ensemble::read_records(&dir.join(crate::ensemble::RECORDS_FILE))?
        } else {
            run_sweep(
                &ds.spec,
                &RunConfig {
                    out: dir.clone(),
                    shard: crate::ensemble::Shard::ALL,
                    threads: a.threads,
                    quiet: a.quiet,
                },
            )?
        };
        if a.plot_only && !dir.exists() {
            eprintln!("{}: no records yet", dir.display());
            runs.push((ds.name.to_string(), dir, 0, 0.0, 0.0));
            continue;
        }
        let opts = summary_options(plan);
        summarize(&recs, &opts).write(&dir)?;
        let solve_s: f64 = recs.iter().map(|r| r.wall_s).sum();
        runs.push((
            ds.name.to_string(),
            dir,
            recs.len(),
            t.elapsed().as_secs_f64(),
            solve_s,
        ));
        records.extend(recs);
    }
    Ok((records, runs))
}

/// Keeps only the plan's N_d and kappa_tilde values that some record has.
fn retain_recorded(plan: &mut Plan, records: &[Record]) {
    let has = |f: &dyn Fn(&crate::run::record::SceneEcho) -> bool| {
        records.iter().any(|r| r.scene.as_ref().is_some_and(f))
    };
    plan.nd.retain(|&n| has(&|s| s.nd == n));
    plan.nd_large.retain(|&n| has(&|s| s.nd == n));
    plan.kappas.retain(|&k| has(&|s| s.kappa == k));
}

/// `REPORT.md` for `all`, `REPORT-<figure>.md` for one figure.
pub fn report_name(which: &str) -> String {
    if which == "all" {
        "REPORT.md".into()
    } else {
        format!("REPORT-{which}.md")
    }
}

/// Pools several summaries' points by key (used by tests).
pub fn points_by_key(s: &Summary) -> BTreeMap<String, &PointSummary> {
    s.points.iter().map(|p| (p.point().key(), p)).collect()
}

/// Scientific notation (`1e-6`), shared by the figures' labels and the report's tables.
fn sci(x: f64) -> String {
    let s = format!("{x:e}");
    match s.split_once('e') {
        Some(("1", e)) => format!("1e{e}"),
        _ => s,
    }
}
