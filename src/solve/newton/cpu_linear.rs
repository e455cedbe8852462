//! The CPU's own linear algebra behind the [`Linear`] seam, evaluating the trial points it
//! solves for as the device Newton's linear algebra does (`gpu::newton_sparse`): the host side
//! of the device path, run and timed without a device (`examples/host_share.rs`), and the check
//! that Newton's use of [`Linear::factor_solve_eval`] changes nothing (the same records, bit for
//! bit, as Newton evaluating itself: the unit test below).

use super::{EvalBase, Evaluation, Factor, Factorization, Linear, Pattern};
use crate::model::energy::Terms;
use crate::solve::Problem;
use std::sync::Mutex;
use std::time::Instant;

/// The CPU's assembly, factorisation, solves and (with `evaluate`) trial-point evaluations for
/// one network, timed.
pub struct CpuLinear {
    pat: Pattern,
    terms: Terms<f64>,
    evaluate: bool,
    st: Mutex<CpuState>,
}

struct CpuState {
    vals: Vec<f64>,
    work: Vec<f64>,
    fac: Factor,
    /// The state of the last assembly.
    u: Vec<f64>,
    frac: f64,
    /// Seconds spent in this linear algebra.
    seconds: f64,
    /// Trial points evaluated.
    evaluations: usize,
}

impl CpuLinear {
    /// The default node-block pattern of `terms`, evaluating trial points where `evaluate`.
    pub fn new(terms: &Terms<f64>, evaluate: bool) -> CpuLinear {
        let pat = Pattern::with_factorization(terms, Factorization::NodeBlockSimplicial);
        let fac = pat.new_factor().expect("the block pattern has a factor");
        CpuLinear {
            pat,
            terms: terms.clone(),
            evaluate,
            st: Mutex::new(CpuState {
                vals: Vec::new(),
                work: Vec::new(),
                fac,
                u: Vec::new(),
                frac: 0.0,
                seconds: 0.0,
                evaluations: 0,
            }),
        }
    }

    /// Seconds spent so far in this linear algebra (its evaluations included).
    pub fn seconds(&self) -> f64 {
        self.st.lock().expect("cpu linear lock").seconds
    }

    /// Trial points evaluated so far ([`Linear::factor_solve_eval`]).
    pub fn evaluations(&self) -> usize {
        self.st.lock().expect("cpu linear lock").evaluations
    }

    fn timed<R>(&self, f: impl FnOnce(&mut CpuState) -> R) -> R {
        let mut st = self.st.lock().expect("cpu linear lock");
        let t0 = Instant::now();
        let r = f(&mut st);
        st.seconds += t0.elapsed().as_secs_f64();
        r
    }
}

impl Linear for CpuLinear {
    fn dofs(&self) -> &[u32] {
        self.pat.dofs()
    }
    fn n(&self) -> usize {
        self.pat.n()
    }
    fn assemble(&self, u: Vec<f64>, frac: f64) -> f64 {
        self.timed(|st| {
            let rest = self.terms.rest_at_fraction(frac);
            self.pat.assemble(&self.terms, &rest, &u, &mut st.vals);
            (st.u, st.frac) = (u, frac);
            self.pat.diag_scale(&st.vals)
        })
    }
    fn factor(&self, mu: f64) -> bool {
        self.timed(|st| {
            self.pat
                .factor_into(&st.vals, mu, &mut st.work, &mut st.fac)
        })
    }
    fn solve(&self, rhs: &mut [f64]) {
        self.timed(|st| super::solve_in_place(&mut st.fac, rhs))
    }
    fn evaluates(&self) -> bool {
        self.evaluate
    }
    fn factor_solve_eval(
        &self,
        mu: f64,
        rhs: &mut [f64],
        at: EvalBase,
    ) -> (bool, Option<Evaluation>) {
        if !self.factor_solve(mu, rhs) {
            return (false, None);
        }
        if !self.evaluate {
            return (true, None);
        }
        let ev = self.timed(|st| {
            let mut x = match at {
                EvalBase::State => st.u.clone(),
                EvalBase::At(x) => x,
            };
            let mut sol = vec![0.0; x.len()];
            self.pat.scatter(rhs, &mut sol);
            x.iter_mut().zip(&sol).for_each(|(x, d)| *x += d);
            let rest = self.terms.rest_at_fraction(st.frac);
            let p = Problem {
                terms: &self.terms,
                rest: &rest,
                scale: 1.0,
            };
            let energy = p.eval(&x, &mut sol).total();
            let mut forces = Vec::new();
            self.pat.gather(&sol, &mut forces);
            st.evaluations += 1;
            Evaluation { energy, forces }
        });
        (true, Some(ev))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::network::Network;
    use crate::model::scene::Scene;
    use crate::solve::{relax_prepared, Method, Prepared, SolveOptions, Start};
    use std::sync::Arc;

    /// Newton taking its full steps' and curves' first evaluations from the linear algebra
    /// gives what Newton evaluating them itself gives, bit for bit: the trial points are formed
    /// alike and evaluated by the same code.
    #[test]
    fn evaluations_by_the_linear_algebra_change_no_bit() {
        let opts = SolveOptions::default_for::<f64>(Method::Newton);
        for (k, kappa) in [(0u64, 1e-6), (1, 1e-8), (2, 1e-3)] {
            let scene = Scene {
                kappa,
                ..Scene::small_test(8.0, k)
            };
            let net = Network::build(&scene).expect("a network");
            let terms = Terms::<f64>::new(&net);
            let run = |evaluate: bool| {
                let lin = Arc::new(CpuLinear::new(&terms, evaluate));
                let prep = Prepared::with_linear(&terms, &opts, lin.clone());
                let r =
                    relax_prepared(&net, &terms, &prep, &opts, Start::Reference, &mut |_, _| {});
                (r, lin.evaluations())
            };
            let ((a, none), (b, some)) = (run(false), run(true));
            assert!(a.converged(), "case {k} converged");
            assert_eq!(none, 0);
            let evals: usize = b.steps.iter().map(|s| s.force_evals).sum();
            assert!(
                2 * some > evals,
                "case {k}: most evaluations by the linear algebra ({some} of {evals})"
            );
            assert_eq!(a.u, b.u, "case {k}: the same minimum, bit for bit");
            let its = |r: &crate::solve::Relaxed<f64>| {
                r.steps
                    .iter()
                    .map(|s| (s.iterations, s.force_evals))
                    .collect::<Vec<_>>()
            };
            assert_eq!(
                its(&a),
                its(&b),
                "case {k}: the same iterations and evaluations"
            );
        }
    }
}
