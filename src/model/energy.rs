//! Energy and forces (paper Eq. 1), in the displacement formulation.
//!
//! Positions are x = X + u with X the reference position and u the displacement. A bond vector is
//! d = e0 + du with e0 the exact reference vector and du = u_j - u_i, so strains of 1e-9 stay
//! meaningful in f32 (plain positions of magnitude 25 have an f32 ulp of about 2e-6).
//!
//! * Bond: E = k/2 (|d| - r)^2, with the extension computed without cancellation,
//!   |d| - |e0| = (2 e0.du + du.du) / (|d| + |e0|).
//! * Hinge j-i-k (a = x_j - x_i, b = x_k - x_i): E = c (1 - cos(theta)), theta the deflection from
//!   straight; cos(theta) = -a.b/(|a||b|), sin(theta) = cross(a, b)/(|a||b|) up to sign. No trig:
//!   1 - cos = sin^2/(1 + cos) for small deflections, and cross(a, b) is expanded around the
//!   reference vectors so that a straight reference fiber gives exactly zero.
//!   Forces: F_j = -c s perp(a)/|a|^2, F_k = c s perp(b)/|b|^2, F_i = -(F_j + F_k), with
//!   s = cross(a, b)/(|a||b|) and perp(v) = (-v_y, v_x).

use crate::model::network::Network;
use crate::real::Real;

#[cfg(target_arch = "x86_64")]
mod avx2;

#[inline]
fn dot<T: Real>(a: [T; 2], b: [T; 2]) -> T {
    a[0] * b[0] + a[1] * b[1]
}

#[inline]
fn cross<T: Real>(a: [T; 2], b: [T; 2]) -> T {
    a[0] * b[1] - a[1] * b[0]
}

#[inline]
fn add<T: Real>(a: [T; 2], b: [T; 2]) -> [T; 2] {
    [a[0] + b[0], a[1] + b[1]]
}

/// Stretch of a bond, |d| - rest, and the bond vector d, for reference vector `e0` of length
/// `len0` and relative displacement `du`.
#[inline]
pub(crate) fn bond_stretch<T: Real>(e0: [T; 2], len0: T, rest: T, du: [T; 2]) -> (T, [T; 2], T) {
    let d = add(e0, du);
    let len = dot(d, d).sqrt();
    let two = T::from_f64(2.0);
    let ext = (two * dot(e0, du) + dot(du, du)) / (len + len0);
    (ext + (len0 - rest), d, len)
}

/// Energy of one bond and the force it exerts on its end j (the force on i is the negative).
#[inline]
pub fn bond_term<T: Real>(e0: [T; 2], len0: T, rest: T, k: T, du: [T; 2]) -> (T, [T; 2]) {
    let (s, d, len) = bond_stretch(e0, len0, rest, du);
    let half = T::from_f64(0.5);
    let e = half * k * s * s;
    if len > T::zero() {
        let m = -k * s / len;
        (e, [m * d[0], m * d[1]])
    } else {
        (e, [T::zero(); 2])
    }
}

/// Same as [`bond_term`] but with the extension computed the naive way, |X_j + u_j - X_i - u_i|
/// minus the rest length from absolute positions: kept only for the precision study.
#[inline]
pub(crate) fn bond_term_naive<T: Real>(xi: [T; 2], xj: [T; 2], rest: T, k: T) -> (T, [T; 2]) {
    let d = [xj[0] - xi[0], xj[1] - xi[1]];
    let len = dot(d, d).sqrt();
    let s = len - rest;
    let half = T::from_f64(0.5);
    if len > T::zero() {
        let m = -k * s / len;
        (half * k * s * s, [m * d[0], m * d[1]])
    } else {
        (half * k * s * s, [T::zero(); 2])
    }
}

