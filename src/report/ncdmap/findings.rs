//! The report's findings in words. Every sentence is made from the study's own numbers (the
//! inner-network means and their 95% t-intervals), so it changes when the folders grow: how
//! n_c^d depends on p and on kappa_tilde, where that holds through all three inversions and
//! where it depends on the EMT, what counting stretching-dominated networks changes, and what the
//! size and dipole-strength arms say.

use super::analysis::{Inversion, RuleStudy};
use super::arms::ArmStudy;
use super::report::{k, spread_text};
use super::si::{s14_fit, S14_NODES, S14_R2, S14_STATED};
use super::{Plan, REST};
use crate::analysis::spread::GroupSpread;
use std::fmt::Write as _;

fn overlap(a: &GroupSpread, b: &GroupSpread) -> bool {
    a.lo <= b.hi && b.lo <= a.hi
}

fn list(v: &[String]) -> String {
    if v.is_empty() {
        "none".into()
    } else {
        v.join("; ")
    }
}

/// n_c^d against p at one kappa_tilde through `inv`: the fitted (p, spread) in p order.
fn series(plan: &Plan, st: &RuleStudy, inv: Inversion, kappa: f64) -> Vec<(f64, GroupSpread)> {
    plan.ps
        .iter()
        .filter_map(|&p| st.spread(inv, (p, kappa), None).map(|s| (p, s)))
        .collect()
}

/// n_c^d(highest fitted p) - n_c^d(lowest) at `kappa` through `inv`, paired by inner network.
fn p_change(
    plan: &Plan,
    st: &RuleStudy,
    inv: Inversion,
    kappa: f64,
) -> Option<(f64, f64, GroupSpread)> {
    let v = series(plan, st, inv, kappa);
    let (lo, hi) = (v.first()?.0, v.last()?.0);
    if v.len() < 2 {
        return None;
    }
    Some((lo, hi, st.paired_difference(inv, (hi, kappa), (lo, kappa))?))
}

/// Where the grid's records are not usable: the series (p, κ̃, N_d) of which fewer than half
/// are, with their stop statuses; for the sign-error rules, what stops them.
fn not_usable(out: &mut String, st: &RuleStudy) {
    use std::collections::BTreeMap;
    /// Records, usable ones, and the others by status.
    #[derive(Default)]
    struct Cell(usize, usize, BTreeMap<String, usize>);
    let mut cells: BTreeMap<(u64, u64, usize), Cell> = BTreeMap::new();
    for r in &st.grid {
        let Some(s) = r.scene.as_ref() else {
            continue;
        };
        let c = cells
            .entry((s.p.to_bits(), s.kappa.to_bits(), s.nd))
            .or_default();
        c.0 += 1;
        if r.usable {
            c.1 += 1;
        } else {
            let status = serde_json::to_value(r.status)
                .ok()
                .and_then(|v| v.as_str().map(str::to_string))
                .unwrap_or_else(|| format!("{:?}", r.status));
            *c.2.entry(status).or_default() += 1;
        }
    }
    let total: usize = cells.values().map(|c| c.0).sum();
    let bad: usize = cells.values().map(|c| c.0 - c.1).sum();
    if bad == 0 {
        return;
    }
    let mut worst: Vec<String> = cells
        .iter()
        .filter(|(_, c)| 2 * c.1 < c.0)
        .map(|(&(p, kappa, nd), c)| {
            let why: Vec<String> = c.2.iter().map(|(s, n)| format!("{n} {s}")).collect();
            format!(
                "p = {}, κ̃ = {}, N_d = {nd}: {} of {} usable ({})",
                f64::from_bits(p),
                k(f64::from_bits(kappa)),
                c.1,
                c.0,
                why.join(", ")
            )
        })
        .collect();
    if worst.is_empty() {
        worst.push("none".into());
    }
    let cause = if st.rules.sign_error {
        " The sign error makes the bending force non-conservative: Newton minimises the exact energy and then drives the authors' force to zero by a chord iteration (`docs/rules.md`), and the records marked stalled are those where that iteration stopped short of the force tolerance; `authors-code-exact` is the same rules without the sign error and answers at these points."
    } else {
        ""
    };
    let _ = writeln!(
        out,
        "- **Not usable:** {bad} of {total} grid records (not converged, or the estimated D_far error above the target); fewer than half usable at: {}.{cause}",
        worst.join("; ")
    );
}

