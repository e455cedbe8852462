//! Minimisers and the contraction protocol.
//!
//! Each minimiser is an `init`/`step` pair over an explicit state struct ([`fire::FireState`],
//! [`cg::CgState`]); [`minimize`] drives one to convergence and [`relax`] runs the protocol:
//! the ramped rest lengths are lowered in `steps` equal steps with a full minimisation after each.
//!
//! Length: the solver options (one struct for flags, scenes and records), what a protocol
//! prepares once per network (`Prepared`, with Newton's linear algebra on the CPU or elsewhere)
//! and the protocol drivers that use both are one interface, which every backend calls.

pub mod basin;
pub mod cg;
mod control;
pub mod fire;
pub mod band;
pub mod newton;

use crate::model::energy::{forces, Energy, Terms};
use crate::model::network::Network;
use crate::real::Real;
pub use control::{
    branch_nonlinearity, position_miss, step_rule_followed, STEP_CHECK_TOL, STEP_CONTROL_DEPTH,
    STEP_CONTROL_MISS, STEP_CONTROL_RHO, STEP_CONTROL_WILD, STEP_RULE, STEP_RULES,
    STEP_RULE_UNNAMED,
};
use control::{controlled_step, first_step_in_parts, lowest, tangent};
use serde::Serialize;

/// Which minimiser (the one enum for flags, scene files and records).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// FIRE 2.0 (Guénolé et al. 2020), semi-implicit Euler.
    Fire,
    /// Nonlinear conjugate gradient, Polak–Ribière+, with a derivative-only line search.
    Cg,
    /// Newton with the exact sparse Hessian, Levenberg–Marquardt safeguard and a line search
    /// (the f64 reference; see `solve/newton/`).
    Newton,
}

impl Method {
    pub fn name(self) -> &'static str {
        match self {
            Method::Fire => "fire",
            Method::Cg => "cg",
            Method::Newton => "newton",
        }
    }
}

/// When a minimisation stops.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub enum Stop {
    /// Largest force on a free node below `tol` times the network's force scale (the default).
    Force(f64),
    /// Relative energy change between iterations below `tol` (the rule of the authors' code; it
    /// has no force test and is kept so that its error can be measured).
    EnergyRel(f64),
}

impl Stop {
    /// Parses `force:1e-10` or `energy-rel:1e-7`.
    pub fn parse(s: &str) -> Result<Stop, String> {
        let (kind, val) = s
            .split_once(':')
            .ok_or_else(|| format!("invalid --stop {s:?}: expected force:TOL or energy-rel:TOL"))?;
        let tol: f64 = val.parse().map_err(|_| {
            format!("invalid --stop tolerance {val:?}: expected a number such as 1e-7")
        })?;
        if !(tol > 0.0 && tol.is_finite()) {
            return Err(format!(
                "invalid --stop tolerance {tol}: must be a positive finite number"
            ));
        }
        match kind {
            "force" => Ok(Stop::Force(tol)),
            "energy-rel" => Ok(Stop::EnergyRel(tol)),
            _ => Err(format!(
                "invalid --stop rule {kind:?}: allowed are force:TOL and energy-rel:TOL"
            )),
        }
    }

    pub fn describe(&self) -> String {
        match self {
            Stop::Force(t) => format!("force:{t:e}"),
            Stop::EnergyRel(t) => format!("energy-rel:{t:e}"),
        }
    }
}

