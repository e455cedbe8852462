//! The branch suite: does a solver setting follow the quasi-static branch of the contraction
//! protocol on small networks?
//!
//! The protocol lowers the dipole bonds' rest lengths in `steps` equal steps with a full
//! minimisation after each; on a multistable landscape a minimiser restarted from the previous
//! minimum can jump to a neighbouring basin when a step is large. The branch the protocol means is
//! the one finer protocols converge to (docs/accuracy.md). Each case here is one small realization
//! (R2 = 6..12) with two references, Newton with the defaults of
//! `SolveOptions::default_for::<f64>(Method::Newton)` (force 1e-12, tangent predictor) but
//! without step control, on protocols [`REF_FACTOR`] = 8 and [`CHECK_FACTOR`] = 16 times finer
//! with the same final rest lengths ([`reference_options`]), and the 8x one checked also against
//! a protocol [`FINE_FACTOR`] = 32 times finer:
//!
//! * the reference is **unsettled** on a case when the 16x or the 32x protocol disagrees with
//!   it (D_far by more than [`BRANCH_TOL`] relative, or another basin by the bond tensions,
//!   [`crate::solve::basin`]), when one of the three did not converge, or when the reference's
//!   own estimated D_far error ([`crate::run::d_far_error_estimate`]) exceeds [`BRANCH_TOL`]
//!   relative (a reference less precise than the test cannot judge it): such a case is
//!   reported, not counted;
//! * a setting is **off-branch** on a counted case when its D_far differs from the 8x reference by
//!   more than [`BRANCH_TOL`] relative (relative to |D_far| or, for a network that transmits
//!   almost nothing, to [`D_FAR_FLOOR`] x force scale x R2); whether the tensions also say another
//!   basin is reported beside it;
//! * a setting that did not converge on every protocol step is reported as such and not judged.

mod report;
pub use report::{csv, report};

use crate::model::energy::Terms;
use crate::model::network::Network;
use crate::model::observe::observe;
use crate::model::scene::{Model, Scene};
use crate::run::{d_far_error_estimate, record};
use crate::solve::basin::{max_tension_difference, tensions, BASIN_DT};
use crate::solve::{relax, Method, SolveOptions, Status};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::fmt::Write;
use std::time::Instant;

/// Largest relative D_far difference of two states on the same branch.
pub const BRANCH_TOL: f64 = 1e-6;
/// D_far values below this fraction of force scale x R2 count as this in relative errors
/// ([`d_far_unit`]), so that a 1e-6 relative error means at least 1e-9 x force scale x R2. A
/// κ̃ = 0 network that transmits nothing has a D_far of rounding size, and converged states of one
/// minimum of it (tensions equal to 1e-9) differ in D_far by up to 8e-10 x force scale x R2 in the
/// committed run (`results/accuracy/branch.csv`); states in two basins differed by 7e-7 or more.
pub const D_FAR_FLOOR: f64 = 1e-3;
/// The reference protocol is this many times finer than the case's.
pub const REF_FACTOR: u32 = 8;
/// The reference is checked against a protocol this many times finer...
pub const CHECK_FACTOR: u32 = 16;
/// ... and against one this many times finer: on some nearly floppy networks the 8x and 16x
/// protocols agree with each other and not with finer ones (docs/accuracy.md, case 44).
pub const FINE_FACTOR: u32 = 32;

/// One solver setting under test: options and a protocol `factor` times the case's steps.
#[derive(Clone, Debug)]
pub struct Setting {
    pub name: &'static str,
    pub what: &'static str,
    /// The `fibernet run` flags that select it (besides `--steps`).
    pub flags: &'static str,
    pub opts: SolveOptions,
    pub factor: u32,
}

/// The settings of the suite, "default" first.
pub fn settings() -> Vec<Setting> {
    let d = SolveOptions::default_for::<f64>(Method::Newton);
    vec![
        Setting {
            name: "default",
            what: "Newton, f64, force 1e-12, tangent predictor and step control (the defaults)",
            flags: "",
            opts: d,
            factor: 1,
        },
        Setting {
            name: "no predictor",
            what: "the defaults without the tangent predictor",
            flags: "--no-predictor",
            opts: SolveOptions {
                predictor: false,
                ..d
            },
            factor: 1,
        },
        Setting {
            name: "no step control",
            what: "the defaults without protocol step control",
            flags: "--no-step-control",
            opts: SolveOptions {
                step_control: false,
                ..d
            },
            factor: 1,
        },
        Setting {
            name: "20 steps",
            what: "the defaults on a protocol twice as fine",
            flags: "",
            opts: d,
            factor: 2,
        },
    ]
}

