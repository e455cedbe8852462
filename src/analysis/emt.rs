//! Effective-medium theory (EMT) for the bond-diluted triangular lattice with fiber bending, and
//! the inverse map from a measured stiffness ratio `mu_m / mu` to an effective bond probability
//! `p_eff`.
//!
//! # What this is, and what it is not
//!
//! The paper (section "Constraints applied by force dipoles", Eq. `eq:peff`)
//! maps `mu_m / mu = <D_far(p)> / <D_far(p = 1)>` to `p_eff` through an EMT curve `G(p)` of
//! passive networks taken from the literature (Das, MacKintosh and Levine), then fits
//! `p_eff = p + n_c^d N_d / (3 N)`. The paper does not write that EMT out. [`Emt`] implements the
//! self-consistent EMT written out below: it is a **reconstruction** in the
//! Das–MacKintosh–Levine spirit, not a transcription of the cited papers. It reproduces the known
//! facts (central-force limit with threshold 2/3, a bending-rigid phase down to
//! `p_b = (sqrt(33) - 3) / 6 = 0.4574`, `mu_m ∝ kappa` in the bending regime,
//! `mu_m ∝ kappa^(1/2)` at `p = 2/3`), but its numbers need not match the published curves.
//! Users who want the authors' curve can supply it as a table ([`GTable`], CSV `p,mu_ratio`);
//! both implement [`StiffnessCurve`].
//!
//! # Units and notation
//!
//! Bond length `l0 = 1`; spring constant `mu`; hinge constant `kappa`;
//! `kappa_tilde = kappa / (mu l0^2)` (dimensionless). The 2D shear modulus of the effective medium
//! is `G = (sqrt(3) / 4) mu_m / l0`, so `G / G_affine = mu_m / mu`: every "ratio" in this module
//! is `mu_m / mu`, dimensionless.
//!
//! # The effective medium
//!
//! Bond directions `e_1 = (1, 0)`, `e_2 = (1/2, sqrt(3)/2)`, `e_3 = e_2 - e_1`; `f_n` is `e_n`
//! rotated by +90 degrees. With `theta_n = q . e_n` and `s_n = 2 (1 - cos theta_n)`:
//!
//! * `A(q) = sum_n s_n e_n e_n^T`, `B(q) = sum_n s_n^2 f_n f_n^T`,
//! * `D(q) = mu_m A + kappa_m B = mu_m M(q)`, `M = A + r B`, `r = kappa_m / mu_m`,
//! * `a*(r) = (1/3) sum_n < s_n e_n^T M^-1 e_n > = (1/3) < tr(M^-1 A) >`,
//! * `b*(r) = (r/3) sum_n < s_n^2 f_n^T M^-1 f_n > = (r/3) < tr(M^-1 B) >`,
//! * sum rule `a* + b* = 2/3` (the two are computed independently, so it is a real check).
//!
//! `< . >` is the Brillouin-zone average: `theta_1, theta_2` over `[-pi, pi)^2` with weight
//! `1 / (2 pi)^2`, `theta_3 = theta_2 - theta_1`.
//!
//! Self-consistency: `mu_m / mu = (p - a*) / (1 - a*)` and
//! `kappa_m / kappa = (p^2 - b*) / (1 - b*)` (a hinge needs both its bonds, probability `p^2`).
//! Eliminating the moduli gives one equation in `r`,
//! `F(r) = r (p - a*)(1 - b*) - kappa_tilde (p^2 - b*)(1 - a*) = 0`, solved here by Brent's method
//! on `ln r` in `[1e-14, 1e10]` (on the sign-preserving, bounded `F / (r + kappa_tilde)`).
//!
//! # Quadrature
//!
//! The integrand is bounded but direction-dependent at `q = 0`. Gauss–Legendre nodes `t` on
//! `[-1, 1]` (computed here by Newton's method on the Legendre polynomials) are clustered there
//! by `theta = pi sign(t) |t|^3`, Jacobian `3 pi t^2`. The integrand is even in `q`, so only
//! `t_1 > 0` is stored, with doubled weight. [`Emt::new`] precomputes `A` and `B` at every node
//! once; each evaluation of `a*, b*` is then one pass over the stored nodes.
//!
//! Length: the theory is written out in this doc (about 50 lines), then the lattice sums, the
//! self-consistency solve, the inverse map and their tests; the derivation and the code that
//! follows it stay side by side.

use std::f64::consts::PI;

use thiserror::Error;

/// `sqrt(3) / 2`, the `y` component of `e_2` and `e_3`.
const HALF_SQRT_3: f64 = 0.866_025_403_784_438_6;

/// The three bond directions `e_1, e_2, e_3` of the triangular lattice (unit length).
pub(crate) const BOND_DIRECTIONS: [[f64; 2]; 3] =
    [[1.0, 0.0], [0.5, HALF_SQRT_3], [-0.5, HALF_SQRT_3]];

/// Rigidity threshold of this EMT, `p_b = (sqrt(33) - 3) / 6`: the root of `p + p^2 = 2/3`.
/// Below it both moduli vanish.
pub const P_BENDING_THRESHOLD: f64 = 0.457_427_107_756_338_1;

/// Central-force (Maxwell / isostatic) threshold of the triangular lattice, `p_CF = 2/3`.
pub const P_CENTRAL_FORCE: f64 = 2.0 / 3.0;

