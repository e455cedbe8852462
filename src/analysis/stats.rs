//! Ensemble statistics for the paper's analysis: percentile-bootstrap confidence intervals of
//! means and of ratios of means, weighted least-squares lines, the dipole packing fraction
//! (Appendix A) and the constraint count per dipole (Eq. `eq:peff`).
//!
//! The paper reports means over network–dipole realizations with 95% bootstrap confidence
//! intervals from 10,000 resamples; `mu_m / mu` is the ratio
//! `<D_far(p)> / <D_far(p = 1)>` of two independent ensembles; `n_c^d` comes from the slope of a
//! straight line through `p_eff(N_d)`.
//!
//! Every bootstrap here is deterministic: the resampling indices come from a ChaCha8 stream
//! seeded with the caller's `seed` (`rand_chacha`, portable across platforms and releases), drawn
//! as `u64` in `0..n`, so the same inputs and seed give bit-identical intervals everywhere.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use thiserror::Error;

/// Resamples used by the paper (10,000).
pub const DEFAULT_RESAMPLES: usize = 10_000;

/// Confidence level used by the paper (95%).
pub const DEFAULT_LEVEL: f64 = 0.95;

/// Area of the regular hexagon of side 1.5 (lattice units) given to each dipole in Appendix A:
/// `3 sqrt(3) / 2 * 1.5^2 = 5.84567...` (the figure caption prints 5.84567).
pub(crate) const DIPOLE_HEXAGON_AREA: f64 = 5.845_671_475_544_961;

/// Errors of the statistics routines; each names the offending input.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum StatsError {
    /// No values to work with.
    #[error("{what}: no values")]
    Empty {
        /// Which input was empty.
        what: &'static str,
    },
    /// A value is NaN or infinite.
    #[error("{what}[{index}] = {value} is not finite")]
    NonFinite {
        /// Which input.
        what: &'static str,
        /// Index of the value.
        index: usize,
        /// The value.
        value: f64,
    },
    /// The confidence level is not in (0, 1).
    #[error("confidence level {0} is not in (0, 1)")]
    InvalidLevel(f64),
    /// Zero bootstrap resamples were asked for.
    #[error("bootstrap needs at least one resample")]
    ZeroResamples,
    /// Inputs that must have equal lengths do not.
    #[error("lengths differ: x has {x}, y has {y}, sigma has {sigma}")]
    LengthMismatch {
        /// Length of `x`.
        x: usize,
        /// Length of `y`.
        y: usize,
        /// Length of `sigma`.
        sigma: usize,
    },
    /// A standard deviation is zero or negative.
    #[error("sigma[{index}] = {value} must be > 0")]
    NonPositiveSigma {
        /// Index of the value.
        index: usize,
        /// The value.
        value: f64,
    },
    /// A line fit needs at least two points.
    #[error("a line fit needs at least 2 points, got {0}")]
    TooFewPoints(usize),
    /// All `x` are equal: the slope is undetermined.
    #[error("all x values are equal ({0}); the slope is undetermined")]
    DegenerateX(f64),
    /// A mean in a denominator is zero.
    #[error("denominator mean is zero (in the {0})")]
    ZeroDenominator(&'static str),
}

/// A percentile-bootstrap confidence interval of a mean.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ci {
    /// Sample mean (the point estimate).
    pub mean: f64,
    /// Lower end: the `(1 - level) / 2` quantile of the bootstrap means.
    pub lo: f64,
    /// Upper end: the `(1 + level) / 2` quantile of the bootstrap means.
    pub hi: f64,
    /// Number of values.
    pub n: usize,
    /// Confidence level, e.g. 0.95.
    pub level: f64,
    /// Bootstrap resamples used.
    pub resamples: usize,
}

impl Ci {
    /// Half the width, `(hi - lo) / 2`.
    #[must_use]
    pub fn half_width(&self) -> f64 {
        0.5 * (self.hi - self.lo)
    }

    /// The standard deviation a normal sampling distribution with this interval would have:
    /// `half_width / z`, `z = Phi^-1((1 + level) / 2)` (1.95996 for 95%). Use it as `sigma` in
    /// [`weighted_linear_fit`] when the absolute standard errors matter; the scaled standard
    /// errors and the fitted line itself do not depend on this common factor.
    #[must_use]
    pub fn sigma_equivalent(&self) -> f64 {
        self.half_width() / normal_quantile(0.5 * (1.0 + self.level))
    }