fn against_p(out: &mut String, plan: &Plan, st: &RuleStudy) {
    let base = plan.base.1;
    let v = series(plan, st, Inversion::Emt, base);
    let cells: Vec<String> = v
        .iter()
        .map(|(p, s)| format!("{} at p = {p}", spread_text(Some(*s))))
        .collect();
    let missing: Vec<String> = plan
        .ps
        .iter()
        .filter(|p| !v.iter().any(|(q, _)| q == *p))
        .map(|p| p.to_string())
        .collect();
    if cells.is_empty() {
        let _ = write!(
            out,
            "- **Against p** (fibernet's EMT): no p has a fit at κ̃ = {}.",
            k(base)
        );
    } else {
        let _ = write!(
            out,
            "- **Against p** (fibernet's EMT, κ̃ = {}): n_c^d is {}",
            k(base),
            list(&cells)
        );
    }
    if !missing.is_empty() && !cells.is_empty() {
        let _ = write!(
            out,
            "; no fit at p = {} (fewer than three N_d with bending-dominated realizations on an inner network)",
            missing.join(", ")
        );
    }
    if !cells.is_empty() {
        out.push('.');
    }
    let (mut apart, mut open, mut falls, mut trends) = (Vec::new(), Vec::new(), 0, 0);
    for &kappa in &plan.kappas {
        let Some((lo, hi, d)) = p_change(plan, st, Inversion::Emt, kappa) else {
            continue;
        };
        trends += 1;
        falls += usize::from(d.mean < 0.0);
        let line = format!(
            "κ̃ = {}: n_c^d(p = {hi}) − n_c^d(p = {lo}) = {}",
            k(kappa),
            spread_text(Some(d))
        );
        if d.lo > 0.0 || d.hi < 0.0 {
            apart.push(line);
        } else {
            open.push(line);
        }
    }
    let _ = writeln!(
        out,
        " From the lowest to the highest fitted p, paired by inner network (one inner index is the same uniform draws at every p, so its networks at two p are nested before pruning), n_c^d falls at {falls} of {trends} κ̃; the difference excludes zero at: {}; includes zero at: {}.",
        list(&apart),
        list(&open)
    );
}

fn against_kappa(out: &mut String, plan: &Plan, st: &RuleStudy) {
    let reference = plan.base.1;
    let (mut nonzero, mut total) = (Vec::new(), 0);
    for &p in &plan.ps {
        for &kappa in plan.kappas.iter().filter(|&&x| x != reference) {
            if let Some(d) = st.kappa_difference(Inversion::Emt, (p, kappa), reference) {
                total += 1;
                if d.lo > 0.0 || d.hi < 0.0 {
                    nonzero.push(format!(
                        "p = {p}, κ̃ = {}: {}",
                        k(kappa),
                        spread_text(Some(d))
                    ));
                }
            }
        }
    }
    let _ = writeln!(
        out,
        "- **Against κ̃** (paired by inner network, n_c^d(κ̃) − n_c^d(κ̃ = {}), fibernet's EMT): {} of {} differences exclude zero: {}.",
        k(reference),
        nonzero.len(),
        total,
        list(&nonzero)
    );
}

