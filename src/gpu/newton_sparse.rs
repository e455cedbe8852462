//! Newton on the device with the sparse factor (`gpu::sparse`), the device Newton's default
//! factor (`--gpu-factor sparse`; `band` runs `gpu::newton`'s band kernels): the CPU Newton's
//! own iteration for every realization on a host thread, its factorisations and solves done by
//! the device's 2x2-block Cholesky for the whole batch at once.
//!
//! Each realization's worker builds its solver arrays and block pattern, hands the pattern's
//! structure and the network's terms to the server (`Request::Load`) and runs its Newton. Its
//! [`SparseLinear`] keeps the state Newton assembles at (displacements and ramp fraction) and
//! hands it to the server with its next factorisation request, with the shift as a multiple of
//! the Hessian's diagonal scale; the server uploads the state and the device assembles the
//! Hessian there (`sparse_assemble`, the twin of the CPU's `Pattern::assemble`, computing the
//! diagonal scale too) before it factorises, in the same submission. What crosses the bus per
//! assembly is one displacement field (about 35 KB on W, against 0.44 MB of values), and the
//! host threads do only the line searches. A factorisation and the solve Newton makes with it
//! are one request (`Linear::factor_solve`): the device solves in the same submission when the
//! factor is positive definite, and where Newton asks (`Linear::factor_solve_eval`) it also
//! evaluates the trial point the solution makes (`sparse_eval`: the full step u + d, or the
//! curve's u + d + d2 at t = 1) and sends back its energy and forces with the solution, so
//! that most of the line searches' evaluations (about three in four on W) cost the host
//! nothing and no round of their own. Where the rest lengths' ramp fraction does not give the
//! host's rest lengths bit for bit, or under rule `sign-error`, the host evaluates itself.
//!
//! The server on the calling thread runs rounds, as `gpu::newton`'s does: once every live realization has a request, it runs one submission (the
//! assemblies, the factorisations, the solves) with one read-back, and answers. The arithmetic
//! is the CPU's own, so device and CPU Newton take the same path to round-off
//! (`tests/gpu_sparse.rs`, `tests/gpu_newton.rs`).
//!
//! The realizations go through at most `--gpu-slots` slots (1,024 if not given, at most 4,096,
//! fewer where the adapter's binding limit holds fewer), each slot with the room of the largest
//! of the first slots' images ([`SlotRoom`], from one symbolic pass over them, whose images
//! their workers take) and, where more realizations follow, a margin: a slot whose
//! realization finishes takes the next one before the next round (in-flight refill; the
//! newcomer's worker makes its image, and one that needs more room than the slots have waits
//! for slots of its own at the end), so each image is made once and the
//! device is not left waiting on a batch's slowest realization. `--gpu-no-refill` runs batches
//! of that many one after another instead (for comparison: the same results, bit for bit). The
//! stats count the slot-rounds the device had room for, so the occupancy is measured. A device
//! that fails ends the run at once, keeps the realizations that had finished and leaves the rest
//! to `run_records`'s CPU rerun, as the band path does.

use super::adapter::{guarded, Gpu};
use super::newton::{take_served, thread_cpu_ns, DeviceNewtonStats};
use super::outcome::BatchOutcome;
use super::sparse::{EvalAt, SlotImage, SlotRoom, SlotWriter, SparseBatch};
use super::{GpuError, GpuOptions};
use crate::model::energy::Terms;
use crate::model::network::Network;
use crate::solve::newton::{EvalBase, Evaluation, Factorization, Linear, Pattern};
use crate::solve::{relax_prepared, Prepared, Relaxed, SolveOptions, Start};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{channel, Receiver, Sender};
use std::sync::{Arc, Mutex};

/// Slots at most (each holds a host thread): the kernel is latency-bound, so its throughput
/// grows with the realizations in flight (`results/gpu/README.md`).
const MAX_SLOTS: usize = 4096;

/// Slots without `--gpu-slots`.
const DEFAULT_SLOTS: usize = 1024;

/// Room the slots get beyond the first slots' largest image where later realizations follow
/// (their images are made only when they take a slot): a fraction of each array's size.
const ROOM_MARGIN: f64 = 1.0 / 16.0;