    /// Whether `x` lies in `[lo, hi]`.
    #[must_use]
    pub fn contains(&self, x: f64) -> bool {
        self.lo <= x && x <= self.hi
    }
}

/// A percentile-bootstrap confidence interval of a ratio of two independent means.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RatioCi {
    /// `mean(numerator) / mean(denominator)`.
    pub ratio: f64,
    /// Lower end of the interval.
    pub lo: f64,
    /// Upper end of the interval.
    pub hi: f64,
    /// Values in the numerator sample.
    pub n_num: usize,
    /// Values in the denominator sample.
    pub n_den: usize,
    /// Confidence level.
    pub level: f64,
    /// Bootstrap resamples used.
    pub resamples: usize,
}

fn check_values(what: &'static str, values: &[f64]) -> Result<(), StatsError> {
    if values.is_empty() {
        return Err(StatsError::Empty { what });
    }
    match values.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(StatsError::NonFinite {
            what,
            index,
            value: values[index],
        }),
        None => Ok(()),
    }
}

fn check_bootstrap(resamples: usize, level: f64) -> Result<(), StatsError> {
    if resamples == 0 {
        return Err(StatsError::ZeroResamples);
    }
    if !(level > 0.0 && level < 1.0) {
        return Err(StatsError::InvalidLevel(level));
    }
    Ok(())
}

/// Arithmetic mean (no checks; callers check for empty input).
fn mean(values: &[f64]) -> f64 {
    values.iter().sum::<f64>() / values.len() as f64
}

/// Mean of one bootstrap resample of `values` (`values.len()` draws with replacement).
fn resample_mean(values: &[f64], rng: &mut ChaCha8Rng) -> f64 {
    let n = values.len() as u64;
    let mut s = 0.0;
    for _ in 0..n {
        // Draws are u64 so that the stream is the same on 32- and 64-bit targets.
        s += values[rng.random_range(0..n) as usize];
    }
    s / n as f64
}

/// Quantile `q` in `[0, 1]` of sorted data, linear between order statistics (Hyndman–Fan
/// type 7, the default of R and NumPy).
fn quantile_sorted(sorted: &[f64], q: f64) -> f64 {
    let h = (sorted.len() - 1) as f64 * q;
    let k = h.floor() as usize;
    if k + 1 >= sorted.len() {
        return sorted[sorted.len() - 1];
    }
    let frac = h - k as f64;
    if frac == 0.0 {
        sorted[k]
    } else {
        sorted[k] + frac * (sorted[k + 1] - sorted[k])
    }
}

fn percentile_interval(mut stats: Vec<f64>, level: f64) -> (f64, f64) {
    stats.sort_by(f64::total_cmp);
    let alpha = 0.5 * (1.0 - level);
    (
        quantile_sorted(&stats, alpha),
        quantile_sorted(&stats, 1.0 - alpha),
    )
}

/// Percentile-bootstrap confidence interval of the mean of `values`.
///
/// Draws `resamples` resamples of size `n` with replacement from a ChaCha8 stream seeded by
/// `seed`, takes each one's mean, and returns the `(1 - level)/2` and `(1 + level)/2` quantiles
/// of those means (type-7 interpolation). Deterministic in `(values, resamples, level, seed)`.
/// A single value, or all values equal, gives `lo = mean = hi`. The interval is widened, if
/// need be, to contain the sample mean (so error bars always enclose their point); for means of
/// realistic samples the percentile interval already does.
///
/// # Errors
/// [`StatsError::Empty`] for no values (callers typically skip that point),
/// [`StatsError::NonFinite`] for NaN or infinite values, [`StatsError::InvalidLevel`],
/// [`StatsError::ZeroResamples`].
pub fn bootstrap_mean_ci(
    values: &[f64],
    resamples: usize,
    level: f64,
    seed: u64,
) -> Result<Ci, StatsError> {
    check_values("values", values)?;
    check_bootstrap(resamples, level)?;
    let m = mean(values);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let means: Vec<f64> = (0..resamples)
        .map(|_| resample_mean(values, &mut rng))
        .collect();
    let (lo, hi) = percentile_interval(means, level);
    Ok(Ci {
        mean: m,
        lo: lo.min(m),
        hi: hi.max(m),
        n: values.len(),
        level,
        resamples,
    })
}

