//! Newton on the device: the CPU Newton's own iteration (line search, curved step, creep gate,
//! tangent predictor, step control: `solve::newton`, unchanged) for every realization of a
//! batch, with its linear algebra — Hessian assembly, the shifted factorisations of the
//! Levenberg–Marquardt ladder and the solves, nearly all of Newton's arithmetic — done by the
//! band kernels for the whole batch at once (`gpu::band`).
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

use super::band::{BandCtl, BandPlan, BandScal, DeviceBand};
use super::batch::{pack_one, BatchItem};
use super::device::DeviceBatch;
use super::kernels::init_state;
use super::types::{BAND_OP_ASSEMBLE, BAND_OP_FACTOR, BAND_OP_SOLVE, METHOD_FIRE};
use super::{params_for, Gpu, GpuError};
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
    fn layout(&self) -> &BandLayout {
        &self.layout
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
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DeviceNewtonStats {
    /// Server rounds (submissions).
    pub rounds: u64,
    /// Factorisation requests, and those that failed (not positive definite).
    pub factorizations: u64,
    pub failed_factorizations: u64,
    /// Assembly requests (one per Newton iteration and per predictor or correction).
    pub assemblies: u64,
    pub solves: u64,
}

/// Realizations per device Newton batch at most (each has a host thread).
const MAX_BATCH: usize = 256;

/// [`relax_newton_on`] over `nets` in consecutive batches that fit the adapter's largest
/// binding (two band buffers of n (bw + 1) values per realization) and `gopts.slots`; a batch
/// that fails leaves its realizations `None` with the error, and the later ones are not run.
pub fn relax_newton_batches(
    gpu: &Gpu,
    nets: &[&Network],
    opts: &SolveOptions,
    gopts: &super::GpuOptions,
) -> super::BatchOutcome {
    let mut out = super::BatchOutcome::empty(nets.len());
    let limit = gpu.batch_limits().max_binding_bytes as usize;
    let cap = gopts.slots.unwrap_or(MAX_BATCH).clamp(1, MAX_BATCH);
    let mut at = 0;
    let jobs = jobs_of(nets);
    while at < nets.len() {
        // Grow the batch while its band buffers fit one binding.
        let (mut end, mut bw_max, mut n_sum) = (at, 1usize, 0usize);
        while end < nets.len() && end - at < cap {
            let l = &jobs[end].1;
            let (bw2, n2) = (bw_max.max(l.bw), n_sum + l.n);
            if end > at && n2 * (bw2 + 1) * 8 > limit {
                break;
            }
            (bw_max, n_sum, end) = (bw2, n2, end + 1);
        }
        let failure = || gpu.failure();
        let run = super::guarded(&failure, || {
            batch(gpu, &nets[at..end], &jobs[at..end], opts, &failure)
        });
        match run {
            Ok((rel, st)) => {
                out.iterations += st.rounds;
                for (k, r) in rel.into_iter().enumerate() {
                    out.results[at + k] = Some(r);
                }
            }
            Err(e) => {
                out.error = Some(e);
                return out;
            }
        }
        at = end;
    }
    out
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
    relax_newton_with(gpu, nets, opts, &|| gpu.failure())
}

/// [`relax_newton_on`] with the device's failure report asked through `failure` (before every
/// round; tests inject a failure mid-protocol). A failure ends the batch with `Err`: its
/// workers finish at once (their requests get no answer) and no half-done result comes back.
pub fn relax_newton_with(
    gpu: &Gpu,
    nets: &[&Network],
    opts: &SolveOptions,
    failure: &(dyn Fn() -> Option<String> + Sync),
) -> Result<(Vec<Relaxed<f64>>, DeviceNewtonStats), GpuError> {
    // A device that fails while buffers are made panics inside wgpu: reported as lost.
    super::guarded(failure, || batch(gpu, nets, &jobs_of(nets), opts, failure))
}

/// One batch: `nets` with their arrays and layouts `jobs` ([`jobs_of`]).
fn batch(
    gpu: &Gpu,
    nets: &[&Network],
    jobs: &[(Terms<f64>, BandLayout)],
    opts: &SolveOptions,
    failure: &(dyn Fn() -> Option<String> + Sync),
) -> Result<(Vec<Relaxed<f64>>, DeviceNewtonStats), GpuError> {
    if !gpu.desc.f64 {
        return Err(GpuError::NoF64(gpu.desc.to_string()));
    }
    let bw = jobs.iter().map(|j| j.1.bw).max().unwrap_or(1);
    let layouts: Vec<BandLayout> = jobs.iter().map(|j| j.1.clone().widened(bw)).collect();
    let items: Vec<BatchItem<f64>> = nets
        .iter()
        .zip(jobs)
        .map(|(n, j)| BatchItem::of(n, &j.0))
        .collect();
    let mut b = pack_one(&items, (0..nets.len()).collect());
    b.params = params_for(&b, METHOD_FIRE, 1, 1, gpu.wg);
    let state = init_state(&b, 1e-12);
    let kern = gpu.kernels::<f64>()?;
    let db = DeviceBatch::new(&gpu.device, &gpu.queue, kern, &b, b.params, &state);
    let plan = BandPlan::new(
        &b,
        &layouts.iter().map(Some).collect::<Vec<_>>(),
        gpu.band_tuning(kern),
    );
    let dev = DeviceBand::new(&db, plan);
    let (req_tx, req_rx) = channel::<(usize, Request)>();
    let mut rep_tx = Vec::new();
    let mut linears = Vec::new();
    for (slot, l) in layouts.into_iter().enumerate() {
        let (tx, rx) = channel();
        rep_tx.push(tx);
        linears.push(DeviceLinear {
            slot,
            layout: l,
            tx: req_tx.clone(),
            rx: Mutex::new(rx),
        });
    }
    drop(req_tx);
    std::thread::scope(|sc| {
        let workers: Vec<_> = linears
            .into_iter()
            .zip(nets.iter().zip(jobs))
            .map(|(lin, (net, (t, _)))| {
                sc.spawn(move || {
                    let prep = Prepared::with_linear(t, opts, Arc::new(lin));
                    relax_prepared(net, t, &prep, opts, Start::Reference, &mut |_, _| {})
                })
            })
            .collect();
        let stats = serve(failure, &db, &dev, &req_rx, &rep_tx);
        // Dropping the replies unblocks any worker still waiting after a device failure.
        drop(rep_tx);
        drop(req_rx);
        let results: Vec<Relaxed<f64>> = workers
            .into_iter()
            .map(|w| w.join().expect("a Newton worker panicked"))
            .collect();
        stats.map(|s| (results, s))
    })
}

/// The server loop: rounds until every realization is done.
fn serve(
    failure: &dyn Fn() -> Option<String>,
    db: &DeviceBatch<f64>,
    dev: &DeviceBand<f64>,
    req_rx: &Receiver<(usize, Request)>,
    rep_tx: &[Sender<Reply>],
) -> Result<DeviceNewtonStats, GpuError> {
    let n = rep_tx.len();
    let mut live = n;
    let mut pending: Vec<Option<Request>> = (0..n).map(|_| None).collect();
    let mut waiting = 0;
    let mut ctl = vec![BandCtl::default(); dev.plan.info.len()];
    let mut scal = vec![BandScal::<f64>::default(); dev.plan.info.len()];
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
        let (mut any_a, mut any_f) = (false, false);
        let mut solve_slots = Vec::new();
        for (s, p) in pending.iter().enumerate() {
            ctl[s].op = 0;
            match p {
                Some(Request::Assemble(u, frac)) => {
                    db.write_u(s, u);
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
        let mut names = Vec::new();
        if any_a {
            names.extend(["band_assemble", "band_diag"]);
        }
        if any_f {
            names.extend(["band_shift", "band_factor"]);
        }
        if !solve_slots.is_empty() {
            names.push("band_solve");
        }
        dev.run(&names);
        let (dscal, dctl, solved) = dev.read_round(&solve_slots)?;
        if let Some(f) = failure() {
            return Err(GpuError::Lost(f));
        }
        st.rounds += 1;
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
            waiting -= 1;
            let _ = rep_tx[s].send(reply);
        }
    }
    Ok(st)
}
