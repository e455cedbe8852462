//! The Hessian's sparsity structure, found on the node graph: which free nodes share a term.
//!
//! Every term couples all the degrees of freedom of its free nodes, so the free-DOF pattern is
//! the node graph with each node expanded to its (x, y) pair: a bond adds 2 node entries where
//! it adds 16 scalar ones, a hinge 6 where it adds 36. The structure, the ordering's graph and
//! the terms' value slots are all read off the node graph ([`NodeGraph`]), and are what the
//! scalar construction gives (`tests::the_node_graph_gives_the_scalar_structure`).

use crate::model::energy::Terms;
use crate::real::Real;
use faer::Side;

const NONE: u32 = u32::MAX;

/// The free nodes' adjacency under a DOF numbering whose node k has the DOFs 2k, 2k + 1: for
/// each node, the sorted nodes it shares a term with, itself included.
pub(super) struct NodeGraph {
    ptr: Vec<usize>,
    rows: Vec<u32>,
    /// Whether the node is in some term (a node in none has only its diagonal entries).
    in_term: Vec<bool>,
}

impl NodeGraph {
    /// The graph of `t`'s terms under the numbering `dof` (each node's first DOF, NONE for a
    /// clamped node; `n` free DOFs).
    pub(super) fn new<T: Real>(t: &Terms<T>, dof: &[u32], n: usize) -> NodeGraph {
        // Calls `f` with each term's nodes as DOF numbers: bonds, then hinges.
        let terms = |f: &mut dyn FnMut(&[u32])| {
            for b in 0..t.n_bonds() {
                f(&[dof[t.bi[b] as usize], dof[t.bj[b] as usize]]);
            }
            for m in 0..t.n_triplets() {
                f(&[
                    dof[t.tj[m] as usize],
                    dof[t.ti[m] as usize],
                    dof[t.tk[m] as usize],
                ]);
            }
        };
        let m = n / 2;
        let mut in_term = vec![false; m];
        // Each node's candidate neighbours (itself, then every term's, with repeats), counted,
        // placed, then sorted and deduplicated in place.
        let mut start = vec![0usize; m + 1];
        terms(&mut |l| {
            for &a in l.iter().filter(|&&a| a != NONE) {
                let a = a as usize / 2;
                in_term[a] = true;
                start[a + 1] += l.iter().filter(|&&b| b != NONE).count() - 1;
            }
        });
        for k in 0..m {
            start[k + 1] += start[k] + 1;
        }
        let mut all = vec![0u32; start[m]];
        let mut fill: Vec<usize> = start[..m].to_vec();
        for (k, f) in fill.iter_mut().enumerate() {
            all[*f] = k as u32;
            *f += 1;
        }
        terms(&mut |l| {
            for (p, &a) in l.iter().enumerate().filter(|(_, &a)| a != NONE) {
                let a = a as usize / 2;
                for (_, &b) in l.iter().enumerate().filter(|&(q, &b)| q != p && b != NONE) {
                    all[fill[a]] = b / 2;
                    fill[a] += 1;
                }
            }
        });
        let mut ptr = Vec::with_capacity(m + 1);
        let mut rows = Vec::with_capacity(all.len());
        ptr.push(0);
        for k in 0..m {
            let list = &mut all[start[k]..start[k + 1]];
            list.sort_unstable();
            let mut last = u32::MAX;
            for &r in list.iter() {
                if r != last {
                    rows.push(r);
                    last = r;
                }
            }
            ptr.push(rows.len());
        }
        NodeGraph { ptr, rows, in_term }
    }

    /// Node `k`'s sorted neighbours, itself included.
    pub(super) fn neighbours(&self, k: usize) -> &[u32] {
        &self.rows[self.ptr[k]..self.ptr[k + 1]]
    }

    /// Column pointers and sorted row indices of the stored triangle `side` of the free-DOF
    /// pattern.
    pub(super) fn scalar(&self, side: Side) -> (Vec<usize>, Vec<usize>) {
        let m = self.in_term.len();
        let mut col_ptr = Vec::with_capacity(2 * m + 1);
        let mut row_idx = Vec::with_capacity(4 * self.rows.len());
        col_ptr.push(0);
        for k in 0..m {
            for s in 0..2 {
                let c = 2 * k + s;
                for &nr in self.neighbours(k) {
                    for t in 0..2 {
                        let r = 2 * nr as usize + t;
                        let kept = if side == Side::Upper { r <= c } else { r >= c };
                        if kept && (nr as usize != k || r == c || self.in_term[k]) {
                            row_idx.push(r);
                        }
                    }
                }
                col_ptr.push(row_idx.len());
            }
        }
        (col_ptr, row_idx)
    }

    /// The upper triangle of the node graph, each node's list ending with itself: the graph
    /// the node-block ordering orders.
    pub(super) fn upper(&self) -> (Vec<usize>, Vec<usize>) {
        let mut ptr = Vec::with_capacity(self.in_term.len() + 1);
        let mut rows = Vec::with_capacity(self.rows.len());
        ptr.push(0);
        for k in 0..self.in_term.len() {
            rows.extend(
                self.neighbours(k)
                    .iter()
                    .take_while(|&&r| r as usize <= k)
                    .map(|&r| r as usize),
            );
            ptr.push(rows.len());
        }
        (ptr, rows)
    }

