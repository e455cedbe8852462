//! `fibernet reproduce ablation`: which rule of the authors' code moves <D_far>, the master curve
//! and n_c^d, measured on identical realizations.
//!
//! Every arm is a rule set (and a solver) run on the same realizations: the same master seed and
//! the same (inner, placement, annulus) indices, so the same inner network, dipole placements and
//! annuli; a rule changes only what it changes, and arm-to-arm differences are paired. Per arm
//! there are three sweep folders under `DIR/data/<arm>/`: `nd1` (p = 0.55, N_d = 1), `grid`
//! (p = 0.55, N_d = 5..40) and `p1` (the p = 1 normaliser). Two arms need no relaxation of
//! their own, because their networks and solves are those of the paper arm (tested in
//! `tests/rules.rs`): `ring-dfar` reads `d_far_other` of the paper records (the paper domain's
//! ring is its clamped set), and `p1-transverse` changes nothing below p = 1, so it takes the
//! paper arm's p = 0.55 records and runs only its own p = 1 folder.
//!
//! The inner-network spread repeats the paper-rule and authors-code model-1 study on five inner
//! networks (`DIR/data/spread-<rules>/`), the paper's design having one.
//!
//! Folders resume and may grow: rerunning with a larger plan (`--full`) adds realizations and
//! keeps what is there (a sweep folder's identity leaves out its sample size).

mod report;

use crate::ensemble::paired::per_inner;
use crate::ensemble::summary::{summarize, Curve, Summary, SummaryOptions};
use crate::ensemble::sweep::{run_sweep, RunConfig, SweepSpec};
use crate::ensemble::RECORDS_FILE;
use crate::model::rules::Rules;
use crate::run::record::Record;
use anyhow::Result;
use std::path::{Path, PathBuf};

/// Placements x annuli of an arm's `nd1` and `grid` folders.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Size {
    pub nd1: (u64, u64),
    pub grid: (u64, u64),
}

/// Where an arm's records come from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Source {
    /// Its own three folders.
    Own,
    /// The paper arm's p = 0.55 records (identical networks below p = 1) and its own p = 1.
    PaperBelowP1,
    /// The paper arm's records with `d_far` read from `d_far_other` (identical relaxations).
    PaperOther,
}

/// One arm of the ablation.
#[derive(Clone, Debug)]
pub struct Arm {
    /// Folder name and label.
    pub name: &'static str,
    pub rules: Rules,
    /// Minimiser and stop rule.
    pub method: &'static str,
    pub stop: &'static str,
    pub size: Size,
    pub source: Source,
}

/// The whole study.
#[derive(Clone, Debug)]
pub struct Plan {
    /// [R1, R2].
    pub size: [f64; 2],
    pub p: f64,
    pub kappa: f64,
    /// N_d of the `grid` folders (N_d = 1 has its own).
    pub nd_grid: Vec<usize>,
    /// Placements of the p = 1 folders (one annulus: p = 1 has no disorder but the placement).
    pub p1_placements: u64,
    pub arms: Vec<Arm>,
    /// Inner networks x placements x annuli, and the N_d, of the spread study.
    pub spread: (u64, u64, u64),
    pub spread_nd: Vec<usize>,
    /// Rule sets of the spread study.
    pub spread_rules: Vec<Rules>,
    pub resamples: usize,
}

const NEWTON_STOP: &str = "force:1e-10";

fn arm(name: &'static str, rules: Rules, size: Size, source: Source) -> Arm {
    Arm {
        name,
        rules,
        method: "newton",
        stop: NEWTON_STOP,
        size,
        source,
    }
}

fn rule(name: &str) -> Rules {
    Rules::parse(name).expect("a rule name of rules.rs")
}