/// Options of one minimisation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SolveOptions {
    pub method: Method,
    pub stop: Stop,
    /// Iteration cap per protocol step.
    pub max_iter: usize,
    /// Newton only: start each protocol step from the tangent (first-order continuation)
    /// predictor u + H^-1 (dF/drest) drest of the previous step's minimum
    /// ([`newton::tangent_step`]), when it lowers the new step's energy. On by default for
    /// Newton: on 100 W realizations it stays on the quasi-static branch on all of them (plain
    /// Newton leaves it on 2) at a quarter of the iterations (`results/accuracy/basins.md`).
    pub predictor: bool,
    /// Newton only: protocol step control (`solve/control.rs`): a protocol step whose solve shows
    /// that it was too big for the quasi-static branch to be followed is redone as two half
    /// steps, recursively. On by default for Newton.
    pub step_control: bool,
    /// Newton only: which rule step control follows ([`STEP_RULE`], the current one, or 1, the
    /// rule of folders made before it; `solve/control.rs`). Pinned in sweep folders.
    pub step_rule: u32,
    /// Newton only: in each protocol step, first relax with this minimiser to its (loose) stop
    /// rule, then polish with Newton from there (the CPU form of the hybrid path, where the
    /// loose stage runs on the GPU). `None` by default.
    pub presolve: Option<Presolve>,
    /// Newton only: how the sparse Cholesky factorisation is organised
    /// (`results/accuracy/factorization.md` measures the variants).
    pub factorization: newton::Factorization,
    /// The minimisers' own parameters (FIRE's integrator, the line searches of CG and Newton).
    pub params: MinimizerParams,
}

/// The parameters of every minimiser, handed to its state at construction (`FireState::init`,
/// `CgState::init`, `NewtonState::init`). The GPU kernels are compiled with the defaults and
/// refuse others (`gpu::GpuError::Params`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MinimizerParams {
    pub fire: fire::FireParams,
    pub cg: cg::CgParams,
    pub newton: newton::NewtonParams,
}

/// The loose first stage of a two-stage (presolve, then Newton) minimisation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Presolve {
    /// FIRE or CG.
    pub method: Method,
    pub stop: Stop,
}

impl Presolve {
    /// Parses `fire:force:1e-4` or `cg:energy-rel:1e-7`.
    pub fn parse(s: &str) -> Result<Presolve, String> {
        let (m, stop) = s.split_once(':').ok_or_else(|| {
            format!("invalid presolve {s:?}: expected METHOD:STOP, e.g. fire:force:1e-4")
        })?;
        let method = match m {
            "fire" => Method::Fire,
            "cg" => Method::Cg,
            _ => {
                return Err(format!(
                    "invalid presolve method {m:?}: allowed are fire and cg"
                ))
            }
        };
        Ok(Presolve {
            method,
            stop: Stop::parse(stop)?,
        })
    }

    pub fn describe(&self) -> String {
        format!("{}:{}", self.method.name(), self.stop.describe())
    }
}

impl SolveOptions {
    /// Whether a force residual (relative) meets a force stop rule; an energy rule is never met
    /// by a residual alone.
    pub(crate) fn stop_met(&self, residual: f64) -> bool {
        matches!(self.stop, Stop::Force(t) if residual <= t)
    }

    /// Default force tolerance for precision `T`: f64 reaches 1e-10 of the force scale; f32 is
    /// floored by round-off in the force sums near 1e-6. Newton in f64 stops at 1e-12 (its
    /// round-off floor is about 1e-15 on the workload), the only setting measured to keep the
    /// D_far error below 1e-6 relative on W (docs/accuracy.md); for CG/FIRE the D_far error on W
    /// is about 8e4 times the force tolerance, plus the choice of local minimum.
    pub fn default_for<T: Real>(method: Method) -> SolveOptions {
        let tol = if T::NAME == "f32" {
            2e-5
        } else if method == Method::Newton {
            1e-12
        } else {
            1e-10
        };
        SolveOptions {
            method,
            stop: Stop::Force(tol),
            max_iter: 2_000_000,
            predictor: method == Method::Newton,
            step_control: method == Method::Newton,
            step_rule: STEP_RULE,
            presolve: None,
            factorization: newton::Factorization::default(),
            params: MinimizerParams::default(),
        }
    }
}

/// How a minimisation ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    Converged,
    /// Hit the iteration cap.
    MaxIter,
    /// A non-finite energy or force appeared.
    Diverged,
    /// The line search or integrator could make no further progress above round-off.
    Stalled,
    /// Stalled at the round-off floor within [`FLOOR_ACCEPT`] times the force tolerance: the
    /// network's own floor lies just above the tolerance. Counted as converged
    /// ([`Relaxed::converged`]); whether the record's D_far is accurate enough is the error
    /// estimate's verdict.
    Floor,
}

