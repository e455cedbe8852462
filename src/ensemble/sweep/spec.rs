//! The scene file of a sweep (`DIR/scene.json`, `docs/scene-format.md`): [`SweepSpec`], its
//! defaults, the solver options it names, its validation (the error names the first bad field,
//! `p[1]`, `sizes[0]`, ...), its normalisation (the stop rule and predictor pinned when a sweep
//! starts), its expansion into sweep points and base realizations, and its identity, the part of
//! it that two folders must share to hold compatible records ([`first_difference`] names where
//! two differ).

use crate::ensemble::{grid, Point, RealizationId};
use crate::error::choice;
use crate::gpu::Backend;
use crate::model::network::Network;
use crate::model::rules::Rules;
use crate::model::scene::{Model, Scene};
use crate::run::Precision;
use crate::solve::{Method, Presolve, SolveOptions, Stop};
use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::path::Path;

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
    /// Newton: protocol step control (`SolveOptions::step_control`); null for the solver's
    /// default (on for Newton), pinned when the sweep starts. Folders made before step control
    /// existed hold `false`.
    #[serde(default)]
    pub step_control: Option<bool>,
    /// Newton with step control: its rule (`SolveOptions::step_rule`: 3, the current one, 2 or 1);
    /// null for the current rule, pinned when the sweep starts. Folders made before rule 2 hold
    /// none and count as 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub step_rule: Option<u32>,
    /// Newton: the CPU's factorisation (`SolveOptions::factorization`, e.g. `node-block-auto`);
    /// null for the default, pinned when the sweep starts. Factorisations round differently
    /// (D_far by up to about 7e-7 relative on creeping networks), so a folder keeps one; it
    /// changes no record's branch, so it is not part of the folder's identity, and a folder
    /// refuses to be resumed with another. Folders begun before it was pinned hold none and take
    /// the resuming sweep's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub factorization: Option<String>,
    /// Newton: a loose FIRE/CG stage before Newton in every protocol step, `fire:force:TOL` or
    /// `cg:force:TOL`; with backend `gpu` (or `auto` on a hardware GPU) the device runs it and
    /// the host's cores polish (the hybrid). Null: none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub presolve: Option<String>,
    /// Accuracy target: a record is usable (counted in the means) when it converged and its
    /// estimated D_far error is at most this fraction of its D_far (`run::record::judge`). Null
    /// for the default (1e-6), pinned when the sweep starts. It changes no record's numbers,
    /// only their verdict, so it is not part of the folder's identity; a folder refuses to be
    /// resumed at another target (re-judge it with `fibernet summarize DIR --accuracy A`).
    /// Folders made before the verdict existed hold none and take the resuming sweep's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub accuracy: Option<f64>,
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
            step_control: None,
            step_rule: None,
            factorization: None,
            presolve: None,
            accuracy: None,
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

    /// A sweep folder's own `scene.json` ([`SweepSpec::from_file`]), read as the version that
    /// wrote it meant it: a folder begun before step-control rule 2 holds step control without a
    /// `step_rule`, and its records followed rule 1.
    pub fn from_folder(dir: &Path) -> Result<SweepSpec> {
        let mut spec = SweepSpec::from_file(&dir.join(super::SCENE_FILE))?;
        spec.step_rule = spec.step_rule_followed();
        Ok(spec)
    }

    /// The step-control rule of a folder with this scene ([`crate::solve::step_rule_followed`]).
    fn step_rule_followed(&self) -> Option<u32> {
        crate::solve::step_rule_followed(self.step_control == Some(true), self.step_rule)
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

    /// The accuracy target of the verdict (the default when null).
    pub fn accuracy(&self) -> f64 {
        self.accuracy
            .unwrap_or(crate::run::record::DEFAULT_ACCURACY)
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
        if let Some(c) = self.step_control {
            if c && method != Method::Newton {
                return Err(field_err(
                    "step_control".into(),
                    "true needs method newton (step control follows Newton's solves)",
                ));
            }
            opts.step_control = c;
        }
        if let Some(r) = self.step_rule {
            if !crate::solve::STEP_RULES.contains(&r) {
                return Err(field_err(
                    "step_rule".into(),
                    format!(
                        "{r} is no step-control rule; allowed: {:?} ({} is the current one, {} that of folders that name none)",
                        crate::solve::STEP_RULES,
                        crate::solve::STEP_RULE,
                        crate::solve::STEP_RULE_UNNAMED
                    ),
                ));
            }
            opts.step_rule = r;
        }
        if let Some(f) = &self.factorization {
            if method != Method::Newton {
                return Err(field_err(
                    "factorization".into(),
                    "needs method newton (the factorisation is Newton's)",
                ));
            }
            opts.factorization = crate::solve::newton::Factorization::parse(f)
                .map_err(|e| field_err("factorization".into(), e))?;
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
        if let Some(a) = self.accuracy {
            crate::run::record::check_accuracy("accuracy", a)
                .map_err(|e| field_err("accuracy".into(), e))?;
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

    /// Pins the stop rule, the predictor, step control and the accuracy target: a null `stop`,
    /// `predictor`, `step_control` or `accuracy` becomes the solver's (the verdict's)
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
        if self.step_control.is_none() {
            self.step_control = Some(opts.step_control);
        }
        if self.step_rule.is_none() && opts.step_control {
            self.step_rule = Some(opts.step_rule);
        }
        if self.factorization.is_none() && opts.method == Method::Newton {
            self.factorization = Some(opts.factorization.name().to_string());
        }
        if self.accuracy.is_none() {
            self.accuracy = Some(self.accuracy());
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

    /// The spec with the fields that do not change any record's numbers blanked out
    /// (adaptive-sampling settings, the accuracy target): two folders whose specs agree here hold compatible records.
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
            // A folder written before step control existed holds no `step_control`: it was
            // made without.
            step_control: Some(self.step_control.unwrap_or(false)),
            step_rule: self.step_rule_followed(),
            // The verdict's target changes no record; `claim_dir` checks it on resume.
            accuracy: None,
            // Nor does the factorisation change a record's branch; `claim_dir` checks it too.
            factorization: None,
            ..self.clone()
        }
    }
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