/// Bracket of the self-consistent `r = kappa_m / mu_m` (`[1e-14, 1e10]`).
pub(crate) const R_BRACKET: (f64, f64) = (1e-14, 1e10);

/// Errors of the EMT and of user-supplied stiffness curves.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum EmtError {
    /// The measured ratio cannot be produced by the curve at this `kappa_tilde`.
    #[error(
        "stiffness ratio mu_m/mu = {ratio:e} is outside the range ({min:e}, {max:e}] this curve \
         reaches at kappa_tilde = {kappa_tilde:e}"
    )]
    RatioOutOfRange {
        /// The ratio asked for.
        ratio: f64,
        /// Smallest ratio the curve reaches (excluded for [`Emt`], where it is 0 at `p_b`).
        min: f64,
        /// Largest ratio the curve reaches.
        max: f64,
        /// The `kappa_tilde` of the request.
        kappa_tilde: f64,
    },
    /// An argument is not finite or outside its domain.
    #[error("invalid {name} = {value}: {reason}")]
    InvalidArgument {
        /// Name of the argument.
        name: &'static str,
        /// Its value.
        value: f64,
        /// What was expected.
        reason: &'static str,
    },
    /// A line of a `p,mu_ratio` table could not be used.
    #[error("stiffness table, line {line}: {message} (line was {text:?})")]
    Table {
        /// 1-based line number in the CSV text.
        line: usize,
        /// What is wrong with it.
        message: String,
        /// The line as read.
        text: String,
    },
    /// The table as a whole is unusable (too few rows).
    #[error("stiffness table: {0}")]
    TableShape(String),
    /// A table made for one `kappa_tilde` was asked about another.
    #[error(
        "stiffness table is for kappa_tilde = {table:e}, asked for kappa_tilde = {requested:e}"
    )]
    KappaMismatch {
        /// The table's `kappa_tilde`.
        table: f64,
        /// The `kappa_tilde` asked for.
        requested: f64,
    },
}

/// A curve `mu_m / mu` as a function of bond probability `p` and `kappa_tilde`, and its inverse.
pub trait StiffnessCurve {
    /// `mu_m / mu` at bond probability `p` and `kappa_tilde = kappa / (mu l0^2)`. `NaN` where the
    /// curve is not defined (arguments outside its domain).
    fn mu_ratio(&self, p: f64, kappa_tilde: f64) -> f64;

    /// The bond probability `p_eff` at which the curve equals `ratio` (= measured `mu_m / mu`).
    ///
    /// # Errors
    /// [`EmtError::RatioOutOfRange`] when the curve never reaches `ratio`;
    /// [`EmtError::InvalidArgument`] for non-finite or negative arguments.
    fn p_eff(&self, ratio: f64, kappa_tilde: f64) -> Result<f64, EmtError>;
}

/// `p_eff` with the interval obtained by mapping the ends of a confidence interval of the ratio
/// (report `p_eff` with its propagated uncertainty). The curve is
/// increasing, so `lo <= p_eff <= hi`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PEffInterval {
    /// `p_eff` of the point estimate of the ratio.
    pub p_eff: f64,
    /// `p_eff` of the lower end of the ratio's interval.
    pub lo: f64,
    /// `p_eff` of the upper end of the ratio's interval.
    pub hi: f64,
}

/// Maps a ratio and its confidence interval `[ratio_lo, ratio_hi]` to `p_eff` and its interval.
///
/// # Errors
/// Whatever [`StiffnessCurve::p_eff`] returns for any of the three values, or
/// [`EmtError::InvalidArgument`] when `ratio_lo <= ratio <= ratio_hi` does not hold.
pub fn p_eff_interval<C: StiffnessCurve + ?Sized>(
    curve: &C,
    ratio: f64,
    ratio_lo: f64,
    ratio_hi: f64,
    kappa_tilde: f64,
) -> Result<PEffInterval, EmtError> {
    if !(ratio_lo <= ratio && ratio <= ratio_hi) {
        return Err(EmtError::InvalidArgument {
            name: "ratio",
            value: ratio,
            reason: "must lie inside its interval [ratio_lo, ratio_hi]",
        });
    }
    Ok(PEffInterval {
        p_eff: curve.p_eff(ratio, kappa_tilde)?,
        lo: curve.p_eff(ratio_lo, kappa_tilde)?,
        hi: curve.p_eff(ratio_hi, kappa_tilde)?,
    })
}

/// Gauss–Legendre nodes and weights on `[-1, 1]`, ascending, by Newton's method on `P_n`.
///
/// Exact for polynomials of degree `<= 2n - 1`; nodes are accurate to about `1e-15`.
///
/// # Panics
/// If `n == 0`.
#[must_use]
pub(crate) fn gauss_legendre(n: usize) -> (Vec<f64>, Vec<f64>) {
    assert!(n > 0, "Gauss-Legendre rule needs at least one node");
    let mut nodes = vec![0.0; n];
    let mut weights = vec![0.0; n];
    let nf = n as f64;
    for i in 0..n.div_ceil(2) {
        // Tricomi's initial guess for the i-th largest root.
        let mut x = (PI * (i as f64 + 0.75) / (nf + 0.5)).cos();
        let mut dp = 1.0;
        for _ in 0..100 {
            let (p, d) = legendre_and_derivative(n, x);
            dp = d;
            let dx = p / d;
            x -= dx;
            if dx.abs() < 1e-16 {
                break;
            }
        }
        let (_, d) = legendre_and_derivative(n, x);
        if d.is_finite() {
            dp = d;
        }
        let w = 2.0 / ((1.0 - x * x) * dp * dp);
        nodes[n - 1 - i] = x;
        weights[n - 1 - i] = w;
        nodes[i] = -x;
        weights[i] = w;
    }
    if n % 2 == 1 {
        nodes[n / 2] = 0.0;
    }
    (nodes, weights)
}

