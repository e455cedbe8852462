//! The batch engine of FIRE and CG ([`relax_items_on`]), with in-flight refill: the
//! realizations go through a fixed set of device slots, and a slot whose realization has
//! finished its protocol takes the next one while the others go on, so that a batch does not
//! wait for its slowest realization. Without refill (`GpuOptions::refill` off) the realizations
//! run in sub-batches one after another, each until its slowest is done.
//!
//! The refill is a policy (`Refill`) of the one slot loop ([`super::slots`]), which says what a
//! refill costs.

use super::adapter::{guarded, DeviceCtx};
use super::batch::{self, BatchItem};
use super::device::{DeviceBatch, SlotResult};
use super::kernels;
use super::outcome::{relaxed_of, results_of, BatchOutcome};
use super::plan::{precision_of, DevicePlan, Program, Stage};
use super::slots::{run_slots, Run, SlotPolicy, Slots};
use super::types::{Ctl, GpuReal};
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
    let run = Run {
        layout: gopts.layout,
        k,
        max_chunks: plan.queue_chunks(items.iter().map(|it| it.steps as u64), k),
    };
    let state = kernels::init_state(&b, tol);
    let params = plan.params(&b, stage, k, on.kernels.wg);
    let mut refill = Refill {
        out: BatchOutcome::empty(n),
    };
    run_slots(on, &mut slots, &b, params, &state, run, &mut refill);
    refill.out
}

/// The refill policy: a finished realization's result is kept, and its slot takes the next
/// realization of the queue.
struct Refill {
    out: BatchOutcome,
}

impl<T: GpuReal> SlotPolicy<T> for Refill {
    fn ended(
        &mut self,
        slots: &mut Slots<T>,
        db: &DeviceBatch<T>,
        s: usize,
        c: Ctl,
        (u, log): SlotResult<T>,
        chunk: u64,
    ) -> Result<(), GpuError> {
        let r = slots.free(s);
        self.out.results[r] = Some(relaxed_of(&c, &u, &log));
        self.out.passes[r] = c.passes as u64;
        if let Some(m) = slots.take_next(s) {
            slots.load(db, s, m, None, chunk);
        }
        Ok(())
    }

    fn outcome(&mut self) -> &mut BatchOutcome {
        &mut self.out
    }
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
