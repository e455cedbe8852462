//! The paper's SI figures, read off their rasters by `data/si/digitise.py`: Fig. S14 (p_eff
//! against N_d at R2 = 50, the authors' rules and their κ̃ = 1e-6 EMT curve;
//! `data/si/s14-peff-r50.csv`), refitted here the way the SI states its line, for the size arm's
//! comparison; and Fig. S15a (μ_m/μ over all networks at R2 = 25 and three κ̃;
//! `data/si/s15a-mu-all.csv`), set beside each rule set's own.

use super::analysis::RuleStudy;
use super::report::k;
use crate::analysis::stats::{constraints_per_dipole, weighted_linear_fit};
use std::fmt::Write as _;

/// The read points: `nd,p_eff,err_up,err_down` after `#` comment lines.
const S14_CSV: &str = include_str!("../../../data/si/s14-peff-r50.csv");

/// R2 of the figure's networks.
pub const S14_R2: f64 = 50.0;

/// The node count the SI's constraint counting uses at R2 = 50 (its "∼17" is 3 N × slope).
pub const S14_NODES: usize = 9271;

/// The slope and its standard error as the SI states them.
pub const S14_STATED: (f64, f64) = (5.99e-4, 0.27e-4);

/// How precisely a marker centre is read: half a pixel of the figure's raster, in p_eff.
pub const S14_READING: f64 = 2.3e-4;

/// The line refitted through the read points.
#[derive(Clone, Copy, Debug)]
pub struct S14Fit {
    pub points: usize,
    /// Unweighted least squares (the SI's line: its slope and intercept are reproduced).
    pub slope: f64,
    /// The unweighted fit's standard error from its residuals.
    pub slope_se: f64,
    pub intercept: f64,
    /// The slope's error from the reading alone ([`S14_READING`] per point, independent).
    pub reading_se: f64,
    /// Weighted by the error bars (half their length as sigma), for contrast.
    pub weighted_slope: f64,
}

impl S14Fit {
    /// n_c^d = 3 N × slope at the SI's N, with the standard error of `se`.
    pub fn n_c(&self, se: f64) -> (f64, f64) {
        constraints_per_dipole(self.slope, se, S14_NODES)
    }
}

/// SI Fig. S15a's points: `nd,kappa,mu_ratio,mu_hi,mu_lo`.
const S15A_CSV: &str = include_str!("../../../data/si/s15a-mu-all.csv");

/// The p of SI Fig. S15's networks.
pub const S15_P: f64 = 0.55;

/// The numeric rows of one of the CSV files above (after its `#` lines and its header).
fn rows(csv: &str, name: &str) -> Vec<Vec<f64>> {
    csv.lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with("nd,") && !l.trim().is_empty())
        .map(|l| {
            l.split(',')
                .map(|x| {
                    x.trim()
                        .parse()
                        .unwrap_or_else(|_| panic!("data/si/{name}: not a number: {x}"))
                })
                .collect()
        })
        .collect()
}

/// The read points (N_d, p_eff, err_up, err_down).
pub fn s14_points() -> Vec<(f64, f64, f64, f64)> {
    rows(S14_CSV, "s14-peff-r50.csv")
        .into_iter()
        .map(|v| (v[0], v[1], v[2], v[3]))
        .collect()
}

/// One read point of SI Fig. S15a.
#[derive(Clone, Copy, Debug)]
pub struct S15Point {
    pub nd: usize,
    pub kappa: f64,
    pub mu: f64,
    /// The error bar's ends.
    pub hi: f64,
    pub lo: f64,
}

/// SI Fig. S15a's points.
pub fn s15a_points() -> Vec<S15Point> {
    rows(S15A_CSV, "s15a-mu-all.csv")
        .into_iter()
        .map(|v| S15Point {
            nd: v[0] as usize,
            kappa: v[1],
            mu: v[2],
            hi: v[3],
            lo: v[4],
        })
        .collect()
}

