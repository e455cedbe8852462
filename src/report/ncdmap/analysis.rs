//! The numbers of the n_c^d map: per rule set the pooled and per-inner-network summaries, the
//! three inversions of mu_m/mu into p_eff and the line fits through each, the self-calibrated
//! curve with its leave-one-out error (the size and rest-length arms are `arms`, the base point
//! against the ablation is `ablation_check`).
//!
//! Every summary is made once, through fibernet's EMT; the other two inversions map the same
//! mu_m/mu intervals through their own curve ([`RuleStudy::fit`]), so the three differ only in
//! the curve.

use super::{Folder, Plan};
use crate::analysis::emt::{p_eff_interval, Emt, GTable, StiffnessCurve};
use crate::analysis::spread::{group_spread, nc_line, GroupSpread, NcLine, PEffPoint};
use crate::analysis::stats::{normal_quantile, DEFAULT_LEVEL};
use crate::ensemble::paired::{per_inner, InnerSummary};
use crate::ensemble::summary::{authors_table, summarize, Curve, Summary, SummaryOptions};
use crate::model::rules::Rules;
use crate::run::record::Record;
use std::cell::RefCell;
use std::collections::HashMap;

/// How mu_m/mu becomes p_eff.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Inversion {
    /// fibernet's EMT (`analysis::emt`) at the simulated kappa_tilde.
    Emt,
    /// The authors' curve read off their figure (`data/emt/`), where it exists.
    Authors,
    /// fibernet's own <D_far(p, 1)> / <D_far(1, 1)> at the same kappa_tilde, rules and size.
    SelfCalibrated,
}

impl Inversion {
    pub const ALL: [Inversion; 3] = [
        Inversion::Emt,
        Inversion::Authors,
        Inversion::SelfCalibrated,
    ];

    pub fn label(self) -> &'static str {
        match self {
            Inversion::Emt => "fibernet EMT",
            Inversion::Authors => "authors' curve",
            Inversion::SelfCalibrated => "self-calibrated",
        }
    }
}

/// The self-calibrated curve at one kappa_tilde.
#[derive(Clone)]
pub struct SelfCurve {
    pub kappa: f64,
    /// Measured (p, mu_m/mu, lo, hi, bending-dominated realizations) at N_d = 1, p ascending.
    pub rows: Vec<(f64, f64, f64, f64, usize)>,
    /// The monotone interpolant (None with fewer than two usable p).
    pub table: Option<GTable>,
    /// Leave-one-out: (p, p_eff of its own mu_m/mu through the curve made without it).
    pub loo: Vec<(f64, f64)>,
}

/// Weighted isotonic (non-decreasing) regression of `y` by pool-adjacent-violators, each
/// pooled block becoming one point at its weighted mean x: a strictly increasing sequence.
fn isotonic(rows: &[(f64, f64, f64)]) -> Vec<(f64, f64)> {
    // (sum w x, sum w y, sum w)
    let mut blocks: Vec<(f64, f64, f64)> = Vec::new();
    for &(x, y, w) in rows {
        blocks.push((w * x, w * y, w));
        while blocks.len() > 1 {
            let b = blocks[blocks.len() - 1];
            let a = blocks[blocks.len() - 2];
            if a.1 / a.2 >= b.1 / b.2 {
                blocks.pop();
                let last = blocks.len() - 1;
                blocks[last] = (a.0 + b.0, a.1 + b.1, a.2 + b.2);
            } else {
                break;
            }
        }
    }
    blocks.iter().map(|b| (b.0 / b.2, b.1 / b.2)).collect()
}

/// The monotone curve through `rows` (p, mu, lo, hi, n): isotonic in ln mu with weights from the
/// intervals, then the monotone cubic of [`GTable`] in ln mu against p.
fn curve_of(rows: &[(f64, f64, f64, f64, usize)], kappa: f64) -> Option<GTable> {
    let z = normal_quantile(0.5 * (1.0 + DEFAULT_LEVEL));
    let pts: Vec<(f64, f64, f64)> = rows
        .iter()
        .map(|&(p, m, lo, hi, _)| {
            let s = ((hi.ln() - lo.ln()) / (2.0 * z)).max(1e-3);
            (p, m.ln(), 1.0 / (s * s))
        })
        .collect();
    let iso = isotonic(&pts);
    if iso.len() < 2 {
        return None;
    }
    let mut csv = String::from("p,mu_ratio\n");
    for (p, y) in iso {
        csv.push_str(&format!("{p:.17e},{:.17e}\n", y.exp()));
    }
    GTable::from_csv(&csv)
        .ok()
        .map(|g| g.with_kappa_tilde(kappa))
}

