//! FIRE 2.0 (Guénolé et al., Comput. Mater. Sci. 175, 109584, 2020): semi-implicit Euler with
//! velocity mixing, adaptive time step, and half a step back when the power turns negative.
//! Unit masses; clamped nodes carry zero force and so never move.

use super::{dot, Minimizer, Problem};
use crate::real::Real;

/// FIRE 2.0 parameters (the paper's defaults, with time steps sized for unit bond stiffness:
/// the stiffest lattice mode has omega^2 <= 9, so explicit stability needs dt < 2/3).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FireParams {
    pub dt_start: f64,
    pub dt_max: f64,
    pub dt_min: f64,
    pub n_delay: u32,
    pub n_neg_max: u32,
    pub f_inc: f64,
    pub f_dec: f64,
    pub alpha_start: f64,
    pub f_alpha: f64,
}

impl Default for FireParams {
    fn default() -> Self {
        FireParams {
            dt_start: 0.1,
            dt_max: 0.4,
            dt_min: 0.002,
            n_delay: 20,
            n_neg_max: 2000,
            f_inc: 1.1,
            f_dec: 0.5,
            alpha_start: 0.25,
            f_alpha: 0.99,
        }
    }
}

/// The explicit state of a FIRE minimisation.
#[derive(Clone, Debug)]
pub struct FireState<T> {
    pub u: Vec<T>,
    pub v: Vec<T>,
    pub f: Vec<T>,
    pub energy: T,
    pub dt: T,
    pub alpha: T,
    pub n_pos: u32,
    pub n_neg: u32,
    pub iter: usize,
    pub evals: usize,
    pub params: FireParams,
}

impl<T: Real> FireState<T> {
    /// The state at `u`, integrating with `params`.
    pub fn init(p: &Problem<T>, u: Vec<T>, params: FireParams) -> FireState<T> {
        let mut f = vec![T::zero(); u.len()];
        let energy = p.eval(&u, &mut f).total();
        FireState {
            v: vec![T::zero(); u.len()],
            u,
            f,
            energy,
            dt: T::from_f64(params.dt_start),
            alpha: T::from_f64(params.alpha_start),
            n_pos: 0,
            n_neg: 0,
            iter: 0,
            evals: 1,
            params,
        }
    }
}

impl<T: Real> Minimizer<T> for FireState<T> {
    fn step(&mut self, p: &Problem<T>) -> bool {
        let pr = &self.params;
        let power = dot(&self.f, &self.v);
        if power > T::zero() {
            self.n_pos += 1;
            self.n_neg = 0;
            if self.n_pos > pr.n_delay {
                self.dt = (self.dt * T::from_f64(pr.f_inc)).min(T::from_f64(pr.dt_max));
                self.alpha *= T::from_f64(pr.f_alpha);
            }
        } else {
            self.n_pos = 0;
            self.n_neg += 1;
            if self.n_neg > pr.n_neg_max {
                return false;
            }
            if self.iter >= pr.n_delay as usize {
                let dt = self.dt * T::from_f64(pr.f_dec);
                if dt >= T::from_f64(pr.dt_min) {
                    self.dt = dt;
                }
                self.alpha = T::from_f64(pr.alpha_start);
            }
            let h = T::from_f64(0.5) * self.dt;
            for (x, v) in self.u.iter_mut().zip(self.v.iter_mut()) {
                *x -= h * *v;
                *v = T::zero();
            }
        }
        let dt = self.dt;
        for (v, f) in self.v.iter_mut().zip(&self.f) {
            *v += dt * *f;
        }
        let vnorm = dot(&self.v, &self.v).sqrt();
        let fnorm = dot(&self.f, &self.f).sqrt();
        let a = self.alpha;
        let mix = if fnorm > T::zero() {
            a * vnorm / fnorm
        } else {
            T::zero()
        };
        let keep = T::one() - a;
        for ((x, v), f) in self.u.iter_mut().zip(self.v.iter_mut()).zip(&self.f) {
            *v = keep * *v + mix * *f;
            *x += dt * *v;
        }
        self.energy = p.eval(&self.u, &mut self.f).total();
        self.evals += 1;
        self.iter += 1;
        true
    }
    super::iterate_accessors!();
}
