//! The GPU batched solver: many realizations relaxed at once by WGSL compute kernels.
//!
//! The flow of a run: [`records::run_records`] plans the solve once ([`plan::DevicePlan`]: what
//! the device runs, or why it cannot), hands the batch to the plan's driver ([`engine`],
//! [`hybrid`] or [`newton`]) and writes the records from the [`outcome::BatchOutcome`], rerunning
//! on the CPU what the device did not finish. This module holds only the module declarations,
//! the public option and error types, and the re-exports.
//!
//! * [`adapter`] opens the device and decides whether a run uses it (`--backend`); its
//!   [`DeviceCtx`] is where device work runs;
//! * [`plan`] checks once what the device can run, with the batch parameters and chunk budget;
//! * [`batch`] packs realizations into flat struct-of-arrays buffers (split to respect the
//!   adapter's limits);
//! * `shaders/*.wgsl` hold one kernel each (shared declarations in `common.wgsl`, concatenated at
//!   pipeline creation with a prelude that sets `real` to f32 or f64);
//! * [`kernels`] holds a CPU twin of every kernel (same name, same arithmetic, same order);
//! * [`device`] creates the pipelines and runs the iteration loop in one of two [`Layout`]s;
//! * [`engine`] runs FIRE or CG: a queue of realizations through a fixed set of device slots,
//!   refilling each slot as its realization finishes (the default; [`GpuOptions::refill`]), or
//!   sub-batches one after another;
//! * [`slots`] is the one slot loop the engine's refill and the hybrid run, each as a policy;
//! * [`hybrid`] is the accurate path: the device's loose FIRE/CG stage, polished by host Newton;
//! * [`newton_sparse`] is Newton on the device: host threads running the CPU Newton, a server
//!   running their linear algebra on the device's copy of the CPU's sparse factor ([`sparse`])
//!   in rounds; [`newton`] is the same on the band kernels ([`band`]), and both go through
//!   refilled slots ([`DeviceFactor`] picks);
//! * [`outcome`] is what a batch returns and how a device state becomes a result;
//! * [`records`] is the top: [`run_records`] and the CPU fallback.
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
pub mod newton_sparse;
pub mod outcome;
pub mod plan;
pub mod records;
pub mod slots;
pub mod sparse;
pub mod types;

pub use adapter::{open_for_test, select, AdapterDesc, Backend, DeviceCtx, Gpu};
pub use engine::relax_items_on;
pub use outcome::BatchOutcome;
pub use plan::{is_hybrid, params_for, DevicePlan, Program};
pub use records::{relax_batch_gpu, run_records};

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
    /// limits allow; for Newton on the device 1,024, `newton_sparse::DEFAULT_SLOTS`).
    pub slots: Option<usize>,
    /// In-flight refill ([`engine`]): a finished realization's slot takes the next one. Without
    /// it, the realizations run in sub-batches one after another, each waiting for its slowest.
    /// The hybrid always runs on refilled slots (pipelined per realization, [`hybrid`]).
    pub refill: bool,
    /// The device Newton's factor.
    pub factor: DeviceFactor,
}

/// The factor the device Newton runs on (`--gpu-factor`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum DeviceFactor {
    /// The CPU Newton's own 2x2-block sparse Cholesky, each realization with its own
    /// fill-reducing pattern, the Hessian assembled on the device (gpu::sparse): the default,
    /// because on a W network the band does 50 times its arithmetic
    #[default]
    Sparse,
    /// A band Cholesky in lattice-row order, the Hessian assembled on the device (gpu::band)
    Band,
}

impl DeviceFactor {
    /// The name records give as their `factorization` (`device-sparse`, `device-band`).
    pub fn record_name(self) -> &'static str {
        match self {
            DeviceFactor::Sparse => "device-sparse",
            DeviceFactor::Band => "device-band",
        }
    }
}

impl Default for GpuOptions {
    /// Multi-dispatch layout (measured faster than the persistent one on lavapipe, see the
    /// module doc), flags read every 256 iterations, as many slots as fit, refill on, the
    /// device Newton on the sparse factor.
    fn default() -> Self {
        GpuOptions {
            layout: Layout::MultiDispatch,
            check_every: 256,
            slots: None,
            refill: true,
            factor: DeviceFactor::default(),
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
    /// What the device cannot run, and why ([`plan::DevicePlan::new`]).
    #[error("{0} (the GPU solver supports --method fire|cg with the force:TOL stop rule, and --method newton in f64)")]
    Unsupported(String),
    /// The kernels are compiled with the default FIRE and CG parameters.
    #[error("{0}")]
    Params(String),
    #[error("{0}")]
    TooLarge(String),
}
