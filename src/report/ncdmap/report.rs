//! `DIR/REPORT.md`, `DIR/headline.md` and `DIR/figures/` of the n_c^d map.
//!
//! Length: one report whose findings in words, tables (the map under three inversions, counts,
//! paired kappa_tilde differences, the fit-range control, all networks against the
//! bending-dominated ones, the self-calibrated curves, the curve slopes, the base point against
//! the ablation, the size and dipole-strength arms) and figures all read the same per-rule-set
//! study; they stay in one file.

use super::ablation_check::AblationCheck;
use super::analysis::{Inversion, RuleStudy};
use super::arms::{ArmStudy, Difference};
use super::{Folder, Plan, REST};
use crate::analysis::spread::{t975, GroupSpread};
use crate::report::plot::{Figure, Legend, LineStyle, Marker, Panel, Scale, Series, PALETTE};
use anyhow::Result;
use std::fmt::Write as _;
use std::path::Path;

pub(super) fn k(x: f64) -> String {
    let s = format!("{x:e}");
    match s.split_once('e') {
        Some(("1", e)) => format!("1e{e}"),
        _ => s,
    }
}

pub(super) fn spread_text(s: Option<GroupSpread>) -> String {
    s.map_or("–".into(), |s| {
        format!("{:.1} [{:.1}, {:.1}]", s.mean, s.lo, s.hi)
    })
}

fn header(out: &mut String, plan: &Plan, first: &str) {
    let _ = write!(out, "| {first} |");
    for &x in &plan.kappas {
        let _ = write!(out, " κ̃ = {} |", k(x));
    }
    out.push_str("\n|---|");
    for _ in &plan.kappas {
        out.push_str("---|");
    }
    out.push('\n');
}

/// The map through one inversion: per cell the inner-network spread, each inner network's fit
/// and the pooled fit.
fn map_table(out: &mut String, plan: &Plan, st: &RuleStudy, inv: Inversion) {
    header(out, plan, "p");
    for &p in &plan.ps {
        let _ = write!(out, "| {p} |");
        for &kappa in &plan.kappas {
            if st.curve(inv, kappa).is_none() {
                out.push_str(" no curve |");
                continue;
            }
            let per: Vec<String> = st
                .inner_fits(inv, (p, kappa), None)
                .iter()
                .map(|(_, f)| f.map_or("–".into(), |f| format!("{:.1}", f.n_c)))
                .collect();
            let pooled = st
                .fit(&st.pooled, inv, (p, kappa), None)
                .map_or("–".into(), |f| format!("{:.1} ± {:.1}", f.n_c, f.n_c_se));
            let _ = write!(
                out,
                " {} ({}); pooled {pooled} |",
                spread_text(st.spread(inv, (p, kappa), None)),
                per.join(" / ")
            );
        }
        out.push('\n');
    }
}

fn counts_table(out: &mut String, plan: &Plan, st: &RuleStudy) {
    header(out, plan, "p");
    for &p in &plan.ps {
        let _ = write!(out, "| {p} |");
        for &kappa in &plan.kappas {
            let c = st.counts(&plan.nds, p, kappa);
            let all: Vec<String> = c.iter().map(|x| x.1.to_string()).collect();
            let used: Vec<String> = c.iter().map(|x| x.2.to_string()).collect();
            let bend: Vec<String> = c.iter().map(|x| x.3.to_string()).collect();
            let _ = write!(
                out,
                " {}; usable {}; bending {} |",
                all.join("/"),
                used.join("/"),
                bend.join("/")
            );
        }
        out.push('\n');
    }
}

fn kappa_table(out: &mut String, plan: &Plan, st: &RuleStudy, reference: f64) {
    header(out, plan, "p");
    for &p in &plan.ps {
        let _ = write!(out, "| {p} |");
        for &kappa in &plan.kappas {
            if kappa == reference {
                out.push_str(" (reference) |");
                continue;
            }
            let d = st.kappa_difference(Inversion::Emt, (p, kappa), reference);
            let _ = write!(out, " {} |", spread_text(d));
        }
        out.push('\n');
    }
}