impl Plan {
    /// The committed study at R2 = 25 (`results/ablation/`). The paper and authors-code arms at
    /// the paper's sizes (N_d = 1: 40 x 25 = 1,000; N_d >= 5: 10 x 10 = 100 per point); the
    /// single-rule arms at fewer realizations, which a paired design allows (a rule's effect is
    /// measured against the paper arm on the same realizations); `full` gives every arm the
    /// paper's sizes.
    pub fn paper(full: bool) -> Plan {
        let big = Size {
            nd1: (40, 25),
            grid: (10, 10),
        };
        let pick = |s: Size| if full { big } else { s };
        let half = pick(Size {
            nd1: (8, 25),
            grid: (5, 10),
        });
        let small = pick(Size {
            nd1: (4, 25),
            grid: (3, 10),
        });
        // CG with the energy stop costs about ten Newton relaxations on W.
        let energy = pick(Size {
            nd1: (2, 25),
            grid: (1, 10),
        });
        Plan {
            size: [12.0, 25.0],
            p: 0.55,
            kappa: 1e-6,
            nd_grid: vec![5, 10, 20, 30, 40],
            p1_placements: 10,
            arms: vec![
                arm("paper", Rules::PAPER, big, Source::Own),
                arm("second-shell", rule("second-shell"), half, Source::Own),
                arm("prune-all", rule("prune-all"), half, Source::Own),
                arm(
                    "p1-transverse",
                    rule("p1-transverse"),
                    big,
                    Source::PaperBelowP1,
                ),
                arm("outer-patch", rule("outer-patch"), small, Source::Own),
                arm("ring-dfar", rule("ring-dfar"), big, Source::PaperOther),
                arm("sign-error", rule("sign-error"), small, Source::Own),
                arm("authors-code", Rules::AUTHORS_CODE, big, Source::Own),
                // Every rule but the sign error: the authors' networks and measurement with the
                // exact gradient, whose equilibria always exist (the authors' force has no
                // reachable zero on part of the N_d >= 30 networks).
                arm(
                    "authors-code-exact",
                    Rules::AUTHORS_CODE_EXACT,
                    half,
                    Source::Own,
                ),
                Arm {
                    name: "authors-code-energy",
                    rules: Rules::AUTHORS_CODE,
                    method: "cg",
                    stop: "energy-rel:1e-7",
                    size: energy,
                    source: Source::Own,
                },
            ],
            spread: (5, 5, 5),
            spread_nd: vec![1, 10, 20, 40],
            spread_rules: vec![Rules::PAPER, Rules::AUTHORS_CODE],
            resamples: crate::analysis::stats::DEFAULT_RESAMPLES,
        }
    }

    /// A small study (R2 = 8, N_d up to 4, a few realizations per point) that runs in seconds:
    /// the same code path, for tests.
    pub fn quick() -> Plan {
        let tiny = Size {
            nd1: (2, 3),
            grid: (2, 2),
        };
        let mut p = Plan::paper(false);
        p.size = [4.0, 8.0];
        p.nd_grid = vec![2, 3, 4];
        p.p1_placements = 2;
        p.spread = (2, 2, 2);
        p.spread_nd = vec![1, 2, 4];
        p.resamples = 500;
        for a in &mut p.arms {
            a.size = tiny;
        }
        p
    }

    fn base_spec(&self) -> SweepSpec {
        SweepSpec {
            p: vec![self.p],
            kappa: vec![self.kappa],
            model: vec![1],
            sizes: vec![self.size],
            inner: 1,
            seed: 0,
            method: "newton".into(),
            precision: "f64".into(),
            backend: "cpu".into(),
            stop: Some(NEWTON_STOP.into()),
            // Made before the tangent predictor and step control existed (CG arms have neither).
            predictor: Some(false),
            step_control: Some(false),
            // Made at force 1e-10 before the verdict existed (`COMMITTED_ACCURACY`).
            accuracy: Some(crate::report::figures::COMMITTED_ACCURACY),
            ..SweepSpec::default()
        }
    }