impl SelfCurve {
    fn new(s: &Summary, kappa: f64, min_bending: usize) -> SelfCurve {
        let mut rows: Vec<(f64, f64, f64, f64, usize)> = s
            .points
            .iter()
            .filter(|q| q.point.kappa == kappa && q.point.nd == 1 && q.point.p < 1.0)
            .filter(|q| q.n_bending >= min_bending)
            .filter_map(|q| {
                let r = q.mu_ratio_bending?;
                (r.value > 0.0 && r.lo > 0.0).then_some((
                    q.point.p,
                    r.value,
                    r.lo,
                    r.hi,
                    q.n_bending,
                ))
            })
            .collect();
        rows.sort_by(|a, b| a.0.total_cmp(&b.0));
        let table = curve_of(&rows, kappa);
        let mut loo = Vec::new();
        for i in 1..rows.len().saturating_sub(1) {
            let mut rest = rows.clone();
            let (p, m, ..) = rest.remove(i);
            if let Some(pe) = curve_of(&rest, kappa).and_then(|g| g.p_eff(m, kappa).ok()) {
                loo.push((p, pe));
            }
        }
        SelfCurve {
            kappa,
            rows,
            table,
            loo,
        }
    }

    /// RMS and largest |p_eff - p| of the leave-one-out inversions.
    pub fn loo_error(&self) -> Option<(f64, f64)> {
        if self.loo.is_empty() {
            return None;
        }
        let d: Vec<f64> = self.loo.iter().map(|(p, q)| (q - p).abs()).collect();
        let rms = (d.iter().map(|x| x * x).sum::<f64>() / d.len() as f64).sqrt();
        Some((rms, d.iter().cloned().fold(0.0, f64::max)))
    }
}

/// Which realizations' mean D_far makes mu_m/mu.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Sample {
    /// The bending-dominated ones (the paper's Fig. 4, and every table but one).
    Bending,
    /// Every usable one, stretching-dominated included (the paper's SI Fig. S15).
    All,
}

/// One rule set's records, summaries and curves.
pub struct RuleStudy {
    pub rules: Rules,
    /// Which realizations make mu_m/mu in the fits (the self-calibrated curve is always made
    /// of bending-dominated ones).
    pub sample: Sample,
    /// Grid records (below p = 1).
    pub grid: Vec<Record>,
    /// Grid and normaliser records pooled over the inner networks.
    pub pooled: Summary,
    /// Each inner network with the normaliser.
    pub inner: Vec<InnerSummary>,
    pub curves: Vec<SelfCurve>,
    emt: Emt,
    authors: Vec<(f64, GTable)>,
    /// Fits already made on the study's own summaries (the tables and figures ask for the same
    /// fits many times, and each EMT inversion is a nested root solve).
    cache: RefCell<HashMap<FitKey, Option<NcLine>>>,
}

/// (summary: 0 pooled, 1 + i inner network i; inversion; p; kappa_tilde; fit range).
type FitKey = (usize, usize, u64, u64, Option<(usize, usize)>);

/// The summary settings of the study: the scenes' accuracy target 1e-6, our EMT.
pub fn options(plan: &Plan) -> SummaryOptions {
    SummaryOptions {
        resamples: plan.resamples,
        accuracy: 1e-6,
        curve: Curve::Emt(Emt::default()),
        ..SummaryOptions::default()
    }
}

pub(super) fn records_of(folders: &[Folder], name: &str) -> Vec<Record> {
    folders
        .iter()
        .find(|f| f.name == name)
        .map_or_else(Vec::new, |f| f.records.clone())
}

/// Adds the `nd1-*` folder's records to the grid's, but those the grid has already (the same
/// p, kappa_tilde, N_d, inner network, placement and annulus: the same realization).
pub(super) fn pool_nd1(grid: &mut Vec<Record>, extra: Vec<Record>) {
    let key = |r: &Record| {
        r.scene.as_ref().map(|s| {
            (
                s.p.to_bits(),
                s.kappa.to_bits(),
                s.nd,
                s.inner,
                s.placement,
                s.annulus,
            )
        })
    };
    let have: std::collections::HashSet<_> = grid.iter().filter_map(key).collect();
    grid.extend(
        extra
            .into_iter()
            .filter(|r| key(r).is_some_and(|k| !have.contains(&k))),
    );
}

impl RuleStudy {
    pub fn new(plan: &Plan, rules: Rules, folders: &[Folder]) -> RuleStudy {
        let name = super::label(rules);
        let mut grid = records_of(folders, &format!("grid-{name}"));
        pool_nd1(&mut grid, records_of(folders, &format!("nd1-{name}")));
        let mut norm = records_of(folders, &format!("p1-{name}"));
        norm.extend(records_of(folders, &format!("p1-{name}-nd")));
        let mut fine = records_of(folders, &format!("pfine-{name}"));
        fine.extend(records_of(folders, &format!("pfine-hi-{name}")));
        Self::of_records(plan, rules, grid, norm, fine)
    }

