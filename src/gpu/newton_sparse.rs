//! Newton on the device with the sparse factor (`gpu::sparse`) instead of the band: the CPU
//! Newton's own iteration for every realization on a host thread, as in `gpu::newton`, with its
//! factorisations and solves done by the device's 2x2-block Cholesky for the whole batch at
//! once. Chosen with `FIBERNET_GPU_FACTOR=sparse` (the band is the default until hardware has
//! measured both; `benches/gpu-run.sh` runs both).
//!
//! Each realization's [`SparseLinear`] assembles its Hessian on its own host thread
//! (`Pattern::assemble`, the CPU Newton's assembly in the CPU's numbering) and hands the values
//! to the server with its next factorisation request; a server on the calling thread runs
//! rounds, as `gpu::newton`'s does: once every live realization has a request, it uploads the new
//! values, runs one factorisation submission for those that asked for one and one solve
//! submission for those that asked for a solve, and answers. The arithmetic of the factor is the
//! CPU's own (`solve::newton::block` is its twin), so device and CPU Newton take the same path to
//! round-off (`tests/gpu_sparse.rs`).
//!
//! The realizations run in batches of at most `--gpu-slots` (1,024 if not given, at most 4,096;
//! smaller where the factors would not fit the adapter's binding limit) one after another: a batch waits for its slowest realization (no in-flight refill yet). A device that
//! fails ends its batch at once, keeps the batches that had finished and leaves the rest to
//! `run_records`'s CPU rerun, as the band path does.

use super::adapter::{guarded, Gpu};
use super::newton::DeviceNewtonStats;
use super::outcome::BatchOutcome;
use super::sparse::SparseBatch;
use super::{GpuError, GpuOptions};
use crate::model::energy::Terms;
use crate::model::network::Network;
use crate::solve::newton::{Factorization, Linear, Pattern};
use crate::solve::{relax_prepared, Prepared, Relaxed, SolveOptions, Start};
use std::sync::mpsc::{channel, Receiver, Sender};
use std::sync::{Arc, Mutex};

/// Batches of at most this many realizations (each has a host thread): the kernel is
/// latency-bound, so its throughput grows with the realizations in flight
/// (`results/gpu/README.md`). A batch whose factors do not fit the adapter's binding limit is
/// split in halves until they do.
const MAX_BATCH: usize = 4096;

/// The batch's default size without `--gpu-slots`.
const DEFAULT_BATCH: usize = 1024;

/// What a realization asks the device for.
enum Request {
    /// Factorise H + shift I, with H's values when they changed since the last request.
    Factor(Option<Vec<f64>>, f64),
    /// Solve this vector with the last factor.
    Solve(Vec<f64>),
    /// The realization is finished.
    Done,
}

/// The device's answer.
enum Reply {
    Factored(bool),
    Solved(Vec<f64>),
}

/// One realization's handle on the device's sparse factor (`newton::Linear`).
pub struct SparseLinear {
    slot: usize,
    terms: Arc<Terms<f64>>,
    pattern: Arc<Pattern>,
    /// The last assembled values until they go to the device with the next factorisation
    /// request (empty then: later shifts of the same Hessian send none).
    values: Mutex<Vec<f64>>,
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
        self.pattern.dofs()
    }

    fn n(&self) -> usize {
        self.pattern.n()
    }

    fn assemble(&self, u: Vec<f64>, frac: f64) -> f64 {
        let rest = self.terms.rest_at_fraction(frac);
        let mut v = self.values.lock().expect("values lock");
        self.pattern.assemble(&self.terms, &rest, &u, &mut v);
        self.pattern.diag_scale(&v)
    }

    fn factor(&self, mu: f64) -> bool {
        let values = {
            let mut v = self.values.lock().expect("values lock");
            (!v.is_empty()).then(|| std::mem::take(&mut *v))
        };
        matches!(
            self.ask(Request::Factor(values, mu)),
            Some(Reply::Factored(true))
        )
    }

    fn solve(&self, rhs: &mut [f64]) {
        match self.ask(Request::Solve(rhs.to_vec())) {
            Some(Reply::Solved(x)) => rhs.copy_from_slice(&x),
            _ => rhs.iter_mut().for_each(|x| *x = f64::NAN),
        }
    }
}

