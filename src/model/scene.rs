//! What to simulate for one realization: geometry, dilution, stiffness, dipoles, protocol,
//! and the three stream indices. Validation gives one-line errors that name the field.

use crate::error::{Error, Result};
use crate::model::rules::Rules;
use serde::{Deserialize, Serialize};

/// How the six transverse bonds between a dipole's outer nodes are treated (paper Sec. 3.4).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Model {
    /// Model 1: the transverse bonds are removed.
    M1 = 1,
    /// Model 2: each transverse bond is present with probability p.
    M2 = 2,
    /// Model 3: all six transverse bonds are present.
    M3 = 3,
}

impl Model {
    pub fn from_number(n: u32) -> Result<Model> {
        match n {
            1 => Ok(Model::M1),
            2 => Ok(Model::M2),
            3 => Ok(Model::M3),
            _ => Err(Error::param("model", n, "must be 1, 2 or 3")),
        }
    }
    pub fn number(self) -> u32 {
        self as u32
    }
}

/// One realization's parameters. Lengths are in lattice spacings r0 = 1, stiffnesses in units of
/// the bond stiffness mu = 1.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Scene {
    /// Outer radius of the disk; nodes with R2 - dr <= |r| < R2 + dr are clamped.
    pub r2: f64,
    /// Dipole centres lie within |r| <= R1; bonds with both ends inside R1 form the inner network.
    pub r1: f64,
    /// Half-width of the clamped boundary ring.
    pub dr: f64,
    /// Bond occupation probability.
    pub p: f64,
    /// Reduced bending stiffness kappa / (mu r0^2).
    pub kappa: f64,
    /// Dipole model (transverse bonds).
    pub model: Model,
    /// Number of dipoles.
    pub nd: usize,
    /// Final rest length of the radial dipole bonds, as a fraction of r0.
    pub rest: f64,
    /// Number of equal rest-length steps of the contraction protocol.
    pub steps: u32,
    /// Master seed of every random stream.
    pub seed: u64,
    /// Index of the inner network (bond dilution inside R1).
    pub inner: u64,
    /// Index of the dipole placement.
    pub placement: u64,
    /// Index of the outer-annulus network (dilution of all other bonds).
    pub annulus: u64,
    /// Rule set: the paper's text (default) or rules of the authors' code (`rules.rs`).
    #[serde(default, skip_serializing_if = "Rules::is_paper")]
    pub rules: Rules,
}

/// The paper's base point, where its figures are drawn and `Scene::default` sits: bond
/// probability p = 0.55, reduced bending stiffness kappa_tilde = 1e-6, R2 = 25 with R1 = 12.
pub(crate) const BASE_P: f64 = 0.55;
/// See [`BASE_P`].
pub(crate) const BASE_KAPPA: f64 = 1e-6;
/// See [`BASE_P`].
pub(crate) const BASE_R2: f64 = 25.0;
/// See [`BASE_P`].
pub(crate) const BASE_R1: f64 = 12.0;

impl Default for Scene {
    fn default() -> Scene {
        Scene {
            r2: BASE_R2,
            r1: BASE_R1,
            dr: 0.5,
            p: BASE_P,
            kappa: BASE_KAPPA,
            model: Model::M1,
            nd: 1,
            rest: 0.9,
            steps: 10,
            seed: 0,
            inner: 0,
            placement: 0,
            annulus: 0,
            rules: Rules::PAPER,
        }
    }
}

fn finite(field: &'static str, v: f64) -> Result<()> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(Error::param(field, v, "must be a finite number"))
    }
}

impl Scene {
    /// A small test scene: radius `r2` (inner radius half of it), 4 dipoles, dipole placement
    /// and annulus draws `k`, the rest the defaults.
    #[cfg(test)]
    pub(crate) fn small_test(r2: f64, k: u64) -> Scene {
        Scene {
            r2,
            r1: r2 / 2.0,
            nd: 4,
            placement: k,
            annulus: k,
            ..Scene::default()
        }
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<()> {
        for (field, v) in [
            ("r2", self.r2),
            ("r1", self.r1),
            ("dr", self.dr),
            ("p", self.p),
            ("kappa", self.kappa),
            ("rest", self.rest),
        ] {
            finite(field, v)?;
        }
        if !(0.0..=1.0).contains(&self.p) {
            return Err(Error::param("p", self.p, "must lie in [0, 1]"));
        }
        if self.kappa < 0.0 {
            return Err(Error::param("kappa", self.kappa, "must be >= 0"));
        }
        if !(self.dr > 0.0 && self.dr < 1.0) {
            return Err(Error::param("dr", self.dr, "must lie in (0, 1)"));
        }
        if !(self.r2 >= 3.0 && self.r2 <= 400.0) {
            return Err(Error::param("r2", self.r2, "must lie in [3, 400]"));
        }
        if !(self.r1 >= 1.0) {
            return Err(Error::param("r1", self.r1, "must be >= 1"));
        }
        if self.r1 >= self.r2 - 1.0 {
            return Err(Error::param(
                "r1",
                self.r1,
                format!(
                    "must be < R2 - 1 = {} so that dipole hexagons stay off the clamped ring",
                    self.r2 - 1.0
                ),
            ));
        }
        if !(self.rest > 0.0 && self.rest <= 2.0) {
            return Err(Error::param("rest", self.rest, "must lie in (0, 2]"));
        }
        if self.steps == 0 || self.steps > 10_000 {
            return Err(Error::param("steps", self.steps, "must lie in [1, 10000]"));
        }
        Ok(())
    }
}
