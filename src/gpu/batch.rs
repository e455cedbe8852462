//! Packing realizations into flat struct-of-arrays buffers.
//!
//! Any mix of realizations (different sizes, models, N_d, imported networks) is concatenated
//! without padding: realization r owns nodes `node_off..node_off + n_nodes` and likewise bonds
//! and triplets ([`Range`]); node indices are batch-global. Each node has a CSR list of its
//! incident entries (`id << 3 | role`: bond ends j/i, triplet slots j/k/i), ordered bonds by
//! index then triplets by index — the accumulation order of `energy::forces` — so nodes gather
//! their forces without atomics. [`pack`] splits the input into several batches when one would
//! exceed the adapter's limits.
//!
//! Buffer sections (element offsets in [`Params`]):
//! * `idx` (u32): bi, bj [nb] | ti, tj, tk [nt] | free [nn] | csr [nn + 1] | inc [ni] |
//!   node owner [nn] | bond owner [nb] | triplet owner [nt]
//! * `stat` (real): e0 [2 nb] | len0, k, rest_final [nb] | e0a, e0b [2 nt] | c [nt]
//! * `work` (real): bond forces [2 nb] | triplet forces [4 nt] | CG base u [2 nn] | CG base f [2 nn]

use super::types::{
    Params, Range, ROLE_BOND_I, ROLE_BOND_J, ROLE_TRIP_I, ROLE_TRIP_J, ROLE_TRIP_K,
};
use crate::energy::Terms;
use crate::real::Real;

/// One realization to pack: its solver arrays, force scale and number of protocol steps.
#[derive(Clone, Copy, Debug)]
pub struct BatchItem<'a, T> {
    pub terms: &'a Terms<T>,
    pub scale: f64,
    pub steps: u32,
}

impl<'a, T> BatchItem<'a, T> {
    /// The item of `net`, whose solver arrays are `terms`.
    pub fn of(net: &crate::network::Network, terms: &'a Terms<T>) -> BatchItem<'a, T> {
        BatchItem {
            terms,
            scale: net.force_scale(),
            steps: net.steps,
        }
    }
}

/// The adapter limits a batch must respect.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BatchLimits {
    /// Largest buffer that can be bound as storage (min of binding size and buffer size).
    pub max_binding_bytes: u64,
    /// Largest workgroup count per dispatch dimension.
    pub max_workgroups: u32,
    /// Workgroup size the kernels run with: a per-node, per-bond or per-triplet dispatch covers
    /// at most `max_workgroups * wg` items.
    pub wg: u32,
}

impl BatchLimits {
    /// The limits of an adapter whose kernels run with workgroup size `wg`.
    pub fn from_wgpu(l: &wgpu::Limits, wg: u32) -> BatchLimits {
        BatchLimits {
            max_binding_bytes: l.max_storage_buffer_binding_size.min(l.max_buffer_size),
            max_workgroups: l.max_compute_workgroups_per_dimension,
            wg,
        }
    }
}

/// Consecutive sections of one flat buffer: `take(len)` returns where the next one starts.
#[derive(Default)]
struct Sections(u32);

impl Sections {
    fn take(&mut self, len: usize) -> u32 {
        let at = self.0;
        self.0 += len as u32;
        at
    }
    fn len(&self) -> usize {
        self.0 as usize
    }
}

/// Packed batch in precision `T`.
#[derive(Clone, Debug)]
pub struct Batch<T> {
    /// Indices of the packed realizations in the caller's list.
    pub members: Vec<usize>,
    pub ranges: Vec<Range>,
    /// Parameters with sizes and section offsets filled in (iters, method, max_iter are not).
    pub params: Params,
    pub idx: Vec<u32>,
    pub stat: Vec<T>,
    /// Length of the work buffer.
    pub work_len: usize,
    /// Length of the step log (4 u32 per realization and protocol step).
    pub log_len: usize,
    pub scale: Vec<T>,
}

/// Element counts of one realization's share of each buffer.
#[derive(Clone, Copy, Debug, Default)]
struct Sizes {
    nn: u64,
    nb: u64,
    nt: u64,
    ni: u64,
    steps: u64,
    reals: u64,
}

