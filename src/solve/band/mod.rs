//! Band linear algebra of Newton: the free-DOF Hessian in band storage, its shifted Cholesky
//! factorisation and the two triangular solves, written as the CPU twins of the device kernels
//! (`shaders/band_assemble.wgsl`, `band_factor.wgsl`, `band_solve.wgsl`; `gpu::band`).
//!
//! Why a band: a batch of realizations of one domain shares one node ordering ([`BandLayout`])
//! and one half-bandwidth, so every realization's factorisation is the same loop over the same
//! index ranges, missing bonds and hinges being zeros. That uniformity is what a GPU runs well;
//! the CPU Newton's sparse factor (2x2-block simplicial, `solve/newton/block.rs`) is faster on
//! one core but has a pattern of its own per realization.
//!
//! Storage ([`Band`]): the lower triangle by columns, entry (i, j) with j <= i <= j + bw at
//! `a[j * (bw + 1) + (i - j)]`; rows past the end of the matrix are padding (zero).
//!
//! Every function here fixes the order of its floating-point operations, and the kernels do the
//! same operations in the same order (per entry: contributions in ascending column order for the
//! factorisation, ascending incidence order for the assembly), so a kernel and its twin differ only
//! where the driver fuses a multiply-add.

mod layout;

pub use layout::*;

use crate::model::energy::Terms;
use crate::model::network::Network;
use crate::real::Real;
use crate::solve::newton::Linear;
use crate::solve::newton::{bond_block, triplet_block, LAMBDA_MAX, LAMBDA_MIN};
use std::sync::Mutex;

/// A symmetric band matrix (lower triangle stored by columns) of order `n` and half-bandwidth
/// `bw`.
#[derive(Clone, Debug, PartialEq)]
pub struct Band {
    pub n: usize,
    pub bw: usize,
    pub a: Vec<f64>,
}

impl Band {
    pub fn zeros(n: usize, bw: usize) -> Band {
        Band {
            n,
            bw,
            a: vec![0.0; n * (bw + 1)],
        }
    }

    /// Stored slot of entry (i, j), j <= i <= j + bw.
    #[inline]
    pub fn slot(&self, i: usize, j: usize) -> usize {
        debug_assert!(j <= i && i - j <= self.bw);
        j * (self.bw + 1) + (i - j)
    }

    /// Entry (i, j) of the symmetric matrix (zero outside the band).
    pub fn get(&self, i: usize, j: usize) -> f64 {
        let (i, j) = if i >= j { (i, j) } else { (j, i) };
        if i - j > self.bw {
            0.0
        } else {
            self.a[self.slot(i, j)]
        }
    }

    /// y = A x for the symmetric matrix.
    pub fn mul(&self, x: &[f64], y: &mut [f64]) {
        y.iter_mut().for_each(|v| *v = 0.0);
        for j in 0..self.n {
            y[j] += self.a[self.slot(j, j)] * x[j];
            for i in j + 1..(j + self.bw + 1).min(self.n) {
                let v = self.a[self.slot(i, j)];
                y[i] += v * x[j];
                y[j] += v * x[i];
            }
        }
    }

    /// Largest |diagonal entry| (the shift scale of the Levenberg–Marquardt ladder, as
    /// `Pattern::diag_scale`).
    pub fn diag_scale(&self) -> f64 {
        (0..self.n)
            .map(|j| self.a[self.slot(j, j)].abs())
            .fold(0.0, f64::max)
            .max(f64::MIN_POSITIVE)
    }
}

