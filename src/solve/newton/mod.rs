//! Newton's method with the exact sparse Hessian: the f64 reference solver.
//!
//! * Hessian: exact second derivatives of the bond and hinge terms of [`crate::model::energy`], assembled
//!   over the free degrees of freedom only (clamped nodes removed) into the upper triangle of a
//!   sparse matrix whose pattern is fixed by the network ([`Pattern`]). The symbolic Cholesky
//!   factorisation (by default AMD on the node graph with each node's x and y adjacent, then a
//!   simplicial factorisation on 2x2 node blocks, `block.rs`; [`Factorization`] lists the
//!   measured alternatives) is computed once per network
//!   and reused by every numeric factorisation, across iterations and protocol steps. One
//!   analysis shared by all realizations of a size (the p = 1 lattice's pattern) was measured
//!   and rejected: its factorisation costs 3.7x a realization's own (`results/accuracy/
//!   factorization.md`).
//! * Safeguard: Levenberg–Marquardt. The step solves (H + mu I) d = F with mu = lambda * h, h the
//!   largest diagonal entry of H. lambda starts at [`LAMBDA_MIN`] (never 0); when the factorisation fails
//!   (H indefinite or singular: compressed bonds, floppy remnants, kappa = 0) lambda grows tenfold
//!   until it succeeds; it shrinks tenfold after every full step that the line search accepts at
//!   once, and grows after a step that had to be cut.
//! * Line search on the directional derivative phi'(a) = -F(u + a d).d, as in `cg.rs`: near the
//!   minimum energy differences are below round-off while phi' is still resolvable. The full step
//!   a = 1 is tried first; it is accepted when phi'(a) <= sigma |phi'(0)| and the energy did not
//!   rise by more than its round-off.
//! * Stretch-restoring correction (curved step). In a network held mostly by bending, the Newton
//!   step moves floppy directions (rotations of bonds and of rigid clusters) along their tangent;
//!   a bond of length L turned by a transverse displacement w is stretched by w^2 / 2L, a second
//!   order error in the stiffest direction, so the full step is rejected although the floppy
//!   motion was right. When the full step fails, the residual force at u + d (mostly that
//!   spurious stretch) is solved with a strongly shifted Hessian, (H + c h I) d2 = F(u + d),
//!   c = [`NewtonParams::correction_shift`]: the shift leaves the stiff stretching directions
//!   almost exact and suppresses the floppy ones, so d2 pulls the bonds back to length without
//!   undoing the floppy motion. The step then follows the curve x(t) = u + t d + t^2 d2 (second
//!   order along the curved valley, like geodesic acceleration in Levenberg–Marquardt); because the
//!   energy along such a valley is much flatter than the Hessian predicts, t is extended beyond 1
//!   while phi'(t) stays steeply negative (secant on phi', at most 4x per trial). On W this cuts
//!   the iterations about 3.5-fold, and it is what lets R2 = 50 converge at all.
//! * Otherwise a is cut on the straight line (secant on phi', kept within [0.1, 0.9]).
//! * Creeping along a near-mechanism. When the residual has not halved for [`CREEP_PATIENCE`]
//!   iterations, Newton also tries the curved step after an accepted full step that still
//!   descends at its end (phi'(1) < 0: the full step undershoots a long, nearly flat valley) and
//!   keeps it when it ends lower, and lambda shrinks by [`CREEP_LAMBDA_DECAY`] instead of
//!   tenfold. Without this, Newton settles into a limit cycle on networks that creep along a
//!   floppy mechanism (`tests/data/networks/hard-dr01-nd10.json`: 3,797 iterations in the first
//!   protocol step, 33 with it; `shared/reviews/newton-profile.md` §5).
//! * Stopping: whatever rule [`super::Stop`] says; the round-off floor is detected as "no best
//!   residual cut by [`FLOOR_PROGRESS`] and no resolvable energy decrease for [`FLOOR_PATIENCE`]
//!   full Newton steps" (status `stalled`), so the safeguard never stops while the energy still
//!   falls or the residual still falls steadily.
//!
//! Precision: the linear algebra is always f64; the forces and the iterate are in `T`. The
//! command line runs Newton in f64 only (it is the reference); `T = f32` works in the library (an
//! f64 Hessian steering f32 forces) and is used by the hard-case suite.
//!
//! Hinge term, with a = x_j - x_i, b = x_k - x_i, A = |a|, B = |b|, a^ = a/A, b^ = b/B,
//! g = a^.b^ and E = c (1 + g):
//!   dg/da = (b^ - g a^)/A,                     dg/db = (a^ - g b^)/B,
//!   d2g/da2 = (3g a^a^T - a^b^T - b^a^T - g I)/A^2,
//!   d2g/db2 = (3g b^b^T - a^b^T - b^a^T - g I)/B^2,
//!   d2g/dadb = (I - a^a^T - b^b^T + g a^b^T)/(AB),
//! and with da/dx_j = I, db/dx_k = I, da/dx_i = db/dx_i = -I the 6x6 block over (j, i, k).
//! Bond term E = k/2 (L - r)^2, n = d/L: d2E/dd2 = k (n n^T + (L - r)/L (I - n n^T)), and the 4x4
//! block [[H, -H], [-H, H]] over (i, j).