    /// The sweep of `arm`'s folder `set` (`nd1`, `grid` or `p1`).
    pub fn spec(&self, arm: &Arm, set: &str) -> SweepSpec {
        let mut s = self.base_spec();
        s.rules = arm.rules;
        s.method = arm.method.into();
        s.stop = Some(arm.stop.into());
        match set {
            "nd1" => {
                s.nd = vec![1];
                (s.placements, s.annuli) = arm.size.nd1;
            }
            "grid" => {
                s.nd = self.nd_grid.clone();
                (s.placements, s.annuli) = arm.size.grid;
            }
            _ => {
                s.p = vec![1.0];
                s.nd = std::iter::once(1).chain(self.nd_grid.clone()).collect();
                (s.placements, s.annuli) = (self.p1_placements, 1);
            }
        }
        s
    }

    /// The spread study's sweep for `rules` (p = 0.55; its p = 1 normaliser is the arm's).
    pub(crate) fn spread_spec(&self, rules: Rules) -> SweepSpec {
        let mut s = self.base_spec();
        s.rules = rules;
        s.nd = self.spread_nd.clone();
        (s.inner, s.placements, s.annuli) = self.spread;
        s
    }

    /// Every folder to run, in the order that answers the main question first: the paper and
    /// authors-code arms, the single rules that build other networks, the spread, then the rest.
    pub fn folders(&self) -> Vec<(String, SweepSpec)> {
        let mut first = Vec::new();
        let mut later = Vec::new();
        for a in &self.arms {
            let sets: &[&str] = match a.source {
                Source::Own => &["nd1", "grid", "p1"],
                Source::PaperBelowP1 => &["p1"],
                Source::PaperOther => &[],
            };
            let urgent = matches!(
                a.name,
                "paper" | "authors-code" | "second-shell" | "prune-all"
            );
            for set in sets {
                let f = (format!("{}/{set}", a.name), self.spec(a, set));
                if urgent {
                    first.push(f);
                } else {
                    later.push(f);
                }
            }
        }
        for &r in &self.spread_rules {
            first.push((format!("spread-{r}"), self.spread_spec(r)));
        }
        first.extend(later);
        first
    }
}

/// `fibernet reproduce ablation` options.
pub struct Options {
    pub out: PathBuf,
    pub plot_only: bool,
    pub threads: usize,
    pub quiet: bool,
}

/// Records of one folder (empty if it does not exist yet).
fn read(dir: &Path) -> Result<Vec<Record>> {
    let path = dir.join(RECORDS_FILE);
    if !path.exists() {
        return Ok(Vec::new());
    }
    Ok(crate::ensemble::read_records(&path)?)
}

/// The records of one arm, with `d_far` as that arm defines it.
pub struct ArmData {
    pub arm: Arm,
    pub records: Vec<Record>,
    /// Core-seconds of the relaxations this arm ran itself (sum of `wall_s`).
    pub own_core_s: f64,
}

fn arm_records(data: &Path, arm: &Arm) -> Result<ArmData> {
    let own = |set: &str| read(&data.join(arm.name).join(set));
    let paper = |set: &str| read(&data.join("paper").join(set));
    let mut own_core_s = 0.0;
    let mut records = Vec::new();
    let wall = |v: &[Record]| -> f64 { v.iter().map(|r| r.wall_s).sum() };
    match arm.source {
        Source::Own => {
            for set in ["nd1", "grid", "p1"] {
                let v = own(set)?;
                own_core_s += wall(&v);
                records.extend(v);
            }
        }
        Source::PaperBelowP1 => {
            records.extend(paper("nd1")?);
            records.extend(paper("grid")?);
            let v = own("p1")?;
            own_core_s += wall(&v);
            records.extend(v);
        }
        Source::PaperOther => {
            for set in ["nd1", "grid", "p1"] {
                // A record without the other definition (made before it was recorded) is not
                // one of this arm's.
                for mut r in paper(set)? {
                    if !r.d_far_other.is_nan() {
                        std::mem::swap(&mut r.d_far, &mut r.d_far_other);
                        r.rules = arm.rules;
                        records.push(r);
                    }
                }
            }
        }
    }
    Ok(ArmData {
        arm: arm.clone(),
        records,
        own_core_s,
    })
}