/// The table of SI Fig. S15a beside `st`'s μ_m/μ over all usable realizations at p = 0.55 (the
/// pooled mean with its bootstrap interval), at the N_d both have, and the ratio fibernet / SI.
/// Nothing when the rule set has no such point.
pub fn s15a_table(out: &mut String, st: &RuleStudy) {
    let si = s15a_points();
    let mut kappas: Vec<f64> = si.iter().map(|q| q.kappa).collect();
    kappas.dedup();
    let ours = |nd: usize, kappa: f64| {
        st.pooled
            .points
            .iter()
            .find(|q| q.point.p == S15_P && q.point.kappa == kappa && q.point.nd == nd)
            .and_then(|q| q.mu_ratio_all)
    };
    let mut nds: Vec<usize> = si
        .iter()
        .filter(|q| ours(q.nd, q.kappa).is_some())
        .map(|q| q.nd)
        .collect();
    nds.sort_unstable();
    nds.dedup();
    if nds.is_empty() {
        return;
    }
    let _ = write!(
        out,
        "\nSI Fig. S15a (μ_m/μ over all networks at p = {S15_P}, R2 = 25, the authors' rules with the sign error; read off the figure, `data/si/s15a-mu-all.csv`, its error bar in brackets) beside this rule set's pooled μ_m/μ over all usable realizations [95% bootstrap interval], and their ratio:\n\n| N_d |"
    );
    for &kappa in &kappas {
        let _ = write!(out, " κ̃ = {}: SI / fibernet / ratio |", k(kappa));
    }
    out.push_str("\n|---|");
    out.push_str(&"---|".repeat(kappas.len()));
    out.push('\n');
    let mut logs: Vec<(f64, f64)> = Vec::new();
    for &nd in &nds {
        let _ = write!(out, "| {nd} |");
        for &kappa in &kappas {
            let s = si.iter().find(|q| q.nd == nd && q.kappa == kappa);
            match (s, ours(nd, kappa)) {
                (Some(s), Some(o)) => {
                    logs.push((kappa, (o.value / s.mu).ln()));
                    let _ = write!(
                        out,
                        " {:.2e} [{:.2e}, {:.2e}] / {:.2e} [{:.2e}, {:.2e}] / {:.2} |",
                        s.mu,
                        s.lo,
                        s.hi,
                        o.value,
                        o.lo,
                        o.hi,
                        o.value / s.mu
                    );
                }
                _ => out.push_str(" – |"),
            }
        }
        out.push('\n');
    }
    let per: Vec<String> = kappas
        .iter()
        .filter_map(|&kappa| {
            let v: Vec<f64> = logs.iter().filter(|l| l.0 == kappa).map(|l| l.1).collect();
            (!v.is_empty()).then(|| {
                let lo = v.iter().copied().fold(f64::INFINITY, f64::min).exp();
                let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max).exp();
                let gm = (v.iter().sum::<f64>() / v.len() as f64).exp();
                format!("κ̃ = {}: {gm:.2} ({lo:.2} to {hi:.2})", k(kappa))
            })
        })
        .collect();
    let _ = writeln!(
        out,
        "\nRatio fibernet / SI, geometric mean over N_d (range): {}.",
        per.join("; ")
    );
}

/// The refit of [`s14_points`].
pub fn s14_fit() -> S14Fit {
    let pts = s14_points();
    let x: Vec<f64> = pts.iter().map(|p| p.0).collect();
    let y: Vec<f64> = pts.iter().map(|p| p.1).collect();
    let plain = weighted_linear_fit(&x, &y, &vec![S14_READING; x.len()])
        .expect("data/si/s14-peff-r50.csv: a line through its points");
    let bars: Vec<f64> = pts.iter().map(|p| 0.5 * (p.2 + p.3)).collect();
    let weighted = weighted_linear_fit(&x, &y, &bars).expect("data/si/s14-peff-r50.csv: bars");
    S14Fit {
        points: pts.len(),
        slope: plain.slope,
        slope_se: plain.slope_se_scaled.unwrap_or(f64::NAN),
        intercept: plain.intercept,
        reading_se: plain.slope_se,
        weighted_slope: weighted.slope,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn s15a_has_every_series_and_rises_with_nd() {
        let pts = s15a_points();
        assert_eq!(pts.len(), 30);
        for kappa in [1e-6, 1e-5, 1e-4] {
            let s: Vec<&S15Point> = pts.iter().filter(|q| q.kappa == kappa).collect();
            assert_eq!(s.len(), 10);
            // The figure's trend: μ_m/μ at N_d = 40 well above N_d = 1.
            assert!(s[9].mu > 3.0 * s[0].mu, "{kappa}: {s:?}");
            assert!(s.iter().all(|q| q.lo <= q.mu && q.mu <= q.hi), "{kappa}");
        }
        // A stiffer network is higher at every N_d.
        let at = |nd: usize, kappa: f64| {
            pts.iter()
                .find(|q| q.nd == nd && q.kappa == kappa)
                .unwrap()
                .mu
        };
        assert!((1..=40)
            .filter(|nd| pts.iter().any(|q| q.nd == *nd))
            .all(|nd| at(nd, 1e-6) < at(nd, 1e-5) && at(nd, 1e-5) < at(nd, 1e-4)));
    }

    #[test]
    fn the_read_points_give_back_the_sis_line() {
        let f = s14_fit();
        assert_eq!(f.points, 11);
        // The SI's line is 5.99e-4 N_d + 0.51: the reading reproduces it.
        assert!((f.slope / S14_STATED.0 - 1.0).abs() < 0.01, "{f:?}");
        assert!((f.intercept - 0.51).abs() < 0.005, "{f:?}");
        // The reading error is a small part of the fit's own.
        assert!(f.reading_se < 0.2 * f.slope_se, "{f:?}");
        // Its "∼17 constraints per dipole".
        let (n, _) = f.n_c(f.slope_se);
        assert!((16.0..18.0).contains(&n), "{n}");
    }
}