use super::{dot, drive, Minimizer, Problem, SolveOptions, StepStats};
use crate::real::Real;

mod hessian;
mod pattern;
mod block;
mod levels;
mod structure;
mod continuation;
mod cpu_linear;

pub use continuation::*;
pub use cpu_linear::CpuLinear;
pub use hessian::*;
pub use pattern::*;

/// Iterations without a new best residual and without a resolvable energy decrease after which
/// Newton reports the round-off floor (status `stalled`).
pub(crate) const FLOOR_PATIENCE: usize = 8;

/// A full Newton step that cuts the best residual by this factor is progress, not the floor.
/// Below the energy's resolution a floppy mode whose force is of higher than linear order in its
/// displacement converges linearly, by about 0.55 per iteration on the branch suite's case 85
/// (κ̃ = 0): a factor of 0.5 called that the floor at a residual of 1e-9.
pub(crate) const FLOOR_PROGRESS: f64 = 0.8;

/// Smallest Levenberg–Marquardt lambda (relative to the largest diagonal entry). Newton never
/// tries lambda = 0: floppy modes (free nodes without bonds, kinks, rigid clusters on one pivot)
/// leave the Hessian singular or slightly indefinite even at converged states, so an unshifted
/// factorisation fails almost always and only costs time (`shared/reviews/newton-profile.md`
/// measured 35 failed attempts per W realization).
pub(crate) const LAMBDA_MIN: f64 = 1e-12;

/// Iterations without halving the residual after which Newton is "creeping" (a near-mechanism
/// that the full step follows only a little at a time) and tries the curved step also after an
/// accepted full step that ended still descending.
pub(crate) const CREEP_PATIENCE: usize = 16;

/// Factor by which lambda shrinks after an accepted full step while creeping (10 otherwise). On
/// `tests/data/networks/hard-dr01-nd10.json` (scratch builds with this constant changed, before
/// step control; not reproduced by a committed command): 1017 iterations with 10, 697 with 3,
/// 641-735 with 2 to 5; 1 (never shrinking) takes 61,649.
pub(crate) const CREEP_LAMBDA_DECAY: f64 = 3.0;
/// Largest lambda: beyond it the step is a vanishing gradient step and Newton gives up.
pub(crate) const LAMBDA_MAX: f64 = 1e6;

/// Relative round-off of the energy (a sum of nonnegative terms; about 5x the typical
/// accumulated round-off of the ~30k terms of an R2 = 50 network).
pub(crate) const ENERGY_NOISE: f64 = 1e-13;

