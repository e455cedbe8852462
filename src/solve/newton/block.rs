//! A simplicial Cholesky factorisation on 2x2 node blocks
//! ([`super::Factorization::NodeBlockSimplicial`]; the default
//! [`super::Factorization::NodeBlockAuto`] uses it unless the factor is dense).
//!
//! Every free node carries two degrees of freedom, so the free-DOF Hessian is a sparse matrix of
//! dense 2x2 blocks. Here the elimination tree, the pattern of L and the numeric factorisation
//! work on the node graph: each index operation moves a whole block (four values, eight
//! multiply-adds per update), where a scalar simplicial factorisation spends one index operation
//! per value. The numeric factorisation is up-looking (row k of L from a sparse triangular solve
//! with the rows above it, the rows' patterns from the elimination tree, found once by the
//! symbolic analysis), as in Davis, *Direct Methods for Sparse Linear Systems* (SIAM 2006),
//! ch. 4, with scalars replaced by blocks.
//! The pattern arrives pre-permuted by the node-block AMD ordering, so no permutation is applied.

use faer::sparse::SymbolicSparseColMatRef;

const NONE: u32 = u32::MAX;

/// A 2x2 block, row-major.
type B = [f64; 4];

/// The block structure of a pre-permuted scalar pattern and of its Cholesky factor.
pub(crate) struct BlockSymbolic {
    /// Node blocks.
    nb: usize,
    /// Strictly upper blocks of A by block column k (rows i < k): pointers, rows, and for
    /// entry (p, q) of A_ik the slot of the scalar value (2k + q, 2i + p) in the lower-triangle
    /// values (NONE: structurally zero).
    a_ptr: Vec<usize>,
    a_row: Vec<u32>,
    a_slot: Vec<[u32; 4]>,
    /// Slots of (x, x), (y, x), (y, y) of each diagonal block.
    d_slot: Vec<[u32; 3]>,
    /// Elimination tree of the node graph.
    parent: Vec<u32>,
    /// Column pointers of the strictly lower blocks of L.
    l_ptr: Vec<usize>,
    /// Each row's pattern of L (block columns i < k) in the order the factorisation visits
    /// them ([`Self::ereach`]): pointers (nb + 1) and columns, computed once here rather than by
    /// every numeric factorisation.
    r_ptr: Vec<usize>,
    r_idx: Vec<u32>,
    /// The place in L of each block of `r_idx`.
    r_pos: Vec<u32>,
    /// The row of each block of L, by column (rows in increasing order).
    li: Vec<u32>,
}

/// Nodes in a supernode that [`FactorProfile::wide_share`] counts as wide: 8 nodes, 16 columns,
/// dense blocks large enough for a device's register tiles.
pub const WIDE_SUPERNODE: usize = 8;

/// The shape of a 2x2-block Cholesky factor ([`super::Pattern::factor_profile`]), in scalar
/// terms comparable with the band's (`solve::band::factor_multiply_adds`).
#[derive(Clone, Copy, Debug)]
pub struct FactorProfile {
    /// Free degrees of freedom.
    pub n: usize,
    /// Strictly lower 2x2 blocks of L: the steps of the up-looking factorisation, each a
    /// dependent step for the device kernel (`gpu::sparse`, one barrier each).
    pub blocks: u64,
    /// Multiply-adds of one numeric factorisation (each column: m + m (m + 1) / 2 for its m
    /// values below the diagonal).
    pub multiply_adds: u64,
    /// Node levels of the elimination tree: the longest chain of columns that must be
    /// eliminated one after another.
    pub etree_height: usize,
    /// The largest column of L, diagonal included (the largest dense front).
    pub widest: usize,
    /// Supernodes (runs of nodes whose columns of L are nested).
    pub supernodes: usize,
    /// The share of the multiply-adds in supernodes of at least [`WIDE_SUPERNODE`] nodes.
    pub wide_share: f64,
}

impl FactorProfile {
    /// Values of L below the diagonal: four per block, and each node's (y, x) entry.
    pub fn l_entries(&self) -> u64 {
        4 * self.blocks + (self.n / 2) as u64
    }
}

