//! One realization's record: the scene, what was built, how it was solved, and the observables.
//! Serialised as one JSON object with stable key names (documented in docs/records.md). Everything
//! but `wall_s` is a deterministic function of the inputs.

use crate::model::network::{BuildInfo, Network};
use crate::model::observe::Observables;
use crate::model::rules::Rules;
use crate::model::scene::Scene;
use crate::solve::{Relaxed, SolveOptions, Status};
use serde::{Deserialize, Serialize};

/// Read back with [`Record::from_json`]: records made by earlier versions lack some keys, which
/// then take the values those versions implied (`rules` paper, no predictor, no presolve,
/// `d_far_other` NaN, the verdict judged from the fields at [`DEFAULT_ACCURACY`]).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Record {
    /// Where the network came from: "lattice" (built from the scene) or the network file's path.
    pub source: String,
    /// The scene (absent for networks read from a file).
    #[serde(flatten)]
    pub scene: Option<SceneEcho>,
    pub steps: u32,
    /// The rule set the network was built, solved and measured with (`rules.rs`): `paper`,
    /// `authors-code`, or rule names joined by `+`.
    #[serde(default = "paper_rules")]
    pub rules: Rules,
    #[serde(flatten)]
    pub info: BuildInfo,
    pub n_nodes: usize,
    pub n_bonds: usize,
    pub n_triplets: usize,
    pub n_dipoles: usize,
    pub backend: String,
    pub adapter: String,
    pub method: String,
    pub precision: String,
    pub stop: String,
    /// Newton started each protocol step from the tangent predictor; absent when not (records
    /// made before the predictor existed, CG and FIRE, `--no-predictor`).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub predictor: bool,
    /// The loose FIRE/CG stage run before Newton in every protocol step (`--presolve`), e.g.
    /// `fire:force:1e-4`; absent without one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub presolve: Option<String>,
    /// Newton ran with protocol step control (`SolveOptions::step_control`); absent when not
    /// (records made before step control existed, CG and FIRE, `--no-step-control`).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub step_control: bool,
    /// The step-control rule (`SolveOptions::step_rule`); absent without step control and in
    /// records made before rule 2, which followed rule 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub step_rule: Option<u32>,
    /// Newton's factorisation: the CPU's (`SolveOptions::factorization`, e.g. `node-block-auto`)
    /// or, for Newton on the device, the device's (`device-sparse`, `device-band`;
    /// `--gpu-factor`): factorisations round differently, so reproducing a record bit for bit
    /// needs its own. Absent for CG and FIRE, and in records made before it was recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub factorization: Option<String>,
    /// Sub-steps each protocol step was solved in under step control (1: not subdivided);
    /// absent without step control.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub substeps: Option<Vec<usize>>,
    /// Iterations of that stage per protocol step; absent without one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub presolve_iterations: Option<Vec<usize>>,
    #[serde(deserialize_with = "null_as_nan")]
    pub d_far: f64,
    /// D_far by the other definition: over the ring about the centre node's final position when
    /// `d_far` is the paper's (all clamped nodes about the origin), and the paper's under rule
    /// `ring-dfar`.
    #[serde(default = "nan", deserialize_with = "null_as_nan")]
    pub d_far_other: f64,
    #[serde(deserialize_with = "null_as_nan")]
    pub d_loc: f64,
    #[serde(deserialize_with = "null_as_nan")]
    pub e_stretch: f64,
    #[serde(deserialize_with = "null_as_nan")]
    pub e_bend: f64,
    /// "bending" when E_stretch < E_bend, else "stretching".
    pub regime: String,
    /// Largest force on a free node after the last step, relative to the force scale.
    #[serde(deserialize_with = "null_as_nan")]
    pub residual: f64,
    pub converged: bool,
    /// Worst status over the protocol steps.
    pub status: Status,
    /// Iterations of each protocol step.
    pub iterations: Vec<usize>,
    pub force_evals: usize,
    pub wall_s: f64,
    /// Estimated error of `d_far` (this minus the fully converged value) implied by the final
    /// residual: minus one Newton correction, -(grad D_far . H^-1 F), see
    /// `solve::newton::d_far_correction`. Absent when the Hessian could not be factorised.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub d_far_err_est: Option<f64>,
    /// Measured error of `d_far` against the f64 Newton reference (`--check-against newton`):
    /// this `d_far` minus Newton's. Absent unless asked for (or if the reference did not converge).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub d_far_check: Option<f64>,
    /// The verdict: the record met the stop rule (`converged`) and its estimated D_far error is
    /// within `accuracy` ([`judge`]). Only usable records enter an ensemble's means. Records
    /// made before the verdict existed hold no such key and are judged on reading
    /// ([`Record::from_json`]) at [`DEFAULT_ACCURACY`].
    #[serde(default)]
    pub usable: bool,
    /// The first test a record that is not usable failed; absent when usable.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub unusable: Option<Unusable>,
    /// The relative D_far accuracy target the verdict was judged at.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub accuracy: Option<f64>,
    /// Bond tensions k (L - r) of the final state (not written: for basin comparisons in
    /// memory, `basin.rs`).
    #[serde(skip)]
    pub tensions: Option<Vec<f64>>,
}