/// Line-search parameters of Newton.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NewtonParams {
    /// Accept when phi'(a) <= sigma |phi'(0)|.
    pub sigma: f64,
    /// Trial steps per line search.
    pub max_evals: usize,
    /// Shift of the stretch-restoring correction, relative to the largest diagonal entry of H
    /// (0 switches the correction off). 3e-4 is the best of 1e-4, 3e-4 and 1e-3 on R2 = 50;
    /// 1e-3 is slightly faster on R2 = 25.
    pub correction_shift: f64,
    /// Extensions of t beyond 1 along the corrected curve.
    pub curve_extensions: usize,
    /// Chord steps: after a full Newton step that cut the residual to at most this fraction,
    /// the next iteration solves with the same factor instead of assembling and factorising
    /// again (0: never, the default). Measured and not adopted, on the CPU
    /// (`shared/reviews/newton-profile.md`) and in the device Newton's rounds
    /// (`results/gpu/README.md`).
    pub chord: f64,
}

impl Default for NewtonParams {
    fn default() -> Self {
        NewtonParams {
            sigma: 0.9,
            max_evals: 40,
            correction_shift: 3e-4,
            curve_extensions: 6,
            chord: 0.0,
        }
    }
}

/// The explicit state of a Newton minimisation.
pub struct NewtonState<'a, T> {
    pat: &'a Pattern,
    pub u: Vec<T>,
    pub f: Vec<T>,
    pub energy: T,
    pub lambda: f64,
    pub iter: usize,
    pub evals: usize,
    pub factorizations: usize,
    /// Iterations that took the stretch-restoring curved step.
    pub curved: usize,
    /// Iterations that reused the last factor ([`NewtonParams::chord`]).
    pub chords: usize,
    /// Whether the factor storage holds the last Newton step's factor, and whether the next
    /// iteration may reuse it.
    fac_newton: bool,
    chord_next: bool,
    pub params: NewtonParams,
    best_res: f64,
    since_best: usize,
    /// Residual when it was last halved, and iterations since.
    creep_ref: f64,
    since_halved: usize,
    /// The residual of `f`.
    res: T,
    vals: Vec<f64>,
    work: Vec<f64>,
    /// The factor storage every iteration refills (None when the pattern has no factorisation).
    fac: Option<Factor>,
    rhs: Vec<f64>,
    d: Vec<T>,
    d2: Vec<T>,
    trial: Vec<T>,
    f_trial: Vec<T>,
    best: Vec<T>,
    f_best: Vec<T>,
}