    /// The study of the records: `grid` below p = 1, `norm` its p = 1 normaliser, `fine` the
    /// extra N_d = 1 records of the self-calibrated curve.
    pub(super) fn of_records(
        plan: &Plan,
        rules: Rules,
        grid: Vec<Record>,
        norm: Vec<Record>,
        fine: Vec<Record>,
    ) -> RuleStudy {
        let o = options(plan);
        let mut all = grid.clone();
        all.extend(norm.iter().cloned());
        let pooled = summarize(&all, &o);
        let inner = per_inner(&grid, &norm, &o);
        let nd1 = |r: &&Record| r.scene.as_ref().is_some_and(|s| s.nd == 1);
        let mut c: Vec<Record> = grid.iter().filter(nd1).cloned().collect();
        c.extend(fine.iter().filter(nd1).cloned());
        c.extend(norm.iter().filter(nd1).cloned());
        let cs = summarize(&c, &o);
        let curves = plan
            .kappas
            .iter()
            .map(|&k| SelfCurve::new(&cs, k, plan.min_bending))
            .collect();
        let authors = plan
            .kappas
            .iter()
            .filter_map(|&k| authors_table(k).map(|g| (k, g)))
            .collect();
        RuleStudy {
            rules,
            sample: Sample::Bending,
            grid,
            pooled,
            inner,
            curves,
            emt: Emt::default(),
            authors,
            cache: RefCell::new(HashMap::new()),
        }
    }

    /// The same study with mu_m/mu over every usable realization, stretching-dominated ones
    /// included.
    pub fn all_networks(&self) -> RuleStudy {
        RuleStudy {
            rules: self.rules,
            sample: Sample::All,
            grid: self.grid.clone(),
            pooled: self.pooled.clone(),
            inner: self.inner.clone(),
            curves: self.curves.clone(),
            emt: self.emt.clone(),
            authors: self.authors.clone(),
            cache: RefCell::new(HashMap::new()),
        }
    }

    /// The curve of `inv` at `kappa` (None where it does not exist).
    pub fn curve(&self, inv: Inversion, kappa: f64) -> Option<&dyn StiffnessCurve> {
        match inv {
            Inversion::Emt => Some(&self.emt),
            Inversion::Authors => self
                .authors
                .iter()
                .find(|(k, _)| *k == kappa)
                .map(|(_, g)| g as &dyn StiffnessCurve),
            Inversion::SelfCalibrated => self
                .curves
                .iter()
                .find(|c| c.kappa == kappa)
                .and_then(|c| c.table.as_ref())
                .map(|g| g as &dyn StiffnessCurve),
        }
    }

    /// p_eff at each N_d of the series (p, kappa) of `s` through `inv` (mu_m/mu of the study's
    /// [`Sample`] with its interval; points outside the curve are left out), and the node count.
    pub fn p_effs(
        &self,
        s: &Summary,
        inv: Inversion,
        (p, kappa): (f64, f64),
        fit_nd: Option<(usize, usize)>,
    ) -> (Vec<PEffPoint>, usize) {
        let Some(curve) = self.curve(inv, kappa) else {
            return (Vec::new(), 0);
        };
        let mut pts = Vec::new();
        let mut n_domain = 0;
        for q in s.points.iter().filter(|q| {
            q.point.p == p
                && q.point.kappa == kappa
                && fit_nd.is_none_or(|(a, b)| q.point.nd >= a && q.point.nd <= b)
        }) {
            let ratio = match self.sample {
                Sample::Bending => q.mu_ratio_bending,
                Sample::All => q.mu_ratio_all,
            };
            let Some(r) = ratio else {
                continue;
            };
            if let Ok(pe) = p_eff_interval(curve, r.value, r.lo, r.hi, kappa) {
                n_domain = n_domain.max(q.n_domain);
                pts.push(PEffPoint {
                    nd: q.point.nd,
                    p_eff: pe.p_eff,
                    lo: pe.lo,
                    hi: pe.hi,
                });
            }
        }
        (pts, n_domain)
    }

    /// n_c^d of the series (p, kappa) of `s` through `inv`.
    pub fn fit(
        &self,
        s: &Summary,
        inv: Inversion,
        at: (f64, f64),
        fit_nd: Option<(usize, usize)>,
    ) -> Option<NcLine> {
        let own = if std::ptr::eq(s, &self.pooled) {
            Some(0)
        } else {
            self.inner
                .iter()
                .position(|i| std::ptr::eq(s, &i.summary))
                .map(|i| i + 1)
        };
        let key = own.map(|w| {
            let inv = Inversion::ALL.iter().position(|&x| x == inv).unwrap_or(0);
            (w, inv, at.0.to_bits(), at.1.to_bits(), fit_nd)
        });
        if let Some(hit) = key.and_then(|k| self.cache.borrow().get(&k).copied()) {
            return hit;
        }
        let (pts, n) = self.p_effs(s, inv, at, fit_nd);
        let f = nc_line(&pts, n, DEFAULT_LEVEL);
        if let Some(k) = key {
            self.cache.borrow_mut().insert(k, f);
        }
        f
    }

