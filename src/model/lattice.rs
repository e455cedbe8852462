//! The triangular lattice (spacing r0 = 1) and the disk-shaped domain cut from it.
//!
//! Node (a, b) sits at X = a e1 + b e2 with e1 = (1, 0), e2 = (1/2, sqrt(3)/2); the origin is a
//! lattice node. The domain holds the nodes with |X| < R2 + dr; those with R2 - dr <= |X| form
//! the clamped boundary ring (paper Appendix B; dr = 0.5 reproduces the paper's node counts).

use std::collections::HashMap;

/// sqrt(3)/2.
pub const H: f64 = 0.866_025_403_784_438_6;

/// The three bond directions in lattice steps: e1, e2, e2 - e1. Their negatives complete the six.
pub(crate) const DIRS: [(i32, i32); 3] = [(1, 0), (0, 1), (-1, 1)];

/// Position of lattice node (a, b).
#[inline]
pub fn position(a: i32, b: i32) -> [f64; 2] {
    [a as f64 + 0.5 * b as f64, b as f64 * H]
}

/// Lattice distance (number of bonds on the shortest lattice path) between two nodes.
pub(crate) fn hex_distance(p: (i32, i32), q: (i32, i32)) -> i32 {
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

/// Side, in nodes, of the authors' square lattice patch for outer radius `r2` (rule
/// `outer-patch`): 2 ceil(1.28 R2), which is their L = 64 at R2 = 25 and L = 128 at R2 = 50.
pub fn patch_side(r2: f64) -> i32 {
    2 * (1.28 * r2).ceil() as i32
}

/// The lattice nodes of the disk |X| < r2 + dr, with index lookup.
#[derive(Clone, Debug)]
pub struct Domain {
    /// Lattice coordinates of each node, in a fixed order (by b, then a).
    pub coords: Vec<(i32, i32)>,
    /// Reference positions.
    pub positions: Vec<[f64; 2]>,
    /// Clamped: R2 - dr <= |X| (the ring, and the nodes beyond it when the domain has a patch).
    pub fixed: Vec<bool>,
    /// The clamped boundary ring: R2 - dr <= |X| < R2 + dr.
    pub ring: Vec<bool>,
    index: HashMap<(i32, i32), usize>,
}

impl Domain {
    pub fn disk(r2: f64, dr: f64) -> Domain {
        Domain::new(r2, dr, false)
    }

    /// The disk plus, after its nodes, every other node of the authors' square patch of
    /// [`patch_side`]^2 nodes around the centre (rule `outer-patch`): all clamped. The disk's
    /// nodes keep their indices and order, so its bonds keep their relative order.
    pub fn with_patch(r2: f64, dr: f64) -> Domain {
        Domain::new(r2, dr, true)
    }

    fn new(r2: f64, dr: f64, patch: bool) -> Domain {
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
        if patch {
            let side = patch_side(r2);
            let h = side / 2;
            let mut beyond = Vec::new();
            for row in 0..side {
                for col in 0..side {
                    // The authors' x = col - [row odd]/2, taken relative to the centre node
                    // (col, row) = (h, h); a = x - b/2 is an integer.
                    let b = row - h;
                    let x2 = 2 * (col - h) - (row & 1) + (h & 1);
                    let a = (x2 - b) / 2;
                    let [x, y] = position(a, b);
                    if (x * x + y * y).sqrt() >= outer {
                        beyond.push((a, b));
                    }
                }
            }
            beyond.sort_by_key(|&(a, b)| (b, a));
            coords.extend(beyond);
        }
        let positions: Vec<[f64; 2]> = coords.iter().map(|&(a, b)| position(a, b)).collect();
        let radius = |p: &[f64; 2]| (p[0] * p[0] + p[1] * p[1]).sqrt();
        let fixed = positions.iter().map(|p| radius(p) >= r2 - dr).collect();
        let ring = positions
            .iter()
            .map(|p| radius(p) >= r2 - dr && radius(p) < outer)
            .collect();
        let index = coords.iter().enumerate().map(|(i, &c)| (c, i)).collect();
        Domain {
            coords,
            positions,
            fixed,
            ring,
            index,
        }
    }

    /// Clamped nodes beyond the ring (only in a domain with a patch).
    pub fn beyond(&self, i: usize) -> bool {
        self.fixed[i] && !self.ring[i]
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
