//! Newton's method with the exact sparse Hessian: the f64 reference solver.
//!
//! * Hessian: exact second derivatives of the bond and hinge terms of [`crate::model::energy`], assembled
//!   over the free degrees of freedom only (clamped nodes removed) into the upper triangle of a
//!   sparse matrix whose pattern is fixed by the network ([`Pattern`]). The symbolic Cholesky
//!   factorisation (by default AMD on the node graph with each node's x and y adjacent, then
//!   supernodal; [`Factorization`] lists the measured alternatives) is computed once per network
//!   and reused by every numeric factorisation, across iterations and protocol steps. One
//!   analysis shared by all realizations of a size (the p = 1 lattice's pattern) was measured
//!   and rejected: its factorisation costs 3.7x a realization's own (`results/accuracy/
//!   factorization.md`).
//! * Safeguard: Levenberg–Marquardt. The step solves (H + mu I) d = F with mu = lambda * h, h the
//!   largest diagonal entry of H. lambda starts at 0 (pure Newton); when the factorisation fails
//!   (H indefinite or singular: compressed bonds, floppy remnants, kappa = 0) lambda grows tenfold
//!   until it succeeds; it shrinks tenfold after every full step that the line search accepts at
//!   once, and grows after a step that had to be cut.
//! * Line search on the directional derivative phi'(a) = -F(u + a d).d, as in `cg.rs`: near the
//!   minimum energy differences are below round-off while phi' is still resolvable. The full step
//!   a = 1 is tried first; it is accepted when phi'(a) <= sigma |phi'(0)| and the energy did not
//!   rise by more than its round-off.
//! * Stretch-restoring correction (curved step). In a network held mostly by bending, the Newton
//!   step moves floppy directions (rotations of bonds and of rigid clusters) along their tangent;
//!   a bond of length L turned by a transverse displacement w is stretched by w^2 / 2L, a second
//!   order error in the stiffest direction, so the full step is rejected although the floppy
//!   motion was right. When the full step fails, the residual force at u + d (mostly that
//!   spurious stretch) is solved with a strongly shifted Hessian, (H + c h I) d2 = F(u + d),
//!   c = [`NewtonParams::correction_shift`]: the shift leaves the stiff stretching directions
//!   almost exact and suppresses the floppy ones, so d2 pulls the bonds back to length without
//!   undoing the floppy motion. The step then follows the curve x(t) = u + t d + t^2 d2 (second
//!   order along the curved valley, like geodesic acceleration in Levenberg–Marquardt); because the
//!   energy along such a valley is much flatter than the Hessian predicts, t is extended beyond 1
//!   while phi'(t) stays steeply negative (secant on phi', at most 4x per trial). On W this cuts
//!   the iterations about 3.5-fold, and it is what lets R2 = 50 converge at all.
//! * Otherwise a is cut on the straight line (secant on phi', kept within [0.1, 0.9]).
//! * Stopping: whatever rule [`super::Stop`] says; the round-off floor is detected as "no new best
//!   residual and no resolvable energy decrease for [`FLOOR_PATIENCE`] iterations" (status
//!   `stalled`), so the safeguard never stops while the energy still falls.
//!
//! Precision: the linear algebra is always f64; the forces and the iterate are in `T`. The
//! command line runs Newton in f64 only (it is the reference); `T = f32` works in the library (an
//! f64 Hessian steering f32 forces) and is used by the hard-case suite.
//!
//! Hinge term, with a = x_j - x_i, b = x_k - x_i, A = |a|, B = |b|, a^ = a/A, b^ = b/B,
//! g = a^.b^ and E = c (1 + g):
//!   dg/da = (b^ - g a^)/A,                     dg/db = (a^ - g b^)/B,
//!   d2g/da2 = (3g a^a^T - a^b^T - b^a^T - g I)/A^2,
//!   d2g/db2 = (3g b^b^T - a^b^T - b^a^T - g I)/B^2,
//!   d2g/dadb = (I - a^a^T - b^b^T + g a^b^T)/(AB),
//! and with da/dx_j = I, db/dx_k = I, da/dx_i = db/dx_i = -I the 6x6 block over (j, i, k).
//! Bond term E = k/2 (L - r)^2, n = d/L: d2E/dd2 = k (n n^T + (L - r)/L (I - n n^T)), and the 4x4
//! block [[H, -H], [-H, H]] over (i, j).

use super::{dot, drive, Minimizer, Problem, SolveOptions, StepStats};
use crate::model::energy::{bond_stretch, forces, Terms};
use crate::model::network::Network;
use crate::real::Real;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::perm::PermRef;
use faer::sparse::linalg::amd;
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, CholeskySymbolicParams, LltRef, SymbolicCholesky,
    SymmetricOrdering,
};
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, MatMut, Par, Side};
use std::sync::Arc;

const NONE: u32 = u32::MAX;

/// Iterations without a new best residual and without a resolvable energy decrease after which
/// Newton reports the round-off floor (status `stalled`).
pub const FLOOR_PATIENCE: usize = 8;

type M2 = [[f64; 2]; 2];

fn f2<T: Real>(v: [T; 2]) -> [f64; 2] {
    [v[0].to_f64(), v[1].to_f64()]
}

/// d2E/dd2 of one bond (2x2) at relative displacement `du`.
pub fn bond_hessian(e0: [f64; 2], len0: f64, rest: f64, k: f64, du: [f64; 2]) -> M2 {
    let (s, d, len) = bond_stretch(e0, len0, rest, du);
    if !(len > 0.0) {
        // Coincident ends: no direction; an isotropic stiffness keeps the block harmless.
        return [[k, 0.0], [0.0, k]];
    }
    let n = [d[0] / len, d[1] / len];
    let t = s / len;
    let mut h = [[0.0; 2]; 2];
    for p in 0..2 {
        for q in 0..2 {
            let nn = n[p] * n[q];
            let id = if p == q { 1.0 } else { 0.0 };
            h[p][q] = k * (nn + t * (id - nn));
        }
    }
    h
}

