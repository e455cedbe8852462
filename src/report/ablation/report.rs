//! `DIR/REPORT.md` and the two figures of the ablation study: the master curves of every arm on
//! one plot, and n_c^d per arm with its interval under both EMT curves.
//!
//! Length: one report with its tables and its two figures; every table reads the same per-arm
//! summaries, so they stay in one file.

use super::{ArmStats, Plan, Source, Spread};
use crate::analysis::spread::group_spread;
use crate::analysis::stats::{normal_quantile, DEFAULT_LEVEL};
use crate::ensemble::paired::{At, Paired};
use crate::ensemble::summary::Curve;
use crate::ensemble::summary::Summary;
use crate::report::plot::{Figure, LineStyle, Marker, Panel, Scale, Series, PALETTE};
use crate::run::record::Record;
use anyhow::Result;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

/// The paper's constraint count and its quoted fit error (R2 = 25, kappa_tilde = 1e-6).
pub(crate) const PAPER_NC: (f64, f64) = (17.2, 0.1);

fn sci(x: f64) -> String {
    if x == 0.0 || !x.is_finite() {
        return format!("{x}");
    }
    format!("{x:.3e}")
}

fn ci(v: f64, lo: f64, hi: f64) -> String {
    format!("{} [{}, {}]", sci(v), sci(lo), sci(hi))
}

fn g3(x: f64) -> String {
    format!("{x:.3}")
}

/// Converged records of any kappa_tilde at (p, N_d) (the study has one), keyed by realization.
fn d_far_at(records: &[Record], p: f64, nd: usize, bending: bool) -> BTreeMap<String, f64> {
    crate::ensemble::paired::d_far_at(
        records,
        At {
            p,
            kappa: None,
            nd,
            bending,
        },
    )
}

/// Paired ratio sum D_far(arm) / sum D_far(paper) over the converged realizations both have.
fn paired_ratio(
    plan: &Plan,
    a: &ArmStats,
    paper: &ArmStats,
    p: f64,
    nd: usize,
) -> Option<(f64, f64, f64, usize)> {
    let at = At {
        p,
        kappa: None,
        nd,
        bending: false,
    };
    let (r, n) = crate::ensemble::paired::paired_ratio(
        &a.data.records,
        &paper.data.records,
        at,
        plan.resamples,
        11 + nd as u64,
    )?;
    Some((r.ratio, r.lo, r.hi, n))
}

/// n_c^d of an arm's paired estimates through `curve` at the study's kappa_tilde.
fn paired_nc(plan: &Plan, pe: &Paired, a: &ArmStats, curve: &Curve) -> Option<(f64, f64)> {
    let c = curve.for_kappa(plan.kappa)?;
    pe.n_c(&a.ours, plan.kappa, c).map(|l| (l.n_c, l.n_c_se))
}

fn fit(s: &Summary, kappa: f64) -> Option<&crate::ensemble::summary::NcFit> {
    s.fits
        .iter()
        .find(|f| f.over == "bending" && f.kappa == kappa && f.p < 1.0)
}

fn point_of(s: &Summary, p: f64, nd: usize) -> Option<&crate::ensemble::summary::PointSummary> {
    crate::ensemble::paired::point_of(s, p, None, nd)
}

fn nc_text(f: Option<&crate::ensemble::summary::NcFit>) -> String {
    f.map_or("–".into(), |f| format!("{:.1} ± {:.1}", f.n_c, f.n_c_se))
}

fn nds(plan: &Plan) -> Vec<usize> {
    std::iter::once(1).chain(plan.nd_grid.clone()).collect()
}

fn count(records: &[Record], p: f64) -> usize {
    records
        .iter()
        .filter(|r| r.scene.as_ref().is_some_and(|s| s.p == p))
        .count()
}