fn inversions(out: &mut String, plan: &Plan, st: &RuleStudy) {
    let mut per = Vec::new();
    for inv in [Inversion::Authors, Inversion::SelfCalibrated] {
        let (mut agree, mut cells, mut differ) = (0, 0, Vec::new());
        for &p in &plan.ps {
            for &kappa in &plan.kappas {
                let a = st.spread(Inversion::Emt, (p, kappa), None);
                let b = st.spread(inv, (p, kappa), None);
                if let (Some(a), Some(b)) = (a, b) {
                    cells += 1;
                    if overlap(&a, &b) {
                        agree += 1;
                    } else {
                        differ.push(format!(
                            "p = {p}, κ̃ = {}: {} against {}",
                            k(kappa),
                            spread_text(Some(b)),
                            spread_text(Some(a))
                        ));
                    }
                }
            }
        }
        let direction = p_change(plan, st, inv, plan.base.1).map_or(
            "has fewer than two fitted p".into(),
            |(lo, hi, d)| {
                format!(
                    "changes by {} from p = {lo} to p = {hi} (paired by inner network)",
                    spread_text(Some(d))
                )
            },
        );
        let name = match inv {
            Inversion::SelfCalibrated => "self-calibrated curve",
            _ => inv.label(),
        };
        per.push(format!(
            "through the {name} the intervals overlap fibernet's EMT's at {agree} of {cells} grid points (apart at: {}), and at κ̃ = {} n_c^d {direction}",
            list(&differ),
            k(plan.base.1)
        ));
    }
    let _ = writeln!(
        out,
        "- **Where it depends on the EMT:** {}. A trend that all three curves show does not depend on the effective-medium approximation; a value does, by the curve's log-slope at p_eff (n_c^d ∝ 1 / (d ln G/dp), the slopes table).",
        per.join("; ")
    );
}

fn all_networks(out: &mut String, plan: &Plan, st: &RuleStudy, all: &RuleStudy) {
    let (mut differ, mut only_all, mut cells) = (Vec::new(), Vec::new(), 0);
    for &p in &plan.ps {
        for &kappa in &plan.kappas {
            let a = st.spread(Inversion::Emt, (p, kappa), None);
            let b = all.spread(Inversion::Emt, (p, kappa), None);
            match (a, b) {
                (Some(a), Some(b)) => {
                    cells += 1;
                    if !overlap(&a, &b) {
                        differ.push(format!(
                            "p = {p}, κ̃ = {}: {} against {}",
                            k(kappa),
                            spread_text(Some(b)),
                            spread_text(Some(a))
                        ));
                    }
                }
                (None, Some(b)) => only_all.push(format!(
                    "p = {p}, κ̃ = {}: {}",
                    k(kappa),
                    spread_text(Some(b))
                )),
                _ => {}
            }
        }
    }
    let _ = writeln!(
        out,
        "- **All networks** (stretching-dominated realizations counted, the paper's SI Fig. S15): the intervals overlap the bending-dominated ones' at {} of {cells} grid points (apart at: {}); fitted only with all networks: {}.",
        cells - differ.len(),
        list(&differ),
        list(&only_all)
    );
}

fn arms_text(out: &mut String, plan: &Plan, st: &RuleStudy, arms: &[ArmStudy]) {
    let base = st.spread(Inversion::Emt, plan.base, None);
    for a in arms.iter().filter(|a| a.rules == st.rules) {
        let own = a.study.spread(Inversion::Emt, plan.base, None);
        let what = if !a.arm.on_grid_networks(plan.size) {
            format!(
                "At R2 = {} ({:.1} times the grid's area, N_d {:?} at the grid's dipole density; the paper finds n_c^d practically unchanged at twice the radius, R2 = 50: 16.7 ± 0.5 in its appendix, from SI Fig. S14)",
                a.arm.size[1],
                (a.arm.size[1] / plan.size[1]).powi(2),
                a.arm.nds
            )
        } else {
            format!(
                "With dipoles contracted to rest length {} instead of {REST} (the grid's networks and placements)",
                a.arm.rest
            )
        };
        let verdict = match a.difference {
            Some(d) if d.excludes_zero() => format!("the difference {d} excludes zero"),
            Some(d) => format!("the difference {d} includes zero: none resolved"),
            None => "no difference yet (the arm or the base point has no fit)".into(),
        };
        let _ = writeln!(
            out,
            "- **{}:** {what} n_c^d is {} against {} at the base point (R2 = {}, rest {REST}); {verdict}.{}",
            a.arm.name,
            spread_text(own),
            spread_text(base),
            plan.size[1],
            if a.arm.size[1] == S14_R2 {
                against_s14(plan, a)
            } else {
                String::new()
            }
        );
    }
}