fn range_table(out: &mut String, plan: &Plan, st: &RuleStudy, range: (usize, usize)) {
    header(out, plan, "p");
    for &p in &plan.ps {
        let _ = write!(out, "| {p} |");
        for &kappa in &plan.kappas {
            let a = st.spread(Inversion::Emt, (p, kappa), None);
            let b = st.spread(Inversion::Emt, (p, kappa), Some(range));
            let _ = write!(out, " {} vs {} |", spread_text(a), spread_text(b));
        }
        out.push('\n');
    }
}

/// Bending-dominated realizations only against every usable one, through fibernet's EMT.
fn all_table(out: &mut String, plan: &Plan, st: &RuleStudy, all: &RuleStudy) {
    header(out, plan, "p");
    for &p in &plan.ps {
        let _ = write!(out, "| {p} |");
        for &kappa in &plan.kappas {
            let a = st.spread(Inversion::Emt, (p, kappa), None);
            let b = all.spread(Inversion::Emt, (p, kappa), None);
            let _ = write!(out, " {} vs {} |", spread_text(a), spread_text(b));
        }
        out.push('\n');
    }
}

fn self_curve_section(out: &mut String, st: &RuleStudy) {
    out.push_str("| κ̃ | p: μ_m/μ at N_d = 1 (bending-dominated realizations) | leave-one-out |p_eff − p|: RMS, max |\n|---|---|---|\n");
    for c in &st.curves {
        let rows: Vec<String> = c
            .rows
            .iter()
            .map(|(p, m, _, _, n)| format!("{p}: {m:.2e} ({n})"))
            .collect();
        let loo = c
            .loo_error()
            .map_or("–".into(), |(r, m)| format!("{r:.4}, {m:.4}"));
        let _ = writeln!(out, "| {} | {} | {loo} |", k(c.kappa), rows.join("; "));
    }
}

/// d ln(curve) / dp at (p, kappa) by a central difference of ±0.01.
fn log_slope(st: &RuleStudy, inv: Inversion, p: f64, kappa: f64) -> Option<f64> {
    let c = st.curve(inv, kappa)?;
    let (a, b) = (c.mu_ratio(p - 0.01, kappa), c.mu_ratio(p + 0.01, kappa));
    (a > 0.0 && b > 0.0).then(|| (b.ln() - a.ln()) / 0.02)
}

fn slopes_table(out: &mut String, plan: &Plan, st: &RuleStudy, kappa: f64) {
    out.push_str("| p |");
    for inv in Inversion::ALL {
        let _ = write!(out, " {}: d ln G/dp; n_c^d |", inv.label());
    }
    out.push_str("\n|---|---|---|---|\n");
    for &p in &plan.ps {
        let _ = write!(out, "| {p} |");
        for inv in Inversion::ALL {
            let s = log_slope(st, inv, p, kappa).map_or("–".into(), |s| format!("{s:.1}"));
            let _ = write!(
                out,
                " {s}; {} |",
                spread_text(st.spread(inv, (p, kappa), None))
            );
        }
        out.push('\n');
    }
}

fn ablation_section(out: &mut String, plan: &Plan, a: &AblationCheck) {
    let (p, kappa) = plan.base;
    let _ = writeln!(
        out,
        "At p = {p}, κ̃ = {}, paper rules, fibernet's EMT. The map's inner network 0 is the ablation's inner network (same master seed and index), so realizations with the same (inner, placement, annulus) are the same network.\n",
        k(kappa)
    );
    out.push_str("D_far on identical realizations, map / ablation (the map relaxes with force 1e-12, tangent predictor and step control; the ablation with force 1e-10 and neither):\n\n| N_d | ratio [95%] | pairs |\n|---|---|---|\n");
    for (nd, r, n) in &a.identical {
        let _ = writeln!(
            out,
            "| {nd} | {:.4} [{:.4}, {:.4}] | {n} |",
            r.ratio, r.lo, r.hi
        );
    }
    out.push_str("\n⟨D_far⟩ at N_d = 1 (bending-dominated; 95% bootstrap):\n\n| sample | ⟨D_far⟩ | n |\n|---|---|---|\n");
    for (l, m, lo, hi, n) in &a.nd1_means {
        let _ = writeln!(out, "| {l} | {m:.3e} [{lo:.3e}, {hi:.3e}] | {n} |");
    }
    out.push_str("\nn_c^d (weighted line through p_eff, ± its standard error):\n\n| data | n_c^d |\n|---|---|\n");
    for (l, f) in &a.fits {
        let v = f.map_or("–".into(), |f| format!("{:.1} ± {:.1}", f.n_c, f.n_c_se));
        let _ = writeln!(out, "| {l} | {v} |");
    }
    out.push('\n');
}

