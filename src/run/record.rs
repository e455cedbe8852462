//! One realization's record: the scene, what was built, how it was solved, and the observables.
//! Serialised as one JSON object with stable key names (documented in the README). Everything
//! but `wall_s` is a deterministic function of the inputs.

use crate::model::network::{BuildInfo, Network};
use crate::model::observe::Observables;
use crate::model::rules::Rules;
use crate::model::scene::Scene;
use crate::solve::{Relaxed, SolveOptions, Status};
use serde::{Deserialize, Serialize};

/// Read back with `serde_json::from_str::<Record>`: records made by earlier versions lack some
/// keys, which then take the values those versions implied (`rules` paper, no predictor, no
/// presolve, `d_far_other` NaN).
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
    /// Bond tensions k (L - r) of the final state (not written: for basin comparisons in
    /// memory, `basin.rs`).
    #[serde(skip)]
    pub tensions: Option<Vec<f64>>,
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
        }
    }
}

impl Record {
    pub fn new<T>(
        prov: &Provenance,
        net: &Network,
        opts: &SolveOptions,
        precision: &str,
        relaxed: &Relaxed<T>,
        obs: &Observables,
        wall_s: f64,
    ) -> Record {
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
            step_control: opts.step_control && opts.method == crate::solve::Method::Newton,
            substeps: (opts.step_control && opts.method == crate::solve::Method::Newton)
                .then(|| relaxed.steps.iter().map(|s| s.substeps).collect()),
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
            tensions: None,
        }
    }

    /// The record as one JSON line.
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("records always serialise")
    }
}
