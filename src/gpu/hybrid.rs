//! The GPU–CPU hybrid: accurate ensembles with the GPU doing the bulk of the iterations.
//!
//! Per protocol step the device relaxes a realization with FIRE or CG to a loose force tolerance
//! (`SolveOptions::presolve`), then hands it to the host (`Params::pause`: a finished step parks
//! the realization with `held` = 1), whose cores polish it with f64 Newton from that state
//! ([`crate::solve::solve_step`], the same step the CPU path runs with `--presolve`); the polished
//! positions go back to the device, which starts the next step from them (with the tangent
//! predictor, the default, from the predictor the host computes with the factor of the polished
//! minimum, as the CPU path starts its steps). The records are Newton's: its tolerance, its
//! minimum; the loose stage's iterations are `presolve_iterations`. A step whose loose stage
//! diverged is polished from the previous step's minimum and the rest of that protocol runs on
//! the CPU.
//!
//! Pipelined per realization, as a policy (`Polish`) of the one slot loop ([`super::slots`]):
//! every `check_every` iterations the host reads back the realizations whose device step ended
//! and hands each to a polishing job on its thread pool; the device goes on with the others
//! meanwhile. A polished realization goes back into its slot for its next step, and a slot whose
//! realization finished its protocol takes the next one. So the device never waits for a whole batch's polish, nor the host for a
//! whole batch's loose stage; the host waits only when every slot is being polished. A
//! realization's arithmetic is the same wherever and whenever it runs, so its record is too.
//!
//! The loose stage runs in f64 (the device's f32 floor, about 1e-6 of the force scale, is far
//! below the loose tolerances measured in `results/accuracy/basins.md`, but an f32 loose stage
//! has not been measured). On a GPU machine the polish is the bound on W
//! (`results/hybrid/README.md`).

use super::adapter::DeviceCtx;
use super::batch::BatchItem;
use super::device::{DeviceBatch, SlotResult};
use super::kernels;
use super::outcome::BatchOutcome;
use super::plan::{precision_of, DevicePlan, Program, Stage};
use super::slots::{run_slots, Run, SlotPolicy, Slots};
use super::types::{Ctl, GpuReal, Params, MODE_INIT, ST_DIVERGED};
use super::{GpuError, GpuOptions};
use crate::model::energy::Terms;
use crate::model::network::Network;
use crate::solve::{
    predicted, relax_from, solve_step, Prepared, Relaxed, SolveOptions, Start, Status, StepStats,
};
use std::sync::mpsc;

