//! The sparse linear algebra of Newton: the fixed sparsity pattern of the free-DOF Hessian
//! ([`Pattern`]: assembly, gather and scatter between all-node and free-DOF vectors), the
//! symbolic Cholesky analysis and its orderings ([`Factorization`]), the reusable numeric factor
//! ([`Factor`]) with the Levenberg–Marquardt shift schedule, and the triangular solves
//! ([`solve_in_place`]).
//!
//! Length: Newton calls one pattern and one factor type whichever does the arithmetic — faer's
//! sparse Cholesky here, or a [`Linear`] elsewhere (the device's band kernels, their CPU twin) —
//! so the seam and both sides of it sit in the methods Newton already calls.

use super::block::{BlockFactor, BlockSymbolic};
pub use super::block::{BlockImage, FactorProfile, WIDE_SUPERNODE};
use super::hessian::{bond_block, triplet_block, M2};
pub use super::levels::{LevelPlan, SolvePlan};
use super::structure::NodeGraph;
use super::{LAMBDA_MAX, LAMBDA_MIN};
use crate::model::energy::Terms;
use crate::real::Real;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::sparse::linalg::amd;
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, CholeskySymbolicParams, LltRef, SymbolicCholesky,
    SymmetricOrdering,
};
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::{SparseColMatRef, SymbolicSparseColMat, SymbolicSparseColMatRef};
use faer::{Conj, MatMut, Par, Side};
use std::sync::{Arc, Mutex};

const NONE: u32 = u32::MAX;

/// The fixed sparsity pattern of the free-DOF Hessian (one triangle, CSC) with, for every term,
/// the value slot of each of its local entries, and the symbolic Cholesky factorisation.
///
/// Under the node-block orderings the free degrees of freedom are numbered in the elimination
/// order itself (the pattern is pre-permuted) and the symbolic analysis uses the identity
/// ordering, so faer copies nothing before a numeric factorisation; the default (supernodal)
/// stores the lower triangle, the side faer's supernodal factorisation works on. Measured on W:
/// a factorisation 1.46 -> 1.24 ms (`shared/reviews/newton-profile.md`).
pub struct Pattern {
    /// First free DOF of each node, or NONE for clamped nodes.
    dof: Vec<u32>,
    pub(super) n: usize,
    /// The stored triangle.
    side: Side,
    /// Column pointers and row indices of the stored triangle, checked once.
    csc: SymbolicSparseColMat<usize>,
    diag: Vec<usize>,
    /// Slots of the 4x4 local entries of each bond, row-major over (i.x, i.y, j.x, j.y).
    bond_slots: Vec<[u32; 16]>,
    /// Slots of the 6x6 local entries of each hinge over (j, i, k).
    tri_slots: Vec<[u32; 36]>,
    symbolic: Option<Arc<SymbolicCholesky<usize>>>,
    /// The 2x2-block symbolic factorisation ([`Factorization::NodeBlockSimplicial`], and
    /// [`Factorization::NodeBlockAuto`] when the factor is sparse).
    block: Option<Arc<BlockSymbolic>>,
    /// Linear algebra done elsewhere ([`Pattern::external`]), with the ramp that turns a
    /// rest-length vector into its fraction.
    ext: Option<External>,
}

/// The order in which [`Pattern::assemble`] sums each stored value ([`Pattern::assembly_image`]).
#[derive(Clone, Debug)]
pub struct AssemblyImage {
    /// Per stored value, where its entries start in `idx` (nnz + 1).
    pub ptr: Vec<u32>,
    /// The terms' local entries, value by value, in the order `assemble` adds them.
    pub idx: Vec<u32>,
    /// The diagonal values (their largest magnitude is the diagonal scale).
    pub diag: Vec<u32>,
}

/// Newton's linear algebra done outside this pattern (on the device, `gpu::newton`; or the
/// device's band twin on the CPU, [`crate::solve::band::CpuBand`]), in its own DOF numbering
/// ([`Linear::dofs`]). It holds one Hessian and one factor: Newton factorises before every solve, and
/// no solve uses an older factor than the last one.
pub trait Linear: Send + Sync {
    /// The matrices' DOF numbering: each node's first DOF (x; y is the next), `u32::MAX` for a
    /// clamped node.
    fn dofs(&self) -> &[u32];
    /// Free DOFs (the matrices' dimension).
    fn n(&self) -> usize;
    /// Assembles the Hessian at displacements `u` (all nodes, flat; handed over, so that a
    /// device can send it as it is) with the rest lengths at fraction `frac` of the ramp;
    /// returns its largest |diagonal entry| h (at least the smallest positive normal number),
    /// which Newton multiplies its shifts by, or 1 when [`Linear::factor`] takes its shifts as
    /// multiples of h itself (a device that assembles computes h there: `gpu::newton_sparse`).
    fn assemble(&self, u: Vec<f64>, frac: f64) -> f64;
    /// Factorises the Hessian + `mu` I; false when it is not positive definite.
    fn factor(&self, mu: f64) -> bool;
    /// Solves with the last factor, in place (free DOFs in the layout's numbering).
    fn solve(&self, rhs: &mut [f64]);
    /// [`Linear::factor`], then, when it succeeds, [`Linear::solve`] of `rhs` with the factor
    /// just made (`rhs` is left as it is otherwise): one request where a device does both.
    fn factor_solve(&self, mu: f64, rhs: &mut [f64]) -> bool {
        let ok = self.factor(mu);
        if ok {
            self.solve(rhs);
        }
        ok
    }
    /// Whether [`Linear::factor_solve_eval`] evaluates (a device that holds the terms), so that
    /// Newton asks it to instead of evaluating the trial point itself. False by default.
    fn evaluates(&self) -> bool {
        false
    }
    /// [`Linear::factor_solve`], then, where the factor is positive definite and this linear
    /// algebra [`Linear::evaluates`], the energy and the forces at the trial point `at` plus the
    /// solution (scattered to the free DOFs), in the same request, at the rest lengths of the
    /// last assembly's fraction. None as the evaluation otherwise (the default): the caller
    /// evaluates itself.
    fn factor_solve_eval(
        &self,
        mu: f64,
        rhs: &mut [f64],
        at: EvalBase,
    ) -> (bool, Option<Evaluation>) {
        let _ = at;
        (self.factor_solve(mu, rhs), None)
    }
}

/// Where [`Linear::factor_solve_eval`] evaluates: at a base point plus the solution.
#[derive(Clone, Debug, PartialEq)]
pub enum EvalBase {
    /// The displacements of the last assembly.
    State,
    /// These displacements (all nodes, flat).
    At(Vec<f64>),
}