impl Status {
    /// The worst of `statuses` (converged < floor < stalled < max_iter < diverged); converged
    /// for none.
    pub fn worst(statuses: impl Iterator<Item = Status>) -> Status {
        let rank = |s: Status| match s {
            Status::Converged => 0,
            Status::Floor => 1,
            Status::Stalled => 2,
            Status::MaxIter => 3,
            Status::Diverged => 4,
        };
        statuses
            .max_by_key(|&s| rank(s))
            .unwrap_or(Status::Converged)
    }
}

/// A step that stalls with a residual within this factor of its force tolerance has reached the
/// round-off floor ([`Status::Floor`]): Newton's floor is about 1e-15 of the force scale on W, and
/// on networks with large near-mechanisms it lies at a few 1e-12.
pub const FLOOR_ACCEPT: f64 = 100.0;

/// The objective at one protocol step: forces with fixed nodes zeroed.
pub struct Problem<'a, T> {
    pub terms: &'a Terms<T>,
    pub rest: &'a [T],
    /// Force scale used to make residuals relative.
    pub scale: T,
}

impl<T: Real> Problem<'_, T> {
    /// Energy and masked forces (zero on clamped nodes).
    pub fn eval(&self, u: &[T], f: &mut [T]) -> Energy<T> {
        let e = forces(self.terms, self.rest, u, f);
        for (i, &fr) in self.terms.free.iter().enumerate() {
            if !fr {
                f[2 * i] = T::zero();
                f[2 * i + 1] = T::zero();
            }
        }
        e
    }

    /// Largest nodal force norm, relative to the force scale.
    /// Largest nodal force norm, relative to the force scale; NaN if any force is not finite
    /// (`max` alone would skip a NaN and report a poisoned state as converged).
    pub fn residual(&self, f: &[T]) -> T {
        let mut m = T::zero();
        for c in f.chunks_exact(2) {
            let q = c[0] * c[0] + c[1] * c[1];
            if !q.is_finite() {
                return T::from_f64(f64::NAN);
            }
            m = m.max(q);
        }
        m.sqrt() / self.scale
    }
}

pub fn dot<T: Real>(a: &[T], b: &[T]) -> T {
    let mut s = T::zero();
    for (x, y) in a.iter().zip(b) {
        s += *x * *y;
    }
    s
}

/// The result of one minimisation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct StepStats {
    pub iterations: usize,
    pub force_evals: usize,
    pub residual: f64,
    pub status: Status,
    /// Iterations of the presolve stage before Newton ([`SolveOptions::presolve`]); 0 without.
    pub presolve_iterations: usize,
    /// Sub-steps the protocol step was solved in ([`SolveOptions::step_control`]); 1 when it was
    /// not subdivided.
    pub substeps: usize,
}

impl StepStats {
    /// Nothing done yet.
    pub(crate) const NONE: StepStats = StepStats {
        iterations: 0,
        force_evals: 0,
        residual: 0.0,
        status: Status::Converged,
        presolve_iterations: 0,
        substeps: 1,
    };
}

/// The accessors of [`Minimizer`] for a state whose iterate lives in the fields `u`, `f`,
/// `energy` and `evals` (every minimiser here), written once.
macro_rules! iterate_accessors {
    () => {
        fn into_u(self) -> Vec<T> {
            self.u
        }
        fn forces(&self) -> &[T] {
            &self.f
        }
        fn energy(&self) -> T {
            self.energy
        }
        fn force_evals(&self) -> usize {
            self.evals
        }
    };
}
pub(crate) use iterate_accessors;

/// Common interface of the minimisers.
pub trait Minimizer<T: Real> {
    /// Advances one iteration; returns false when it can make no further progress.
    fn step(&mut self, p: &Problem<T>) -> bool;
    fn into_u(self) -> Vec<T>;
    fn forces(&self) -> &[T];
    fn energy(&self) -> T;
    fn force_evals(&self) -> usize;
    /// `p.residual(self.forces())`, from what the minimiser already knows where it does.
    fn residual(&self, p: &Problem<T>) -> T {
        p.residual(self.forces())
    }
}