/// A [`BlockSymbolic`] as flat arrays ([`super::Pattern::block_image`]): what a device kernel
/// needs to run the same factorisation (`gpu::sparse`). Slots are of the pattern's values
/// ([`super::Pattern::assemble`]), `u32::MAX` where structurally zero.
#[derive(Clone, Debug)]
pub struct BlockImage {
    /// Node blocks.
    pub nb: u32,
    /// Strictly upper blocks of A by block column: pointers (nb + 1), rows, and four value
    /// slots per block (entry (p, q) at 2 p + q).
    pub a_ptr: Vec<u32>,
    pub a_row: Vec<u32>,
    pub a_slot: Vec<u32>,
    /// Slots of (x, x), (y, x), (y, y) of each diagonal block (three per node).
    pub d_slot: Vec<u32>,
    /// Column pointers of the strictly lower blocks of L (nb + 1).
    pub l_ptr: Vec<u32>,
    /// Each row's pattern of L (block columns i < k, in the order the factorisation visits
    /// them): pointers (nb + 1) and columns.
    pub r_ptr: Vec<u32>,
    pub r_idx: Vec<u32>,
    /// The place in L of each block of `r_idx` (L_ki for row k and column i): the blocks of
    /// column i above it are those of the rows j < k, which the factorisation by levels reads.
    pub r_pos: Vec<u32>,
    /// The forward solve by levels: the rows of each level (`f_lvl` pointers into `f_row`,
    /// the longest pattern first) depend only on rows of earlier levels, so a level's rows run
    /// together; the factorisation shares these levels ([`BlockImage::level_plan`]). Each row k's
    /// blocks L_ki by ascending i (the order the CPU's column-by-column solve subtracts them):
    /// pointers `g_ptr` (nb + 1), columns `g_col` and the blocks' places in L `g_pos`.
    pub f_lvl: Vec<u32>,
    pub f_row: Vec<u32>,
    pub g_ptr: Vec<u32>,
    pub g_col: Vec<u32>,
    pub g_pos: Vec<u32>,
    /// The backward solve by levels: the columns of each level (`b_lvl` pointers into `b_col`,
    /// the longest first) depend only on columns of earlier levels.
    pub b_lvl: Vec<u32>,
    pub b_col: Vec<u32>,
}

/// Items grouped by level: pointers (levels + 1) and the items, level by level, the longest
/// (`len`) first and ties in ascending order (a pass of teams runs as long as its first item).
fn by_level(level: &[u32], len: impl Fn(usize) -> u32) -> (Vec<u32>, Vec<u32>) {
    let n_lvl = level.iter().map(|&l| l as usize + 1).max().unwrap_or(0);
    let mut ptr = vec![0u32; n_lvl + 1];
    for &l in level {
        ptr[l as usize + 1] += 1;
    }
    for v in 0..n_lvl {
        ptr[v + 1] += ptr[v];
    }
    let mut at = ptr.clone();
    let mut items = vec![0u32; level.len()];
    for (k, &l) in level.iter().enumerate() {
        items[at[l as usize] as usize] = k as u32;
        at[l as usize] += 1;
    }
    for w in ptr.windows(2) {
        items[w[0] as usize..w[1] as usize]
            .sort_by_key(|&k| (std::cmp::Reverse(len(k as usize)), k));
    }
    (ptr, items)
}

/// The numeric factor and its scratch space.
pub(crate) struct BlockFactor {
    /// Strictly lower blocks L_ki by column i (rows k, in increasing order: `BlockSymbolic::li`).
    lx: Vec<B>,
    /// Lower Cholesky factor of each diagonal block, its diagonal inverted: (1 / l00, l10,
    /// 1 / l11). The divisions are made once per row, and every block of L and every solve
    /// multiplies: a division's latency held each block's step up (about a third of the
    /// factorisation's time on `hard-dr01-nd10.json`, perf).
    d: Vec<[f64; 3]>,
    x: Vec<B>,
}

#[cfg(test)]
impl BlockFactor {
    /// Every value of the factor, as bits.
    pub(crate) fn bits(&self) -> Vec<u64> {
        let lx = self.lx.iter().flatten();
        lx.chain(self.d.iter().flatten())
            .map(|v| v.to_bits())
            .collect()
    }
}