/// The Newton options of the polish: `opts` without the loose stage, and without the predictor
/// inside the step (the device's end state is no minimum to predict from; the predictor runs
/// between steps instead, on the host: [`polish_round`]). No protocol step control: the device
/// runs whole protocol steps.
fn polish_options(opts: &SolveOptions) -> SolveOptions {
    SolveOptions {
        presolve: None,
        predictor: false,
        step_control: false,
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
    /// The host side of `net` before its protocol: with `predictor`, the device starts step 1
    /// from the predictor of the reference state (the minimum of step 0).
    fn new(net: &Network, newton: &SolveOptions, predictor: bool) -> Host {
        let terms = Terms::<f64>::new(net);
        let prep = Prepared::new(&terms, newton);
        let u = vec![0.0; 2 * net.nodes.len()];
        let predicted = predictor.then(|| predicted(net, &terms, &prep, 1, u.clone()));
        Host {
            prep,
            terms,
            u,
            predicted,
            steps: Vec::new(),
            done: false,
        }
    }

    /// Where the next device step starts, in the device's precision.
    fn start<T: GpuReal>(&self) -> Vec<T> {
        let start = self.predicted.as_deref().unwrap_or(&self.u);
        start.iter().map(|&x| T::from_f64(x)).collect()
    }

    /// Polishes the device step that just ended (control state `c`, end displacements `u_dev`,
    /// the realization's own step log `log`) with Newton (`newton`; `predictor`: the next start
    /// is the tangent predictor from the minimum). Returns whether the protocol goes on on the
    /// device.
    fn polish<T: GpuReal>(
        &mut self,
        net: &Network,
        newton: &SolveOptions,
        predictor: bool,
        c: &Ctl,
        u_dev: &[T],
        log: &[u32],
    ) -> bool {
        // The step the device just ended: `step` has already moved on when held.
        let s = if c.held == 1 { c.step - 1 } else { c.step };
        let at = 4 * (s as usize - 1);
        let (loose_iters, loose_evals, loose_status) =
            (log[at] as usize, log[at + 1] as usize, log[at + 2]);
        if loose_status == ST_DIVERGED {
            // Newton from the previous minimum, then the rest of the protocol on the CPU.
            let start = Start::At {
                step: s,
                u: self.u.clone(),
                prev: None,
            };
            let cpu = SolveOptions {
                predictor,
                ..*newton
            };
            let rest = relax_from(net, &self.terms, &cpu, start, &mut |_, _| {});
            self.steps.extend(rest.steps);
            self.u = rest.u;
            self.done = true;
            return false;
        }
        let u0: Vec<f64> = u_dev.iter().map(|x| x.to_f64()).collect();
        let (u1, mut st) = solve_step(net, &self.terms, &self.prep, newton, s, u0, false);
        st.presolve_iterations = loose_iters;
        st.force_evals += loose_evals;
        self.steps.push(st);
        self.done = s >= net.steps || st.status == Status::Diverged;
        self.predicted = (predictor && !self.done)
            .then(|| predicted(net, &self.terms, &self.prep, s + 1, u1.clone()));
        self.u = u1;
        !self.done
    }
}

/// What a host job did with a slot's realization, and what the slot does next.
enum Then {
    /// Polished, and its protocol goes on: the device starts its next step with this control
    /// state.
    Restart(Ctl),
    /// Polished, and its protocol is finished.
    Finished,
    /// Prepared (a new realization for the slot): the device starts its protocol.
    Load,
}

/// What a host job sends back: the slot, the realization, and its host side with what comes next
/// (or the job's panic, raised again by the device loop).
type Back = (usize, usize, std::thread::Result<(Host, Then)>);

/// Runs `job` for slot `s` and realization `r` on the pool of `scope`; its outcome comes back on
/// `tx`'s channel.
fn spawn<'s>(
    scope: &rayon::Scope<'s>,
    tx: &mpsc::Sender<Back>,
    s: usize,
    r: usize,
    job: impl FnOnce() -> (Host, Then) + Send + 's,
) {
    let tx = tx.clone();
    scope.spawn(move |_| {
        let done = std::panic::catch_unwind(std::panic::AssertUnwindSafe(job));
        let _ = tx.send((s, r, done));
    });
}

/// Relaxes `nets` with the hybrid: `opts.method` is Newton and `opts.presolve` the device's
/// loose stage (FIRE or CG with a `force:TOL` rule). `items` are the device's view of `nets`;
/// at most `gopts.slots` of them are on the device at once (as many as `limits` allow if none).
pub fn relax_hybrid_on<T: GpuReal>(
    on: &DeviceCtx,
    nets: &[&Network],
    items: &[BatchItem<T>],
    opts: &SolveOptions,
    gopts: &GpuOptions,
) -> BatchOutcome {
    let plan = match DevicePlan::new(opts, precision_of::<T>()) {
        Ok(p) => p,
        Err(e) => return BatchOutcome::failed(items.len(), e),
    };
    match plan.program {
        Program::Hybrid(stage) => relax_planned_on(on, nets, items, &plan, stage, opts, gopts),
        Program::Minimizer(_) | Program::Newton => BatchOutcome::failed(
            items.len(),
            GpuError::Unsupported("the hybrid needs Newton with a loose stage".into()),
        ),
    }
}

/// [`relax_hybrid_on`] of `plan` (made from `opts`), whose loose stage is `stage`.
pub(crate) fn relax_planned_on<T: GpuReal>(
    on: &DeviceCtx,
    nets: &[&Network],
    items: &[BatchItem<T>],
    plan: &DevicePlan,
    stage: Stage,
    opts: &SolveOptions,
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
    let n_slots = slots.len();
    let newton = polish_options(opts);
    let predictor = opts.predictor;
    let k = gopts.check_every.max(1);
    // A safety net only: every realization one after another, with two chunks per hand-over.
    let max_chunks = plan.queue_chunks(items.iter().map(|it| it.steps as u64), k);
    let mut state = kernels::init_state(&b, tol);
    let mut hosts: Vec<Option<Host>> = (0..n).map(|_| None).collect();
    {
        use rayon::prelude::*;
        let first: Vec<Host> = (0..n_slots)
            .into_par_iter()
            .map(|m| Host::new(nets[m], &newton, predictor))
            .collect();
        for (s, h) in first.into_iter().enumerate() {
            let n0 = 2 * b.ranges[s].node_off as usize;
            let start = h.start::<T>();
            state.u[n0..n0 + start.len()].copy_from_slice(&start);
            hosts[s] = Some(h);
        }
    }
    let params = Params {
        pause: 1,
        ..plan.params(&b, stage, k, on.kernels.wg)
    };
    let run = Run {
        layout: gopts.layout,
        k,
        max_chunks,
    };
    let (tx, rx) = mpsc::channel::<Back>();
    let mut out = rayon::in_place_scope(|scope| {
        let mut polish = Polish {
            scope,
            tx,
            rx,
            nets,
            newton: &newton,
            predictor,
            failure: on.failure,
            hosts,
            out: BatchOutcome::empty(n),
        };
        run_slots(on, &mut slots, &b, params, &state, run, &mut polish);
        polish.out
    });
    for (p, r) in out.passes.iter_mut().zip(&out.results) {
        if r.is_none() {
            *p = 0;
        }
    }
    out
}

