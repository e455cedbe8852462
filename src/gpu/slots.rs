//! The one slot loop of the device's FIRE/CG programs: a fixed set of device slots holding
//! realizations, the flags read every `check_every` iterations ([`DeviceBatch::relax_with`]), and
//! a [`SlotPolicy`] saying what to do with each slot whose realization the flags show done. The
//! refill engine ([`super::engine`]) keeps the result and loads the next realization; the hybrid
//! ([`super::hybrid`]) hands the realization to the host for its polish and sets it going again.
//!
//! Every slot has the room of the largest realization ([`Sizes::slot`]); a slot's padding belongs
//! to the batch's empty realization, which is done from the start, so the kernels skip it. For
//! each slot that is done the loop reads the slot's displacements and step log back (one copy for
//! all of them); a policy that writes a realization into a slot ([`Slots::load`],
//! [`DeviceBatch::restart`]) makes the loop ignore the flags of chunks submitted before the write.
//! A realization's arithmetic does not depend on where it sits in a batch, so its result is the
//! one it has in any other batch, bit for bit (tests/gpu_refill.rs).
//!
//! Cost of a refill: the slot idles from its realization's end to the chunk after next (at most
//! two chunks of `check_every` iterations), and the device waits while the host reads the
//! finished slots and writes the new ones (one round trip per chunk with any finished slot).

use super::adapter::{guarded, DeviceCtx};
use super::batch::{self, Batch, BatchItem, BatchLimits, Image, Sizes};
use super::device::{DeviceBatch, SlotResult};
use super::kernels::{start_ctl, start_scal, State};
use super::outcome::BatchOutcome;
use super::types::{Ctl, GpuReal, Params, Range, MODE_DONE};
use super::{GpuError, GpuOptions};

/// Where a slot's realization is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum SlotState {
    /// No realization.
    Empty,
    /// Realization `r` on the device; the flags of chunk `from` on show it (`u64::MAX`: not yet
    /// loaded).
    OnDevice { r: usize, from: u64 },
    /// Realization `r` at the host (the hybrid's polish, or its preparation).
    AtHost { r: usize },
}

/// The slots of a refilled batch and who is in them. A realization loaded (or set going again)
/// while chunk c's flags are read shows in the flags from chunk c + 2 on (chunk c + 1 is already
/// queued), so each slot keeps the first chunk whose flags are its current occupant's.
pub(crate) struct Slots<'i, T> {
    items: &'i [BatchItem<'i, T>],
    room: Sizes,
    tol: f64,
    state: Vec<SlotState>,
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
            state: (0..n_slots)
                .map(|s| SlotState::OnDevice { r: s, from: 0 })
                .collect(),
            ranges: b.ranges[..n_slots].to_vec(),
            next: n_slots,
        };
        Ok((slots, b))
    }

    pub(crate) fn len(&self) -> usize {
        self.state.len()
    }

    /// Whether any slot has a realization.
    pub(crate) fn any(&self) -> bool {
        self.state.iter().any(|s| *s != SlotState::Empty)
    }

    /// Whether any slot's realization is on the device.
    pub(crate) fn running(&self) -> bool {
        self.state
            .iter()
            .any(|s| matches!(s, SlotState::OnDevice { .. }))
    }

    /// Whether any slot's realization is at the host.
    pub(crate) fn any_at_host(&self) -> bool {
        self.state
            .iter()
            .any(|s| matches!(s, SlotState::AtHost { .. }))
    }

    /// The realization in slot `s`.
    pub(crate) fn occupant(&self, s: usize) -> usize {
        match self.state[s] {
            SlotState::OnDevice { r, .. } | SlotState::AtHost { r } => r,
            SlotState::Empty => panic!("slot {s} is empty"),
        }
    }

    /// The slots whose realization is on the device and done in chunk `chunk`'s flags `ctl`.
    pub(crate) fn done(&self, chunk: u64, ctl: &[Ctl]) -> Vec<usize> {
        (0..self.len())
            .filter(|&s| {
                matches!(self.state[s], SlotState::OnDevice { from, .. } if from <= chunk)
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
        let r = self.occupant(s);
        self.state[s] = SlotState::Empty;
        r
    }

    /// Slot `s`'s realization goes to the host.
    pub(crate) fn send_to_host(&mut self, s: usize) {
        self.state[s] = SlotState::AtHost {
            r: self.occupant(s),
        };
    }

    /// The next realization of the queue for slot `s`, if any: the slot's from now on, not shown
    /// by any flags until [`Slots::load`].
    pub(crate) fn take_next(&mut self, s: usize) -> Option<usize> {
        let m = (self.next < self.items.len()).then_some(self.next)?;
        self.next += 1;
        self.state[s] = SlotState::OnDevice {
            r: m,
            from: u64::MAX,
        };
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
        self.state[s] = SlotState::OnDevice { r, from: chunk + 2 };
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

/// What a program does with its slots as the chunks' flags come back.
pub(crate) trait SlotPolicy<T: GpuReal> {
    /// Asked before the slots that ended in a chunk are read back.
    fn before_read(&mut self) -> Result<(), GpuError> {
        Ok(())
    }

    /// Slot `s`'s realization ended its device run in chunk `chunk` with control state `c` and
    /// the displacements and step log `read`.
    fn ended(
        &mut self,
        slots: &mut Slots<T>,
        db: &DeviceBatch<T>,
        s: usize,
        c: Ctl,
        read: SlotResult<T>,
        chunk: u64,
    ) -> Result<(), GpuError>;

    /// After the ended slots of chunk `chunk`: what else the policy does before the next chunk.
    fn settle(
        &mut self,
        _slots: &mut Slots<T>,
        _db: &DeviceBatch<T>,
        _chunk: u64,
    ) -> Result<(), GpuError> {
        Ok(())
    }

    /// Where the policy keeps the batch's results.
    fn outcome(&mut self) -> &mut BatchOutcome;
}

/// How a batch of slots runs on the device: the iteration layout, `check_every` and the chunk
/// budget.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Run {
    pub layout: super::Layout,
    pub k: u32,
    pub max_chunks: u64,
}

/// The slot loop: uploads batch `b` of `slots` with `params` and `state` to `on` and iterates
/// until no slot has a realization (or `run.max_chunks`), handing every chunk's ended slots to
/// `policy`. The device iterations (and those times the slots) or the failure go into the
/// policy's outcome; what finished before a failure is kept.
pub(crate) fn run_slots<T: GpuReal>(
    on: &DeviceCtx,
    slots: &mut Slots<T>,
    b: &Batch<T>,
    params: Params,
    state: &State<T>,
    run: Run,
    policy: &mut impl SlotPolicy<T>,
) {
    let ran = guarded(on.failure, || {
        let db = on.batch(b, params, state);
        db.relax_with(run.layout, run.k, run.max_chunks, |chunk, ctl| {
            let ended = slots.done(chunk, ctl);
            if !ended.is_empty() {
                policy.before_read()?;
                for (&s, read) in ended.iter().zip(slots.read(&db, &ended)?) {
                    policy.ended(slots, &db, s, ctl[s], read, chunk)?;
                }
            }
            policy.settle(slots, &db, chunk)?;
            Ok(slots.any())
        })
    });
    let n_slots = slots.len() as u64;
    let out = policy.outcome();
    match ran {
        Ok(iterations) => {
            out.iterations = iterations;
            out.slot_iterations = iterations * n_slots;
        }
        Err(e) => out.error = Some(e),
    }
}
