//! `fibernet reproduce ncd-map`: how the constraints per dipole n_c^d depend on the bond
//! probability p and the bending stiffness kappa_tilde (the question the paper's EMT section
//! leaves open), for both rule sets, with three inversions of mu_m/mu into p_eff and intervals
//! from the inner-network spread.
//!
//! Per rule set (`paper`, `authors-code`, and `authors-code-exact`: every authors' rule but the
//! sign error, whose solves stall on much of the grid, [`label`]) the study reads five folders
//! under `DIR/data/`:
//! `grid-<rules>` (p x kappa_tilde x N_d, 3 inner networks x 5 placements x 2 annuli per point,
//! the same realizations at every kappa_tilde), `p1-<rules>` and `p1-<rules>-nd` (the p = 1
//! normaliser at N_d = 1 and at the grid's other N_d), `pfine-<rules>`, `pfine-hi-<rules>`
//! (N_d = 1 on a finer p grid, for the self-calibrated curve), and `nd1-<rules>` (N_d = 1 at the
//! grid's p and kappa_tilde, 40 placements x 3 annuli per inner network, pooled with the grid's). The full plan's folders are the
//! scene files of `DIR/scenes/` (a test keeps them equal), so rerunning resumes them; a folder
//! may be partial or still growing (its records are read up to the last complete line, and the
//! report counts them).
//!
//! The three inversions of mu_m/mu into p_eff (`analysis`): fibernet's EMT at each
//! kappa_tilde; the authors' curve read off their figure (kappa_tilde = 1e-6, 1e-5, 1e-4 only);
//! and the self-calibrated curve, fibernet's own <D_far(p, N_d = 1)> / <D_far(p = 1, N_d = 1)>
//! on the grid's and the fine grid's p, made monotone and interpolated.

mod ablation_check;
mod analysis;
mod arms;
mod findings;
mod report;
mod si;

pub use analysis::{Inversion, SelfCurve};
pub use arms::ArmStudy;

use crate::ensemble::sweep::{run_sweep, RunConfig, SweepSpec};
use crate::ensemble::RECORDS_FILE;
use crate::model::rules::Rules;
use crate::run::record::Record;
use anyhow::Result;
use std::path::{Path, PathBuf};

/// The name of rule set `r` in the study's folders, figures and report: `authors-code-exact`
/// for [`Rules::AUTHORS_CODE_EXACT`], else the canonical name.
pub fn label(r: Rules) -> String {
    if r == Rules::AUTHORS_CODE_EXACT {
        "authors-code-exact".into()
    } else {
        r.to_string()
    }
}

/// The study.
#[derive(Clone, Debug)]
pub struct Plan {
    pub quick: bool,
    pub ps: Vec<f64>,
    pub kappas: Vec<f64>,
    pub nds: Vec<usize>,
    /// [R1, R2].
    pub size: [f64; 2],
    /// Inner networks x placements x annuli per grid point (and per fine-grid point).
    pub grid: (u64, u64, u64),
    /// Placements of the p = 1 folders (one inner network, one annulus).
    pub p1_placements: u64,
    /// Placements x annuli per inner network of the `nd1-*` folders: more N_d = 1 realizations
    /// at every grid (p, kappa_tilde), pooled with the grid's own (which they include). D_far at
    /// N_d = 1 is heavy-tailed and depends strongly on the dipole's placement (on inner network
    /// 0 the ablation's realizations with the grid's 10 ids average 6.06e-6 against 8.28e-6 over
    /// its 1,000, REPORT.md), so the grid's 5 placements per inner network bias the fits'
    /// intercept: 40 are drawn.
    pub nd1: (u64, u64),
    /// p of the fine N_d = 1 grid, and of its high-p part with its kappa_tilde.
    pub pfine: Vec<f64>,
    pub pfine_hi: (Vec<f64>, Vec<f64>),
    pub rules: Vec<Rules>,
    /// The base point (p, kappa_tilde) compared with the ablation.
    pub base: (f64, f64),
    pub resamples: usize,
    /// Fewest bending-dominated realizations for a p to enter the self-calibrated curve.
    pub min_bending: usize,
    /// The control arms at the base point: other system sizes and dipole strengths.
    pub arms: Vec<Arm>,
}

/// A control arm: the base point (p, kappa_tilde) of the map at another system size or dipole
/// rest length, with the grid's inner networks x placements x annuli and its own p = 1
/// normaliser ([`Arm::folders`]).
#[derive(Clone, Debug)]
pub struct Arm {
    /// The folders' stem (`size-r35`, `rest08`).
    pub name: String,
    /// [R1, R2].
    pub size: [f64; 2],
    /// N_d, scaled with the area at another size so the dipole density is the grid's.
    pub nds: Vec<usize>,
    /// Final rest length of the dipole bonds (the grid's is 0.9).
    pub rest: f64,
    pub rules: Vec<Rules>,
}

