//! The batch engine with in-flight refill: the realizations go through a fixed set of device
//! slots, and a slot whose realization has finished its protocol takes the next one while the
//! others go on, so that a batch does not wait for its slowest realization.
//!
//! Every slot has the room of the largest realization ([`Sizes::slot`]); a slot's padding belongs
//! to the batch's empty realization, which is done from the start, so the kernels skip it. The
//! host reads the flags every `check_every` iterations ([`DeviceBatch::relax_with`]); for each
//! slot that is done it reads the slot's displacements and step log back (one copy for all of
//! them), writes the next realization's image and a fresh state into the slot
//! ([`DeviceBatch::load`]) and from then on ignores the flags of chunks submitted before the load.
//! A realization's arithmetic does not depend on where it sits in a batch, so its result is the
//! one it has in any other batch, bit for bit (tests/gpu_refill.rs).
//!
//! Cost of a refill: the slot idles from its realization's end to the chunk after next (at most
//! two chunks of `check_every` iterations), and the device waits while the host reads the
//! finished slots and writes the new ones (one round trip per chunk with any finished slot).

use super::batch::{self, Batch, BatchItem, BatchLimits, Image, Sizes};
use super::device::{DeviceBatch, SlotResult};
use super::kernels::{self, start_ctl, start_scal};
use super::types::{Ctl, GpuReal, Range, MODE_DONE};
use super::{
    device_stage_code, guarded, params_for, relaxed_of, BatchOutcome, DeviceCtx, GpuError,
    GpuOptions,
};
use crate::solve::SolveOptions;

/// Relaxes `items` through at most `gopts.slots` device slots (as many as `limits` allow if
/// none), refilling each slot as its realization finishes. FIRE or CG with a `force:TOL` rule.
pub(crate) fn relax_refill_on<T: GpuReal>(
    on: &DeviceCtx,
    items: &[BatchItem<T>],
    opts: &SolveOptions,
    gopts: &GpuOptions,
) -> BatchOutcome {
    let n = items.len();
    let (tol, code) = match device_stage_code(opts) {
        Ok(x) => x,
        Err(e) => return BatchOutcome::failed(n, e),
    };
    if n == 0 {
        return BatchOutcome::empty(0);
    }
    let (mut slots, b) = match Slots::new(items, &on.limits, gopts, tol) {
        Ok(x) => x,
        Err(e) => return BatchOutcome::failed(n, e),
    };
    let k = gopts.check_every.max(1);
    let per_step = super::device_iterations_per_step(code, opts.max_iter);
    // A safety net only (a realization at its iteration cap ends by itself): every realization
    // one after another, plus the refill delays.
    let max_chunks: u64 = items
        .iter()
        .map(|it| (it.steps as u64 * per_step).div_ceil(k as u64) + 2)
        .sum::<u64>()
        + 2;
    let state = kernels::init_state(&b, tol);
    let params = params_for(&b, code, opts.max_iter, k, on.kernels.wg);
    let mut out = BatchOutcome::empty(n);
    let run = guarded(on.failure, || {
        let db = on.batch(&b, params, &state);
        db.relax_with(gopts.layout, k, max_chunks, |chunk, ctl| {
            let done = slots.done(chunk, ctl, |_| false);
            for (&s, (u, log)) in done.iter().zip(slots.read(&db, &done)?) {
                let r = slots.free(s);
                out.results[r] = Some(relaxed_of(&ctl[s], &u, &log));
                out.passes[r] = ctl[s].passes as u64;
                if let Some(m) = slots.take_next(s) {
                    slots.load(&db, s, m, None, chunk);
                }
            }
            Ok(slots.any())
        })
    });
    match run {
        Ok(iterations) => {
            out.iterations = iterations;
            out.slot_iterations = iterations * slots.len() as u64;
        }
        Err(e) => {
            // What finished before the failure is kept; the rest goes back to the CPU.
            out.error = Some(e);
        }
    }
    out
}

/// The slots of a refilled batch and who is in them: the bookkeeping that the refill engine and
/// the hybrid share. A realization loaded (or set going again) while chunk c's flags are read
/// shows in the flags from chunk c + 2 on (chunk c + 1 is already queued), so each slot keeps the
/// first chunk whose flags are its current occupant's.
pub(crate) struct Slots<'i, T> {
    items: &'i [BatchItem<'i, T>],
    room: Sizes,
    tol: f64,
    /// Per slot: its realization and the first chunk whose flags show it (`u64::MAX`: not yet
    /// loaded).
    occupant: Vec<Option<(usize, u64)>>,
    /// Per slot: its realization's ranges (where to read it back).
    ranges: Vec<Range>,
    /// The next realization of the queue.
    next: usize,
}