/// Second derivatives of one hinge's energy with respect to a and b: (H_aa, H_ab, H_bb), with
/// H_ab[p][q] = d2E/(da_p db_q). Zero when an arm has zero length (the energy term is then off).
pub fn triplet_hessian(
    e0a: [f64; 2],
    e0b: [f64; 2],
    c: f64,
    da: [f64; 2],
    db: [f64; 2],
) -> [M2; 3] {
    let a = [e0a[0] + da[0], e0a[1] + da[1]];
    let b = [e0b[0] + db[0], e0b[1] + db[1]];
    let aa = a[0] * a[0] + a[1] * a[1];
    let bb = b[0] * b[0] + b[1] * b[1];
    let z = [[0.0; 2]; 2];
    if !(aa > 0.0 && bb > 0.0) {
        return [z; 3];
    }
    let (la, lb) = (aa.sqrt(), bb.sqrt());
    let ah = [a[0] / la, a[1] / la];
    let bh = [b[0] / lb, b[1] / lb];
    let g = ah[0] * bh[0] + ah[1] * bh[1];
    let (mut haa, mut hab, mut hbb) = (z, z, z);
    for p in 0..2 {
        for q in 0..2 {
            let id = if p == q { 1.0 } else { 0.0 };
            let mixed = ah[p] * bh[q] + bh[p] * ah[q];
            haa[p][q] = c * (3.0 * g * ah[p] * ah[q] - mixed - g * id) / aa;
            hbb[p][q] = c * (3.0 * g * bh[p] * bh[q] - mixed - g * id) / bb;
            hab[p][q] = c * (id - ah[p] * ah[q] - bh[p] * bh[q] + g * ah[p] * bh[q]) / (la * lb);
        }
    }
    [haa, hab, hbb]
}

fn neg(m: M2) -> M2 {
    [[-m[0][0], -m[0][1]], [-m[1][0], -m[1][1]]]
}

fn tr(m: M2) -> M2 {
    [[m[0][0], m[1][0]], [m[0][1], m[1][1]]]
}

fn addm(a: M2, b: M2) -> M2 {
    [
        [a[0][0] + b[0][0], a[0][1] + b[0][1]],
        [a[1][0] + b[1][0], a[1][1] + b[1][1]],
    ]
}

/// The 4x4 block of bond `b` over nodes (i, j), as 2x2 blocks [[ii, ij], [ji, jj]].
fn bond_block<T: Real>(t: &Terms<T>, rest: &[T], u: &[T], b: usize) -> [[M2; 2]; 2] {
    let (i, j) = (t.bi[b] as usize, t.bj[b] as usize);
    let du = [
        u[2 * j].to_f64() - u[2 * i].to_f64(),
        u[2 * j + 1].to_f64() - u[2 * i + 1].to_f64(),
    ];
    let h = bond_hessian(
        f2(t.e0[b]),
        t.len0[b].to_f64(),
        rest[b].to_f64(),
        t.k[b].to_f64(),
        du,
    );
    [[h, neg(h)], [neg(h), h]]
}

/// The 6x6 block of hinge `m` over nodes (j, i, k), as 2x2 blocks.
fn triplet_block<T: Real>(t: &Terms<T>, u: &[T], m: usize) -> [[M2; 3]; 3] {
    let (j, i, k) = (t.tj[m] as usize, t.ti[m] as usize, t.tk[m] as usize);
    let rel = |p: usize| {
        [
            u[2 * p].to_f64() - u[2 * i].to_f64(),
            u[2 * p + 1].to_f64() - u[2 * i + 1].to_f64(),
        ]
    };
    let [haa, hab, hbb] =
        triplet_hessian(f2(t.e0a[m]), f2(t.e0b[m]), t.c[m].to_f64(), rel(j), rel(k));
    let hba = tr(hab);
    let ji = neg(addm(haa, hab));
    let ki = neg(addm(hba, hbb));
    let ii = addm(addm(haa, hab), addm(hba, hbb));
    [[haa, ji, hab], [tr(ji), ii, tr(ki)], [hba, ki, hbb]]
}

/// Full Hessian-vector product H v over all nodes (clamped ones included), flat vectors.
pub fn hess_vec<T: Real>(t: &Terms<T>, rest: &[T], u: &[T], v: &[f64], out: &mut [f64]) {
    out.iter_mut().for_each(|x| *x = 0.0);
    let mut apply = |nodes: &[usize], blk: &dyn Fn(usize, usize) -> M2| {
        for (p, &np) in nodes.iter().enumerate() {
            for (q, &nq) in nodes.iter().enumerate() {
                let h = blk(p, q);
                for r in 0..2 {
                    out[2 * np + r] += h[r][0] * v[2 * nq] + h[r][1] * v[2 * nq + 1];
                }
            }
        }
    };
    for b in 0..t.n_bonds() {
        let blk = bond_block(t, rest, u, b);
        apply(&[t.bi[b] as usize, t.bj[b] as usize], &|p, q| blk[p][q]);
    }
    for m in 0..t.n_triplets() {
        let blk = triplet_block(t, u, m);
        apply(
            &[t.tj[m] as usize, t.ti[m] as usize, t.tk[m] as usize],
            &|p, q| blk[p][q],
        );
    }
}

/// The fixed sparsity pattern of the free-DOF Hessian (upper triangle, CSC) with, for every term,
/// the value slot of each of its local entries, and the symbolic Cholesky factorisation.
pub struct Pattern {
    /// First free DOF of each node, or NONE for clamped nodes.
    dof: Vec<u32>,
    n: usize,
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    diag: Vec<usize>,
    /// Slots of the 4x4 local entries of each bond, row-major over (i.x, i.y, j.x, j.y).
    bond_slots: Vec<[u32; 16]>,
    /// Slots of the 6x6 local entries of each hinge over (j, i, k).
    tri_slots: Vec<[u32; 36]>,
    symbolic: Option<Arc<SymbolicCholesky<usize>>>,
}

/// How the symbolic Cholesky factorisation is organised (`examples/factor.rs` measures them on
/// W; `results/accuracy/factorization.md`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Factorization {
    /// AMD on the scalar pattern; faer picks simplicial or supernodal by its flop estimate
    /// (simplicial on W).
    Auto,
    /// AMD on the scalar pattern, simplicial (column by column).
    Simplicial,
    /// AMD on the scalar pattern, supernodal (dense blocks of columns).
    Supernodal,
    /// AMD on the node graph (a quarter of the entries), each node's x and y kept adjacent: the
    /// 2x2 node-block ordering; faer's choice of simplicial or supernodal.
    NodeBlock,
    /// The node-block ordering, supernodal: the default, 1.2x `auto` on whole W solves (the
    /// numeric factorisation 1.55 ms against 2.10 ms) and the cheapest symbolic analysis.
    #[default]
    NodeBlockSupernodal,
}

impl Factorization {
    pub const ALL: [Factorization; 5] = [
        Factorization::Auto,
        Factorization::Simplicial,
        Factorization::Supernodal,
        Factorization::NodeBlock,
        Factorization::NodeBlockSupernodal,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Factorization::Auto => "auto",
            Factorization::Simplicial => "simplicial",
            Factorization::Supernodal => "supernodal",
            Factorization::NodeBlock => "node-block",
            Factorization::NodeBlockSupernodal => "node-block-supernodal",
        }
    }
}