/// The default accuracy target: a record is usable when its estimated D_far error is at most
/// 1e-6 of its D_far.
pub const DEFAULT_ACCURACY: f64 = 1e-6;

/// An estimated D_far error at most this (absolute) meets any accuracy target: about the f64
/// round-off of D_far itself (a sum of ring forces of order 1e-16 times radii of order 25), far
/// below any ensemble's mean (one dipole at p = 0.55, R2 = 25 averages about 8e-6, at p = 1
/// about 1.2). It lets a D_far that is zero up to round-off (a dipole whose force does not reach
/// the ring: D_far 4.3e-14, estimate 4.3e-14 in `results/ablation/data/spread-paper`) count as
/// usable, which a relative test never would.
pub const D_FAR_ERROR_FLOOR: f64 = 1e-13;

/// Why a record is not usable: the first test it failed, in the order of [`judge`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Unusable {
    /// Some protocol step did not meet the stop rule (`converged` is false).
    NotConverged,
    /// The record has no D_far error estimate (the Hessian could not be factorised, or D_far
    /// is not a number).
    NoErrorEstimate,
    /// The estimated D_far error exceeds the accuracy target.
    DFarError,
}

impl Unusable {
    /// Every kind, in the order of the tests.
    pub const ALL: [Unusable; 3] = [
        Unusable::NotConverged,
        Unusable::NoErrorEstimate,
        Unusable::DFarError,
    ];

    /// The key as records and summaries write it.
    pub fn name(self) -> &'static str {
        match self {
            Unusable::NotConverged => "not_converged",
            Unusable::NoErrorEstimate => "no_error_estimate",
            Unusable::DFarError => "d_far_error",
        }
    }
}

/// The D_far error test alone: `None` when the estimated error `err_est` of `d_far` is at most
/// `accuracy * |d_far|` (or at most [`D_FAR_ERROR_FLOOR`]); otherwise why not. A missing or
/// non-finite estimate, or a non-finite D_far, is [`Unusable::NoErrorEstimate`]. D_far = 0
/// passes only with an estimate within the floor.
pub fn d_far_error_test(d_far: f64, err_est: Option<f64>, accuracy: f64) -> Option<Unusable> {
    let e = match err_est {
        Some(e) if e.is_finite() && d_far.is_finite() => e.abs(),
        _ => return Some(Unusable::NoErrorEstimate),
    };
    if e <= accuracy * d_far.abs() || e <= D_FAR_ERROR_FLOOR {
        None
    } else {
        Some(Unusable::DFarError)
    }
}

/// The verdict on a record's numbers: `None` (usable) when it converged (met the stop rule in
/// every protocol step) and its D_far error estimate is within `accuracy` relative
/// ([`d_far_error_test`]); otherwise the first test it failed.
pub fn judge(converged: bool, d_far: f64, err_est: Option<f64>, accuracy: f64) -> Option<Unusable> {
    if !converged {
        return Some(Unusable::NotConverged);
    }
    d_far_error_test(d_far, err_est, accuracy)
}

/// Checks an accuracy target (flag or scene field `name`): a relative error in (0, 1].
pub fn check_accuracy(name: &str, a: f64) -> Result<f64, String> {
    if a > 0.0 && a <= 1.0 {
        Ok(a)
    } else {
        Err(format!(
            "invalid {name} = {a}: must be a relative D_far error in (0, 1], e.g. 1e-6 (the default)"
        ))
    }
}

fn paper_rules() -> Rules {
    Rules::PAPER
}

fn nan() -> f64 {
    f64::NAN
}

/// JSON has no NaN: serde_json writes a NaN observable as null, read back as NaN.
fn null_as_nan<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// The scene parameters as they appear in a record.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SceneEcho {
    pub r2: f64,
    pub r1: f64,
    pub dr: f64,
    pub p: f64,
    pub kappa: f64,
    pub model: u32,
    pub nd: usize,
    pub rest: f64,
    pub seed: u64,
    pub inner: u64,
    pub placement: u64,
    pub annulus: u64,
}