/// Assembles the free-DOF Hessian at `u` into `band` (twin of `band_assemble`): every free node
/// owns its two columns and adds, for each incident term in incidence order (bonds by index, then
/// hinges by index), the term's 2x2 blocks against every free node of the term on or below the
/// diagonal.
pub fn assemble<T: Real>(l: &BandLayout, t: &Terms<T>, rest: &[T], u: &[T], band: &mut Band) {
    assert_eq!(
        (band.n, band.bw),
        (l.n, l.bw),
        "band sized for another layout"
    );
    band.a.iter_mut().for_each(|v| *v = 0.0);
    for node in 0..t.n_nodes {
        let Some(col) = l.dof(node) else { continue };
        for &term in l.incident(node) {
            match term {
                Incident::Bond(b) => {
                    let blk = bond_block(t, rest, u, b as usize);
                    let nodes = [t.bi[b as usize], t.bj[b as usize]];
                    add_blocks(l, band, col, node, &nodes, |q, p| blk[q][p]);
                }
                Incident::Hinge(m) => {
                    let blk = triplet_block(t, u, m as usize);
                    let m = m as usize;
                    let nodes = [t.tj[m], t.ti[m], t.tk[m]];
                    add_blocks(l, band, col, node, &nodes, |q, p| blk[q][p]);
                }
            }
        }
    }
}

/// Adds the blocks d2E/(du_q du_p) of one term, p the position of `node` (column DOFs `col`,
/// `col + 1`) in `nodes`, to the stored lower entries of those columns.
fn add_blocks(
    l: &BandLayout,
    band: &mut Band,
    col: usize,
    node: usize,
    nodes: &[u32],
    blk: impl Fn(usize, usize) -> [[f64; 2]; 2],
) {
    // A node appears once in a term; its position selects the block column.
    let p = nodes
        .iter()
        .position(|&x| x as usize == node)
        .expect("incident");
    for (q, &nq) in nodes.iter().enumerate() {
        if let Some(row) = l.dof(nq as usize) {
            add_block(&mut band.a, band.bw, row, col, blk(q, p));
        }
    }
}

/// Adds the 2x2 block `h` (rows `row`, `row + 1`; columns `col`, `col + 1`) to the entries of a
/// band (half-bandwidth `bw`, values `a`) on and below the diagonal, column by column.
pub fn add_block(a: &mut [f64], bw: usize, row: usize, col: usize, h: [[f64; 2]; 2]) {
    for c in 0..2 {
        for r in 0..2 {
            let (i, j) = (row + r, col + c);
            if i >= j {
                debug_assert!(i - j <= bw, "entry ({i}, {j}) outside the band");
                a[j * (bw + 1) + (i - j)] += h[r][c];
            }
        }
    }
}

/// Copies `h` + mu I into `f` (same shape): the first phase of `band_factor`.
pub fn shift_into(h: &Band, mu: f64, f: &mut Band) {
    assert_eq!((h.n, h.bw), (f.n, f.bw));
    f.a.copy_from_slice(&h.a);
    for j in 0..h.n {
        let s = h.slot(j, j);
        f.a[s] += mu;
    }
}

/// In-place band Cholesky L L^T of `f` (twin of `band_factor`, whose panels keep these
/// operations on every entry in this order), right-looking one column at a time: the pivot,
/// the scaled column, then the rank-one update of the trailing window, column by column. False at the first pivot that is not positive and finite (the
/// matrix is then not positive definite, and `f` holds no usable factor).
pub fn factor(f: &mut Band) -> bool {
    factor_values(f.n, f.bw, &mut f.a)
}

/// [`factor`] on the values `a` of a band of order `n` and half-bandwidth `bw`.
pub fn factor_values(n: usize, bw: usize, a: &mut [f64]) -> bool {
    let w = bw + 1;
    for j in 0..n {
        let d = a[j * w];
        if !(d > 0.0 && d.is_finite()) {
            return false;
        }
        let ljj = d.sqrt();
        a[j * w] = ljj;
        let m = bw.min(n - 1 - j);
        let inv = 1.0 / ljj;
        for i in 1..=m {
            a[j * w + i] *= inv;
        }
        // Column j + k of the window loses l(j + i, j) l(j + k, j) for i >= k.
        for k in 1..=m {
            let lk = a[j * w + k];
            let c = (j + k) * w;
            for i in k..=m {
                a[c + (i - k)] -= a[j * w + i] * lk;
            }
        }
    }
    true
}

