//! Packing realizations into flat struct-of-arrays buffers.
//!
//! Any mix of realizations (different sizes, models, N_d, imported networks) is concatenated,
//! without padding ([`pack_one`]) or in slots padded to the largest realization
//! ([`pack_slots`], for the in-flight refill): realization r owns nodes
//! `node_off..node_off + n_nodes` and likewise bonds and triplets ([`Range`]); node indices are
//! batch-global. Each node has a CSR list of its
//! incident entries (`id << 3 | role`: bond ends j/i, triplet slots j/k/i), ordered bonds by
//! index then triplets by index — the accumulation order of `energy::forces` — so nodes gather
//! their forces without atomics. [`plan`] splits the input into several batches when one would
//! exceed the adapter's limits ([`plan`]).
//!
//! Buffer sections (element offsets in [`Params`]):
//! * `idx` (u32): bi, bj [nb] | ti, tj, tk [nt] | free [nn] | csr [nn + 1] | inc [ni] |
//!   node owner [nn] | bond owner [nb] | triplet owner [nt]
//! * `stat` (real): e0 [2 nb] | len0, k, rest_final [nb] | e0a, e0b [2 nt] | c [nt]
//! * `work` (real): bond forces [2 nb] | triplet forces [4 nt] | CG base u [2 nn] | CG base f [2 nn]
//!
//! Length: the buffer layout, the per-realization images that fill it, the adapter-limit plan and
//! the slot sizing are one description of the same flat buffers.

use super::types::{
    Params, Range, ROLE_BOND_I, ROLE_BOND_J, ROLE_TRIP_I, ROLE_TRIP_J, ROLE_TRIP_K,
};
use crate::model::energy::Terms;
use crate::real::Real;

/// One realization to pack: its solver arrays, force scale and number of protocol steps.
#[derive(Clone, Copy, Debug)]
pub struct BatchItem<'a, T> {
    pub terms: &'a Terms<T>,
    pub scale: f64,
    pub steps: u32,
}

