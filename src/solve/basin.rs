//! When two relaxed states of one network are the same minimum.
//!
//! The landscape of a bending-held network is multistable: two solvers, or one solver from two
//! starts, can end in different local minima of the same energy at the same rest lengths, and
//! the D_far of two minima can differ by percent. An error is only meaningful within one basin.
//!
//! Rule: two states are the same minimum when every bond carries the same tension k (L - r) in
//! both to within [`BASIN_DT`] of the dipole force scale. Why tensions, not positions: a diluted
//! network below isostaticity has zero-energy mechanisms that no hinge touches (a node between two
//! non-collinear bonds whose neighbours can swing); along them positions are not determined at
//! all (Newton against Newton from a start perturbed by 1e-13 puts some nodes 1e-3 apart on W),
//! but they carry no force, so neither tensions nor D_far see them. At a force-converged state
//! the tensions are off by about the residual; two different minima differ where the network
//! snapped, by a sizeable fraction of the force scale in the bonds that carry the dipoles' load.
//! The bound sits between the two by orders of magnitude on both sides (the measured floor and
//! the gap are in `results/accuracy/basins.md`), so the classification does not depend on its
//! exact value. D_far is reported within the basin, not used to define it: two minima can have
//! close D_far.

use crate::model::energy::{bond_stretch, Terms};
use crate::real::Real;

/// Largest tension difference, relative to the dipole force scale, of two states in the same
/// minimum.
pub const BASIN_DT: f64 = 1e-6;

/// Tension k (L - r) of every bond at displacements `u` and final rest lengths.
pub fn tensions(t: &Terms<f64>, u: &[f64]) -> Vec<f64> {
    tensions_at(t, &t.rest_final, u)
}

/// Tension k (L - r) of every bond at displacements `u` and rest lengths `rest`, in f64 (any
/// precision of the state; step control compares sub-step minima with it).
pub fn tensions_at<T: Real>(t: &Terms<T>, rest: &[T], u: &[T]) -> Vec<f64> {
    (0..t.n_bonds())
        .map(|b| {
            let (i, j) = (2 * t.bi[b] as usize, 2 * t.bj[b] as usize);
            let du = [u[j] - u[i], u[j + 1] - u[i + 1]];
            (t.k[b] * bond_stretch(t.e0[b], t.len0[b], rest[b], du).0).to_f64()
        })
        .collect()
}

/// Largest |t_a - t_b| over bonds, relative to the force scale (NaN-safe: a NaN tension gives
/// infinity, never "same").
pub fn max_tension_difference(ta: &[f64], tb: &[f64], scale: f64) -> f64 {
    let mut m: f64 = 0.0;
    for (x, y) in ta.iter().zip(tb) {
        let d = (x - y).abs();
        if !d.is_finite() {
            return f64::INFINITY;
        }
        m = m.max(d);
    }
    if ta.len() == tb.len() {
        m / scale
    } else {
        f64::INFINITY
    }
}

/// Whether a tension difference (relative to the force scale) is within one basin.
pub(crate) fn same_basin(max_dt: f64) -> bool {
    max_dt <= BASIN_DT
}

/// How two states compare.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Comparison {
    /// Largest distance between a node's positions in the two states (not used to decide).
    pub max_dx: f64,
    /// Largest tension difference over bonds, relative to the force scale.
    pub max_dt: f64,
    /// |D_far(a) - D_far(b)| / |D_far(b)|.
    pub rel_d_far: f64,
    /// `max_dt <= BASIN_DT`.
    pub same: bool,
}

/// Compares states `a` and `b` of the network of `t` (flat displacements) with D_far values
/// `da` and `db`; `scale` is the network's force scale.
pub fn compare(t: &Terms<f64>, scale: f64, a: &[f64], b: &[f64], da: f64, db: f64) -> Comparison {
    let max_dx = a
        .chunks_exact(2)
        .zip(b.chunks_exact(2))
        .map(|(p, q)| ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt())
        .fold(0.0, f64::max);
    let max_dt = max_tension_difference(&tensions(t, a), &tensions(t, b), scale);
    Comparison {
        max_dx,
        max_dt,
        rel_d_far: (da - db).abs() / db.abs(),
        same: same_basin(max_dt),
    }
}