/// Energy of one hinge and the forces on its outer nodes j and k (the force on the middle node i
/// is -(F_j + F_k)). `e0a`, `e0b` are the reference vectors X_j - X_i and X_k - X_i; `da`, `db`
/// the relative displacements u_j - u_i and u_k - u_i.
#[inline]
pub fn triplet_term<T: Real>(
    e0a: [T; 2],
    e0b: [T; 2],
    c: T,
    da: [T; 2],
    db: [T; 2],
) -> (T, [T; 2], [T; 2]) {
    let a = add(e0a, da);
    let b = add(e0b, db);
    let cr = cross(e0a, e0b) + cross(e0a, db) + cross(da, e0b) + cross(da, db);
    let aa = dot(a, a);
    let bb = dot(b, b);
    let z = [T::zero(); 2];
    if !(aa > T::zero() && bb > T::zero()) {
        return (T::zero(), z, z);
    }
    let inv = T::one() / (aa * bb).sqrt();
    let s = cr * inv;
    let g = dot(a, b) * inv; // = -cos(theta)
    let one = T::one();
    // 1 - cos(theta) = 1 + g; for deflections below 90 degrees use sin^2/(1 + cos) instead.
    let e = c * if g <= T::zero() {
        s * s / (one - g)
    } else {
        one + g
    };
    let mj = -c * s / aa;
    let mk = c * s / bb;
    (e, [-mj * a[1], mj * a[0]], [-mk * b[1], mk * b[0]])
}

/// The change that rule `sign-error` makes to a hinge's forces on its outer nodes j and k (the
/// middle node gets minus their sum): the authors' code differentiates s = |cross(a, b)|/(|a||b|)
/// with the wrong sign on the two terms that come from 1/|a| and 1/|b|, so its gradient of its
/// energy E(s) = c (1 - sqrt(1 - s^2)) is the exact one plus dE/ds * 2 s (a/|a|^2, b/|b|^2),
/// dE/ds = c s / |cos(theta)|. As forces: dF_j = -2 c s^2/|cos(theta)| a/|a|^2, dF_k likewise
/// with b. These terms point along the bonds and are second order in the deflection; they are
/// not the gradient of any energy. Zero for a straight hinge; `None` at exactly 90 degrees,
/// where the authors' dE/ds is infinite. (Past 90 degrees their energy folds back, E = c (1 -
/// |cos|): see [`forces`], which flips the exact hinge force there under this rule.)
#[inline]
pub fn sign_error_delta<T: Real>(
    e0a: [T; 2],
    e0b: [T; 2],
    c: T,
    da: [T; 2],
    db: [T; 2],
) -> Option<([T; 2], [T; 2])> {
    let a = add(e0a, da);
    let b = add(e0b, db);
    let cr = cross(e0a, e0b) + cross(e0a, db) + cross(da, e0b) + cross(da, db);
    let aa = dot(a, a);
    let bb = dot(b, b);
    if !(aa > T::zero() && bb > T::zero()) {
        return Some(([T::zero(); 2], [T::zero(); 2]));
    }
    let cos = (dot(a, b) / (aa * bb).sqrt()).abs();
    if !(cos > T::zero()) {
        return None;
    }
    let m = T::from_f64(-2.0) * c * cr * cr / (aa * bb * cos);
    let (mj, mk) = (m / aa, m / bb);
    Some(([mj * a[0], mj * a[1]], [mk * b[0], mk * b[1]]))
}

/// Whether a hinge is bent past 90 degrees (a.b > 0 with a, b its two arms from the middle).
#[inline]
fn past_right_angle<T: Real>(e0a: [T; 2], e0b: [T; 2], da: [T; 2], db: [T; 2]) -> bool {
    dot(add(e0a, da), add(e0b, db)) > T::zero()
}

/// The solver-ready arrays of one realization in precision `T`: reference vectors, stiffnesses,
/// and the rest-length ramp.
#[derive(Clone, Debug)]
pub struct Terms<T> {
    pub n_nodes: usize,
    pub free: Vec<bool>,
    pub bi: Vec<u32>,
    pub bj: Vec<u32>,
    pub e0: Vec<[T; 2]>,
    pub len0: Vec<T>,
    pub k: Vec<T>,
    /// Final rest lengths.
    pub rest_final: Vec<T>,
    pub tj: Vec<u32>,
    pub ti: Vec<u32>,
    pub tk: Vec<u32>,
    pub e0a: Vec<[T; 2]>,
    pub e0b: Vec<[T; 2]>,
    pub c: Vec<T>,
    /// Reference positions (f64 always: observables are evaluated in f64).
    pub x0: Vec<[f64; 2]>,
    /// Precision study only: when set, [`forces`] and [`energy`] use the naive formulation
    /// ([`forces_naive`], absolute positions) instead of the displacement one. Off by default.
    pub naive: bool,
    /// Rule `sign-error`: [`forces`] returns the authors' bending gradient (the exact one plus
    /// [`sign_error_delta`]); [`energy`] and the Hessian stay exact.
    pub sign_error: bool,
}

