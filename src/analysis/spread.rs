//! Estimates that combine several measurements, on plain numbers: the spread of one quantity
//! across independent groups (inner networks) as a Student-t interval, the paired ratio estimate
//! of a mean (a reference mean times a ratio measured on identical realizations), and n_c^d from
//! a weighted line through p_eff(N_d) with intervals. Used by the rule ablation and the n_c^d map
//! (`report::ablation`, `report::ncdmap`) through `ensemble::paired`.

use crate::analysis::stats::{normal_quantile, weighted_linear_fit, RatioCi};

/// Student-t quantiles at 97.5 % for 1..=30 degrees of freedom (two-sided 95 %).
const T975: [f64; 30] = [
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
    2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
    2.052, 2.048, 2.045, 2.042,
];

/// The 97.5 % Student-t quantile for `dof` degrees of freedom (the normal one beyond 30);
/// `NaN` for `dof = 0`.
#[must_use]
pub fn t975(dof: usize) -> f64 {
    match dof {
        0 => f64::NAN,
        d if d <= T975.len() => T975[d - 1],
        _ => normal_quantile(0.975),
    }
}

/// One quantity measured on `n` independent groups: mean, sample standard deviation and the 95 %
/// t-interval of the mean, `mean ± t(n - 1) sd / sqrt(n)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GroupSpread {
    pub n: usize,
    pub mean: f64,
    pub sd: f64,
    pub lo: f64,
    pub hi: f64,
}

impl GroupSpread {
    /// Half the width of the interval.
    #[must_use]
    pub fn half_width(&self) -> f64 {
        0.5 * (self.hi - self.lo)
    }
}

/// The spread of `values` (one per group); `None` for fewer than two finite values (non-finite
/// ones are left out).
#[must_use]
pub fn group_spread(values: &[f64]) -> Option<GroupSpread> {
    let v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.len() < 2 {
        return None;
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let sd = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    let h = t975(v.len() - 1) * sd / n.sqrt();
    Some(GroupSpread {
        n: v.len(),
        mean,
        sd,
        lo: mean - h,
        hi: mean + h,
    })
}

/// The paired ratio estimate of a mean: the reference's mean over its whole sample, `reference`
/// = (mean, lo, hi), times the ratio of sums measured on the realizations both samples have. The
/// interval combines the relative half-widths of the two in quadrature (the lower end kept
/// above 0.1 % of the estimate).
#[must_use]
pub fn paired_estimate(reference: (f64, f64, f64), ratio: &RatioCi) -> (f64, f64, f64) {
    let (mp, lo, hi) = reference;
    let hp = (hi - lo) / (2.0 * mp);
    let hr = (ratio.hi - ratio.lo) / (2.0 * ratio.ratio);
    let h = (hp * hp + hr * hr).sqrt();
    let mean = mp * ratio.ratio;
    (mean, mean * (1.0 - h).max(1e-3), mean * (1.0 + h))
}

/// One N_d of a p_eff line: p_eff with its interval (at the confidence level of the fit).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PEffPoint {
    pub nd: usize,
    pub p_eff: f64,
    pub lo: f64,
    pub hi: f64,
}

/// The line p_eff = a + b N_d and n_c^d = 3 N b.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NcLine {
    pub n_c: f64,
    /// Standard error of n_c^d with the intervals taken as Gaussian (sigma = half-width / z).
    pub n_c_se: f64,
    pub intercept: f64,
    pub reduced_chi2: Option<f64>,
    pub n_points: usize,
}

/// n_c^d from a weighted least-squares line through `points` (sigma = half-width / z of the
/// `level` interval; points with a zero or non-finite sigma are skipped), for a network of
/// `n_domain` nodes. `None` with fewer than three usable points or a degenerate fit.
#[must_use]
pub fn nc_line(points: &[PEffPoint], n_domain: usize, level: f64) -> Option<NcLine> {
    let z = normal_quantile(0.5 * (1.0 + level));
    let (mut x, mut y, mut s) = (Vec::new(), Vec::new(), Vec::new());
    for q in points {
        let sigma = (q.hi - q.lo) / (2.0 * z);
        if sigma > 0.0 && sigma.is_finite() && q.p_eff.is_finite() {
            x.push(q.nd as f64);
            y.push(q.p_eff);
            s.push(sigma);
        }
    }
    if x.len() < 3 {
        return None;
    }
    let f = weighted_linear_fit(&x, &y, &s).ok()?;
    let k = 3.0 * n_domain as f64;
    Some(NcLine {
        n_c: k * f.slope,
        n_c_se: k * f.slope_se,
        intercept: f.intercept,
        reduced_chi2: f.reduced_chi2(),
        n_points: x.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_of_three_uses_t_with_two_degrees_of_freedom() {
        let s = group_spread(&[3.0, 4.0, 5.0]).unwrap();
        assert!((s.mean - 4.0).abs() < 1e-12 && (s.sd - 1.0).abs() < 1e-12);
        assert!((s.half_width() - 4.303 / 3f64.sqrt()).abs() < 1e-9);
        assert!(group_spread(&[1.0, f64::NAN]).is_none());
        assert!(t975(0).is_nan() && (t975(100) - 1.96).abs() < 1e-3);
    }

    #[test]
    fn nc_line_recovers_a_known_slope() {
        let pts: Vec<PEffPoint> = [1usize, 10, 20, 30]
            .iter()
            .map(|&nd| {
                let y = 0.55 + 1e-3 * nd as f64;
                PEffPoint {
                    nd,
                    p_eff: y,
                    lo: y - 1e-3,
                    hi: y + 1e-3,
                }
            })
            .collect();
        let l = nc_line(&pts, 1000, 0.95).unwrap();
        assert!((l.n_c - 3.0).abs() < 1e-9, "{}", l.n_c);
        assert!((l.intercept - 0.55).abs() < 1e-12);
        assert!(nc_line(&pts[..2], 1000, 0.95).is_none());
    }
}