/// The energy and the forces at a trial point, evaluated by the linear algebra
/// ([`Linear::factor_solve_eval`]): what `Problem::eval` gives there, the forces on the free
/// DOFs only (in the linear algebra's numbering; a clamped node's are zero).
#[derive(Clone, Debug, PartialEq)]
pub struct Evaluation {
    /// Stretching plus bending energy.
    pub energy: f64,
    /// Forces on the free DOFs.
    pub forces: Vec<f64>,
}

/// A [`Linear`] and the bond whose ramp gives a rest-length vector's fraction.
struct External {
    lin: Arc<dyn Linear>,
    /// The bond with the largest |final rest - initial length|, with both lengths (None: no
    /// bond is ramped, every fraction gives the same rest lengths).
    ramp: Option<(usize, f64, f64)>,
    /// Every ramped bond (rest_final != len0) with both lengths: the others' rest lengths are
    /// the same at every fraction.
    ramped: Vec<(usize, f64, f64)>,
    /// The last lookup: the largest ramp's rest length it was for (its bits), the fraction
    /// found and whether it gives its rest lengths bit for bit.
    last: Mutex<(u64, f64, bool)>,
}

/// Most fractions tried on each side of the one read off the largest ramp (in units in the
/// last place) for one that gives every ramped bond's rest length bit for bit.
const FRACTION_ULPS: usize = 1 << 12;

impl External {
    /// The fraction of the ramp that gives the rest lengths `rest`, and whether it gives them
    /// bit for bit (`Terms::rest_at_fraction`'s arithmetic on every ramped bond). Read off the
    /// largest ramp, the quotient is off the fraction the rest lengths were made with by about
    /// ulp(rest) / |ramp| (0.3000000000000003 for 0.3; for 1/6, 40 of the fraction's ulps);
    /// the fractions around it, out to twice that, are tried until one gives every ramped
    /// bond's rest length, so that a device's evaluations are at the host's rest lengths
    /// exactly. The last fraction found is tried first: a protocol step asks for the same
    /// rest lengths at every iteration.
    fn fraction<T: Real>(&self, rest: &[T]) -> (f64, bool) {
        let Some((b, l, r)) = self.ramp else {
            return (1.0, true);
        };
        let gives = |f: f64| {
            self.ramped.iter().all(|&(b, l, r)| {
                let at = if f >= 1.0 { r } else { l + (r - l) * f };
                at == rest[b].to_f64()
            })
        };
        let at = rest[b].to_f64();
        let mut last = self.last.lock().expect("fraction lock");
        let (key, f, exact) = *last;
        // The same rest lengths again: a fraction found before gives them still (checked), a
        // search that found none is not made again.
        if (exact && gives(f)) || (!exact && key == at.to_bits()) {
            return (f, exact);
        }
        let read = (at - l) / (r - l);
        // How far the quotient can be off, in the fraction's ulps.
        let ulp = |x: f64| x.abs().next_up() - x.abs();
        let reach = 2.0 * ulp(at) / (r - l).abs() / ulp(read).max(f64::MIN_POSITIVE);
        let reach = (reach.ceil() as usize + 2).min(FRACTION_ULPS);
        let (mut up, mut down) = (read, read);
        let mut found = gives(read).then_some(read);
        for _ in 0..reach {
            if found.is_some() {
                break;
            }
            (up, down) = (up.next_up(), down.next_down());
            found = [up, down].into_iter().find(|&f| gives(f));
        }
        let (f, exact) = match found {
            Some(f) => (f, true),
            None => (read, false),
        };
        *last = (at.to_bits(), f, exact);
        (f, exact)
    }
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
    /// The node-block ordering, supernodal: 1.2x `auto` on whole W solves (the numeric
    /// factorisation 1.55 ms against 2.10 ms).
    NodeBlockSupernodal,
    /// The node-block ordering, simplicial on 2x2 node blocks (this crate's own factorisation,
    /// [`super::block`]): its numeric factorisation half of `node-block-supernodal`'s on W
    /// (`results/accuracy/factorization.md`), twice it on the undiluted lattice.
    NodeBlockSimplicial,
    /// The default: the node-block ordering, then `node-block-simplicial` unless its factor has
    /// more than [`DENSE_BLOCKS_PER_NODE`] blocks per node column, `node-block-supernodal`
    /// then (dense fill, where supernodes pay: p near 1).
    #[default]
    NodeBlockAuto,
}

/// Mean blocks of L per node column above which [`Factorization::NodeBlockAuto`] factorises
/// supernodally. One W-like realization per bond occupation p
/// (`results/accuracy/factorization-by-p/`, `cargo run --release --example factor -- 1 P`): the
/// block simplicial numeric factorisation took 0.64x the supernodal one's time at p = 0.6 (11.9
/// blocks per column), 0.95x at 0.7 (19.7), 1.29x at 0.8 (29.3), 1.67x at 0.9 (40.8) and 1.71x at
/// p = 1 (57.4); whole solves 0.63x, 0.94x, 1.11x, 1.34x and 1.57x.
pub const DENSE_BLOCKS_PER_NODE: f64 = 24.0;

impl Factorization {
    pub const ALL: [Factorization; 7] = [
        Factorization::Auto,
        Factorization::Simplicial,
        Factorization::Supernodal,
        Factorization::NodeBlock,
        Factorization::NodeBlockSupernodal,
        Factorization::NodeBlockSimplicial,
        Factorization::NodeBlockAuto,
    ];

    /// The node-block orderings (the pattern is pre-permuted by them).
    fn node_block(self) -> bool {
        matches!(
            self,
            Factorization::NodeBlock
                | Factorization::NodeBlockSupernodal
                | Factorization::NodeBlockSimplicial
                | Factorization::NodeBlockAuto
        )
    }

    /// The factorisation named `name` ([`Factorization::name`]); the error lists the names.
    pub fn parse(name: &str) -> Result<Factorization, String> {
        Factorization::ALL
            .into_iter()
            .find(|f| f.name() == name)
            .ok_or_else(|| {
                let names: Vec<&str> = Factorization::ALL.iter().map(|f| f.name()).collect();
                format!(
                    "{name:?} is no factorisation, allowed are {} ({} is the default)",
                    names.join(", "),
                    Factorization::default().name()
                )
            })
    }

    pub fn name(self) -> &'static str {
        match self {
            Factorization::Auto => "auto",
            Factorization::Simplicial => "simplicial",
            Factorization::Supernodal => "supernodal",
            Factorization::NodeBlock => "node-block",
            Factorization::NodeBlockSupernodal => "node-block-supernodal",
            Factorization::NodeBlockSimplicial => "node-block-simplicial",
            Factorization::NodeBlockAuto => "node-block-auto",
        }
    }
}