/// One row of the arms' table: a study's base point through fibernet's EMT and the authors'
/// curve.
fn arm_row(
    out: &mut String,
    plan: &Plan,
    what: String,
    st: &RuleStudy,
    counts: &[(usize, usize, usize, usize)],
    difference: Option<Difference>,
) {
    let base = plan.base;
    let per: Vec<String> = st
        .inner_fits(Inversion::Emt, base, None)
        .iter()
        .map(|(_, f)| f.map_or("–".into(), |f| format!("{:.1}", f.n_c)))
        .collect();
    let pooled = st
        .fit(&st.pooled, Inversion::Emt, base, None)
        .map_or("–".into(), |f| format!("{:.1} ± {:.1}", f.n_c, f.n_c_se));
    let c = |f: fn(&(usize, usize, usize, usize)) -> usize| {
        counts
            .iter()
            .map(|x| f(x).to_string())
            .collect::<Vec<_>>()
            .join("/")
    };
    let d = difference.map_or("–".into(), |d| d.to_string());
    let _ = writeln!(
        out,
        "| {what} | {} | {}; usable {}; bending {} | {} ({}); pooled {pooled} | {} | {d} |",
        c(|x| x.0),
        c(|x| x.1),
        c(|x| x.2),
        c(|x| x.3),
        spread_text(st.spread(Inversion::Emt, base, None)),
        per.join(" / "),
        spread_text(st.spread(Inversion::Authors, base, None)),
    );
}

/// The size and dipole-strength arms against the grid's base point, with their commands.
fn arms_section(
    out: &mut String,
    plan: &Plan,
    studies: &[RuleStudy],
    arms: &[ArmStudy],
    folders: &[Folder],
) {
    let (p, kappa) = plan.base;
    let _ = writeln!(
        out,
        "The base point p = {p}, κ̃ = {} again at other system sizes (N_d scaled with the area, so the dipole density is the grid's; other networks, so the difference from R2 = {} is unpaired: Welch's t-interval of the two inner-network means) and at other dipole rest lengths (the grid's own networks and placements with a contraction of 20 % or 5 % instead of 10 %, so the difference is paired by inner network). \
         Each arm has the grid's {} inner networks x {} placements x {} annuli per N_d, {} placements x {} annuli per inner network at its smallest N_d (its `-low-` folder, pooled as the grid's `nd1-*` are: the smallest N_d's D_far is heavy-tailed, and its mean sets the fit's intercept) and its own p = 1 normaliser ({} placements); n_c^d = 3 N dp_eff/dN_d with N the arm's node count. \
         The self-calibrated curve needs N_d = 1 on a p grid at the same size and rest, which the arms do not have.\n",
        k(kappa),
        plan.size[1],
        plan.grid.0,
        plan.grid.1,
        plan.grid.2,
        plan.nd1.0,
        plan.nd1.1,
        plan.p1_placements
    );
    out.push_str("| arm | N_d | records per N_d; usable; bending-dominated | n_c^d, fibernet EMT: inner-network mean [95% t] (per inner network); pooled | n_c^d, authors' curve | arm − base, fibernet EMT [95%] |\n|---|---|---|---|---|---|\n");
    for base in studies {
        if !arms.iter().any(|a| a.rules == base.rules) {
            continue;
        }
        let r = super::label(base.rules);
        let what = format!(
            "base point (grid), `{r}`, R2 = {}, rest {REST}",
            plan.size[1]
        );
        arm_row(
            out,
            plan,
            what,
            base,
            &base.counts(&plan.nds, p, kappa),
            None,
        );
        for a in arms.iter().filter(|a| a.rules == base.rules) {
            let what = format!(
                "`{}`, `{r}`, R2 = {}, rest {}",
                a.arm.name, a.arm.size[1], a.arm.rest
            );
            let counts = a.study.counts(&a.arm.nds, p, kappa);
            arm_row(out, plan, what, &a.study, &counts, a.difference);
        }
    }
    out.push_str("\n![n_c^d against size and rest length](figures/arms.svg)\n\nThe arms' folders (each command resumes; `--shard i/N` splits it):\n\n| folder | records | complete at | command |\n|---|---|---|---|\n");
    for a in &plan.arms {
        for &r in &a.rules {
            for name in a.folders(r) {
                let (have, want) = folders
                    .iter()
                    .find(|f| f.name == name)
                    .map_or((0, 0), |f| (f.records.len(), f.expected));
                let _ = writeln!(
                    out,
                    "| `data/{name}` | {have} | {want} | `nice -n 19 fibernet sweep results/ncd-map/scenes/{name}.json --out results/ncd-map/data/{name}` |"
                );
            }
        }
    }
    out.push('\n');
}