/// Relaxes `nets` with Newton (`opts`, f64) on the device's sparse factor, in batches of at most
/// `gopts.slots` (1,024 if not given). A device failure keeps the results of the batches that had
/// finished and leaves the others `None` with the error.
pub fn relax_newton_sparse(
    gpu: &Gpu,
    nets: &[&Network],
    opts: &SolveOptions,
    gopts: &GpuOptions,
) -> (BatchOutcome, DeviceNewtonStats) {
    relax_newton_sparse_with(gpu, nets, opts, gopts, &|| gpu.failure())
}

/// [`relax_newton_sparse`] with the device's failure report asked through `failure` (before
/// every batch and after every round; tests inject a failure mid-protocol). A failure ends the
/// batch at once: its workers' requests go unanswered and they stop, and none of its results
/// comes back.
pub fn relax_newton_sparse_with(
    gpu: &Gpu,
    nets: &[&Network],
    opts: &SolveOptions,
    gopts: &GpuOptions,
    failure: &(dyn Fn() -> Option<String> + Sync),
) -> (BatchOutcome, DeviceNewtonStats) {
    let mut out = BatchOutcome::empty(nets.len());
    let mut total = DeviceNewtonStats::default();
    let size = gopts.slots.unwrap_or(DEFAULT_BATCH).clamp(1, MAX_BATCH);
    for (c, chunk) in nets.chunks(size).enumerate() {
        let run = guarded(failure, || batch(gpu, chunk, opts, failure));
        match run {
            Ok((results, st)) => {
                for (k, r) in results.into_iter().enumerate() {
                    out.results[c * size + k] = Some(r);
                }
                total += st;
            }
            Err(e) => {
                out.error = Some(e);
                break;
            }
        }
    }
    out.iterations = total.rounds;
    (out, total)
}

/// A realization's solver arrays and block pattern, shared by its worker and its `SparseLinear`.
type Job = (Arc<Terms<f64>>, Arc<Pattern>);

/// One batch: each network's arrays and pattern, made once, then [`fitted`].
fn batch(
    gpu: &Gpu,
    nets: &[&Network],
    opts: &SolveOptions,
    failure: &(dyn Fn() -> Option<String> + Sync),
) -> Result<(Vec<Relaxed<f64>>, DeviceNewtonStats), GpuError> {
    let jobs: Vec<Job> = nets
        .iter()
        .map(|n| {
            let t = Terms::<f64>::new(n);
            let p = Pattern::with_factorization(&t, Factorization::NodeBlockSimplicial);
            (Arc::new(t), Arc::new(p))
        })
        .collect();
    fitted(gpu, nets, &jobs, opts, failure)
}

/// [`run_batch`] on `nets` (with their `jobs`), split in halves until the factors fit the
/// adapter's binding limit.
fn fitted(
    gpu: &Gpu,
    nets: &[&Network],
    jobs: &[Job],
    opts: &SolveOptions,
    failure: &(dyn Fn() -> Option<String> + Sync),
) -> Result<(Vec<Relaxed<f64>>, DeviceNewtonStats), GpuError> {
    let bytes: u64 = jobs.iter().map(|j| SparseBatch::bytes_of(&j.1)).sum();
    if bytes > SparseBatch::binding_limit(gpu) && nets.len() > 1 {
        let h = nets.len() / 2;
        let (mut ra, mut sa) = fitted(gpu, &nets[..h], &jobs[..h], opts, failure)?;
        let (rb, sb) = fitted(gpu, &nets[h..], &jobs[h..], opts, failure)?;
        ra.extend(rb);
        sa += sb;
        return Ok((ra, sa));
    }
    run_batch(gpu, nets, jobs, opts, failure)
}

