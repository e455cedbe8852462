//! The GPU–CPU hybrid: accurate ensembles with the GPU doing the bulk of the iterations.
//!
//! Per protocol step the device relaxes the whole batch with FIRE or CG to a loose force
//! tolerance (`SolveOptions::presolve`), then hands every realization to the host
//! (`Params::pause`: a finished step parks the realization with `held` = 1), whose cores polish
//! each one with f64 Newton from that state ([`crate::solve::solve_step`], the same step the CPU
//! path runs with `--presolve`); the polished positions go back to the device, which starts the
//! next step from them (with the tangent predictor, the default, from the predictor the host
//! computes with the factor of the polished minimum, as the CPU path starts its steps). The
//! records are Newton's: its tolerance, its minimum; the loose stage's
//! iterations are `presolve_iterations`. A step whose loose stage diverged is polished from the
//! previous step's minimum and the rest of that protocol runs on the CPU.
//!
//! The loose stage runs in f64 (the device's f32 floor, about 1e-6 of the force scale, is far
//! below the loose tolerances measured in `results/accuracy/basins.md`, but an f32 loose stage
//! has not been measured). Sub-batches run one after another; the device idles while the host
//! polishes (on a GPU machine the polish is the bound: `results/hybrid/README.md`).

use super::batch::{self, BatchItem, BatchLimits};
use super::device::{DeviceBatch, Kernels};
use super::kernels;
use super::types::{GpuReal, MODE_DONE, MODE_INIT};
use super::{
    device_iterations_per_step, device_plan, guarded, is_hybrid, params_for, run_sub_batches,
    BatchOutcome, GpuError, GpuOptions, SubBatch,
};
use crate::energy::Terms;
use crate::network::Network;
use crate::solve::{
    predicted, relax_from, solve_step, Prepared, Relaxed, SolveOptions, Start, Status, StepStats,
};
use rayon::prelude::*;

/// The Newton options of the polish: `opts` without the loose stage, and without the predictor
/// inside the step (the device's end state is no minimum to predict from; the predictor runs
/// between steps instead, on the host: [`polish_round`]).
fn polish_options(opts: &SolveOptions) -> SolveOptions {
    SolveOptions {
        presolve: None,
        predictor: false,
        ..*opts
    }
}

/// One realization's host side: the f64 problem and what has been polished so far.
struct Host {
    terms: Terms<f64>,
    prep: Prepared<f64>,
    /// Displacements of the last polished step (f64, the record's).
    u: Vec<f64>,
    /// The tangent predictor from `u` to the next step, where the device starts it (None: at
    /// `u` itself).
    predicted: Option<Vec<f64>>,
    steps: Vec<StepStats>,
    done: bool,
}

impl Host {
    /// Writes where realization `r`'s next device step starts into the device state.
    fn write_start<T: GpuReal>(
        &self,
        b: &batch::Batch<T>,
        state: &mut kernels::State<T>,
        r: usize,
    ) {
        let start = self.predicted.as_deref().unwrap_or(&self.u);
        let n0 = 2 * b.ranges[r].node_off as usize;
        for (d, &x) in state.u[n0..n0 + start.len()].iter_mut().zip(start) {
            *d = T::from_f64(x);
        }
    }
}

