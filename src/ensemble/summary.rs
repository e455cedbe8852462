//! The statistics of a sweep (`fibernet summarize DIR`): per point (p, kappa, model, N_d, size)
//! counts, bootstrap means, the stretching-dominated fraction, mu_m/mu, p_eff by EMT (or a
//! user-supplied G(p) table), the packing fraction, and per series the constraint count n_c^d
//! from a weighted line through p_eff(N_d). Written as `summary.json`, `summary.csv` and
//! `fits.csv`.
//!
//! Everything is a deterministic function of the set of records: records are sorted by
//! realization before resampling, each bootstrap has its own seed derived from the summary seed
//! and the point, and `wall_s` is never read. A resumed sweep's summary is byte-identical to an
//! uninterrupted one's.
//!
//! Length: the summary's stages (selection, per-point statistics, ratios to the p = 1 point,
//! p_eff, the n_c^d fits) and its command are one pipeline over the same types; each function is
//! short, the file is long because the pipeline is.

use crate::analysis::emt::{p_eff_interval, Emt, GTable, StiffnessCurve};
use crate::analysis::stats::{
    bootstrap_mean_ci, bootstrap_ratio_ci, constraints_per_dipole, packing_fraction,
    weighted_linear_fit, DEFAULT_LEVEL, DEFAULT_RESAMPLES,
};
use crate::ensemble::{Point, RealizationId};
use crate::model::rng::mix64;
use crate::run::record::{d_far_error_test, Record, Unusable, DEFAULT_ACCURACY};
use anyhow::{Context, Result};
use rayon::prelude::*;
use serde::Serialize;
use std::path::Path;

/// Where the G(p) curve that maps mu_m/mu to p_eff comes from.
pub enum Curve {
    /// The effective-medium theory of src/analysis/emt.rs.
    Emt(Emt),
    /// User tables, each for one kappa_tilde (or for all if `None`).
    Tables(Vec<(Option<f64>, GTable)>),
}

impl Curve {
    pub(crate) fn for_kappa(&self, kappa: f64) -> Option<&(dyn StiffnessCurve + Sync)> {
        match self {
            Curve::Emt(e) => Some(e),
            Curve::Tables(t) => t
                .iter()
                .find(|(k, _)| *k == Some(kappa))
                .or_else(|| t.iter().find(|(k, _)| k.is_none()))
                .map(|(_, g)| g as &(dyn StiffnessCurve + Sync)),
        }
    }

    fn describe(&self) -> String {
        match self {
            Curve::Emt(_) => "emt (reconstruction, src/analysis/emt.rs)".into(),
            Curve::Tables(t) => format!("G(p) tables ({})", t.len()),
        }
    }

    /// The authors' EMT curves, read off the paper's supplementary figure (`data/emt/`, whose
    /// headers give the provenance and reading error): one table each for kappa_tilde = 1e-6,
    /// 1e-5 and 1e-4.
    pub fn authors() -> Curve {
        Curve::Tables(
            AUTHORS_KAPPAS
                .iter()
                .filter_map(|&k| authors_table(k).map(|g| (Some(k), g)))
                .collect(),
        )
    }

    /// Parses `--g-table` arguments `FILE` or `KAPPA=FILE`.
    pub(crate) fn from_args(args: &[String]) -> Result<Curve> {
        if args.is_empty() {
            return Ok(Curve::Emt(Emt::default()));
        }
        let mut v = Vec::new();
        for a in args {
            let (kappa, file) = match a.split_once('=') {
                Some((k, f)) => (
                    Some(k.parse::<f64>().map_err(|_| {
                        anyhow::anyhow!("invalid --g-table {a:?}: expected FILE or KAPPA=FILE")
                    })?),
                    f,
                ),
                None => (None, a.as_str()),
            };
            let text = std::fs::read_to_string(file).with_context(|| format!("reading {file}"))?;
            let mut g = GTable::from_csv(&text).map_err(|e| anyhow::anyhow!("{file}: {e}"))?;
            if let Some(k) = kappa {
                g = g.with_kappa_tilde(k);
            }
            v.push((kappa, g));
        }
        Ok(Curve::Tables(v))
    }
}

/// The kappa_tilde values of the authors' EMT curves.
pub(crate) const AUTHORS_KAPPAS: [f64; 3] = [1e-6, 1e-5, 1e-4];

/// The authors' EMT curve at `kappa_tilde` (one of [`AUTHORS_KAPPAS`]), from `data/emt/`.
pub(crate) fn authors_table(kappa_tilde: f64) -> Option<GTable> {
    let text = if kappa_tilde == 1e-6 {
        include_str!("../../data/emt/authors-kappa1e-6.csv")
    } else if kappa_tilde == 1e-5 {
        include_str!("../../data/emt/authors-kappa1e-5.csv")
    } else if kappa_tilde == 1e-4 {
        include_str!("../../data/emt/authors-kappa1e-4.csv")
    } else {
        return None;
    };
    let g = GTable::from_csv(text).expect("the shipped tables parse");
    Some(g.with_kappa_tilde(kappa_tilde))
}