/// A numeric Cholesky factor L L^T = H + mu I of a [`Pattern`], with the scratch space of its
/// factorisation and solves: allocated once ([`Pattern::new_factor`]) and refilled by every
/// factorisation of a Newton solve ([`Pattern::factor_into`]).
pub struct Factor(FactorKind);

enum FactorKind {
    Sparse {
        symbolic: Arc<SymbolicCholesky<usize>>,
        values: Vec<f64>,
        factor_scratch: MemBuffer,
        solve_scratch: MemBuffer,
    },
    /// The 2x2-block simplicial factor ([`Factorization::NodeBlockSimplicial`]).
    Block(Arc<BlockSymbolic>, Box<BlockFactor>),
    /// The factor held by a [`Linear`].
    External(Arc<dyn Linear>),
}

impl Factor {
    /// Stored entries of L (0 for a factor held elsewhere).
    pub fn nnz(&self) -> usize {
        match &self.0 {
            FactorKind::Sparse { values, .. } => values.len(),
            FactorKind::Block(sym, _) => 4 * sym.nnz_blocks() + 3 * sym.nnz_diag(),
            FactorKind::External(_) => 0,
        }
    }
}

/// The symbolic factorisation of the upper-triangle pattern `sym`. Node-block kinds arrive
/// pre-permuted and are analysed with the identity ordering.
fn symbolic_factor(
    sym: SymbolicSparseColMatRef<'_, usize>,
    side: Side,
    kind: Factorization,
) -> Option<SymbolicCholesky<usize>> {
    let threshold = match kind {
        Factorization::Simplicial => SupernodalThreshold::FORCE_SIMPLICIAL,
        // node-block-auto reaches faer only when the block factor is dense.
        Factorization::Supernodal
        | Factorization::NodeBlockSupernodal
        | Factorization::NodeBlockAuto => SupernodalThreshold::FORCE_SUPERNODAL,
        Factorization::Auto | Factorization::NodeBlock => SupernodalThreshold::AUTO,
        Factorization::NodeBlockSimplicial => return None,
    };
    let params = CholeskySymbolicParams {
        supernodal_flop_ratio_threshold: threshold,
        ..Default::default()
    };
    let ordering = if kind.node_block() {
        SymmetricOrdering::Identity
    } else {
        SymmetricOrdering::Amd
    };
    factorize_symbolic_cholesky(sym, side, ordering, params).ok()
}

/// The free degrees of freedom (x, y per node; NONE for a clamped node) of `nodes`.
fn local_dofs<const N: usize, const D: usize>(dof: &[u32], nodes: [u32; N]) -> [u32; D] {
    let mut l = [NONE; D];
    for (p, &nd) in nodes.iter().enumerate() {
        let d = dof[nd as usize];
        if d != NONE {
            l[2 * p] = d;
            l[2 * p + 1] = d + 1;
        }
    }
    l
}

/// Whether every value is finite: without an early exit, so that it compiles to vector
/// compares (`all` stopped at the first non-finite value and ran one value at a time: 5 % of a
/// W factorisation).
fn all_finite(vals: &[f64]) -> bool {
    vals.iter().fold(true, |ok, v| ok & v.is_finite())
}

