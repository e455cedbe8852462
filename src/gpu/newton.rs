//! Newton on the device: the CPU Newton's own iteration (line search, curved step, creep gate,
//! tangent predictor, step control: `solve::newton`, unchanged) for every realization of a
//! batch, with its linear algebra — Hessian assembly, the shifted factorisations of the
//! Levenberg–Marquardt ladder and the solves, nearly all of Newton's arithmetic — done by the
//! band kernels for the whole batch at once (`gpu::band`), with `--gpu-factor band` (the sparse
//! factor, `gpu::newton_sparse`, is the default).
//!
//! Each realization's Newton runs on a host thread and reaches the device through a
//! [`DeviceLinear`] (`newton::Linear`): a request (assemble at u, factor with a shift, solve a
//! vector) goes to the server on the calling thread and the worker waits for the answer. The
//! server runs rounds: once every live realization has a request, it writes their inputs, runs
//! every band kernel once in one submission (each kernel takes the realizations whose op asks
//! for it), reads back the diagonal scales, factorisation flags and solved vectors, and answers.
//! The energy and force evaluations of the line search stay on the host (on W about 5 % of CPU
//! Newton's time; `shared/reviews/newton-profile.md`): what crosses the bus per request is one
//! displacement field or one vector.
//!
//! The arithmetic is the band twin's (`solve::band::CpuBand`, tested against the sparse Newton in
//! `tests/band_newton.rs`), so device and CPU Newton end in the same minimum to round-off
//! (`tests/gpu_newton.rs`); the rest lengths reach the device as their ramp fraction.

use super::adapter::{guarded, Gpu};
use super::band::{BandCtl, BandPlan, BandScal, DeviceBand};
use super::batch::{pack_slots, slot_at, BatchItem, Image, Sizes};
use super::device::{DeviceBatch, KernelId};
use super::kernels::{init_state, start_ctl, start_scal};
use super::outcome::BatchOutcome;
use super::plan::params_for;
use super::types::{Range, BAND_OP_ASSEMBLE, BAND_OP_FACTOR, BAND_OP_SOLVE, METHOD_FIRE};
use super::{DeviceFactor, GpuError, GpuOptions};
use crate::model::energy::Terms;
use crate::model::network::Network;
use crate::solve::band::{BandLayout, BandOrdering};
use crate::solve::newton::Linear;
use crate::solve::{relax_prepared, Prepared, Relaxed, SolveOptions, Start};
use std::sync::mpsc::{channel, Receiver, Sender};
use std::sync::{Arc, Mutex};

/// What a realization asks the device for.
enum Request {
    /// Assemble the Hessian at these displacements (all nodes) and ramp fraction.
    Assemble(Vec<f64>, f64),
    /// Factorise the Hessian plus this shift times I.
    Factor(f64),
    /// Solve this vector with the last factor.
    Solve(Vec<f64>),
    /// The realization is finished.
    Done,
}

/// The device's answer.
enum Reply {
    Diag(f64),
    Factored(bool),
    Solved(Vec<f64>),
}

/// One realization's handle on the device's band kernels (`newton::Linear`).
pub struct DeviceLinear {
    slot: usize,
    layout: BandLayout,
    tx: Sender<(usize, Request)>,
    rx: Mutex<Receiver<Reply>>,
}

impl DeviceLinear {
    /// The server's answer, or None once it has stopped (the device failed): Newton then sees
    /// a Hessian it cannot factorise and ends its step, and the batch's results are discarded.
    fn ask(&self, r: Request) -> Option<Reply> {
        self.tx.send((self.slot, r)).ok()?;
        self.rx.lock().ok()?.recv().ok()
    }
}

impl Drop for DeviceLinear {
    fn drop(&mut self) {
        let _ = self.tx.send((self.slot, Request::Done));
    }
}

impl Linear for DeviceLinear {
    fn dofs(&self) -> &[u32] {
        self.layout.dofs()
    }

    fn n(&self) -> usize {
        self.layout.n
    }

    fn assemble(&self, u: Vec<f64>, frac: f64) -> f64 {
        match self.ask(Request::Assemble(u, frac)) {
            Some(Reply::Diag(d)) => d,
            _ => f64::NAN,
        }
    }