/// One realization of the suite.
#[derive(Clone, Debug)]
pub struct Case {
    pub id: usize,
    pub scene: Scene,
    pub net: Network,
}

/// A drawn scene that could not be built, and why.
#[derive(Clone, Debug)]
pub struct Skipped {
    pub scene: Scene,
    pub why: String,
}

/// The example: plain ten-step protocols end in another minimum than finer ones.
pub fn example_scene() -> Scene {
    Scene {
        r2: 8.0,
        r1: 4.0,
        nd: 3,
        p: 0.6,
        kappa: 1e-4,
        placement: 2,
        annulus: 2,
        ..Scene::default()
    }
}

/// The κ̃ values the cases cycle through.
pub const KAPPAS: [f64; 6] = [0.0, 1e-8, 1e-6, 1e-5, 1e-4, 1e-3];

fn round2(x: f64) -> f64 {
    (x * 100.0).round() / 100.0
}

/// The `i`-th drawn scene: κ̃, model and dr on a grid cycled by `i` (every combination once in
/// 36 cases), the rest drawn from `rng`.
fn draw(i: usize, rng: &mut ChaCha8Rng) -> Scene {
    let r2 = rng.random_range(6..=12) as f64;
    let p = if rng.random_range(0..8) == 0 {
        1.0
    } else {
        round2(rng.random_range(0.5..=0.7))
    };
    Scene {
        r2,
        r1: r2 / 2.0,
        dr: [0.5, 0.1][(i / 18) % 2],
        p,
        kappa: KAPPAS[i % 6],
        model: [Model::M1, Model::M2, Model::M3][(i / 6) % 3],
        nd: rng.random_range(1..=6),
        rest: round2(rng.random_range(0.8..=0.95)),
        steps: 10,
        seed: rng.random_range(0..1000),
        inner: rng.random_range(0..20),
        placement: rng.random_range(0..50),
        annulus: rng.random_range(0..50),
        ..Scene::default()
    }
}

/// Builds `s`, lowering its N_d until the dipoles fit in R1; a network whose every dipole was
/// dropped (in a component that does not reach the ring) is refused.
fn build(s: &mut Scene) -> Result<Network, String> {
    loop {
        match Network::build(s) {
            Ok(net) if net.dipoles.is_empty() => {
                return Err("every dipole lies in a component that does not reach the ring".into())
            }
            Ok(net) => return Ok(net),
            Err(crate::error::Error::TooManyDipoles { .. }) if s.nd > 1 => s.nd -= 1,
            Err(e) => return Err(e.to_string()),
        }
    }
}

/// `n` cases, deterministic in `seed`: the example first, then drawn scenes (R2 = 6..12,
/// R1 = R2/2, p in 0.5..0.7 or 1, κ̃ in [`KAPPAS`], models 1-3, N_d 1..6 as many as fit, rest
/// 0.8..0.95, dr 0.5 and 0.1, varied seeds and stream indices). Scenes that cannot be built are
/// returned beside the cases and replaced by further draws.
pub fn cases(n: usize, seed: u64) -> (Vec<Case>, Vec<Skipped>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut out, mut skipped) = (Vec::new(), Vec::new());
    let mut scenes = std::iter::once(example_scene()).chain((0..).map(|i| draw(i, &mut rng)));
    while out.len() < n {
        let Some(mut scene) = scenes.next() else {
            break;
        };
        match build(&mut scene) {
            Ok(net) => out.push(Case {
                id: out.len(),
                scene,
                net,
            }),
            Err(why) => skipped.push(Skipped { scene, why }),
        }
        if skipped.len() > n {
            break;
        }
    }
    (out, skipped)
}

