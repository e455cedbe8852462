//! The GPU batched solver: many realizations relaxed at once by WGSL compute kernels.
//!
//! * [`adapter`] opens the device and decides whether a run uses it (`--backend`);
//! * [`batch`] packs realizations into flat struct-of-arrays buffers (split to respect the
//!   adapter's limits);
//! * `shaders/*.wgsl` hold one kernel each (shared declarations in `common.wgsl`, concatenated at
//!   pipeline creation with a prelude that sets `real` to f32 or f64);
//! * [`kernels`] holds a CPU twin of every kernel (same name, same arithmetic, same order);
//! * [`device`] creates the pipelines and runs the iteration loop in one of two [`Layout`]s;
//! * [`engine`] runs a queue of realizations through a fixed set of device slots, refilling each
//!   slot as its realization finishes (the default; [`GpuOptions::refill`]);
//! * [`hybrid`] is the accurate path: the device's loose FIRE/CG stage, polished by host Newton.
//!
//! FIRE 2.0 and nonlinear CG run the protocol's rest-length steps on the device: each
//! realization has its own step counter, and rest lengths are computed in-shader from len0,
//! rest_final and the step index. The host reads the per-realization mode flags back every
//! `check_every` iterations and refills finished slots, or stops when all are done. Only the `force:TOL` stop rule is
//! implemented on the device.
//!
//! ## Layouts, and the default
//! * [`Layout::MultiDispatch`]: per iteration, FIRE records 8 dispatches (reduce_forces,
//!   fire_control, fire_velocity, reduce_velocity, fire_position, bond_force, triplet_force,
//!   node_gather), CG 6; `check_every` iterations go into one command buffer. Finished
//!   realizations cost one early-exit test per thread.
//! * [`Layout::Persistent`]: one workgroup per realization runs `check_every` iterations in
//!   one dispatch (workgroup barriers between phases); a finished realization's workgroup
//!   leaves the loop at once.
//!
//! Measured on lavapipe (llvmpipe, Mesa 22.3.6, 2 shared cores, workgroup 16; relative cost
//! only), 16 mixed realizations (R2 = 6..8), `relax_batch_gpu` wall time (tests/gpu_solve.rs
//! `layout_timing`, flags read every K = 64 / 256 iterations):
//!
//! | method, precision | multi K=64 | multi K=256 | persistent K=64 | persistent K=256 | CPU |
//! |---|---|---|---|---|---|
//! | FIRE f32 | 6.85 s | 6.61 s | 5.99 s | 5.96 s | 0.35 s |
//! | CG f32   | 4.54 s | 4.21 s | 6.46 s | 4.89 s | 0.29 s |
//! | FIRE f64 | 10.9 s | 10.7 s | 15.1 s | 15.7 s | 0.77 s |
//!
//! Multi-dispatch wins two of three, by the larger margins, and is the default; a workgroup of
//! 64 was 10-25% slower than 16 on lavapipe (`FIBERNET_GPU_WG` overrides). Real GPUs have not
//! been measured.
//!
//! ## Precision and tolerances
//! Kernels against their twins (tests/gpu_kernels.rs): norm-wise 1e-6 (f32) and 1e-12 (f64);
//! whole relaxations against `solve::relax` (tests/gpu_solve.rs): see [`types::Tolerance`].

pub mod adapter;
pub mod band;
pub mod batch;
pub mod device;
pub mod engine;
pub mod hybrid;
pub mod kernels;
pub mod newton;
pub mod types;

use crate::model::energy::Terms;
use crate::model::network::Network;
use crate::model::observe::observe;
use crate::run::record::{Provenance, Record};
use crate::run::{run_cpu, Precision};
use crate::solve::{Method, Relaxed, SolveOptions, Status, StepStats, Stop};
use batch::{BatchItem, BatchLimits};
use device::{DeviceBatch, Kernels};
use std::time::Instant;
use types::{GpuReal, Params, METHOD_CG, METHOD_FIRE, MODE_DONE};

pub use adapter::{open_for_test, select, AdapterDesc, Backend, Gpu};

