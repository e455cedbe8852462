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

use super::batch::{self, BatchItem, BatchLimits, Image, Sizes};
use super::kernels::{self, start_ctl, start_scal};
use super::types::{GpuReal, Range, MODE_DONE};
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
    let limits = &on.limits;
    let n = items.len();
    let (tol, code) = match device_stage_code(opts) {
        Ok(x) => x,
        Err(e) => return BatchOutcome::failed(n, e),
    };
    if n == 0 {
        return BatchOutcome::empty(0);
    }
    let room = Sizes::slot(items);
    let n_slots = match slot_count::<T>(&room, limits, gopts, n) {
        Ok(s) => s,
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
    let b = batch::pack_slots(items, &room, (0..n_slots).collect());
    let state = kernels::init_state(&b, tol);
    let params = params_for(&b, code, opts.max_iter, k, on.kernels.wg);
    let mut out = BatchOutcome::empty(n);
    // Per slot: its realization and the first chunk whose flags show it.
    let mut occupant: Vec<Option<(usize, u64)>> = (0..n_slots).map(|s| Some((s, 0))).collect();
    let mut ranges: Vec<Range> = b.ranges[..n_slots].to_vec();
    let mut next = n_slots;
    let run = guarded(on.failure, || {
        let db = on.batch(&b, params, &state);
        db.relax_with(gopts.layout, k, max_chunks, |chunk, ctl| {
            let done: Vec<usize> = (0..n_slots)
                .filter(|&s| {
                    matches!(occupant[s], Some((_, from)) if from <= chunk)
                        && ctl[s].mode == MODE_DONE
                })
                .collect();
            if done.is_empty() {
                return Ok(true);
            }
            let spans: Vec<Range> = done.iter().map(|&s| ranges[s]).collect();
            for (&s, (u, log)) in done.iter().zip(db.read_slots(&spans)?) {
                let (r, _) = occupant[s].take().expect("an occupied slot");
                out.results[r] = Some(relaxed_of(&ctl[s], &u, &log));
                out.passes[r] = ctl[s].passes as u64;
                if next < n {
                    let (at, inc_off) = batch::slot_at(s, &room);
                    let im = Image::new(&items[next], s as u32, at, inc_off, &room, n_slots as u32);
                    db.load(s, &im, None, start_ctl(), start_scal(im.scale, tol));
                    ranges[s] = im.range;
                    // Chunk + 1 is already queued: the load shows from chunk + 2 on.
                    occupant[s] = Some((next, chunk + 2));
                    next += 1;
                }
            }
            Ok(occupant.iter().any(Option::is_some))
        })
    });
    match run {
        Ok(iterations) => {
            out.iterations = iterations;
            out.slot_iterations = iterations * n_slots as u64;
        }
        Err(e) => {
            // What finished before the failure is kept; the rest goes back to the CPU.
            out.error = Some(e);
        }
    }
    out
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
