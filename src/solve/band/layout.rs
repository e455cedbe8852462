//! The node ordering of the band storage and what follows from it: each free node's first DOF,
//! the half-bandwidth, and each node's incident terms in assembly order.
//!
//! Two orderings ([`BandOrdering`]): lattice rows (free nodes sorted by y, then x) and reverse
//! Cuthill–McKee on the coupling graph (bonds and hinges: a hinge couples its outer nodes, two
//! lattice steps apart). A hinge along a fiber that crosses rows couples nodes two rows apart, so
//! under the row ordering the half-bandwidth is about four rows' worth of DOFs, not two.

use crate::model::energy::Terms;
use std::collections::VecDeque;

const NONE: u32 = u32::MAX;

/// How the free nodes are numbered in the band.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum BandOrdering {
    /// Row by row along the lattice (y, then x): the default.
    #[default]
    Rows,
    /// Reverse Cuthill–McKee on the coupling graph.
    Rcm,
}

impl BandOrdering {
    pub const ALL: [BandOrdering; 2] = [BandOrdering::Rows, BandOrdering::Rcm];

    pub fn name(self) -> &'static str {
        match self {
            BandOrdering::Rows => "rows",
            BandOrdering::Rcm => "rcm",
        }
    }
}

/// A term incident on a node, in assembly order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Incident {
    Bond(u32),
    Hinge(u32),
}

/// The band structure of one realization: DOF numbering, half-bandwidth and incidence lists.
#[derive(Clone, Debug, PartialEq)]
pub struct BandLayout {
    /// Free DOFs (twice the free nodes).
    pub n: usize,
    /// Half-bandwidth in DOFs: entry (i, j) is stored when |i - j| <= bw.
    pub bw: usize,
    /// First DOF of each node (x; y is the next), NONE for clamped nodes.
    dof: Vec<u32>,
    inc_ptr: Vec<u32>,
    inc: Vec<Incident>,
}

/// The node pairs every term couples (both ends of a bond; all three pairs of a hinge).
fn couplings<T>(t: &Terms<T>) -> impl Iterator<Item = (usize, usize)> + '_ {
    let bonds = (0..t.bi.len()).map(|b| (t.bi[b] as usize, t.bj[b] as usize));
    let hinges = (0..t.tj.len()).flat_map(|m| {
        let (j, i, k) = (t.tj[m] as usize, t.ti[m] as usize, t.tk[m] as usize);
        [(j, i), (i, k), (j, k)]
    });
    bonds.chain(hinges)
}

/// Free nodes row by row: ascending y (to 1e-6), then ascending x.
pub fn order_rows(nodes: &[[f64; 2]], free: &[bool]) -> Vec<u32> {
    let mut v: Vec<u32> = (0..nodes.len() as u32)
        .filter(|&i| free[i as usize])
        .collect();
    let key = |i: u32| {
        let p = nodes[i as usize];
        ((p[1] * 1e6).round() as i64, p[0])
    };
    v.sort_by(|&a, &b| {
        let (ka, kb) = (key(a), key(b));
        ka.0.cmp(&kb.0).then(ka.1.total_cmp(&kb.1))
    });
    v
}

/// Free nodes in reverse Cuthill–McKee order of the coupling graph; each connected component
/// starts from its free node of smallest degree (lowest index on ties), isolated nodes last.
pub fn order_rcm<T>(t: &Terms<T>) -> Vec<u32> {
    let nn = t.n_nodes;
    let mut adj: Vec<Vec<u32>> = vec![Vec::new(); nn];
    for (a, b) in couplings(t) {
        if a != b && t.free[a] && t.free[b] {
            adj[a].push(b as u32);
            adj[b].push(a as u32);
        }
    }
    for a in adj.iter_mut() {
        a.sort_unstable();
        a.dedup();
    }
    let mut seen = vec![false; nn];
    let mut out = Vec::new();
    let mut starts: Vec<u32> = (0..nn as u32).filter(|&i| t.free[i as usize]).collect();
    starts.sort_by_key(|&i| (adj[i as usize].len(), i));
    for &s in &starts {
        if seen[s as usize] {
            continue;
        }
        seen[s as usize] = true;
        let mut q = VecDeque::from([s]);
        while let Some(x) = q.pop_front() {
            out.push(x);
            let mut nb: Vec<u32> = adj[x as usize]
                .iter()
                .copied()
                .filter(|&y| !seen[y as usize])
                .collect();
            nb.sort_by_key(|&y| (adj[y as usize].len(), y));
            for y in nb {
                seen[y as usize] = true;
                q.push_back(y);
            }
        }
    }
    out.reverse();
    out
}