fn sub64(p: [f64; 2], q: [f64; 2]) -> [f64; 2] {
    [q[0] - p[0], q[1] - p[1]]
}

fn cast<T: Real>(v: [f64; 2]) -> [T; 2] {
    [T::from_f64(v[0]), T::from_f64(v[1])]
}

impl<T: Real> Terms<T> {
    pub fn new(net: &Network) -> Terms<T> {
        let x = &net.nodes;
        let e0_64: Vec<[f64; 2]> = net
            .bonds
            .iter()
            .map(|b| sub64(x[b.i as usize], x[b.j as usize]))
            .collect();
        let free = net.fixed_mask().iter().map(|f| !f).collect();
        Terms {
            n_nodes: x.len(),
            free,
            bi: net.bonds.iter().map(|b| b.i).collect(),
            bj: net.bonds.iter().map(|b| b.j).collect(),
            e0: e0_64.iter().map(|&e| cast(e)).collect(),
            len0: e0_64
                .iter()
                .map(|e| T::from_f64((e[0] * e[0] + e[1] * e[1]).sqrt()))
                .collect(),
            k: net.bonds.iter().map(|b| T::from_f64(b.k)).collect(),
            rest_final: net.bonds.iter().map(|b| T::from_f64(b.rest)).collect(),
            tj: net.triplets.iter().map(|t| t.j).collect(),
            ti: net.triplets.iter().map(|t| t.i).collect(),
            tk: net.triplets.iter().map(|t| t.k).collect(),
            e0a: net
                .triplets
                .iter()
                .map(|t| cast(sub64(x[t.i as usize], x[t.j as usize])))
                .collect(),
            e0b: net
                .triplets
                .iter()
                .map(|t| cast(sub64(x[t.i as usize], x[t.k as usize])))
                .collect(),
            c: net.triplets.iter().map(|t| T::from_f64(t.c)).collect(),
            x0: x.clone(),
            naive: false,
            sign_error: net.rules.sign_error,
        }
    }

    pub fn n_bonds(&self) -> usize {
        self.bi.len()
    }

    pub fn n_triplets(&self) -> usize {
        self.ti.len()
    }

    /// Rest lengths after protocol step `step` of `steps` (step 0 = initial lengths): linear
    /// ramp from the initial length to the final rest length.
    pub fn rest_at(&self, step: u32, steps: u32) -> Vec<T> {
        self.rest_at_fraction(step as f64 / steps as f64)
    }

    /// Rest lengths at fraction `f` of the ramp (0: initial lengths, 1: exactly the final rest
    /// lengths); protocol step s of n is f = s / n, a sub-step of step control lies between.
    pub fn rest_at_fraction(&self, f: f64) -> Vec<T> {
        let ft = T::from_f64(f);
        self.len0
            .iter()
            .zip(&self.rest_final)
            .map(|(&l, &r)| if f >= 1.0 { r } else { l + (r - l) * ft })
            .collect()
    }
}

/// Energy split into its two terms.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Energy<T> {
    pub stretch: T,
    pub bend: T,
}

impl<T: Real> Energy<T> {
    pub fn total(&self) -> T {
        self.stretch + self.bend
    }
}

#[inline]
fn du_of<T: Real>(u: &[T], i: u32, j: u32) -> [T; 2] {
    let (i, j) = (2 * i as usize, 2 * j as usize);
    [u[j] - u[i], u[j + 1] - u[i + 1]]
}