/// `(P_n(x), P_n'(x))` by the three-term recurrence.
fn legendre_and_derivative(n: usize, x: f64) -> (f64, f64) {
    let mut p0 = 1.0;
    let mut p1 = x;
    for k in 2..=n {
        let kf = k as f64;
        let p2 = ((2.0 * kf - 1.0) * x * p1 - (kf - 1.0) * p0) / kf;
        p0 = p1;
        p1 = p2;
    }
    if n == 0 {
        return (1.0, 0.0);
    }
    let d = n as f64 * (x * p1 - p0) / (x * x - 1.0);
    (p1, d)
}

/// A symmetric 2x2 matrix `[[xx, xy], [xy, yy]]`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sym2 {
    /// `(0, 0)` entry.
    pub xx: f64,
    /// `(0, 1)` = `(1, 0)` entry.
    pub xy: f64,
    /// `(1, 1)` entry.
    pub yy: f64,
}

impl Sym2 {
    fn add_outer(&mut self, c: f64, v: [f64; 2]) {
        self.xx += c * v[0] * v[0];
        self.xy += c * v[0] * v[1];
        self.yy += c * v[1] * v[1];
    }

    /// Determinant.
    #[must_use]
    pub fn det(&self) -> f64 {
        self.xx * self.yy - self.xy * self.xy
    }
}

/// `A(q)` and `B(q)` at `theta_1 = q . e_1`, `theta_2 = q . e_2` (radians).
///
/// `A = sum_n s_n e_n e_n^T`, `B = sum_n s_n^2 f_n f_n^T`, `s_n = 2 (1 - cos theta_n)`,
/// `theta_3 = theta_2 - theta_1`. The dynamical matrix is `D = mu_m A + kappa_m B`.
#[must_use]
pub(crate) fn stiffness_matrices(theta1: f64, theta2: f64) -> (Sym2, Sym2) {
    let thetas = [theta1, theta2, theta2 - theta1];
    let mut a = Sym2::default();
    let mut b = Sym2::default();
    for (e, th) in BOND_DIRECTIONS.iter().zip(thetas) {
        // 2 (1 - cos t) = 4 sin^2(t / 2), free of cancellation at small t.
        let h = (0.5 * th).sin();
        let s = 4.0 * h * h;
        let f = [-e[1], e[0]];
        a.add_outer(s, *e);
        b.add_outer(s * s, f);
    }
    (a, b)
}

/// Dynamical matrix `D(q) = mu_m A(q) + kappa_m B(q)`, in units of `mu / l0`.
#[must_use]
pub fn dynamical_matrix(theta1: f64, theta2: f64, mu_m: f64, kappa_m: f64) -> Sym2 {
    let (a, b) = stiffness_matrices(theta1, theta2);
    Sym2 {
        xx: mu_m * a.xx + kappa_m * b.xx,
        xy: mu_m * a.xy + kappa_m * b.xy,
        yy: mu_m * a.yy + kappa_m * b.yy,
    }
}

/// One stored quadrature node: weight (Jacobian and `1/(2 pi)^2` included) and `A`, `B` there.
#[derive(Debug, Clone, Copy)]
struct Node {
    w: f64,
    a: Sym2,
    b: Sym2,
}

/// Brillouin-zone averages at one `r = kappa_m / mu_m`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Averages {
    /// `a*(r)`: decreases from 2/3 at `r = 0` to 0 as `r -> inf`.
    pub a_star: f64,
    /// `b*(r)`: `2/3 - a*(r)` up to quadrature error.
    pub b_star: f64,
}

/// The self-consistent state of the effective medium at `(p, kappa_tilde)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EmtState {
    /// `r = kappa_m / mu_m` (units of `l0^2`).
    pub r: f64,
    /// `mu_m / mu`.
    pub mu_ratio: f64,
    /// `kappa_m / kappa`.
    pub kappa_ratio: f64,
    /// `a*(r)` at the solution.
    pub a_star: f64,
    /// `b*(r)` at the solution.
    pub b_star: f64,
}

/// The EMT of the module docs with its quadrature nodes precomputed (see the module docs).
///
/// Cheap to share (`&Emt` is `Sync`); build it once and reuse it.
#[derive(Debug, Clone)]
pub struct Emt {
    nodes_per_axis: usize,
    nodes: Vec<Node>,
}

impl Default for Emt {
    fn default() -> Self {
        Self::new(Self::DEFAULT_NODES_PER_AXIS)
    }
}

impl Emt {
    /// Default Gauss–Legendre nodes per axis (8192 stored nodes). Against a 1200-node
    /// reference: `a*`, `b*` to about `1e-9` relative for `r <= 100` and `1e-6` at `r = 1e3`;
    /// `mu_m / mu` to `1e-10` relative for `p` in `(p_b, 1]`, `kappa_tilde` in `[1e-7, 1e-2]`,
    /// where the self-consistent `r` stays below 0.2. About 0.5 ms per [`Emt::mu_ratio`] and
    /// 20 ms per [`Emt::p_eff`] on one core (timed in `tests/emt_stats.rs`).
    pub(crate) const DEFAULT_NODES_PER_AXIS: usize = 128;