/// Summary settings.
pub struct SummaryOptions {
    pub resamples: usize,
    pub level: f64,
    pub seed: u64,
    /// The accuracy target of the verdict: a realization enters the means only when its
    /// estimated D_far error is at most this fraction of its D_far (`run::record::judge`),
    /// judged here from the records' fields, whatever target they were written with.
    pub accuracy: f64,
    /// Average non-converged realizations too (they are always counted); the D_far error test
    /// still applies.
    pub include_unconverged: bool,
    /// Average every realization whatever its verdict (both tests waived; still counted).
    pub include_unusable: bool,
    /// Also average a realization flagged not converged (an intermediate protocol step stalled)
    /// whose final residual is at most this (relative to the force scale); counted as
    /// `n_accepted_by_residual`.
    pub accept_residual: Option<f64>,
    /// Inclusive N_d range of the p_eff line fit (None: all N_d).
    pub fit_nd: Option<(usize, usize)>,
    pub curve: Curve,
}

impl SummaryOptions {
    /// Whether a realization passes the stop-rule test: converged, or accepted by
    /// `include_unconverged` or `accept_residual`.
    pub(crate) fn residual_ok(&self, converged: bool, residual: f64) -> bool {
        self.include_unconverged || converged || self.accept_residual.is_some_and(|t| residual <= t)
    }

    /// Whether a realization enters the means: it passes the stop-rule test and its estimated
    /// D_far error `err_est` is within [`SummaryOptions::accuracy`] (or `include_unusable`).
    pub(crate) fn usable(
        &self,
        converged: bool,
        residual: f64,
        d_far: f64,
        err_est: Option<f64>,
    ) -> bool {
        self.include_unusable
            || (self.residual_ok(converged, residual)
                && d_far_error_test(d_far, err_est, self.accuracy).is_none())
    }

    /// [`SummaryOptions::usable`] of a record.
    pub(crate) fn usable_record(&self, r: &Record) -> bool {
        self.usable(r.converged, residual_of(r), r.d_far, r.d_far_err_est)
    }
}

impl Default for SummaryOptions {
    fn default() -> SummaryOptions {
        SummaryOptions {
            resamples: DEFAULT_RESAMPLES,
            level: DEFAULT_LEVEL,
            seed: 0,
            accuracy: DEFAULT_ACCURACY,
            include_unconverged: false,
            include_unusable: false,
            accept_residual: None,
            fit_nd: None,
            curve: Curve::Emt(Emt::default()),
        }
    }
}

/// A mean with its confidence interval.
#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
pub struct Mean {
    pub mean: f64,
    pub lo: f64,
    pub hi: f64,
    pub n: usize,
}

/// Means of the four observables over one selection of realizations.
#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
pub struct Means {
    pub d_far: Mean,
    pub d_loc: Mean,
    pub e_stretch: Mean,
    pub e_bend: Mean,
}

/// A ratio or p_eff with its interval.
#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
pub struct Interval {
    pub value: f64,
    pub lo: f64,
    pub hi: f64,
}

/// The statistics of one sweep point.
#[derive(Clone, Debug, Serialize)]
pub struct PointSummary {
    /// The sweep point (its fields are the first keys of the JSON object).
    #[serde(flatten)]
    pub point: Point,
    /// Node count N of the domain (before pruning), used for n_c^d.
    pub n_domain: usize,
    /// Dipole packing fraction (Appendix A).
    pub phi: f64,
    pub n_all: usize,
    /// Realizations that did not meet the stop rule (`converged` false).
    pub n_not_converged: usize,
    /// Converged realizations without a D_far error estimate.
    pub n_no_error_estimate: usize,
    /// Converged realizations whose estimated D_far error exceeds the accuracy target.
    pub n_d_far_error: usize,
    /// Not converged ones that were still averaged because their final residual met
    /// `accept_residual` (and their D_far error the target).
    pub n_accepted_by_residual: usize,
    /// Realizations averaged: the usable ones (converged, D_far error within the target), plus
    /// those the options let in.
    pub n_used: usize,
    pub n_bending: usize,
    pub n_stretching: usize,
    /// Stretching-dominated fraction of the used realizations.
    pub frac_stretching: f64,
    /// Means over bending-dominated realizations (None if there are none).
    pub bending: Option<Means>,
    /// Means over all used realizations.
    pub all: Option<Means>,
    /// <D_far(p)>_bending / <D_far(p = 1)>_all at the same kappa, model, N_d, size.
    pub mu_ratio_bending: Option<Interval>,
    /// <D_far(p)>_all / <D_far(p = 1)>_all.
    pub mu_ratio_all: Option<Interval>,
    pub p_eff_bending: Option<Interval>,
    pub p_eff_all: Option<Interval>,
    /// Why a ratio or p_eff is missing, if one is.
    pub note: Option<String>,
}