/// n_c^d against R2 (the size arms with the grid's base point) and against the dipoles' rest
/// length, one series per rule set.
fn arms_figure(plan: &Plan, studies: &[RuleStudy], arms: &[ArmStudy], dir: &Path) -> Result<()> {
    let mut a = Panel::new()
        .title("n_c^d against R2 (base point, fibernet EMT)")
        .x_label("R2")
        .y_label("n_c^d")
        .legend(Legend::TopRight);
    let mut b = Panel::new()
        .title("n_c^d against the dipoles' rest length")
        .x_label("dipole rest length")
        .y_label("n_c^d")
        .legend(Legend::TopRight);
    for (i, base) in studies.iter().enumerate() {
        if !arms.iter().any(|a| a.rules == base.rules) {
            continue;
        }
        let at_base = base.spread(Inversion::Emt, plan.base, None);
        let dx = 0.3 * i as f64;
        let mut size: Vec<(f64, Option<GroupSpread>)> = vec![(plan.size[1] + dx, at_base)];
        let mut rest: Vec<(f64, Option<GroupSpread>)> = vec![(REST, at_base)];
        for x in arms.iter().filter(|a| a.rules == base.rules) {
            let s = x.study.spread(Inversion::Emt, plan.base, None);
            if !x.arm.on_grid_networks(plan.size) {
                size.push((x.arm.size[1] + dx, s));
            } else {
                rest.push((x.arm.rest, s));
            }
        }
        size.sort_by(|u, v| u.0.total_cmp(&v.0));
        rest.sort_by(|u, v| u.0.total_cmp(&v.0));
        let name = format!("{} rules", super::label(base.rules));
        if size.len() > 1 {
            a = a.series(spread_series(name.clone(), i, size.into_iter()));
        }
        if rest.len() > 1 {
            b = b.series(spread_series(name, i, rest.into_iter()));
        }
    }
    Figure::with_panels(vec![a, b]).save(dir.join("arms"))?;
    Ok(())
}

fn folders_table(out: &mut String, folders: &[Folder]) {
    out.push_str("| folder | records | complete at | state | core-hours (sum of `wall_s`) |\n|---|---|---|---|---|\n");
    for f in folders {
        let n = f.records.len();
        let state = if n == 0 {
            "not run yet"
        } else if f.writing {
            "being written (read up to its last complete line)"
        } else if n >= f.expected {
            "complete"
        } else {
            "partial (resumable)"
        };
        let core: f64 = f.records.iter().map(|r| r.wall_s).sum::<f64>() + 0.0;
        let _ = writeln!(
            out,
            "| `data/{}` | {n} | {} | {state} | {:.2} |",
            f.name,
            f.expected,
            core / 3600.0
        );
    }
}