/// How the iterations are laid out on the device.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Layout {
    /// One dispatch per kernel per iteration, many iterations recorded per command buffer.
    MultiDispatch,
    /// One workgroup per realization looping `check_every` iterations inside one dispatch.
    Persistent,
}

impl Layout {
    pub fn name(self) -> &'static str {
        match self {
            Layout::MultiDispatch => "multi",
            Layout::Persistent => "persistent",
        }
    }
}

/// Options of the device solver.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GpuOptions {
    pub layout: Layout,
    /// Iterations between reads of the convergence flags.
    pub check_every: u32,
    /// At most this many realizations on the device at once (None: as many as the adapter's
    /// limits allow).
    pub slots: Option<usize>,
    /// In-flight refill ([`engine`]): a finished realization's slot takes the next one. Without
    /// it, the realizations run in sub-batches one after another, each waiting for its slowest.
    /// The hybrid always runs on refilled slots (pipelined per realization, [`hybrid`]).
    pub refill: bool,
}

impl Default for GpuOptions {
    /// Multi-dispatch layout (measured faster than the persistent one on lavapipe, see the
    /// module doc), flags read every 256 iterations, as many slots as fit, refill on.
    fn default() -> Self {
        GpuOptions {
            layout: Layout::MultiDispatch,
            check_every: 256,
            slots: None,
            refill: true,
        }
    }
}

#[derive(Debug, Clone, thiserror::Error)]
pub enum GpuError {
    #[error("no GPU adapter: {0}")]
    NoAdapter(String),
    #[error("the adapter {0} has no SHADER_F64 feature; use --precision f32 or --backend cpu")]
    NoF64(String),
    #[error("requesting a device failed: {0}")]
    RequestDevice(String),
    #[error("the adapter offers {0} storage buffers per shader stage; the kernels need 17 (10 for the batch, 7 for the band kernels of Newton)")]
    TooFewBuffers(u32),
    #[error("device lost or failed: {0}")]
    Lost(String),
    #[error("the GPU solver supports --method fire|cg with the force:TOL stop rule, and --method newton in f64")]
    Unsupported,
    /// The kernels are compiled with the default FIRE and CG parameters.
    #[error("{0}")]
    Params(String),
    #[error("{0}")]
    TooLarge(String),
}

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

fn status_of(code: u32) -> Status {
    match code {
        0 => Status::Converged,
        1 => Status::MaxIter,
        2 => Status::Diverged,
        _ => Status::Stalled,
    }
}

/// Whether `opts` asks for the GPU–CPU hybrid ([`hybrid`]): Newton after a loose FIRE/CG stage,
/// which the device runs.
pub fn is_hybrid(opts: &SolveOptions) -> bool {
    opts.method == Method::Newton && opts.presolve.is_some()
}

/// Whether `opts` asks for Newton on the device ([`newton`]): Newton without a loose stage.
pub fn is_device_newton(opts: &SolveOptions) -> bool {
    opts.method == Method::Newton && opts.presolve.is_none()
}

/// The method and stop rule the device runs for `opts`: the loose stage of the hybrid, else
/// `opts`' own.
fn device_stage(opts: &SolveOptions) -> (Method, Stop) {
    match opts.presolve {
        Some(p) if opts.method == Method::Newton => (p.method, p.stop),
        _ => (opts.method, opts.stop),
    }
}

/// The device code of a method: FIRE and CG run on the GPU, any other method does not.
pub(crate) fn method_code(method: Method) -> Option<u32> {
    // Matched by name so that methods added to the CPU solver need no change here.
    match method.name() {
        "fire" => Some(METHOD_FIRE),
        "cg" => Some(METHOD_CG),
        _ => None,
    }
}

/// Batch parameters for a device method code, iteration cap `max_iter`, `iters` iterations
/// per persistent dispatch and workgroup size `wg`.
pub fn params_for<T>(
    b: &batch::Batch<T>,
    method: u32,
    max_iter: usize,
    iters: u32,
    wg: u32,
) -> Params {
    Params {
        iters,
        method,
        wg,
        max_iter: max_iter.min(u32::MAX as usize) as u32,
        ..b.params
    }
}