impl PointSummary {
    /// The sweep point this summary is of.
    pub fn point(&self) -> Point {
        self.point
    }
}

/// A line p_eff = a + b N_d through one series, and n_c^d = 3 N b.
#[derive(Clone, Debug, Serialize)]
pub struct NcFit {
    pub p: f64,
    pub kappa: f64,
    pub model: u32,
    pub r1: f64,
    pub r2: f64,
    /// "bending" or "all": which p_eff was fitted.
    pub over: String,
    pub nd_min: usize,
    pub nd_max: usize,
    pub n_points: usize,
    pub slope: f64,
    /// Standard error of the slope from the p_eff intervals (sigma = 95% half-width / 1.96).
    pub slope_se: f64,
    pub intercept: f64,
    pub reduced_chi2: Option<f64>,
    pub n_domain: usize,
    pub n_c: f64,
    pub n_c_se: f64,
}

/// The whole summary.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    pub resamples: usize,
    pub level: f64,
    pub seed: u64,
    /// The accuracy target the realizations were judged at.
    pub accuracy: f64,
    pub include_unconverged: bool,
    pub include_unusable: bool,
    pub accept_residual: Option<f64>,
    pub curve: String,
    pub points: Vec<PointSummary>,
    pub fits: Vec<NcFit>,
}

struct Obs {
    id: RealizationId,
    d_far: f64,
    d_loc: f64,
    e_stretch: f64,
    e_bend: f64,
    converged: bool,
    residual: f64,
    err_est: Option<f64>,
    bending: bool,
    n_domain: usize,
}

/// The final residual of a record; one that JSON could not hold (written as null, read back as
/// NaN) counts as infinite, so no residual tolerance accepts it.
fn residual_of(r: &Record) -> f64 {
    if r.residual.is_finite() {
        r.residual
    } else {
        f64::INFINITY
    }
}

/// The point and observables of a record; None for a record without a scene or with an
/// observable that JSON could not hold (written as null, read back as NaN).
fn obs_of(r: &Record) -> Option<(Point, Obs)> {
    let finite = |x: f64| x.is_finite().then_some(x);
    Some((
        Point::of_record(r)?,
        Obs {
            id: RealizationId::of_record(r)?,
            d_far: finite(r.d_far)?,
            d_loc: finite(r.d_loc)?,
            e_stretch: finite(r.e_stretch)?,
            e_bend: finite(r.e_bend)?,
            converged: r.converged,
            residual: residual_of(r),
            err_est: r.d_far_err_est,
            bending: r.regime == "bending",
            n_domain: r.info.n_domain,
        },
    ))
}

impl Obs {
    /// Whether this realization enters the D_far statistics under `o`: usable (converged, or
    /// accepted by the options, with its D_far error within the target) and, with
    /// `bending_only`, bending-dominated. The one selection rule: the summary, the sweep's
    /// adaptive sampling and the figures all go through it ([`selected_d_far`]).
    fn selected(&self, o: &SummaryOptions, bending_only: bool) -> bool {
        o.usable(self.converged, self.residual, self.d_far, self.err_est)
            && (!bending_only || self.bending)
    }

    /// The record's own verdict at the target of `o` (the options' waivers aside).
    fn verdict(&self, o: &SummaryOptions) -> Option<Unusable> {
        crate::run::record::judge(self.converged, self.d_far, self.err_est, o.accuracy)
    }
}

/// D_far of the realizations of `point` that enter its statistics under `o` (bending-dominated
/// only with `bending_only`), by realization id, sorted, duplicates dropped: the records the
/// summary's `n_bending` (or `n_used`) counts.
pub fn selected_d_far(
    records: &[Record],
    point: &Point,
    o: &SummaryOptions,
    bending_only: bool,
) -> Vec<(RealizationId, f64)> {
    let key = point.key();
    let mut v: Vec<Obs> = records
        .iter()
        .filter_map(obs_of)
        .filter(|(p, _)| p.key() == key)
        .map(|(_, x)| x)
        .collect();
    v.sort_by_key(|x| x.id);
    v.dedup_by(|a, b| a.id == b.id);
    v.into_iter()
        .filter(|x| x.selected(o, bending_only))
        .map(|x| (x.id, x.d_far))
        .collect()
}

/// Groups records by point (sorted), realizations sorted by id, duplicates dropped.
fn group(records: &[Record]) -> Vec<(Point, Vec<Obs>)> {
    let mut all: Vec<(Point, Obs)> = records.iter().filter_map(obs_of).collect();
    all.sort_by(|a, b| a.0.cmp_key(&b.0).then(a.1.id.cmp(&b.1.id)));
    all.dedup_by(|a, b| a.0.cmp_key(&b.0).is_eq() && a.1.id == b.1.id);
    let mut out: Vec<(Point, Vec<Obs>)> = Vec::new();
    for (p, o) in all {
        match out.last_mut() {
            Some((q, v)) if q.cmp_key(&p).is_eq() => v.push(o),
            _ => out.push((p, vec![o])),
        }
    }
    out
}