/// Relaxes `nets` with the hybrid: `opts.method` is Newton and `opts.presolve` the device's
/// loose stage (FIRE or CG with a `force:TOL` rule). `items` are the device's view of `nets`.
#[expect(
    clippy::too_many_arguments,
    reason = "the inner entry point takes every input explicitly"
)]
pub fn relax_hybrid_on<T: GpuReal>(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    kernels: &Kernels,
    limits: &BatchLimits,
    nets: &[&Network],
    items: &[BatchItem<T>],
    opts: &SolveOptions,
    gopts: &GpuOptions,
    failure: &dyn Fn() -> Option<String>,
) -> BatchOutcome {
    let planned = if is_hybrid(opts) {
        device_plan(opts, items, limits, gopts)
    } else {
        Err(GpuError::Unsupported)
    };
    let (tol, code, plan) = match planned {
        Ok(p) => p,
        Err(e) => return BatchOutcome::failed(items.len(), e),
    };
    let newton = polish_options(opts);
    let k = gopts.check_every.max(1);
    run_sub_batches(items.len(), plan, |members| {
        let b = batch::pack_one(items, members);
        let mut hosts: Vec<Host> = b
            .members
            .par_iter()
            .map(|&m| {
                let terms = Terms::<f64>::new(nets[m]);
                let prep = Prepared::new(&terms, &newton);
                let u = vec![0.0; 2 * nets[m].nodes.len()];
                // The reference state is the minimum of step 0: the predictor applies to step 1.
                let predicted = opts
                    .predictor
                    .then(|| predicted(nets[m], &terms, &prep, 1, u.clone()));
                Host {
                    prep,
                    terms,
                    u,
                    predicted,
                    steps: Vec::new(),
                    done: false,
                }
            })
            .collect();
        let max_chunks = device_iterations_per_step(code, opts.max_iter).div_ceil(k as u64) + 2;
        let mut state = kernels::init_state(&b, tol);
        for (r, h) in hosts.iter().enumerate() {
            h.write_start(&b, &mut state, r);
        }
        let params = super::types::Params {
            pause: 1,
            ..params_for(&b, code, opts.max_iter, k, kernels.wg)
        };
        let n = guarded(failure, || {
            let db = DeviceBatch::new(device, queue, kernels, &b, params, &state);
            let mut n = 0;
            loop {
                n += db.relax(gopts.layout, k, max_chunks)?;
                if let Some(m) = failure() {
                    return Err(GpuError::Lost(m));
                }
                state = db.read_state()?;
                if !polish_round(&b, nets, &newton, opts.predictor, &mut state, &mut hosts) {
                    return Ok(n);
                }
                db.upload(&state);
            }
        })?;
        let done = hosts
            .into_iter()
            .enumerate()
            .filter(|(_, h)| h.done)
            .map(|(r, h)| {
                let relaxed = Relaxed {
                    u: h.u,
                    steps: h.steps,
                };
                (b.members[r], relaxed, state.ctl[r].passes as u64)
            })
            .collect();
        Ok(SubBatch {
            iterations: n,
            done,
        })
    })
}

/// Polishes every realization whose device step just ended (held between steps, or finished),
/// writes the polished positions (or, with `predictor`, the tangent predictor from them to the
/// next step, as the CPU path starts its steps) back into `state` and sets the held ones going.
/// Returns whether any realization goes on on the device.
fn polish_round<T: GpuReal>(
    b: &batch::Batch<T>,
    nets: &[&Network],
    newton: &SolveOptions,
    predictor: bool,
    state: &mut kernels::State<T>,
    hosts: &mut [Host],
) -> bool {
    let ctl = &state.ctl;
    let (u_dev, log) = (&state.u, &state.log);
    hosts.par_iter_mut().enumerate().for_each(|(r, h)| {
        let c = ctl[r];
        if h.done || c.mode != MODE_DONE {
            return;
        }
        let rg = b.ranges[r];
        let net = nets[b.members[r]];
        // The step the device just ended: `step` has already moved on when held.
        let s = if c.held == 1 { c.step - 1 } else { c.step };
        if s as usize != h.steps.len() + 1 {
            return;
        }
        let at = rg.log_off as usize + 4 * (s as usize - 1);
        let (loose_iters, loose_evals, loose_status) =
            (log[at] as usize, log[at + 1] as usize, log[at + 2]);
        let n0 = 2 * rg.node_off as usize;
        if loose_status == super::types::ST_DIVERGED {
            // Newton from the previous minimum, then the rest of the protocol on the CPU.
            let start = Start::At {
                step: s,
                u: h.u.clone(),
            };
            let cpu = SolveOptions {
                predictor,
                ..*newton
            };
            let rest = relax_from(net, &h.terms, &cpu, start, &mut |_, _| {});
            h.steps.extend(rest.steps);
            h.u = rest.u;
            h.done = true;
            return;
        }
        let u0: Vec<f64> = u_dev[n0..n0 + 2 * rg.n_nodes as usize]
            .iter()
            .map(|x| x.to_f64())
            .collect();
        let (u1, mut st) = solve_step(net, &h.terms, &h.prep, newton, s, u0, false);
        st.presolve_iterations = loose_iters;
        st.force_evals += loose_evals;
        h.steps.push(st);
        h.done = s >= net.steps || st.status == Status::Diverged;
        h.predicted =
            (predictor && !h.done).then(|| predicted(net, &h.terms, &h.prep, s + 1, u1.clone()));
        h.u = u1;
    });
    let mut going = false;
    for (r, h) in hosts.iter().enumerate() {
        let c = &mut state.ctl[r];
        if c.held != 1 {
            continue;
        }
        if h.done {
            // Finished on the host (a diverged step): the device forgets it.
            c.held = 0;
            continue;
        }
        h.write_start(b, state, r);
        let c = &mut state.ctl[r];
        // As at the start of a protocol: the forces at the new positions are evaluated in the
        // first pass (the device's force buffer still holds the loose state's).
        c.held = 0;
        c.mode = MODE_INIT;
        c.eval = 0;
        going = true;
    }
    going
}