/// Series `i` of a figure: the inner-network means with their t-intervals at the abscissae of
/// `at` that have one, joined by a line.
fn spread_series(
    name: impl Into<String>,
    i: usize,
    at: impl Iterator<Item = (f64, Option<GroupSpread>)>,
) -> Series {
    let (mut x, mut y, mut lo, mut hi) = (vec![], vec![], vec![], vec![]);
    for (xi, s) in at {
        if let Some(s) = s {
            x.push(xi);
            y.push(s.mean);
            lo.push(s.lo);
            hi.push(s.hi);
        }
    }
    Series::new(name, x, y)
        .error_bars(lo, hi)
        .color(PALETTE[i % PALETTE.len()])
        .marker(Marker::nth(i))
        .line(LineStyle::Solid)
}

fn figures(plan: &Plan, st: &RuleStudy, dir: &Path) -> Result<()> {
    let r = super::label(st.rules);
    let pts = |inv: Inversion, p: f64, kappa: f64| st.spread(inv, (p, kappa), None);
    // n_c^d against p, one series per kappa_tilde.
    let mut a = Panel::new()
        .title(format!(
            "n_c^d against p ({r} rules, fibernet EMT, inner-network 95% t-intervals)"
        ))
        .x_label("p")
        .y_label("n_c^d")
        .legend(Legend::TopRight);
    for (i, &kappa) in plan.kappas.iter().enumerate() {
        let at = plan.ps.iter().map(|&p| {
            let x = p + 0.002 * (i as f64 - 2.0);
            (x, pts(Inversion::Emt, p, kappa))
        });
        a = a.series(spread_series(format!("κ̃ = {}", k(kappa)), i, at));
    }
    Figure::new(a).save(dir.join(format!("nc-vs-p-{r}")))?;
    // n_c^d against kappa_tilde, one series per p.
    let mut b = Panel::new()
        .title(format!(
            "n_c^d against κ̃ ({r} rules, fibernet EMT, inner-network 95% t-intervals)"
        ))
        .x_label("κ̃")
        .y_label("n_c^d")
        .x_scale(Scale::Log10)
        .legend(Legend::TopLeft);
    for (i, &p) in plan.ps.iter().enumerate() {
        let at = plan.kappas.iter().map(|&kappa| {
            let x = kappa * 1.08f64.powf(i as f64 - 2.5);
            (x, pts(Inversion::Emt, p, kappa))
        });
        b = b.series(spread_series(format!("p = {p}"), i, at));
    }
    Figure::new(b).save(dir.join(format!("nc-vs-kappa-{r}")))?;
    // The three inversions at the base kappa_tilde.
    let kappa = plan.base.1;
    let mut c = Panel::new()
        .title(format!("n_c^d by inversion, κ̃ = {} ({r} rules)", k(kappa)))
        .x_label("p")
        .y_label("n_c^d")
        .legend(Legend::TopRight);
    for (i, inv) in Inversion::ALL.into_iter().enumerate() {
        let at = plan
            .ps
            .iter()
            .map(|&p| (p + 0.002 * (i as f64 - 1.0), pts(inv, p, kappa)));
        c = c.series(spread_series(inv.label(), i, at));
    }
    Figure::new(c).save(dir.join(format!("inversions-{r}")))?;
    // The self-calibrated curves (markers) against fibernet's EMT (lines).
    let mut d = Panel::new()
        .title(format!(
            "μ_m/μ at N_d = 1 ({r} rules): measured (markers), fibernet EMT (lines)"
        ))
        .x_label("p")
        .y_label("μ_m/μ")
        .y_scale(Scale::Log10)
        .legend(Legend::TopLeft);
    let emt = crate::analysis::emt::Emt::default();
    for (i, cv) in st.curves.iter().enumerate() {
        let x: Vec<f64> = cv.rows.iter().map(|r| r.0).collect();
        let y: Vec<f64> = cv.rows.iter().map(|r| r.1).collect();
        let lo: Vec<f64> = cv.rows.iter().map(|r| r.2).collect();
        let hi: Vec<f64> = cv.rows.iter().map(|r| r.3).collect();
        let col = PALETTE[i % PALETTE.len()];
        d = d.series(
            Series::new(format!("κ̃ = {}", k(cv.kappa)), x, y)
                .error_bars(lo, hi)
                .color(col)
                .marker(Marker::nth(i)),
        );
        let ex: Vec<f64> = (0..=40).map(|j| 0.47 + 0.005 * j as f64).collect();
        let ey: Vec<f64> = ex
            .iter()
            .map(|&p| crate::analysis::emt::StiffnessCurve::mu_ratio(&emt, p, cv.kappa))
            .collect();
        let keep: Vec<usize> = (0..ex.len()).filter(|&j| ey[j] > 0.0).collect();
        d = d.series(
            Series::new(
                format!("EMT {}", k(cv.kappa)),
                keep.iter().map(|&j| ex[j]).collect(),
                keep.iter().map(|&j| ey[j]).collect(),
            )
            .color(col)
            .marker(Marker::None)
            .line(LineStyle::Dashed),
        );
    }
    Figure::new(d).save(dir.join(format!("selfcal-{r}")))?;
    Ok(())
}