fn seed_for(base: u64, point: &Point, what: u64) -> u64 {
    let mut h = mix64(base ^ 0x5eed);
    for b in point.key().bytes() {
        h = mix64(h ^ b as u64);
    }
    mix64(h ^ what)
}

fn means(sel: &[&Obs], point: &Point, what: u64, o: &SummaryOptions) -> Option<Means> {
    if sel.is_empty() {
        return None;
    }
    let ci = |k: u64, f: fn(&Obs) -> f64| -> Option<Mean> {
        let v: Vec<f64> = sel.iter().map(|x| f(x)).collect();
        let c =
            bootstrap_mean_ci(&v, o.resamples, o.level, seed_for(o.seed, point, what + k)).ok()?;
        Some(Mean {
            mean: c.mean,
            lo: c.lo,
            hi: c.hi,
            n: c.n,
        })
    };
    Some(Means {
        d_far: ci(0, |x| x.d_far)?,
        d_loc: ci(1, |x| x.d_loc)?,
        e_stretch: ci(2, |x| x.e_stretch)?,
        e_bend: ci(3, |x| x.e_bend)?,
    })
}

/// The indices of the realizations of one point that enter its means under `o`.
fn used(v: &[Obs], o: &SummaryOptions) -> Vec<usize> {
    (0..v.len()).filter(|&i| v[i].selected(o, false)).collect()
}

/// The realizations of one point whose verdict at the options' target is `kind`.
fn count_verdict(v: &[Obs], o: &SummaryOptions, kind: Unusable) -> usize {
    v.iter().filter(|x| x.verdict(o) == Some(kind)).count()
}

/// Counts and means of one point; the ratios to p = 1, p_eff and the note are filled in later
/// ([`ratios_to_p1`], [`attach_p_eff`]).
fn point_stats(pt: &Point, v: &[Obs], o: &SummaryOptions) -> PointSummary {
    let u = used(v, o);
    let sel_all: Vec<&Obs> = u.iter().map(|&i| &v[i]).collect();
    let sel_bend: Vec<&Obs> = u
        .iter()
        .map(|&i| &v[i])
        .filter(|x| x.selected(o, true))
        .collect();
    let n_used = sel_all.len();
    PointSummary {
        point: *pt,
        n_domain: v.iter().map(|x| x.n_domain).max().unwrap_or(0),
        phi: packing_fraction(pt.nd, pt.r1),
        n_all: v.len(),
        n_not_converged: v.iter().filter(|x| !x.converged).count(),
        n_no_error_estimate: count_verdict(v, o, Unusable::NoErrorEstimate),
        n_d_far_error: count_verdict(v, o, Unusable::DFarError),
        n_accepted_by_residual: v
            .iter()
            .filter(|x| {
                !x.converged
                    && !o.include_unconverged
                    && !o.include_unusable
                    && x.selected(o, false)
            })
            .count(),
        n_used,
        n_bending: sel_bend.len(),
        n_stretching: n_used - sel_bend.len(),
        frac_stretching: if n_used > 0 {
            (n_used - sel_bend.len()) as f64 / n_used as f64
        } else {
            f64::NAN
        },
        bending: means(&sel_bend, pt, 0, o),
        all: means(&sel_all, pt, 10, o),
        mu_ratio_bending: None,
        mu_ratio_all: None,
        p_eff_bending: None,
        p_eff_all: None,
        note: None,
    }
}

/// mu_m/mu of one point (bending-dominated, all): its D_far over that of the p = 1 point of the
/// same kappa, model, N_d and size, with notes on what is missing.
type Ratios = (Option<Interval>, Option<Interval>, Vec<String>);

fn ratios_to_p1(groups: &[(Point, Vec<Obs>)], pt: &Point, v: &[Obs], o: &SummaryOptions) -> Ratios {
    let mut notes = Vec::new();
    if pt.p == 1.0 {
        return (None, None, notes);
    }
    let den = groups.iter().find(|(q, _)| {
        q.p == 1.0
            && q.kappa == pt.kappa
            && q.model == pt.model
            && q.nd == pt.nd
            && q.r1 == pt.r1
            && q.r2 == pt.r2
    });
    let Some((_, dv)) = den else {
        notes.push("no p = 1 point for mu_m/mu".to_string());
        return (None, None, notes);
    };
    let d: Vec<f64> = used(dv, o).iter().map(|&i| dv[i].d_far).collect();
    let u = used(v, o);
    let all: Vec<f64> = u.iter().map(|&i| v[i].d_far).collect();
    let bend: Vec<f64> = u
        .iter()
        .filter(|&&i| v[i].bending)
        .map(|&i| v[i].d_far)
        .collect();
    let ratio = |num: &[f64], k: u64, notes: &mut Vec<String>| match bootstrap_ratio_ci(
        num,
        &d,
        o.resamples,
        o.level,
        seed_for(o.seed, pt, k),
    ) {
        Ok(r) => Some(Interval {
            value: r.ratio,
            lo: r.lo,
            hi: r.hi,
        }),
        Err(e) => {
            notes.push(format!("mu_m/mu: {e}"));
            None
        }
    };
    let rb = ratio(&bend, 20, &mut notes);
    let ra = ratio(&all, 21, &mut notes);
    (rb, ra, notes)
}