impl From<&Scene> for SceneEcho {
    fn from(s: &Scene) -> SceneEcho {
        SceneEcho {
            r2: s.r2,
            r1: s.r1,
            dr: s.dr,
            p: s.p,
            kappa: s.kappa,
            model: s.model.number(),
            nd: s.nd,
            rest: s.rest,
            seed: s.seed,
            inner: s.inner,
            placement: s.placement,
            annulus: s.annulus,
        }
    }
}

/// Where a realization came from and what ran it.
#[derive(Clone, Debug)]
pub struct Provenance {
    /// "lattice" for a network built from `scene`, else the network file's path.
    pub source: String,
    /// The scene a lattice network was built from; None for a network file.
    pub scene: Option<Scene>,
    pub backend: String,
    pub adapter: String,
    /// The factorisation that ran Newton where it was not the CPU's (`device-sparse`,
    /// `device-band`); None: the CPU's, `SolveOptions::factorization`.
    pub factorization: Option<String>,
}

impl Provenance {
    /// A network built from `scene` (or from a file when `scene` is None, with `source` its
    /// path), to be run on the CPU.
    pub fn cpu(source: &str, scene: Option<Scene>) -> Provenance {
        Provenance {
            source: source.to_string(),
            scene,
            backend: "cpu".into(),
            adapter: "cpu".into(),
            factorization: None,
        }
    }
}

impl Record {
    /// The step-control rule the record followed ([`crate::solve::step_rule_followed`]).
    pub fn step_rule_followed(&self) -> Option<u32> {
        crate::solve::step_rule_followed(self.step_control, self.step_rule)
    }

    pub fn new<T>(
        prov: &Provenance,
        net: &Network,
        opts: &SolveOptions,
        precision: &str,
        relaxed: &Relaxed<T>,
        obs: &Observables,
        wall_s: f64,
    ) -> Record {
        let controlled = opts.step_control && opts.method == crate::solve::Method::Newton;
        Record {
            source: prov.source.clone(),
            scene: prov.scene.as_ref().map(SceneEcho::from),
            steps: net.steps,
            rules: net.rules,
            info: net.info.clone(),
            n_nodes: net.nodes.len(),
            n_bonds: net.bonds.len(),
            n_triplets: net.triplets.len(),
            n_dipoles: net.dipoles.len(),
            backend: prov.backend.clone(),
            adapter: prov.adapter.clone(),
            method: opts.method.name().to_string(),
            precision: precision.to_string(),
            stop: opts.stop.describe(),
            predictor: opts.predictor && opts.method == crate::solve::Method::Newton,
            step_control: controlled,
            step_rule: controlled.then_some(opts.step_rule),
            factorization: (opts.method == crate::solve::Method::Newton).then(|| {
                prov.factorization
                    .clone()
                    .unwrap_or_else(|| opts.factorization.name().to_string())
            }),
            substeps: controlled.then(|| relaxed.steps.iter().map(|s| s.substeps).collect()),
            presolve: opts.presolve.map(|p| p.describe()),
            presolve_iterations: opts.presolve.map(|_| {
                relaxed
                    .steps
                    .iter()
                    .map(|s| s.presolve_iterations)
                    .collect()
            }),
            d_far: obs.d_far,
            d_far_other: obs.d_far_other,
            d_loc: obs.d_loc,
            e_stretch: obs.e_stretch,
            e_bend: obs.e_bend,
            regime: obs.regime().to_string(),
            residual: obs.residual,
            converged: relaxed.converged(),
            status: relaxed.worst_status(),
            iterations: relaxed.steps.iter().map(|s| s.iterations).collect(),
            force_evals: relaxed.steps.iter().map(|s| s.force_evals).sum(),
            wall_s,
            d_far_err_est: None,
            d_far_check: None,
            usable: false,
            unusable: None,
            accuracy: None,
            tensions: None,
        }
    }

    /// The verdict on this record at `accuracy` ([`judge`]), from its fields.
    pub fn verdict(&self, accuracy: f64) -> Option<Unusable> {
        judge(self.converged, self.d_far, self.d_far_err_est, accuracy)
    }

    /// Sets `usable`, `unusable` and `accuracy` to the verdict at `accuracy`.
    pub fn judge(&mut self, accuracy: f64) {
        let v = self.verdict(accuracy);
        self.usable = v.is_none();
        self.unusable = v;
        self.accuracy = Some(accuracy);
    }

    /// Reads one JSON record; a record made before the verdict existed (no `accuracy` key) is
    /// judged from its fields at [`DEFAULT_ACCURACY`].
    pub fn from_json(line: &str) -> serde_json::Result<Record> {
        let mut r: Record = serde_json::from_str(line)?;
        if r.accuracy.is_none() {
            r.judge(DEFAULT_ACCURACY);
        }
        Ok(r)
    }

    /// The record as one JSON line.
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("records always serialise")
    }
}