fn arms_table(out: &mut String, plan: &Plan, arms: &[ArmStats]) {
    let g = plan.nd_grid.first().copied().unwrap_or(5);
    out.push_str(
        "| # | arm | rules | solver | p = 0.55 realizations (N_d = 1; each N_d >= 5) | not converged at p = 0.55, per N_d | p = 1 | own core-hours | records from |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    for (i, a) in arms.iter().enumerate() {
        let arm = &a.data.arm;
        let recs = &a.data.records;
        let n1 = d_far_at(recs, plan.p, 1, false).len();
        let ng = d_far_at(recs, plan.p, g, false).len();
        let from = match arm.source {
            Source::Own => "its own relaxations",
            Source::PaperBelowP1 => "paper arm below p = 1 (same networks), own p = 1",
            Source::PaperOther => "paper arm's records, `d_far_other` (same relaxations)",
        };
        let failed: Vec<String> = nds(plan)
            .iter()
            .map(|&n| {
                point_of(&a.ours, plan.p, n).map_or("–".into(), |q| q.n_not_converged.to_string())
            })
            .collect();
        let _ = writeln!(
            out,
            "| {} | {} | `{}` | {} {} | {n1}; {ng} | {} | {} | {:.2} | {from} |",
            i + 1,
            arm.name,
            arm.rules,
            arm.method,
            arm.stop,
            failed.join(", "),
            count(recs, 1.0),
            a.data.own_core_s / 3600.0
        );
    }
}

fn main_table(out: &mut String, plan: &Plan, arms: &[ArmStats], paired: &[Option<Paired>]) {
    let nd_last = *plan.nd_grid.last().unwrap_or(&1);
    out.push_str(
        "| # | arm | ⟨D_far⟩ at N_d = 1, own sample | paired estimate |  D_far(p = 1, N_d = 1) |",
    );
    for &n in &plan.nd_grid {
        let _ = write!(out, " master N_d = {n} |");
    }
    let _ = writeln!(
        out,
        " μ_m/μ at N_d = 1 | μ_m/μ at N_d = {nd_last} | n_c^d, our EMT | n_c^d, authors' EMT | n_c^d own sample (ours; authors') | stretching fraction (max over N_d) |"
    );
    out.push_str("|---|---|---|---|---|");
    for _ in &plan.nd_grid {
        out.push_str("---|");
    }
    out.push_str("---|---|---|---|---|---|\n");
    for (i, (a, pe)) in arms.iter().zip(paired).enumerate() {
        let s = &a.ours;
        let d1 = point_of(s, plan.p, 1)
            .and_then(|q| q.bending)
            .map_or("–".into(), |m| ci(m.d_far.mean, m.d_far.lo, m.d_far.hi));
        let d1p = pe
            .as_ref()
            .and_then(|p| p.points.iter().find(|q| q.nd == 1))
            .map_or("–".into(), |q| {
                format!("{} ({} pairs)", ci(q.mean, q.lo, q.hi), q.pairs)
            });
        let p1 = point_of(s, 1.0, 1)
            .and_then(|q| q.all)
            .map_or("–".into(), |m| sci(m.d_far.mean));
        let _ = write!(
            out,
            "| {} | {} | {d1} | {d1p} | {p1} |",
            i + 1,
            a.data.arm.name
        );
        for &n in &plan.nd_grid {
            let m = pe
                .as_ref()
                .and_then(|p| p.master(n))
                .map_or("–".into(), |(v, lo, hi)| {
                    format!("{} [{}, {}]", g3(v), g3(lo), g3(hi))
                });
            let _ = write!(out, " {m} |");
        }
        let mu = |nd: usize| {
            let d = pe
                .as_ref()
                .and_then(|p| p.points.iter().find(|q| q.nd == nd))
                .map(|q| q.mean);
            let p1 = point_of(s, 1.0, nd)
                .and_then(|q| q.all)
                .map(|m| m.d_far.mean);
            match (d, p1) {
                (Some(d), Some(p1)) => sci(d / p1),
                _ => "–".into(),
            }
        };
        let frac = s
            .points
            .iter()
            .filter(|q| q.point.p == plan.p)
            .map(|q| q.frac_stretching)
            .filter(|f| f.is_finite())
            .fold(0.0, f64::max);
        let pnc = |curve: crate::ensemble::summary::Curve| {
            pe.as_ref()
                .and_then(|p| paired_nc(plan, p, a, &curve))
                .map_or("–".into(), |(v, e)| format!("{v:.1} ± {e:.1}"))
        };
        let _ = writeln!(
            out,
            " {} | {} | {} | {} | {}; {} | {:.2} |",
            mu(1),
            mu(nd_last),
            pnc(crate::ensemble::summary::Curve::Emt(Default::default())),
            pnc(crate::ensemble::summary::Curve::authors()),
            nc_text(fit(s, plan.kappa)),
            nc_text(fit(&a.theirs, plan.kappa)),
            frac
        );
    }
}