/// Puts a point's ratios in, maps them to p_eff through the curve for its kappa, and writes the
/// notes of both steps.
fn attach_p_eff(ps: &mut PointSummary, ratios: Ratios, o: &SummaryOptions) {
    let (rb, ra, mut notes) = ratios;
    ps.mu_ratio_bending = rb;
    ps.mu_ratio_all = ra;
    let kappa = ps.point.kappa;
    if let Some(curve) = o.curve.for_kappa(kappa) {
        for (r, slot) in [(rb, &mut ps.p_eff_bending), (ra, &mut ps.p_eff_all)] {
            if let Some(r) = r {
                match p_eff_interval(curve, r.value, r.lo, r.hi, kappa) {
                    Ok(pe) => {
                        *slot = Some(Interval {
                            value: pe.p_eff,
                            lo: pe.lo,
                            hi: pe.hi,
                        })
                    }
                    Err(e) => notes.push(format!("p_eff: {e}")),
                }
            }
        }
    } else if ps.point.p != 1.0 {
        notes.push(format!("no G(p) table for kappa = {kappa}"));
    }
    notes.dedup();
    ps.note = (!notes.is_empty()).then(|| notes.join("; "));
}

/// Summarises a set of records: per point its counts and means, its ratio to p = 1 and p_eff;
/// then the n_c^d fits per series.
pub fn summarize(records: &[Record], o: &SummaryOptions) -> Summary {
    let groups = group(records);
    let mut points: Vec<PointSummary> = groups
        .par_iter()
        .map(|(pt, v)| point_stats(pt, v, o))
        .collect();
    let ratios: Vec<Ratios> = groups
        .par_iter()
        .map(|(pt, v)| ratios_to_p1(&groups, pt, v, o))
        .collect();
    for (ps, r) in points.iter_mut().zip(ratios) {
        attach_p_eff(ps, r, o);
    }
    let fits = fit_all(&points, o);
    Summary {
        resamples: o.resamples,
        level: o.level,
        seed: o.seed,
        accuracy: o.accuracy,
        include_unconverged: o.include_unconverged,
        include_unusable: o.include_unusable,
        accept_residual: o.accept_residual,
        curve: o.curve.describe(),
        points,
        fits,
    }
}

fn fit_all(points: &[PointSummary], o: &SummaryOptions) -> Vec<NcFit> {
    let z = crate::analysis::stats::normal_quantile(0.5 * (1.0 + o.level));
    let mut fits = Vec::new();
    let mut series: Vec<&Point> = points
        .iter()
        .map(|p| &p.point)
        .filter(|p| p.p < 1.0)
        .collect();
    series.dedup_by(|a, b| {
        a.p == b.p && a.kappa == b.kappa && a.model == b.model && a.r1 == b.r1 && a.r2 == b.r2
    });
    for head in series {
        for over in ["bending", "all"] {
            let mut x = Vec::new();
            let mut y = Vec::new();
            let mut s = Vec::new();
            let mut n_domain = 0;
            for q in points.iter().filter(|q| {
                let q = &q.point;
                q.p == head.p
                    && q.kappa == head.kappa
                    && q.model == head.model
                    && q.r1 == head.r1
                    && q.r2 == head.r2
                    && o.fit_nd.is_none_or(|(a, b)| q.nd >= a && q.nd <= b)
            }) {
                let pe = if over == "bending" {
                    q.p_eff_bending
                } else {
                    q.p_eff_all
                };
                if let Some(pe) = pe {
                    let sigma = (pe.hi - pe.lo) / (2.0 * z);
                    if sigma > 0.0 && sigma.is_finite() {
                        x.push(q.point.nd as f64);
                        y.push(pe.value);
                        s.push(sigma);
                        n_domain = n_domain.max(q.n_domain);
                    }
                }
            }
            if x.len() < 3 {
                continue;
            }
            if let Ok(f) = weighted_linear_fit(&x, &y, &s) {
                let (n_c, n_c_se) = constraints_per_dipole(f.slope, f.slope_se, n_domain);
                fits.push(NcFit {
                    p: head.p,
                    kappa: head.kappa,
                    model: head.model,
                    r1: head.r1,
                    r2: head.r2,
                    over: over.into(),
                    nd_min: x.iter().cloned().fold(f64::INFINITY, f64::min) as usize,
                    nd_max: x.iter().cloned().fold(0.0, f64::max) as usize,
                    n_points: x.len(),
                    slope: f.slope,
                    slope_se: f.slope_se,
                    intercept: f.intercept,
                    reduced_chi2: f.reduced_chi2(),
                    n_domain,
                    n_c,
                    n_c_se,
                });
            }
        }
    }
    fits
}