    fn factor(&self, mu: f64) -> bool {
        matches!(self.ask(Request::Factor(mu)), Some(Reply::Factored(true)))
    }

    fn solve(&self, rhs: &mut [f64]) {
        match self.ask(Request::Solve(rhs.to_vec())) {
            Some(Reply::Solved(x)) => rhs.copy_from_slice(&x),
            _ => rhs.iter_mut().for_each(|x| *x = f64::NAN),
        }
    }
}

/// What one device Newton batch measured.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DeviceNewtonStats {
    /// Server rounds (submissions).
    pub rounds: u64,
    /// Rounds times the slots the device had: the requests over these is the device's
    /// occupancy.
    pub slot_rounds: u64,
    /// The most requests one realization made: no schedule takes fewer rounds.
    pub longest: u64,
    /// Requests served (a factorisation and its solve asked together count once).
    pub requests: u64,
    /// Factorisation requests, and those that failed (not positive definite).
    pub factorizations: u64,
    pub failed_factorizations: u64,
    /// Assembly requests (one per Newton iteration and per predictor or correction).
    pub assemblies: u64,
    pub solves: u64,
    /// Trial points the device evaluated for the line searches (`sparse_eval`).
    pub evaluations: u64,
    /// CPU time of the thread that serves the device (sparse factor, Linux; 0 elsewhere), in
    /// seconds: its rounds' uploads, submissions, read-backs and replies.
    pub server_cpu_s: f64,
    /// Realizations whose image needed more than the slots' room (sized from the first slots'
    /// images) and went through slots of their own afterwards (sparse factor).
    pub deferred: u64,
    /// CPU time of the host's share, in seconds (sparse factor, Linux; 0 elsewhere): the
    /// workers' threads (each realization's Newton but its linear algebra: the line searches'
    /// evaluations; and, for a realization that took a slot after the first ones, its symbolic
    /// analysis and slot image) and the room pass's symbolic analyses, measured per thread
    /// ([`thread_cpu_ns`]), so waiting on the device is not in it.
    pub host_cpu_s: f64,
}