/// AMD on the node graph `g` of a pattern whose degrees of freedom come in (x, y) pairs 2i,
/// 2i + 1, expanded to the degrees of freedom: (forward, inverse) permutations.
fn node_block_ordering(n: usize, g: &NodeGraph) -> Option<(Vec<usize>, Vec<usize>)> {
    let m = n / 2;
    let (ptr, rows) = g.upper();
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

/// Adds a bond's 4x4 block (2x2 node blocks over its ends i, j) to the stored values `vals`
/// through its slots `s` (row-major over the block's entries; NONE: not stored).
#[inline(always)]
pub(super) fn add_bond_block(vals: &mut [f64], s: &[u32; 16], blk: &[[M2; 2]; 2]) {
    for p in 0..4 {
        for q in 0..4 {
            let k = s[p * 4 + q];
            if k != NONE {
                vals[k as usize] += blk[p / 2][q / 2][p % 2][q % 2];
            }
        }
    }
}

/// Adds a hinge's 6x6 block (2x2 node blocks over j, i, k) to `vals` through its slots `s`.
#[inline(always)]
pub(super) fn add_triplet_block(vals: &mut [f64], s: &[u32; 36], blk: &[[M2; 3]; 3]) {
    for p in 0..6 {
        for q in 0..6 {
            let k = s[p * 6 + q];
            if k != NONE {
                vals[k as usize] += blk[p / 2][q / 2][p % 2][q % 2];
            }
        }
    }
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
        let side = if matches!(
            kind,
            Factorization::NodeBlockSupernodal
                | Factorization::NodeBlockSimplicial
                | Factorization::NodeBlockAuto
        ) {
            Side::Lower
        } else {
            Side::Upper
        };
        if kind.node_block() && n > 0 {
            // Number the degrees of freedom in the node-block elimination order.
            if let Some((_, inv)) = node_block_ordering(n, &NodeGraph::new(t, &dof, n)) {
                for d in dof.iter_mut().filter(|d| **d != NONE) {
                    *d = inv[*d as usize] as u32;
                }
            }
        }
        Self::build(t, dof, n, side, kind)
    }

    /// The pattern for the numbering `dof` (`n` free degrees of freedom), storing `side`.
    fn build<T: Real>(
        t: &Terms<T>,
        dof: Vec<u32>,
        n: usize,
        side: Side,
        kind: Factorization,
    ) -> Pattern {
        let graph = NodeGraph::new(t, &dof, n);
        let (col_ptr, row_idx) = graph.scalar(side);
        let bond_local: Vec<[u32; 4]> = (0..t.n_bonds())
            .map(|b| local_dofs(&dof, [t.bi[b], t.bj[b]]))
            .collect();
        let tri_local: Vec<[u32; 6]> = (0..t.n_triplets())
            .map(|m| local_dofs(&dof, [t.tj[m], t.ti[m], t.tk[m]]))
            .collect();
        // Row-major over the local entries, one 2x2 node block at a time.
        let slots_of = |l: &[u32], out: &mut [u32]| {
            let m = l.len();
            out.fill(NONE);
            for p in (0..m).step_by(2) {
                for q in (0..m).step_by(2) {
                    if l[p] == NONE || l[q] == NONE {
                        continue;
                    }
                    let blk = graph.block_slots(&col_ptr, side, l[p], l[q]);
                    for t in 0..2 {
                        out[(p + t) * m + q..(p + t) * m + q + 2]
                            .copy_from_slice(&blk[2 * t..2 * t + 2]);
                    }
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
        // The diagonal entry opens a column of the lower triangle and closes one of the upper.
        let diag = (0..n)
            .map(|c| match side {
                Side::Lower => col_ptr[c],
                Side::Upper => col_ptr[c + 1] - 1,
            })
            .collect();
        let csc = SymbolicSparseColMat::new_checked(n, n, col_ptr, None, row_idx);
        // faer's symbolic analysis reads the upper triangle (with the identity ordering it uses
        // the input as is); the numeric supernodal factorisation reads the lower one.
        let block = match kind {
            Factorization::NodeBlockSimplicial | Factorization::NodeBlockAuto if n > 0 => {
                BlockSymbolic::new(csc.as_ref())
            }
            _ => None,
        }
        .filter(|b| {
            kind == Factorization::NodeBlockSimplicial
                || (b.nnz_blocks() as f64) <= DENSE_BLOCKS_PER_NODE * b.nnz_diag() as f64
        })
        .map(Arc::new);
        let symbolic = if n > 0 && block.is_none() {
            if side == Side::Upper {
                symbolic_factor(csc.as_ref(), side, kind)
            } else {
                let (cp, ri) = graph.scalar(Side::Upper);
                let upper = SymbolicSparseColMatRef::new_checked(n, n, &cp, None, &ri);
                symbolic_factor(upper, Side::Upper, kind)
            }
            .map(Arc::new)
        } else {
            None
        };
        Pattern {
            dof,
            n,
            side,
            csc,
            diag,
            bond_slots,
            tri_slots,
            symbolic,
            block,
            ext: None,
        }
    }

    /// The pattern of `t` whose linear algebra is `lin`'s (in its DOF numbering): the
    /// assembled "values" are then only the largest |diagonal entry|, and the factor lives in
    /// `lin`. The rest lengths Newton assembles at reach `lin` as their fraction of the ramp,
    /// read off the bond with the largest ramp (equal to the rest lengths to round-off).
    pub fn external<T: Real>(t: &Terms<T>, lin: Arc<dyn Linear>) -> Pattern {
        let dof = lin.dofs().to_vec();
        assert_eq!(dof.len(), t.n_nodes, "numbering of another network");
        let n = lin.n();
        let ramped: Vec<(usize, f64, f64)> = (0..t.n_bonds())
            .map(|b| (b, t.len0[b].to_f64(), t.rest_final[b].to_f64()))
            .filter(|&(_, l, r)| l != r)
            .collect();
        let ramp = ramped
            .iter()
            .copied()
            .max_by(|a, b| (a.2 - a.1).abs().total_cmp(&(b.2 - b.1).abs()));
        Pattern {
            dof,
            n,
            side: Side::Lower,
            csc: SymbolicSparseColMat::new_checked(0, 0, vec![0], None, vec![]),
            diag: Vec::new(),
            bond_slots: Vec::new(),
            tri_slots: Vec::new(),
            symbolic: None,
            block: None,
            ext: Some(External {
                lin,
                ramp,
                ramped,
                last: Mutex::new((f64::NAN.to_bits(), 1.0, false)),
            }),
        }
    }

    /// Each node's first DOF (x; y is the next) in this pattern's numbering, `u32::MAX` for a
    /// clamped node.
    pub fn dofs(&self) -> &[u32] {
        &self.dof
    }

    /// Number of free degrees of freedom.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Stored entries of the upper triangle.
    pub fn nnz(&self) -> usize {
        self.csc.row_idx().len()
    }

    /// Assembles the free-DOF Hessian at `u` into `vals` (length `nnz`).
    pub fn assemble<T: Real>(&self, t: &Terms<T>, rest: &[T], u: &[T], vals: &mut Vec<f64>) {
        if let Some(ext) = &self.ext {
            let frac = ext.fraction(rest).0;
            let u: Vec<f64> = u.iter().map(|x| x.to_f64()).collect();
            vals.clear();
            vals.push(ext.lin.assemble(u, frac));
            return;
        }
        vals.clear();
        vals.resize(self.nnz(), 0.0);
        #[cfg(target_arch = "x86_64")]
        if let Some((t, rest, u)) = crate::model::energy::as_f64(t, rest, u) {
            let slots = (&self.bond_slots[..], &self.tri_slots[..]);
            // SAFETY: `as_f64` returns Some only where the CPU has AVX2.
            return unsafe { super::hessian::avx2::assemble(t, rest, u, slots, vals) };
        }
        self.assemble_portable(t, rest, u, vals);
    }

    /// The body of [`Self::assemble`] as compiled everywhere, into `vals` (zeroed, the
    /// pattern's length).
    pub fn assemble_portable<T: Real>(&self, t: &Terms<T>, rest: &[T], u: &[T], vals: &mut [f64]) {
        for b in 0..t.n_bonds() {
            add_bond_block(vals, &self.bond_slots[b], &bond_block(t, rest, u, b));
        }
        for m in 0..t.n_triplets() {
            add_triplet_block(vals, &self.tri_slots[m], &triplet_block(t, u, m));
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

    /// Whether factors of this pattern are the 2x2-block simplicial ones (what
    /// [`Factorization::NodeBlockAuto`] chose).
    pub fn block_simplicial(&self) -> bool {
        self.block.is_some()
    }

    /// The shape of the 2x2-block factor ([`FactorProfile`]); None when this pattern's
    /// factors are not the block ones (see [`Pattern::block_simplicial`]).
    pub fn factor_profile(&self) -> Option<FactorProfile> {
        self.block.as_ref().map(|b| b.profile())
    }

    /// How [`Pattern::assemble`] sums each stored value, for a device kernel that assembles by
    /// gathering (`gpu::sparse`): the terms' local entries are numbered bond b's entry e
    /// (row-major over (i.x, i.y, j.x, j.y)) at 16 b + e, then hinge m's entry e (over (j, i, k))
    /// at 16 n_bonds + 36 m + e; value k is the sum of the entries `idx[ptr[k]..ptr[k + 1]]`, in
    /// that order, from zero, as `assemble` adds them. `diag` are the values whose largest
    /// magnitude [`Pattern::diag_scale`] is.
    pub fn assembly_image(&self) -> AssemblyImage {
        let nnz = self.nnz();
        let mut count = vec![0u32; nnz + 1];
        // Entry e of the bonds' slots, then of the hinges' (numbered on from the bonds').
        let (bonds, hinges) = (
            self.bond_slots.as_flattened(),
            self.tri_slots.as_flattened(),
        );
        for &k in bonds.iter().chain(hinges).filter(|&&k| k != NONE) {
            count[k as usize + 1] += 1;
        }
        for k in 0..nnz {
            count[k + 1] += count[k];
        }
        let mut at = count.clone();
        let mut idx = vec![0u32; count[nnz] as usize];
        for (e, &k) in bonds.iter().chain(hinges).enumerate() {
            if k != NONE {
                idx[at[k as usize] as usize] = e as u32;
                at[k as usize] += 1;
            }
        }
        AssemblyImage {
            ptr: count,
            idx,
            diag: self.diag.iter().map(|&d| d as u32).collect(),
        }
    }

    /// The 2x2-block factorisation's structure as flat arrays for a device kernel
    /// ([`BlockImage`]); None when this pattern's factors are not the block ones.
    pub fn block_image(&self) -> Option<BlockImage> {
        self.block.as_ref().map(|b| b.image())
    }

    /// Storage for this pattern's factors (None without a symbolic factorisation).
    pub fn new_factor(&self) -> Option<Factor> {
        if let Some(ext) = &self.ext {
            return Some(Factor(FactorKind::External(ext.lin.clone())));
        }
        if let Some(b) = &self.block {
            return Some(Factor(FactorKind::Block(
                b.clone(),
                Box::new(b.new_factor()),
            )));
        }
        let sym = self.symbolic.as_ref()?;
        Some(Factor(FactorKind::Sparse {
            symbolic: sym.clone(),
            values: vec![0.0; sym.len_val()],
            factor_scratch: MemBuffer::new(
                sym.factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default()),
            ),
            solve_scratch: MemBuffer::new(sym.solve_in_place_scratch::<f64>(1, Par::Seq)),
        }))
    }

    /// Cholesky factorisation of H + mu I (H given by `vals`) into `f` (from
    /// [`Pattern::new_factor`]); false if it is not positive definite, and `f` then holds no
    /// usable factor.
    pub fn factor_into(&self, vals: &[f64], mu: f64, work: &mut Vec<f64>, f: &mut Factor) -> bool {
        let (symbolic, values, factor_scratch) = match &mut f.0 {
            FactorKind::External(lin) => {
                return mu.is_finite() && vals[0].is_finite() && lin.factor(mu)
            }
            FactorKind::Block(sym, num) => {
                return mu.is_finite() && all_finite(vals) && sym.factor(vals, mu, num)
            }
            FactorKind::Sparse {
                symbolic,
                values,
                factor_scratch,
                ..
            } => (symbolic, values, factor_scratch),
        };
        work.clear();
        work.extend_from_slice(vals);
        for &d in &self.diag {
            work[d] += mu;
        }
        if work.iter().any(|v| !v.is_finite()) {
            return false;
        }
        symbolic
            .factorize_numeric_llt(
                values,
                SparseColMatRef::new(self.csc.as_ref(), work),
                self.side,
                Default::default(),
                Par::Seq,
                MemStack::new(factor_scratch),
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
        if self.ext.is_some() {
            return vals[0];
        }
        self.diag
            .iter()
            .map(|&d| vals[d].abs())
            .fold(0.0, f64::max)
            .max(f64::MIN_POSITIVE)
    }

    /// Factorises H + lambda h I into `f` with the smallest lambda in {lambda0, 10 lambda0, ...}
    /// (starting at `LAMBDA_MIN` when lambda0 = 0) that succeeds; returns the lambda used.
    pub(crate) fn factor_shifted_into(
        &self,
        vals: &[f64],
        lambda0: f64,
        work: &mut Vec<f64>,
        f: &mut Factor,
    ) -> Option<f64> {
        self.ladder(vals, lambda0, |mu| self.factor_into(vals, mu, work, f))
    }

    /// [`Pattern::factor_shifted_into`], then the solve of `rhs` (free DOFs) in place with the
    /// factor it made, as [`Pattern::factor_solve_into`] does at each rung.
    pub(crate) fn factor_shifted_solve_into(
        &self,
        vals: &[f64],
        lambda0: f64,
        work: &mut Vec<f64>,
        f: &mut Factor,
        rhs: &mut [f64],
    ) -> Option<f64> {
        self.factor_shifted_solve_eval_into(vals, lambda0, work, f, rhs, false)
            .map(|(lambda, _)| lambda)
    }

    /// [`Pattern::factor_into`], then on success the solve of `rhs` (free DOFs) in place with
    /// the factor just made; `rhs` is left as it is on failure. The same arithmetic as the two
    /// calls, in one request to linear algebra done elsewhere ([`Linear::factor_solve`]).
    pub fn factor_solve_into(
        &self,
        vals: &[f64],
        mu: f64,
        work: &mut Vec<f64>,
        f: &mut Factor,
        rhs: &mut [f64],
    ) -> bool {
        self.factor_solve_eval_into(vals, mu, work, f, rhs, None).0
    }

    /// Whether the linear algebra evaluates the trial points it solves for
    /// ([`Linear::evaluates`]) at rest lengths `rest`: they reach it as their fraction of the
    /// ramp, so only where a fraction gives `rest` bit for bit.
    pub(crate) fn evaluates_at<T: Real>(&self, rest: &[T]) -> bool {
        self.ext
            .as_ref()
            .is_some_and(|e| e.lin.evaluates() && e.fraction(rest).1)
    }

    /// [`Pattern::factor_solve_into`], and with `at` the linear algebra's evaluation at `at`
    /// plus the solution ([`Linear::factor_solve_eval`]; None where it does not evaluate, or
    /// without `at`).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn factor_solve_eval_into(
        &self,
        vals: &[f64],
        mu: f64,
        work: &mut Vec<f64>,
        f: &mut Factor,
        rhs: &mut [f64],
        at: Option<EvalBase>,
    ) -> (bool, Option<Evaluation>) {
        if let FactorKind::External(lin) = &f.0 {
            if !(mu.is_finite() && vals[0].is_finite()) {
                return (false, None);
            }
            return match at {
                Some(at) => lin.factor_solve_eval(mu, rhs, at),
                None => (lin.factor_solve(mu, rhs), None),
            };
        }
        let ok = self.factor_into(vals, mu, work, f);
        if ok {
            solve_in_place(f, rhs);
        }
        (ok, None)
    }

    /// [`Pattern::factor_shifted_solve_into`] with the evaluation at the state plus the
    /// solution where `evaluate` is set and the linear algebra evaluates
    /// ([`Pattern::factor_solve_eval_into`]).
    pub(crate) fn factor_shifted_solve_eval_into(
        &self,
        vals: &[f64],
        lambda0: f64,
        work: &mut Vec<f64>,
        f: &mut Factor,
        rhs: &mut [f64],
        evaluate: bool,
    ) -> Option<(f64, Option<Evaluation>)> {
        let mut ev = None;
        let lambda = self.ladder(vals, lambda0, |mu| {
            let at = evaluate.then_some(EvalBase::State);
            let (ok, e) = self.factor_solve_eval_into(vals, mu, work, f, rhs, at);
            ev = e;
            ok
        })?;
        Some((lambda, ev))
    }

    /// The smallest lambda in {lambda0, 10 lambda0, ...} (from `LAMBDA_MIN` when lambda0 is
    /// below it) for which `attempt(lambda h)` succeeds, h the diagonal scale of `vals`.
    fn ladder(
        &self,
        vals: &[f64],
        lambda0: f64,
        mut attempt: impl FnMut(f64) -> bool,
    ) -> Option<f64> {
        let h = self.diag_scale(vals);
        let mut lambda = lambda0;
        loop {
            if attempt(lambda * h) {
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
    pub(crate) fn factor_shifted(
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
    match &mut l.0 {
        FactorKind::Sparse {
            symbolic,
            values,
            solve_scratch,
            ..
        } => LltRef::new(symbolic, values).solve_in_place_with_conj(
            Conj::No,
            MatMut::from_column_major_slice_mut(rhs, n, 1),
            Par::Seq,
            MemStack::new(solve_scratch),
        ),
        FactorKind::Block(sym, num) => sym.solve(num, rhs),
        FactorKind::External(lin) => lin.solve(rhs),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solve::newton::hess_vec;
    use crate::solve::newton::tests::{random, small};

    /// (H + mu I) x with H the symmetric matrix of the stored triangle `vals`.
    fn sym_product(pat: &Pattern, vals: &[f64], mu: f64, x: &[f64]) -> Vec<f64> {
        let mut y: Vec<f64> = x.iter().map(|v| mu * v).collect();
        for c in 0..pat.n() {
            for k in pat.csc.col_ptr()[c]..pat.csc.col_ptr()[c + 1] {
                let r = pat.csc.row_idx()[k];
                y[r] += vals[k] * x[c];
                if r != c {
                    y[c] += vals[k] * x[r];
                }
            }
        }
        y
    }

    /// The block image's solve levels: every row once, after the rows it needs (forward) and
    /// every column after the columns it needs (backward); each row's blocks by ascending
    /// column, at the places the factorisation fills them (column i's blocks in ascending row,
    /// inside column i).
    #[test]
    fn the_block_images_solve_levels_respect_every_dependency() {
        let net = small(1e-3);
        let t = Terms::<f64>::new(&net);
        let pat = Pattern::with_factorization(&t, Factorization::NodeBlockSimplicial);
        let im = pat.block_image().expect("a block pattern");
        let nb = im.nb as usize;
        let level = |lvl: &[u32], items: &[u32]| {
            let mut of = vec![u32::MAX; nb];
            for v in 0..lvl.len() - 1 {
                for &k in &items[lvl[v] as usize..lvl[v + 1] as usize] {
                    assert_eq!(of[k as usize], u32::MAX, "item {k} twice");
                    of[k as usize] = v as u32;
                }
            }
            assert!(of.iter().all(|&v| v != u32::MAX), "an item without a level");
            of
        };
        let (fl, bl) = (level(&im.f_lvl, &im.f_row), level(&im.b_lvl, &im.b_col));
        assert!(
            im.f_lvl.len() > 2 && im.f_lvl.len() - 1 < nb,
            "some rows share a level"
        );
        let mut last_row = vec![None; nb];
        for k in 0..nb {
            let cols = &im.g_col[im.g_ptr[k] as usize..im.g_ptr[k + 1] as usize];
            let pos = &im.g_pos[im.g_ptr[k] as usize..im.g_ptr[k + 1] as usize];
            let mut row = im.r_idx[im.r_ptr[k] as usize..im.r_ptr[k + 1] as usize].to_vec();
            row.sort_unstable();
            assert_eq!(
                cols,
                row.as_slice(),
                "row {k}: its blocks by ascending column"
            );
            for (&i, &p) in cols.iter().zip(pos) {
                assert!(fl[i as usize] < fl[k], "row {k} before row {i}");
                assert!(bl[k] < bl[i as usize], "column {i} before column {k}");
                assert!((im.l_ptr[i as usize]..im.l_ptr[i as usize + 1]).contains(&p));
                assert!(
                    last_row[i as usize].is_none_or(|q| q < p),
                    "column {i} out of order"
                );
                last_row[i as usize] = Some(p);
            }
        }
        let mut all = im.g_pos.clone();
        all.sort_unstable();
        assert!(
            all.iter().enumerate().all(|(e, &p)| p == e as u32),
            "every block once"
        );
    }

    #[test]
    fn the_block_factor_gives_the_same_bits_in_each_compilation() {
        // Where the CPU has AVX2, `factor` runs the AVX2 build; it must make the portable
        // build's factor bit for bit, and fail where it fails (on a CPU without AVX2 both are
        // the portable build and this checks nothing more).
        let net = small(1e-6);
        let t = Terms::<f64>::new(&net);
        let pat = Pattern::with_factorization(&t, Factorization::NodeBlockSimplicial);
        let sym = pat.block.as_ref().expect("a block pattern");
        let u = random(2 * t.n_nodes, 0.2, 5);
        let mut vals = Vec::new();
        pat.assemble(&t, &t.rest_at(net.steps, net.steps), &u, &mut vals);
        let h = pat.diag_scale(&vals);
        let (mut ok, mut failed) = (0, 0);
        for lambda in [0.0, 1e-12, 1e-9, 1e-6, 1e-3, 1.0] {
            let (mut a, mut b) = (sym.new_factor(), sym.new_factor());
            let done = sym.factor(&vals, lambda * h, &mut a);
            assert_eq!(
                done,
                sym.factor_portable(&vals, lambda * h, &mut b),
                "{lambda}"
            );
            if done {
                assert!(a.bits() == b.bits(), "lambda {lambda}: the factors differ");
                ok += 1;
            } else {
                failed += 1;
            }
        }
        assert!(ok > 0 && failed > 0, "{ok} factorised, {failed} failed");
    }

    /// Where the CPU has AVX2, `assemble` runs the four-terms-at-a-time build
    /// (`hessian/avx2.rs`); its stored values must be the portable build's bit for bit, at
    /// small and large displacements, with a zero-length bond and a zero-length hinge arm (on
    /// a CPU without AVX2 both are the portable build and this checks nothing more).
    #[test]
    fn the_avx2_assembly_is_the_portable_one_bit_for_bit() {
        let mut compared = 0;
        for kappa in [0.0, 1e-6, 1e-3] {
            let net = small(kappa);
            let t = Terms::<f64>::new(&net);
            let pat = Pattern::with_factorization(&t, Factorization::NodeBlockSimplicial);
            for (amp, frac, seed) in [(1e-9, 0.1, 1), (1e-3, 0.5, 2), (0.4, 1.0, 3)] {
                let rest = t.rest_at_fraction(frac);
                let mut u = random(2 * t.n_nodes, amp, seed);
                // Bond 0's end j on its end i (a zero-length bond and hinge arm there).
                let (i, j) = (t.bi[0] as usize, t.bj[0] as usize);
                u[2 * j] = u[2 * i] - t.e0[0][0];
                u[2 * j + 1] = u[2 * i + 1] - t.e0[0][1];
                let mut a = Vec::new();
                pat.assemble(&t, &rest, &u, &mut a);
                let mut b = vec![0.0; pat.nnz()];
                pat.assemble_portable(&t, &rest, &u, &mut b);
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert!(bits(&a) == bits(&b), "kappa {kappa}, amplitude {amp}");
                assert!(a.iter().any(|&v| v != 0.0));
                compared += 1;
            }
        }
        assert_eq!(compared, 9);
    }

    /// The factorisation's plan by levels (`BlockImage::level_plan`): each level's rows, longest
    /// pattern first, with a team size that divides the workgroup; the rows of one level reach
    /// disjoint sets of nodes (their accumulators and blocks of L never meet, what lets them run
    /// together); and fewer dependent steps than row after row.
    #[test]
    fn the_factorisations_levels_keep_their_rows_apart() {
        let net = small(1e-3);
        let t = Terms::<f64>::new(&net);
        let pat = Pattern::with_factorization(&t, Factorization::NodeBlockSimplicial);
        let im = pat.block_image().expect("a block pattern");
        let row =
            |k: u32| &im.r_idx[im.r_ptr[k as usize] as usize..im.r_ptr[k as usize + 1] as usize];
        let mut owner = vec![u32::MAX; im.nb as usize];
        for wg in [16, 64] {
            let plan = im.level_plan(wg);
            assert_eq!(plan.team.len(), im.f_lvl.len() - 1);
            for v in 0..plan.team.len() {
                let (a, b) = (im.f_lvl[v] as usize, im.f_lvl[v + 1] as usize);
                let rows = &im.f_row[a..b];
                assert!(rows.windows(2).all(|w| row(w[0]).len() >= row(w[1]).len()));
                assert!(plan.team[v].is_power_of_two() && plan.team[v] <= wg);
                for &k in rows {
                    for &i in row(k).iter().chain([&k]) {
                        assert_ne!(
                            owner[i as usize], v as u32,
                            "node {i} reached twice in level {v}"
                        );
                        owner[i as usize] = v as u32;
                    }
                }
            }
            owner.fill(u32::MAX);
            assert!(plan.team.contains(&1), "some level runs a row per thread");
            assert!(plan.total() < im.row_factor_steps(wg), "wg {wg}");
            // The solves' teams: a thread each when asked, never more steps with teams.
            let (alone, teams) = (im.solve_plan_with(wg, 1), im.solve_plan(wg));
            assert!(alone.forward.iter().chain(&alone.backward).all(|&t| t == 1));
            let sizes = teams.forward.iter().chain(&teams.backward);
            assert!(sizes.clone().all(|&t| t.is_power_of_two() && t <= wg));
            assert_eq!(teams.forward.len(), im.f_lvl.len() - 1);
            assert_eq!(teams.backward.len(), im.b_lvl.len() - 1);
            assert!(teams.steps <= alone.steps, "wg {wg}");
        }
    }

    /// The external linear algebra gets the rest lengths as a fraction of the ramp: the one
    /// that gives them bit for bit, for the fractions the protocol makes (steps, step control's
    /// parts and halvings), where the quotient read off the largest ramp is a few ulps off; a
    /// rest-length vector that no fraction gives is reported as such (the host then evaluates
    /// itself).
    #[test]
    fn the_external_fraction_gives_the_rest_lengths_bit_for_bit() {
        use crate::solve::newton::CpuLinear;
        let net = crate::model::network::Network::build(&crate::model::scene::Scene {
            nd: 10,
            ..crate::model::scene::Scene::default()
        })
        .expect("W builds");
        let t = Terms::<f64>::new(&net);
        let pat = Pattern::external(&t, Arc::new(CpuLinear::new(&t, true)));
        let ext = pat.ext.as_ref().expect("external");
        let (mut off, mut tried) = (0, 0);
        for steps in [10u32, 20, 30, 60] {
            for s in 0..=steps {
                let f = s as f64 / steps as f64;
                let rest = t.rest_at_fraction(f);
                let (b, l, r) = ext.ramp.expect("a ramp");
                off += usize::from((rest[b] - l) / (r - l) != f);
                tried += 1;
                let (g, exact) = ext.fraction(&rest);
                assert!(exact, "fraction {f}: none found");
                assert_eq!(t.rest_at_fraction(g), rest, "fraction {f}");
            }
        }
        assert!(off > 0, "the quotient alone is never off ({tried} tried)");
        let mut odd = t.rest_at_fraction(0.5);
        let (b, _, _) = ext.ramped[ext.ramped.len() / 2];
        odd[b] *= 1.0 + 1e-9;
        assert!(!ext.fraction(&odd).1, "no fraction gives a perturbed bond");
        assert!(!pat.evaluates_at(&odd));
        assert!(pat.evaluates_at(&t.rest_at_fraction(0.3)));
    }

    /// The assembly image's order is `assemble`'s: the terms' local entries gathered value by
    /// value (what `gpu::sparse`'s kernel does) give `assemble`'s values bit for bit, and its
    /// diagonal values give the same scale.
    #[test]
    fn gathering_by_the_assembly_image_is_assemble_bit_for_bit() {
        use crate::solve::newton::hessian::{bond_block, triplet_block};
        let net = small(1e-3);
        let t = Terms::<f64>::new(&net);
        let rest = t.rest_at(3, 10);
        let u = random(2 * t.n_nodes, 0.05, 5);
        for f in [
            Factorization::NodeBlockSimplicial,
            Factorization::Simplicial,
        ] {
            let pat = Pattern::with_factorization(&t, f);
            let mut vals = Vec::new();
            pat.assemble(&t, &rest, &u, &mut vals);
            let mut scratch = Vec::new();
            for b in 0..t.n_bonds() {
                let blk = bond_block(&t, &rest, &u, b);
                scratch.extend((0..16).map(|e| blk[e / 8][e % 4 / 2][e / 4 % 2][e % 2]));
            }
            for m in 0..t.n_triplets() {
                let blk = triplet_block(&t, &u, m);
                let (p, q) = (|e: usize| e / 6, |e: usize| e % 6);
                scratch.extend((0..36).map(|e| blk[p(e) / 2][q(e) / 2][p(e) % 2][q(e) % 2]));
            }
            let im = pat.assembly_image();
            assert_eq!(im.ptr.len(), vals.len() + 1);
            for (k, v) in vals.iter().enumerate() {
                let mut acc = 0.0;
                for &e in &im.idx[im.ptr[k] as usize..im.ptr[k + 1] as usize] {
                    acc += scratch[e as usize];
                }
                assert_eq!(acc.to_bits(), v.to_bits(), "value {k} under {f:?}");
            }
            let scale = im
                .diag
                .iter()
                .map(|&d| vals[d as usize].abs())
                .fold(0.0, f64::max)
                .max(f64::MIN_POSITIVE);
            assert_eq!(scale, pat.diag_scale(&vals));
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
        let y = sym_product(&pat, &vals, 0.0, &vf);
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
    fn block_factor_solves_the_shifted_system_and_agrees_with_faer_on_definiteness() {
        let net = small(1e-3);
        let t = Terms::<f64>::new(&net);
        let rest = t.rest_at(10, 10);
        // Large random displacements compress bonds: H itself is indefinite.
        let u = random(2 * t.n_nodes, 0.3, 5);
        let blk = Pattern::with_factorization(&t, Factorization::NodeBlockSimplicial);
        let sup = Pattern::with_factorization(&t, Factorization::NodeBlockSupernodal);
        assert!(blk.block.is_some() && blk.symbolic.is_none());
        let (mut vb, mut vs) = (Vec::new(), Vec::new());
        blk.assemble(&t, &rest, &u, &mut vb);
        sup.assemble(&t, &rest, &u, &mut vs);
        let h = blk.diag_scale(&vb);
        let mut work = Vec::new();
        let mut definite = Vec::new();
        let shifts = [
            -1.0, -1e-1, -1e-2, -1e-3, -1e-4, 0.0, 1e-4, 1e-3, 1e-2, 1e-1,
        ];
        for rel in shifts {
            let b_ok = blk.factor(&vb, rel * h, &mut work).is_some();
            let s_ok = sup.factor(&vs, rel * h, &mut work).is_some();
            assert_eq!(b_ok, s_ok, "shift {rel} h: block {b_ok}, faer {s_ok}");
            definite.push(b_ok);
        }
        assert!(definite.contains(&false) && definite.contains(&true));
        // (H + mu I) x = b to round-off, at the smallest of the shifts that factorises.
        let mu = shifts[definite.iter().position(|&d| d).unwrap()] * h;
        let mut f = blk.factor(&vb, mu, &mut work).unwrap();
        let b = random(blk.n(), 1.0, 6);
        let mut x = b.clone();
        solve_in_place(&mut f, &mut x);
        let y = sym_product(&blk, &vb, mu, &x);
        let norm = b.iter().map(|v| v * v).sum::<f64>().sqrt();
        let err = y
            .iter()
            .zip(&b)
            .map(|(p, q)| (p - q) * (p - q))
            .sum::<f64>()
            .sqrt();
        assert!(err < 1e-10 * norm, "relative residual {:e}", err / norm);
    }

    /// The solver arrays of a scene of outer radius `r2` (r1 = r2 / 2), dilution `p`, two dipoles.
    fn lattice_terms(r2: f64, p: f64) -> Terms<f64> {
        use crate::model::network::Network;
        use crate::model::scene::Scene;
        let s = Scene {
            r2,
            r1: r2 / 2.0,
            p,
            nd: 2,
            ..Scene::default()
        };
        Terms::<f64>::new(&Network::build(&s).unwrap())
    }

    #[test]
    fn the_block_factor_profile_counts_the_fill_faer_finds_on_the_same_ordering() {
        for (r2, p) in [(8.0, 0.55), (8.0, 1.0), (10.0, 0.6)] {
            let t = lattice_terms(r2, p);
            let blk = Pattern::with_factorization(&t, Factorization::NodeBlockSimplicial);
            let f = blk.factor_profile().unwrap();
            // faer's scalar simplicial analysis of the same pre-permuted pattern (identity
            // ordering): its L has the profile's values below the diagonal plus n diagonal ones.
            let (cp, ri) = NodeGraph::new(&t, &blk.dof, blk.n).scalar(Side::Upper);
            let upper = SymbolicSparseColMatRef::new_checked(blk.n, blk.n, &cp, None, &ri);
            let params = CholeskySymbolicParams {
                supernodal_flop_ratio_threshold: SupernodalThreshold::FORCE_SIMPLICIAL,
                ..Default::default()
            };
            let faer = factorize_symbolic_cholesky(
                upper,
                Side::Upper,
                SymmetricOrdering::Identity,
                params,
            )
            .unwrap();
            assert_eq!(f.n, blk.n);
            assert_eq!(
                f.l_entries() as usize + f.n,
                faer.len_val(),
                "R2 {r2}, p {p}"
            );
            // Every column's cost is at least its length's, the chain at most every node.
            assert!(f.multiply_adds >= f.l_entries());
            assert!(f.etree_height >= 1 && f.etree_height <= f.n / 2);
            assert!(f.widest <= f.n && f.supernodes <= f.n / 2);
            assert!((0.0..=1.0).contains(&f.wide_share));
        }
    }

    #[test]
    fn node_block_auto_keeps_the_block_factor_on_sparse_fill_and_leaves_it_on_dense() {
        // Mean blocks of L per node column under the block factorisation, and auto's choice.
        let chosen = |r2: f64, p: f64| {
            let t = lattice_terms(r2, p);
            let blk = Pattern::with_factorization(&t, Factorization::NodeBlockSimplicial);
            let b = blk.block.as_ref().unwrap();
            let per_node = b.nnz_blocks() as f64 / b.nnz_diag() as f64;
            let auto = Pattern::with_factorization(&t, Factorization::NodeBlockAuto);
            assert_eq!(auto.block.is_some(), auto.symbolic.is_none());
            (per_node, auto.block_simplicial())
        };
        let (sparse, kept) = chosen(8.0, 0.55);
        assert!(sparse < DENSE_BLOCKS_PER_NODE && kept, "{sparse}");
        let (dense, kept) = chosen(25.0, 1.0);
        assert!(dense > DENSE_BLOCKS_PER_NODE && !kept, "{dense}");
    }
}