    /// The value slots of the 2x2 block of rows r0, r0 + 1 and columns c0, c0 + 1 (row-major;
    /// NONE where the entry is outside the stored triangle `side`) whose column pointers
    /// `col_ptr` are [`NodeGraph::scalar`]'s, for the first DOFs r0, c0 of two nodes sharing a
    /// term.
    #[inline]
    pub(super) fn block_slots(&self, col_ptr: &[usize], side: Side, r0: u32, c0: u32) -> [u32; 4] {
        let (nr, nc) = ((r0 / 2) as usize, (c0 / 2) as usize);
        let list = self.neighbours(nc);
        let at = |k: usize| list.binary_search(&(k as u32)).expect("a neighbour");
        // Each neighbour before the entry's node contributes its two rows; in the lower
        // triangle the column starts at its own node, whose row x is missing from column y.
        let (first, lower) = match side {
            Side::Upper => (2 * at(nr), false),
            Side::Lower => (2 * (at(nr) - at(nc)), true),
        };
        let mut out = [NONE; 4];
        for t in 0..2 {
            for s in 0..2 {
                let (r, c) = (r0 as usize + t, c0 as usize + s);
                if (lower && r >= c) || (!lower && r <= c) {
                    out[2 * t + s] = (col_ptr[c] + first + t - usize::from(lower) * s) as u32;
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::network::Network;
    use crate::model::scene::Scene;

    /// The scalar construction: every term's stored local entries, the diagonal, sorted and
    /// deduplicated per column.
    fn scalar_reference(t: &Terms<f64>, dof: &[u32], n: usize, side: Side) -> Vec<Vec<usize>> {
        let mut cols: Vec<Vec<usize>> = (0..n).map(|c| vec![c]).collect();
        let mut add = |nodes: &[u32]| {
            let l: Vec<u32> = nodes
                .iter()
                .map(|&v| dof[v as usize])
                .filter(|&d| d != NONE)
                .flat_map(|d| [d, d + 1])
                .collect();
            for &r in &l {
                for &c in &l {
                    if (side == Side::Upper && r <= c) || (side == Side::Lower && r >= c) {
                        cols[c as usize].push(r as usize);
                    }
                }
            }
        };
        for b in 0..t.n_bonds() {
            add(&[t.bi[b], t.bj[b]]);
        }
        for m in 0..t.n_triplets() {
            add(&[t.tj[m], t.ti[m], t.tk[m]]);
        }
        for c in cols.iter_mut() {
            c.sort_unstable();
            c.dedup();
        }
        cols
    }

    #[test]
    fn the_node_graph_gives_the_scalar_structure() {
        for (k, r2, p) in [(0u64, 8.0, 0.55), (1, 10.0, 0.4), (2, 6.0, 0.9)] {
            let scene = Scene {
                p,
                ..Scene::small_test(r2, k)
            };
            let net = Network::build(&scene).expect("a network");
            let t = Terms::<f64>::new(&net);
            // A numbering that is not the nodes' order: the free nodes reversed.
            let free: Vec<usize> = (0..t.n_nodes).filter(|&i| t.free[i]).collect();
            let n = 2 * free.len();
            let mut dof = vec![NONE; t.n_nodes];
            for (q, &i) in free.iter().rev().enumerate() {
                dof[i] = 2 * q as u32;
            }
            let g = NodeGraph::new(&t, &dof, n);
            for side in [Side::Upper, Side::Lower] {
                let reference = scalar_reference(&t, &dof, n, side);
                let (col_ptr, row_idx) = g.scalar(side);
                assert_eq!(col_ptr.len(), n + 1);
                for (c, want) in reference.iter().enumerate() {
                    let got = &row_idx[col_ptr[c]..col_ptr[c + 1]];
                    assert_eq!(got, &want[..], "column {c} of {side:?}, network {k}");
                    for (q, &r) in want.iter().enumerate() {
                        // Every entry of two nodes sharing a term has its slot.
                        let (nr, nc) = (r / 2, c / 2);
                        if g.neighbours(nc).contains(&(nr as u32)) && g.in_term[nc] {
                            let (r0, c0) = (2 * nr as u32, 2 * nc as u32);
                            let s = g.block_slots(&col_ptr, side, r0, c0)[2 * (r % 2) + c % 2];
                            assert_eq!(s as usize, col_ptr[c] + q, "slot of ({r}, {c})");
                        }
                    }
                }
            }
            let (ptr, rows) = g.upper();
            let upper = scalar_reference(&t, &dof, n, Side::Upper);
            for k in 0..n / 2 {
                // The nodes of column y's rows (column y's rows cover column x's).
                let mut want: Vec<usize> = upper[2 * k + 1].iter().map(|r| r / 2).collect();
                want.dedup();
                assert_eq!(&rows[ptr[k]..ptr[k + 1]], &want[..], "node {k}");
            }
        }
    }
}