impl<'a, T> BatchItem<'a, T> {
    /// The items of `nets`, whose solver arrays are `terms` (one each, in order).
    pub fn all<N: std::borrow::Borrow<crate::model::network::Network>>(
        nets: &[N],
        terms: &'a [Terms<T>],
    ) -> Vec<BatchItem<'a, T>> {
        nets.iter()
            .zip(terms)
            .map(|(n, t)| BatchItem::of(n.borrow(), t))
            .collect()
    }

    /// The item of `net`, whose solver arrays are `terms`.
    pub fn of(net: &crate::model::network::Network, terms: &'a Terms<T>) -> BatchItem<'a, T> {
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
    pub(crate) fn from_wgpu(l: &wgpu::Limits, wg: u32) -> BatchLimits {
        BatchLimits {
            max_binding_bytes: l.max_storage_buffer_binding_size.min(l.max_buffer_size),
            max_workgroups: l.max_compute_workgroups_per_dimension,
            wg,
        }
    }
}

/// Consecutive sections of one flat buffer: `take(len)` returns where the next one starts.
#[derive(Default)]
pub(super) struct Sections(pub(super) u32);

impl Sections {
    pub(super) fn take(&mut self, len: usize) -> u32 {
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
    /// Indices of the packed realizations in the caller's list (realization r of the batch is
    /// `members[r]`; a slotted batch's last realization, its empty one, is no member).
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

/// Element counts of one realization's share of each buffer, of a slot (room for the largest
/// realization that may occupy it, [`Sizes::slot`]), or of a whole batch.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Sizes {
    pub nn: u64,
    pub nb: u64,
    pub nt: u64,
    /// Incidence entries (2 per bond, 3 per hinge).
    pub ni: u64,
    pub steps: u64,
    /// Realizations.
    pub reals: u64,
}

impl Sizes {
    pub fn of<T: Real>(it: &BatchItem<T>) -> Sizes {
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
    /// `n` times these counts.
    fn times(&self, n: u64) -> Sizes {
        Sizes {
            nn: self.nn * n,
            nb: self.nb * n,
            nt: self.nt * n,
            ni: self.ni * n,
            steps: self.steps * n,
            reals: self.reals * n,
        }
    }
    /// The room of one slot that any of `items` can occupy: the largest count of each kind, and
    /// one node more, the padding node that closes the slot's incidence range (its incidence
    /// entries past the occupant's own belong to it, and it to the empty realization).
    pub fn slot<T: Real>(items: &[BatchItem<T>]) -> Sizes {
        let mut m = Sizes::default();
        for it in items {
            let s = Sizes::of(it);
            m = Sizes {
                nn: m.nn.max(s.nn),
                nb: m.nb.max(s.nb),
                nt: m.nt.max(s.nt),
                ni: m.ni.max(s.ni),
                steps: m.steps.max(s.steps),
                reals: 1,
            };
        }
        Sizes { nn: m.nn + 1, ..m }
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
    plan_capped(items, limits, usize::MAX)
}

/// As [`plan`], with at most `cap` realizations per batch.
pub(crate) fn plan_capped<T: Real>(
    items: &[BatchItem<T>],
    limits: &BatchLimits,
    cap: usize,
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
        if !cur.is_empty() && (!next.fits(sz, limits) || cur.len() >= cap.max(1)) {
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

/// How many slots of `room` one batch in precision `T` can hold within `limits` (with its
/// empty realization); 0 if not even one.
pub fn slots_that_fit<T: Real>(room: &Sizes, limits: &BatchLimits) -> usize {
    let sz = std::mem::size_of::<T>() as u64;
    let fits = |s: u64| {
        let mut b = room.times(s);
        b.reals += 1;
        b.fits(sz, limits)
    };
    let (mut lo, mut hi) = (0u64, 1u64);
    while fits(hi) && hi < 1 << 32 {
        lo = hi;
        hi *= 2;
    }
    // fits(lo) (or lo = 0), !fits(hi): bisect.
    while hi - lo > 1 {
        let mid = lo + (hi - lo) / 2;
        if fits(mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo as usize
}

/// One realization's entries of every packed section, with batch-global indices, ready to be
/// written at its place: into a batch being packed ([`pack_one`], [`pack_slots`]) or into a slot
/// of a batch on the device (the in-flight refill of `gpu::engine`). Its sections are as long as
/// its room; entries past the realization's own (the padding of a slot) belong to the batch's
/// empty realization, whose mode is done, so that every kernel skips them.
#[derive(Clone, Debug)]
pub struct Image<T> {
    /// The realization's ranges in the batch.
    pub range: Range,
    /// Its first incidence entry in the batch.
    pub inc_off: u32,
    pub scale: T,
    bi: Vec<u32>,
    bj: Vec<u32>,
    bown: Vec<u32>,
    ti: Vec<u32>,
    tj: Vec<u32>,
    tk: Vec<u32>,
    town: Vec<u32>,
    free: Vec<u32>,
    csr: Vec<u32>,
    nown: Vec<u32>,
    inc: Vec<u32>,
    e0: Vec<T>,
    len0: Vec<T>,
    k: Vec<T>,
    rest: Vec<T>,
    e0a: Vec<T>,
    e0b: Vec<T>,
    c: Vec<T>,
}

impl<T: Real> Image<T> {
    /// The image of `item` as realization `owner`, starting at the node, bond, triplet and log
    /// offsets of `at` and at incidence entry `inc_off`, in sections of `room` (at least the
    /// item's own counts); padding entries are owned by realization `empty`.
    pub fn new(
        item: &BatchItem<T>,
        owner: u32,
        at: Range,
        inc_off: u32,
        room: &Sizes,
        empty: u32,
    ) -> Image<T> {
        let t = item.terms;
        let own = Sizes::of(item);
        assert!(
            own.nn <= room.nn && own.nb <= room.nb && own.nt <= room.nt && own.ni <= room.ni,
            "a realization larger than its slot"
        );
        let range = Range {
            n_nodes: t.n_nodes as u32,
            n_bonds: t.n_bonds() as u32,
            n_trips: t.n_triplets() as u32,
            steps: item.steps,
            ..at
        };
        let (rn, rb, rt) = (room.nn as usize, room.nb as usize, room.nt as usize);
        let (n0, b0, t0) = (at.node_off, at.bond_off, at.trip_off);
        // Padding bonds and hinges point at the slot's first node: valid indices, never used.
        let mut im = Image {
            range,
            inc_off,
            scale: T::from_f64(item.scale),
            bi: vec![n0; rb],
            bj: vec![n0; rb],
            bown: vec![empty; rb],
            ti: vec![n0; rt],
            tj: vec![n0; rt],
            tk: vec![n0; rt],
            town: vec![empty; rt],
            free: vec![0; rn],
            csr: vec![inc_off + own.ni as u32; rn],
            nown: vec![empty; rn],
            inc: vec![0; room.ni as usize],
            e0: vec![T::zero(); 2 * rb],
            len0: vec![T::zero(); rb],
            k: vec![T::zero(); rb],
            rest: vec![T::zero(); rb],
            e0a: vec![T::zero(); 2 * rt],
            e0b: vec![T::zero(); 2 * rt],
            c: vec![T::zero(); rt],
        };
        // Incidence lists: count, then fill in order (bonds by index, then triplets by index:
        // the accumulation order of energy::forces).
        let mut deg = vec![0u32; t.n_nodes];
        for b in 0..t.n_bonds() {
            deg[t.bi[b] as usize] += 1;
            deg[t.bj[b] as usize] += 1;
        }
        for q in 0..t.n_triplets() {
            for n in [t.tj[q], t.ti[q], t.tk[q]] {
                deg[n as usize] += 1;
            }
        }
        let mut acc = inc_off;
        for (n, d) in deg.iter().enumerate() {
            im.csr[n] = acc;
            acc += d;
        }
        let mut fill: Vec<u32> = im.csr[..t.n_nodes].iter().map(|c| c - inc_off).collect();
        let mut push = |inc: &mut Vec<u32>, n: u32, ent: u32| {
            let at = &mut fill[n as usize];
            inc[*at as usize] = ent;
            *at += 1;
        };
        for b in 0..t.n_bonds() {
            let gb = b0 + b as u32;
            // energy::forces adds to j first, then subtracts from i: per node the order is the
            // bond order either way.
            push(&mut im.inc, t.bj[b], gb << 3 | ROLE_BOND_J);
            push(&mut im.inc, t.bi[b], gb << 3 | ROLE_BOND_I);
            im.bi[b] = n0 + t.bi[b];
            im.bj[b] = n0 + t.bj[b];
            im.bown[b] = owner;
            im.e0[2 * b] = t.e0[b][0];
            im.e0[2 * b + 1] = t.e0[b][1];
            im.len0[b] = t.len0[b];
            im.k[b] = t.k[b];
            im.rest[b] = t.rest_final[b];
        }
        for q in 0..t.n_triplets() {
            let gq = t0 + q as u32;
            push(&mut im.inc, t.tj[q], gq << 3 | ROLE_TRIP_J);
            push(&mut im.inc, t.tk[q], gq << 3 | ROLE_TRIP_K);
            push(&mut im.inc, t.ti[q], gq << 3 | ROLE_TRIP_I);
            im.tj[q] = n0 + t.tj[q];
            im.ti[q] = n0 + t.ti[q];
            im.tk[q] = n0 + t.tk[q];
            im.town[q] = owner;
            let (a, b) = (t.e0a[q], t.e0b[q]);
            im.e0a[2 * q] = a[0];
            im.e0a[2 * q + 1] = a[1];
            im.e0b[2 * q] = b[0];
            im.e0b[2 * q + 1] = b[1];
            im.c[q] = t.c[q];
        }
        for n in 0..t.n_nodes {
            im.free[n] = t.free[n] as u32;
            im.nown[n] = owner;
        }
        im
    }

    /// Every index section: its element offset in the `idx` buffer of a batch laid out by `p`,
    /// and its entries.
    pub(crate) fn idx_parts(&self, p: &Params) -> [(u32, &[u32]); 11] {
        let (n0, b0, t0) = (
            self.range.node_off,
            self.range.bond_off,
            self.range.trip_off,
        );
        [
            (p.o_bi + b0, &self.bi),
            (p.o_bj + b0, &self.bj),
            (p.o_ti + t0, &self.ti),
            (p.o_tj + t0, &self.tj),
            (p.o_tk + t0, &self.tk),
            (p.o_free + n0, &self.free),
            (p.o_csr + n0, &self.csr),
            (p.o_inc + self.inc_off, &self.inc),
            (p.o_nown + n0, &self.nown),
            (p.o_bown + b0, &self.bown),
            (p.o_town + t0, &self.town),
        ]
    }

    /// Every real section: its element offset in the `stat` buffer, and its entries.
    pub(crate) fn stat_parts(&self, p: &Params) -> [(u32, &[T]); 7] {
        let (b0, t0) = (self.range.bond_off, self.range.trip_off);
        [
            (p.o_e0 + 2 * b0, &self.e0),
            (p.o_len0 + b0, &self.len0),
            (p.o_k + b0, &self.k),
            (p.o_rest + b0, &self.rest),
            (p.o_e0a + 2 * t0, &self.e0a),
            (p.o_e0b + 2 * t0, &self.e0b),
            (p.o_c + t0, &self.c),
        ]
    }

    /// The room of its sections: nodes, bonds, triplets.
    pub fn room(&self) -> (usize, usize, usize) {
        (self.free.len(), self.bi.len(), self.ti.len())
    }
}

/// Where slot `s` of a batch of slots of `room` starts: its ranges (counts zero) and its first
/// incidence entry.
pub(crate) fn slot_at(s: usize, room: &Sizes) -> (Range, u32) {
    let s = s as u64;
    let at = Range {
        node_off: (s * room.nn) as u32,
        bond_off: (s * room.nb) as u32,
        trip_off: (s * room.nt) as u32,
        log_off: (4 * s * room.steps) as u32,
        ..Range::default()
    };
    (at, (s * room.ni) as u32)
}

/// Sets the section offsets of `p` for a batch of `total` counts; returns the lengths of the
/// idx, stat and work buffers.
fn lay_out(p: &mut Params, total: &Sizes) -> (usize, usize, usize) {
    let (nn, nb, nt, ni) = (
        total.nn as usize,
        total.nb as usize,
        total.nt as usize,
        total.ni as usize,
    );
    p.n_real = total.reals as u32;
    p.nn = nn as u32;
    p.nb = nb as u32;
    p.nt = nt as u32;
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
    let mut stat_at = Sections::default();
    p.o_e0 = stat_at.take(2 * nb);
    p.o_len0 = stat_at.take(nb);
    p.o_k = stat_at.take(nb);
    p.o_rest = stat_at.take(nb);
    p.o_e0a = stat_at.take(2 * nt);
    p.o_e0b = stat_at.take(2 * nt);
    p.o_c = stat_at.take(nt);
    let mut work_at = Sections::default();
    p.o_fb = work_at.take(2 * nb);
    p.o_ft = work_at.take(4 * nt);
    p.o_ub = work_at.take(2 * nn);
    p.o_fo = work_at.take(2 * nn);
    (idx_at.len(), stat_at.len(), work_at.len())
}

/// A batch of `images` (with `members`, and an empty realization at `empty` if given) of
/// `total` counts.
fn assemble<T: Real>(
    members: Vec<usize>,
    images: &[Image<T>],
    mut total: Sizes,
    empty: Option<Range>,
) -> Batch<T> {
    total.reals = (images.len() + empty.is_some() as usize) as u64;
    let mut p = Params::default();
    let (idx_len, stat_len, work_len) = lay_out(&mut p, &total);
    let mut idx = vec![0u32; idx_len.max(4)];
    let mut stat = vec![T::zero(); stat_len.max(4)];
    for im in images {
        for (at, part) in im.idx_parts(&p) {
            idx[at as usize..at as usize + part.len()].copy_from_slice(part);
        }
        for (at, part) in im.stat_parts(&p) {
            stat[at as usize..at as usize + part.len()].copy_from_slice(part);
        }
    }
    idx[(p.o_csr + p.nn) as usize] = total.ni as u32;
    let mut ranges: Vec<Range> = images.iter().map(|im| im.range).collect();
    let mut scale: Vec<T> = images.iter().map(|im| im.scale).collect();
    if let Some(e) = empty {
        ranges.push(e);
        scale.push(T::one());
    }
    Batch {
        members,
        ranges,
        params: p,
        idx,
        stat,
        work_len: work_len.max(4),
        log_len: (4 * total.steps as usize).max(4),
        scale,
    }
}

/// Packs the realizations `members` of `items` into one batch, one after another without
/// padding (no limit check).
pub fn pack_one<T: Real>(items: &[BatchItem<T>], members: Vec<usize>) -> Batch<T> {
    let mut at = Range::default();
    let mut inc_off = 0u32;
    let mut total = Sizes::default();
    let images: Vec<Image<T>> = members
        .iter()
        .enumerate()
        .map(|(r, &m)| {
            let own = Sizes::of(&items[m]);
            let im = Image::new(&items[m], r as u32, at, inc_off, &own, u32::MAX);
            at.node_off += own.nn as u32;
            at.bond_off += own.nb as u32;
            at.trip_off += own.nt as u32;
            at.log_off += 4 * own.steps as u32;
            inc_off += own.ni as u32;
            total = total.add(&own);
            im
        })
        .collect();
    assemble(members, &images, total, None)
}

/// Packs `occupants` of `items` into a batch of as many slots of `room` ([`Sizes::slot`]), slot s
/// holding realization `occupants[s]`, followed by the empty realization that owns every slot's
/// padding (its index is the number of slots). Any realization that fits `room` can later
/// replace a slot's occupant on the device.
pub fn pack_slots<T: Real>(
    items: &[BatchItem<T>],
    room: &Sizes,
    occupants: Vec<usize>,
) -> Batch<T> {
    let n = occupants.len();
    let images: Vec<Image<T>> = occupants
        .iter()
        .enumerate()
        .map(|(s, &m)| {
            let (at, inc_off) = slot_at(s, room);
            Image::new(&items[m], s as u32, at, inc_off, room, n as u32)
        })
        .collect();
    let (empty, _) = slot_at(n, room);
    assemble(occupants, &images, room.times(n as u64), Some(empty))
}

impl<T> Batch<T> {
    pub fn n_real(&self) -> usize {
        self.ranges.len()
    }
}