    /// Tolerance of the root in `ln r` and of the bisection in `p`.
    const LN_R_TOL: f64 = 1e-12;
    const P_TOL: f64 = 1e-12;

    /// Builds the quadrature with `nodes_per_axis` Gauss–Legendre nodes on each of the two axes
    /// (`nodes_per_axis^2 / 2` stored nodes).
    ///
    /// # Panics
    /// If `nodes_per_axis < 2`.
    #[must_use]
    pub fn new(nodes_per_axis: usize) -> Self {
        assert!(
            nodes_per_axis >= 2,
            "EMT quadrature needs at least 2 nodes per axis"
        );
        let (t, w) = gauss_legendre(nodes_per_axis);
        // theta = pi sign(t) |t|^3, d theta = 3 pi t^2 dt; weight 1/(2 pi) per axis.
        let theta: Vec<f64> = t.iter().map(|&ti| PI * ti * ti * ti).collect();
        let jw: Vec<f64> = t
            .iter()
            .zip(&w)
            .map(|(&ti, &wi)| wi * 3.0 * PI * ti * ti / (2.0 * PI))
            .collect();
        let mut nodes = Vec::with_capacity(nodes_per_axis * nodes_per_axis / 2);
        for i in 0..nodes_per_axis {
            // Even integrand: keep theta_1 > 0 and double the weight.
            if t[i] <= 0.0 {
                continue;
            }
            for j in 0..nodes_per_axis {
                let wij = 2.0 * jw[i] * jw[j];
                if wij == 0.0 {
                    continue;
                }
                let (a, b) = stiffness_matrices(theta[i], theta[j]);
                nodes.push(Node { w: wij, a, b });
            }
        }
        Self {
            nodes_per_axis,
            nodes,
        }
    }

    /// Gauss–Legendre nodes per axis.
    #[must_use]
    pub fn nodes_per_axis(&self) -> usize {
        self.nodes_per_axis
    }

    /// Sum of the stored quadrature weights; 1 up to rounding (the BZ measure is normalised).
    #[must_use]
    pub fn total_weight(&self) -> f64 {
        self.nodes.iter().map(|n| n.w).sum()
    }

    /// `a*(r)` and `b*(r)`, computed independently.
    ///
    /// # Panics
    /// If `r` is negative or not finite.
    #[must_use]
    pub fn averages(&self, r: f64) -> Averages {
        assert!(
            r.is_finite() && r >= 0.0,
            "r = kappa_m/mu_m must be >= 0, got {r}"
        );
        let mut sa = 0.0;
        let mut sb = 0.0;
        for n in &self.nodes {
            let mxx = n.a.xx + r * n.b.xx;
            let mxy = n.a.xy + r * n.b.xy;
            let myy = n.a.yy + r * n.b.yy;
            let inv_det = 1.0 / (mxx * myy - mxy * mxy);
            // tr(M^-1 X) = (myy xx - 2 mxy xy + mxx yy) / det for symmetric X.
            let ta = myy * n.a.xx - 2.0 * mxy * n.a.xy + mxx * n.a.yy;
            let tb = myy * n.b.xx - 2.0 * mxy * n.b.xy + mxx * n.b.yy;
            sa += n.w * ta * inv_det;
            sb += n.w * tb * inv_det;
        }
        Averages {
            a_star: sa / 3.0,
            b_star: r * sb / 3.0,
        }
    }

    /// `a*(r)`; see [`Emt::averages`].
    #[must_use]
    pub fn a_star(&self, r: f64) -> f64 {
        self.averages(r).a_star
    }

    /// `b*(r)`; see [`Emt::averages`].
    #[must_use]
    pub fn b_star(&self, r: f64) -> f64 {
        self.averages(r).b_star
    }