/// One relaxation of a case: its D_far, bond tensions (final rest lengths) and cost.
#[derive(Clone, Debug)]
pub struct Run {
    pub d_far: f64,
    pub tensions: Vec<f64>,
    pub status: Status,
    pub wall_s: f64,
    pub iterations: usize,
    pub substeps: usize,
    /// The estimated D_far error ([`crate::run::d_far_error_estimate`]; NaN without one).
    pub d_far_err_est: f64,
}

impl Run {
    /// Every step met the stop rule or stopped at the round-off floor just above it
    /// ([`Status::Floor`]), and D_far is a number.
    pub fn converged(&self) -> bool {
        matches!(self.status, Status::Converged | Status::Floor) && self.d_far.is_finite()
    }

    /// The record's verdict at the default accuracy target ([`crate::run::record::judge`]): it
    /// converged and its D_far error estimate is within the target. An off-branch run that is not
    /// usable was flagged by fibernet itself; one that is usable is a silent error.
    pub fn usable(&self) -> bool {
        record::judge(
            self.converged(),
            self.d_far,
            Some(self.d_far_err_est),
            record::DEFAULT_ACCURACY,
        )
        .is_none()
    }
}

/// Relaxes `net` with `opts` on a protocol `factor` times finer (same final rest lengths).
pub fn solve(net: &Network, opts: &SolveOptions, factor: u32) -> Run {
    let fine = Network {
        steps: factor * net.steps,
        ..net.clone()
    };
    let t0 = Instant::now();
    let r = relax::<f64>(&fine, opts);
    let wall_s = t0.elapsed().as_secs_f64();
    let terms = Terms::<f64>::new(net);
    Run {
        d_far: observe(net, &terms, &r.u).d_far,
        tensions: tensions(&terms, &r.u),
        status: r.worst_status(),
        wall_s,
        iterations: r.steps.iter().map(|s| s.iterations).sum(),
        substeps: r.steps.iter().map(|s| s.substeps).sum(),
        // A missing estimate as NaN: `usable` then judges it as missing.
        d_far_err_est: d_far_error_estimate(net, &terms, &r.u).unwrap_or(f64::NAN),
    }
}

/// The `fibernet run` flags of [`reference_options`] (besides `--steps`).
pub const REF_FLAGS: &str = "--no-step-control";

/// The options of the references: the defaults without step control, so that a reference is
/// the plain fine protocol and does not depend on the step control under test. With step control
/// the references subdivide their first step, from the stress-free state, down to 1/1280 of the
/// ramp, and there some κ̃ = 1e-8 cases pick another minimum than every plain protocol from 10
/// to 640 steps (case 398: D_far 0.4515284 against 0.4515297; `docs/accuracy.md`).
pub fn reference_options() -> SolveOptions {
    // `REF_FLAGS` are these options as `fibernet run` flags.
    SolveOptions {
        step_control: false,
        ..SolveOptions::default_for::<f64>(Method::Newton)
    }
}

/// A case with its references and one run per setting (in the order of [`settings`]).
#[derive(Clone, Debug)]
pub struct CaseResult {
    pub case: Case,
    pub ref8: Run,
    pub ref16: Run,
    pub ref32: Run,
    pub runs: Vec<Run>,
}

/// Runs the references and every setting on one case.
pub fn run_case(case: &Case, settings: &[Setting]) -> CaseResult {
    let r = reference_options();
    CaseResult {
        ref8: solve(&case.net, &r, REF_FACTOR),
        ref16: solve(&case.net, &r, CHECK_FACTOR),
        ref32: solve(&case.net, &r, FINE_FACTOR),
        runs: settings
            .iter()
            .map(|s| solve(&case.net, &s.opts, s.factor))
            .collect(),
        case: case.clone(),
    }
}

/// Runs every case (in parallel over cases).
pub fn run_all(cases: &[Case], settings: &[Setting]) -> Vec<CaseResult> {
    cases.par_iter().map(|c| run_case(c, settings)).collect()
}

/// How a run compares with a reference.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Judgement {
    /// |D_far - D_far(ref)| / [`d_far_unit`] (|D_far(ref)| unless that is near zero).
    pub rel_d_far: f64,
    /// Largest bond tension difference relative to the force scale.
    pub max_dt: f64,
    /// D_far differs by more than [`BRANCH_TOL`] relative (plus the absolute floor).
    pub off_branch: bool,
    /// The tensions differ by more than [`BASIN_DT`]: another minimum.
    pub other_basin: bool,
}