/// Final results of a batch's members from its device state.
pub(crate) fn results_of<T: GpuReal>(
    b: &batch::Batch<T>,
    s: &kernels::State<T>,
) -> Vec<Option<Relaxed<f64>>> {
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
pub(crate) fn relaxed_of<T: GpuReal>(c: &types::Ctl, u: &[T], log: &[u32]) -> Relaxed<f64> {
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

/// Runs `f` on the device unless it has failed, turning a device failure noticed afterwards and a
/// panic inside wgpu (some calls on a lost device panic, e.g. creating a buffer) into
/// [`GpuError::Lost`]: the realizations then go back to the CPU.
pub(crate) fn guarded<R>(
    failure: &dyn Fn() -> Option<String>,
    f: impl FnOnce() -> Result<R, GpuError>,
) -> Result<R, GpuError> {
    if let Some(m) = failure() {
        return Err(GpuError::Lost(m));
    }
    let out = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).unwrap_or_else(|p| {
        let msg = p
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_else(|| "panic in the GPU driver layer".into());
        Err(GpuError::Lost(msg))
    });
    match (out, failure()) {
        (Ok(_), Some(m)) => Err(GpuError::Lost(m)),
        (out, _) => out,
    }
}

/// Device iterations a protocol step of `method` may take at `max_iter` minimiser iterations
/// (CG counts every line-search evaluation as a device iteration).
fn device_iterations_per_step(code: u32, max_iter: usize) -> u64 {
    if code == METHOD_FIRE {
        max_iter as u64 + 3
    } else {
        (max_iter as u64 + 2) * 34
    }
}

impl BatchOutcome {
    /// Nothing of `n` realizations relaxed yet.
    fn empty(n: usize) -> BatchOutcome {
        BatchOutcome {
            results: (0..n).map(|_| None).collect(),
            error: None,
            iterations: 0,
            slot_iterations: 0,
            passes: vec![0; n],
        }
    }

    /// Nothing of `n` realizations relaxed, because of `error`.
    fn failed(n: usize, error: GpuError) -> BatchOutcome {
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

/// The stop tolerance and method code the device runs for `opts` ([`device_stage`]: the loose
/// stage of the hybrid).
fn device_stage_code(opts: &SolveOptions) -> Result<(f64, u32), GpuError> {
    device_params(opts).map_err(GpuError::Params)?;
    match device_stage(opts) {
        (method, Stop::Force(t)) => Ok((t, method_code(method).ok_or(GpuError::Unsupported)?)),
        _ => Err(GpuError::Unsupported),
    }
}

/// Whether the device can run `opts`' minimiser parameters: its kernels are compiled with the
/// defaults (`device::shader_source`), so FIRE and CG must use those.
fn device_params(opts: &SolveOptions) -> Result<(), String> {
    let d = crate::solve::MinimizerParams::default();
    let (method, _) = device_stage(opts);
    let same = match method {
        Method::Fire => opts.params.fire == d.fire,
        Method::Cg => opts.params.cg == d.cg,
        Method::Newton => true,
    };
    if same {
        Ok(())
    } else {
        Err(format!(
            "the GPU kernels are compiled with the default {} parameters; these differ: run on the CPU",
            method.name()
        ))
    }
}

/// What the device runs for `opts` over `items`: [`device_stage_code`] and the sub-batches
/// `limits` and `gopts.slots` allow.
fn device_plan<T: crate::real::Real>(
    opts: &SolveOptions,
    items: &[BatchItem<T>],
    limits: &BatchLimits,
    gopts: &GpuOptions,
) -> Result<(f64, u32, Vec<Vec<usize>>), GpuError> {
    let (tol, code) = device_stage_code(opts)?;
    let cap = gopts.slots.unwrap_or(usize::MAX);
    let plan =
        batch::plan_capped(items, limits, cap).map_err(|e| GpuError::TooLarge(e.to_string()))?;
    Ok((tol, code, plan))
}

/// What one sub-batch returned: its device iterations and the realizations it finished, by index
/// into the caller's list, with the device iterations each was active in.
struct SubBatch {
    iterations: u64,
    done: Vec<(usize, Relaxed<f64>, u64)>,
}

/// Runs `run` on every sub-batch of `plan` in turn and gathers one outcome of `n`
/// realizations; at the first device error it stops, keeping what finished before.
fn run_sub_batches(
    n: usize,
    plan: Vec<Vec<usize>>,
    mut run: impl FnMut(Vec<usize>) -> Result<SubBatch, GpuError>,
) -> BatchOutcome {
    let mut out = BatchOutcome::empty(n);
    for members in plan {
        let resident = members.len() as u64;
        match run(members) {
            Ok(sub) => {
                out.iterations += sub.iterations;
                out.slot_iterations += sub.iterations * resident;
                for (i, r, passes) in sub.done {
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

/// Where device work runs: the device and queue, the pipelines of one precision, the limits that
/// size sub-batches and slots, and how to ask whether the device has failed ([`Gpu::failure`]
/// for an open adapter; tests hand in their own).
#[derive(Clone, Copy)]
pub struct DeviceCtx<'a> {
    pub device: &'a wgpu::Device,
    pub queue: &'a wgpu::Queue,
    pub kernels: &'a Kernels,
    pub limits: BatchLimits,
    pub failure: &'a dyn Fn() -> Option<String>,
}

impl<'a> DeviceCtx<'a> {
    /// Uploads `batch` with `params` and `state` to this device.
    pub fn batch<T: GpuReal>(
        &self,
        batch: &'a batch::Batch<T>,
        params: Params,
        state: &kernels::State<T>,
    ) -> DeviceBatch<'a, T> {
        DeviceBatch::new(self.device, self.queue, self.kernels, batch, params, state)
    }

    /// The same device with other limits (tests: forcing splits and fewer slots).
    pub fn with_limits(self, limits: BatchLimits) -> DeviceCtx<'a> {
        DeviceCtx { limits, ..self }
    }
}

/// Relaxes `items` on `on` in precision `T`: through refilled slots ([`engine`]) with
/// `gopts.refill`, else in sub-batches that respect the limits and `gopts.slots`, one after
/// another.
pub fn relax_items_on<T: GpuReal>(
    on: &DeviceCtx,
    items: &[BatchItem<T>],
    opts: &SolveOptions,
    gopts: &GpuOptions,
) -> BatchOutcome {
    // The hybrid's loose stage alone would come back unpolished: `hybrid::relax_hybrid_on`.
    if is_hybrid(opts) {
        return BatchOutcome::failed(items.len(), GpuError::Unsupported);
    }
    if gopts.refill {
        return engine::relax_refill_on(on, items, opts, gopts);
    }
    let planned = device_plan(opts, items, &on.limits, gopts);
    let (tol, code, plan) = match planned {
        Ok(p) => p,
        Err(e) => return BatchOutcome::failed(items.len(), e),
    };
    let k = gopts.check_every.max(1);
    run_sub_batches(items.len(), plan, |members| {
        let b = batch::pack_one(items, members);
        let steps_max = b.ranges.iter().map(|r| r.steps as u64).max().unwrap_or(1);
        let per_step = device_iterations_per_step(code, opts.max_iter);
        let max_chunks = (steps_max * per_step).div_ceil(k as u64) + 2;
        let state = kernels::init_state(&b, tol);
        let params = params_for(&b, code, opts.max_iter, k, on.kernels.wg);
        let (n, s) = guarded(on.failure, || {
            let db = on.batch(&b, params, &state);
            let n = db.relax(gopts.layout, k, max_chunks)?;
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
        Ok(SubBatch {
            iterations: n,
            done,
        })
    })
}

fn relax_in<T: GpuReal>(
    gpu: &Gpu,
    nets: &[&Network],
    opts: &SolveOptions,
    gopts: &GpuOptions,
) -> BatchOutcome {
    if is_device_newton(opts) {
        return if T::NEEDS_F64 {
            newton::relax_newton_batches(gpu, nets, opts, gopts)
        } else {
            BatchOutcome::failed(nets.len(), GpuError::Unsupported)
        };
    }
    let failure = || gpu.failure();
    let on = match gpu.ctx::<T>(&failure) {
        Ok(on) => on,
        Err(e) => return BatchOutcome::failed(nets.len(), e),
    };
    let terms: Vec<Terms<T>> = nets.iter().map(|n| Terms::<T>::new(n)).collect();
    let items: Vec<BatchItem<T>> = BatchItem::all(nets, &terms);
    let out = if is_hybrid(opts) {
        hybrid::relax_hybrid_on(&on, nets, &items, opts, gopts)
    } else {
        relax_items_on(&on, &items, opts, gopts)
    };
    if out.error.is_none() {
        if let Err(e) = gpu.check() {
            return BatchOutcome {
                iterations: out.iterations,
                slot_iterations: out.slot_iterations,
                ..BatchOutcome::failed(nets.len(), e)
            };
        }
    }
    out
}

/// Relaxes every network through its protocol on the GPU in `precision`. Results are in f64
/// (displacements) with per-step statistics, like [`crate::solve::relax`]; a realization the
/// device did not finish (device lost, unsupported option) is `None` and the error is set.
pub fn relax_batch_gpu(
    gpu: &Gpu,
    nets: &[&Network],
    opts: &SolveOptions,
    precision: Precision,
    gopts: &GpuOptions,
) -> BatchOutcome {
    match precision {
        Precision::F32 => relax_in::<f32>(gpu, nets, opts, gopts),
        Precision::F64 => relax_in::<f64>(gpu, nets, opts, gopts),
    }
}

/// Records of `jobs` relaxed on the GPU (backend "gpu", or "gpu+cpu" for the hybrid);
/// realizations the device could not finish are reported on stderr and rerun on the CPU (their
/// records say backend "cpu"). `wall_s` of a GPU record
/// is the batch's wall time divided by the number of realizations.
pub fn run_records(
    gpu: &Gpu,
    jobs: &[(Network, Provenance)],
    opts: &SolveOptions,
    precision: Precision,
    gopts: &GpuOptions,
) -> Vec<Record> {
    use rayon::prelude::*;
    let t0 = Instant::now();
    let nets: Vec<&Network> = jobs.iter().map(|(n, _)| n).collect();
    let out = relax_batch_gpu(gpu, &nets, opts, precision, gopts);
    let wall = t0.elapsed().as_secs_f64() / jobs.len().max(1) as f64;
    let missing = out.results.iter().filter(|r| r.is_none()).count();
    if out.slot_iterations > 0 {
        eprintln!(
            "fibernet: GPU {} device iterations, slots busy {:.1} % of them",
            out.iterations,
            100.0 * out.busy_iterations() as f64 / out.slot_iterations as f64
        );
    }
    if let Some(e) = &out.error {
        eprintln!("fibernet: GPU run failed: {e}; rerunning {missing} unfinished realization(s) on the CPU");
    }
    jobs.par_iter()
        .zip(out.results.par_iter())
        .map(|((net, prov), res)| match res {
            Some(rel) => {
                let mut p = prov.clone();
                // The hybrid's loose stage ran on the device, its Newton polish on the host.
                p.backend = if is_hybrid(opts) { "gpu+cpu" } else { "gpu" }.into();
                p.adapter = gpu.desc.name.clone();
                let terms = Terms::<f64>::new(net);
                let obs = observe(net, &terms, &rel.u);
                // The device Newton runs the CPU Newton's protocol, step control included;
                // FIRE, CG and the hybrid's host polish do not subdivide protocol steps.
                let done = SolveOptions {
                    step_control: opts.step_control && is_device_newton(opts),
                    ..*opts
                };
                let mut rec = Record::new(&p, net, &done, precision.name(), rel, &obs, wall);
                crate::run::finish_record(&mut rec, net, &terms, &rel.u);
                rec
            }
            None => {
                let mut p = prov.clone();
                p.backend = "cpu".into();
                p.adapter = "cpu".into();
                run_cpu(net, &p, opts, precision)
            }
        })
        .collect()
}