/// What a realization asks the device for.
/// Its inputs (the state, the right-hand side, an evaluation's base) the realization's thread
/// has written to its slot itself ([`SlotWriter`]) before it asks.
enum Request {
    /// Put the realization's factor structure and terms into its slot: the first request of
    /// every realization, answered with the slot's writer.
    Load(Box<SlotImage>),
    /// Factorise H + shift h I (h the diagonal scale), first assembling H at the state when
    /// one was written since the last request (`true`).
    Factor(bool, f64),
    /// Solve the written right-hand side with the last factor.
    Solve,
    /// Factor as `Factor` does, then solve the written right-hand side with that factor if it
    /// is positive definite, and where asked evaluate the energy and forces at the state or the
    /// written base plus the solution, in the same submission.
    FactorSolve(bool, f64, Option<EvalAt>),
    /// The realization is finished.
    Done,
}

/// The device's answer.
enum Reply {
    Loaded(SlotWriter),
    Factored(bool),
    Solved(Vec<f64>),
    /// The verdict, and the solution (with the evaluation, where asked) where it was positive
    /// definite.
    FactorSolved(bool, Option<Vec<f64>>, Option<Evaluation>),
}

/// One realization's handle on the device's sparse factor (`newton::Linear`). Its shifts are
/// multiples of the Hessian's diagonal scale, which the device computes as it assembles
/// (`assemble` returns 1).
pub struct SparseLinear {
    slot: usize,
    /// The pattern's DOF numbering and free DOFs (the pattern itself is not kept).
    dofs: Vec<u32>,
    n: usize,
    /// Writes the realization's inputs to its slot from its own thread.
    writer: SlotWriter,
    /// Whether a state was written since the last factorisation request (later shifts of the
    /// same Hessian assemble nothing).
    state: Mutex<bool>,
    /// Whether the device evaluates trial points for this realization (its terms are the
    /// exact energy's: not under rule `sign-error`, nor the naive formulation).
    evaluates: bool,
    tx: Sender<(usize, Request)>,
    rx: Mutex<Receiver<Reply>>,
}

impl SparseLinear {
    /// The server's answer, or None once it has stopped (the device failed).
    fn ask(&self, r: Request) -> Option<Reply> {
        self.tx.send((self.slot, r)).ok()?;
        self.rx.lock().ok()?.recv().ok()
    }
}

impl Drop for SparseLinear {
    fn drop(&mut self) {
        let _ = self.tx.send((self.slot, Request::Done));
    }
}

impl Linear for SparseLinear {
    fn dofs(&self) -> &[u32] {
        &self.dofs
    }

    fn n(&self) -> usize {
        self.n
    }

    /// Keeps the state for the device to assemble at with the next factorisation; 1, because
    /// the shifts asked of [`SparseLinear::factor`] are then multiples of the scale the device
    /// computes.
    fn assemble(&self, u: Vec<f64>, frac: f64) -> f64 {
        self.writer.state(&u, frac);
        *self.state.lock().expect("state lock") = true;
        1.0
    }

    fn factor(&self, mu: f64) -> bool {
        let state = std::mem::take(&mut *self.state.lock().expect("state lock"));
        matches!(
            self.ask(Request::Factor(state, mu)),
            Some(Reply::Factored(true))
        )
    }

    fn solve(&self, rhs: &mut [f64]) {
        self.writer.rhs(rhs);
        match self.ask(Request::Solve) {
            Some(Reply::Solved(x)) => rhs.copy_from_slice(&x),
            _ => rhs.iter_mut().for_each(|x| *x = f64::NAN),
        }
    }

    /// One request: the device factorises and, if that succeeds, solves in the same
    /// submission, so a Newton step's linear algebra is one round, not two.
    fn factor_solve(&self, mu: f64, rhs: &mut [f64]) -> bool {
        self.factor_solve_at(mu, rhs, None).0
    }

    fn evaluates(&self) -> bool {
        self.evaluates
    }

    /// One request, as [`SparseLinear::factor_solve`], with the trial point's evaluation
    /// (`sparse_eval`) in the same submission.
    fn factor_solve_eval(
        &self,
        mu: f64,
        rhs: &mut [f64],
        at: EvalBase,
    ) -> (bool, Option<Evaluation>) {
        self.factor_solve_at(mu, rhs, self.evaluates.then_some(at))
    }
}

impl SparseLinear {
    /// The factorisation, solve and (with `at`) evaluation as one request.
    fn factor_solve_at(
        &self,
        mu: f64,
        rhs: &mut [f64],
        at: Option<EvalBase>,
    ) -> (bool, Option<Evaluation>) {
        let state = std::mem::take(&mut *self.state.lock().expect("state lock"));
        self.writer.rhs(rhs);
        let at = at.map(|at| self.writer.eval_base(&at));
        match self.ask(Request::FactorSolve(state, mu, at)) {
            Some(Reply::FactorSolved(true, Some(x), ev)) => {
                rhs.copy_from_slice(&x);
                (true, ev)
            }
            _ => (false, None),
        }
    }
}

