//! One realization: reference positions, bonds with rest lengths and stiffnesses, bending
//! triplets, the clamped set and the dipoles. Built from a [`Scene`] (paper Sec. 2 and
//! Appendix B) or read from a network JSON file.

use crate::error::{Error, Result};
use crate::lattice::{hex_distance, neighbours, Domain, DIRS};
use crate::rng::{stream, Purpose};
use crate::scene::{Model, Scene};
use rand::Rng;
use serde::Serialize;
use std::collections::{HashMap, VecDeque};

/// A Hookean bond: E = k/2 (|x_j - x_i| - r)^2, with r ramped from the initial length to `rest`
/// over the protocol steps when the two differ.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bond {
    pub i: u32,
    pub j: u32,
    /// Final rest length (after the last protocol step).
    pub rest: f64,
    pub k: f64,
}

/// A bending hinge at the middle node `i` between bonds i-j and i-k:
/// E = c (1 - cos(deflection)), deflection = angle by which j-i-k departs from straight.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Triplet {
    pub j: u32,
    pub i: u32,
    pub k: u32,
    pub c: f64,
}

/// A contractile unit: centre node, its six outer nodes and the six radial bonds (indices).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Dipole {
    pub center: u32,
    pub outer: Vec<u32>,
    pub bonds: Vec<u32>,
}

/// What building a realization left out, for the record.
#[derive(Clone, Debug, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct BuildInfo {
    /// Lattice nodes in the domain |r| < R2 + dr, before any pruning (2347 for R2 = 25).
    pub n_domain: usize,
    /// Nodes dropped: isolated after dilution and pruning, or in components that do not reach the
    /// clamped boundary.
    pub dropped_nodes: usize,
    /// Bonds dropped: dangling bonds pruned iteratively plus bonds of floating components.
    pub dropped_bonds: usize,
    /// Dipoles dropped because their hexagon lies in a component that does not reach the boundary.
    pub dropped_dipoles: usize,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Network {
    /// Reference (initial) positions.
    pub nodes: Vec<[f64; 2]>,
    /// Clamped nodes, ascending.
    pub fixed: Vec<u32>,
    pub bonds: Vec<Bond>,
    pub triplets: Vec<Triplet>,
    pub dipoles: Vec<Dipole>,
    /// Number of protocol steps over which rest lengths are ramped.
    pub steps: u32,
    pub info: BuildInfo,
}

impl Network {
    /// The clamped mask, one flag per node.
    pub fn fixed_mask(&self) -> Vec<bool> {
        let mut m = vec![false; self.nodes.len()];
        for &i in &self.fixed {
            m[i as usize] = true;
        }
        m
    }

    /// Reference vector of bond b, x_j - x_i.
    pub fn bond_vector(&self, b: &Bond) -> [f64; 2] {
        let (p, q) = (self.nodes[b.i as usize], self.nodes[b.j as usize]);
        [q[0] - p[0], q[1] - p[1]]
    }

    /// Initial length of bond b.
    pub fn bond_length(&self, b: &Bond) -> f64 {
        let e = self.bond_vector(b);
        (e[0] * e[0] + e[1] * e[1]).sqrt()
    }

    /// Force scale of the contraction: max over ramped bonds of k |initial length - rest|
    /// (0.1 for the paper's dipoles). Residual forces are reported relative to it. Falls back to
    /// the largest bond stiffness when nothing is ramped.
    pub fn force_scale(&self) -> f64 {
        let s = self
            .bonds
            .iter()
            .map(|b| b.k * (self.bond_length(b) - b.rest).abs())
            .fold(0.0, f64::max);
        if s > 0.0 {
            s
        } else {
            self.bonds.iter().map(|b| b.k).fold(0.0, f64::max).max(1.0)
        }
    }