/// A numeric Cholesky factor L L^T = H + mu I of a [`Pattern`], with the scratch space of its
/// factorisation and solves: allocated once ([`Pattern::new_factor`]) and refilled by every
/// factorisation of a Newton solve ([`Pattern::factor_into`]).
pub struct Factor {
    symbolic: Arc<SymbolicCholesky<usize>>,
    values: Vec<f64>,
    factor_scratch: MemBuffer,
    solve_scratch: MemBuffer,
}

impl Factor {
    /// Stored entries of L.
    pub fn nnz(&self) -> usize {
        self.values.len()
    }
}

/// The symbolic factorisation of the upper-triangle pattern (`col_ptr`, `row_idx`) of order `n`.
fn symbolic_factor(
    n: usize,
    col_ptr: &[usize],
    row_idx: &[usize],
    kind: Factorization,
) -> Option<SymbolicCholesky<usize>> {
    let sym = SymbolicSparseColMatRef::new_checked(n, n, col_ptr, None, row_idx);
    let threshold = match kind {
        Factorization::Simplicial => SupernodalThreshold::FORCE_SIMPLICIAL,
        Factorization::Supernodal | Factorization::NodeBlockSupernodal => {
            SupernodalThreshold::FORCE_SUPERNODAL
        }
        Factorization::Auto | Factorization::NodeBlock => SupernodalThreshold::AUTO,
    };
    let params = CholeskySymbolicParams {
        supernodal_flop_ratio_threshold: threshold,
        ..Default::default()
    };
    if !matches!(
        kind,
        Factorization::NodeBlock | Factorization::NodeBlockSupernodal
    ) {
        return factorize_symbolic_cholesky(sym, Side::Upper, SymmetricOrdering::Amd, params).ok();
    }
    let (fwd, inv) = node_block_ordering(n, col_ptr, row_idx)?;
    let perm = PermRef::new_checked(&fwd, &inv, n);
    factorize_symbolic_cholesky(sym, Side::Upper, SymmetricOrdering::Custom(perm), params).ok()
}

/// AMD on the node graph of a pattern whose degrees of freedom come in (x, y) pairs 2i, 2i + 1,
/// expanded to the degrees of freedom: (forward, inverse) permutations.
fn node_block_ordering(
    n: usize,
    col_ptr: &[usize],
    row_idx: &[usize],
) -> Option<(Vec<usize>, Vec<usize>)> {
    let m = n / 2;
    let mut ptr = Vec::with_capacity(m + 1);
    let mut rows = Vec::new();
    ptr.push(0);
    for node in 0..m {
        // Rows of the x column cover those of the y column except y itself (full 2x2 blocks).
        let c = 2 * node + 1;
        let mut last = usize::MAX;
        for &r in &row_idx[col_ptr[c]..col_ptr[c + 1]] {
            if r / 2 != last {
                last = r / 2;
                rows.push(last);
            }
        }
        ptr.push(rows.len());
    }
    let g = SymbolicSparseColMatRef::new_checked(m, m, &ptr, None, &rows);
    let (mut pf, mut pi) = (vec![0usize; m], vec![0usize; m]);
    let mut buf = MemBuffer::new(amd::order_scratch::<usize>(m, rows.len()));
    amd::order(
        &mut pf,
        &mut pi,
        g,
        amd::Control::default(),
        MemStack::new(&mut buf),
    )
    .ok()?;
    let fwd: Vec<usize> = pf.iter().flat_map(|&v| [2 * v, 2 * v + 1]).collect();
    let mut inv = vec![0usize; n];
    for (i, &v) in fwd.iter().enumerate() {
        inv[v] = i;
    }
    Some((fwd, inv))
}

impl Pattern {
    pub fn new<T: Real>(t: &Terms<T>) -> Pattern {
        Pattern::with_factorization(t, Factorization::Auto)
    }

    /// The pattern of `t` with the symbolic factorisation organised as `kind`.
    pub fn with_factorization<T: Real>(t: &Terms<T>, kind: Factorization) -> Pattern {
        let mut dof = vec![NONE; t.n_nodes];
        let mut n = 0usize;
        for (i, &fr) in t.free.iter().enumerate() {
            if fr {
                dof[i] = n as u32;
                n += 2;
            }
        }
        let local = |nodes: &[u32]| -> Vec<u32> {
            nodes
                .iter()
                .flat_map(|&nd| {
                    let d = dof[nd as usize];
                    if d == NONE {
                        [NONE, NONE]
                    } else {
                        [d, d + 1]
                    }
                })
                .collect()
        };
        // Columns as sorted row lists.
        let mut cols: Vec<Vec<usize>> = (0..n).map(|c| vec![c]).collect();
        let mut add_pairs = |l: &[u32]| {
            for &r in l {
                for &c in l {
                    if r != NONE && c != NONE && r <= c {
                        cols[c as usize].push(r as usize);
                    }
                }
            }
        };
        let bond_local: Vec<Vec<u32>> = (0..t.n_bonds())
            .map(|b| local(&[t.bi[b], t.bj[b]]))
            .collect();
        let tri_local: Vec<Vec<u32>> = (0..t.n_triplets())
            .map(|m| local(&[t.tj[m], t.ti[m], t.tk[m]]))
            .collect();
        bond_local.iter().for_each(|l| add_pairs(l));
        tri_local.iter().for_each(|l| add_pairs(l));
        let mut col_ptr = Vec::with_capacity(n + 1);
        let mut row_idx = Vec::new();
        col_ptr.push(0);
        for c in cols.iter_mut() {
            c.sort_unstable();
            c.dedup();
            row_idx.extend_from_slice(c);
            col_ptr.push(row_idx.len());
        }
        let slot = |r: usize, c: usize| -> u32 {
            let rows = &row_idx[col_ptr[c]..col_ptr[c + 1]];
            (col_ptr[c] + rows.binary_search(&r).expect("entry in pattern")) as u32
        };
        let slots_of = |l: &[u32], out: &mut [u32]| {
            let m = l.len();
            for p in 0..m {
                for q in 0..m {
                    let (r, c) = (l[p], l[q]);
                    out[p * m + q] = if r != NONE && c != NONE && r <= c {
                        slot(r as usize, c as usize)
                    } else {
                        NONE
                    };
                }
            }
        };
        let bond_slots = bond_local
            .iter()
            .map(|l| {
                let mut s = [NONE; 16];
                slots_of(l, &mut s);
                s
            })
            .collect();
        let tri_slots = tri_local
            .iter()
            .map(|l| {
                let mut s = [NONE; 36];
                slots_of(l, &mut s);
                s
            })
            .collect();
        let diag = (0..n).map(|c| slot(c, c) as usize).collect();
        let symbolic = if n > 0 {
            symbolic_factor(n, &col_ptr, &row_idx, kind).map(Arc::new)
        } else {
            None
        };
        Pattern {
            dof,
            n,
            col_ptr,
            row_idx,
            diag,
            bond_slots,
            tri_slots,
            symbolic,
        }
    }

