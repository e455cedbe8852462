//! `--p`, `--kappa`, ... : the scene options shared by `run` and `export`.

use clap::Args;
use fibernet::model::scene::{Model, Scene};

#[derive(Args, Debug, Clone)]
pub(crate) struct SceneArgs {
    /// Outer radius R2 of the disk, in lattice spacings. Nodes with R2-dr <= |r| < R2+dr are
    /// clamped.
    #[arg(long, allow_hyphen_values = true, default_value_t = 25.0)]
    pub(crate) r2: f64,
    /// Radius R1 of the inner region holding the dipole centres (must be < R2 - 1).
    #[arg(long, allow_hyphen_values = true, default_value_t = 12.0)]
    pub(crate) r1: f64,
    /// Half-width of the clamped ring. 0.5 reproduces the paper's node counts (2347 at R2 = 25);
    /// the paper's text prints 0.1.
    #[arg(long, allow_hyphen_values = true, default_value_t = 0.5)]
    pub(crate) dr: f64,
    /// Bond occupation probability p in [0, 1].
    #[arg(long, allow_hyphen_values = true, default_value_t = 0.55)]
    pub(crate) p: f64,
    /// Reduced bending stiffness kappa_tilde = kappa/(mu r0^2), >= 0.
    #[arg(long, allow_hyphen_values = true, default_value_t = 1e-6)]
    pub(crate) kappa: f64,
    /// Dipole model: 1 = transverse bonds removed, 2 = each present with probability p,
    /// 3 = all present.
    #[arg(long, allow_hyphen_values = true, default_value_t = 1)]
    pub(crate) model: u32,
    /// Number of dipoles N_d.
    #[arg(long, allow_hyphen_values = true, default_value_t = 1)]
    pub(crate) nd: usize,
    /// Final rest length of the radial dipole bonds (fraction of the lattice spacing).
    #[arg(long, allow_hyphen_values = true, default_value_t = 0.9)]
    pub(crate) rest: f64,
    /// Number of equal rest-length steps of the contraction protocol.
    #[arg(long, allow_hyphen_values = true, default_value_t = 10)]
    pub(crate) steps: u32,
    /// Master seed of every random stream.
    #[arg(long, allow_hyphen_values = true, default_value_t = 0)]
    pub(crate) seed: u64,
    /// Index of the inner network (dilution of bonds with both ends inside R1).
    #[arg(long, allow_hyphen_values = true, default_value_t = 0)]
    pub(crate) inner: u64,
    /// Index of the dipole placement.
    #[arg(long, allow_hyphen_values = true, default_value_t = 0)]
    pub(crate) placement: u64,
    /// Index of the outer-annulus network (dilution of all other bonds).
    #[arg(long, allow_hyphen_values = true, default_value_t = 0)]
    pub(crate) annulus: u64,
    /// Rule set: paper (the paper's text, default), authors-code (every rule of the authors'
    /// public code, which made the paper's numbers), or rule names joined by + to switch rules
    /// on one at a time: second-shell, prune-all, p1-transverse, outer-patch, ring-dfar,
    /// sign-error. docs/rules.md says what each does and what it changes.
    #[arg(long, default_value = "paper")]
    pub(crate) rules: fibernet::model::rules::Rules,
}

impl SceneArgs {
    pub(crate) fn scene(&self) -> Result<Scene, fibernet::error::Error> {
        let s = Scene {
            r2: self.r2,
            r1: self.r1,
            dr: self.dr,
            p: self.p,
            kappa: self.kappa,
            model: Model::from_number(self.model)?,
            nd: self.nd,
            rest: self.rest,
            steps: self.steps,
            seed: self.seed,
            inner: self.inner,
            placement: self.placement,
            annulus: self.annulus,
            rules: self.rules,
        };
        s.validate()?;
        Ok(s)
    }
}