/// Percentile-bootstrap confidence interval of `mean(num) / mean(den)` for two independent
/// samples, e.g. `mu_m / mu = <D_far(p)> / <D_far(p = 1)>` (paper, Eq. for `mu_m^sim`).
///
/// Each resample draws `num.len()` values from `num` and `den.len()` from `den`, independently,
/// from one ChaCha8 stream seeded by `seed`.
///
/// # Errors
/// As [`bootstrap_mean_ci`] for either sample; [`StatsError::ZeroDenominator`] if the mean of
/// `den`, or of any of its resamples, is zero.
pub fn bootstrap_ratio_ci(
    num: &[f64],
    den: &[f64],
    resamples: usize,
    level: f64,
    seed: u64,
) -> Result<RatioCi, StatsError> {
    check_ratio_inputs(num, den, resamples, level)?;
    let dm = mean(den);
    if dm == 0.0 {
        return Err(StatsError::ZeroDenominator("sample"));
    }
    let ratio = mean(num) / dm;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut ratios = Vec::with_capacity(resamples);
    for _ in 0..resamples {
        let a = resample_mean(num, &mut rng);
        let b = resample_mean(den, &mut rng);
        if b == 0.0 {
            return Err(StatsError::ZeroDenominator("bootstrap resamples"));
        }
        ratios.push(a / b);
    }
    Ok(ratio_ci(ratio, ratios, level, num.len(), den.len()))
}

/// The argument checks of both ratio bootstraps.
fn check_ratio_inputs(
    num: &[f64],
    den: &[f64],
    resamples: usize,
    level: f64,
) -> Result<(), StatsError> {
    check_values("numerator", num)?;
    check_values("denominator", den)?;
    check_bootstrap(resamples, level)
}

/// The percentile interval of bootstrap `ratios` around the point estimate `ratio`.
fn ratio_ci(ratio: f64, ratios: Vec<f64>, level: f64, n_num: usize, n_den: usize) -> RatioCi {
    let resamples = ratios.len();
    let (lo, hi) = percentile_interval(ratios, level);
    RatioCi {
        ratio,
        lo: lo.min(ratio),
        hi: hi.max(ratio),
        n_num,
        n_den,
        level,
        resamples,
    }
}

/// Percentile-bootstrap confidence interval of `sum(num) / sum(den)` for paired samples
/// (`num[i]` and `den[i]` measured on the same realization, e.g. one rule against another on
/// identical networks): each resample draws realization indices with replacement and keeps the
/// pairs together, so the realization-to-realization scatter that both share cancels.
///
/// # Errors
/// As [`bootstrap_mean_ci`] for either sample; [`StatsError::ZeroDenominator`] if a sum of `den`
/// is zero; [`StatsError::LengthMismatch`] if the samples differ in length.
pub(crate) fn paired_ratio_ci(
    num: &[f64],
    den: &[f64],
    resamples: usize,
    level: f64,
    seed: u64,
) -> Result<RatioCi, StatsError> {
    check_ratio_inputs(num, den, resamples, level)?;
    if num.len() != den.len() {
        return Err(StatsError::LengthMismatch {
            x: num.len(),
            y: den.len(),
            sigma: den.len(),
        });
    }
    let dm: f64 = den.iter().sum();
    if dm == 0.0 {
        return Err(StatsError::ZeroDenominator("sample"));
    }
    let ratio = num.iter().sum::<f64>() / dm;
    let n = num.len() as u64;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut ratios = Vec::with_capacity(resamples);
    for _ in 0..resamples {
        let (mut a, mut b) = (0.0, 0.0);
        for _ in 0..n {
            let i = rng.random_range(0..n) as usize;
            a += num[i];
            b += den[i];
        }
        if b == 0.0 {
            return Err(StatsError::ZeroDenominator("bootstrap resamples"));
        }
        ratios.push(a / b);
    }
    Ok(ratio_ci(ratio, ratios, level, num.len(), den.len()))
}