    /// Builds the realization of `scene` (validated first).
    pub fn build(scene: &Scene) -> Result<Network> {
        scene.validate()?;
        let dom = Domain::disk(scene.r2, scene.dr);
        let lattice_bonds = dom.bonds();

        let mut present = dilute(&dom, &lattice_bonds, scene);
        let bond_of: HashMap<(usize, usize), usize> = lattice_bonds
            .iter()
            .enumerate()
            .map(|(b, &(i, j))| ((i.min(j), i.max(j)), b))
            .collect();
        let find = |i: usize, j: usize| bond_of[&(i.min(j), i.max(j))];

        // Dipoles, placed by random sequential addition.
        let centres = place_dipoles(&dom, scene)?;
        let mut protected = vec![false; lattice_bonds.len()];
        let mut rest = vec![f64::NAN; lattice_bonds.len()];
        let mut hexagons = Vec::with_capacity(centres.len());
        for (rank, &c) in centres.iter().enumerate() {
            let (a, b) = dom.coords[c];
            let outer: Vec<usize> = neighbours(a, b)
                .iter()
                .map(|&n| dom.index(n).expect("candidate hexagons lie in the domain"))
                .collect();
            let mut trng = stream(
                scene.seed,
                Purpose::Transverse,
                scene.placement,
                rank as u64,
            );
            let mut radial = Vec::with_capacity(6);
            for m in 0..6 {
                let rb = find(c, outer[m]);
                present[rb] = true;
                protected[rb] = true;
                rest[rb] = scene.rest;
                radial.push(rb);
                let tb = find(outer[m], outer[(m + 1) % 6]);
                present[tb] = match scene.model {
                    Model::M1 => false,
                    Model::M2 => trng.random::<f64>() < scene.p,
                    Model::M3 => true,
                };
            }
            hexagons.push((c, outer, radial));
        }

        let n = dom.len();
        let mut info = BuildInfo {
            n_domain: n,
            ..BuildInfo::default()
        };
        info.dropped_bonds +=
            prune_dangling(n, &lattice_bonds, &mut present, &protected, &dom.fixed);
        let reached = reaches_boundary(n, &lattice_bonds, &present, &dom.fixed);
        for (b, &(i, _)) in lattice_bonds.iter().enumerate() {
            if present[b] && !reached[i] {
                present[b] = false;
                info.dropped_bonds += 1;
            }
        }
        // Keep the clamped ring and every node that still carries a bond.
        let mut degree = vec![0usize; n];
        for (b, &(i, j)) in lattice_bonds.iter().enumerate() {
            if present[b] {
                degree[i] += 1;
                degree[j] += 1;
            }
        }
        let keep: Vec<bool> = (0..n).map(|i| dom.fixed[i] || degree[i] > 0).collect();
        info.dropped_nodes = keep.iter().filter(|&&k| !k).count();
        let mut new_index = vec![u32::MAX; n];
        let mut nodes = Vec::new();
        let mut fixed = Vec::new();
        for i in 0..n {
            if keep[i] {
                new_index[i] = nodes.len() as u32;
                if dom.fixed[i] {
                    fixed.push(nodes.len() as u32);
                }
                nodes.push(dom.positions[i]);
            }
        }
        let mut bond_new = vec![u32::MAX; lattice_bonds.len()];
        let mut bonds = Vec::new();
        for (b, &(i, j)) in lattice_bonds.iter().enumerate() {
            if present[b] {
                bond_new[b] = bonds.len() as u32;
                let len0 = dist(dom.positions[i], dom.positions[j]);
                bonds.push(Bond {
                    i: new_index[i],
                    j: new_index[j],
                    rest: if protected[b] { rest[b] * len0 } else { len0 },
                    k: 1.0,
                });
            }
        }
        let mut dipoles = Vec::new();
        for (c, outer, radial) in hexagons {
            if reached[c] {
                dipoles.push(Dipole {
                    center: new_index[c],
                    outer: outer.iter().map(|&o| new_index[o]).collect(),
                    bonds: radial.iter().map(|&rb| bond_new[rb]).collect(),
                });
            } else {
                info.dropped_dipoles += 1;
            }
        }
        // Hinges between collinear pairs of present bonds.
        let mut triplets = Vec::new();
        if scene.kappa > 0.0 {
            for (i, &(a, b)) in dom.coords.iter().enumerate() {
                if !keep[i] {
                    continue;
                }
                for (da, db) in DIRS {
                    let (Some(j), Some(k)) =
                        (dom.index((a - da, b - db)), dom.index((a + da, b + db)))
                    else {
                        continue;
                    };
                    if dom.fixed[i] && dom.fixed[j] && dom.fixed[k] {
                        continue;
                    }
                    if present[find(i, j)] && present[find(i, k)] {
                        triplets.push(Triplet {
                            j: new_index[j],
                            i: new_index[i],
                            k: new_index[k],
                            c: scene.kappa,
                        });
                    }
                }
            }
        }
        Ok(Network {
            nodes,
            fixed,
            bonds,
            triplets,
            dipoles,
            steps: scene.steps,
            info,
        })
    }
}

/// Bernoulli dilution of the lattice bonds `bonds` of `dom`, before dipoles and pruning. Bonds
/// between two clamped nodes are always present; bonds with both ends inside R1 draw from the
/// inner-network stream, all others from the outer-annulus stream, one draw per bond in lattice
/// order, so changing one index leaves the other part unchanged and neither depends on dipoles.
pub fn dilute(dom: &Domain, bonds: &[(usize, usize)], scene: &Scene) -> Vec<bool> {
    let inside = |i: usize| dom.radius(i) <= scene.r1;
    let mut inner_rng = stream(scene.seed, Purpose::InnerNetwork, scene.inner, 0);
    let mut outer_rng = stream(scene.seed, Purpose::OuterAnnulus, scene.annulus, 0);
    bonds
        .iter()
        .map(|&(i, j)| {
            if dom.fixed[i] && dom.fixed[j] {
                true
            } else if inside(i) && inside(j) {
                inner_rng.random::<f64>() < scene.p
            } else {
                outer_rng.random::<f64>() < scene.p
            }
        })
        .collect()
}