/// Summary options of the study under one EMT curve, at the committed studies' accuracy target.
pub(crate) fn options(plan: &Plan, curve: Curve) -> SummaryOptions {
    SummaryOptions {
        resamples: plan.resamples,
        curve,
        accuracy: crate::report::figures::COMMITTED_ACCURACY,
        ..SummaryOptions::default()
    }
}

/// [`options`] for one arm: an arm with the authors' energy stop is averaged whatever its
/// verdict (its D_far errors, 1e-5 to 1 relative, are what it measures).
fn arm_options(plan: &Plan, arm: &Arm, curve: Curve) -> SummaryOptions {
    SummaryOptions {
        include_unusable: arm.stop.starts_with("energy-rel"),
        ..options(plan, curve)
    }
}

/// One arm's statistics under our EMT and under the authors' curve.
pub struct ArmStats {
    pub data: ArmData,
    pub ours: Summary,
    pub theirs: Summary,
}

/// n_c^d and its standard error.
pub type Nc = Option<(f64, f64)>;

/// n_c^d of each inner network of the spread study, under both EMT curves.
pub struct Spread {
    pub rules: Rules,
    /// (inner index, realizations at p = 0.55, n_c^d under our EMT, under the authors' curve).
    pub per_inner: Vec<(u64, usize, Nc, Nc)>,
    pub core_s: f64,
}

fn nc_of(s: &Summary, kappa: f64) -> Option<(f64, f64)> {
    s.fits
        .iter()
        .find(|f| f.over == "bending" && f.kappa == kappa && f.p < 1.0)
        .map(|f| (f.n_c, f.n_c_se))
}

fn spread(plan: &Plan, data: &Path, rules: Rules) -> Result<Spread> {
    let recs = read(&data.join(format!("spread-{rules}")))?;
    let arm_name = if rules.is_paper() {
        "paper"
    } else {
        "authors-code"
    };
    let p1 = read(&data.join(arm_name).join("p1"))?;
    let core_s = recs.iter().map(|r| r.wall_s).sum();
    let ours = per_inner(&recs, &p1, &options(plan, Curve::Emt(Default::default())));
    let theirs = per_inner(&recs, &p1, &options(plan, Curve::authors()));
    let per_inner = ours
        .iter()
        .zip(&theirs)
        .filter(|(a, _)| a.inner < plan.spread.0)
        .map(|(a, b)| {
            (
                a.inner,
                a.records,
                nc_of(&a.summary, plan.kappa),
                nc_of(&b.summary, plan.kappa),
            )
        })
        .collect();
    Ok(Spread {
        rules,
        per_inner,
        core_s,
    })
}

/// Runs the study's sweeps (unless `plot_only`), then writes `DIR/REPORT.md` and the figures.
pub fn run(plan: &Plan, o: &Options) -> Result<()> {
    let data = o.out.join("data");
    if !o.plot_only {
        for (name, spec) in plan.folders() {
            eprintln!("sweep {name}");
            run_sweep(
                &spec,
                &RunConfig {
                    out: data.join(&name),
                    shard: crate::ensemble::Shard::ALL,
                    threads: o.threads,
                    quiet: o.quiet,
                },
            )?;
        }
    }
    let mut arms = Vec::new();
    for a in &plan.arms {
        let d = arm_records(&data, a)?;
        if d.records.is_empty() {
            eprintln!("arm {}: no records yet", a.name);
            continue;
        }
        let ours = summarize(
            &d.records,
            &arm_options(plan, a, Curve::Emt(Default::default())),
        );
        let theirs = summarize(&d.records, &arm_options(plan, a, Curve::authors()));
        arms.push(ArmStats {
            data: d,
            ours,
            theirs,
        });
    }
    let spreads = plan
        .spread_rules
        .iter()
        .map(|&r| spread(plan, &data, r))
        .collect::<Result<Vec<_>>>()?;
    report::write(plan, &arms, &spreads, &o.out)
}
