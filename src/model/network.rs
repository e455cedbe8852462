//! One realization: reference positions, bonds with rest lengths and stiffnesses, bending
//! triplets, the clamped set and the dipoles. Built from a [`Scene`] (paper Sec. 2 and
//! Appendix B) or read from a network JSON file.
//!
//! Length: the builder's stages (dilution, pruning, floating clusters, renumbering, dipole
//! placement and its jamming limit) are one construction in the order the paper gives it;
//! splitting them across files would separate each stage from the invariants the next relies on.

use crate::error::{Error, Result};
use crate::model::lattice::{hex_distance, neighbours, Domain, DIRS};
use crate::model::rng::{stream, Purpose};
use crate::model::rules::Rules;
use crate::model::scene::{Model, Scene};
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

/// A contractile unit: centre node, its outer nodes and its radial bonds (indices); six of each
/// unless rule `prune-all` removed dangling arms (an arm's outer node goes with its bond).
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
    /// Forced dipole bonds (radial and second-shell) that dangling-bond removal took out (only
    /// under rule `prune-all`; included in `dropped_bonds`).
    #[serde(default)]
    pub dropped_dipole_bonds: usize,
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
    /// The rules the network was built with; `ring-dfar` and `sign-error` also act on the solve
    /// and the observables.
    pub rules: Rules,
    /// The lattice's centre node (at the origin), if it is in the network: the reference point
    /// of D_far under rule `ring-dfar`.
    pub centre: Option<u32>,
    /// The clamped ring R2 - dr <= |X| < R2 + dr, ascending: the clamped nodes unless rule
    /// `outer-patch` added clamped nodes beyond it. D_far sums over it under `ring-dfar`.
    pub ring: Vec<u32>,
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

    /// Builds the realization of `scene` (validated first), under `scene.rules`: the lattice
    /// domain, diluted; the dipoles placed and their bonds forced; dangling bonds pruned and
    /// components that do not reach the clamped ring dropped; the rest renumbered.
    pub fn build(scene: &Scene) -> Result<Network> {
        scene.validate()?;
        let rules = scene.rules;
        let dom = if rules.outer_patch {
            Domain::with_patch(scene.r2, scene.dr)
        } else {
            Domain::disk(scene.r2, scene.dr)
        };
        let lattice_bonds = dom.bonds();
        let bond_of: HashMap<(usize, usize), usize> = lattice_bonds
            .iter()
            .enumerate()
            .map(|(b, &(i, j))| ((i.min(j), i.max(j)), b))
            .collect();
        let mut present = dilute(&dom, &lattice_bonds, scene);
        if rules.prune_all {
            // Bonds between ring nodes take part in the dangling-bond pass as drawn; they are
            // forced on after it.
            let mut rng = stream(scene.seed, Purpose::RingBonds, scene.annulus, 0);
            for (b, &(i, j)) in lattice_bonds.iter().enumerate() {
                if dom.ring[i] && dom.ring[j] {
                    present[b] = rng.random::<f64>() < scene.p;
                }
            }
        }
        let centres = place_dipoles(&dom, scene)?;
        let forced = force_dipole_bonds(&dom, &bond_of, &centres, scene, &mut present);

        let n = dom.len();
        let mut info = BuildInfo {
            n_domain: (0..n).filter(|&i| !dom.beyond(i)).count(),
            ..BuildInfo::default()
        };
        prune(
            &dom,
            &lattice_bonds,
            &forced,
            rules,
            &mut present,
            &mut info,
        );
        let reached = reaches_boundary(n, &lattice_bonds, &present, &dom.fixed);
        drop_floating(&dom, &lattice_bonds, &reached, &mut present, &mut info);
        let kept = Kept::of(&dom, &lattice_bonds, &present, &mut info);
        let (bonds, bond_new) =
            renumber_bonds(&dom, &lattice_bonds, &present, &forced, &kept, scene);
        let mut dipoles = Vec::new();
        for (c, outer, radial) in forced.hexagons {
            if !reached[c] {
                info.dropped_dipoles += 1;
                continue;
            }
            let arms: Vec<(usize, usize)> = outer
                .into_iter()
                .zip(radial)
                .filter(|&(_, rb)| present[rb])
                .collect();
            dipoles.push(Dipole {
                center: kept.new_index[c],
                outer: arms.iter().map(|&(o, _)| kept.new_index[o]).collect(),
                bonds: arms.iter().map(|&(_, rb)| bond_new[rb]).collect(),
            });
        }
        let triplets = hinges(
            &dom,
            &bond_of,
            &present,
            &kept.keep,
            &kept.new_index,
            scene.kappa,
        );
        let centre = dom
            .index((0, 0))
            .map(|c| kept.new_index[c])
            .filter(|&c| c != u32::MAX);
        Ok(Network {
            nodes: kept.nodes,
            fixed: kept.fixed,
            bonds,
            triplets,
            dipoles,
            steps: scene.steps,
            info,
            rules,
            centre,
            ring: kept.ring,
        })
    }
}