/// The CPU time the calling thread has run, in nanoseconds: Linux's
/// `/proc/thread-self/schedstat` (its first field); None where it cannot be read.
pub fn thread_cpu_ns() -> Option<u64> {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

impl std::ops::AddAssign for DeviceNewtonStats {
    /// The counts of two batches together.
    fn add_assign(&mut self, o: DeviceNewtonStats) {
        self.rounds += o.rounds;
        self.slot_rounds += o.slot_rounds;
        self.longest = self.longest.max(o.longest);
        self.requests += o.requests;
        self.factorizations += o.factorizations;
        self.failed_factorizations += o.failed_factorizations;
        self.assemblies += o.assemblies;
        self.solves += o.solves;
        self.evaluations += o.evaluations;
        self.deferred += o.deferred;
        self.server_cpu_s += o.server_cpu_s;
        self.host_cpu_s += o.host_cpu_s;
    }
}

/// Slots of a device Newton batch at most (each has a host thread).
const MAX_SLOTS: usize = 256;

/// [`relax_newton_on`] over `nets` through at most `gopts.slots` device slots (256 if none; as
/// many as the adapter's largest binding holds: two band buffers of the largest realization's
/// room per slot), each slot taking the next realization as its own finishes (in-flight
/// refill), when `gopts.factor` is the band; with the sparse factor (the default) the device's
/// copy of the CPU's factor does the linear algebra instead (`gpu::newton_sparse`). A device
/// failure keeps the results of the realizations that had finished and leaves the others `None`
/// with the error.
pub fn relax_newton_batches(
    gpu: &Gpu,
    nets: &[&Network],
    opts: &SolveOptions,
    gopts: &GpuOptions,
) -> BatchOutcome {
    if gopts.factor == DeviceFactor::Sparse {
        return super::newton_sparse::relax_newton_sparse(gpu, nets, opts, gopts).0;
    }
    let jobs = jobs_of(nets);
    let (bw, room_n) = band_room(&jobs);
    let per_slot = room_n.max(1) * (bw + 1) * 8;
    let fit = (gpu.batch_limits().max_binding_bytes as usize / per_slot).max(1);
    let slots = gopts
        .slots
        .unwrap_or(MAX_SLOTS)
        .clamp(1, MAX_SLOTS)
        .min(fit);
    refill(gpu, nets, &jobs, opts, slots, &|| gpu.failure()).0
}

/// The band room every slot of a batch of `jobs` gets: the largest half-bandwidth and the most
/// free DOFs among them.
fn band_room(jobs: &[(Terms<f64>, BandLayout)]) -> (usize, usize) {
    let bw = jobs.iter().map(|j| j.1.bw).max().unwrap_or(1);
    let room_n = jobs.iter().map(|j| j.1.n).max().unwrap_or(1);
    (bw, room_n)
}

/// Each network's solver arrays and row-ordered band layout, made once per network.
fn jobs_of(nets: &[&Network]) -> Vec<(Terms<f64>, BandLayout)> {
    nets.iter()
        .map(|n| {
            let t = Terms::<f64>::new(n);
            let l = BandLayout::new(&n.nodes, &t, BandOrdering::Rows);
            (t, l)
        })
        .collect()
}

/// Relaxes `nets` with Newton (`opts`, f64) on the device, all in one batch whose realizations
/// share one half-bandwidth (the largest of their row-ordered layouts). Returns each
/// realization's result and the batch's counts.
pub fn relax_newton_on(
    gpu: &Gpu,
    nets: &[&Network],
    opts: &SolveOptions,
) -> Result<(Vec<Relaxed<f64>>, DeviceNewtonStats), GpuError> {
    relax_newton_with(gpu, nets, opts, nets.len(), &|| gpu.failure())
}

/// [`relax_newton_on`] through `slots` slots (refilled as realizations finish), with the
/// device's failure report asked through `failure` (before every round; tests inject a failure
/// mid-protocol). A failure ends the batch with `Err`: its workers finish at once (their
/// requests get no answer) and no half-done result comes back.
pub fn relax_newton_with(
    gpu: &Gpu,
    nets: &[&Network],
    opts: &SolveOptions,
    slots: usize,
    failure: &(dyn Fn() -> Option<String> + Sync),
) -> Result<(Vec<Relaxed<f64>>, DeviceNewtonStats), GpuError> {
    let (out, stats) = refill(gpu, nets, &jobs_of(nets), opts, slots, failure);
    match out.error {
        Some(e) => Err(e),
        None => Ok((
            out.results
                .into_iter()
                .map(|x| x.expect("every realization ran"))
                .collect(),
            stats,
        )),
    }
}

/// `nets` with their arrays and layouts `jobs` ([`jobs_of`]) through `slots` device slots: the
/// first realizations start in them, and a slot whose realization finishes takes the next one
/// (its network image, band dimensions and a fresh host thread) before the next round. The
/// outcome's results are None for realizations the device failed before they finished; its
/// iterations are the server's rounds.
fn refill(
    gpu: &Gpu,
    nets: &[&Network],
    jobs: &[(Terms<f64>, BandLayout)],
    opts: &SolveOptions,
    slots: usize,
    failure: &(dyn Fn() -> Option<String> + Sync),
) -> (BatchOutcome, DeviceNewtonStats) {
    let n = nets.len();
    let mut out = BatchOutcome::empty(n);
    if n == 0 {
        return (out, DeviceNewtonStats::default());
    }
    // A device that fails while buffers are made panics inside wgpu: reported as lost.
    let run = guarded(failure, || {
        slotted(gpu, nets, jobs, opts, slots.clamp(1, n), failure, &mut out)
    });
    let stats = match run {
        Ok(st) => st,
        Err(e) => {
            out.error = Some(e);
            DeviceNewtonStats::default()
        }
    };
    out.iterations = stats.rounds;
    out.slot_iterations = stats.slot_rounds;
    (out, stats)
}

/// The body of [`refill`], writing each finished realization's result and requests into `out`.
fn slotted(
    gpu: &Gpu,
    nets: &[&Network],
    jobs: &[(Terms<f64>, BandLayout)],
    opts: &SolveOptions,
    n_slots: usize,
    failure: &(dyn Fn() -> Option<String> + Sync),
    out: &mut BatchOutcome,
) -> Result<DeviceNewtonStats, GpuError> {
    let BatchOutcome {
        results, passes, ..
    } = out;
    if !gpu.desc.f64 {
        return Err(GpuError::NoF64(gpu.desc.to_string()));
    }
    let n = nets.len();
    let (bw, room_n) = band_room(jobs);
    let layouts: Vec<BandLayout> = jobs.iter().map(|j| j.1.clone().widened(bw)).collect();
    let items: Vec<BatchItem<f64>> = nets
        .iter()
        .zip(jobs)
        .map(|(n, j)| BatchItem::of(n, &j.0))
        .collect();
    let room = Sizes::slot(&items);
    let mut b = pack_slots(&items, &room, (0..n_slots).collect());
    b.params = params_for(&b, METHOD_FIRE, 1, 1, gpu.wg);
    let state = init_state(&b, 1e-12);
    let kern = gpu.kernels::<f64>()?;
    let tuning = gpu.band_tuning(kern);
    let db = DeviceBatch::new(&gpu.device, &gpu.queue, kern, &b, b.params, &state);
    let mut plan_layouts: Vec<Option<&BandLayout>> = layouts[..n_slots].iter().map(Some).collect();
    plan_layouts.push(None);
    let plan = BandPlan::slotted(&b, &plan_layouts, room_n, tuning);
    let mut dev = DeviceBand::new(&db, plan);
    let (req_tx, req_rx) = channel::<(usize, Request)>();
    let mut ranges: Vec<Range> = b.ranges[..n_slots].to_vec();
    std::thread::scope(|sc| {
        // A host thread running realization m's Newton in slot s.
        let spawn = |s: usize, m: usize| {
            let (tx, rx) = channel();
            let lin = DeviceLinear {
                slot: s,
                layout: layouts[m].clone(),
                tx: req_tx.clone(),
                rx: Mutex::new(rx),
            };
            let (net, t) = (nets[m], &jobs[m].0);
            let h = sc.spawn(move || {
                let prep = Prepared::with_linear(t, opts, Arc::new(lin));
                relax_prepared(net, t, &prep, opts, Start::Reference, &mut |_, _| {})
            });
            (tx, h)
        };
        let mut handles: Vec<_> = (0..n).map(|_| None).collect();
        let mut rep_tx = Vec::new();
        for (s, h) in handles.iter_mut().enumerate().take(n_slots) {
            let (tx, handle) = spawn(s, s);
            rep_tx.push(tx);
            *h = Some(handle);
        }
        let mut occupant: Vec<usize> = (0..n_slots).collect();
        let mut finished = vec![false; n];
        let mut next = n_slots;
        // Slot s's realization has finished: it takes the next one, if any.
        let mut on_done =
            |s: usize, served: u64, dev: &mut DeviceBand<f64>, ranges: &mut [Range]| {
                finished[occupant[s]] = true;
                passes[occupant[s]] = served;
                if next == n {
                    return None;
                }
                let m = next;
                next += 1;
                let (at, inc_off) = slot_at(s, &room);
                let im = Image::new(&items[m], s as u32, at, inc_off, &room, n_slots as u32);
                db.load(s, &im, None, start_ctl(), start_scal(im.scale, 1e-12));
                let nodes = |r: Range| r.node_off as usize..(r.node_off + r.n_nodes) as usize;
                dev.set_slot(s, &layouts[m], nodes(ranges[s]), nodes(im.range), tuning);
                ranges[s] = im.range;
                occupant[s] = m;
                let (tx, h) = spawn(s, m);
                handles[m] = Some(h);
                Some(tx)
            };
        let stats = serve(
            failure,
            &db,
            &mut dev,
            &req_rx,
            &mut rep_tx,
            &mut ranges,
            &mut on_done,
        );
        // Dropping the replies unblocks any worker still waiting after a device failure.
        drop(rep_tx);
        for (m, h) in handles.into_iter().enumerate() {
            if let Some(h) = h {
                let r = h.join().expect("a Newton worker panicked");
                if finished[m] {
                    results[m] = Some(r);
                }
            }
        }
        stats
    })
}

/// The requests a finished realization made (its slot's count, reset for the next), noted in
/// the stats' longest.
pub(crate) fn take_served(served: &mut u64, st: &mut DeviceNewtonStats) -> u64 {
    st.longest = st.longest.max(*served);
    std::mem::take(served)
}

/// What the server calls when slot s's realization has finished: the reply channel of the
/// realization that takes the slot, or None when none is left.
type OnDone<'f, 'b, 'a> =
    dyn FnMut(usize, u64, &mut DeviceBand<'b, 'a, f64>, &mut [Range]) -> Option<Sender<Reply>> + 'f;

/// The server loop: rounds until every slot is done; slot s's realization has its nodes at
/// `ranges[s]` in the batch.
fn serve<'b, 'a>(
    failure: &dyn Fn() -> Option<String>,
    db: &DeviceBatch<f64>,
    dev: &mut DeviceBand<'b, 'a, f64>,
    req_rx: &Receiver<(usize, Request)>,
    rep_tx: &mut [Sender<Reply>],
    ranges: &mut [Range],
    on_done: &mut OnDone<'_, 'b, 'a>,
) -> Result<DeviceNewtonStats, GpuError> {
    let n = rep_tx.len();
    let mut live = n;
    let mut pending: Vec<Option<Request>> = (0..n).map(|_| None).collect();
    let mut served = vec![0u64; n];
    let mut waiting = 0;
    let mut ctl = vec![BandCtl::default(); dev.plan.info.len()];
    let mut scal = vec![BandScal::<f64>::default(); dev.plan.info.len()];
    let mut st = DeviceNewtonStats::default();
    while live > 0 {
        if waiting < live {
            let Ok((s, r)) = req_rx.recv() else { break };
            match r {
                Request::Done => {
                    match on_done(s, take_served(&mut served[s], &mut st), dev, ranges) {
                        Some(tx) => rep_tx[s] = tx,
                        None => live -= 1,
                    }
                }
                r => {
                    pending[s] = Some(r);
                    waiting += 1;
                }
            }
            continue;
        }
        // Every live realization waits: one round.
        let (mut any_a, mut any_f) = (false, false);
        let mut solve_slots = Vec::new();
        for (s, p) in pending.iter().enumerate() {
            ctl[s].op = 0;
            match p {
                Some(Request::Assemble(u, frac)) => {
                    db.write_u(ranges[s], u);
                    scal[s].frac = *frac;
                    ctl[s].op = BAND_OP_ASSEMBLE;
                    any_a = true;
                    st.assemblies += 1;
                }
                Some(Request::Factor(mu)) => {
                    scal[s].shift = *mu;
                    ctl[s].op = BAND_OP_FACTOR;
                    any_f = true;
                    st.factorizations += 1;
                }
                Some(Request::Solve(v)) => {
                    dev.write_vector(s, v);
                    ctl[s].op = BAND_OP_SOLVE;
                    solve_slots.push(s);
                    st.solves += 1;
                }
                _ => {}
            }
        }
        dev.write_scal(&scal);
        dev.write_ctl(&ctl);
        let mut ids = Vec::new();
        if any_a {
            ids.extend([KernelId::BandAssemble, KernelId::BandDiag]);
        }
        if any_f {
            ids.extend([KernelId::BandShift, KernelId::BandFactor]);
        }
        if !solve_slots.is_empty() {
            ids.push(KernelId::BandSolve);
        }
        dev.run(&ids);
        let (dscal, dctl, solved) = dev.read_round(&solve_slots)?;
        if let Some(f) = failure() {
            return Err(GpuError::Lost(f));
        }
        st.rounds += 1;
        st.slot_rounds += n as u64;
        let mut solved = solve_slots.iter().zip(solved);
        for (s, p) in pending.iter_mut().enumerate() {
            let reply = match p.take() {
                Some(Request::Assemble(..)) => Reply::Diag(dscal[s].diag),
                Some(Request::Factor(_)) => {
                    ctl[s].stat = dctl[s].stat;
                    if dctl[s].stat == 0 {
                        st.failed_factorizations += 1;
                    }
                    Reply::Factored(dctl[s].stat == 1)
                }
                Some(Request::Solve(_)) => {
                    let (_, x) = solved.next().expect("one solution per solve");
                    Reply::Solved(x)
                }
                _ => continue,
            };
            served[s] += 1;
            st.requests += 1;
            waiting -= 1;
            let _ = rep_tx[s].send(reply);
        }
    }
    Ok(st)
}