/// Paired ratios of `rows` (every arm but the reference when empty) against arm `reference`.
fn paired_table(out: &mut String, plan: &Plan, arms: &[ArmStats], reference: &str, rows: &[&str]) {
    let Some(paper) = arms.iter().find(|a| a.data.arm.name == reference) else {
        let _ = writeln!(out, "(no {reference} arm yet)");
        return;
    };
    out.push_str("| arm |");
    for n in nds(plan) {
        let _ = write!(out, " N_d = {n} |");
    }
    out.push_str(" p = 1, N_d = 1 |\n|---|");
    for _ in nds(plan) {
        out.push_str("---|");
    }
    out.push_str("---|\n");
    for a in arms.iter().filter(|a| {
        a.data.arm.name != reference && (rows.is_empty() || rows.contains(&a.data.arm.name))
    }) {
        let _ = write!(out, "| {} |", a.data.arm.name);
        let cells = nds(plan)
            .into_iter()
            .map(|n| (plan.p, n))
            .chain(std::iter::once((1.0, 1)));
        for (p, n) in cells {
            let c = paired_ratio(plan, a, paper, p, n).map_or("–".into(), |(r, lo, hi, k)| {
                format!("{} [{}, {}] ({k})", g3(r), g3(lo), g3(hi))
            });
            let _ = write!(out, " {c} |");
        }
        out.push('\n');
    }
}

fn spread_section(out: &mut String, plan: &Plan, spreads: &[Spread]) -> Vec<(String, f64, f64)> {
    let (ni, np, na) = plan.spread;
    let _ = writeln!(
        out,
        "{ni} inner networks x {np} placements x {na} annuli per N_d = {:?} (p = 0.55, κ̃ = {:e}), with the p = 1 normaliser of the arm of the same rules. n_c^d from the weighted p_eff fit of each inner network alone (bending-dominated means).\n",
        plan.spread_nd, plan.kappa
    );
    out.push_str("| rules | inner | realizations | n_c^d, our EMT | n_c^d, authors' EMT |\n|---|---|---|---|---|\n");
    let mut across = Vec::new();
    for s in spreads {
        for (k, n, a, b) in &s.per_inner {
            let f = |x: &Option<(f64, f64)>| {
                x.map_or("–".into(), |(v, e)| format!("{v:.1} ± {e:.1}"))
            };
            let _ = writeln!(out, "| `{}` | {k} | {n} | {} | {} |", s.rules, f(a), f(b));
        }
        for (which, pick) in [("our EMT", 0usize), ("authors' EMT", 1)] {
            let v: Vec<f64> = s
                .per_inner
                .iter()
                .filter_map(|(_, _, a, b)| if pick == 0 { *a } else { *b })
                .map(|(v, _)| v)
                .collect();
            if let Some(g) = group_spread(&v) {
                let (m, sd, h) = (g.mean, g.sd, g.half_width());
                let _ = writeln!(
                    out,
                    "| `{}` | across {} ({which}) | | mean {m:.1}, sd {sd:.1}, 95% interval [{:.1}, {:.1}] | |",
                    s.rules,
                    v.len(),
                    m - h,
                    m + h
                );
                across.push((format!("{} ({which})", s.rules), m - h, m + h));
            }
        }
    }
    let core: f64 = spreads.iter().map(|s| s.core_s).sum();
    let _ = writeln!(
        out,
        "\nCost of the spread folders: {:.2} core-hours.",
        core / 3600.0
    );
    across
}