fn num(x: f64) -> String {
    if x.is_finite() {
        format!("{x:e}")
    } else {
        String::new()
    }
}

fn opt_mean(m: &Option<Means>, f: fn(&Means) -> Mean) -> [String; 3] {
    match m {
        Some(m) => {
            let v = f(m);
            [num(v.mean), num(v.lo), num(v.hi)]
        }
        None => [String::new(), String::new(), String::new()],
    }
}

fn opt_iv(i: &Option<Interval>) -> [String; 3] {
    match i {
        Some(v) => [num(v.value), num(v.lo), num(v.hi)],
        None => [String::new(), String::new(), String::new()],
    }
}

impl Summary {
    /// One CSV row per point.
    pub fn points_csv(&self) -> String {
        let mut head = vec![
            "p",
            "kappa",
            "model",
            "nd",
            "r1",
            "r2",
            "n_domain",
            "phi",
            "n_all",
            "n_not_converged",
            "n_no_error_estimate",
            "n_d_far_error",
            "n_accepted_by_residual",
            "n_used",
            "n_bending",
            "n_stretching",
            "frac_stretching",
        ]
        .into_iter()
        .map(String::from)
        .collect::<Vec<_>>();
        for sel in ["bending", "all"] {
            for obs in ["d_far", "d_loc", "e_stretch", "e_bend"] {
                for part in ["mean", "lo", "hi"] {
                    head.push(format!("{obs}_{sel}_{part}"));
                }
            }
        }
        for q in [
            "mu_ratio_bending",
            "mu_ratio_all",
            "p_eff_bending",
            "p_eff_all",
        ] {
            for part in ["", "_lo", "_hi"] {
                head.push(format!("{q}{part}"));
            }
        }
        let mut out = head.join(",") + "\n";
        for p in &self.points {
            let pt = &p.point;
            let mut row = vec![
                num(pt.p),
                num(pt.kappa),
                pt.model.to_string(),
                pt.nd.to_string(),
                num(pt.r1),
                num(pt.r2),
                p.n_domain.to_string(),
                num(p.phi),
                p.n_all.to_string(),
                p.n_not_converged.to_string(),
                p.n_no_error_estimate.to_string(),
                p.n_d_far_error.to_string(),
                p.n_accepted_by_residual.to_string(),
                p.n_used.to_string(),
                p.n_bending.to_string(),
                p.n_stretching.to_string(),
                num(p.frac_stretching),
            ];
            for sel in [&p.bending, &p.all] {
                row.extend(opt_mean(sel, |m| m.d_far));
                row.extend(opt_mean(sel, |m| m.d_loc));
                row.extend(opt_mean(sel, |m| m.e_stretch));
                row.extend(opt_mean(sel, |m| m.e_bend));
            }
            for i in [
                &p.mu_ratio_bending,
                &p.mu_ratio_all,
                &p.p_eff_bending,
                &p.p_eff_all,
            ] {
                row.extend(opt_iv(i));
            }
            out += &(row.join(",") + "\n");
        }
        out
    }

    /// One CSV row per n_c^d fit.
    pub fn fits_csv(&self) -> String {
        let mut out = String::from(
            "p,kappa,model,r1,r2,over,nd_min,nd_max,n_points,slope,slope_se,intercept,reduced_chi2,n_domain,n_c,n_c_se\n",
        );
        for f in &self.fits {
            out += &format!(
                "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
                num(f.p),
                num(f.kappa),
                f.model,
                num(f.r1),
                num(f.r2),
                f.over,
                f.nd_min,
                f.nd_max,
                f.n_points,
                num(f.slope),
                num(f.slope_se),
                num(f.intercept),
                f.reduced_chi2.map(num).unwrap_or_default(),
                f.n_domain,
                num(f.n_c),
                num(f.n_c_se)
            );
        }
        out
    }

    /// Writes `summary.json`, `summary.csv` and `fits.csv` into `dir`.
    pub fn write(&self, dir: &Path) -> Result<()> {
        let json = serde_json::to_string_pretty(self)? + "\n";
        crate::io::write(&dir.join("summary.json"), json.as_bytes())?;
        crate::io::write(&dir.join("summary.csv"), self.points_csv().as_bytes())?;
        crate::io::write(&dir.join("fits.csv"), self.fits_csv().as_bytes())
    }

