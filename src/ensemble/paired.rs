//! Analyses over records that the rule ablation and the n_c^d map share: D_far by realization
//! (for paired comparisons on identical realizations), paired ratio estimates of an arm's means,
//! and the per-inner-network summaries whose spread is the honest uncertainty of n_c^d.
//!
//! Paired estimates: a sample that relaxed fewer realizations than its reference (the paired
//! design allows it) has a heavy-tailed D_far at N_d = 1, so its own mean mostly measures which
//! subsample it drew; the ratio estimator mean_arm = mean_ref(all) x sum arm / sum ref (paired)
//! removes that, the ratio being measured on identical realizations where the scatter cancels.
//! For an arm that relaxed every realization of its reference it equals the arm's own mean.
//!
//! Inner networks: the inner network (the bonds inside R1, where the dipoles sit) is drawn once
//! per inner index and shared by every placement and annulus of that index, and by every N_d and
//! kappa_tilde; n_c^d fitted on one inner network alone scatters far more between inner networks
//! than a pooled bootstrap says (`results/ablation/REPORT.md`), so both studies fit each inner
//! network on its own and quote the t-interval across them (`analysis::spread`).

use crate::analysis::emt::{p_eff_interval, StiffnessCurve};
use crate::analysis::spread::{nc_line, paired_estimate, NcLine, PEffPoint};
use crate::analysis::stats::{paired_ratio_ci, RatioCi, DEFAULT_LEVEL};
use crate::ensemble::summary::{summarize, PointSummary, Summary, SummaryOptions};
use crate::ensemble::RealizationId;
use crate::run::record::Record;
use std::collections::BTreeMap;

/// Which records [`d_far_at`] takes: the sweep point (kappa_tilde `None`: any) and whether only
/// bending-dominated ones.
#[derive(Clone, Copy, Debug)]
pub struct At {
    pub p: f64,
    pub kappa: Option<f64>,
    pub nd: usize,
    pub bending: bool,
}

/// Converged records at one point, keyed by realization as `inner/placement/annulus` (the key's
/// string order is the order the committed ablation's paired bootstraps drew in). Records whose
/// D_far JSON could not hold (read back as NaN) are left out.
pub fn d_far_at(records: &[Record], at: At) -> BTreeMap<String, f64> {
    records
        .iter()
        .filter(|r| {
            r.scene.as_ref().is_some_and(|s| {
                s.p == at.p && s.nd == at.nd && at.kappa.is_none_or(|k| s.kappa == k)
            })
        })
        .filter(|r| r.converged)
        .filter(|r| !at.bending || r.regime == "bending")
        .filter(|r| r.d_far.is_finite())
        .filter_map(|r| {
            let id = RealizationId::of_record(r)?;
            Some((
                format!("{}/{}/{}", id.inner, id.placement, id.annulus),
                r.d_far,
            ))
        })
        .collect()
}

/// The paired ratio sum D_far(a) / sum D_far(b) over the realizations both have at `at`, with its
/// bootstrap interval (realizations resampled together) and the number of pairs.
pub fn paired_ratio(
    a: &[Record],
    b: &[Record],
    at: At,
    resamples: usize,
    seed: u64,
) -> Option<(RatioCi, usize)> {
    let x = d_far_at(a, at);
    let y = d_far_at(b, at);
    let (num, den): (Vec<f64>, Vec<f64>) = x
        .iter()
        .filter_map(|(k, v)| y.get(k).map(|w| (*v, *w)))
        .unzip();
    let r = paired_ratio_ci(&num, &den, resamples, DEFAULT_LEVEL, seed).ok()?;
    Some((r, num.len()))
}

/// The summary of the point (p, kappa_tilde, N_d); kappa_tilde `None`: the first at any.
pub fn point_of(s: &Summary, p: f64, kappa: Option<f64>, nd: usize) -> Option<&PointSummary> {
    s.points
        .iter()
        .find(|q| q.point.p == p && q.point.nd == nd && kappa.is_none_or(|k| q.point.kappa == k))
}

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

/// An arm's paired estimates at each N_d.
pub struct Paired {
    pub p: f64,
    pub kappa: Option<f64>,
    pub points: Vec<PairedPoint>,
}