/// Relaxes `nets` with Newton (`opts`, f64) on the device's sparse factor through at most
/// `gopts.slots` slots (1,024 if not given), refilled unless `gopts.refill` is off. A device
/// failure keeps the results of the realizations that had finished and leaves the others `None`
/// with the error.
pub fn relax_newton_sparse(
    gpu: &Gpu,
    nets: &[&Network],
    opts: &SolveOptions,
    gopts: &GpuOptions,
) -> (BatchOutcome, DeviceNewtonStats) {
    relax_newton_sparse_with(gpu, nets, opts, gopts, &|| gpu.failure())
}

/// [`relax_newton_sparse`] with the device's failure report asked through `failure` (before
/// the run and after every round; tests inject a failure mid-protocol). A failure ends the run
/// at once: the workers' requests go unanswered and they stop, and only the realizations that
/// had finished come back.
pub fn relax_newton_sparse_with(
    gpu: &Gpu,
    nets: &[&Network],
    opts: &SolveOptions,
    gopts: &GpuOptions,
    failure: &(dyn Fn() -> Option<String> + Sync),
) -> (BatchOutcome, DeviceNewtonStats) {
    let mut out = BatchOutcome::empty(nets.len());
    let mut total = DeviceNewtonStats::default();
    let size = gopts.slots.unwrap_or(DEFAULT_SLOTS).clamp(1, MAX_SLOTS);
    // Without refill: batches of `size`, each through as many slots as it has realizations.
    let chunk = if gopts.refill {
        nets.len().max(1)
    } else {
        size
    };
    for (c, part) in nets.chunks(chunk).enumerate() {
        let at = c * chunk;
        let run = guarded(failure, || {
            refilled(
                gpu,
                part,
                opts,
                size,
                failure,
                &mut out.results[at..at + part.len()],
                &mut out.passes[at..at + part.len()],
            )
        });
        match run {
            Ok(st) => total += st,
            Err(e) => {
                out.error = Some(e);
                break;
            }
        }
    }
    out.iterations = total.rounds;
    out.slot_iterations = total.slot_rounds;
    (out, total)
}

/// A realization's solver arrays, its pattern's DOF numbering and free DOFs (the pattern
/// itself is not kept: the device holds the structure), and its slot image (factor structure
/// and terms).
type Image = (Terms<f64>, Vec<u32>, usize, SlotImage);

/// [`Image`] of `net`.
fn image_of(net: &Network, wg: u32) -> Result<Image, GpuError> {
    let t = Terms::<f64>::new(net);
    let p = Pattern::with_factorization(&t, Factorization::NodeBlockSimplicial);
    let im = SlotImage::with_assembly(&p, &t, wg)?;
    Ok((t, p.dofs().to_vec(), p.n(), im))
}

/// The images of `nets` (one symbolic pass on all cores) and the room every slot needs for
/// them, the largest of theirs. Adds the pass's CPU time to `host_ns`.
fn room_of(
    gpu: &Gpu,
    nets: &[&Network],
    host_ns: &AtomicU64,
) -> Result<(SlotRoom, Vec<Image>), GpuError> {
    use rayon::prelude::*;
    let images: Vec<Image> = nets
        .par_iter()
        .map(|n| {
            let t0 = thread_cpu_ns();
            let im = image_of(n, gpu.wg);
            add_cpu_since(host_ns, t0);
            im
        })
        .collect::<Result<_, GpuError>>()?;
    let room = images
        .iter()
        .fold(SlotRoom::default(), |a, im| a.max(SlotRoom::of(&im.3)));
    Ok((room, images))
}

/// What a realization's worker gives back.
enum Ran {
    Relaxed(Relaxed<f64>),
    /// Its image needs more than the slots' room: it waits for a pass of its own.
    Deferred,
    /// The server stopped (the device failed).
    Stopped,
}

/// Adds the calling thread's CPU time since `t0` ([`thread_cpu_ns`]) to `total`.
fn add_cpu_since(total: &AtomicU64, t0: Option<u64>) {
    if let (Some(a), Some(b)) = (t0, thread_cpu_ns()) {
        total.fetch_add(b.saturating_sub(a), Ordering::Relaxed);
    }
}