fn figures(plan: &Plan, arms: &[ArmStats], paired: &[Option<Paired>], dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir)?;
    let mut m = Panel::new()
        .title("⟨D_far⟩ / (N_d ⟨D_far⟩₁), paired estimates, p = 0.55")
        .x_label("N_d")
        .y_label("⟨D_far⟩ / (N_d ⟨D_far⟩₁)")
        .x_scale(Scale::Log10)
        .legend(crate::report::plot::Legend::TopLeft);
    for (i, (a, pe)) in arms.iter().zip(paired).enumerate() {
        let (mut x, mut y, mut lo, mut hi) = (vec![], vec![], vec![], vec![]);
        for n in nds(plan) {
            if let Some((v, l, h)) = pe.as_ref().and_then(|p| p.master(n)) {
                x.push(n as f64);
                y.push(v);
                lo.push(l);
                hi.push(h);
            }
        }
        m = m.series(
            Series::new(format!("{} {}", i + 1, a.data.arm.name), x, y)
                .error_bars(lo, hi)
                .color(PALETTE[i % PALETTE.len()])
                .marker(Marker::nth(i))
                .line(if i < PALETTE.len() {
                    LineStyle::Solid
                } else {
                    LineStyle::Dashed
                }),
        );
    }
    Figure::new(m)
        .title("Ablation: master curves")
        .save(dir.join("master-curves"))?;
    let z = normal_quantile(0.5 * (1.0 + DEFAULT_LEVEL));
    let mut p = Panel::new()
        .title("n_c^d per arm (paired estimates, 95% fit intervals)")
        .x_label("arm (numbers as in REPORT.md)")
        .y_label("n_c^d")
        .legend(crate::report::plot::Legend::TopLeft);
    for (j, (label, pick)) in [("our EMT", false), ("authors' EMT", true)]
        .into_iter()
        .enumerate()
    {
        let (mut x, mut y, mut lo, mut hi) = (vec![], vec![], vec![], vec![]);
        for (i, (a, pe)) in arms.iter().zip(paired).enumerate() {
            let curve = if pick {
                crate::ensemble::summary::Curve::authors()
            } else {
                crate::ensemble::summary::Curve::Emt(Default::default())
            };
            if let Some((v, e)) = pe.as_ref().and_then(|p| paired_nc(plan, p, a, &curve)) {
                x.push(i as f64 + 1.0 + if pick { 0.15 } else { -0.15 });
                y.push(v);
                lo.push(v - z * e);
                hi.push(v + z * e);
            }
        }
        p = p.series(
            Series::new(label, x, y)
                .error_bars(lo, hi)
                .color(PALETTE[j])
                .marker(Marker::nth(j)),
        );
    }
    let xs = vec![0.5, arms.len() as f64 + 0.5];
    p = p.series(
        Series::new("paper 17.2", xs, vec![PAPER_NC.0; 2])
            .marker(Marker::None)
            .line(LineStyle::Dashed)
            .color(PALETTE[6]),
    );
    Figure::new(p)
        .title("Ablation: constraints per dipole by arm")
        .save(dir.join("nc-per-arm"))?;
    Ok(())
}

/// The authors' code's own output on one realization (their public code, run by us
/// at R2 = 25, kappa_tilde = 1e-6, model 1, one placement, their energy stop): D_far at N_d = 1,
/// 5, 10, 20 and at p = 1, N_d = 1.
pub(crate) const AUTHORS_ONE_REALIZATION: [(usize, f64); 4] =
    [(1, 1.832e-5), (5, 6.665e-5), (10, 1.298e-4), (20, 5.151e-4)];
/// D_far(p = 1, N_d = 1) of the authors' code.
pub(crate) const AUTHORS_P1: f64 = 1.219;

/// n_c^d that the authors' single-realization numbers give through an EMT curve: p_eff of
/// mu = D_far(N_d) / (N_d D_far(p = 1, 1)) (D_far at p = 1 is linear in N_d to 0.2%,
/// `results/full`), an unweighted line over N_d, n_c^d = 3 N slope.
fn authors_single(
    curve: &dyn crate::analysis::emt::StiffnessCurve,
    kappa: f64,
    n: usize,
) -> Option<(Vec<f64>, f64)> {
    let mut x = Vec::new();
    let mut y = Vec::new();
    for &(nd, d) in &AUTHORS_ONE_REALIZATION {
        x.push(nd as f64);
        y.push(curve.p_eff(d / (nd as f64 * AUTHORS_P1), kappa).ok()?);
    }
    let f = crate::analysis::stats::weighted_linear_fit(&x, &y, &vec![1.0; x.len()]).ok()?;
    Some((y, 3.0 * n as f64 * f.slope))
}

