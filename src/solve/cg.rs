//! Nonlinear conjugate gradient, Polak–Ribière+ (beta = max(0, PR)), with a line search that uses
//! only the directional derivative phi'(a) = -F(u + a d).d: near a minimum the energy changes
//! far below its own round-off (stiffness ratio 1e6), while the derivative stays resolvable.
//! The search brackets the first sign change of phi' and refines it by safeguarded secant
//! (Illinois) steps until |phi'(a)| <= sigma |phi'(0)|.

use super::{dot, Minimizer, Problem};
use crate::real::Real;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CgParams {
    /// Curvature condition of the line search: |phi'(a)| <= sigma |phi'(0)|. Conjugacy needs a
    /// nearly exact search here: on R2 = 25, p = 0.55, kappa = 1e-6 (N_d = 1, first protocol step)
    /// sigma = 0.1 leaves the residual at 1e-8 after 220,000 iterations, while sigma = 1e-3
    /// reaches 1e-12 in 30,000 iterations at 2.6 force evaluations per iteration.
    pub sigma: f64,
    /// Derivative evaluations allowed per line search.
    pub max_evals: usize,
    /// First trial step of the first line search.
    pub a_start: f64,
}

impl Default for CgParams {
    fn default() -> Self {
        CgParams {
            sigma: 1e-3,
            max_evals: 30,
            a_start: 0.1,
        }
    }
}

#[derive(Clone, Debug)]
pub struct CgState<T> {
    pub u: Vec<T>,
    pub f: Vec<T>,
    pub d: Vec<T>,
    pub energy: T,
    /// Last accepted step length (seeds the next search).
    pub a_prev: T,
    pub slope_prev: T,
    pub iter: usize,
    pub evals: usize,
    pub params: CgParams,
    trial: Vec<T>,
    f_trial: Vec<T>,
}

impl<T: Real> CgState<T> {
    /// The state at `u`, searching lines with `params`.
    pub fn init(p: &Problem<T>, u: Vec<T>, params: CgParams) -> CgState<T> {
        let mut f = vec![T::zero(); u.len()];
        let energy = p.eval(&u, &mut f).total();
        CgState {
            d: f.clone(),
            trial: u.clone(),
            f_trial: f.clone(),
            u,
            f,
            energy,
            a_prev: T::from_f64(params.a_start),
            slope_prev: T::zero(),
            iter: 0,
            evals: 1,
            params,
        }
    }

    /// phi'(a) = -F(u + a d).d, leaving the trial point and its forces in the scratch buffers.
    fn slope_at(&mut self, p: &Problem<T>, a: T) -> (T, T) {
        for ((t, &x), &d) in self.trial.iter_mut().zip(&self.u).zip(&self.d) {
            *t = x + a * d;
        }
        let e = p.eval(&self.trial, &mut self.f_trial).total();
        self.evals += 1;
        (-dot(&self.f_trial, &self.d), e)
    }
}

impl<T: Real> Minimizer<T> for CgState<T> {
    fn step(&mut self, p: &Problem<T>) -> bool {
        let mut s0 = -dot(&self.f, &self.d);
        if !(s0 < T::zero()) {
            // Not a descent direction: restart along the force.
            self.d.copy_from_slice(&self.f);
            s0 = -dot(&self.f, &self.f);
            if !(s0 < T::zero()) {
                return false;
            }
        }
        // Initial trial step: previous step scaled by the ratio of slopes (Nocedal & Wright 3.60).
        let mut a = if self.iter == 0 || !(self.slope_prev < T::zero()) {
            self.a_prev
        } else {
            (self.a_prev * self.slope_prev / s0).min(self.a_prev * T::from_f64(10.0))
        };
        let sigma = T::from_f64(self.params.sigma);
        let (mut lo, mut s_lo) = (T::zero(), s0);
        let mut hi: Option<(T, T)> = None;
        let mut best: Option<(T, T, T)> = None; // (a, |slope|, energy)
        let mut side = 0i32; // Illinois bookkeeping
        let mut a_last = T::zero();
        for _ in 0..self.params.max_evals {
            let (s, e) = self.slope_at(p, a);
            a_last = a;
            if !s.is_finite() || !e.is_finite() {
                // Too far: shrink towards the last good point.
                hi = Some((a, T::from_f64(f64::INFINITY)));
                a = lo + (a - lo) * T::from_f64(0.1);
                continue;
            }
            if best.is_none_or(|(_, bs, _)| s.abs() < bs) {
                best = Some((a, s.abs(), e));
            }
            if s.abs() <= sigma * s0.abs() {
                break;
            }
            if s > T::zero() {
                if side == 1 {
                    s_lo *= T::from_f64(0.5);
                }
                side = 1;
                hi = Some((a, s));
            } else {
                if side == -1 {
                    if let Some((h, sh)) = hi {
                        hi = Some((h, sh * T::from_f64(0.5)));
                    }
                }
                side = -1;
                lo = a;
                s_lo = s;
            }
            a = match hi {
                Some((h, sh)) if sh.is_finite() => {
                    // Secant between the bracket ends, kept strictly inside.
                    let x = lo - s_lo * (h - lo) / (sh - s_lo);
                    let w = h - lo;
                    x.max(lo + w * T::from_f64(0.01))
                        .min(h - w * T::from_f64(0.01))
                }
                Some((h, _)) => lo + (h - lo) * T::from_f64(0.5),
                None => {
                    // No sign change yet: extrapolate by secant through (0, s0) and (lo, s_lo),
                    // between 2x and 8x the current step.
                    let x = if s_lo > s0 {
                        lo - s_lo * lo / (s_lo - s0)
                    } else {
                        lo * T::from_f64(8.0)
                    };
                    x.max(lo * T::from_f64(2.0)).min(lo * T::from_f64(8.0))
                }
            };
        }
        let Some((a_best, _, e_best)) = best else {
            return false;
        };
        if !(a_best > T::zero()) {
            return false;
        }
        if a_best != a_last {
            self.slope_at(p, a_best);
        }
        // Accept u <- u + a d; the trial buffers hold that point and its forces, and after the
        // swaps `f_trial` holds the old forces for Polak–Ribière+.
        std::mem::swap(&mut self.u, &mut self.trial);
        std::mem::swap(&mut self.f, &mut self.f_trial);
        self.energy = e_best;
        self.a_prev = a_best;
        self.slope_prev = s0;
        let ff_old = dot(&self.f_trial, &self.f_trial);
        let mut num = T::zero();
        for (&f, &g) in self.f.iter().zip(&self.f_trial) {
            num += f * (f - g);
        }
        let beta = if ff_old > T::zero() {
            (num / ff_old).max(T::zero())
        } else {
            T::zero()
        };
        for (d, &f) in self.d.iter_mut().zip(&self.f) {
            *d = f + beta * *d;
        }
        self.iter += 1;
        true
    }
    super::iterate_accessors!();
}