    /// Number of free degrees of freedom.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Stored entries of the upper triangle.
    pub fn nnz(&self) -> usize {
        self.row_idx.len()
    }

    /// Assembles the free-DOF Hessian at `u` into `vals` (length `nnz`).
    pub fn assemble<T: Real>(&self, t: &Terms<T>, rest: &[T], u: &[T], vals: &mut Vec<f64>) {
        vals.clear();
        vals.resize(self.nnz(), 0.0);
        for b in 0..t.n_bonds() {
            let blk = bond_block(t, rest, u, b);
            let s = &self.bond_slots[b];
            for p in 0..4 {
                for q in 0..4 {
                    let k = s[p * 4 + q];
                    if k != NONE {
                        vals[k as usize] += blk[p / 2][q / 2][p % 2][q % 2];
                    }
                }
            }
        }
        for m in 0..t.n_triplets() {
            let blk = triplet_block(t, u, m);
            let s = &self.tri_slots[m];
            for p in 0..6 {
                for q in 0..6 {
                    let k = s[p * 6 + q];
                    if k != NONE {
                        vals[k as usize] += blk[p / 2][q / 2][p % 2][q % 2];
                    }
                }
            }
        }
    }

    /// Free-DOF part of a flat all-node vector.
    pub fn gather<T: Real>(&self, full: &[T], out: &mut Vec<f64>) {
        out.clear();
        out.resize(self.n, 0.0);
        for (i, &d) in self.dof.iter().enumerate() {
            if d != NONE {
                out[d as usize] = full[2 * i].to_f64();
                out[d as usize + 1] = full[2 * i + 1].to_f64();
            }
        }
    }

    /// Scatters a free-DOF vector into a flat all-node one (zero on clamped nodes).
    pub fn scatter<T: Real>(&self, free: &[f64], full: &mut [T]) {
        for (i, &d) in self.dof.iter().enumerate() {
            let (x, y) = if d != NONE {
                (free[d as usize], free[d as usize + 1])
            } else {
                (0.0, 0.0)
            };
            full[2 * i] = T::from_f64(x);
            full[2 * i + 1] = T::from_f64(y);
        }
    }

    /// Storage for this pattern's factors (None without a symbolic factorisation).
    pub fn new_factor(&self) -> Option<Factor> {
        let sym = self.symbolic.as_ref()?;
        Some(Factor {
            symbolic: sym.clone(),
            values: vec![0.0; sym.len_val()],
            factor_scratch: MemBuffer::new(
                sym.factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default()),
            ),
            solve_scratch: MemBuffer::new(sym.solve_in_place_scratch::<f64>(1, Par::Seq)),
        })
    }

    /// Cholesky factorisation of H + mu I (H given by `vals`) into `f` (from
    /// [`Pattern::new_factor`]); false if it is not positive definite, and `f` then holds no
    /// usable factor.
    pub fn factor_into(&self, vals: &[f64], mu: f64, work: &mut Vec<f64>, f: &mut Factor) -> bool {
        work.clear();
        work.extend_from_slice(vals);
        for &d in &self.diag {
            work[d] += mu;
        }
        if work.iter().any(|v| !v.is_finite()) {
            return false;
        }
        let pat = SymbolicSparseColMatRef::new_checked(
            self.n,
            self.n,
            &self.col_ptr,
            None,
            &self.row_idx,
        );
        f.symbolic
            .factorize_numeric_llt(
                &mut f.values,
                SparseColMatRef::new(pat, work),
                Side::Upper,
                Default::default(),
                Par::Seq,
                MemStack::new(&mut f.factor_scratch),
                Default::default(),
            )
            .is_ok()
    }

    /// [`Pattern::factor_into`] a new factor: for one-off factorisations.
    pub fn factor(&self, vals: &[f64], mu: f64, work: &mut Vec<f64>) -> Option<Factor> {
        let mut f = self.new_factor()?;
        self.factor_into(vals, mu, work, &mut f).then_some(f)
    }

    /// Largest diagonal entry of `vals` (the shift scale).
    pub fn diag_scale(&self, vals: &[f64]) -> f64 {
        self.diag
            .iter()
            .map(|&d| vals[d].abs())
            .fold(0.0, f64::max)
            .max(f64::MIN_POSITIVE)
    }

    /// Factorises H + lambda h I into `f` with the smallest lambda in {lambda0, 10 lambda0, ...}
    /// (starting at `LAMBDA_MIN` when lambda0 = 0) that succeeds; returns the lambda used.
    pub fn factor_shifted_into(
        &self,
        vals: &[f64],
        lambda0: f64,
        work: &mut Vec<f64>,
        f: &mut Factor,
    ) -> Option<f64> {
        let h = self.diag_scale(vals);
        let mut lambda = lambda0;
        loop {
            if self.factor_into(vals, lambda * h, work, f) {
                return Some(lambda);
            }
            lambda = if lambda < LAMBDA_MIN {
                LAMBDA_MIN
            } else {
                lambda * 10.0
            };
            if lambda > LAMBDA_MAX {
                return None;
            }
        }
    }

    /// [`Pattern::factor_shifted_into`] a new factor: for one-off factorisations.
    pub fn factor_shifted(
        &self,
        vals: &[f64],
        lambda0: f64,
        work: &mut Vec<f64>,
    ) -> Option<(Factor, f64)> {
        let mut f = self.new_factor()?;
        let lambda = self.factor_shifted_into(vals, lambda0, work, &mut f)?;
        Some((f, lambda))
    }
}

/// Solves L L^T x = rhs in place.
pub fn solve_in_place(l: &mut Factor, rhs: &mut [f64]) {
    let n = rhs.len();
    LltRef::new(&l.symbolic, &l.values).solve_in_place_with_conj(
        Conj::No,
        MatMut::from_column_major_slice_mut(rhs, n, 1),
        Par::Seq,
        MemStack::new(&mut l.solve_scratch),
    );
}

/// Smallest nonzero Levenberg–Marquardt lambda (relative to the largest diagonal entry).
pub const LAMBDA_MIN: f64 = 1e-12;
/// Largest lambda: beyond it the step is a vanishing gradient step and Newton gives up.
pub const LAMBDA_MAX: f64 = 1e6;