/// Factorises `h` + lambda h_max I into `f` with the smallest lambda in {lambda0, 10 lambda0,
/// ...} (from `LAMBDA_MIN` when lambda0 is below it) that succeeds, h_max the largest diagonal
/// entry: the shift ladder of `Pattern::factor_shifted_into`. Returns the lambda used and the
/// number of factorisations tried, or None past `LAMBDA_MAX`.
pub fn factor_shifted(h: &Band, lambda0: f64, f: &mut Band) -> (Option<f64>, u32) {
    let scale = h.diag_scale();
    let mut lambda = lambda0;
    let mut tries = 0;
    loop {
        shift_into(h, lambda * scale, f);
        tries += 1;
        if factor(f) {
            return (Some(lambda), tries);
        }
        lambda = if lambda < LAMBDA_MIN {
            LAMBDA_MIN
        } else {
            lambda * 10.0
        };
        if lambda > LAMBDA_MAX {
            return (None, tries);
        }
    }
}

/// Solves L L^T x = rhs in place with a factor from [`factor`] (twin of `band_solve`): forward
/// by columns (x_j /= l_jj, then x_i -= l_ij x_j below), backward by rows of L
/// (x_j /= l_jj, then x_{j-i} -= l_{j, j-i} x_j).
pub fn solve(f: &Band, x: &mut [f64]) {
    solve_values(f.n, f.bw, &f.a, x)
}

/// [`solve`] with the factor values `l` of order `n` and half-bandwidth `bw`.
pub fn solve_values(n: usize, bw: usize, l: &[f64], x: &mut [f64]) {
    let w = bw + 1;
    assert_eq!(x.len(), n);
    for j in 0..n {
        let xj = x[j] / l[j * w];
        x[j] = xj;
        for i in 1..=bw.min(n - 1 - j) {
            x[j + i] -= l[j * w + i] * xj;
        }
    }
    for j in (0..n).rev() {
        let xj = x[j] / l[j * w];
        x[j] = xj;
        for i in 1..=bw.min(j) {
            x[j - i] -= l[(j - i) * w + i] * xj;
        }
    }
}

/// Multiply-adds of one factorisation of order n and half-bandwidth bw (the pivot column's
/// scaling and the trailing updates; square roots and divisions are n each): a flop is two of
/// them.
pub fn factor_multiply_adds(n: usize, bw: usize) -> u64 {
    (0..n)
        .map(|j| {
            let m = bw.min(n - 1 - j) as u64;
            m + m * (m + 1) / 2
        })
        .sum()
}

/// The band linear algebra on the CPU as Newton's [`Linear`]: the device Newton's arithmetic
/// (assembly at a ramp fraction, the column-at-a-time factorisation, the solves) without a
/// device, for tests and comparisons (one core: 92 ms per W factorisation against faer's 2.5 ms,
/// `results/gpu/band.md`).
pub struct CpuBand {
    layout: BandLayout,
    terms: Terms<f64>,
    /// The assembled Hessian and the last factor.
    mats: Mutex<(Band, Band)>,
}

impl CpuBand {
    /// The band linear algebra of `net` under `ordering`.
    pub fn new(net: &Network, ordering: BandOrdering) -> CpuBand {
        let terms = Terms::<f64>::new(net);
        let layout = BandLayout::new(&net.nodes, &terms, ordering);
        let mats = Mutex::new((
            Band::zeros(layout.n, layout.bw),
            Band::zeros(layout.n, layout.bw),
        ));
        CpuBand {
            layout,
            terms,
            mats,
        }
    }
}

impl Linear for CpuBand {
    fn dofs(&self) -> &[u32] {
        self.layout.dofs()
    }

    fn n(&self) -> usize {
        self.layout.n
    }

    fn assemble(&self, u: Vec<f64>, frac: f64) -> f64 {
        let rest = self.terms.rest_at_fraction(frac);
        let mut m = self.mats.lock().expect("band lock");
        assemble(&self.layout, &self.terms, &rest, &u, &mut m.0);
        m.0.diag_scale()
    }

    fn factor(&self, mu: f64) -> bool {
        let mut m = self.mats.lock().expect("band lock");
        let (h, f) = &mut *m;
        shift_into(h, mu, f);
        factor(f)
    }

    fn solve(&self, rhs: &mut [f64]) {
        let m = self.mats.lock().expect("band lock");
        solve(&m.1, rhs);
    }
}

#[cfg(test)]
mod tests;