/// The size arm at the SI's R2 against SI Fig. S14 read off the figure ([`super::si`]): the
/// SI's slope, its n_c^d, and the arm's own through the authors' curve.
fn against_s14(plan: &Plan, a: &ArmStudy) -> String {
    let f = s14_fit();
    let (n_c, n_se) = f.n_c(f.slope_se);
    let ours = a.study.spread(Inversion::Authors, plan.base, None);
    let pooled = a
        .study
        .fit(&a.study.pooled, Inversion::Authors, plan.base, None);
    let intercept = pooled.map_or("no fit".to_string(), |l| format!("{:.3}", l.intercept));
    format!(
        " Against SI Fig. S14 (R2 = {S14_R2}, the authors' rules with the sign error, their κ̃ = 1e-6 curve; its {} points read off the figure, `data/si/s14-peff-r50.csv`): the unweighted refit gives slope {:.3e} ± {:.2e} (the SI states {:.2e} ± {:.2e}; the reading alone ± {:.1e}; weighted by its error bars {:.3e}), n_c^d = 3 × {S14_NODES} × slope = {n_c:.1} ± {n_se:.1} (the appendix's 16.7 ± 0.5), intercept p_eff = {:.3}; this arm through the same curve: {} (pooled fit's intercept {intercept}).",
        f.points,
        f.slope,
        f.slope_se,
        S14_STATED.0,
        S14_STATED.1,
        f.reading_se,
        f.weighted_slope,
        f.intercept,
        spread_text(ours),
    )
}

/// The `## What this says` section; `alls[i]` is `studies[i]`'s [`RuleStudy::all_networks`].
pub fn write(
    out: &mut String,
    plan: &Plan,
    studies: &[RuleStudy],
    alls: &[RuleStudy],
    arms: &[ArmStudy],
) {
    out.push_str("## What this says\n\nMade from the tables below (inner-network means with 95% t-intervals over the inner networks; \"resolved\" means the two intervals are apart, \"excludes zero\" that a difference's interval does). With three inner networks an interval is wide, so \"not resolved\" is not \"no effect\".\n\n");
    for (st, all) in studies.iter().zip(alls) {
        let r = super::label(st.rules);
        let fitted = plan
            .ps
            .iter()
            .flat_map(|&p| plan.kappas.iter().map(move |&x| (p, x)))
            .filter(|&at| st.spread(Inversion::Emt, at, None).is_some())
            .count();
        let (bp, bk) = plan.base;
        let nd1 = st.counts(&[1], bp, bk).first().map_or(0, |c| c.1);
        let full = (plan.grid.0 * plan.nd1.0 * plan.nd1.1) as usize;
        let caveat = if nd1 < full {
            format!(
                "; N_d = 1 at the base point from {nd1} realizations, not the {full} of a complete `nd1-{r}` folder, so its fits' intercepts carry the small-sample bias that the ablation section shows"
            )
        } else {
            String::new()
        };
        let _ = writeln!(
            out,
            "`{r}` rules ({fitted} of {} grid points fitted{caveat}):\n",
            plan.ps.len() * plan.kappas.len()
        );
        if fitted == 0 {
            out.push_str("- nothing to say yet: no grid point has a fit.\n\n");
            continue;
        }
        not_usable(out, st);
        against_p(out, plan, st);
        against_kappa(out, plan, st);
        inversions(out, plan, st);
        all_networks(out, plan, st, all);
        arms_text(out, plan, st, arms);
        out.push('\n');
    }
}