impl Paired {
    /// The estimates at `p` (and `kappa`) for every N_d of `nds`: the reference's mean of
    /// bending-dominated D_far over its whole sample (from `reference_summary`) times the paired
    /// ratio of bending-dominated pairs. Bootstrap seed `31 + N_d`.
    pub fn estimate(
        arm: &[Record],
        reference: &[Record],
        reference_summary: &Summary,
        (p, kappa): (f64, Option<f64>),
        nds: &[usize],
        resamples: usize,
    ) -> Paired {
        let mut points = Vec::new();
        for &nd in nds {
            let Some(m) = point_of(reference_summary, p, kappa, nd).and_then(|q| q.bending) else {
                continue;
            };
            let at = At {
                p,
                kappa,
                nd,
                bending: true,
            };
            let Some((r, pairs)) = paired_ratio(arm, reference, at, resamples, 31 + nd as u64)
            else {
                continue;
            };
            let (mean, lo, hi) = paired_estimate((m.d_far.mean, m.d_far.lo, m.d_far.hi), &r);
            points.push(PairedPoint {
                nd,
                mean,
                lo,
                hi,
                pairs,
            });
        }
        Paired { p, kappa, points }
    }

    /// <D_far>_Nd / (N_d <D_far>_1), with the interval of the N_d point alone.
    pub fn master(&self, nd: usize) -> Option<(f64, f64, f64)> {
        let one = self.points.iter().find(|q| q.nd == 1)?;
        let q = self.points.iter().find(|q| q.nd == nd)?;
        let n = nd as f64 * one.mean;
        Some((q.mean / n, q.lo / n, q.hi / n))
    }

    /// n_c^d through `curve`: mu_m/mu = estimate / <D_far(p = 1)> of the arm's own summary `own`
    /// at the same N_d (and kappa), p_eff with its interval, a weighted line, n_c^d = 3 N slope.
    pub fn n_c(&self, own: &Summary, kappa: f64, curve: &dyn StiffnessCurve) -> Option<NcLine> {
        let mut pts = Vec::new();
        let mut n_domain = 0;
        for q in &self.points {
            let Some(p1) = point_of(own, 1.0, self.kappa, q.nd).and_then(|p| p.all) else {
                continue;
            };
            let d1 = p1.d_far.mean;
            let Ok(pe) = p_eff_interval(curve, q.mean / d1, q.lo / d1, q.hi / d1, kappa) else {
                continue;
            };
            if pe.hi > pe.lo {
                n_domain = point_of(own, self.p, self.kappa, q.nd)
                    .map_or(n_domain, |p| p.n_domain.max(n_domain));
            }
            pts.push(PEffPoint {
                nd: q.nd,
                p_eff: pe.p_eff,
                lo: pe.lo,
                hi: pe.hi,
            });
        }
        nc_line(&pts, n_domain, DEFAULT_LEVEL)
    }
}

/// The inner-network index of a record.
pub fn inner_of(r: &Record) -> Option<u64> {
    RealizationId::of_record(r).map(|id| id.inner)
}

/// One inner network's summary: its records below p = 1 with the shared p = 1 normaliser.
#[derive(Clone)]
pub struct InnerSummary {
    pub inner: u64,
    /// Its records below p = 1.
    pub records: usize,
    pub summary: Summary,
}

/// Summarises each inner network of `records` (below p = 1) on its own, each pooled with every
/// record of `normaliser` (p = 1 has no inner network to vary but the placement), in inner
/// order. The n_c^d fits of each summary are that inner network's.
pub fn per_inner(
    records: &[Record],
    normaliser: &[Record],
    o: &SummaryOptions,
) -> Vec<InnerSummary> {
    let mut by: BTreeMap<u64, Vec<Record>> = BTreeMap::new();
    for r in records {
        let below = r.scene.as_ref().is_some_and(|s| s.p < 1.0);
        if let (true, Some(k)) = (below, inner_of(r)) {
            by.entry(k).or_default().push(r.clone());
        }
    }
    by.into_iter()
        .map(|(inner, mut sel)| {
            let n = sel.len();
            sel.extend(normaliser.iter().cloned());
            InnerSummary {
                inner,
                records: n,
                summary: summarize(&sel, o),
            }
        })
        .collect()
}