/// The few sentences quoted by the project's report.
fn headline(plan: &Plan, studies: &[RuleStudy], arms: &[ArmStudy], dir: &Path) -> String {
    let (bp, bk) = plan.base;
    let mut h = format!(
        "From `fibernet reproduce ncd-map{}` (`{}/REPORT.md`): n_c^d on the grid p ∈ {:?} x κ̃ ∈ {{{}}}, R2 = {}, model 1, with 95% t-intervals across {} inner networks.",
        if plan.quick { " --quick" } else { "" },
        dir.display(),
        plan.ps,
        plan.kappas.iter().map(|&x| k(x)).collect::<Vec<_>>().join(", "),
        plan.size[1],
        plan.grid.0
    );
    for st in studies {
        let mut means = Vec::new();
        for &p in &plan.ps {
            for &kappa in &plan.kappas {
                if let Some(s) = st.spread(Inversion::Emt, (p, kappa), None) {
                    means.push((s.mean, p, kappa));
                }
            }
        }
        if means.is_empty() {
            let _ = write!(
                h,
                " `{}` rules: no grid point has a fit yet.",
                super::label(st.rules)
            );
            continue;
        }
        let lo =
            means.iter().cloned().fold(
                (f64::INFINITY, 0.0, 0.0),
                |a, b| if b.0 < a.0 { b } else { a },
            );
        let hi = means
            .iter()
            .cloned()
            .fold(
                (f64::NEG_INFINITY, 0.0, 0.0),
                |a, b| if b.0 > a.0 { b } else { a },
            );
        let _ = write!(
            h,
            " `{}` rules ({} of {} grid points fitted): through fibernet's EMT the inner-network means run from {:.1} (p = {}, κ̃ = {}) to {:.1} (p = {}, κ̃ = {}); at the base point (p = {bp}, κ̃ = {}) {} through fibernet's EMT, {} through the authors' curve, {} self-calibrated.",
            super::label(st.rules),
            means.len(),
            plan.ps.len() * plan.kappas.len(),
            lo.0,
            lo.1,
            k(lo.2),
            hi.0,
            hi.1,
            k(hi.2),
            k(bk),
            spread_text(st.spread(Inversion::Emt, (bp, bk), None)),
            spread_text(st.spread(Inversion::Authors, (bp, bk), None)),
            spread_text(st.spread(Inversion::SelfCalibrated, (bp, bk), None)),
        );
    }
    for st in studies {
        let mine: Vec<String> = arms
            .iter()
            .filter(|a| a.rules == st.rules)
            .filter_map(|a| {
                let d = a.difference?;
                let what = if !a.arm.on_grid_networks(plan.size) {
                    format!("R2 = {}", a.arm.size[1])
                } else {
                    format!("rest length {}", a.arm.rest)
                };
                Some(format!(
                    "{what} {} ({d})",
                    spread_text(a.study.spread(Inversion::Emt, plan.base, None)),
                ))
            })
            .collect();
        if !mine.is_empty() {
            let _ = write!(
                h,
                " At the base point under `{}` rules, against R2 = {} and rest length {REST}: {}.",
                super::label(st.rules),
                plan.size[1],
                mine.join("; ")
            );
        }
    }
    h.push('\n');
    h
}