fn authors_single_section(out: &mut String, plan: &Plan) {
    let n = 2347;
    out.push_str("For scale, the authors' code's own output on one realization (their public code, run at R2 = 25, κ̃ = 1e-6, model 1, one placement, their energy stop; D_far = ");
    for (nd, d) in AUTHORS_ONE_REALIZATION {
        let _ = write!(out, "{} at N_d = {nd}, ", sci(d));
    }
    let _ = writeln!(
        out,
        "and {AUTHORS_P1} at p = 1, N_d = 1) read through the same analysis (μ_m/μ = D_far / (N_d D_far(p = 1, 1)), an unweighted line through p_eff over N_d = 1..20, N = {n}):
"
    );
    let emt = crate::analysis::emt::Emt::default();
    let theirs = crate::ensemble::summary::authors_table(plan.kappa);
    type Row<'a> = (&'a str, Option<(Vec<f64>, f64)>);
    let rows: Vec<Row> = vec![
        ("our EMT", authors_single(&emt, plan.kappa, n)),
        (
            "authors' EMT",
            theirs
                .as_ref()
                .and_then(|g| authors_single(g, plan.kappa, n)),
        ),
    ];
    out.push_str(
        "| curve | p_eff at N_d = 1, 5, 10, 20 | n_c^d |
|---|---|---|
",
    );
    for (name, r) in rows {
        match r {
            Some((pe, nc)) => {
                let pe: Vec<String> = pe.iter().map(|p| format!("{p:.3}")).collect();
                let _ = writeln!(out, "| {name} | {} | {nc:.1} |", pe.join(", "));
            }
            None => {
                let _ = writeln!(out, "| {name} | outside the curve | – |");
            }
        }
    }
    out.push('\n');
}

/// The authors' curve labelled 10 kappa_tilde used at kappa_tilde (their curves sit where our
/// EMT is at ten times the label); our EMT's curve at 10 kappa_tilde if
/// there is no such table.
fn shifted_curve(kappa: f64) -> crate::ensemble::summary::Curve {
    let k10 = if kappa == 1e-6 { 1e-5 } else { 1e-4 };
    match crate::ensemble::summary::authors_table(k10) {
        Some(g) => {
            crate::ensemble::summary::Curve::Tables(vec![(Some(kappa), g.with_kappa_tilde(kappa))])
        }
        None => crate::ensemble::summary::Curve::Emt(Default::default()),
    }
}

/// n_c^d of the paper and authors-code arms for other N_d ranges of the p_eff fit, under our EMT,
/// the authors' curve, and the authors' curve for ten times the simulated kappa_tilde (the
/// convention factor their curves suggest).
fn fit_range_section(out: &mut String, plan: &Plan, arms: &[ArmStats]) {
    let all = nds(plan);
    let (lo, hi) = (all[0], *all.last().unwrap_or(&1));
    let mid = all.get(all.len() / 2).copied().unwrap_or(hi);
    let second = all.get(1).copied().unwrap_or(hi);
    let ranges = [(lo, hi), (lo, mid), (second, hi), (mid, hi)];
    out.push_str("| arm | curve |");
    for (a, b) in ranges {
        let _ = write!(out, " N_d {a}..{b} |");
    }
    out.push_str(
        "
|---|---|",
    );
    for _ in ranges {
        out.push_str("---|");
    }
    out.push('\n');
    for a in arms
        .iter()
        .filter(|a| matches!(a.data.arm.name, "paper" | "authors-code"))
    {
        for (name, which) in [
            ("our EMT", 0),
            ("authors' EMT", 1),
            ("authors' curve labelled 10 κ̃", 2),
        ] {
            let _ = write!(out, "| {} | {name} |", a.data.arm.name);
            for r in ranges {
                let curve = match which {
                    0 => crate::ensemble::summary::Curve::Emt(Default::default()),
                    1 => crate::ensemble::summary::Curve::authors(),
                    _ => shifted_curve(plan.kappa),
                };
                let mut o = super::options(plan, curve);
                o.fit_nd = Some(r);
                let s = crate::ensemble::summary::summarize(&a.data.records, &o);
                let _ = write!(out, " {} |", nc_text(fit(&s, plan.kappa)));
            }
            out.push('\n');
        }
    }
}

fn arm<'a>(arms: &'a [ArmStats], name: &str) -> Option<&'a ArmStats> {
    arms.iter().find(|a| a.data.arm.name == name)
}