impl BandLayout {
    /// The layout of `t` (reference positions `nodes`) under `ordering`.
    pub fn new<T>(nodes: &[[f64; 2]], t: &Terms<T>, ordering: BandOrdering) -> BandLayout {
        let order = match ordering {
            BandOrdering::Rows => order_rows(nodes, &t.free),
            BandOrdering::Rcm => order_rcm(t),
        };
        BandLayout::from_order(&order, t)
    }

    /// The layout that numbers the free nodes of `t` in `order` (every free node once).
    pub fn from_order<T>(order: &[u32], t: &Terms<T>) -> BandLayout {
        let nn = t.n_nodes;
        let mut dof = vec![NONE; nn];
        for (p, &i) in order.iter().enumerate() {
            assert!(t.free[i as usize], "node {i} is clamped");
            assert_eq!(dof[i as usize], NONE, "node {i} twice");
            dof[i as usize] = 2 * p as u32;
        }
        assert_eq!(
            order.len(),
            t.free.iter().filter(|&&f| f).count(),
            "every free node numbered"
        );
        let mut bw = 1;
        for (a, b) in couplings(t) {
            let (da, db) = (dof[a], dof[b]);
            if da != NONE && db != NONE {
                bw = bw.max(da.abs_diff(db) as usize + 1);
            }
        }
        // Incidence: bonds by index, then hinges by index (the batch CSR's order).
        let mut lists: Vec<Vec<Incident>> = vec![Vec::new(); nn];
        for b in 0..t.bi.len() {
            lists[t.bi[b] as usize].push(Incident::Bond(b as u32));
            lists[t.bj[b] as usize].push(Incident::Bond(b as u32));
        }
        for m in 0..t.tj.len() {
            for x in [t.tj[m], t.ti[m], t.tk[m]] {
                lists[x as usize].push(Incident::Hinge(m as u32));
            }
        }
        let mut inc_ptr = vec![0u32];
        let mut inc = Vec::new();
        for l in lists {
            inc.extend(l);
            inc_ptr.push(inc.len() as u32);
        }
        BandLayout {
            n: 2 * order.len(),
            bw: bw.min((2 * order.len()).saturating_sub(1)).max(1),
            dof,
            inc_ptr,
            inc,
        }
    }

    /// The same layout stored with a wider band (a batch's common half-bandwidth).
    pub fn widened(mut self, bw: usize) -> BandLayout {
        assert!(
            bw >= self.bw,
            "a band cannot be narrowed below its couplings"
        );
        self.bw = bw;
        self
    }

    /// First DOF of `node`, None when it is clamped.
    #[inline]
    pub fn dof(&self, node: usize) -> Option<usize> {
        let d = self.dof[node];
        (d != NONE).then_some(d as usize)
    }

    /// First DOF per node (`u32::MAX` for clamped nodes), as the device reads it.
    pub fn dofs(&self) -> &[u32] {
        &self.dof
    }

    /// The terms incident on `node`, bonds by index then hinges by index.
    pub fn incident(&self, node: usize) -> &[Incident] {
        &self.inc[self.inc_ptr[node] as usize..self.inc_ptr[node + 1] as usize]
    }

    /// Scatters a free-DOF vector into an all-node one (zero on clamped nodes).
    pub fn scatter(&self, free: &[f64], full: &mut [f64]) {
        for (i, &d) in self.dof.iter().enumerate() {
            let (x, y) = if d != NONE {
                (free[d as usize], free[d as usize + 1])
            } else {
                (0.0, 0.0)
            };
            full[2 * i] = x;
            full[2 * i + 1] = y;
        }
    }

    /// The free-DOF part of an all-node vector.
    pub fn gather(&self, full: &[f64], out: &mut [f64]) {
        for (i, &d) in self.dof.iter().enumerate() {
            if d != NONE {
                out[d as usize] = full[2 * i];
                out[d as usize + 1] = full[2 * i + 1];
            }
        }
    }
}