impl BlockSymbolic {
    /// The block structure of the lower-triangle scalar pattern `lower` (n even, DOFs 2c, 2c + 1
    /// of node c adjacent); None when the pattern is not made of node pairs.
    pub(crate) fn new(lower: SymbolicSparseColMatRef<'_, usize>) -> Option<BlockSymbolic> {
        let n = lower.nrows();
        if n % 2 != 0 {
            return None;
        }
        let nb = n / 2;
        let mut cols: Vec<Vec<(u32, [u32; 4])>> = vec![Vec::new(); nb];
        let mut d_slot = vec![[NONE; 3]; nb];
        let (cp, ri) = (lower.col_ptr(), lower.row_idx());
        for c in 0..n {
            for (k, &r) in ri.iter().enumerate().take(cp[c + 1]).skip(cp[c]) {
                if r < c {
                    return None;
                }
                let (rb, cb) = (r / 2, c / 2);
                if rb == cb {
                    let which = match (r % 2, c % 2) {
                        (0, 0) => 0,
                        (1, 0) => 1,
                        _ => 2,
                    };
                    d_slot[cb][which] = k as u32;
                } else {
                    // The scalar (r, c) = (2 rb + q, 2 cb + p) is entry (p, q) of A_{cb, rb}.
                    let (p, q) = (c % 2, r % 2);
                    let col = &mut cols[rb];
                    let pos = match col.iter().position(|e| e.0 == cb as u32) {
                        Some(pos) => pos,
                        None => {
                            col.push((cb as u32, [NONE; 4]));
                            col.len() - 1
                        }
                    };
                    col[pos].1[2 * p + q] = k as u32;
                }
            }
        }
        let mut a_ptr = Vec::with_capacity(nb + 1);
        let (mut a_row, mut a_slot) = (Vec::new(), Vec::new());
        a_ptr.push(0);
        for col in cols.iter_mut() {
            col.sort_unstable_by_key(|e| e.0);
            for &(r, s) in col.iter() {
                a_row.push(r);
                a_slot.push(s);
            }
            a_ptr.push(a_row.len());
        }
        // Elimination tree (Davis, cs_etree, with path compression through `ancestor`).
        let mut parent = vec![NONE; nb];
        let mut ancestor = vec![NONE; nb];
        for k in 0..nb {
            for &i0 in &a_row[a_ptr[k]..a_ptr[k + 1]] {
                let mut i = i0;
                while i != NONE && (i as usize) < k {
                    let next = ancestor[i as usize];
                    ancestor[i as usize] = k as u32;
                    if next == NONE {
                        parent[i as usize] = k as u32;
                    }
                    i = next;
                }
            }
        }
        let mut sym = BlockSymbolic {
            nb,
            a_ptr,
            a_row,
            a_slot,
            d_slot,
            parent,
            l_ptr: Vec::new(),
            r_ptr: Vec::with_capacity(nb + 1),
            r_idx: Vec::new(),
            r_pos: Vec::new(),
            li: Vec::new(),
        };
        // The row patterns of L, and from them the column counts.
        let mut count = vec![0usize; nb];
        let (mut stack, mut flag) = (vec![0u32; nb], vec![NONE; nb]);
        sym.r_ptr.push(0);
        for k in 0..nb {
            let top = sym.ereach(k, &mut stack, &mut flag);
            for &i in &stack[top..] {
                count[i as usize] += 1;
            }
            sym.r_idx.extend_from_slice(&stack[top..]);
            sym.r_ptr.push(sym.r_idx.len());
        }
        let mut l_ptr = Vec::with_capacity(nb + 1);
        l_ptr.push(0);
        for c in count {
            l_ptr.push(l_ptr.last().unwrap() + c);
        }
        // Column i fills as the rows that reach it are factorised, in ascending order of row.
        let mut fill = l_ptr[..nb].to_vec();
        sym.li = vec![0; sym.r_idx.len()];
        sym.r_pos = Vec::with_capacity(sym.r_idx.len());
        for k in 0..nb {
            for &i in &sym.r_idx[sym.r_ptr[k]..sym.r_ptr[k + 1]] {
                let p = fill[i as usize];
                fill[i as usize] += 1;
                sym.li[p] = k as u32;
                sym.r_pos.push(p as u32);
            }
        }
        sym.l_ptr = l_ptr;
        Some(sym)
    }

    /// Diagonal blocks.
    pub(crate) fn nnz_diag(&self) -> usize {
        self.nb
    }

    /// Stored blocks of L (strictly lower).
    pub(crate) fn nnz_blocks(&self) -> usize {
        *self.l_ptr.last().unwrap_or(&0)
    }