fn dist(p: [f64; 2], q: [f64; 2]) -> f64 {
    ((q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2)).sqrt()
}

/// Candidate dipole centres: |X| <= R1, with the whole hexagon in the domain and off the ring.
pub fn candidate_centres(dom: &Domain, r1: f64) -> Vec<usize> {
    (0..dom.len())
        .filter(|&i| {
            let (a, b) = dom.coords[i];
            dom.radius(i) <= r1
                && !dom.fixed[i]
                && neighbours(a, b)
                    .iter()
                    .all(|&n| dom.index(n).is_some_and(|m| !dom.fixed[m]))
        })
        .collect()
}

/// Random sequential addition of dipole centres, drawn uniformly from the candidates whose
/// hexagon shares no node with an earlier one (lattice distance >= 3). Draws depend only on the
/// placement stream, so the first k centres are the same for every N_d >= k.
fn place_dipoles(dom: &Domain, scene: &Scene) -> Result<Vec<usize>> {
    let mut valid = candidate_centres(dom, scene.r1);
    let mut rng = stream(scene.seed, Purpose::DipolePlacement, scene.placement, 0);
    let mut centres = Vec::with_capacity(scene.nd);
    let mut jammed_at = None;
    while centres.len() < scene.nd || jammed_at.is_none() {
        if valid.is_empty() {
            jammed_at = Some(centres.len());
            break;
        }
        if centres.len() == scene.nd {
            break;
        }
        let c = valid[rng.random_range(0..valid.len())];
        centres.push(c);
        valid.retain(|&v| hex_distance(dom.coords[v], dom.coords[c]) >= 3);
    }
    match jammed_at {
        Some(k) if k < scene.nd => Err(Error::TooManyDipoles {
            asked: scene.nd,
            reason: format!(
                "at most {k} fit in R1 = {} with this placement (random sequential placement of \
                 disjoint hexagons jams there); ask for N_d <= {k} or a larger R1",
                scene.r1
            ),
        }),
        _ => Ok(centres),
    }
}

/// Removes dangling bonds iteratively: a free node with exactly one bond loses it, unless the
/// bond is a radial dipole bond. Returns the number of bonds removed.
fn prune_dangling(
    n: usize,
    bonds: &[(usize, usize)],
    present: &mut [bool],
    protected: &[bool],
    fixed: &[bool],
) -> usize {
    let mut incident: Vec<Vec<usize>> = vec![Vec::new(); n];
    for (b, &(i, j)) in bonds.iter().enumerate() {
        if present[b] {
            incident[i].push(b);
            incident[j].push(b);
        }
    }
    let mut degree: Vec<usize> = incident.iter().map(Vec::len).collect();
    let mut queue: VecDeque<usize> = (0..n).filter(|&i| degree[i] == 1 && !fixed[i]).collect();
    let mut removed = 0;
    while let Some(v) = queue.pop_front() {
        if degree[v] != 1 || fixed[v] {
            continue;
        }
        let Some(&b) = incident[v].iter().find(|&&b| present[b]) else {
            continue;
        };
        if protected[b] {
            continue;
        }
        present[b] = false;
        removed += 1;
        let (i, j) = bonds[b];
        let other = if i == v { j } else { i };
        degree[v] -= 1;
        degree[other] -= 1;
        if degree[other] == 1 && !fixed[other] {
            queue.push_back(other);
        }
    }
    removed
}

/// Flags the nodes connected through present bonds to a clamped node.
fn reaches_boundary(
    n: usize,
    bonds: &[(usize, usize)],
    present: &[bool],
    fixed: &[bool],
) -> Vec<bool> {
    let mut adj: Vec<Vec<usize>> = vec![Vec::new(); n];
    for (b, &(i, j)) in bonds.iter().enumerate() {
        if present[b] {
            adj[i].push(j);
            adj[j].push(i);
        }
    }
    let mut seen = fixed.to_vec();
    let mut queue: VecDeque<usize> = (0..n).filter(|&i| fixed[i]).collect();
    while let Some(v) = queue.pop_front() {
        for &w in &adj[v] {
            if !seen[w] {
                seen[w] = true;
                queue.push_back(w);
            }
        }
    }
    seen
}