/// The hybrid's policy: a slot whose device step ended goes to a polishing job on the host's
/// pool; what the host sends back goes into its slot for the next step, or ends the
/// realization, whose slot then takes the next one (its host side prepared on the pool first).
struct Polish<'a, 's> {
    scope: &'a rayon::Scope<'s>,
    tx: mpsc::Sender<Back>,
    rx: mpsc::Receiver<Back>,
    nets: &'s [&'s Network],
    newton: &'s SolveOptions,
    predictor: bool,
    failure: &'a dyn Fn() -> Option<String>,
    /// Per realization: its host side while it is on the device.
    hosts: Vec<Option<Host>>,
    out: BatchOutcome,
}

impl<T: GpuReal> SlotPolicy<T> for Polish<'_, '_> {
    fn before_read(&mut self) -> Result<(), GpuError> {
        match (self.failure)() {
            Some(m) => Err(GpuError::Lost(m)),
            None => Ok(()),
        }
    }

    /// Hands the realization whose device step ended to a polishing job.
    fn ended(
        &mut self,
        slots: &mut Slots<T>,
        _db: &DeviceBatch<T>,
        s: usize,
        c: Ctl,
        (u, log): SlotResult<T>,
        _chunk: u64,
    ) -> Result<(), GpuError> {
        let r = slots.occupant(s);
        let mut h = self.hosts[r].take().expect("the realization's host side");
        self.out.passes[r] = c.passes as u64;
        slots.send_to_host(s);
        let (net, newton, predictor) = (self.nets[r], self.newton, self.predictor);
        spawn(self.scope, &self.tx, s, r, move || {
            let goes_on = h.polish(net, newton, predictor, &c, &u, &log);
            // As at the start of a protocol: the forces at the new positions are evaluated in
            // the first pass.
            let then = if goes_on {
                Then::Restart(Ctl {
                    held: 0,
                    mode: MODE_INIT,
                    eval: 0,
                    ..c
                })
            } else {
                Then::Finished
            };
            (h, then)
        });
        Ok(())
    }

    /// Takes the host's work back; waits for some if the device has nothing to run.
    fn settle(
        &mut self,
        slots: &mut Slots<T>,
        db: &DeviceBatch<T>,
        chunk: u64,
    ) -> Result<(), GpuError> {
        let mut back: Vec<Back> = self.rx.try_iter().collect();
        if back.is_empty() && !slots.running() && slots.any_at_host() {
            back.push(self.rx.recv().expect("a host job"));
            back.extend(self.rx.try_iter());
        }
        for (s, r, done) in back {
            let (h, then) = done.unwrap_or_else(|p| std::panic::resume_unwind(p));
            match then {
                Then::Restart(c) => {
                    db.restart(s, &h.start::<T>(), c);
                    slots.going(s, r, chunk);
                }
                Then::Load => slots.load(db, s, r, Some(&h.start::<T>()), chunk),
                Then::Finished => {
                    slots.free(s);
                    self.out.results[r] = Some(Relaxed {
                        u: h.u,
                        steps: h.steps,
                    });
                    if let Some(m) = slots.take_next(s) {
                        // The next realization's host side is prepared on the pool.
                        slots.send_to_host(s);
                        let (net, newton, predictor) = (self.nets[m], self.newton, self.predictor);
                        spawn(self.scope, &self.tx, s, m, move || {
                            (Host::new(net, newton, predictor), Then::Load)
                        });
                    }
                    continue;
                }
            }
            self.hosts[r] = Some(h);
        }
        Ok(())
    }

    fn outcome(&mut self) -> &mut BatchOutcome {
        &mut self.out
    }
}