    /// Solves the self-consistency at bond probability `p` in `[0, 1]` and `kappa_tilde >= 0`.
    ///
    /// Returns `None` at or below the threshold (`p <= p_b` for `kappa_tilde > 0`,
    /// `p <= 2/3` for `kappa_tilde = 0`), where the network is floppy and `mu_m = 0`.
    /// `kappa_tilde = 0` is the central-force EMT, `mu_m / mu = 3 p - 2`, `r = 0`.
    ///
    /// # Errors
    /// [`EmtError::InvalidArgument`] for `p` outside `[0, 1]` or `kappa_tilde` negative or not
    /// finite.
    pub fn solve(&self, p: f64, kappa_tilde: f64) -> Result<Option<EmtState>, EmtError> {
        check_p(p)?;
        check_kappa(kappa_tilde)?;
        if kappa_tilde == 0.0 {
            if p <= P_CENTRAL_FORCE {
                return Ok(None);
            }
            let mu = (p - P_CENTRAL_FORCE) / (1.0 - P_CENTRAL_FORCE);
            return Ok(Some(EmtState {
                r: 0.0,
                mu_ratio: mu,
                kappa_ratio: p * p,
                a_star: P_CENTRAL_FORCE,
                b_star: 0.0,
            }));
        }
        if p <= P_BENDING_THRESHOLD {
            return Ok(None);
        }
        if p == 1.0 {
            // Both self-consistency equations give ratio 1 exactly, so r = kappa_tilde.
            let av = self.averages(kappa_tilde);
            return Ok(Some(EmtState {
                r: kappa_tilde,
                mu_ratio: 1.0,
                kappa_ratio: 1.0,
                a_star: av.a_star,
                b_star: av.b_star,
            }));
        }
        let k = kappa_tilde;
        let g = |x: f64| {
            let r = x.exp();
            let av = self.averages(r);
            let f = r * (p - av.a_star) * (1.0 - av.b_star)
                - k * (p * p - av.b_star) * (1.0 - av.a_star);
            f / (r + k)
        };
        let (lo, hi) = (R_BRACKET.0.ln(), R_BRACKET.1.ln());
        let x = brent(g, lo, hi, Self::LN_R_TOL).ok_or(EmtError::InvalidArgument {
            name: "kappa_tilde",
            value: kappa_tilde,
            reason: "no self-consistent r = kappa_m/mu_m in [1e-14, 1e10]",
        })?;
        let r = x.exp();
        let av = self.averages(r);
        let num_mu = p - av.a_star;
        let num_kappa = p * p - av.b_star;
        let kappa_ratio = num_kappa / (1.0 - av.b_star);
        // At the root both expressions agree; use the one whose numerator does not cancel.
        // In the bending regime a* ~ p, and mu_m/mu = kappa_tilde (kappa_m/kappa) / r is the
        // well-conditioned form (mu_m proportional to kappa there).
        let mu_ratio = if num_mu.abs() >= num_kappa.abs() {
            num_mu / (1.0 - av.a_star)
        } else {
            k * kappa_ratio / r
        };
        if mu_ratio <= 0.0 || kappa_ratio <= 0.0 {
            return Ok(None);
        }
        Ok(Some(EmtState {
            r,
            mu_ratio,
            kappa_ratio,
            a_star: av.a_star,
            b_star: av.b_star,
        }))
    }

    /// `mu_m / mu` at `(p, kappa_tilde)`: 0 at or below the threshold, `NaN` for arguments
    /// outside the domain (see [`Emt::solve`]).
    #[must_use]
    pub fn mu_ratio(&self, p: f64, kappa_tilde: f64) -> f64 {
        match self.solve(p, kappa_tilde) {
            Ok(Some(s)) => s.mu_ratio,
            Ok(None) => 0.0,
            Err(_) => f64::NAN,
        }
    }