/// The D_far a relative error is taken against: |D_far(ref)|, but at least [`D_FAR_FLOOR`] x
/// force scale x R2 (R2: the largest node radius).
pub fn d_far_unit(net: &Network, reference: &Run) -> f64 {
    let r2 = net
        .nodes
        .iter()
        .map(|p| p[0].hypot(p[1]))
        .fold(0.0, f64::max);
    reference
        .d_far
        .abs()
        .max(D_FAR_FLOOR * net.force_scale() * r2)
}

/// Compares `run` with `reference` on `net`.
pub fn judge(net: &Network, run: &Run, reference: &Run) -> Judgement {
    let rel_d_far = (run.d_far - reference.d_far).abs() / d_far_unit(net, reference);
    let max_dt = max_tension_difference(&run.tensions, &reference.tensions, net.force_scale());
    Judgement {
        rel_d_far,
        max_dt,
        off_branch: !(rel_d_far <= BRANCH_TOL),
        other_basin: !(max_dt <= BASIN_DT),
    }
}

impl CaseResult {
    /// Why the reference is unsettled on this case (not counted), or None when it is settled.
    pub fn unsettled(&self) -> Option<String> {
        if !self.ref8.converged() || !self.ref16.converged() || !self.ref32.converged() {
            return Some(format!(
                "a reference did not converge ({REF_FACTOR}x: {:?}, {CHECK_FACTOR}x: {:?}, {FINE_FACTOR}x: {:?})",
                self.ref8.status, self.ref16.status, self.ref32.status
            ));
        }
        for (f, check) in [(CHECK_FACTOR, &self.ref16), (FINE_FACTOR, &self.ref32)] {
            let j = judge(&self.case.net, &self.ref8, check);
            if j.off_branch || j.other_basin {
                return Some(format!(
                    "{REF_FACTOR}x and {f}x differ: D_far by {:.1e} relative, tensions by {:.1e}",
                    j.rel_d_far, j.max_dt
                ));
            }
        }
        let precision = self.ref8.d_far_err_est.abs() / d_far_unit(&self.case.net, &self.ref8);
        (!(precision <= BRANCH_TOL)).then(|| {
            format!(
                "the {REF_FACTOR}x reference's own D_far error estimate is {precision:.1e} relative, above {BRANCH_TOL:e}"
            )
        })
    }

    /// The judgement of setting `k` against the 8x reference; None when it did not converge.
    pub fn judgement(&self, k: usize) -> Option<Judgement> {
        let run = &self.runs[k];
        run.converged()
            .then(|| judge(&self.case.net, run, &self.ref8))
    }
}

/// The counted cases on which setting `k` is off-branch or did not converge (the suite's
/// failures for the default, `k` = 0).
pub fn failures(results: &[CaseResult], k: usize) -> Vec<usize> {
    results
        .iter()
        .filter(|r| r.unsettled().is_none())
        .filter(|r| r.judgement(k).is_none_or(|j| j.off_branch))
        .map(|r| r.case.id)
        .collect()
}

/// The scene as `fibernet run` flags (every field, so that the line reproduces the case).
pub fn scene_flags(s: &Scene) -> String {
    format!(
        "--r2 {} --r1 {} --dr {} --p {} --kappa {:e} --model {} --nd {} --rest {} --seed {} --inner {} --placement {} --annulus {}",
        s.r2, s.r1, s.dr, s.p, s.kappa, s.model.number(), s.nd, s.rest, s.seed, s.inner, s.placement, s.annulus
    )
}

/// The `fibernet run` line of `scene` on a protocol `factor` times its steps, with `flags`.
pub fn run_line(s: &Scene, factor: u32, flags: &str) -> String {
    let mut l = format!("fibernet run {}", scene_flags(s));
    if factor != 1 || s.steps != 10 {
        write!(l, " --steps {}", factor * s.steps).unwrap();
    }
    if !flags.is_empty() {
        write!(l, " {flags}").unwrap();
    }
    l
}