/// Removes dangling bonds: by the paper's rules never a forced dipole bond nor one at a clamped
/// node; under rule `prune-all` any bond, counting the dipole bonds it takes out, after which the
/// bonds between ring nodes are forced on.
fn prune(
    dom: &Domain,
    lattice_bonds: &[(usize, usize)],
    forced: &Forced,
    rules: Rules,
    present: &mut [bool],
    info: &mut BuildInfo,
) {
    let n = dom.len();
    if rules.prune_all {
        let none = vec![false; lattice_bonds.len()];
        let no_clamp = vec![false; n];
        let before: Vec<bool> = present.to_vec();
        info.dropped_bonds += prune_dangling(n, lattice_bonds, present, &none, &no_clamp);
        info.dropped_dipole_bonds = (0..lattice_bonds.len())
            .filter(|&b| forced.protected[b] && before[b] && !present[b])
            .count();
        for (b, &(i, j)) in lattice_bonds.iter().enumerate() {
            if dom.ring[i] && dom.ring[j] {
                present[b] = true;
            }
        }
    } else {
        info.dropped_bonds +=
            prune_dangling(n, lattice_bonds, present, &forced.protected, &dom.fixed);
    }
}

/// Drops the bonds of components that do not reach the clamped boundary (`reached`: per node),
/// and the bonds between two nodes beyond the ring.
fn drop_floating(
    dom: &Domain,
    lattice_bonds: &[(usize, usize)],
    reached: &[bool],
    present: &mut [bool],
    info: &mut BuildInfo,
) {
    for (b, &(i, j)) in lattice_bonds.iter().enumerate() {
        // A bond touching a node beyond the ring ends a hinge on a free node only if its other
        // end is on the ring; bonds between two nodes beyond carry nothing and are dropped.
        let inert = dom.beyond(i) && dom.beyond(j);
        if present[b] && (!reached[i] || inert) {
            present[b] = false;
            if !inert {
                info.dropped_bonds += 1;
            }
        }
    }
}

/// The nodes a network keeps (the clamped ring and every node that still carries a bond),
/// renumbered in lattice order.
struct Kept {
    /// Per lattice node.
    keep: Vec<bool>,
    /// Per lattice node: its index in the network, u32::MAX if dropped.
    new_index: Vec<u32>,
    nodes: Vec<[f64; 2]>,
    fixed: Vec<u32>,
    ring: Vec<u32>,
}

impl Kept {
    fn of(
        dom: &Domain,
        lattice_bonds: &[(usize, usize)],
        present: &[bool],
        info: &mut BuildInfo,
    ) -> Kept {
        let n = dom.len();
        let mut degree = vec![0usize; n];
        for (b, &(i, j)) in lattice_bonds.iter().enumerate() {
            if present[b] {
                degree[i] += 1;
                degree[j] += 1;
            }
        }
        let keep: Vec<bool> = (0..n).map(|i| dom.ring[i] || degree[i] > 0).collect();
        info.dropped_nodes = (0..n).filter(|&i| !keep[i] && !dom.beyond(i)).count();
        let mut new_index = vec![u32::MAX; n];
        let mut nodes = Vec::new();
        let mut fixed = Vec::new();
        let mut ring = Vec::new();
        for i in 0..n {
            if keep[i] {
                new_index[i] = nodes.len() as u32;
                if dom.fixed[i] {
                    fixed.push(nodes.len() as u32);
                }
                if dom.ring[i] {
                    ring.push(nodes.len() as u32);
                }
                nodes.push(dom.positions[i]);
            }
        }
        Kept {
            keep,
            new_index,
            nodes,
            fixed,
            ring,
        }
    }
}

/// The present bonds in lattice order between the kept nodes, the ramped ones at the dipole
/// rest length; and per lattice bond its index among them (u32::MAX if absent).
fn renumber_bonds(
    dom: &Domain,
    lattice_bonds: &[(usize, usize)],
    present: &[bool],
    forced: &Forced,
    kept: &Kept,
    scene: &Scene,
) -> (Vec<Bond>, Vec<u32>) {
    let mut bond_new = vec![u32::MAX; lattice_bonds.len()];
    let mut bonds = Vec::new();
    for (b, &(i, j)) in lattice_bonds.iter().enumerate() {
        if present[b] {
            bond_new[b] = bonds.len() as u32;
            let len0 = dist(dom.positions[i], dom.positions[j]);
            bonds.push(Bond {
                i: kept.new_index[i],
                j: kept.new_index[j],
                rest: if forced.ramped[b] {
                    scene.rest * len0
                } else {
                    len0
                },
                k: 1.0,
            });
        }
    }
    (bonds, bond_new)
}

