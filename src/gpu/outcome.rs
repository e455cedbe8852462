//! What a device batch returns ([`BatchOutcome`]) and how a finished realization's device state
//! becomes a [`Relaxed`] result ([`relaxed_of`], [`results_of`]).

use super::batch::Batch;
use super::kernels::State;
use super::types::{Ctl, GpuReal, MODE_DONE};
use super::GpuError;
use crate::solve::{Relaxed, Status, StepStats};

/// What a batch relaxation returned: one result per input realization (`None` where the device
/// failed before finishing it), and the failure if there was one.
#[derive(Debug)]
pub struct BatchOutcome {
    pub results: Vec<Option<Relaxed<f64>>>,
    pub error: Option<GpuError>,
    /// Device iterations run (summed over sub-batches): the device's time, in iterations.
    pub iterations: u64,
    /// Device iterations times the realizations resident in them (summed over sub-batches):
    /// the realization-iterations the device had room for.
    pub slot_iterations: u64,
    /// Per realization, the device iterations it was active in (`Ctl::passes`; 0 where it did not
    /// finish). Their sum over `slot_iterations` is the device's occupancy.
    pub passes: Vec<u64>,
}

impl BatchOutcome {
    /// Nothing of `n` realizations relaxed yet.
    pub(crate) fn empty(n: usize) -> BatchOutcome {
        BatchOutcome {
            results: (0..n).map(|_| None).collect(),
            error: None,
            iterations: 0,
            slot_iterations: 0,
            passes: vec![0; n],
        }
    }

    /// Nothing of `n` realizations relaxed, because of `error`.
    pub(crate) fn failed(n: usize, error: GpuError) -> BatchOutcome {
        BatchOutcome {
            error: Some(error),
            ..BatchOutcome::empty(n)
        }
    }

    /// The device iterations the finished realizations were active in.
    pub fn busy_iterations(&self) -> u64 {
        self.passes.iter().sum()
    }
}

fn status_of(code: u32) -> Status {
    match code {
        0 => Status::Converged,
        1 => Status::MaxIter,
        2 => Status::Diverged,
        _ => Status::Stalled,
    }
}

/// Final results of a batch's members from its device state.
pub(crate) fn results_of<T: GpuReal>(b: &Batch<T>, s: &State<T>) -> Vec<Option<Relaxed<f64>>> {
    (0..b.members.len())
        .map(|r| {
            let c = s.ctl[r];
            if c.mode != MODE_DONE {
                return None;
            }
            let rg = b.ranges[r];
            let n0 = 2 * rg.node_off as usize;
            let l0 = rg.log_off as usize;
            Some(relaxed_of(
                &c,
                &s.u[n0..n0 + 2 * rg.n_nodes as usize],
                &s.log[l0..l0 + 4 * rg.steps as usize],
            ))
        })
        .collect()
}

/// The result of a finished realization from its control state, its displacements and its own
/// step log (4 entries per protocol step).
pub(crate) fn relaxed_of<T: GpuReal>(c: &Ctl, u: &[T], log: &[u32]) -> Relaxed<f64> {
    let steps = log
        .chunks(4)
        .take(c.step as usize)
        .map(|l| StepStats {
            iterations: l[0] as usize,
            force_evals: l[1] as usize,
            residual: f32::from_bits(l[3]) as f64,
            status: status_of(l[2]),
            presolve_iterations: 0,
            substeps: 1,
        })
        .collect();
    Relaxed {
        u: u.iter().map(|x| x.to_f64()).collect(),
        steps,
    }
}