    /// Inverse of [`Emt::mu_ratio`] in `p` at fixed `kappa_tilde`, by bisection on
    /// `p` in `(p_b, 1]` (`(2/3, 1]` for `kappa_tilde = 0`), to `1e-12` in `p`.
    ///
    /// # Errors
    /// [`EmtError::RatioOutOfRange`] unless `0 < ratio <= 1`; [`EmtError::InvalidArgument`] for a
    /// non-finite ratio or a bad `kappa_tilde`.
    pub fn p_eff(&self, ratio: f64, kappa_tilde: f64) -> Result<f64, EmtError> {
        check_kappa(kappa_tilde)?;
        if !ratio.is_finite() {
            return Err(EmtError::InvalidArgument {
                name: "ratio",
                value: ratio,
                reason: "must be finite",
            });
        }
        if !(ratio > 0.0 && ratio <= 1.0) {
            return Err(EmtError::RatioOutOfRange {
                ratio,
                min: 0.0,
                max: 1.0,
                kappa_tilde,
            });
        }
        if ratio == 1.0 {
            return Ok(1.0);
        }
        let mut lo = if kappa_tilde == 0.0 {
            P_CENTRAL_FORCE
        } else {
            P_BENDING_THRESHOLD
        };
        let mut hi = 1.0;
        while hi - lo > Self::P_TOL {
            let mid = 0.5 * (lo + hi);
            if self.mu_ratio(mid, kappa_tilde) < ratio {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        Ok(0.5 * (lo + hi))
    }
}

impl StiffnessCurve for Emt {
    fn mu_ratio(&self, p: f64, kappa_tilde: f64) -> f64 {
        Emt::mu_ratio(self, p, kappa_tilde)
    }

    fn p_eff(&self, ratio: f64, kappa_tilde: f64) -> Result<f64, EmtError> {
        Emt::p_eff(self, ratio, kappa_tilde)
    }
}

fn check_p(p: f64) -> Result<(), EmtError> {
    if p.is_finite() && (0.0..=1.0).contains(&p) {
        Ok(())
    } else {
        Err(EmtError::InvalidArgument {
            name: "p",
            value: p,
            reason: "bond probability must be in [0, 1]",
        })
    }
}

fn check_kappa(kappa_tilde: f64) -> Result<(), EmtError> {
    if kappa_tilde.is_finite() && kappa_tilde >= 0.0 {
        Ok(())
    } else {
        Err(EmtError::InvalidArgument {
            name: "kappa_tilde",
            value: kappa_tilde,
            reason: "must be finite and >= 0",
        })
    }
}

/// Brent's root finder on `[a, b]`; `None` unless `f(a)` and `f(b)` differ in sign.
fn brent(f: impl Fn(f64) -> f64, mut a: f64, mut b: f64, tol: f64) -> Option<f64> {
    let mut fa = f(a);
    let mut fb = f(b);
    if fa == 0.0 {
        return Some(a);
    }
    if fb == 0.0 {
        return Some(b);
    }
    if !(fa.is_finite() && fb.is_finite()) || fa.signum() == fb.signum() {
        return None;
    }
    let mut c = a;
    let mut fc = fa;
    let mut d = b - a;
    let mut e = d;
    for _ in 0..200 {
        if fb.signum() == fc.signum() {
            c = a;
            fc = fa;
            d = b - a;
            e = d;
        }
        if fc.abs() < fb.abs() {
            a = b;
            b = c;
            c = a;
            fa = fb;
            fb = fc;
            fc = fa;
        }
        let tol1 = 2.0 * f64::EPSILON * b.abs() + 0.5 * tol;
        let xm = 0.5 * (c - b);
        if xm.abs() <= tol1 || fb == 0.0 {
            return Some(b);
        }
        if e.abs() >= tol1 && fa.abs() > fb.abs() {
            let s = fb / fa;
            let (mut p, mut q);
            if a == c {
                p = 2.0 * xm * s;
                q = 1.0 - s;
            } else {
                let qq = fa / fc;
                let r = fb / fc;
                p = s * (2.0 * xm * qq * (qq - r) - (b - a) * (r - 1.0));
                q = (qq - 1.0) * (r - 1.0) * (s - 1.0);
            }
            if p > 0.0 {
                q = -q;
            }
            p = p.abs();
            let min1 = 3.0 * xm * q - (tol1 * q).abs();
            let min2 = (e * q).abs();
            if 2.0 * p < min1.min(min2) {
                e = d;
                d = p / q;
            } else {
                d = xm;
                e = d;
            }
        } else {
            d = xm;
            e = d;
        }
        a = b;
        fa = fb;
        b += if d.abs() > tol1 { d } else { tol1.copysign(xm) };
        fb = f(b);
    }
    Some(b)
}

/// A user-supplied curve `mu_m / mu` against `p` (e.g. digitised from Das et al.), read from CSV
/// text with columns `p,mu_ratio`, interpolated by a monotone cubic (PCHIP, Fritsch–Carlson
/// weighted harmonic-mean slopes) in `ln(mu_ratio)` against `p`.
///
/// The table holds one curve, for one `kappa_tilde` if [`GTable::with_kappa_tilde`] says so;
/// then asking it about another `kappa_tilde` fails (`p_eff`) or gives `NaN` (`mu_ratio`). With no
/// `kappa_tilde` attached, the `kappa_tilde` argument is ignored. Outside `[p_first, p_last]`
/// the table does not extrapolate: `mu_ratio` is `NaN` there.
#[derive(Debug, Clone, PartialEq)]
pub struct GTable {
    p: Vec<f64>,
    ln_mu: Vec<f64>,
    slope: Vec<f64>,
    kappa_tilde: Option<f64>,
}

impl GTable {
    /// Parses CSV text: one `p,mu_ratio` pair per line; blank lines and lines starting with `#`
    /// are skipped; one header line `p,mu_ratio` (any case) may come first. Needs at least two
    /// rows, `p` in `[0, 1]` strictly increasing, `mu_ratio > 0` finite and strictly increasing.
    ///
    /// # Errors
    /// [`EmtError::Table`] naming the first bad line; [`EmtError::TableShape`] for fewer than two
    /// rows.
    pub fn from_csv(text: &str) -> Result<Self, EmtError> {
        let mut p = Vec::new();
        let mut mu = Vec::new();
        let mut seen_data_or_header = false;
        for (idx, raw) in text.lines().enumerate() {
            let line = idx + 1;
            let s = raw.trim();
            if s.is_empty() || s.starts_with('#') {
                continue;
            }
            let bad = |message: String| EmtError::Table {
                line,
                message,
                text: raw.to_string(),
            };
            let fields: Vec<&str> = s.split(',').map(str::trim).collect();
            if !seen_data_or_header {
                seen_data_or_header = true;
                if fields.len() == 2
                    && fields[0].eq_ignore_ascii_case("p")
                    && fields[1].eq_ignore_ascii_case("mu_ratio")
                {
                    continue;
                }
            }
            if fields.len() != 2 {
                return Err(bad(format!(
                    "expected 2 comma-separated fields p,mu_ratio, found {}",
                    fields.len()
                )));
            }
            let pv: f64 = fields[0]
                .parse()
                .map_err(|_| bad(format!("p {:?} is not a number", fields[0])))?;
            let mv: f64 = fields[1]
                .parse()
                .map_err(|_| bad(format!("mu_ratio {:?} is not a number", fields[1])))?;
            if !(pv.is_finite() && (0.0..=1.0).contains(&pv)) {
                return Err(bad(format!("p = {pv} is not in [0, 1]")));
            }
            if !(mv.is_finite() && mv > 0.0) {
                return Err(bad(format!(
                    "mu_ratio = {mv} must be finite and > 0 (interpolation is in log)"
                )));
            }
            if let (Some(&pp), Some(&pm)) = (p.last(), mu.last()) {
                if pv <= pp {
                    return Err(bad(format!(
                        "p = {pv} does not increase (previous row has p = {pp})"
                    )));
                }
                if mv <= pm {
                    return Err(bad(format!(
                        "mu_ratio = {mv} does not increase (previous row has {pm}); the curve \
                         must be monotone to be inverted"
                    )));
                }
            }
            p.push(pv);
            mu.push(mv);
        }
        if p.len() < 2 {
            return Err(EmtError::TableShape(format!(
                "needs at least 2 rows p,mu_ratio, found {}",
                p.len()
            )));
        }
        let ln_mu: Vec<f64> = mu.iter().map(|m| m.ln()).collect();
        let slope = pchip_slopes(&p, &ln_mu);
        Ok(Self {
            p,
            ln_mu,
            slope,
            kappa_tilde: None,
        })
    }

    /// Attaches the `kappa_tilde` the curve was made for.
    #[must_use]
    pub(crate) fn with_kappa_tilde(mut self, kappa_tilde: f64) -> Self {
        self.kappa_tilde = Some(kappa_tilde);
        self
    }

    /// Tabulates `curve` at the given `p` values (e.g. the [`Emt`] on a grid, to write it out or
    /// to get a fast interpolant). Points where the curve is not positive are dropped.
    ///
    /// # Errors
    /// [`EmtError::TableShape`] / [`EmtError::Table`] as for [`GTable::from_csv`].
    pub fn tabulate<C: StiffnessCurve + ?Sized>(
        curve: &C,
        ps: &[f64],
        kappa_tilde: f64,
    ) -> Result<Self, EmtError> {
        Self::from_csv(&Self::csv_of(curve, ps, kappa_tilde))
            .map(|t| t.with_kappa_tilde(kappa_tilde))
    }

    fn csv_of<C: StiffnessCurve + ?Sized>(curve: &C, ps: &[f64], kappa_tilde: f64) -> String {
        let mut s = String::from("p,mu_ratio\n");
        for &p in ps {
            let m = curve.mu_ratio(p, kappa_tilde);
            if m > 0.0 {
                s.push_str(&format!("{p:.17e},{m:.17e}\n"));
            }
        }
        s
    }

    /// The table as CSV text `p,mu_ratio` (round-trips through [`GTable::from_csv`]).
    #[must_use]
    pub fn to_csv(&self) -> String {
        let mut s = String::from("p,mu_ratio\n");
        for (p, l) in self.p.iter().zip(&self.ln_mu) {
            s.push_str(&format!("{p:.17e},{:.17e}\n", l.exp()));
        }
        s
    }

    /// `(p_first, p_last)` of the table.
    #[must_use]
    pub fn p_range(&self) -> (f64, f64) {
        (self.p[0], self.p[self.p.len() - 1])
    }

    /// `(mu_first, mu_last)` of the table.
    #[must_use]
    pub(crate) fn ratio_range(&self) -> (f64, f64) {
        (self.ln_mu[0].exp(), self.ln_mu[self.ln_mu.len() - 1].exp())
    }

    fn kappa_ok(&self, kappa_tilde: f64) -> Result<(), EmtError> {
        match self.kappa_tilde {
            Some(t) if (t - kappa_tilde).abs() > 1e-9 * t.abs().max(kappa_tilde.abs()) => {
                Err(EmtError::KappaMismatch {
                    table: t,
                    requested: kappa_tilde,
                })
            }
            _ => Ok(()),
        }
    }

    /// Interpolated `ln(mu_ratio)` at `p` inside the table.
    fn ln_mu_at(&self, p: f64) -> f64 {
        let k = segment(&self.p, p);
        hermite(
            self.p[k],
            self.p[k + 1],
            self.ln_mu[k],
            self.ln_mu[k + 1],
            self.slope[k],
            self.slope[k + 1],
            p,
        )
    }
}

impl StiffnessCurve for GTable {
    fn mu_ratio(&self, p: f64, kappa_tilde: f64) -> f64 {
        let (p0, p1) = self.p_range();
        if self.kappa_ok(kappa_tilde).is_err() || !(p >= p0 && p <= p1) {
            return f64::NAN;
        }
        self.ln_mu_at(p).exp()
    }

    fn p_eff(&self, ratio: f64, kappa_tilde: f64) -> Result<f64, EmtError> {
        self.kappa_ok(kappa_tilde)?;
        let (m0, m1) = self.ratio_range();
        if !ratio.is_finite() || ratio < m0 || ratio > m1 {
            return Err(EmtError::RatioOutOfRange {
                ratio,
                min: m0,
                max: m1,
                kappa_tilde,
            });
        }
        let y = ratio.ln();
        let k = segment(&self.ln_mu, y);
        // The PCHIP interpolant is monotone on each segment: bisect inside it.
        let (mut lo, mut hi) = (self.p[k], self.p[k + 1]);
        for _ in 0..200 {
            if hi - lo <= 1e-15 {
                break;
            }
            let mid = 0.5 * (lo + hi);
            if self.ln_mu_at(mid) < y {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        Ok(0.5 * (lo + hi))
    }
}

/// Index `k` with `xs[k] <= x <= xs[k + 1]` for sorted `xs` (clamped to the end segments).
fn segment(xs: &[f64], x: f64) -> usize {
    let n = xs.len();
    let k = xs.partition_point(|&v| v <= x);
    k.saturating_sub(1).min(n - 2)
}

/// Cubic Hermite interpolation on `[x0, x1]`.
fn hermite(x0: f64, x1: f64, y0: f64, y1: f64, d0: f64, d1: f64, x: f64) -> f64 {
    let h = x1 - x0;
    let t = (x - x0) / h;
    let t2 = t * t;
    let t3 = t2 * t;
    let h00 = 2.0 * t3 - 3.0 * t2 + 1.0;
    let h10 = t3 - 2.0 * t2 + t;
    let h01 = -2.0 * t3 + 3.0 * t2;
    let h11 = t3 - t2;
    h00 * y0 + h10 * h * d0 + h01 * y1 + h11 * h * d1
}

/// PCHIP node slopes (Fritsch–Carlson with the Fritsch–Butland weighted harmonic mean, and the
/// shape-preserving three-point end formula), as in SciPy's `PchipInterpolator`.
fn pchip_slopes(x: &[f64], y: &[f64]) -> Vec<f64> {
    let n = x.len();
    let h: Vec<f64> = x.windows(2).map(|w| w[1] - w[0]).collect();
    let delta: Vec<f64> = (0..n - 1).map(|k| (y[k + 1] - y[k]) / h[k]).collect();
    if n == 2 {
        return vec![delta[0]; 2];
    }
    let mut d = vec![0.0; n];
    for k in 1..n - 1 {
        if delta[k - 1] * delta[k] <= 0.0 {
            d[k] = 0.0;
        } else {
            let w1 = 2.0 * h[k] + h[k - 1];
            let w2 = h[k] + 2.0 * h[k - 1];
            d[k] = (w1 + w2) / (w1 / delta[k - 1] + w2 / delta[k]);
        }
    }
    d[0] = pchip_end(h[0], h[1], delta[0], delta[1]);
    d[n - 1] = pchip_end(h[n - 2], h[n - 3], delta[n - 2], delta[n - 3]);
    d
}

fn pchip_end(h0: f64, h1: f64, m0: f64, m1: f64) -> f64 {
    let d = ((2.0 * h0 + h1) * m0 - h0 * m1) / (h0 + h1);
    if d.signum() != m0.signum() {
        0.0
    } else if m0.signum() != m1.signum() && d.abs() > 3.0 * m0.abs() {
        3.0 * m0
    } else {
        d
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gauss_legendre_integrates_polynomials_exactly() {
        for n in [1, 2, 5, 16, 101] {
            let (x, w) = gauss_legendre(n);
            for deg in 0..(2 * n) {
                let got: f64 = x.iter().zip(&w).map(|(x, w)| w * x.powi(deg as i32)).sum();
                let want = if deg % 2 == 1 {
                    0.0
                } else {
                    2.0 / (deg as f64 + 1.0)
                };
                assert!(
                    (got - want).abs() < 1e-13,
                    "n={n} deg={deg}: {got} vs {want}"
                );
            }
        }
    }

    #[test]
    fn threshold_constant_is_the_root_of_p_plus_p_squared() {
        assert!((P_BENDING_THRESHOLD - (33f64.sqrt() - 3.0) / 6.0).abs() < 1e-16);
        let p = P_BENDING_THRESHOLD;
        assert!((p + p * p - 2.0 / 3.0).abs() < 1e-15);
    }

    #[test]
    fn bond_directions_are_unit_and_close_a_triangle() {
        for e in BOND_DIRECTIONS {
            assert!((e[0].hypot(e[1]) - 1.0).abs() < 1e-15);
        }
        let [e1, e2, e3] = BOND_DIRECTIONS;
        assert!((e2[0] - e1[0] - e3[0]).abs() < 1e-15 && (e2[1] - e1[1] - e3[1]).abs() < 1e-15);
    }

    #[test]
    fn dynamical_matrix_long_wavelength_is_isotropic() {
        // Sum_n (q.e_n)^2 e_n e_n^T = (3/8)(q^2 I + 2 q q^T) for the triangular lattice.
        let q = [1e-4, 0.3e-4];
        let th1 = q[0];
        let th2 = 0.5 * q[0] + HALF_SQRT_3 * q[1];
        let d = dynamical_matrix(th1, th2, 1.0, 0.0);
        let q2 = q[0] * q[0] + q[1] * q[1];
        let want = Sym2 {
            xx: 0.375 * (q2 + 2.0 * q[0] * q[0]),
            xy: 0.375 * 2.0 * q[0] * q[1],
            yy: 0.375 * (q2 + 2.0 * q[1] * q[1]),
        };
        assert!((d.xx - want.xx).abs() < 1e-6 * q2);
        assert!((d.xy - want.xy).abs() < 1e-6 * q2);
        assert!((d.yy - want.yy).abs() < 1e-6 * q2);
    }

    #[test]
    fn quadrature_weights_sum_to_one() {
        for n in [8, 9, 40] {
            assert!((Emt::new(n).total_weight() - 1.0).abs() < 1e-13);
        }
    }

    #[test]
    fn pchip_is_monotone_and_interpolates() {
        let t =
            GTable::from_csv("p,mu_ratio\n0.5,1e-6\n0.6,1e-5\n0.62,1e-2\n0.8,0.4\n1,1\n").unwrap();
        let mut prev = 0.0;
        for i in 0..=1000 {
            let p = 0.5 + 0.5 * i as f64 / 1000.0;
            let m = t.mu_ratio(p, 0.0);
            assert!(m >= prev, "not monotone at p={p}");
            prev = m;
        }
        assert!((t.mu_ratio(0.62, 0.0) - 1e-2).abs() < 1e-15);
    }
}
