//! Observables of a relaxed realization, evaluated in f64 from the displacements.
//!
//! * D_far = -sum over clamped nodes of f_i . r_i (paper Eq. 2), f_i the force the network exerts
//!   on clamped node i and r_i its position from the centre; positive for contraction. Under rule
//!   `ring-dfar` (the authors' analysis): sum over the ring nodes of f_i . (x_c - r_i), x_c the
//!   final position of the lattice's centre node (the origin if it was pruned). Both are always
//!   computed; `d_far` is the one the rules ask for and `d_far_other` the other.
//! * D_loc = sum over dipoles and their outer nodes j of F_pass,j . (x_j - x_c) (paper Appendix C):
//!   F_pass,j is the total stretching plus bending force on j with every rest length set to its
//!   initial value, the negative of the active force F^a_j; positive for contraction.
//! * E_stretch, E_bend: the two terms of Eq. 1; bending-dominated when E_stretch < E_bend.

use crate::model::energy::{forces, passive_forces, Terms};
use crate::model::network::Network;
use serde::Serialize;

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Observables {
    pub d_far: f64,
    /// D_far by the other definition (ring-only about the centre node under `paper` rules, all
    /// clamped nodes about the origin under `ring-dfar`).
    pub d_far_other: f64,
    pub d_loc: f64,
    pub e_stretch: f64,
    pub e_bend: f64,
    /// Largest force on a free node, relative to the network's force scale.
    pub residual: f64,
}

impl Observables {
    /// "bending" when E_stretch < E_bend, else "stretching".
    pub fn regime(&self) -> &'static str {
        if self.e_stretch < self.e_bend {
            "bending"
        } else {
            "stretching"
        }
    }
}

/// Largest force norm over free nodes of a flat force vector.
/// Largest force norm over free nodes of a flat force vector; NaN if any of them is not finite.
pub(crate) fn max_free_force(free: &[bool], f: &[f64]) -> f64 {
    let norms = free
        .iter()
        .enumerate()
        .filter(|(_, &fr)| fr)
        .map(|(i, _)| (f[2 * i] * f[2 * i] + f[2 * i + 1] * f[2 * i + 1]).sqrt());
    let mut m: f64 = 0.0;
    for x in norms {
        if !x.is_finite() {
            return f64::NAN;
        }
        m = m.max(x);
    }
    m
}

/// Observables of `net` at displacements `u` (flat, f64) after the last protocol step.
pub fn observe(net: &Network, terms: &Terms<f64>, u: &[f64]) -> Observables {
    let n = terms.n_nodes;
    let mut f = vec![0.0; 2 * n];
    let en = forces(terms, &terms.rest_final, u, &mut f);
    let mut d_clamped = 0.0;
    for &i in &net.fixed {
        let i = i as usize;
        let r = net.nodes[i];
        d_clamped -= f[2 * i] * r[0] + f[2 * i + 1] * r[1];
    }
    let xc = net.centre.map_or([0.0; 2], |c| {
        let c = c as usize;
        [net.nodes[c][0] + u[2 * c], net.nodes[c][1] + u[2 * c + 1]]
    });
    let mut d_ring = 0.0;
    for &i in &net.ring {
        let i = i as usize;
        let r = net.nodes[i];
        d_ring += f[2 * i] * (xc[0] - r[0]) + f[2 * i + 1] * (xc[1] - r[1]);
    }
    let (d_far, d_far_other) = if net.rules.ring_dfar {
        (d_ring, d_clamped)
    } else {
        (d_clamped, d_ring)
    };
    let residual = max_free_force(&terms.free, &f) / net.force_scale();
    passive_forces(terms, u, &mut f);
    let pos = |i: usize| [net.nodes[i][0] + u[2 * i], net.nodes[i][1] + u[2 * i + 1]];
    let mut d_loc = 0.0;
    for d in &net.dipoles {
        let xc = pos(d.center as usize);
        for &j in &d.outer {
            let j = j as usize;
            let xj = pos(j);
            d_loc += f[2 * j] * (xj[0] - xc[0]) + f[2 * j + 1] * (xj[1] - xc[1]);
        }
    }
    Observables {
        d_far,
        d_far_other,
        d_loc,
        e_stretch: en.stretch,
        e_bend: en.bend,
        residual,
    }
}