/// Runs a minimiser from `u` until the stop rule holds or the cap is reached.
pub(crate) fn minimize<T: Real>(
    p: &Problem<T>,
    u: Vec<T>,
    opts: &SolveOptions,
) -> (Vec<T>, StepStats) {
    match opts.method {
        Method::Fire => drive(p, fire::FireState::init(p, u, opts.params.fire), opts),
        Method::Cg => drive(p, cg::CgState::init(p, u, opts.params.cg), opts),
        Method::Newton => {
            let pat = newton::Pattern::with_factorization(p.terms, opts.factorization);
            newton::minimize_with(p, &pat, u, opts)
        }
    }
}

fn drive<T: Real, M: Minimizer<T>>(
    p: &Problem<T>,
    mut m: M,
    opts: &SolveOptions,
) -> (Vec<T>, StepStats) {
    let mut it = 0;
    let mut status = Status::MaxIter;
    let mut e_prev = m.energy();
    loop {
        let r = m.residual(p);
        if !r.is_finite() || !m.energy().is_finite() {
            status = Status::Diverged;
            break;
        }
        let done = match opts.stop {
            Stop::Force(tol) => r.to_f64() <= tol,
            Stop::EnergyRel(tol) => {
                let e = m.energy().to_f64();
                it > 0 && (e - e_prev.to_f64()).abs() <= tol * e.abs().max(f64::MIN_POSITIVE)
            }
        };
        if done {
            status = Status::Converged;
            break;
        }
        if it >= opts.max_iter {
            break;
        }
        e_prev = m.energy();
        if !m.step(p) {
            // A minimiser that stops on its own has converged if the force rule holds now.
            let r = m.residual(p).to_f64();
            status = match opts.stop {
                Stop::Force(tol) if r <= tol => Status::Converged,
                Stop::Force(tol) if r <= FLOOR_ACCEPT * tol => Status::Floor,
                _ => Status::Stalled,
            };
            it += 1;
            break;
        }
        it += 1;
    }
    let stats = StepStats {
        iterations: it,
        force_evals: m.force_evals(),
        residual: m.residual(p).to_f64(),
        status,
        presolve_iterations: 0,
        substeps: 1,
    };
    (m.into_u(), stats)
}

/// A relaxed realization: final displacements and per-step statistics.
#[derive(Clone, Debug)]
pub struct Relaxed<T> {
    pub u: Vec<T>,
    pub steps: Vec<StepStats>,
}

impl<T> Relaxed<T> {
    /// Converged when every protocol step converged or stopped at the round-off floor just
    /// above its tolerance ([`Status::Floor`]).
    pub fn converged(&self) -> bool {
        self.steps
            .iter()
            .all(|s| matches!(s.status, Status::Converged | Status::Floor))
    }

    /// The worst status over the protocol steps (converged < floor < stalled < max_iter <
    /// diverged).
    pub fn worst_status(&self) -> Status {
        Status::worst(self.steps.iter().map(|s| s.status))
    }
}

/// Runs the contraction protocol on `net` in precision `T`: rest lengths ramped over
/// `net.steps` steps, a minimisation after each. Stops early if a step diverges.
pub fn relax<T: Real>(net: &Network, opts: &SolveOptions) -> Relaxed<T> {
    relax_terms(net, &Terms::<T>::new(net), opts)
}

/// [`relax`] with prepared terms of `net` (e.g. the naive formulation of the precision study).
pub fn relax_terms<T: Real>(net: &Network, terms: &Terms<T>, opts: &SolveOptions) -> Relaxed<T> {
    relax_from(net, terms, opts, Start::Reference, &mut |_, _| {})
}

/// Where a protocol run starts.
#[derive(Clone, Debug, PartialEq)]
pub enum Start<T> {
    /// From the reference positions (u = 0), at protocol step 1.
    Reference,
    /// From displacements `u`, at protocol step `step` (1-based): a state saved after step k
    /// restarts with `step = k`, whose minimisation then costs no iteration if the state was
    /// converged, and the protocol goes on from there. `prev`: the minimum of step k - 1 where
    /// it is known (for step 1 it is the reference state), which step-control rule 4's
    /// quadratic predictor of step k + 1 needs for the run to go on exactly as an uninterrupted
    /// one; without it that step starts from the tangent predictor alone.
    At {
        step: u32,
        u: Vec<T>,
        prev: Option<Vec<T>>,
    },
}