    /// The shape of the factor: fill, work, depth of the elimination tree and supernodes
    /// ([`FactorProfile`]).
    pub(crate) fn profile(&self) -> FactorProfile {
        let nb = self.nb;
        let count = |i: usize| self.l_ptr[i + 1] - self.l_ptr[i];
        // Scalar column 2i has its y partner and 2 c_i values below the diagonal, 2i + 1 has
        // 2 c_i; a column with m of them costs m + m (m + 1) / 2 multiply-adds, the band's rule.
        let cost = |m: u64| m + m * (m + 1) / 2;
        let work = |i: usize| cost(2 * count(i) as u64 + 1) + cost(2 * count(i) as u64);
        let multiply_adds: u64 = (0..nb).map(work).sum();
        let widest = (0..nb).map(|i| 2 * count(i) + 1).max().unwrap_or(0);
        // Depth: parents have higher indices, so one pass from the root down.
        let mut depth = vec![1usize; nb];
        for i in (0..nb).rev() {
            if self.parent[i] != NONE {
                depth[i] = depth[self.parent[i] as usize] + 1;
            }
        }
        // Supernodes: node i + 1 continues node i's supernode when it is i's parent and its
        // column of L is i's without i + 1 (nested columns, one dense block of columns).
        let (mut supernodes, mut wide_work) = (0usize, 0u64);
        let (mut start, mut run_work) = (0usize, 0u64);
        for i in 0..nb {
            run_work += work(i);
            let ends =
                i + 1 == nb || self.parent[i] != (i + 1) as u32 || count(i + 1) + 1 != count(i);
            if ends {
                supernodes += 1;
                if i + 1 - start >= WIDE_SUPERNODE {
                    wide_work += run_work;
                }
                (start, run_work) = (i + 1, 0);
            }
        }
        FactorProfile {
            n: 2 * nb,
            blocks: self.nnz_blocks() as u64,
            multiply_adds,
            etree_height: depth.into_iter().max().unwrap_or(0),
            widest,
            supernodes,
            wide_share: wide_work as f64 / multiply_adds.max(1) as f64,
        }
    }

    /// The structure as flat arrays for a device kernel that runs this factorisation
    /// (`gpu::sparse`), with every row's pattern written out in the order [`Self::ereach`]
    /// visits it, so that the kernel needs no elimination tree.
    pub(crate) fn image(&self) -> BlockImage {
        let u = |v: &[usize]| v.iter().map(|&x| x as u32).collect::<Vec<u32>>();
        let (mut g_ptr, mut g_col, mut g_pos) = (vec![0u32], Vec::new(), Vec::new());
        let mut f_level = vec![0u32; self.nb];
        for k in 0..self.nb {
            let (r0, r1) = (self.r_ptr[k], self.r_ptr[k + 1]);
            let mut blocks: Vec<(u32, u32)> = self.r_idx[r0..r1]
                .iter()
                .copied()
                .zip(self.r_pos[r0..r1].iter().copied())
                .collect();
            blocks.sort_unstable();
            f_level[k] = blocks
                .iter()
                .map(|&(i, _)| f_level[i as usize] + 1)
                .max()
                .unwrap_or(0);
            g_col.extend(blocks.iter().map(|b| b.0));
            g_pos.extend(blocks.iter().map(|b| b.1));
            g_ptr.push(g_col.len() as u32);
        }
        let mut b_level = vec![0u32; self.nb];
        for c in (0..self.nb).rev() {
            b_level[c] = self.li[self.l_ptr[c]..self.l_ptr[c + 1]]
                .iter()
                .map(|&k| b_level[k as usize] + 1)
                .max()
                .unwrap_or(0);
        }
        let r_ptr = u(&self.r_ptr);
        let (f_lvl, f_row) = by_level(&f_level, |k| r_ptr[k + 1] - r_ptr[k]);
        let l_ptr = u(&self.l_ptr);
        let (b_lvl, b_col) = by_level(&b_level, |c| l_ptr[c + 1] - l_ptr[c]);
        BlockImage {
            nb: self.nb as u32,
            a_ptr: u(&self.a_ptr),
            a_row: self.a_row.clone(),
            a_slot: self.a_slot.iter().flatten().copied().collect(),
            d_slot: self.d_slot.iter().flatten().copied().collect(),
            l_ptr,
            r_ptr,
            r_idx: self.r_idx.clone(),
            r_pos: self.r_pos.clone(),
            f_lvl,
            f_row,
            g_ptr,
            g_col,
            g_pos,
            b_lvl,
            b_col,
        }
    }