/// Relative round-off of the energy (a sum of nonnegative terms; about 5x the typical
/// accumulated round-off of the ~30k terms of an R2 = 50 network).
pub const ENERGY_NOISE: f64 = 1e-13;

/// Line-search parameters of Newton.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NewtonParams {
    /// Accept when phi'(a) <= sigma |phi'(0)|.
    pub sigma: f64,
    /// Trial steps per line search.
    pub max_evals: usize,
    /// Shift of the stretch-restoring correction, relative to the largest diagonal entry of H
    /// (0 switches the correction off). 3e-4 is the best of 1e-4, 3e-4 and 1e-3 on R2 = 50;
    /// 1e-3 is slightly faster on R2 = 25.
    pub correction_shift: f64,
    /// Extensions of t beyond 1 along the corrected curve.
    pub curve_extensions: usize,
}

impl Default for NewtonParams {
    fn default() -> Self {
        NewtonParams {
            sigma: 0.9,
            max_evals: 40,
            correction_shift: 3e-4,
            curve_extensions: 6,
        }
    }
}

/// The explicit state of a Newton minimisation.
pub struct NewtonState<'a, T> {
    pat: &'a Pattern,
    pub u: Vec<T>,
    pub f: Vec<T>,
    pub energy: T,
    pub lambda: f64,
    pub iter: usize,
    pub evals: usize,
    pub factorizations: usize,
    /// Iterations that took the stretch-restoring curved step.
    pub curved: usize,
    pub params: NewtonParams,
    best_res: f64,
    since_best: usize,
    vals: Vec<f64>,
    work: Vec<f64>,
    /// The factor storage every iteration refills (None when the pattern has no factorisation).
    fac: Option<Factor>,
    rhs: Vec<f64>,
    d: Vec<T>,
    d2: Vec<T>,
    trial: Vec<T>,
    f_trial: Vec<T>,
    best: Vec<T>,
    f_best: Vec<T>,
}

impl<'a, T: Real> NewtonState<'a, T> {
    /// The state at `u`, with the factorisation pattern `pat` and line-search `params`.
    pub fn init(
        p: &Problem<T>,
        pat: &'a Pattern,
        u: Vec<T>,
        params: NewtonParams,
    ) -> NewtonState<'a, T> {
        let mut f = vec![T::zero(); u.len()];
        let energy = p.eval(&u, &mut f).total();
        NewtonState {
            pat,
            best_res: p.residual(&f).to_f64(),
            d: vec![T::zero(); u.len()],
            d2: vec![T::zero(); u.len()],
            trial: u.clone(),
            f_trial: f.clone(),
            best: u.clone(),
            f_best: f.clone(),
            u,
            f,
            energy,
            lambda: 0.0,
            iter: 0,
            evals: 1,
            factorizations: 0,
            curved: 0,
            params,
            since_best: 0,
            vals: Vec::new(),
            work: Vec::new(),
            fac: pat.new_factor(),
            rhs: Vec::new(),
        }
    }

    fn eval_at(&mut self, p: &Problem<T>, a: T) -> (T, T) {
        for ((t, &x), &d) in self.trial.iter_mut().zip(&self.u).zip(&self.d) {
            *t = x + a * d;
        }
        let e = p.eval(&self.trial, &mut self.f_trial).total();
        self.evals += 1;
        (-dot(&self.f_trial, &self.d), e)
    }

    /// Energy at x(t) = u + t d + t^2 d2 (into `trial`, forces into `f_trial`) and the slope
    /// phi'(t) = -F(x(t)).(d + 2 t d2).
    fn eval_curve(&mut self, p: &Problem<T>, t: f64) -> (f64, f64) {
        let (tt, t2) = (T::from_f64(t), T::from_f64(t * t));
        for i in 0..self.trial.len() {
            self.trial[i] = self.u[i] + tt * self.d[i] + t2 * self.d2[i];
        }
        let e = p.eval(&self.trial, &mut self.f_trial).total().to_f64();
        self.evals += 1;
        let two_t = T::from_f64(2.0 * t);
        let mut s = T::zero();
        for i in 0..self.trial.len() {
            s += self.f_trial[i] * (self.d[i] + two_t * self.d2[i]);
        }
        (e, -s.to_f64())
    }

    /// The stretch-restoring curved step (module docs), entered with the rejected full step in
    /// `trial`/`f_trial`. On success the accepted point is in `trial`/`f_trial` and its energy is
    /// returned.
    fn curved_step(&mut self, p: &Problem<T>, s0: f64, e0: f64, noise: f64) -> Option<f64> {
        let h = self.pat.diag_scale(&self.vals);
        // The step's own factor has been used: its storage takes the shifted one.
        let fac = self.fac.as_mut()?;
        let mu = self.params.correction_shift * h;
        if !self.pat.factor_into(&self.vals, mu, &mut self.work, fac) {
            return None;
        }
        self.factorizations += 1;
        self.pat.gather(&self.f_trial, &mut self.rhs);
        solve_in_place(fac, &mut self.rhs);
        if self.rhs.iter().any(|x| !x.is_finite()) {
            return None;
        }
        self.pat.scatter(&self.rhs, &mut self.d2);
        let sigma = self.params.sigma;
        let ok = |e: f64, s: f64, t: f64| {
            e.is_finite() && s.is_finite() && e <= e0 - 1e-4 * t * s0 + noise && s <= sigma * s0
        };
        let (e1, s1) = self.eval_curve(p, 1.0);
        if !ok(e1, s1, 1.0) {
            return None;
        }
        // Extend t while the energy keeps falling steeply along the curve.
        let (mut t, mut e, mut s) = (1.0, e1, s1);
        let mut have_best = false;
        for _ in 0..self.params.curve_extensions {
            if !(s < -0.1 * s0) {
                break;
            }
            if !have_best {
                self.best.copy_from_slice(&self.trial);
                self.f_best.copy_from_slice(&self.f_trial);
                have_best = true;
            }
            // Secant root of phi' between 0 (slope -s0) and t (slope s), within [1.5 t, 4 t].
            let tn = (t * s0 / (s0 + s)).clamp(1.5 * t, 4.0 * t);
            let (en, sn) = self.eval_curve(p, tn);
            if !(en.is_finite() && sn.is_finite() && en < e) {
                break;
            }
            (t, e, s) = (tn, en, sn);
            self.best.copy_from_slice(&self.trial);
            self.f_best.copy_from_slice(&self.f_trial);
        }
        if have_best {
            std::mem::swap(&mut self.trial, &mut self.best);
            std::mem::swap(&mut self.f_trial, &mut self.f_best);
        }
        self.curved += 1;
        Some(e)
    }
}