impl Sizes {
    fn of<T: Real>(it: &BatchItem<T>) -> Sizes {
        let t = it.terms;
        let (nn, nb, nt) = (t.n_nodes as u64, t.n_bonds() as u64, t.n_triplets() as u64);
        Sizes {
            nn,
            nb,
            nt,
            ni: 2 * nb + 3 * nt,
            steps: it.steps as u64,
            reals: 1,
        }
    }
    fn add(&self, o: &Sizes) -> Sizes {
        Sizes {
            nn: self.nn + o.nn,
            nb: self.nb + o.nb,
            nt: self.nt + o.nt,
            ni: self.ni + o.ni,
            steps: self.steps + o.steps,
            reals: self.reals + o.reals,
        }
    }
    /// Bytes of the largest buffer, for a real of `sz` bytes.
    fn max_bytes(&self, sz: u64) -> u64 {
        let idx = 4 * (3 * self.nb + 4 * self.nt + 3 * self.nn + 1 + self.ni);
        let stat = sz * (5 * self.nb + 5 * self.nt);
        let work = sz * (2 * self.nb + 4 * self.nt + 4 * self.nn);
        let log = 4 * 4 * self.steps;
        let scal = self.reals * 26 * sz.max(8);
        idx.max(stat)
            .max(work)
            .max(log)
            .max(scal)
            .max(sz * 2 * self.nn)
    }
    fn fits(&self, sz: u64, l: &BatchLimits) -> bool {
        let g = l.max_workgroups as u64;
        self.max_bytes(sz) <= l.max_binding_bytes
            && self.reals <= g
            && self.nn.max(self.nb).max(self.nt) <= g * l.wg as u64
            && self.ni < (1 << 29)
    }
}

/// Why a realization cannot be packed at all.
#[derive(Debug, thiserror::Error)]
#[error("realization {index} alone exceeds the adapter limits ({bytes} bytes in one buffer, limit {limit})")]
pub struct TooLarge {
    pub index: usize,
    pub bytes: u64,
    pub limit: u64,
}