    /// The pattern of row k of L (block columns i < k), in `stack[top..]` in topological order
    /// (Davis, cs_ereach); `flag` marks with stamp k.
    fn ereach(&self, k: usize, stack: &mut [u32], flag: &mut [u32]) -> usize {
        let mut top = self.nb;
        flag[k] = k as u32;
        for &i0 in &self.a_row[self.a_ptr[k]..self.a_ptr[k + 1]] {
            let mut i = i0;
            let mut len = 0;
            while flag[i as usize] != k as u32 {
                stack[len] = i;
                len += 1;
                flag[i as usize] = k as u32;
                i = self.parent[i as usize];
            }
            while len > 0 {
                top -= 1;
                len -= 1;
                stack[top] = stack[len];
            }
        }
        top
    }

    /// Storage for a numeric factor.
    pub(crate) fn new_factor(&self) -> BlockFactor {
        let m = self.nnz_blocks();
        BlockFactor {
            lx: vec![[0.0; 4]; m],
            d: vec![[0.0; 3]; self.nb],
            x: vec![[0.0; 4]; self.nb],
        }
    }

    /// Factorises A + mu I (A: the lower-triangle values `vals` of the scalar pattern) into `f`;
    /// false when it is not positive definite. Where the CPU has AVX2 the same code runs
    /// compiled for it ([`Self::factor_avx2`]).
    pub(crate) fn factor(&self, vals: &[f64], mu: f64, f: &mut BlockFactor) -> bool {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            return unsafe { self.factor_avx2(vals, mu, f) };
        }
        self.factor_with::<false>(vals, mu, f)
    }

    /// [`Self::factor`] compiled with AVX2, its block updates by [`update_column_avx2`].
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn factor_avx2(&self, vals: &[f64], mu: f64, f: &mut BlockFactor) -> bool {
        self.factor_with::<true>(vals, mu, f)
    }

    /// [`Self::factor`] as compiled where the CPU lacks AVX2, to check the two against each
    /// other.
    #[cfg(test)]
    pub(crate) fn factor_portable(&self, vals: &[f64], mu: f64, f: &mut BlockFactor) -> bool {
        self.factor_with::<false>(vals, mu, f)
    }

    /// The body of [`Self::factor`], inlined into each of its compilations; `AVX2` only where
    /// the CPU has it.
    #[inline(always)]
    fn factor_with<const AVX2: bool>(&self, vals: &[f64], mu: f64, f: &mut BlockFactor) -> bool {
        let at = |s: u32| if s == NONE { 0.0 } else { vals[s as usize] };
        for k in 0..self.nb {
            for (p, &i) in self.a_row[self.a_ptr[k]..self.a_ptr[k + 1]]
                .iter()
                .enumerate()
            {
                let s = &self.a_slot[self.a_ptr[k] + p];
                f.x[i as usize] = [at(s[0]), at(s[1]), at(s[2]), at(s[3])];
            }
            let ds = &self.d_slot[k];
            let (a01, a11) = (at(ds[1]), at(ds[2]) + mu);
            let mut dk = [at(ds[0]) + mu, a01, a01, a11];
            for q in self.r_ptr[k]..self.r_ptr[k + 1] {
                let (i, pos) = (self.r_idx[q] as usize, self.r_pos[q] as usize);
                // Y = L_ii^{-1} X_i (L_ii lower triangular), then L_ki = Y^T.
                let [r00, l10, r11] = f.d[i];
                let xi = f.x[i];
                f.x[i] = [0.0; 4];
                let y0 = [xi[0] * r00, xi[1] * r00];
                let y1 = [(xi[2] - l10 * y0[0]) * r11, (xi[3] - l10 * y0[1]) * r11];
                let y = [y0[0], y0[1], y1[0], y1[1]];
                // X_j -= L_ji Y for the rows j < k already in column i (those above L_ki).
                let above = self.l_ptr[i]..pos;
                update_column::<AVX2>(&mut f.x, &self.li[above.clone()], &f.lx[above], &y);
                // D_k -= Y^T Y.
                dk[0] -= y[0] * y[0] + y[2] * y[2];
                dk[1] -= y[0] * y[1] + y[2] * y[3];
                dk[3] -= y[1] * y[1] + y[3] * y[3];
                f.lx[pos] = [y[0], y[2], y[1], y[3]];
            }
            // Cholesky of the 2x2 diagonal block.
            if !(dk[0] > 0.0) {
                return false;
            }
            let l00 = dk[0].sqrt();
            let l10 = dk[1] / l00;
            let s = dk[3] - l10 * l10;
            if !(s > 0.0 && s.is_finite()) {
                return false;
            }
            f.d[k] = [1.0 / l00, l10, 1.0 / s.sqrt()];
        }
        true
    }

    /// Solves L L^T x = rhs in place with the factor `f`.
    pub(crate) fn solve(&self, f: &BlockFactor, rhs: &mut [f64]) {
        // Forward: L z = b, by columns.
        for i in 0..self.nb {
            let [r00, l10, r11] = f.d[i];
            let z0 = rhs[2 * i] * r00;
            let z1 = (rhs[2 * i + 1] - l10 * z0) * r11;
            rhs[2 * i] = z0;
            rhs[2 * i + 1] = z1;
            for p in self.l_ptr[i]..self.l_ptr[i + 1] {
                let k = self.li[p] as usize;
                let l = f.lx[p];
                rhs[2 * k] -= l[0] * z0 + l[1] * z1;
                rhs[2 * k + 1] -= l[2] * z0 + l[3] * z1;
            }
        }
        // Backward: L^T x = z, by columns of L (rows of L^T).
        for i in (0..self.nb).rev() {
            let (mut b0, mut b1) = (rhs[2 * i], rhs[2 * i + 1]);
            for p in self.l_ptr[i]..self.l_ptr[i + 1] {
                let k = self.li[p] as usize;
                let l = f.lx[p];
                b0 -= l[0] * rhs[2 * k] + l[2] * rhs[2 * k + 1];
                b1 -= l[1] * rhs[2 * k] + l[3] * rhs[2 * k + 1];
            }
            let [r00, l10, r11] = f.d[i];
            let x1 = b1 * r11;
            let x0 = (b0 - l10 * x1) * r00;
            rhs[2 * i] = x0;
            rhs[2 * i + 1] = x1;
        }
    }
}