/// What a protocol run prepares once per network: Newton's sparsity pattern and symbolic
/// factorisation (the same for every step), and under rule `sign-error` the exact terms Newton
/// minimises before it drives the authors' force to zero.
pub struct Prepared<T> {
    newton: Option<newton::Pattern>,
    exact: Option<Terms<T>>,
    /// The network's force scale, found at the first solve (every solve of the protocol needs
    /// it, and it is a pass over the bonds with a square root each).
    scale: std::sync::OnceLock<f64>,
}

impl<T: Real> Prepared<T> {
    pub fn new(terms: &Terms<T>, opts: &SolveOptions) -> Prepared<T> {
        let newton = (opts.method == Method::Newton)
            .then(|| newton::Pattern::with_factorization(terms, opts.factorization));
        Prepared::with_pattern(terms, newton)
    }

    /// What the protocol needs besides Newton's pattern `newton` (None: not Newton).
    fn with_pattern(terms: &Terms<T>, newton: Option<newton::Pattern>) -> Prepared<T> {
        // Rule `sign-error` under Newton: minimise the exact energy, then drive the authors'
        // force to zero from there (`newton::polish_nonconservative`). CG and FIRE use the
        // authors' force throughout.
        let exact = (terms.sign_error && newton.is_some()).then(|| Terms {
            sign_error: false,
            ..terms.clone()
        });
        Prepared {
            newton,
            exact,
            scale: std::sync::OnceLock::new(),
        }
    }

    /// `net.force_scale()`, for the network this was prepared for.
    pub(crate) fn force_scale(&self, net: &Network) -> f64 {
        *self.scale.get_or_init(|| net.force_scale())
    }

    /// [`Prepared::new`] with Newton's linear algebra done by `lin` (the device, or its band
    /// twin on the CPU; `opts.method` must be Newton).
    pub fn with_linear(
        terms: &Terms<T>,
        opts: &SolveOptions,
        lin: std::sync::Arc<dyn newton::Linear>,
    ) -> Prepared<T> {
        assert_eq!(
            opts.method,
            Method::Newton,
            "external linear algebra is Newton's"
        );
        Prepared::with_pattern(terms, Some(newton::Pattern::external(terms, lin)))
    }
}

/// The tangent predictor from `u`, the minimum of protocol step s - 1, to step `s`, when it lowers
/// step s's energy; `u` itself otherwise (and without Newton's pattern in `prep`).
pub(crate) fn predicted<T: Real>(
    net: &Network,
    terms: &Terms<T>,
    prep: &Prepared<T>,
    s: u32,
    u: Vec<T>,
) -> Vec<T> {
    let (from, to) = step_fractions(net, s);
    let (rest_from, rest_to) = (terms.rest_at_fraction(from), terms.rest_at_fraction(to));
    let tangent = tangent(terms, prep, &rest_from, &rest_to, &u);
    lowest(terms, &rest_to, &u, [tangent.as_deref()])
}

/// The ramp fractions before and after protocol step `s` (1-based) of `net`.
fn step_fractions(net: &Network, s: u32) -> (f64, f64) {
    let n = net.steps as f64;
    ((s - 1) as f64 / n, s as f64 / n)
}

/// Minimises protocol step `s` (1-based) of `net` from `u`: the tangent predictor first when
/// `opts` asks for it and `u` is the minimum of step s - 1 (`from_minimum`), then the presolve
/// stage if any, then the minimiser of `opts`. No step control (the hybrid's host step).
pub(crate) fn solve_step<T: Real>(
    net: &Network,
    terms: &Terms<T>,
    prep: &Prepared<T>,
    opts: &SolveOptions,
    s: u32,
    mut u: Vec<T>,
    from_minimum: bool,
) -> (Vec<T>, StepStats) {
    let rest = terms.rest_at(s, net.steps);
    if opts.predictor && from_minimum {
        u = predicted(net, terms, prep, s, u);
    }
    solve_at(net, terms, prep, opts, &rest, u)
}

