//! The batch engine of FIRE and CG ([`relax_items_on`]), with in-flight refill: the
//! realizations go through a fixed set of device slots, and a slot whose realization has
//! finished its protocol takes the next one while the others go on, so that a batch does not
//! wait for its slowest realization. Without refill (`GpuOptions::refill` off) the realizations
//! run in sub-batches one after another, each until its slowest is done.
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

use super::adapter::{guarded, DeviceCtx};
use super::batch::{self, Batch, BatchItem, BatchLimits, Image, Sizes};
use super::device::{DeviceBatch, SlotResult};
use super::kernels::{self, start_ctl, start_scal};
use super::outcome::{relaxed_of, results_of, BatchOutcome};
use super::plan::{precision_of, DevicePlan, Program, Stage};
use super::types::{Ctl, GpuReal, Range, MODE_DONE};
use super::{GpuError, GpuOptions, Layout};
use crate::solve::{Relaxed, SolveOptions};

/// Relaxes `items` on `on` in precision `T` with FIRE or CG (`opts`, a `force:TOL` rule):
/// through refilled slots with `gopts.refill`, else in sub-batches that respect the limits and
/// `gopts.slots`, one after another.
pub fn relax_items_on<T: GpuReal>(
    on: &DeviceCtx,
    items: &[BatchItem<T>],
    opts: &SolveOptions,
    gopts: &GpuOptions,
) -> BatchOutcome {
    let plan = match DevicePlan::new(opts, precision_of::<T>()) {
        Ok(p) => p,
        Err(e) => return BatchOutcome::failed(items.len(), e),
    };
    match plan.program {
        Program::Minimizer(stage) => relax_stage_on(on, items, &plan, stage, gopts),
        // The hybrid's loose stage alone would come back unpolished: `hybrid::relax_hybrid_on`.
        Program::Hybrid(_) | Program::Newton => BatchOutcome::failed(
            items.len(),
            GpuError::Unsupported("the engine runs FIRE or CG alone".into()),
        ),
    }
}

/// [`relax_items_on`] of `plan`'s FIRE/CG `stage`.
pub(crate) fn relax_stage_on<T: GpuReal>(
    on: &DeviceCtx,
    items: &[BatchItem<T>],
    plan: &DevicePlan,
    stage: Stage,
    gopts: &GpuOptions,
) -> BatchOutcome {
    if gopts.refill {
        relax_refill_on(on, items, plan, stage, gopts)
    } else {
        relax_sub_batches_on(on, items, plan, stage, gopts)
    }
}

/// Relaxes `items` through at most `gopts.slots` device slots (as many as `limits` allow if
/// none), refilling each slot as its realization finishes.
fn relax_refill_on<T: GpuReal>(
    on: &DeviceCtx,
    items: &[BatchItem<T>],
    plan: &DevicePlan,
    stage: Stage,
    gopts: &GpuOptions,
) -> BatchOutcome {
    let n = items.len();
    if n == 0 {
        return BatchOutcome::empty(0);
    }
    let tol = stage.tol;
    let (mut slots, b) = match Slots::new(items, &on.limits, gopts, tol) {
        Ok(x) => x,
        Err(e) => return BatchOutcome::failed(n, e),
    };
    let k = gopts.check_every.max(1);
    let max_chunks = plan.queue_chunks(items.iter().map(|it| it.steps as u64), k);
    let state = kernels::init_state(&b, tol);
    let params = plan.params(&b, stage, k, on.kernels.wg);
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

/// Relaxes `items` in sub-batches that respect `on.limits` and `gopts.slots`, one after another,
/// each until its slowest realization is done; at the first device error it stops, keeping what
/// finished before.
fn relax_sub_batches_on<T: GpuReal>(
    on: &DeviceCtx,
    items: &[BatchItem<T>],
    plan: &DevicePlan,
    stage: Stage,
    gopts: &GpuOptions,
) -> BatchOutcome {
    let cap = gopts.slots.unwrap_or(usize::MAX);
    let subs = match batch::plan_capped(items, &on.limits, cap) {
        Ok(p) => p,
        Err(e) => return BatchOutcome::failed(items.len(), GpuError::TooLarge(e.to_string())),
    };
    let k = gopts.check_every.max(1);
    let mut out = BatchOutcome::empty(items.len());
    for members in subs {
        let resident = members.len() as u64;
        match sub_batch(on, items, members, plan, stage, gopts.layout, k) {
            Ok((iterations, done)) => {
                out.iterations += iterations;
                out.slot_iterations += iterations * resident;
                for (i, r, passes) in done {
                    out.results[i] = Some(r);
                    out.passes[i] = passes;
                }
            }
            Err(e) => {
                out.error = Some(e);
                break;
            }
        }
    }
    out
}

/// What one sub-batch finished: per realization its index into the caller's list, its result and
/// the device iterations it was active in.
type Finished = Vec<(usize, Relaxed<f64>, u64)>;

/// Runs the sub-batch of `items` `members` until its slowest realization is done. Returns its
/// device iterations and what it finished.
fn sub_batch<T: GpuReal>(
    on: &DeviceCtx,
    items: &[BatchItem<T>],
    members: Vec<usize>,
    plan: &DevicePlan,
    stage: Stage,
    layout: Layout,
    k: u32,
) -> Result<(u64, Finished), GpuError> {
    let b = batch::pack_one(items, members);
    let steps_max = b.ranges.iter().map(|r| r.steps as u64).max().unwrap_or(1);
    let max_chunks = plan.chunks(steps_max, k);
    let state = kernels::init_state(&b, stage.tol);
    let params = plan.params(&b, stage, k, on.kernels.wg);
    let (n, s) = guarded(on.failure, || {
        let db = on.batch(&b, params, &state);
        let n = db.relax(layout, k, max_chunks)?;
        if let Some(m) = (on.failure)() {
            return Err(GpuError::Lost(m));
        }
        Ok((n, db.read_state()?))
    })?;
    let done = results_of(&b, &s)
        .into_iter()
        .enumerate()
        .filter_map(|(r, res)| Some((b.members[r], res?, s.ctl[r].passes as u64)))
        .collect();
    Ok((n, done))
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