impl<'a, T: Real> NewtonState<'a, T> {
    /// The state at `u`, with the factorisation pattern `pat` and line-search `params`.
    pub fn init(
        p: &Problem<T>,
        pat: &'a Pattern,
        u: Vec<T>,
        params: NewtonParams,
    ) -> NewtonState<'a, T> {
        let mut f = vec![T::zero(); u.len()];
        let energy = p.eval(&u, &mut f).total();
        let res = p.residual(&f);
        NewtonState {
            pat,
            best_res: res.to_f64(),
            creep_ref: res.to_f64(),
            since_halved: 0,
            res,
            d: vec![T::zero(); u.len()],
            d2: vec![T::zero(); u.len()],
            trial: u.clone(),
            f_trial: f.clone(),
            best: u.clone(),
            f_best: f.clone(),
            u,
            f,
            energy,
            lambda: LAMBDA_MIN,
            iter: 0,
            evals: 1,
            factorizations: 0,
            curved: 0,
            chords: 0,
            fac_newton: false,
            chord_next: false,
            params,
            since_best: 0,
            vals: Vec::new(),
            work: Vec::new(),
            fac: pat.new_factor(),
            rhs: Vec::new(),
        }
    }

    /// The slope phi'(a) = -F(u + a d).d and the energy at u + a d (into `trial`, forces into
    /// `f_trial`), or at a = 1 the linear algebra's evaluation `pre` of u + d where it made one.
    fn eval_at(&mut self, p: &Problem<T>, a: T, pre: Option<Evaluation>) -> (T, T) {
        for ((t, &x), &d) in self.trial.iter_mut().zip(&self.u).zip(&self.d) {
            *t = x + a * d;
        }
        let e = self.evaluate(p, pre);
        (-dot(&self.f_trial, &self.d), e)
    }

    /// The energy at `trial` and its forces into `f_trial`: `pre` where the linear algebra
    /// evaluated it, `p.eval` otherwise.
    fn evaluate(&mut self, p: &Problem<T>, pre: Option<Evaluation>) -> T {
        self.evals += 1;
        match pre {
            Some(ev) => {
                self.pat.scatter(&ev.forces, &mut self.f_trial);
                T::from_f64(ev.energy)
            }
            None => p.eval(&self.trial, &mut self.f_trial).total(),
        }
    }

    /// Energy at x(t) = u + t d + t^2 d2 (into `trial`, forces into `f_trial`; at t = 1 the
    /// linear algebra's evaluation `pre` where it made one) and the slope
    /// phi'(t) = -F(x(t)).(d + 2 t d2).
    fn eval_curve(&mut self, p: &Problem<T>, t: f64, pre: Option<Evaluation>) -> (f64, f64) {
        let (tt, t2) = (T::from_f64(t), T::from_f64(t * t));
        for i in 0..self.trial.len() {
            self.trial[i] = self.u[i] + tt * self.d[i] + t2 * self.d2[i];
        }
        let e = self.evaluate(p, pre).to_f64();
        let two_t = T::from_f64(2.0 * t);
        let mut s = T::zero();
        for i in 0..self.trial.len() {
            s += self.f_trial[i] * (self.d[i] + two_t * self.d2[i]);
        }
        (e, -s.to_f64())
    }

    /// The stretch-restoring curved step (module docs), entered with the rejected full step in
    /// `trial`/`f_trial`. On success the accepted point is in `trial`/`f_trial` and its energy is
    /// returned.
    fn curved_step(&mut self, p: &Problem<T>, s0: f64, e0: f64, noise: f64) -> Option<f64> {
        let h = self.pat.diag_scale(&self.vals);
        // The step's own factor has been used: its storage takes the shifted one.
        let fac = self.fac.as_mut()?;
        self.fac_newton = false;
        let mu = self.params.correction_shift * h;
        self.pat.gather(&self.f_trial, &mut self.rhs);
        // The curve at t = 1 is `trial` (u + d) plus the correction: the linear algebra
        // evaluates it where it can.
        let at = self
            .pat
            .evaluates_at(p.rest)
            .then(|| EvalBase::At(self.trial.iter().map(|x| x.to_f64()).collect()));
        let (ok, pre) =
            self.pat
                .factor_solve_eval_into(&self.vals, mu, &mut self.work, fac, &mut self.rhs, at);
        if !ok {
            return None;
        }
        self.factorizations += 1;
        if self.rhs.iter().any(|x| !x.is_finite()) {
            return None;
        }
        self.pat.scatter(&self.rhs, &mut self.d2);
        let sigma = self.params.sigma;
        let ok = |e: f64, s: f64, t: f64| {
            e.is_finite() && s.is_finite() && e <= e0 - 1e-4 * t * s0 + noise && s <= sigma * s0
        };
        let (e1, s1) = self.eval_curve(p, 1.0, pre);
        if !ok(e1, s1, 1.0) {
            return None;
        }
        // Extend t while the energy keeps falling steeply along the curve.
        let (mut t, mut e, mut s) = (1.0, e1, s1);
        let mut have_best = false;
        for _ in 0..self.params.curve_extensions {
            if !(s < -0.1 * s0) {
                break;
            }
            if !have_best {
                self.best.copy_from_slice(&self.trial);
                self.f_best.copy_from_slice(&self.f_trial);
                have_best = true;
            }
            // Secant root of phi' between 0 (slope -s0) and t (slope s), within [1.5 t, 4 t].
            let tn = (t * s0 / (s0 + s)).clamp(1.5 * t, 4.0 * t);
            let (en, sn) = self.eval_curve(p, tn, None);
            if !(en.is_finite() && sn.is_finite() && en < e) {
                break;
            }
            (t, e, s) = (tn, en, sn);
            self.best.copy_from_slice(&self.trial);
            self.f_best.copy_from_slice(&self.f_trial);
        }
        if have_best {
            std::mem::swap(&mut self.trial, &mut self.best);
            std::mem::swap(&mut self.f_trial, &mut self.f_best);
        }
        self.curved += 1;
        Some(e)
    }
}