/// `nets` through at most `max_slots` slots (fewer where the binding limit holds fewer), the
/// first realizations in them at the start and each slot taking the next as its own finishes.
/// Writes each finished realization's result into `results` and its device requests into
/// `passes`.
///
/// Each realization's image is made once: the first slots' by the room pass, which sizes the
/// slots from them (with [`ROOM_MARGIN`] more where later realizations follow), and each later
/// one's by its own worker when it takes a slot. A later realization whose image needs more
/// than the room waits, and the ones that waited go through slots of their own room once the
/// others are done.
fn refilled(
    gpu: &Gpu,
    nets: &[&Network],
    opts: &SolveOptions,
    max_slots: usize,
    failure: &(dyn Fn() -> Option<String> + Sync),
    results: &mut [Option<Relaxed<f64>>],
    passes: &mut [u64],
) -> Result<DeviceNewtonStats, GpuError> {
    let n = nets.len();
    if n == 0 {
        return Ok(DeviceNewtonStats::default());
    }
    let host_ns = AtomicU64::new(0);
    let first = max_slots.min(n);
    let (room, mut kept) = room_of(gpu, &nets[..first], &host_ns)?;
    let room = if first < n {
        room.grown(ROOM_MARGIN)
    } else {
        room
    };
    // At least one slot: where even one does not fit, `SparseBatch::slots` says so.
    let fit = (gpu.batch_limits().max_binding_bytes / room.bytes().max(1)) as usize;
    let n_slots = first.min(fit.max(1));
    kept.truncate(n_slots);
    let mut dev = SparseBatch::slots(gpu, room, n_slots, None)?;
    let (req_tx, req_rx) = channel::<(usize, Request)>();
    let wg = gpu.wg;
    let stats = std::thread::scope(|sc| {
        // A host thread running realization m's Newton in slot s, from the image `room_of`
        // kept for it, if any.
        let spawn = |s: usize, m: usize, image: Option<Image>| {
            let (tx, rx) = channel();
            let req_tx = req_tx.clone();
            let net = nets[m];
            let host_ns = &host_ns;
            let h = sc.spawn(move || {
                let t0 = thread_cpu_ns();
                // The block pattern always has its image.
                let (t, dofs, n, im) =
                    image.unwrap_or_else(|| image_of(net, wg).expect("a block pattern's image"));
                if !SlotRoom::of(&im).fits(room) {
                    add_cpu_since(host_ns, t0);
                    let _ = req_tx.send((s, Request::Done));
                    return Ran::Deferred;
                }
                if req_tx.send((s, Request::Load(Box::new(im)))).is_err() {
                    return Ran::Stopped;
                }
                let Ok(Reply::Loaded(writer)) = rx.recv() else {
                    return Ran::Stopped;
                };
                let lin = SparseLinear {
                    slot: s,
                    dofs,
                    n,
                    writer,
                    state: Mutex::new(false),
                    evaluates: !t.sign_error && !t.naive,
                    tx: req_tx,
                    rx: Mutex::new(rx),
                };
                let prep = Prepared::with_linear(&t, opts, Arc::new(lin));
                let r = relax_prepared(net, &t, &prep, opts, Start::Reference, &mut |_, _| {});
                add_cpu_since(host_ns, t0);
                Ran::Relaxed(r)
            });
            (tx, h)
        };
        let mut handles: Vec<_> = (0..n).map(|_| None).collect();
        let mut rep_tx = Vec::new();
        for ((s, h), image) in handles.iter_mut().enumerate().zip(kept) {
            let (tx, handle) = spawn(s, s, Some(image));
            rep_tx.push(tx);
            *h = Some(handle);
        }
        let mut occupant: Vec<usize> = (0..n_slots).collect();
        let mut finished = vec![false; n];
        let mut next = n_slots;
        // Slot s's realization has finished: the slot takes the next one, if any.
        let mut on_done = |s: usize, served: u64| {
            finished[occupant[s]] = true;
            passes[occupant[s]] = served;
            if next == n {
                return None;
            }
            let (tx, h) = spawn(s, next, None);
            handles[next] = Some(h);
            occupant[s] = next;
            next += 1;
            Some(tx)
        };
        let t_serve = thread_cpu_ns();
        let stats = serve(failure, &mut dev, &req_rx, &mut rep_tx, &mut on_done).map(|mut st| {
            if let (Some(a), Some(b)) = (t_serve, thread_cpu_ns()) {
                st.server_cpu_s = b.saturating_sub(a) as f64 * 1e-9;
            }
            st
        });
        // Dropping the replies unblocks any worker still waiting after a device failure.
        drop(rep_tx);
        let mut deferred = Vec::new();
        for (m, h) in handles.into_iter().enumerate() {
            if let Some(h) = h {
                match h.join().expect("a Newton worker panicked") {
                    Ran::Relaxed(r) if finished[m] => results[m] = Some(r),
                    Ran::Deferred => deferred.push(m),
                    _ => {}
                }
            }
        }
        stats.map(|st| (st, deferred))
    });
    let (mut st, deferred) = stats?;
    st.host_cpu_s = host_ns.load(Ordering::Relaxed) as f64 * 1e-9;
    if !deferred.is_empty() {
        // The realizations that needed more room, through slots of their own room.
        let rest: Vec<&Network> = deferred.iter().map(|&m| nets[m]).collect();
        let (mut res, mut pas) = (vec![None; rest.len()], vec![0; rest.len()]);
        let more = refilled(gpu, &rest, opts, max_slots, failure, &mut res, &mut pas);
        for ((&m, r), p) in deferred.iter().zip(res).zip(pas) {
            results[m] = r;
            passes[m] = p;
        }
        st += more?;
        st.deferred += deferred.len() as u64;
    }
    Ok(st)
}