/// Writes the report, the headline and the figures.
pub fn write(
    plan: &Plan,
    folders: &[Folder],
    studies: &[RuleStudy],
    arms: &[ArmStudy],
    ablation: Option<&AblationCheck>,
    dir: &Path,
) -> Result<()> {
    let fig = dir.join("figures");
    for st in studies {
        figures(plan, st, &fig)?;
    }
    arms_figure(plan, studies, arms, &fig)?;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "# n_c^d against p, κ̃ and rules\n\nMade by `fibernet reproduce ncd-map{} --plot-only --out {}` from the records in `{}/data/` (without `--plot-only` it first runs or resumes every folder of the study). \
         Model 1, R1 = {}, R2 = {}, rest 0.9, 10 steps; Newton, f64, force 1e-12, tangent predictor, step control (pinned in `scenes/`). \
         Per grid point {} inner networks x {} placements x {} annuli, the same realizations at every κ̃ and N_d; N_d ∈ {:?}. \
         Means over usable (converged, estimated D_far error ≤ 1e-6 of D_far), bending-dominated realizations; μ_m/μ = ⟨D_far(p, N_d)⟩ / ⟨D_far(p = 1, N_d)⟩ with a 95% bootstrap interval ({} resamples); \
         p_eff through one of three curves; n_c^d = 3 N dp_eff/dN_d from a weighted line through p_eff over N_d (N = {} nodes).\n\n\
         **Intervals.** Each cell gives the mean of the {} per-inner-network fits with its 95% t-interval (t with n − 1 = {} degrees of freedom: {:.2}), the per-inner values, and the pooled fit (all inner networks in one mean per N_d) ± its standard error. The pooled error counts only the placement and annulus scatter: the inner-network spread is the real uncertainty (`results/ablation/REPORT.md`), and with so few inner networks its interval is wide.\n",
        if plan.quick { " --quick" } else { "" },
        dir.display(),
        dir.display(),
        plan.size[0],
        plan.size[1],
        plan.grid.0,
        plan.grid.1,
        plan.grid.2,
        plan.nds,
        plan.resamples,
        studies
            .iter()
            .flat_map(|s| s.pooled.points.iter())
            .map(|q| q.n_domain)
            .max()
            .unwrap_or(0),
        plan.grid.0,
        plan.grid.0.saturating_sub(1),
        t975(plan.grid.0.saturating_sub(1) as usize)
    );
    let head = headline(plan, studies, arms, dir);
    crate::io::write(&dir.join("headline.md"), head.as_bytes())?;
    out.push_str(&head);
    out.push('\n');
    // Each rule set's all-networks view, made once (its fits are cached per study).
    let alls: Vec<RuleStudy> = studies.iter().map(RuleStudy::all_networks).collect();
    super::findings::write(&mut out, plan, studies, &alls, arms);
    out.push_str("## Folders\n\n");
    folders_table(&mut out, folders);
    let total: f64 = folders
        .iter()
        .flat_map(|f| f.records.iter())
        .map(|r| r.wall_s)
        .sum();
    let _ = writeln!(out, "\nIn all {:.2} core-hours.\n", total / 3600.0);
    out.push_str(&"## The three inversions\n\n\
        - **fibernet EMT**: the self-consistent EMT of `src/analysis/emt.rs` (a reconstruction in the Das–MacKintosh–Levine spirit, written out in that file's documentation) at the simulated κ̃.\n\
        - **authors' curve**: read off the paper's SI figure (`data/emt/`, ±0.03 decade), for κ̃ = 1e-6, 1e-5, 1e-4 only; it lies about a decade above fibernet's EMT at the same label (like fibernet's EMT at ten times κ̃).\n\
        - **self-calibrated**: fibernet's own μ_m/μ(p) = ⟨D_far(p, N_d = 1)⟩_bending / ⟨D_far(p = 1, N_d = 1)⟩ at the same κ̃, rules and size, measured at the grid's p and the fine grid's (`pfine-*`, `pfine-hi-*`), {n} realizations per p. \
        p with fewer than ".replace("{n}", &(plan.grid.0 * plan.grid.1 * plan.grid.2).to_string()));
    let _ = write!(out, "{}", plan.min_bending);
    out.push_str(" bending-dominated realizations are left out (above p ≈ 0.64 most realizations are stretching-dominated). \
        The measured ln μ_m/μ is made monotone in p by weighted isotonic regression (pool-adjacent-violators, weights from the bootstrap intervals; a pooled block becomes one point at its weighted mean p), then interpolated by the monotone cubic (PCHIP) of `GTable`; no extrapolation, so a μ_m/μ outside the measured range has no p_eff and leaves its N_d out of the fit (a cell with fewer than three N_d left is –). \
        Its error is stated as the leave-one-out inversion error: each interior p is dropped, the curve remade, and its own μ_m/μ inverted; |p_eff − p| mixes interpolation error with the 30-realization noise of the dropped point. \
        At N_d = 1 on the grid's p this curve returns p_eff = p for the pooled data by construction (the same records), so n_c^d here needs no effective-medium approximation; its cost is the small-sample noise of the curve itself.\n\n\
        Where they disagree and why: for the same rise of μ_m/μ with N_d, n_c^d ∝ 1 / (d ln G/dp), the log-slope of the curve at p_eff. The curve slopes at κ̃ = 1e-6 with n_c^d through each:\n\n");
    for st in studies {
        let _ = writeln!(out, "`{}` rules:\n", super::label(st.rules));
        slopes_table(&mut out, plan, st, plan.base.1);
        out.push('\n');
    }
    for (st, all) in studies.iter().zip(&alls) {
        let r = super::label(st.rules);
        let _ = writeln!(out, "## `{r}` rules\n");
        for inv in Inversion::ALL {
            let _ = writeln!(out, "### n_c^d through {}\n", inv.label());
            map_table(&mut out, plan, st, inv);
            out.push('\n');
        }
        let _ = writeln!(out, "![n_c^d against p](figures/nc-vs-p-{r}.svg)\n\n![n_c^d against κ̃](figures/nc-vs-kappa-{r}.svg)\n\n![inversions](figures/inversions-{r}.svg)\n\n![self-calibrated curves](figures/selfcal-{r}.svg)\n");
        out.push_str("### Records per point\n\nRecords per N_d (");
        let _ = write!(out, "{:?}", plan.nds);
        out.push_str("), then the usable and the bending-dominated ones.\n\n");
        counts_table(&mut out, plan, st);
        let reference = plan.base.1;
        let _ = writeln!(
            out,
            "\n### κ̃ differences, paired by inner network\n\nn_c^d(κ̃) − n_c^d(κ̃ = {}) per inner network (the same realizations at every κ̃), fibernet EMT, mean [95% t-interval]:\n",
            k(reference)
        );
        kappa_table(&mut out, plan, st, reference);
        let mid = plan
            .nds
            .get(plan.nds.len().saturating_sub(2))
            .copied()
            .unwrap_or(1);
        let _ = writeln!(
            out,
            "\n### Fit range: all N_d against N_d ≤ {mid}\n\nfibernet EMT, inner-network means [95% t-interval], all N_d vs N_d 1..{mid}:\n"
        );
        range_table(&mut out, plan, st, (1, mid));
        out.push_str("\n### All networks (the paper's SI Fig. S15)\n\nμ_m/μ over the bending-dominated realizations (every table above, the paper's Fig. 4) against every usable realization, stretching-dominated ones included; fibernet EMT, inner-network means [95% t-interval], bending-dominated vs all:\n\n");
        all_table(&mut out, plan, st, all);
        super::si::s15a_table(&mut out, st);
        out.push_str("\n### Self-calibrated curve\n\n");
        self_curve_section(&mut out, st);
        out.push('\n');
    }
    out.push_str("## The base point against the ablation\n\n");
    match ablation {
        Some(a) => ablation_section(&mut out, plan, a),
        None => out
            .push_str("(the ablation's records are not beside this study: `../ablation/data`)\n\n"),
    }
    out.push_str("## System size and dipole strength\n\n");
    arms_section(&mut out, plan, studies, arms, folders);
    let path = dir.join("REPORT.md");
    crate::io::write(&path, out.as_bytes())?;
    eprintln!("wrote {} and {}", path.display(), fig.display());
    Ok(())
}