/// A few sentences on what the paper's 17.2 corresponds to and what each rule set gives, with
/// intervals: the head of REPORT.md, and `headline.md` for the project's top-level report.
fn headline(
    plan: &Plan,
    arms: &[ArmStats],
    paired: &[Option<Paired>],
    across: &[(String, f64, f64)],
    dir: &Path,
) -> String {
    let z = normal_quantile(0.975);
    let nc = |a: &ArmStats, theirs: bool| {
        let i = arms.iter().position(|x| std::ptr::eq(x, a))?;
        let curve = if theirs {
            crate::ensemble::summary::Curve::authors()
        } else {
            crate::ensemble::summary::Curve::Emt(Default::default())
        };
        let (v, e) = paired_nc(plan, paired[i].as_ref()?, a, &curve)?;
        Some(format!("{v:.1} [{:.1}, {:.1}]", v - z * e, v + z * e))
    };
    let nc = |a: &ArmStats, theirs: bool| nc(a, theirs).unwrap_or_else(|| "–".into());
    let spread = |label: &str| {
        across
            .iter()
            .find(|(l, _, _)| l == label)
            .map_or("not yet measured".to_string(), |(_, lo, hi)| {
                format!("[{lo:.1}, {hi:.1}]")
            })
    };
    let mut h = String::new();
    let _ = write!(
        h,
        "The paper's n_c^d = {} ± {} (model 1, p = {}, κ̃ = {:e}, R2 = {}) is the fit error of one line through p_eff on one inner network, made by the authors' code and read through their EMT curve. \
         From `fibernet reproduce ablation` (`{}/REPORT.md`; 95% intervals):",
        PAPER_NC.0,
        PAPER_NC.1,
        plan.p,
        plan.kappa,
        plan.size[1],
        dir.display()
    );
    if let Some(a) = arm(arms, "authors-code") {
        let _ = write!(
            h,
            " with the authors' rules (`--rules authors-code`) fibernet gives n_c^d = {} through their curve and {} through ours; across inner networks {} (their curve).",
            nc(a, true),
            nc(a, false),
            spread("authors-code (authors' EMT)")
        );
    }
    if let Some(a) = arm(arms, "paper") {
        let _ = write!(
            h,
            " With the paper's text (`--rules paper`, the default) it gives {} through our curve and {} through theirs; across inner networks {} (our curve).",
            nc(a, false),
            nc(a, true),
            spread("paper (our EMT)")
        );
    }
    if let (Some(p), Some(a)) = (arm(arms, "paper"), arm(arms, "authors-code")) {
        if let Some((r, lo, hi, n)) = paired_ratio(plan, a, p, plan.p, 1) {
            let _ = write!(
                h,
                " On identical realizations the authors' rules raise ⟨D_far⟩ at N_d = 1 by {r:.2}x [{lo:.2}, {hi:.2}] ({n} pairs)."
            );
        }
    }
    h.push('\n');
    h
}