impl Arm {
    fn size(name: &str, size: [f64; 2], nds: &[usize], rules: &[Rules]) -> Arm {
        Arm {
            name: name.into(),
            size,
            nds: nds.to_vec(),
            rest: REST,
            rules: rules.to_vec(),
        }
    }

    fn rest(name: &str, plan_size: [f64; 2], nds: &[usize], rest: f64) -> Arm {
        Arm {
            name: name.into(),
            size: plan_size,
            nds: nds.to_vec(),
            rest,
            rules: vec![Rules::PAPER],
        }
    }

    /// Whether the arm relaxes the grid's own networks and placements (its size is the grid's,
    /// `grid_size`), so that its fits pair with the grid's by inner network; else it is a size
    /// arm, on other networks.
    pub fn on_grid_networks(&self, grid_size: [f64; 2]) -> bool {
        self.size == grid_size
    }

    /// Its folders under rule set `r`: the base point at the arm's N_d, the extra realizations
    /// at its smallest N_d (the `nd1-*` folders' placements and annuli, pooled with the main
    /// folder's as the grid's are), and the p = 1 normaliser.
    pub fn folders(&self, r: Rules) -> [String; 3] {
        [
            format!("{}-{}", self.name, label(r)),
            format!("{}-low-{}", self.name, label(r)),
            format!("{}-p1-{}", self.name, label(r)),
        ]
    }
}

/// The grid's dipole rest length (the paper's 10 % contraction).
pub const REST: f64 = 0.9;

impl Plan {
    /// The committed study (`results/ncd-map/scenes/`).
    pub fn full() -> Plan {
        Plan {
            quick: false,
            ps: vec![0.5, 0.55, 0.58, 0.6, 0.62, 0.64],
            kappas: vec![1e-7, 1e-6, 1e-5, 1e-4, 1e-3],
            nds: vec![1, 10, 20, 30],
            size: [12.0, 25.0],
            grid: (3, 5, 2),
            p1_placements: 10,
            nd1: (40, 3),
            pfine: vec![0.48, 0.52, 0.54, 0.56, 0.57, 0.59, 0.61, 0.63],
            pfine_hi: (vec![0.65, 0.66], vec![1e-4, 1e-3]),
            rules: vec![Rules::PAPER, Rules::AUTHORS_CODE, Rules::AUTHORS_CODE_EXACT],
            base: (0.55, 1e-6),
            resamples: crate::analysis::stats::DEFAULT_RESAMPLES,
            min_bending: 5,
            arms: {
                let (exact, nd) = ([Rules::PAPER, Rules::AUTHORS_CODE_EXACT], [1, 10, 20, 30]);
                vec![
                    Arm::size("size-r35", [17.0, 35.0], &[2, 20, 40, 60], &exact),
                    Arm::size("size-r50", [24.0, 50.0], &[4, 40, 80, 120], &exact),
                    Arm::rest("rest08", [12.0, 25.0], &nd, 0.8),
                    Arm::rest("rest095", [12.0, 25.0], &nd, 0.95),
                ]
            },
        }
    }

    /// The same study small (R2 = 8, two p, two kappa_tilde, N_d up to 4), for tests: seconds.
    pub fn quick() -> Plan {
        Plan {
            quick: true,
            ps: vec![0.55, 0.62],
            kappas: vec![1e-6, 1e-4],
            nds: vec![1, 2, 4],
            size: [4.0, 8.0],
            grid: (2, 2, 1),
            p1_placements: 2,
            nd1: (3, 2),
            pfine: vec![0.5, 0.58, 0.66],
            pfine_hi: (vec![0.7], vec![1e-4]),
            rules: vec![Rules::PAPER, Rules::AUTHORS_CODE, Rules::AUTHORS_CODE_EXACT],
            base: (0.55, 1e-6),
            resamples: 200,
            min_bending: 2,
            arms: vec![
                Arm::size("size-r12", [6.0, 12.0], &[2, 4, 8], &[Rules::PAPER]),
                Arm::rest("rest095", [4.0, 8.0], &[1, 2, 4], 0.95),
            ],
        }
    }

    fn spec(&self, rules: Rules, ps: &[f64], kappas: &[f64], nds: &[usize]) -> SweepSpec {
        SweepSpec {
            p: ps.to_vec(),
            kappa: kappas.to_vec(),
            model: vec![1],
            nd: nds.to_vec(),
            sizes: vec![self.size],
            rest: REST,
            inner: self.grid.0,
            placements: self.grid.1,
            annuli: self.grid.2,
            seed: 0,
            method: "newton".into(),
            precision: "f64".into(),
            backend: "cpu".into(),
            stop: Some("force:1e-12".into()),
            predictor: Some(true),
            step_control: Some(true),
            // The study's folders were begun under rule 1 and resume under it.
            step_rule: Some(1),
            accuracy: Some(1e-6),
            rules,
            ..SweepSpec::default()
        }
    }