/// A weighted least-squares straight line `y = intercept + slope x`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fit {
    /// Slope.
    pub slope: f64,
    /// Intercept (value at `x = 0`).
    pub intercept: f64,
    /// Standard error of the slope taking `sigma` as the true standard deviations:
    /// `sqrt(1 / sum w (x - xbar)^2)`, `w = 1 / sigma^2`.
    pub slope_se: f64,
    /// Standard error of the intercept, same convention: `sqrt(1/S + xbar^2 / Sxx)`.
    pub intercept_se: f64,
    /// `slope_se * sqrt(chi2 / dof)`: the error when `sigma` is known only up to a common
    /// factor (NumPy `polyfit(..., cov=True)`, SciPy `curve_fit` default). `None` for `dof = 0`.
    /// Zero for points exactly on a line.
    pub slope_se_scaled: Option<f64>,
    /// `intercept_se * sqrt(chi2 / dof)`; `None` for `dof = 0`.
    pub intercept_se_scaled: Option<f64>,
    /// Covariance of slope and intercept (absolute-sigma convention): `-xbar / Sxx`.
    pub covariance: f64,
    /// `sum w (y - intercept - slope x)^2`.
    pub chi2: f64,
    /// Degrees of freedom, `n - 2`.
    pub dof: usize,
}

impl Fit {
    /// The line at `x`.
    #[must_use]
    pub fn predict(&self, x: f64) -> f64 {
        self.intercept + self.slope * x
    }

    /// `chi2 / dof`; `None` for `dof = 0`.
    #[must_use]
    pub(crate) fn reduced_chi2(&self) -> Option<f64> {
        (self.dof > 0).then(|| self.chi2 / self.dof as f64)
    }
}

/// Weighted least-squares line through `(x_i, y_i)` with standard deviations `sigma_i`
/// (weights `1 / sigma_i^2`). With bootstrap intervals, take `sigma` from the half-widths
/// ([`Ci::half_width`]) or, for absolute standard errors, [`Ci::sigma_equivalent`].
///
/// Computed about the weighted mean `xbar = sum w x / S` for numerical stability:
/// `slope = sum w (x - xbar)(y - ybar) / Sxx`, `Sxx = sum w (x - xbar)^2`,
/// `intercept = ybar - slope xbar`.
///
/// # Errors
/// [`StatsError::LengthMismatch`], [`StatsError::TooFewPoints`] (fewer than 2),
/// [`StatsError::NonFinite`], [`StatsError::NonPositiveSigma`], [`StatsError::DegenerateX`].
pub fn weighted_linear_fit(x: &[f64], y: &[f64], sigma: &[f64]) -> Result<Fit, StatsError> {
    if x.len() != y.len() || x.len() != sigma.len() {
        return Err(StatsError::LengthMismatch {
            x: x.len(),
            y: y.len(),
            sigma: sigma.len(),
        });
    }
    let n = x.len();
    if n < 2 {
        return Err(StatsError::TooFewPoints(n));
    }
    check_values("x", x)?;
    check_values("y", y)?;
    check_values("sigma", sigma)?;
    if let Some(index) = sigma.iter().position(|&s| s <= 0.0) {
        return Err(StatsError::NonPositiveSigma {
            index,
            value: sigma[index],
        });
    }
    let w: Vec<f64> = sigma.iter().map(|s| 1.0 / (s * s)).collect();
    let s: f64 = w.iter().sum();
    let xbar = w.iter().zip(x).map(|(w, x)| w * x).sum::<f64>() / s;
    let ybar = w.iter().zip(y).map(|(w, y)| w * y).sum::<f64>() / s;
    let mut sxx = 0.0;
    let mut sxy = 0.0;
    for i in 0..n {
        let dx = x[i] - xbar;
        sxx += w[i] * dx * dx;
        sxy += w[i] * dx * (y[i] - ybar);
    }
    if sxx <= 0.0 || !x.iter().any(|&v| v != x[0]) {
        return Err(StatsError::DegenerateX(x[0]));
    }
    let slope = sxy / sxx;
    let intercept = ybar - slope * xbar;
    let chi2: f64 = (0..n)
        .map(|i| {
            let r = y[i] - intercept - slope * x[i];
            w[i] * r * r
        })
        .sum();
    let dof = n - 2;
    let slope_se = (1.0 / sxx).sqrt();
    let intercept_se = (1.0 / s + xbar * xbar / sxx).sqrt();
    let scale = (dof > 0).then(|| (chi2 / dof as f64).sqrt());
    Ok(Fit {
        slope,
        intercept,
        slope_se,
        intercept_se,
        slope_se_scaled: scale.map(|c| c * slope_se),
        intercept_se_scaled: scale.map(|c| c * intercept_se),
        covariance: -xbar / sxx,
        chi2,
        dof,
    })
}