/// Adds a bond's force to its ends j (+) and i (-).
#[inline]
fn scatter_bond<T: Real>(f: &mut [T], i: u32, j: u32, fj: [T; 2]) {
    let (i, j) = (2 * i as usize, 2 * j as usize);
    f[j] += fj[0];
    f[j + 1] += fj[1];
    f[i] -= fj[0];
    f[i + 1] -= fj[1];
}

/// Adds a hinge's forces to its outer nodes j, k and its middle node i (-(F_j + F_k)).
#[inline]
fn scatter_triplet<T: Real>(f: &mut [T], i: u32, j: u32, k: u32, fj: [T; 2], fk: [T; 2]) {
    let (i, j, k) = (2 * i as usize, 2 * j as usize, 2 * k as usize);
    f[j] += fj[0];
    f[j + 1] += fj[1];
    f[k] += fk[0];
    f[k + 1] += fk[1];
    f[i] -= fj[0] + fk[0];
    f[i + 1] -= fj[1] + fk[1];
}

/// Total energy and the force on every node (fixed nodes included: their forces are the
/// reactions that D_far measures). `u` and `f` are flat [x0, y0, x1, y1, ...].
///
/// In f64, where the CPU has AVX2, four terms at a time (`energy/avx2.rs`), bit for bit the
/// same.
pub fn forces<T: Real>(t: &Terms<T>, rest: &[T], u: &[T], f: &mut [T]) -> Energy<T> {
    #[cfg(target_arch = "x86_64")]
    if let Some((t64, rest, u)) = as_f64(t, rest, u).filter(|_| !t.sign_error) {
        // SAFETY: T is f64 (checked by `as_f64`), so `f` is a slice of f64.
        let f = unsafe { &mut *(f as *mut [T] as *mut [f64]) };
        // SAFETY: `as_f64` returns Some only where the CPU has AVX2.
        let en = unsafe { avx2::forces(t64, rest, u, f) };
        return energy_from_f64(en);
    }
    forces_portable(t, rest, u, f)
}

/// The three inputs of [`forces`] or [`energy`] as f64, where T is f64, the terms use the
/// displacement formulation and the CPU has AVX2.
#[cfg(target_arch = "x86_64")]
#[inline]
pub(crate) fn as_f64<'a, T: Real>(
    t: &'a Terms<T>,
    rest: &'a [T],
    u: &'a [T],
) -> Option<(&'a Terms<f64>, &'a [f64], &'a [f64])> {
    if std::any::TypeId::of::<T>() != std::any::TypeId::of::<f64>()
        || t.naive
        || !std::is_x86_feature_detected!("avx2")
    {
        return None;
    }
    // SAFETY: T is f64, so these are the same types.
    unsafe {
        Some((
            &*(t as *const Terms<T> as *const Terms<f64>),
            &*(rest as *const [T] as *const [f64]),
            &*(u as *const [T] as *const [f64]),
        ))
    }
}

/// An f64 energy as `Energy<T>` where T is f64 (exact).
#[inline]
fn energy_from_f64<T: Real>(e: Energy<f64>) -> Energy<T> {
    Energy {
        stretch: T::from_f64(e.stretch),
        bend: T::from_f64(e.bend),
    }
}

/// [`forces`] as compiled everywhere, in any precision.
pub fn forces_portable<T: Real>(t: &Terms<T>, rest: &[T], u: &[T], f: &mut [T]) -> Energy<T> {
    if t.naive {
        return forces_naive(t, rest, u, f);
    }
    f.iter_mut().for_each(|v| *v = T::zero());
    let mut en = Energy::default();
    for b in 0..t.n_bonds() {
        let (i, j) = (t.bi[b], t.bj[b]);
        let (e, fj) = bond_term(t.e0[b], t.len0[b], rest[b], t.k[b], du_of(u, i, j));
        en.stretch += e;
        scatter_bond(f, i, j, fj);
    }
    for m in 0..t.n_triplets() {
        let (j, i, k) = (t.tj[m], t.ti[m], t.tk[m]);
        let (da, db) = (du_of(u, i, j), du_of(u, i, k));
        let (e, mut fj, mut fk) = triplet_term(t.e0a[m], t.e0b[m], t.c[m], da, db);
        if t.sign_error {
            // The authors' energy c (1 - |cos|) folds back past 90 degrees: there its exact
            // force is minus ours. At exactly 90 degrees their force is infinite: NaN, and the
            // solve reports divergence.
            if past_right_angle(t.e0a[m], t.e0b[m], da, db) {
                fj = [-fj[0], -fj[1]];
                fk = [-fk[0], -fk[1]];
            }
            let (dj, dk) = sign_error_delta(t.e0a[m], t.e0b[m], t.c[m], da, db)
                .unwrap_or(([T::from_f64(f64::NAN); 2], [T::from_f64(f64::NAN); 2]));
            fj = add(fj, dj);
            fk = add(fk, dk);
        }
        en.bend += e;
        scatter_triplet(f, i, j, k, fj, fk);
    }
    en
}