    /// Every folder of the study with its sweep, in the order a run makes them: the cheap
    /// normalisers and the fine grid first, the grid last.
    pub fn folders(&self) -> Vec<(String, SweepSpec)> {
        let mut v = Vec::new();
        for &r in &self.rules {
            let mut p1 = self.spec(r, &[1.0], &self.kappas, &[1]);
            (p1.inner, p1.placements, p1.annuli) = (1, self.p1_placements, 1);
            let mut p1nd = p1.clone();
            p1nd.nd = self.nds.iter().copied().filter(|&n| n != 1).collect();
            v.push((format!("p1-{}", label(r)), p1));
            v.push((format!("p1-{}-nd", label(r)), p1nd));
            v.push((
                format!("pfine-{}", label(r)),
                self.spec(r, &self.pfine, &self.kappas, &[1]),
            ));
            v.push((
                format!("pfine-hi-{}", label(r)),
                self.spec(r, &self.pfine_hi.0, &self.pfine_hi.1, &[1]),
            ));
        }
        for &r in &self.rules {
            let mut nd1 = self.spec(r, &self.ps, &self.kappas, &[1]);
            (nd1.placements, nd1.annuli) = self.nd1;
            v.push((format!("nd1-{}", label(r)), nd1));
        }
        for &r in &self.rules {
            v.push((
                format!("grid-{}", label(r)),
                self.spec(r, &self.ps, &self.kappas, &self.nds),
            ));
        }
        for arm in &self.arms {
            for &r in &arm.rules {
                v.extend(arm.folders(r).into_iter().zip(self.arm_specs(arm, r)));
            }
        }
        v
    }

    /// The sweeps of `arm` under `r`, as [`Arm::folders`] names them.
    pub fn arm_specs(&self, arm: &Arm, r: Rules) -> [SweepSpec; 3] {
        let (p, kappa) = self.base;
        let mut main = self.spec(r, &[p], &[kappa], &arm.nds);
        main.sizes = vec![arm.size];
        main.rest = arm.rest;
        let mut low = main.clone();
        low.nd.truncate(1);
        (low.placements, low.annuli) = self.nd1;
        let mut p1 = main.clone();
        p1.p = vec![1.0];
        (p1.inner, p1.placements, p1.annuli) = (1, self.p1_placements, 1);
        [main, low, p1]
    }

    /// Realizations a complete folder holds.
    pub fn expected(spec: &SweepSpec) -> usize {
        spec.points().len() * (spec.inner * spec.placements * spec.annuli) as usize
    }
}

/// `fibernet reproduce ncd-map` options.
pub struct Options {
    pub out: PathBuf,
    pub plot_only: bool,
    pub threads: usize,
    pub quiet: bool,
}

/// One folder as read: its name, the records so far, how many a complete one holds, and
/// whether a sweep was writing it.
pub struct Folder {
    pub name: String,
    pub records: Vec<Record>,
    pub expected: usize,
    pub writing: bool,
}

fn read_folder(data: &Path, name: &str, spec: &SweepSpec) -> Result<Folder> {
    let dir = data.join(name);
    let records = crate::ensemble::read_records(&dir.join(RECORDS_FILE))?;
    let writing = dir.exists() && crate::ensemble::sweep::writer_of(&dir)?.is_some();
    Ok(Folder {
        name: name.to_string(),
        records,
        expected: Plan::expected(spec),
        writing,
    })
}

/// Runs the study's sweeps (unless `plot_only`), then writes `DIR/REPORT.md`, `DIR/headline.md`
/// and `DIR/figures/`.
pub fn run(plan: &Plan, o: &Options) -> Result<()> {
    let data = o.out.join("data");
    let folders = plan.folders();
    if !o.plot_only {
        for (name, spec) in &folders {
            eprintln!("sweep {name}");
            run_sweep(
                spec,
                &RunConfig {
                    out: data.join(name),
                    shard: crate::ensemble::Shard::ALL,
                    threads: o.threads,
                    quiet: o.quiet,
                },
            )?;
        }
    }
    let read: Vec<Folder> = folders
        .iter()
        .map(|(n, s)| read_folder(&data, n, s))
        .collect::<Result<_>>()?;
    if read.iter().all(|f| f.records.is_empty()) {
        anyhow::bail!(
            "{}: no records in any folder of the study (looked for {}); run `fibernet reproduce \
             ncd-map{}` without --plot-only, or the sweeps in {}/README.md",
            data.display(),
            folders
                .iter()
                .map(|f| f.0.as_str())
                .collect::<Vec<_>>()
                .join(", "),
            if plan.quick { " --quick" } else { "" },
            o.out.display()
        );
    }
    let studies: Vec<analysis::RuleStudy> = plan
        .rules
        .iter()
        .map(|&r| analysis::RuleStudy::new(plan, r, &read))
        .collect();
    let ablation = if plan.quick {
        None
    } else {
        ablation_check::AblationCheck::read(plan, &o.out.join("../ablation/data"), &studies)?
    };
    let arms = ArmStudy::all(plan, &read, &studies);
    report::write(plan, &read, &studies, &arms, ablation.as_ref(), &o.out)
}