/// The server loop: rounds until every slot is done. `on_done(s, served)` is called when slot
/// s's realization has finished, with the requests the device served it: the reply channel of
/// the realization that takes the slot, or None when none is left.
fn serve(
    failure: &dyn Fn() -> Option<String>,
    dev: &mut SparseBatch,
    req_rx: &Receiver<(usize, Request)>,
    rep_tx: &mut [Sender<Reply>],
    on_done: &mut dyn FnMut(usize, u64) -> Option<Sender<Reply>>,
) -> Result<DeviceNewtonStats, GpuError> {
    let n = rep_tx.len();
    let mut live = n;
    let mut pending: Vec<Option<Request>> = (0..n).map(|_| None).collect();
    let mut served = vec![0u64; n];
    let mut waiting = 0;
    let mut st = DeviceNewtonStats::default();
    while live > 0 {
        if waiting < live {
            let Ok((s, r)) = req_rx.recv() else { break };
            match r {
                Request::Load(im) => {
                    dev.load(s, &im);
                    let _ = rep_tx[s].send(Reply::Loaded(dev.writer(s)));
                }
                Request::Done => match on_done(s, take_served(&mut served[s], &mut st)) {
                    Some(tx) => rep_tx[s] = tx,
                    None => live -= 1,
                },
                r => {
                    pending[s] = Some(r);
                    waiting += 1;
                }
            }
            continue;
        }
        // Every live realization waits: one round, one submission.
        let mut shifts = vec![None; n];
        let mut solve = vec![false; n];
        let mut evals: Vec<Option<EvalAt>> = vec![None; n];
        for (s, p) in pending.iter().enumerate() {
            let (state, mu, v) = match p {
                Some(Request::Factor(state, mu)) => (*state, Some(*mu), false),
                Some(Request::Solve) => (false, None, true),
                Some(Request::FactorSolve(state, mu, at)) => {
                    evals[s] = *at;
                    (*state, Some(*mu), true)
                }
                _ => continue,
            };
            // Every assembly is followed by a factorisation request, which says its state was
            // written: these count the assemblies.
            if state {
                dev.mark_state(s);
                st.assemblies += 1;
            }
            shifts[s] = mu;
            solve[s] = v;
        }
        let round = dev.round_written(&shifts, &solve, &evals, true)?;
        if let Some(f) = failure() {
            return Err(GpuError::Lost(f));
        }
        st.rounds += 1;
        st.slot_rounds += n as u64;
        let answers = round.verdicts.into_iter().zip(round.solved);
        for (s, ((f, x), ev)) in answers.zip(round.evaluated).enumerate() {
            let both = matches!(pending[s], Some(Request::FactorSolve(..)));
            st.factorizations += u64::from(f.is_some());
            st.failed_factorizations += u64::from(f == Some(false));
            st.solves += u64::from(x.is_some());
            st.evaluations += u64::from(ev.is_some());
            let reply = match (f, x) {
                (Some(ok), x) if both => Reply::FactorSolved(ok, x, ev),
                (Some(ok), _) => Reply::Factored(ok),
                (None, Some(x)) => Reply::Solved(x),
                (None, None) => continue,
            };
            pending[s] = None;
            served[s] += 1;
            st.requests += 1;
            waiting -= 1;
            let _ = rep_tx[s].send(reply);
        }
    }
    Ok(st)
}