/// X_j -= L_ji Y over one column's blocks `lx` (rows `li`) above the row being factorised; by
/// [`update_column_avx2`] where `AVX2` (only in [`BlockSymbolic::factor_avx2`]).
#[inline(always)]
fn update_column<const AVX2: bool>(x: &mut [B], li: &[u32], lx: &[B], y: &B) {
    #[cfg(target_arch = "x86_64")]
    if AVX2 {
        // SAFETY: AVX2 is true only inside `factor_avx2`, which runs where the CPU has AVX2.
        return unsafe { update_column_avx2(x, li, lx, y) };
    }
    for (&j, l) in li.iter().zip(lx) {
        let xj = &mut x[j as usize];
        xj[0] -= l[0] * y[0] + l[1] * y[2];
        xj[1] -= l[0] * y[1] + l[1] * y[3];
        xj[2] -= l[2] * y[0] + l[3] * y[2];
        xj[3] -= l[2] * y[1] + l[3] * y[3];
    }
}

/// [`update_column`] with each block in one 256-bit register: X_j - ([l0 l0 l2 l2] [y0 y1 y0
/// y1] + [l1 l1 l3 l3] [y2 y3 y2 y3]), lane by lane the portable loop's products, sum and
/// difference in its order (no fused multiply-add), so the factor is bit for bit the same. A
/// division's latency no longer hides the loop's cost: with it the block updates are about
/// two thirds of the factorisation's time (perf on `hard-dr01-nd10.json`).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn update_column_avx2(x: &mut [B], li: &[u32], lx: &[B], y: &B) {
    use std::arch::x86_64::{
        _mm256_add_pd, _mm256_loadu_pd, _mm256_movedup_pd, _mm256_mul_pd, _mm256_permute_pd,
        _mm256_setr_pd, _mm256_storeu_pd, _mm256_sub_pd,
    };
    let ye = _mm256_setr_pd(y[0], y[1], y[0], y[1]);
    let yo = _mm256_setr_pd(y[2], y[3], y[2], y[3]);
    for (&j, l) in li.iter().zip(lx) {
        let xj = &mut x[j as usize];
        // SAFETY: `l` and `xj` are four f64 each; unaligned loads and stores.
        unsafe {
            let lv = _mm256_loadu_pd(l.as_ptr());
            let s = _mm256_add_pd(
                _mm256_mul_pd(_mm256_movedup_pd(lv), ye),
                _mm256_mul_pd(_mm256_permute_pd::<0b1111>(lv), yo),
            );
            let xv = _mm256_loadu_pd(xj.as_ptr());
            _mm256_storeu_pd(xj.as_mut_ptr(), _mm256_sub_pd(xv, s));
        }
    }
}