/// Writes `DIR/REPORT.md` and `DIR/figures/`.
pub fn write(plan: &Plan, arms: &[ArmStats], spreads: &[Spread], dir: &Path) -> Result<()> {
    // Variants of the authors-code arm (fewer realizations) are estimated through their paired
    // ratio to it, every other arm through its ratio to the paper arm.
    let paired: Vec<Option<Paired>> = arms
        .iter()
        .map(|a| {
            let reference = if a.data.arm.name.starts_with("authors-code-") {
                "authors-code"
            } else {
                "paper"
            };
            arm(arms, reference).map(|r| {
                Paired::estimate(
                    &a.data.records,
                    &r.data.records,
                    &r.ours,
                    (plan.p, None),
                    &nds(plan),
                    plan.resamples,
                )
            })
        })
        .collect();
    figures(plan, arms, &paired, &dir.join("figures"))?;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "# Ablation: the rules of the authors' code, one at a time, on identical realizations\n\n\
         Made by `fibernet reproduce ablation --out {}` (rerun with `--plot-only` to redraw from the records; it resumes an unfinished run). \
         Model 1, p = {}, κ̃ = {:e}, R1 = {}, R2 = {}; Newton, f64, force:1e-10 unless the arm says otherwise. \
         Every arm relaxes the same realizations (master seed 0; the same inner network, dipole placements and annuli), so a rule changes only what it changes. \
         Means are over converged, bending-dominated realizations (as the paper's main text); intervals are 95% percentile bootstraps ({} resamples). \
         μ_m/μ = ⟨D_far(p)⟩ / ⟨D_far(p = 1)⟩ at the same N_d; p_eff from our EMT (src/analysis/emt.rs) or the authors' curve (data/emt/, read off the paper's SI figure); n_c^d = 3 N dp_eff/dN_d from a weighted line through p_eff over every N_d (± its standard error).\n",
        dir.display(),
        plan.p,
        plan.kappa,
        plan.size[0],
        plan.size[1],
        plan.resamples
    );
    // The spread first: the headline quotes it.
    let mut spread_text = String::new();
    let across = spread_section(&mut spread_text, plan, spreads);
    let head = headline(plan, arms, &paired, &across, dir);
    crate::io::write(&dir.join("headline.md"), head.as_bytes())?;
    out.push_str(&head);
    out.push_str("\n## Arms\n\n");
    arms_table(&mut out, plan, arms);
    let total: f64 = arms.iter().map(|a| a.data.own_core_s).sum::<f64>()
        + spreads.iter().map(|s| s.core_s).sum::<f64>();
    let _ = writeln!(
        out,
        "\nTotal: {:.2} core-hours (sum of the records' `wall_s`, one thread each). \
         Realizations that did not converge are counted and left out of every mean; under the \
         authors' gradient (`sign-error`, part of `authors-code`) the solve drives the authors' \
         force to zero from the exact minimum, and on part of the N_d >= 30 networks that force \
         has no zero within reach (the iteration stalls at residuals of 1e-6 to 1e-1): those \
         are the `authors-code` failures, which is why `authors-code-exact` (every rule but the \
         sign error) is an arm too.\n",
        total / 3600.0
    );
    out.push_str("## ⟨D_far⟩, master curve, μ_m/μ and n_c^d per arm\n\n");
    out.push_str("The master curve, μ_m/μ and n_c^d come from **paired estimates** (`src/ensemble/paired.rs`): an arm's mean at each N_d is the paper arm's mean over its whole sample times the arm's paired ratio to it on the realizations both have (the two variants of `authors-code` through their ratio to `authors-code`). An arm with fewer realizations would otherwise mostly measure which subsample it drew: D_far at N_d = 1 is heavy-tailed. For an arm with every realization of its reference the estimate is its own mean. The own-sample n_c^d is in the last column but one.\n\n");
    main_table(&mut out, plan, arms, &paired);
    out.push_str("\n![master curves](figures/master-curves.svg)\n\n![n_c^d per arm](figures/nc-per-arm.svg)\n\n");
    out.push_str("## Paired ratios against the paper arm\n\nsum D_far(arm) / sum D_far(paper) over the converged realizations both arms have (all regimes), with a paired bootstrap interval (realizations resampled together) and the number of pairs.\n\n");
    paired_table(&mut out, plan, arms, "paper", &[]);
    out.push_str("\nThe same against the authors-code arm, for its two variants: the sign error's effect (`authors-code-exact` has every rule but it) and the energy stop's (`authors-code-energy`: CG stopped on a relative energy change of 1e-7), on their own realizations. Ratios on different subsets of realizations differ beyond their intervals at N_d = 1, where D_far is heavy-tailed (the percentile bootstrap undercovers there): compare rows on the same pairs, as here.\n\n");
    paired_table(
        &mut out,
        plan,
        arms,
        "authors-code",
        &["authors-code-exact", "authors-code-energy"],
    );
    out.push_str("\n## Inner-network spread\n\n");
    out.push_str(&spread_text);
    out.push_str("\n## n_c^d by the N_d range of the fit\n\n");
    fit_range_section(&mut out, plan, arms);
    out.push_str("\n## The authors' own numbers through the same analysis\n\n");
    authors_single_section(&mut out, plan);
    out.push_str("## Against the paper's n_c^d = 17.2\n\n");
    for (a, pe) in arms.iter().zip(&paired) {
        for (which, curve) in [
            (
                "our EMT",
                crate::ensemble::summary::Curve::Emt(Default::default()),
            ),
            ("authors' EMT", crate::ensemble::summary::Curve::authors()),
        ] {
            if let Some((v, e)) = pe.as_ref().and_then(|p| paired_nc(plan, p, a, &curve)) {
                let z = normal_quantile(0.975);
                let (lo, hi) = (v - z * e, v + z * e);
                let _ = writeln!(
                    out,
                    "- {} ({which}): n_c^d = {v:.1}, fit interval [{lo:.1}, {hi:.1}]: {} 17.2.",
                    a.data.arm.name,
                    if (lo..=hi).contains(&PAPER_NC.0) {
                        "contains"
                    } else {
                        "excludes"
                    }
                );
            }
        }
    }
    for (label, lo, hi) in &across {
        let _ = writeln!(
            out,
            "- inner-network spread, {label}: 95% interval [{lo:.1}, {hi:.1}]: {} 17.2.",
            if (*lo..=*hi).contains(&PAPER_NC.0) {
                "contains"
            } else {
                "excludes"
            }
        );
    }
    let path = dir.join("REPORT.md");
    crate::io::write(&path, out.as_bytes())?;
    eprintln!("wrote {}", path.display());
    Ok(())
}