impl<T: Real> Minimizer<T> for NewtonState<'_, T> {
    fn step(&mut self, p: &Problem<T>) -> bool {
        if self.pat.n == 0 {
            return false;
        }
        self.pat.assemble(p.terms, p.rest, &self.u, &mut self.vals);
        let Some(fac) = self.fac.as_mut() else {
            return false;
        };
        let Some(lambda) =
            self.pat
                .factor_shifted_into(&self.vals, self.lambda, &mut self.work, fac)
        else {
            return false;
        };
        self.factorizations += 1;
        self.lambda = lambda;
        self.pat.gather(&self.f, &mut self.rhs);
        solve_in_place(fac, &mut self.rhs);
        if self.rhs.iter().any(|x| !x.is_finite()) {
            self.lambda = (self.lambda * 100.0).max(LAMBDA_MIN);
            return self.lambda <= LAMBDA_MAX;
        }
        self.pat.scatter(&self.rhs, &mut self.d);
        let s0 = -dot(&self.f, &self.d);
        if !(s0 < T::zero()) {
            // At the round-off floor the Newton direction is no longer a resolvable descent one.
            return false;
        }
        let s0abs = s0.abs().to_f64();
        let e0 = self.energy.to_f64();
        // Energy round-off, floored absolutely.
        let noise = ENERGY_NOISE * e0.abs() + 1e-300;
        let sigma = self.params.sigma;
        let mut a = 1.0f64;
        let mut accepted: Option<(f64, f64)> = None;
        let mut first = true;
        for _ in 0..self.params.max_evals {
            let (s, e) = self.eval_at(p, T::from_f64(a));
            let (s, e) = (s.to_f64(), e.to_f64());
            let finite = s.is_finite() && e.is_finite();
            let e_ok = finite && e <= e0 + 1e-4 * a * s0.to_f64() + noise;
            if finite && e_ok && s <= sigma * s0abs {
                accepted = Some((a, e));
                break;
            }
            if first && finite && self.params.correction_shift > 0.0 {
                if let Some(e) = self.curved_step(p, s0abs, e0, noise) {
                    // A successful curved step counts as a full step for the shift schedule.
                    accepted = Some((1.0, e));
                    break;
                }
            }
            first = false;
            a = if finite && s > 0.0 {
                // Secant root of phi' between 0 and a.
                let x = a * s0abs / (s + s0abs);
                x.clamp(0.1 * a, 0.9 * a)
            } else if finite {
                0.5 * a
            } else {
                0.25 * a
            };
        }
        let e_prev = e0;
        match accepted {
            Some((a, e)) => {
                // The trial buffers hold the last trial, which is the accepted one.
                std::mem::swap(&mut self.u, &mut self.trial);
                std::mem::swap(&mut self.f, &mut self.f_trial);
                self.energy = T::from_f64(e);
                if first {
                    self.lambda = if self.lambda / 10.0 < LAMBDA_MIN {
                        0.0
                    } else {
                        self.lambda / 10.0
                    };
                } else if a < 0.5 {
                    self.lambda = (self.lambda * 10.0).max(LAMBDA_MIN);
                }
            }
            None => {
                self.lambda = (self.lambda * 100.0).max(LAMBDA_MIN);
                if self.lambda > LAMBDA_MAX {
                    return false;
                }
            }
        }
        self.iter += 1;
        // Round-off floor detection.
        let r = p.residual(&self.f).to_f64();
        let de = e_prev - self.energy.to_f64();
        // Only full, unshifted Newton steps that neither halve the best residual nor lower the
        // energy resolvably count towards the floor: in a nonconvex stretch the shift or the cut
        // steps show that the quadratic model does not hold yet.
        let at_floor_step = first && self.lambda == 0.0;
        if r < 0.5 * self.best_res || de > noise || !at_floor_step {
            self.since_best = 0;
        } else {
            self.since_best += 1;
        }
        self.best_res = self.best_res.min(r);
        self.since_best < FLOOR_PATIENCE
    }
    super::iterate_accessors!();
}

/// Runs Newton from `u` on `p` with a prepared pattern (reused across protocol steps).
pub fn minimize_with<T: Real>(
    p: &Problem<T>,
    pat: &Pattern,
    u: Vec<T>,
    opts: &SolveOptions,
) -> (Vec<T>, StepStats) {
    drive(p, NewtonState::init(p, pat, u, opts.params.newton), opts)
}

/// The tangent (first-order continuation) predictor between protocol steps: at a minimum `u`
/// of the rest lengths `before`, the minimum of `after` is u + du with H du = dF, H the Hessian
/// at u (smallest Levenberg–Marquardt shift that factorises) and dF = sum over bonds whose rest
/// length changes of k n (r_after - r_before) on the end j, minus it on the end i (the force
/// change at fixed positions; n the unit bond vector from i to j). One factorisation; `None`
/// when H cannot be factorised.
pub fn tangent_step<T: Real>(
    t: &Terms<T>,
    pat: &Pattern,
    u: &[T],
    before: &[T],
    after: &[T],
) -> Option<Vec<T>> {
    if pat.n == 0 {
        return None;
    }
    let mut vals = Vec::new();
    pat.assemble(t, before, u, &mut vals);
    let mut work = Vec::new();
    let (mut llt, _) = pat.factor_shifted(&vals, 0.0, &mut work)?;
    let mut df = vec![T::zero(); u.len()];
    for b in 0..t.n_bonds() {
        let dr = after[b] - before[b];
        if dr == T::zero() {
            continue;
        }
        let (i, j) = (2 * t.bi[b] as usize, 2 * t.bj[b] as usize);
        let du = [u[j] - u[i], u[j + 1] - u[i + 1]];
        let (_, d, len) = bond_stretch(t.e0[b], t.len0[b], before[b], du);
        if !(len > T::zero()) {
            continue;
        }
        let m = t.k[b] * dr / len;
        df[j] += m * d[0];
        df[j + 1] += m * d[1];
        df[i] -= m * d[0];
        df[i + 1] -= m * d[1];
    }
    let mut rhs = Vec::new();
    pat.gather(&df, &mut rhs);
    solve_in_place(&mut llt, &mut rhs);
    let mut step = vec![T::zero(); u.len()];
    pat.scatter(&rhs, &mut step);
    Some(u.iter().zip(&step).map(|(&a, &b)| a + b).collect())
}