    /// The summary of one point, if present.
    pub fn point(
        &self,
        p: f64,
        kappa: f64,
        model: u32,
        nd: usize,
        r2: f64,
    ) -> Option<&PointSummary> {
        self.points.iter().find(|q| {
            let q = &q.point;
            q.p == p && q.kappa == kappa && q.model == model && q.nd == nd && q.r2 == r2
        })
    }
}

/// Summary flags shared by `summarize`, `sweep` and `merge`.
#[derive(clap::Args, Debug, Clone)]
pub struct SummaryArgs {
    /// Bootstrap resamples.
    #[arg(long, default_value_t = DEFAULT_RESAMPLES)]
    pub resamples: usize,
    /// Seed of the bootstrap streams.
    #[arg(long, default_value_t = 0)]
    pub summary_seed: u64,
    /// Accuracy target of the verdict: a realization is averaged only when its estimated D_far
    /// error is at most this fraction of its D_far, in (0, 1] (default: the folder's scene field
    /// `accuracy`, else 1e-6). On `sweep` it is the scene field.
    #[arg(long)]
    pub accuracy: Option<f64>,
    /// Average non-converged realizations too (they are counted either way); their D_far error
    /// must still meet the accuracy target.
    #[arg(long)]
    pub include_unconverged: bool,
    /// Average every realization whatever its verdict (not converged, D_far error above the
    /// target, no estimate); they are counted either way.
    #[arg(long)]
    pub include_unusable: bool,
    /// Average a realization flagged not converged (an intermediate step stalled) when its final
    /// residual is at most TOL (e.g. the stop tolerance 1e-10); counted as n_accepted_by_residual.
    #[arg(long)]
    pub accept_residual: Option<f64>,
    /// Inclusive N_d range A..B of the p_eff line fit for n_c^d (default: all N_d).
    #[arg(long)]
    pub fit_nd: Option<String>,
    /// G(p) table (CSV p,mu_ratio) instead of the EMT: FILE for every kappa or KAPPA=FILE
    /// (repeatable).
    #[arg(long)]
    pub g_table: Vec<String>,
}

impl SummaryArgs {
    /// The options, judging at `--accuracy` or, without it, at `default_accuracy` (the folder's).
    pub fn options_at(&self, default_accuracy: f64) -> Result<SummaryOptions> {
        let mut o = self.options()?;
        if self.accuracy.is_none() {
            o.accuracy = default_accuracy;
        }
        Ok(o)
    }

    /// The options at `--accuracy` or the default target.
    pub fn options(&self) -> Result<SummaryOptions> {
        if self.resamples == 0 {
            anyhow::bail!("invalid --resamples = 0: must be >= 1");
        }
        let fit_nd = match &self.fit_nd {
            None => None,
            Some(s) => {
                let bad = || anyhow::anyhow!("invalid --fit-nd {s:?}: expected A..B, e.g. 1..20");
                let (a, b) = s.split_once("..").ok_or_else(bad)?;
                let a: usize = a.trim().parse().map_err(|_| bad())?;
                let b: usize = b.trim().parse().map_err(|_| bad())?;
                if a > b {
                    return Err(bad());
                }
                Some((a, b))
            }
        };
        Ok(SummaryOptions {
            resamples: self.resamples,
            level: DEFAULT_LEVEL,
            seed: self.summary_seed,
            accuracy: match self.accuracy {
                Some(a) => crate::run::record::check_accuracy("--accuracy", a)
                    .map_err(anyhow::Error::msg)?,
                None => DEFAULT_ACCURACY,
            },
            include_unconverged: self.include_unconverged,
            include_unusable: self.include_unusable,
            accept_residual: self.accept_residual,
            fit_nd,
            curve: Curve::from_args(&self.g_table)?,
        })
    }
}

/// `fibernet summarize`.
#[derive(clap::Args, Debug, Clone)]
pub struct SummarizeArgs {
    /// Sweep folders (their records are pooled).
    #[arg(required = true)]
    pub dirs: Vec<std::path::PathBuf>,
    /// Where to write summary.json, summary.csv, fits.csv (default: the first folder).
    #[arg(long)]
    pub out: Option<std::path::PathBuf>,
    #[command(flatten)]
    pub summary: SummaryArgs,
}

/// Runs `fibernet summarize`.
pub fn cmd_summarize(a: &SummarizeArgs) -> Result<()> {
    let (records, pinned) = read_folders(&a.dirs)?;
    let o = a.summary.options_at(pinned)?;
    let s = summarize(&records, &o);
    let out = a.out.clone().unwrap_or_else(|| a.dirs[0].clone());
    std::fs::create_dir_all(&out)?;
    s.write(&out)?;
    eprintln!(
        "{} records ({}), {} points, {} fits -> {}/summary.json",
        records.len(),
        verdict_counts(&records, &o),
        s.points.len(),
        s.fits.len(),
        out.display()
    );
    for line in explain_missing(&s) {
        eprintln!("note: {line}");
    }
    Ok(())
}