impl<T: Real> Minimizer<T> for NewtonState<'_, T> {
    fn step(&mut self, p: &Problem<T>) -> bool {
        if self.pat.n == 0 {
            return false;
        }
        let chord = std::mem::take(&mut self.chord_next) && self.fac_newton;
        let r_before = if self.params.chord > 0.0 {
            self.res.to_f64()
        } else {
            f64::NAN
        };
        let mut pre = None;
        if chord {
            // The last factor again: no assembly, no factorisation.
            let Some(fac) = self.fac.as_mut() else {
                return false;
            };
            self.pat.gather(&self.f, &mut self.rhs);
            solve_in_place(fac, &mut self.rhs);
            self.chords += 1;
        } else {
            self.pat.assemble(p.terms, p.rest, &self.u, &mut self.vals);
            let Some(fac) = self.fac.as_mut() else {
                return false;
            };
            // The right-hand side first: the factorisation and its solve are one request where
            // the linear algebra is a device's.
            self.pat.gather(&self.f, &mut self.rhs);
            // The full step's trial point u + d is evaluated by the linear algebra where it
            // can, in the same request.
            let evaluate = self.pat.evaluates_at(p.rest);
            let Some((lambda, ev)) = self.pat.factor_shifted_solve_eval_into(
                &self.vals,
                self.lambda,
                &mut self.work,
                fac,
                &mut self.rhs,
                evaluate,
            ) else {
                return false;
            };
            pre = ev;
            self.factorizations += 1;
            self.fac_newton = true;
            self.lambda = lambda;
        }
        if self.rhs.iter().any(|x| !x.is_finite()) {
            if chord {
                return true;
            }
            self.lambda = (self.lambda * 100.0).max(LAMBDA_MIN);
            return self.lambda <= LAMBDA_MAX;
        }
        self.pat.scatter(&self.rhs, &mut self.d);
        let s0 = -dot(&self.f, &self.d);
        if !(s0 < T::zero()) {
            // At the round-off floor the Newton direction is no longer a resolvable descent one.
            return false;
        }
        let s0abs = s0.abs().to_f64();
        let e0 = self.energy.to_f64();
        // Energy round-off, floored absolutely.
        let noise = ENERGY_NOISE * e0.abs() + 1e-300;
        let sigma = self.params.sigma;
        let mut a = 1.0f64;
        let mut accepted: Option<(f64, f64)> = None;
        let mut first = true;
        for _ in 0..self.params.max_evals {
            let (s, e) = self.eval_at(p, T::from_f64(a), pre.take());
            let (s, e) = (s.to_f64(), e.to_f64());
            let finite = s.is_finite() && e.is_finite();
            let e_ok = finite && e <= e0 + 1e-4 * a * s0.to_f64() + noise;
            if finite && e_ok && s <= sigma * s0abs {
                accepted = Some((a, e));
                // Creeping along a near-mechanism: a full step that still descends at its end
                // (phi'(1) < 0) undershoots, and the curved step with its extension can go much
                // further along the valley. Kept only when it ends lower.
                let creeping = self.since_halved >= CREEP_PATIENCE;
                if first && creeping && s < 0.0 && self.params.correction_shift > 0.0 {
                    match self.curved_step(p, s0abs, e0, noise) {
                        Some(ec) if ec < e => accepted = Some((1.0, ec)),
                        _ => {
                            // The curve left `trial` elsewhere: back to the full step.
                            let (_, e1) = self.eval_at(p, T::from_f64(1.0), None);
                            accepted = Some((1.0, e1.to_f64()));
                        }
                    }
                }
                break;
            }
            if first && finite && self.params.correction_shift > 0.0 {
                if let Some(e) = self.curved_step(p, s0abs, e0, noise) {
                    // A successful curved step counts as a full step for the shift schedule.
                    accepted = Some((1.0, e));
                    break;
                }
            }
            first = false;
            a = if finite && s > 0.0 {
                // Secant root of phi' between 0 and a.
                let x = a * s0abs / (s + s0abs);
                x.clamp(0.1 * a, 0.9 * a)
            } else if finite {
                0.5 * a
            } else {
                0.25 * a
            };
        }
        let e_prev = e0;
        match accepted {
            Some((a, e)) => {
                // The trial buffers hold the last trial, which is the accepted one.
                std::mem::swap(&mut self.u, &mut self.trial);
                std::mem::swap(&mut self.f, &mut self.f_trial);
                self.energy = T::from_f64(e);
                if chord {
                    // A chord step leaves the shift as it was.
                } else if first {
                    // While creeping, lambda comes down slowly: the Hessian there turns
                    // indefinite every few iterations, and a shift brought down tenfold each
                    // time gives steps that overshoot along the near-mechanism.
                    let decay = if self.since_halved >= CREEP_PATIENCE {
                        CREEP_LAMBDA_DECAY
                    } else {
                        10.0
                    };
                    self.lambda = (self.lambda / decay).max(LAMBDA_MIN);
                } else if a < 0.5 {
                    self.lambda = (self.lambda * 10.0).max(LAMBDA_MIN);
                }
            }
            None if chord => {}
            None => {
                self.lambda = (self.lambda * 100.0).max(LAMBDA_MIN);
                if self.lambda > LAMBDA_MAX {
                    return false;
                }
            }
        }
        self.iter += 1;
        // Round-off floor detection.
        self.res = p.residual(&self.f);
        let r = self.res.to_f64();
        self.chord_next = accepted.is_some() && first && r <= self.params.chord * r_before;
        let de = e_prev - self.energy.to_f64();
        // Only full, unshifted Newton steps that neither cut the best residual by
        // FLOOR_PROGRESS nor lower the energy resolvably count towards the floor: in a nonconvex
        // stretch the shift or the cut steps show that the quadratic model does not hold yet.
        let at_floor_step = first && self.lambda <= LAMBDA_MIN;
        if r < FLOOR_PROGRESS * self.best_res || de > noise || !at_floor_step {
            self.since_best = 0;
        } else {
            self.since_best += 1;
        }
        self.best_res = self.best_res.min(r);
        if r < 0.5 * self.creep_ref {
            self.creep_ref = r;
            self.since_halved = 0;
        } else {
            self.since_halved += 1;
        }
        self.since_best < FLOOR_PATIENCE
    }
    super::iterate_accessors!();
    fn residual(&self, _: &Problem<T>) -> T {
        self.res
    }
}

/// Runs Newton from `u` on `p` with a prepared pattern (reused across protocol steps).
pub(crate) fn minimize_with<T: Real>(
    p: &Problem<T>,
    pat: &Pattern,
    u: Vec<T>,
    opts: &SolveOptions,
) -> (Vec<T>, StepStats) {
    drive(p, NewtonState::init(p, pat, u, opts.params.newton), opts)
}

#[cfg(test)]
mod tests;