/// Energy only (same terms as [`forces`]; four at a time like it where it can).
pub fn energy<T: Real>(t: &Terms<T>, rest: &[T], u: &[T]) -> Energy<T> {
    #[cfg(target_arch = "x86_64")]
    if let Some((t64, rest, u)) = as_f64(t, rest, u) {
        // SAFETY: `as_f64` returns Some only where the CPU has AVX2.
        return energy_from_f64(unsafe { avx2::energy(t64, rest, u) });
    }
    energy_portable(t, rest, u)
}

/// [`energy`] as compiled everywhere, in any precision.
pub fn energy_portable<T: Real>(t: &Terms<T>, rest: &[T], u: &[T]) -> Energy<T> {
    if t.naive {
        let mut f = vec![T::zero(); u.len()];
        return forces_naive(t, rest, u, &mut f);
    }
    let mut en = Energy::default();
    for b in 0..t.n_bonds() {
        en.stretch += bond_term(
            t.e0[b],
            t.len0[b],
            rest[b],
            t.k[b],
            du_of(u, t.bi[b], t.bj[b]),
        )
        .0;
    }
    for m in 0..t.n_triplets() {
        let (j, i, k) = (t.tj[m], t.ti[m], t.tk[m]);
        en.bend += triplet_term(t.e0a[m], t.e0b[m], t.c[m], du_of(u, i, j), du_of(u, i, k)).0;
    }
    en
}

/// Forces with every bond's rest length forced to its initial length ("passive" forces, used by
/// D_loc, paper Appendix C: the rest-length change is left out).
pub(crate) fn passive_forces<T: Real>(t: &Terms<T>, u: &[T], f: &mut [T]) -> Energy<T> {
    forces(t, &t.len0, u, f)
}

/// Naive-formulation forces from absolute positions x = X + u (precision study only).
pub(crate) fn forces_naive<T: Real>(t: &Terms<T>, rest: &[T], u: &[T], f: &mut [T]) -> Energy<T> {
    f.iter_mut().for_each(|v| *v = T::zero());
    let pos = |i: u32| {
        let i = i as usize;
        [
            T::from_f64(t.x0[i][0]) + u[2 * i],
            T::from_f64(t.x0[i][1]) + u[2 * i + 1],
        ]
    };
    let mut en = Energy::default();
    for b in 0..t.n_bonds() {
        let (i, j) = (t.bi[b], t.bj[b]);
        let (e, fj) = bond_term_naive(pos(i), pos(j), rest[b], t.k[b]);
        en.stretch += e;
        scatter_bond(f, i, j, fj);
    }
    for m in 0..t.n_triplets() {
        let (j, i, k) = (t.tj[m], t.ti[m], t.tk[m]);
        let (xi, xj, xk) = (pos(i), pos(j), pos(k));
        let a = [xj[0] - xi[0], xj[1] - xi[1]];
        let b = [xk[0] - xi[0], xk[1] - xi[1]];
        // Naive: the reference vectors are the current ones, so the cross product is direct.
        let (e, fj, fk) = triplet_term(a, b, t.c[m], [T::zero(); 2], [T::zero(); 2]);
        en.bend += e;
        scatter_triplet(f, i, j, k, fj, fk);
    }
    en
}
