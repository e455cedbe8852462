//! The triangular lattice (spacing r0 = 1) and the disk-shaped domain cut from it.
//!
//! Node (a, b) sits at X = a e1 + b e2 with e1 = (1, 0), e2 = (1/2, sqrt(3)/2); the origin is a
//! lattice node. The domain holds the nodes with |X| < R2 + dr; those with R2 - dr <= |X| form
//! the clamped boundary ring (paper Appendix B; dr = 0.5 reproduces the paper's node counts).

use std::collections::HashMap;

/// sqrt(3)/2.
pub const H: f64 = 0.866_025_403_784_438_6;

/// The three bond directions in lattice steps: e1, e2, e2 - e1. Their negatives complete the six.
pub const DIRS: [(i32, i32); 3] = [(1, 0), (0, 1), (-1, 1)];

/// Position of lattice node (a, b).
#[inline]
pub fn position(a: i32, b: i32) -> [f64; 2] {
    [a as f64 + 0.5 * b as f64, b as f64 * H]
}

/// Lattice distance (number of bonds on the shortest lattice path) between two nodes.
pub fn hex_distance(p: (i32, i32), q: (i32, i32)) -> i32 {
    let da = p.0 - q.0;
    let db = p.1 - q.1;
    (da.abs() + db.abs() + (da + db).abs()) / 2
}

/// The six neighbours of (a, b), in counter-clockwise order starting along +x.
pub fn neighbours(a: i32, b: i32) -> [(i32, i32); 6] {
    [
        (a + 1, b),
        (a, b + 1),
        (a - 1, b + 1),
        (a - 1, b),
        (a, b - 1),
        (a + 1, b - 1),
    ]
}

/// The lattice nodes of the disk |X| < r2 + dr, with index lookup.
#[derive(Clone, Debug)]
pub struct Domain {
    /// Lattice coordinates of each node, in a fixed order (by b, then a).
    pub coords: Vec<(i32, i32)>,
    /// Reference positions.
    pub positions: Vec<[f64; 2]>,
    /// Clamped boundary ring: R2 - dr <= |X| < R2 + dr.
    pub fixed: Vec<bool>,
    index: HashMap<(i32, i32), usize>,
}

impl Domain {
    pub fn disk(r2: f64, dr: f64) -> Domain {
        let outer = r2 + dr;
        let m = (outer / H).ceil() as i32 + 2;
        let mut coords = Vec::new();
        for b in -m..=m {
            for a in -2 * m..=2 * m {
                let [x, y] = position(a, b);
                if (x * x + y * y).sqrt() < outer {
                    coords.push((a, b));
                }
            }
        }
        let positions: Vec<[f64; 2]> = coords.iter().map(|&(a, b)| position(a, b)).collect();
        let fixed = positions
            .iter()
            .map(|p| (p[0] * p[0] + p[1] * p[1]).sqrt() >= r2 - dr)
            .collect();
        let index = coords.iter().enumerate().map(|(i, &c)| (c, i)).collect();
        Domain {
            coords,
            positions,
            fixed,
            index,
        }
    }

    pub fn len(&self) -> usize {
        self.coords.len()
    }

    pub fn is_empty(&self) -> bool {
        self.coords.is_empty()
    }

    pub fn index(&self, c: (i32, i32)) -> Option<usize> {
        self.index.get(&c).copied()
    }

    pub fn radius(&self, i: usize) -> f64 {
        let [x, y] = self.positions[i];
        (x * x + y * y).sqrt()
    }

    /// All lattice bonds (i < j not required; each bond once) in a fixed order: by node, then by
    /// direction. Returns (i, j) with j = i + DIRS[d].
    pub fn bonds(&self) -> Vec<(usize, usize)> {
        let mut out = Vec::new();
        for (i, &(a, b)) in self.coords.iter().enumerate() {
            for (da, db) in DIRS {
                if let Some(j) = self.index((a + da, b + db)) {
                    out.push((i, j));
                }
            }
        }
        out
    }
}