/// The records of sweep folders `dirs`, pooled, and the accuracy target the first folder's scene
/// pins (else the default).
pub fn read_folders(dirs: &[std::path::PathBuf]) -> Result<(Vec<Record>, f64)> {
    let mut records = Vec::new();
    for d in dirs {
        let path = d.join(crate::ensemble::RECORDS_FILE);
        if !path.exists() {
            anyhow::bail!("{}: no {} here", d.display(), crate::ensemble::RECORDS_FILE);
        }
        // One read up to the last complete line: a snapshot, even while a sweep appends.
        if let Some(holder) = crate::ensemble::sweep::writer_of(d)? {
            eprintln!(
                "note: {} is being written by a sweep ({holder}): reading the records written so far",
                d.display()
            );
        }
        records.extend(crate::ensemble::read_records(&path)?);
    }
    let first = dirs
        .first()
        .ok_or_else(|| anyhow::anyhow!("no folder given"))?;
    let pinned = crate::ensemble::sweep::SweepSpec::from_file(
        &first.join(crate::ensemble::sweep::SCENE_FILE),
    )
    .ok()
    .and_then(|s| s.accuracy)
    .unwrap_or(DEFAULT_ACCURACY);
    Ok((records, pinned))
}

/// What the summary could not compute and what would add it, one line each: mu_m/mu and p_eff
/// need a p = 1 normaliser at the same kappa, model, size and N_d; an n_c^d fit needs p_eff at
/// three or more N_d of a series. Empty when nothing is missing.
pub fn explain_missing(s: &Summary) -> Vec<String> {
    let mut out = Vec::new();
    let diluted: Vec<&PointSummary> = s.points.iter().filter(|q| q.point.p < 1.0).collect();
    let lacking: Vec<&Point> = diluted
        .iter()
        .filter(|q| q.mu_ratio_all.is_none() && q.n_used > 0)
        .map(|q| &q.point)
        .collect();
    if !lacking.is_empty() {
        let mut groups: Vec<(f64, u32, f64, f64, Vec<usize>)> = Vec::new();
        for q in &lacking {
            match groups
                .iter_mut()
                .find(|g| g.0 == q.kappa && g.1 == q.model && g.2 == q.r1 && g.3 == q.r2)
            {
                Some(g) => g.4.push(q.nd),
                None => groups.push((q.kappa, q.model, q.r1, q.r2, vec![q.nd])),
            }
        }
        for (kappa, model, r1, r2, mut nds) in groups {
            nds.sort_unstable();
            nds.dedup();
            let nd: Vec<String> = nds.iter().map(|n| n.to_string()).collect();
            out.push(format!(
                "mu_m/mu and p_eff (and so n_c^d) are empty for kappa {kappa:e}, model {model}, \
                 size {r1}:{r2}, N_d {}: they need the p = 1 network at the same kappa, model, \
                 size and N_d as normaliser. Add it with `fibernet sweep --p 1 --kappa {kappa:e} \
                 --model {model} --size {r1}:{r2} --nd {} --out P1DIR` and summarize both: \
                 `fibernet summarize DIR P1DIR`",
                nd.join(","),
                nd.join(",")
            ));
        }
    }
    let series_without_fit = diluted
        .iter()
        .filter(|q| q.p_eff_all.is_some())
        .map(|q| {
            (
                q.point.p,
                q.point.kappa,
                q.point.model,
                q.point.r1,
                q.point.r2,
            )
        })
        .filter(|k| {
            !s.fits
                .iter()
                .any(|f| (f.p, f.kappa, f.model, f.r1, f.r2) == *k)
        })
        .fold(Vec::new(), |mut v, k| {
            if !v.contains(&k) {
                v.push(k);
            }
            v
        });
    for (p, kappa, model, r1, r2) in series_without_fit {
        out.push(format!(
            "no n_c^d fit for p {p}, kappa {kappa:e}, model {model}, size {r1}:{r2}: the line \
             fit of p_eff against N_d needs p_eff at 3 or more N_d (add N_d values with --nd)"
        ));
    }
    out
}

/// "K not converged, J D_far error above A, I no error estimate; U usable": the verdicts of
/// `records` at the target of `o` (duplicates counted as often as they appear).
pub fn verdict_counts(records: &[Record], o: &SummaryOptions) -> String {
    let mut n = [0usize; 3];
    let mut usable = 0;
    for r in records {
        match r.verdict(o.accuracy) {
            None => usable += 1,
            Some(k) => n[Unusable::ALL.iter().position(|&x| x == k).expect("listed")] += 1,
        }
    }
    format!(
        "{} not converged, {} D_far error above {:e}, {} no error estimate; {usable} usable",
        n[0], n[2], o.accuracy, n[1]
    )
}