/// Every realization's Newton on its own host thread, the server on this one.
fn run_batch(
    gpu: &Gpu,
    nets: &[&Network],
    jobs: &[Job],
    opts: &SolveOptions,
    failure: &(dyn Fn() -> Option<String> + Sync),
) -> Result<(Vec<Relaxed<f64>>, DeviceNewtonStats), GpuError> {
    let pats: Vec<&Pattern> = jobs.iter().map(|j| j.1.as_ref()).collect();
    let mut dev = SparseBatch::new(gpu, &pats)?;
    let (req_tx, req_rx) = channel::<(usize, Request)>();
    std::thread::scope(|sc| {
        let mut rep_tx = Vec::new();
        let mut handles = Vec::new();
        for (s, (net, (t, p))) in nets.iter().zip(jobs).enumerate() {
            let (tx, rx) = channel();
            rep_tx.push(tx);
            let lin = SparseLinear {
                slot: s,
                terms: Arc::clone(t),
                pattern: p.clone(),
                values: Mutex::new(Vec::new()),
                tx: req_tx.clone(),
                rx: Mutex::new(rx),
            };
            handles.push(sc.spawn(move || {
                let prep = Prepared::with_linear(t, opts, Arc::new(lin));
                relax_prepared(net, t, &prep, opts, Start::Reference, &mut |_, _| {})
            }));
        }
        let stats = serve(failure, &mut dev, &req_rx, &rep_tx);
        // Dropping the replies unblocks any worker still waiting after a device failure.
        drop(rep_tx);
        let results: Vec<Relaxed<f64>> = handles
            .into_iter()
            .map(|h| h.join().expect("a Newton worker panicked"))
            .collect();
        stats.map(|st| (results, st))
    })
}

/// The server loop: rounds until every realization is done.
fn serve(
    failure: &dyn Fn() -> Option<String>,
    dev: &mut SparseBatch,
    req_rx: &Receiver<(usize, Request)>,
    rep_tx: &[Sender<Reply>],
) -> Result<DeviceNewtonStats, GpuError> {
    let n = rep_tx.len();
    let mut live = n;
    let mut pending: Vec<Option<Request>> = (0..n).map(|_| None).collect();
    let mut waiting = 0;
    let mut st = DeviceNewtonStats::default();
    while live > 0 {
        if waiting < live {
            let Ok((s, r)) = req_rx.recv() else { break };
            match r {
                Request::Done => live -= 1,
                r => {
                    pending[s] = Some(r);
                    waiting += 1;
                }
            }
            continue;
        }
        // Every live realization waits: one round.
        let mut shifts = vec![None; n];
        let mut rhs: Vec<Option<&[f64]>> = vec![None; n];
        for (s, p) in pending.iter().enumerate() {
            match p {
                Some(Request::Factor(values, mu)) => {
                    // Every assembly is followed by a factorisation request, which brings its
                    // values: these uploads count the assemblies.
                    if let Some(v) = values {
                        dev.set_values_of(s, v);
                        st.assemblies += 1;
                    }
                    shifts[s] = Some(*mu);
                    st.factorizations += 1;
                }
                Some(Request::Solve(v)) => {
                    rhs[s] = Some(v.as_slice());
                    st.solves += 1;
                }
                _ => {}
            }
        }
        let factored = if shifts.iter().any(Option::is_some) {
            dev.factor_some(&shifts)?
        } else {
            vec![None; n]
        };
        let solved = if rhs.iter().any(Option::is_some) {
            dev.solve_some(&rhs)?
        } else {
            vec![None; n]
        };
        if let Some(f) = failure() {
            return Err(GpuError::Lost(f));
        }
        st.rounds += 1;
        for (s, (f, x)) in factored.into_iter().zip(solved).enumerate() {
            let reply = match (f, x) {
                (Some(ok), _) => {
                    if !ok {
                        st.failed_factorizations += 1;
                    }
                    Reply::Factored(ok)
                }
                (None, Some(x)) => Reply::Solved(x),
                (None, None) => continue,
            };
            pending[s] = None;
            waiting -= 1;
            let _ = rep_tx[s].send(reply);
        }
    }
    Ok(st)
}