impl<'i, T: GpuReal> Slots<'i, T> {
    /// As many slots as `limits` allow (at most `gopts.slots` and the number of `items`), holding
    /// the first realizations, and their packed batch with stop tolerance `tol`.
    pub(crate) fn new(
        items: &'i [BatchItem<'i, T>],
        limits: &BatchLimits,
        gopts: &GpuOptions,
        tol: f64,
    ) -> Result<(Slots<'i, T>, Batch<T>), GpuError> {
        let room = Sizes::slot(items);
        let n_slots = slot_count::<T>(&room, limits, gopts, items.len())?;
        let b = batch::pack_slots(items, &room, (0..n_slots).collect());
        let slots = Slots {
            items,
            room,
            tol,
            occupant: (0..n_slots).map(|s| Some((s, 0))).collect(),
            ranges: b.ranges[..n_slots].to_vec(),
            next: n_slots,
        };
        Ok((slots, b))
    }

    pub(crate) fn len(&self) -> usize {
        self.occupant.len()
    }

    /// Whether any slot has a realization.
    pub(crate) fn any(&self) -> bool {
        self.occupant.iter().any(Option::is_some)
    }

    /// Whether slot `s` has a realization.
    pub(crate) fn is_occupied(&self, s: usize) -> bool {
        self.occupant[s].is_some()
    }

    /// The realization in slot `s`.
    pub(crate) fn occupant(&self, s: usize) -> usize {
        self.occupant[s].expect("an occupied slot").0
    }

    /// The slots whose realization chunk `chunk`'s flags `ctl` show done, but those `skip` names.
    pub(crate) fn done(&self, chunk: u64, ctl: &[Ctl], skip: impl Fn(usize) -> bool) -> Vec<usize> {
        (0..self.len())
            .filter(|&s| {
                matches!(self.occupant[s], Some((_, from)) if from <= chunk)
                    && !skip(s)
                    && ctl[s].mode == MODE_DONE
            })
            .collect()
    }

    /// The displacements and step logs of `slots`, read back with one copy.
    pub(crate) fn read(
        &self,
        db: &DeviceBatch<T>,
        slots: &[usize],
    ) -> Result<Vec<SlotResult<T>>, GpuError> {
        if slots.is_empty() {
            return Ok(Vec::new());
        }
        let spans: Vec<Range> = slots.iter().map(|&s| self.ranges[s]).collect();
        db.read_slots(&spans)
    }

    /// Empties slot `s`; returns the realization that was in it.
    pub(crate) fn free(&mut self, s: usize) -> usize {
        self.occupant[s].take().expect("an occupied slot").0
    }

    /// The next realization of the queue for slot `s`, if any: the slot's from now on, not shown
    /// by any flags until [`Slots::load`].
    pub(crate) fn take_next(&mut self, s: usize) -> Option<usize> {
        let m = (self.next < self.items.len()).then_some(self.next)?;
        self.next += 1;
        self.occupant[s] = Some((m, u64::MAX));
        Some(m)
    }

    /// Loads realization `r` into slot `s` at the flags of chunk `chunk`, with a fresh state at
    /// displacements `u0` (or zero).
    pub(crate) fn load(
        &mut self,
        db: &DeviceBatch<T>,
        s: usize,
        r: usize,
        u0: Option<&[T]>,
        chunk: u64,
    ) {
        let (at, inc_off) = batch::slot_at(s, &self.room);
        let n_slots = self.len() as u32;
        let im = Image::new(&self.items[r], s as u32, at, inc_off, &self.room, n_slots);
        db.load(s, &im, u0, start_ctl(), start_scal(im.scale, self.tol));
        self.ranges[s] = im.range;
        self.going(s, r, chunk);
    }

    /// Slot `s`'s realization `r` was set going again (or loaded) at the flags of chunk `chunk`.
    pub(crate) fn going(&mut self, s: usize, r: usize, chunk: u64) {
        self.occupant[s] = Some((r, chunk + 2));
    }
}

/// How many slots of `room` a batch of `n` realizations gets: as many as `limits` allow, at most
/// `gopts.slots` and `n`; an error if not even one fits.
pub(crate) fn slot_count<T: GpuReal>(
    room: &Sizes,
    limits: &BatchLimits,
    gopts: &GpuOptions,
    n: usize,
) -> Result<usize, GpuError> {
    let fit = batch::slots_that_fit::<T>(room, limits);
    if fit == 0 {
        return Err(GpuError::TooLarge(format!(
            "one slot for the largest realization ({} nodes, {} bonds, {} hinges) exceeds the adapter limits",
            room.nn - 1,
            room.nb,
            room.nt
        )));
    }
    Ok(fit.min(gopts.slots.unwrap_or(usize::MAX).max(1)).min(n))
}