/// Dipole packing fraction `phi_d` of Appendix A:
/// `phi_d = N_d * (3 sqrt(3) / 2) 1.5^2 / (pi R_1^2)`.
///
/// Each dipole is given the area of a regular hexagon of side 1.5 ([`DIPOLE_HEXAGON_AREA`]); the
/// appendix text divides the total dipole area "by the total area of the inner region
/// (`pi R_1^2`)", which is the choice made here (the figure caption only says "area density").
/// `r1` is the radius of the region where dipoles are placed, in lattice units (12 or 24).
/// Returns `NaN` for `r1 <= 0`.
#[must_use]
pub fn packing_fraction(nd: usize, r1: f64) -> f64 {
    if r1.is_nan() || r1 <= 0.0 {
        return f64::NAN;
    }
    nd as f64 * DIPOLE_HEXAGON_AREA / (std::f64::consts::PI * r1 * r1)
}

/// Constraints per dipole from the slope of `p_eff` against `N_d` (paper, Eq. `eq:peff`):
/// `p_eff = p + n_c^d N_d / (3 N)`, so `n_c^d = 3 N dp_eff/dN_d`, with standard error
/// `3 N se(slope)`. `n_nodes` is the total node count `N` of the network (2347 for `R_2 = 25`,
/// 9271 for `R_2 = 50`). The paper's slope 2.44e-3 at `N = 2347` gives 17.2.
#[must_use]
pub fn constraints_per_dipole(slope_dpeff_dnd: f64, slope_se: f64, n_nodes: usize) -> (f64, f64) {
    let k = 3.0 * n_nodes as f64;
    (k * slope_dpeff_dnd, k * slope_se)
}

/// Standard normal quantile `Phi^-1(q)` for `q` in (0, 1): Acklam's rational approximation
/// (relative error below 1.2e-9). `NaN` outside (0, 1).
#[must_use]
pub(crate) fn normal_quantile(q: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    if !(q > 0.0 && q < 1.0) {
        return f64::NAN;
    }
    let tail = |t: f64| {
        let u = (-2.0 * t.ln()).sqrt();
        (((((C[0] * u + C[1]) * u + C[2]) * u + C[3]) * u + C[4]) * u + C[5])
            / ((((D[0] * u + D[1]) * u + D[2]) * u + D[3]) * u + 1.0)
    };
    const Q_LOW: f64 = 0.024_25;
    if q < Q_LOW {
        tail(q)
    } else if q > 1.0 - Q_LOW {
        -tail(1.0 - q)
    } else {
        let u = q - 0.5;
        let r = u * u;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * u
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantile_type7_matches_hand_values() {
        let s = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(quantile_sorted(&s, 0.0), 1.0);
        assert_eq!(quantile_sorted(&s, 1.0), 4.0);
        assert!((quantile_sorted(&s, 0.5) - 2.5).abs() < 1e-15);
        assert!((quantile_sorted(&s, 0.25) - 1.75).abs() < 1e-15);
    }

    #[test]
    fn normal_quantile_known_values() {
        assert!((normal_quantile(0.975) - 1.959_963_984_540_054).abs() < 1e-8);
        assert!((normal_quantile(0.5)).abs() < 1e-15);
        assert!((normal_quantile(0.001) + 3.090_232_306_167_813_5).abs() < 1e-8);
        assert!(normal_quantile(0.0).is_nan() && normal_quantile(1.0).is_nan());
    }

    #[test]
    fn hexagon_area_constant_matches_formula() {
        let want = 3.0 * 3f64.sqrt() / 2.0 * 1.5 * 1.5;
        assert!((DIPOLE_HEXAGON_AREA - want).abs() < 1e-14);
    }
}