    /// n_c^d of each inner network alone.
    pub fn inner_fits(
        &self,
        inv: Inversion,
        at: (f64, f64),
        fit_nd: Option<(usize, usize)>,
    ) -> Vec<(u64, Option<NcLine>)> {
        self.inner
            .iter()
            .map(|i| (i.inner, self.fit(&i.summary, inv, at, fit_nd)))
            .collect()
    }

    /// The t-interval of n_c^d across inner networks.
    pub fn spread(
        &self,
        inv: Inversion,
        at: (f64, f64),
        fit_nd: Option<(usize, usize)>,
    ) -> Option<GroupSpread> {
        let v: Vec<f64> = self
            .inner_fits(inv, at, fit_nd)
            .iter()
            .filter_map(|(_, f)| f.map(|f| f.n_c))
            .collect();
        group_spread(&v)
    }

    /// n_c^d(p, kappa) - n_c^d(p, reference), paired by inner network (the same realizations at
    /// every kappa_tilde), as a t-interval across inner networks.
    pub fn kappa_difference(
        &self,
        inv: Inversion,
        (p, kappa): (f64, f64),
        reference: f64,
    ) -> Option<GroupSpread> {
        self.paired_difference(inv, (p, kappa), (p, reference))
    }

    /// n_c^d(a) - n_c^d(b) at two grid points, paired by inner network, as a t-interval across
    /// inner networks. Realizations with the same ids are the same draws at every (p,
    /// kappa_tilde): the dilution compares one uniform draw per bond with p, so the networks of
    /// one inner index at two p are nested (before dangling bonds are pruned), and the dipoles
    /// sit at the same places.
    pub fn paired_difference(
        &self,
        inv: Inversion,
        a: (f64, f64),
        b: (f64, f64),
    ) -> Option<GroupSpread> {
        paired_by_inner(
            &self.inner_fits(inv, a, None),
            &self.inner_fits(inv, b, None),
        )
    }

    /// Per N_d of the point (p, kappa): (N_d, records, usable, bending-dominated).
    pub fn counts(&self, nds: &[usize], p: f64, kappa: f64) -> Vec<(usize, usize, usize, usize)> {
        nds.iter()
            .map(|&nd| {
                let q = self
                    .pooled
                    .points
                    .iter()
                    .find(|q| q.point.p == p && q.point.kappa == kappa && q.point.nd == nd);
                q.map_or((nd, 0, 0, 0), |q| (nd, q.n_all, q.n_used, q.n_bending))
            })
            .collect()
    }
}

/// The t-interval of n_c^d(x) - n_c^d(y) over the inner networks that both fitted.
pub(super) fn paired_by_inner(
    x: &[(u64, Option<NcLine>)],
    y: &[(u64, Option<NcLine>)],
) -> Option<GroupSpread> {
    let d: Vec<f64> = x
        .iter()
        .filter_map(|(i, fx)| {
            let fy = y.iter().find(|(j, _)| j == i)?.1?;
            Some(fx.as_ref()?.n_c - fy.n_c)
        })
        .collect();
    group_spread(&d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn isotonic_pools_violators_into_one_point() {
        let v = isotonic(&[
            (0.5, 1.0, 1.0),
            (0.6, 3.0, 1.0),
            (0.7, 2.0, 1.0),
            (0.8, 4.0, 1.0),
        ]);
        assert_eq!(v.len(), 3);
        assert!((v[1].0 - 0.65).abs() < 1e-12 && (v[1].1 - 2.5).abs() < 1e-12);
        assert!(v.windows(2).all(|w| w[1].1 > w[0].1 && w[1].0 > w[0].0));
    }

    #[test]
    fn self_curve_inverts_its_own_points() {
        let rows: Vec<(f64, f64, f64, f64, usize)> = [0.5, 0.55, 0.6, 0.65]
            .iter()
            .map(|&p: &f64| {
                let m = (30.0 * p).exp() * 1e-12;
                (p, m, 0.8 * m, 1.25 * m, 30)
            })
            .collect();
        let g = curve_of(&rows, 1e-6).unwrap();
        assert!((g.p_eff(rows[1].1, 1e-6).unwrap() - 0.55).abs() < 1e-9);
        assert!(g.p_eff(rows[3].1 * 2.0, 1e-6).is_err(), "no extrapolation");
    }
}
