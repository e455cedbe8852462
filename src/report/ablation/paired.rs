//! Paired estimates of an arm's means: the paper arm's mean over its whole sample times the
//! arm's paired ratio to the paper arm on the realizations both have.
//!
//! The single-rule arms relax fewer realizations than the paper arm (the paired design allows
//! it), and D_far at N_d = 1 is heavy-tailed: a mean over a subsample can sit far from the
//! mean over 1,000 (the paper arm's first 200 realizations at N_d = 1 average about half of its
//! 1,000), so the master curve and n_c^d of an arm from its own subsample would mostly measure
//! which subsample it drew. The ratio estimator mean_arm = mean_paper(all) x sum arm / sum paper
//! (paired) removes that: the ratio is measured on identical realizations, where the scatter
//! cancels. For an arm that relaxed every realization of the paper arm it equals the arm's own
//! mean. Pairs count when both realizations converged and both are bending-dominated; the
//! interval combines the relative half-widths of the paper mean and of the ratio in
//! quadrature. The variants of the authors-code arm are estimated the same way through their
//! ratio to the authors-code arm, on the realizations both have.

use super::report::d_far_at;
use super::{ArmStats, Plan};
use crate::analysis::emt::{p_eff_interval, StiffnessCurve};
use crate::analysis::stats::{
    normal_quantile, paired_ratio_ci, weighted_linear_fit, DEFAULT_LEVEL,
};

/// One N_d of a paired estimate.
#[derive(Clone, Copy, Debug)]
pub struct PairedPoint {
    pub nd: usize,
    /// Estimated <D_far> of the arm (bending-dominated) and its interval.
    pub mean: f64,
    pub lo: f64,
    pub hi: f64,
    pub pairs: usize,
}

/// An arm's paired estimates at every N_d of the plan.
pub struct Paired {
    pub points: Vec<PairedPoint>,
}

impl Paired {
    pub fn of(plan: &Plan, arm: &ArmStats, paper: &ArmStats) -> Paired {
        let mut points = Vec::new();
        for nd in std::iter::once(1).chain(plan.nd_grid.iter().copied()) {
            let Some(m) = super::report::point_of(&paper.ours, plan.p, nd).and_then(|q| q.bending)
            else {
                continue;
            };
            let a = d_far_at(&arm.data.records, plan.p, nd, true);
            let b = d_far_at(&paper.data.records, plan.p, nd, true);
            let (num, den): (Vec<f64>, Vec<f64>) = a
                .iter()
                .filter_map(|(k, v)| b.get(k).map(|w| (*v, *w)))
                .unzip();
            let Ok(r) = paired_ratio_ci(&num, &den, plan.resamples, DEFAULT_LEVEL, 31 + nd as u64)
            else {
                continue;
            };
            let mp = m.d_far.mean;
            let hp = (m.d_far.hi - m.d_far.lo) / (2.0 * mp);
            let hr = (r.hi - r.lo) / (2.0 * r.ratio);
            let h = (hp * hp + hr * hr).sqrt();
            let mean = mp * r.ratio;
            points.push(PairedPoint {
                nd,
                mean,
                lo: mean * (1.0 - h).max(1e-3),
                hi: mean * (1.0 + h),
                pairs: num.len(),
            });
        }
        Paired { points }
    }

    /// <D_far>_Nd / (N_d <D_far>_1), with the interval of the N_d point alone.
    pub fn master(&self, nd: usize) -> Option<(f64, f64, f64)> {
        let one = self.points.iter().find(|q| q.nd == 1)?;
        let q = self.points.iter().find(|q| q.nd == nd)?;
        let n = nd as f64 * one.mean;
        Some((q.mean / n, q.lo / n, q.hi / n))
    }

    /// n_c^d and its standard error through `curve`: mu_m/mu = estimate / D_far(p = 1) of the
    /// arm at the same N_d, p_eff with its interval, a weighted line, n_c^d = 3 N slope.
    pub fn n_c(
        &self,
        plan: &Plan,
        arm: &ArmStats,
        curve: &crate::ensemble::summary::Curve,
    ) -> Option<(f64, f64)> {
        let c: &dyn StiffnessCurve = curve.for_kappa(plan.kappa)?;
        let z = normal_quantile(0.5 * (1.0 + DEFAULT_LEVEL));
        let (mut x, mut y, mut s) = (Vec::new(), Vec::new(), Vec::new());
        let mut n_domain = 0;
        for q in &self.points {
            let Some(p1) = super::report::point_of(&arm.ours, 1.0, q.nd).and_then(|p| p.all) else {
                continue;
            };
            let d1 = p1.d_far.mean;
            let Ok(pe) = p_eff_interval(c, q.mean / d1, q.lo / d1, q.hi / d1, plan.kappa) else {
                continue;
            };
            let sigma = (pe.hi - pe.lo) / (2.0 * z);
            if sigma > 0.0 && sigma.is_finite() {
                x.push(q.nd as f64);
                y.push(pe.p_eff);
                s.push(sigma);
                n_domain = super::report::point_of(&arm.ours, plan.p, q.nd)
                    .map_or(n_domain, |p| p.n_domain.max(n_domain));
            }
        }
        if x.len() < 3 {
            return None;
        }
        let f = weighted_linear_fit(&x, &y, &s).ok()?;
        Some((
            3.0 * n_domain as f64 * f.slope,
            3.0 * n_domain as f64 * f.slope_se,
        ))
    }
}