/// Minimises at rest lengths `rest` from `u`: the presolve stage if any, then the minimiser of
/// `opts` (under rule `sign-error` with Newton: the exact energy, then the authors' force).
fn solve_at<T: Real>(
    net: &Network,
    terms: &Terms<T>,
    prep: &Prepared<T>,
    opts: &SolveOptions,
    rest: &[T],
    mut u: Vec<T>,
) -> (Vec<T>, StepStats) {
    let scale = T::from_f64(prep.force_scale(net));
    let p = Problem { terms, rest, scale };
    let mut presolve_iterations = 0;
    if let (Some(pre), Some(_)) = (opts.presolve, &prep.newton) {
        let loose = SolveOptions {
            method: pre.method,
            stop: pre.stop,
            predictor: false,
            presolve: None,
            ..*opts
        };
        let (u0, st0) = minimize(&p, u.clone(), &loose);
        presolve_iterations = st0.iterations;
        // A diverged loose stage leaves Newton its own start.
        if st0.status != Status::Diverged {
            u = u0;
        }
    }
    let (u1, mut st) = match (&prep.newton, &prep.exact) {
        (Some(pat), Some(ex)) => {
            let pe = Problem {
                terms: ex,
                rest,
                scale,
            };
            // A state already at a zero of the authors' force needs no exact minimisation.
            let mut f = vec![T::zero(); u.len()];
            p.eval(&u, &mut f);
            if opts.stop_met(p.residual(&f).to_f64()) {
                newton::polish_nonconservative(&p, pat, u, opts, StepStats::NONE)
            } else {
                let (u0, st0) = newton::minimize_with(&pe, pat, u, opts);
                newton::polish_nonconservative(&p, pat, u0, opts, st0)
            }
        }
        (Some(pat), None) => newton::minimize_with(&p, pat, u, opts),
        (None, _) => minimize(&p, u, opts),
    };
    st.presolve_iterations = presolve_iterations;
    (u1, st)
}

/// [`relax_terms`] from a given start, calling `each(step, u)` after every protocol step.
pub fn relax_from<T: Real>(
    net: &Network,
    terms: &Terms<T>,
    opts: &SolveOptions,
    start: Start<T>,
    each: &mut dyn FnMut(u32, &[T]),
) -> Relaxed<T> {
    relax_prepared(net, terms, &Prepared::new(terms, opts), opts, start, each)
}

/// [`relax_from`] with what the protocol prepares once given (`prep`: Newton's pattern, or its
/// linear algebra elsewhere, [`Prepared::with_linear`]).
pub fn relax_prepared<T: Real>(
    net: &Network,
    terms: &Terms<T>,
    prep: &Prepared<T>,
    opts: &SolveOptions,
    start: Start<T>,
    each: &mut dyn FnMut(u32, &[T]),
) -> Relaxed<T> {
    // The reference state is the minimum of "step 0" (every bond at its rest length).
    let reference = || vec![T::zero(); 2 * net.nodes.len()];
    let (first, mut u, minimum_of_previous, mut resumed_prev) = match start {
        Start::Reference => (1, reference(), true, None),
        Start::At { step, u, prev } if step <= 1 => {
            (1, u, false, prev.or_else(|| Some(reference())))
        }
        Start::At { step, u, prev } => (step, u, false, prev),
    };
    let mut steps = Vec::with_capacity(net.steps as usize);
    // Rule 4: the minimum one protocol step back, for the quadratic predictor.
    let rule4 = opts.step_control && opts.step_rule >= 4;
    let mut prev: Option<Vec<T>> = None;
    for s in first..=net.steps {
        let from_minimum = s > first || minimum_of_previous;
        let (u1, st) = if from_minimum {
            let fr = step_fractions(net, s);
            let start = rule4.then(|| u.clone());
            let r = if rule4 && fr.0 == 0.0 {
                first_step_in_parts(net, terms, prep, opts, fr.1, u)
            } else {
                controlled_step(net, terms, prep, opts, fr, u, 0, prev.as_deref())
            };
            prev = start;
            r
        } else {
            // A restart from a saved state: re-minimise its own step, no predictor or control.
            prev = resumed_prev.take().filter(|_| rule4);
            solve_at(net, terms, prep, opts, &terms.rest_at(s, net.steps), u)
        };
        u = u1;
        steps.push(st);
        each(s, &u);
        if st.status == Status::Diverged {
            break;
        }
    }
    Relaxed { u, steps }
}