/// Groups realizations into batches that each respect `limits`, in input order.
pub fn plan<T: Real>(
    items: &[BatchItem<T>],
    limits: &BatchLimits,
) -> Result<Vec<Vec<usize>>, TooLarge> {
    let sz = std::mem::size_of::<T>() as u64;
    let mut out = Vec::new();
    let mut cur: Vec<usize> = Vec::new();
    let mut acc = Sizes::default();
    for (i, it) in items.iter().enumerate() {
        let s = Sizes::of(it);
        if !s.fits(sz, limits) {
            return Err(TooLarge {
                index: i,
                bytes: s.max_bytes(sz),
                limit: limits.max_binding_bytes,
            });
        }
        let next = acc.add(&s);
        if !cur.is_empty() && !next.fits(sz, limits) {
            out.push(std::mem::take(&mut cur));
            acc = s;
        } else {
            acc = next;
        }
        cur.push(i);
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    Ok(out)
}

/// Packs `items` into batches that respect `limits`.
pub fn pack<T: Real>(
    items: &[BatchItem<T>],
    limits: &BatchLimits,
) -> Result<Vec<Batch<T>>, TooLarge> {
    Ok(plan(items, limits)?
        .into_iter()
        .map(|m| pack_one(items, m))
        .collect())
}

/// Packs the realizations `members` of `items` into one batch (no limit check).
pub fn pack_one<T: Real>(items: &[BatchItem<T>], members: Vec<usize>) -> Batch<T> {
    let mut ranges = Vec::with_capacity(members.len());
    let (mut nn, mut nb, mut nt, mut nl) = (0usize, 0usize, 0usize, 0usize);
    for &m in &members {
        let t = items[m].terms;
        ranges.push(Range {
            node_off: nn as u32,
            n_nodes: t.n_nodes as u32,
            bond_off: nb as u32,
            n_bonds: t.n_bonds() as u32,
            trip_off: nt as u32,
            n_trips: t.n_triplets() as u32,
            log_off: nl as u32,
            steps: items[m].steps,
        });
        nn += t.n_nodes;
        nb += t.n_bonds();
        nt += t.n_triplets();
        nl += 4 * items[m].steps as usize;
    }
    let ni = 2 * nb + 3 * nt;
    let mut p = Params {
        n_real: members.len() as u32,
        nn: nn as u32,
        nb: nb as u32,
        nt: nt as u32,
        ..Params::default()
    };
    // Section offsets of the three packed buffers, each laid out in the order given.
    let mut idx_at = Sections::default();
    p.o_bi = idx_at.take(nb);
    p.o_bj = idx_at.take(nb);
    p.o_ti = idx_at.take(nt);
    p.o_tj = idx_at.take(nt);
    p.o_tk = idx_at.take(nt);
    p.o_free = idx_at.take(nn);
    p.o_csr = idx_at.take(nn + 1);
    p.o_inc = idx_at.take(ni);
    p.o_nown = idx_at.take(nn);
    p.o_bown = idx_at.take(nb);
    p.o_town = idx_at.take(nt);
    let idx_len = idx_at.len();
    let mut stat_at = Sections::default();
    p.o_e0 = stat_at.take(2 * nb);
    p.o_len0 = stat_at.take(nb);
    p.o_k = stat_at.take(nb);
    p.o_rest = stat_at.take(nb);
    p.o_e0a = stat_at.take(2 * nt);
    p.o_e0b = stat_at.take(2 * nt);
    p.o_c = stat_at.take(nt);
    let stat_len = stat_at.len();
    let mut work_at = Sections::default();
    p.o_fb = work_at.take(2 * nb);
    p.o_ft = work_at.take(4 * nt);
    p.o_ub = work_at.take(2 * nn);
    p.o_fo = work_at.take(2 * nn);
    let work_len = work_at.len();

    let mut idx = vec![0u32; idx_len.max(4)];
    let mut stat = vec![T::zero(); stat_len.max(4)];
    let mut scale = Vec::with_capacity(members.len());
    // Incidence lists: count, then fill in order (bonds by index, then triplets by index).
    let mut deg = vec![0u32; nn];
    for (r, &m) in members.iter().enumerate() {
        let t = items[m].terms;
        let rg = ranges[r];
        let n0 = rg.node_off;
        for b in 0..t.n_bonds() {
            deg[(n0 + t.bi[b]) as usize] += 1;
            deg[(n0 + t.bj[b]) as usize] += 1;
        }
        for q in 0..t.n_triplets() {
            for n in [t.tj[q], t.ti[q], t.tk[q]] {
                deg[(n0 + n) as usize] += 1;
            }
        }
    }
    let csr = p.o_csr as usize;
    let mut acc = 0u32;
    for n in 0..nn {
        idx[csr + n] = acc;
        acc += deg[n];
    }
    idx[csr + nn] = acc;
    let mut fill: Vec<u32> = (0..nn).map(|n| idx[csr + n]).collect();
    let inc = p.o_inc as usize;
    let mut push = |idx: &mut Vec<u32>, n: u32, ent: u32| {
        let at = &mut fill[n as usize];
        idx[inc + *at as usize] = ent;
        *at += 1;
    };
    // Bonds of all realizations come before the triplets of any node's own realization, and a
    // node only has entries of its own realization, so one pass over bonds then one over
    // triplets per realization gives the required per-node order.
    for (r, &m) in members.iter().enumerate() {
        let t = items[m].terms;
        let rg = ranges[r];
        let (n0, b0, t0) = (rg.node_off, rg.bond_off, rg.trip_off);
        for b in 0..t.n_bonds() {
            let gb = b0 + b as u32;
            let (i, j) = (n0 + t.bi[b], n0 + t.bj[b]);
            // energy::forces adds to j first, then subtracts from i: per node the order is the
            // bond order either way.
            push(&mut idx, j, gb << 3 | ROLE_BOND_J);
            push(&mut idx, i, gb << 3 | ROLE_BOND_I);
            idx[(p.o_bi + gb) as usize] = i;
            idx[(p.o_bj + gb) as usize] = j;
            idx[(p.o_bown + gb) as usize] = r as u32;
            let e0 = t.e0[b];
            stat[(p.o_e0 + 2 * gb) as usize] = e0[0];
            stat[(p.o_e0 + 2 * gb + 1) as usize] = e0[1];
            stat[(p.o_len0 + gb) as usize] = t.len0[b];
            stat[(p.o_k + gb) as usize] = t.k[b];
            stat[(p.o_rest + gb) as usize] = t.rest_final[b];
        }
        for q in 0..t.n_triplets() {
            let gq = t0 + q as u32;
            let (j, i, k) = (n0 + t.tj[q], n0 + t.ti[q], n0 + t.tk[q]);
            push(&mut idx, j, gq << 3 | ROLE_TRIP_J);
            push(&mut idx, k, gq << 3 | ROLE_TRIP_K);
            push(&mut idx, i, gq << 3 | ROLE_TRIP_I);
            idx[(p.o_tj + gq) as usize] = j;
            idx[(p.o_ti + gq) as usize] = i;
            idx[(p.o_tk + gq) as usize] = k;
            idx[(p.o_town + gq) as usize] = r as u32;
            let (a, b) = (t.e0a[q], t.e0b[q]);
            stat[(p.o_e0a + 2 * gq) as usize] = a[0];
            stat[(p.o_e0a + 2 * gq + 1) as usize] = a[1];
            stat[(p.o_e0b + 2 * gq) as usize] = b[0];
            stat[(p.o_e0b + 2 * gq + 1) as usize] = b[1];
            stat[(p.o_c + gq) as usize] = t.c[q];
        }
        for n in 0..t.n_nodes {
            let gn = n0 as usize + n;
            idx[p.o_free as usize + gn] = t.free[n] as u32;
            idx[p.o_nown as usize + gn] = r as u32;
        }
        scale.push(T::from_f64(items[m].scale));
    }
    Batch {
        members,
        ranges,
        params: p,
        idx,
        stat,
        work_len: work_len.max(4),
        log_len: nl.max(4),
        scale,
    }
}

impl<T> Batch<T> {
    pub fn n_real(&self) -> usize {
        self.ranges.len()
    }
}