/// Rule `sign-error`: drives the authors' (non-conservative) force to zero from `u`, a minimum
/// of the exact energy, by the chord iteration u <- u + H^-1 F_authors(u) with H the exact
/// Hessian (the smallest Levenberg–Marquardt shift that factorises). There is no energy to
/// line-search on; the iteration contracts by about the size of the hinge deflections (the
/// authors' extra terms are second order in them), a handful of iterations to 1e-12. Stops at
/// the force tolerance of `opts` (1e-10 for an energy rule), at the iteration cap, or when the
/// residual has not improved for [`FLOOR_PATIENCE`] iterations (`stalled`). `prior` is the
/// exact-energy minimisation that led to `u`; its counts are added in.
pub fn polish_nonconservative<T: Real>(
    p: &Problem<T>,
    pat: &Pattern,
    mut u: Vec<T>,
    opts: &SolveOptions,
    prior: StepStats,
) -> (Vec<T>, StepStats) {
    let tol = match opts.stop {
        super::Stop::Force(t) => t,
        super::Stop::EnergyRel(_) => 1e-10,
    };
    let mut f = vec![T::zero(); u.len()];
    p.eval(&u, &mut f);
    let mut evals = 1;
    let mut r = p.residual(&f).to_f64();
    let (mut best, mut since_best, mut it) = (r, 0, 0);
    let (mut vals, mut work, mut rhs) = (Vec::new(), Vec::new(), Vec::new());
    let mut fac = pat.new_factor();
    let mut du = vec![T::zero(); u.len()];
    let mut status = super::Status::Converged;
    while !(r <= tol) {
        if !r.is_finite() {
            status = super::Status::Diverged;
            break;
        }
        if it >= opts.max_iter || since_best >= FLOOR_PATIENCE {
            status = if it >= opts.max_iter {
                super::Status::MaxIter
            } else {
                super::Status::Stalled
            };
            break;
        }
        pat.assemble(p.terms, p.rest, &u, &mut vals);
        let factored = match fac.as_mut() {
            Some(l) => pat.factor_shifted_into(&vals, 0.0, &mut work, l).map(|_| l),
            None => None,
        };
        let Some(l) = factored else {
            status = super::Status::Stalled;
            break;
        };
        pat.gather(&f, &mut rhs);
        solve_in_place(l, &mut rhs);
        pat.scatter(&rhs, &mut du);
        for (x, d) in u.iter_mut().zip(&du) {
            *x += *d;
        }
        p.eval(&u, &mut f);
        evals += 1;
        it += 1;
        r = p.residual(&f).to_f64();
        if r < best {
            best = r;
            since_best = 0;
        } else {
            since_best += 1;
        }
    }
    let stats = StepStats {
        iterations: prior.iterations + it,
        force_evals: prior.force_evals + evals,
        residual: r,
        status: if prior.status == super::Status::Diverged {
            prior.status
        } else {
            status
        },
        presolve_iterations: prior.presolve_iterations,
    };
    (u, stats)
}