/// The dipoles' forced bonds, per lattice bond: `protected` from the paper's dangling-bond pass
/// (radial and second-shell bonds), `ramped` to the dipole rest length (radial bonds; under
/// `p1-transverse` also model 1's transverse bonds at p = 1), and per dipole (centre, outer
/// nodes, radial bonds) as lattice indices.
struct Forced {
    protected: Vec<bool>,
    ramped: Vec<bool>,
    hexagons: Vec<(usize, Vec<usize>, Vec<usize>)>,
}

/// Forces each dipole's bonds on (and its transverse bonds on, off or drawn, by model), in the
/// authors' order: radial, second shell (rule `second-shell`), transverse. The three sets never
/// overlap, within one dipole or between two (hexagons share no node).
fn force_dipole_bonds(
    dom: &Domain,
    bond_of: &HashMap<(usize, usize), usize>,
    centres: &[usize],
    scene: &Scene,
    present: &mut [bool],
) -> Forced {
    let find = |i: usize, j: usize| bond_of[&(i.min(j), i.max(j))];
    let nb = present.len();
    let mut f = Forced {
        protected: vec![false; nb],
        ramped: vec![false; nb],
        hexagons: Vec::with_capacity(centres.len()),
    };
    let keep_transverse = scene.rules.p1_transverse && scene.model == Model::M1 && scene.p == 1.0;
    for (rank, &c) in centres.iter().enumerate() {
        let (a, b) = dom.coords[c];
        let ring = neighbours(a, b);
        let outer: Vec<usize> = ring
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
            f.protected[rb] = true;
            f.ramped[rb] = true;
            radial.push(rb);
            if scene.rules.second_shell {
                // n1 = c + d -> n2 = c + 2d; n2 lies within R1 + 2 < R2 - dr, in the domain.
                let (na, nb2) = ring[m];
                let n2 = (2 * na - a, 2 * nb2 - b);
                let j = dom.index(n2).expect("second-shell nodes lie in the domain");
                let sb = find(outer[m], j);
                present[sb] = true;
                f.protected[sb] = true;
            }
            let tb = find(outer[m], outer[(m + 1) % 6]);
            present[tb] = match scene.model {
                Model::M1 if keep_transverse => {
                    f.protected[tb] = true;
                    f.ramped[tb] = true;
                    true
                }
                Model::M1 => false,
                Model::M2 => trng.random::<f64>() < scene.p,
                Model::M3 => true,
            };
        }
        f.hexagons.push((c, outer, radial));
    }
    f
}

/// Hinges between collinear pairs of present bonds at every kept node (none when kappa = 0);
/// a hinge whose three nodes are all clamped is left out.
fn hinges(
    dom: &Domain,
    bond_of: &HashMap<(usize, usize), usize>,
    present: &[bool],
    keep: &[bool],
    new_index: &[u32],
    kappa: f64,
) -> Vec<Triplet> {
    let find = |i: usize, j: usize| bond_of[&(i.min(j), i.max(j))];
    let mut triplets = Vec::new();
    if kappa <= 0.0 {
        return triplets;
    }
    for (i, &(a, b)) in dom.coords.iter().enumerate() {
        if !keep[i] {
            continue;
        }
        for (da, db) in DIRS {
            let (Some(j), Some(k)) = (dom.index((a - da, b - db)), dom.index((a + da, b + db)))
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
                    c: kappa,
                });
            }
        }
    }
    triplets
}

/// Bernoulli dilution of the lattice bonds `bonds` of `dom`, before dipoles and pruning. Bonds
/// between two ring nodes are always present; bonds with both ends inside R1 draw from the
/// inner-network stream, bonds touching a node beyond the ring (rule `outer-patch`) from a stream
/// of their own, all others from the outer-annulus stream, one draw per bond in lattice order, so
/// changing one index leaves the other parts unchanged and neither depends on dipoles.
pub fn dilute(dom: &Domain, bonds: &[(usize, usize)], scene: &Scene) -> Vec<bool> {
    let inside = |i: usize| dom.radius(i) <= scene.r1;
    let mut inner_rng = stream(scene.seed, Purpose::InnerNetwork, scene.inner, 0);
    let mut outer_rng = stream(scene.seed, Purpose::OuterAnnulus, scene.annulus, 0);
    let mut patch_rng = stream(scene.seed, Purpose::OuterPatch, scene.annulus, 0);
    bonds
        .iter()
        .map(|&(i, j)| {
            if dom.ring[i] && dom.ring[j] {
                true
            } else if dom.beyond(i) || dom.beyond(j) {
                patch_rng.random::<f64>() < scene.p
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
pub(crate) fn candidate_centres(dom: &Domain, r1: f64) -> Vec<usize> {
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