/// First-order estimate of the error of D_far at displacements `u` (the final protocol step):
/// one Newton correction du = H^-1 F (free DOFs, smallest Levenberg–Marquardt shift that
/// factorises) moves the clamped-node reactions by -H_cf du, so
/// D_far(u + du) - D_far(u) = sum over clamped i of r_i . (H du)_i. Returns
/// `D_far(converged) - D_far(u)` to first order, or None when no shift makes H factorisable.
pub fn d_far_correction(net: &Network, terms: &Terms<f64>, u: &[f64]) -> Option<f64> {
    let pat = Pattern::new(terms);
    if pat.n == 0 {
        return Some(0.0);
    }
    let rest = &terms.rest_final;
    let mut f = vec![0.0; u.len()];
    forces(terms, rest, u, &mut f);
    let mut vals = Vec::new();
    pat.assemble(terms, rest, u, &mut vals);
    let mut work = Vec::new();
    let (mut llt, _) = pat.factor_shifted(&vals, 0.0, &mut work)?;
    let mut rhs = Vec::new();
    pat.gather(&f, &mut rhs);
    solve_in_place(&mut llt, &mut rhs);
    let mut du = vec![0.0; u.len()];
    pat.scatter(&rhs, &mut du);
    let mut hdu = vec![0.0; u.len()];
    hess_vec(terms, rest, u, &du, &mut hdu);
    let mut dd = 0.0;
    for &i in &net.fixed {
        let i = i as usize;
        let r = net.nodes[i];
        dd += r[0] * hdu[2 * i] + r[1] * hdu[2 * i + 1];
    }
    dd.is_finite().then_some(dd)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::scene::Scene;
    use crate::solve::{Method, Status, Stop};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn small(kappa: f64) -> Network {
        let s = Scene {
            r2: 8.0,
            r1: 4.0,
            p: 0.8,
            kappa,
            nd: 2,
            ..Scene::default()
        };
        Network::build(&s).unwrap()
    }

    fn random(n: usize, amp: f64, seed: u64) -> Vec<f64> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n).map(|_| amp * (rng.random::<f64>() - 0.5)).collect()
    }

    /// H v from the exact Hessian against the central difference -(F(u + h v) - F(u - h v))/2h.
    fn check_hess_vec(t: &Terms<f64>, rest: &[f64], u: &[f64], seed: u64) -> f64 {
        let v = random(u.len(), 1.0, seed);
        let mut hv = vec![0.0; u.len()];
        hess_vec(t, rest, u, &v, &mut hv);
        let h = 1e-6;
        let up: Vec<f64> = u.iter().zip(&v).map(|(a, b)| a + h * b).collect();
        let um: Vec<f64> = u.iter().zip(&v).map(|(a, b)| a - h * b).collect();
        let (mut fp, mut fm) = (vec![0.0; u.len()], vec![0.0; u.len()]);
        forces(t, rest, &up, &mut fp);
        forces(t, rest, &um, &mut fm);
        let fd: Vec<f64> = fp
            .iter()
            .zip(&fm)
            .map(|(p, m)| -(p - m) / (2.0 * h))
            .collect();
        let scale = hv.iter().map(|x| x.abs()).fold(0.0, f64::max);
        assert!(scale > 0.0);
        hv.iter()
            .zip(&fd)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max)
            / scale
    }

    #[test]
    fn hessian_matches_finite_differences_of_forces() {
        let net = small(1e-2);
        let base = Terms::<f64>::new(&net);
        let rest = base.rest_at(7, 10);
        // Stretching only, bending only, and both; displacements up to 0.3 so that bonds are
        // compressed and hinges strongly bent (the indefinite parts are exercised).
        let mut bonds_only = base.clone();
        bonds_only.c.iter_mut().for_each(|c| *c = 0.0);
        let mut hinges_only = base.clone();
        hinges_only.k.iter_mut().for_each(|k| *k = 0.0);
        for (name, t) in [
            ("bonds", &bonds_only),
            ("hinges", &hinges_only),
            ("all", &base),
        ] {
            for seed in 0..3 {
                let u = random(2 * t.n_nodes, 0.3, 10 + seed);
                let err = check_hess_vec(t, &rest, &u, 20 + seed);
                assert!(err < 1e-7, "{name} seed {seed}: relative error {err:e}");
            }
        }
    }

    #[test]
    fn local_hessians_are_symmetric_and_match_gradients() {
        // Hinge: d2E/dadb from differences of the analytic forces on j and k.
        let e0a = [-1.0, 0.0];
        let e0b = [1.0, 0.0];
        let c = 0.7;
        for (da, db) in [
            ([0.0, 0.0], [0.0, 0.0]),
            ([0.1, 0.2], [-0.05, 0.3]),
            ([0.4, -0.9], [-0.6, 0.2]),
        ] {
            let [haa, hab, hbb] = triplet_hessian(e0a, e0b, c, da, db);
            for p in 0..2 {
                assert!((haa[p][1 - p] - haa[1 - p][p]).abs() < 1e-14);
                assert!((hbb[p][1 - p] - hbb[1 - p][p]).abs() < 1e-14);
            }
            let h = 1e-6;
            for q in 0..2 {
                let (mut bp, mut bm) = (db, db);
                bp[q] += h;
                bm[q] -= h;
                let (_, fjp, fkp) = crate::model::energy::triplet_term(e0a, e0b, c, da, bp);
                let (_, fjm, fkm) = crate::model::energy::triplet_term(e0a, e0b, c, da, bm);
                for p in 0..2 {
                    // F_j = -dE/da, F_k = -dE/db.
                    let fd_ab = -(fjp[p] - fjm[p]) / (2.0 * h);
                    let fd_bb = -(fkp[p] - fkm[p]) / (2.0 * h);
                    assert!((fd_ab - hab[p][q]).abs() < 1e-7, "ab {p}{q}");
                    assert!((fd_bb - hbb[p][q]).abs() < 1e-7, "bb {p}{q}");
                }
            }
        }
    }

    #[test]
    fn assembled_matrix_is_the_free_block_of_the_hessian() {
        let net = small(1e-3);
        let t = Terms::<f64>::new(&net);
        let rest = t.rest_at(10, 10);
        let u = random(2 * t.n_nodes, 0.1, 3);
        let pat = Pattern::new(&t);
        let mut vals = Vec::new();
        pat.assemble(&t, &rest, &u, &mut vals);
        // v zero on clamped nodes; the free rows of H v equal the symmetric sparse product.
        let mut v = random(2 * t.n_nodes, 1.0, 4);
        for (i, &fr) in t.free.iter().enumerate() {
            if !fr {
                v[2 * i] = 0.0;
                v[2 * i + 1] = 0.0;
            }
        }
        let mut hv = vec![0.0; v.len()];
        hess_vec(&t, &rest, &u, &v, &mut hv);
        let mut vf = Vec::new();
        pat.gather(&v, &mut vf);
        let mut y = vec![0.0; pat.n()];
        for c in 0..pat.n() {
            for k in pat.col_ptr[c]..pat.col_ptr[c + 1] {
                let r = pat.row_idx[k];
                y[r] += vals[k] * vf[c];
                if r != c {
                    y[c] += vals[k] * vf[r];
                }
            }
        }
        let mut hvf = Vec::new();
        pat.gather(&hv, &mut hvf);
        let err = y
            .iter()
            .zip(&hvf)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(err < 1e-12, "{err:e}");
    }

    #[test]
    fn curved_step_is_taken_and_finds_the_same_minimum() {
        // Bending-held network (p = 0.55, kappa = 1e-6): the regime the correction is for.
        let s = Scene {
            r2: 10.0,
            r1: 5.0,
            nd: 3,
            ..Scene::default()
        };
        let net = Network::build(&s).unwrap();
        let t = Terms::<f64>::new(&net);
        // The whole contraction in one step: far from the minimum, strongly nonlinear.
        let rest = t.rest_at(net.steps, net.steps);
        let p = Problem {
            terms: &t,
            rest: &rest,
            scale: net.force_scale(),
        };
        let pat = Pattern::new(&t);
        let run = |params: NewtonParams| {
            let u = vec![0.0; 2 * t.n_nodes];
            let mut m = NewtonState::init(&p, &pat, u, params);
            while p.residual(m.forces()) > 1e-12 && m.iter < 5000 {
                assert!(
                    m.step(&p),
                    "stopped at residual {:e}",
                    p.residual(m.forces())
                );
            }
            (m.iter, m.curved, m.u.clone())
        };
        let (it_c, curved, u_c) = run(NewtonParams::default());
        let (it_p, none, u_p) = run(NewtonParams {
            correction_shift: 0.0,
            ..NewtonParams::default()
        });
        assert!(curved > 0, "the curved step was never taken");
        assert_eq!(none, 0);
        let dc = crate::model::observe::observe(&net, &t, &u_c).d_far;
        let dp = crate::model::observe::observe(&net, &t, &u_p).d_far;
        assert!(
            (dc - dp).abs() <= 1e-8 * dp.abs(),
            "curved {dc:e} ({it_c} its) plain {dp:e} ({it_p} its)"
        );
        eprintln!("iterations: curved {it_c} ({curved} curved steps), plain {it_p}");
    }

    #[test]
    fn newton_converges_to_round_off_and_agrees_with_cg() {
        let net = small(1e-4);
        let mut newton = SolveOptions::default_for::<f64>(Method::Newton);
        newton.stop = Stop::Force(1e-12);
        let rn = crate::solve::relax::<f64>(&net, &newton);
        assert!(rn.converged(), "{:?}", rn.steps);
        assert!(rn.steps.iter().all(|s| s.residual <= 1e-12));
        let mut cg = SolveOptions::default_for::<f64>(Method::Cg);
        cg.stop = Stop::Force(1e-11);
        let rc = crate::solve::relax::<f64>(&net, &cg);
        assert!(rc.converged());
        let t = Terms::<f64>::new(&net);
        let on = crate::model::observe::observe(&net, &t, &rn.u);
        let oc = crate::model::observe::observe(&net, &t, &rc.u);
        let rel = (on.d_far - oc.d_far).abs() / on.d_far.abs();
        assert!(
            rel < 1e-6,
            "newton {} cg {} rel {rel:e}",
            on.d_far,
            oc.d_far
        );
        // The first-order error estimate of the CG answer predicts the measured difference.
        let est = d_far_correction(&net, &t, &rc.u).unwrap();
        let meas = on.d_far - oc.d_far;
        assert!(
            (est - meas).abs() <= 0.2 * meas.abs() + 1e-12 * on.d_far.abs(),
            "estimate {est:e} measured {meas:e}"
        );
        let _ = Status::Converged;
    }
}
