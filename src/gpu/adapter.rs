//! The adapter: opening the device ([`Gpu::open`], with its limits and failure reports),
//! choosing whether a run uses it ([`select`], `--backend`), and the tests' way to require one
//! ([`open_for_test`]).

use super::batch::{Batch, BatchLimits};
use super::device::{DeviceBatch, Kernels};
use super::kernels::State;
use super::plan::{DevicePlan, Program};
use super::types::{self, GpuReal, Params};
use super::GpuError;
use crate::run::Precision;
use crate::solve::SolveOptions;
use std::sync::{Arc, Mutex, OnceLock};

/// The adapter, for records and the stderr banner.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct AdapterDesc {
    pub name: String,
    pub backend: String,
    pub driver: String,
    pub f64: bool,
    /// A software rasteriser on the CPU (lavapipe/llvmpipe, WARP): `--backend auto` skips it.
    pub software: bool,
}

impl std::fmt::Display for AdapterDesc {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(
            f,
            "{} (backend {}, driver {}, f64 {})",
            self.name,
            self.backend,
            self.driver,
            if self.f64 { "yes" } else { "no" }
        )
    }
}

/// An open device with its pipelines (built on first use, per precision).
pub struct Gpu {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub desc: AdapterDesc,
    pub limits: wgpu::Limits,
    /// Workgroup size of the kernels: `types::WG` on hardware, `types::WG_SOFTWARE` on
    /// software adapters; `FIBERNET_GPU_WG` (a power of two, 8..=256) overrides it.
    pub wg: u32,
    /// Most workgroup memory the band factorisation's panel takes (`band::PANEL_BYTES_MAX`;
    /// `FIBERNET_GPU_PANEL_KB`, 0..=64, overrides it, 0 choosing the column path).
    pub panel_bytes: u32,
    failure: Arc<Mutex<Option<String>>>,
    k32: OnceLock<Kernels>,
    k64: OnceLock<Kernels>,
    /// The sparse factor's kernels, by loop budget, compiled on first use.
    sparse: Mutex<Vec<(u32, Arc<super::sparse::SparseKernels>)>>,
}

impl Gpu {
    /// Opens the default adapter (honours WGPU_BACKEND and the other wgpu variables).
    pub fn open() -> Result<Gpu, GpuError> {
        let instance =
            wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::HighPerformance,
            ..Default::default()
        }))
        .map_err(|e| GpuError::NoAdapter(e.to_string()))?;
        let info = adapter.get_info();
        let f64 = adapter.features().contains(wgpu::Features::SHADER_F64);
        let desc = AdapterDesc {
            name: info.name.clone(),
            backend: info.backend.to_string(),
            driver: format!("{} {}", info.driver, info.driver_info)
                .trim()
                .to_string(),
            f64,
            software: info.device_type == wgpu::DeviceType::Cpu,
        };
        let limits = adapter.limits();
        if limits.max_storage_buffers_per_shader_stage < super::band::STORAGE_BUFFERS {
            return Err(GpuError::TooFewBuffers(
                limits.max_storage_buffers_per_shader_stage,
            ));
        }
        let features = if f64 {
            wgpu::Features::SHADER_F64
        } else {
            wgpu::Features::empty()
        };
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("fibernet"),
            required_features: features,
            required_limits: limits.clone(),
            ..Default::default()
        }))
        .map_err(|e| GpuError::RequestDevice(e.to_string()))?;
        Ok(Gpu::from_device(device, queue, desc, limits))
    }

    /// Wraps a device the caller created (tests hand in their own).
    pub(crate) fn from_device(
        device: wgpu::Device,
        queue: wgpu::Queue,
        desc: AdapterDesc,
        limits: wgpu::Limits,
    ) -> Gpu {
        let failure = Arc::new(Mutex::new(None));
        let f1 = failure.clone();
        device.set_device_lost_callback(move |reason, msg| {
            *f1.lock().unwrap() = Some(format!("device lost ({reason:?}): {msg}"));
        });
        let f2 = failure.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            let mut g = f2.lock().unwrap();
            if g.is_none() {
                *g = Some(format!("device error: {e}"));
            }
        }));
        let wg = std::env::var("FIBERNET_GPU_WG")
            .ok()
            .and_then(|v| v.parse::<u32>().ok())
            .filter(|w| w.is_power_of_two() && (8..=256).contains(w))
            .unwrap_or(if desc.software {
                types::WG_SOFTWARE
            } else {
                types::WG
            });
        let panel_bytes = std::env::var("FIBERNET_GPU_PANEL_KB")
            .ok()
            .and_then(|v| v.parse::<u32>().ok())
            .filter(|kb| *kb <= 64)
            .map_or(super::band::PANEL_BYTES_MAX, |kb| kb * 1024);
        Gpu {
            device,
            queue,
            desc,
            limits,
            wg,
            panel_bytes,
            failure,
            k32: OnceLock::new(),
            k64: OnceLock::new(),
            sparse: Mutex::new(Vec::new()),
        }
    }

    /// The sparse factor's kernels for the loop budget `budget`, compiled on the first call for
    /// that budget and shared by every batch after it.
    pub(crate) fn sparse_kernels(&self, budget: u32) -> Arc<super::sparse::SparseKernels> {
        let mut made = self.sparse.lock().unwrap_or_else(|e| e.into_inner());
        if let Some((_, k)) = made.iter().find(|(b, _)| *b == budget) {
            return k.clone();
        }
        let k = Arc::new(super::sparse::SparseKernels::compile(self, budget));
        made.push((budget, k.clone()));
        k
    }

    /// How many sets of the sparse factor's kernels this adapter has compiled (one per loop
    /// budget used).
    pub fn sparse_kernels_compiled(&self) -> usize {
        self.sparse.lock().map_or(0, |m| m.len())
    }

    /// The failure reported by the device, if any (device lost, validation error).
    pub fn failure(&self) -> Option<String> {
        self.failure.lock().unwrap().clone()
    }

    pub fn kernels<T: GpuReal>(&self) -> Result<&Kernels, GpuError> {
        if T::NEEDS_F64 {
            if !self.desc.f64 {
                return Err(GpuError::NoF64(self.desc.name.clone()));
            }
            Ok(self.k64.get_or_init(|| {
                Kernels::new::<f64>(
                    &self.device,
                    self.wg,
                    self.workgroup_bytes(),
                    self.panel_bytes,
                )
            }))
        } else {
            Ok(self.k32.get_or_init(|| {
                Kernels::new::<f32>(
                    &self.device,
                    self.wg,
                    self.workgroup_bytes(),
                    self.panel_bytes,
                )
            }))
        }
    }

    /// Workgroup memory of one workgroup on this device (bytes).
    pub fn workgroup_bytes(&self) -> u32 {
        self.limits.max_compute_workgroup_storage_size
    }

    /// How the band kernels of `kern` (this device's) size their work.
    pub fn band_tuning(&self, kern: &Kernels) -> super::band::BandTuning {
        super::band::BandTuning {
            wg: kern.wg,
            software: self.desc.software,
            panel_cap: kern.panel_cap,
        }
    }

    /// The device context of precision `T`'s pipelines, with `failure` as its failure report
    /// (normally `&|| gpu.failure()`).
    pub fn ctx<'a, T: GpuReal>(
        &'a self,
        failure: &'a dyn Fn() -> Option<String>,
    ) -> Result<DeviceCtx<'a>, GpuError> {
        Ok(DeviceCtx {
            device: &self.device,
            queue: &self.queue,
            kernels: self.kernels::<T>()?,
            limits: self.batch_limits(),
            failure,
        })
    }

    /// The limits sub-batches are sized by: the adapter's buffer and dispatch limits at the
    /// workgroup size its kernels run with.
    pub fn batch_limits(&self) -> BatchLimits {
        BatchLimits::from_wgpu(&self.limits, self.wg)
    }

    pub(super) fn check(&self) -> Result<(), GpuError> {
        match self.failure() {
            Some(m) => Err(GpuError::Lost(m)),
            None => Ok(()),
        }
    }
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
        batch: &'a Batch<T>,
        params: Params,
        state: &State<T>,
    ) -> DeviceBatch<'a, T> {
        DeviceBatch::new(self.device, self.queue, self.kernels, batch, params, state)
    }

    /// The same device with other limits (tests: forcing splits and fewer slots).
    pub fn with_limits(self, limits: BatchLimits) -> DeviceCtx<'a> {
        DeviceCtx { limits, ..self }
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

/// Opens the default GPU for a test. With `FIBERNET_REQUIRE_GPU=1` a missing adapter (or one
/// without f64 when `need_f64`) panics, so CI fails instead of skipping; otherwise it prints a
/// notice and returns `None`.
pub fn open_for_test(need_f64: bool) -> Option<Gpu> {
    let require = std::env::var("FIBERNET_REQUIRE_GPU").is_ok_and(|v| v == "1");
    match Gpu::open() {
        Ok(g) if need_f64 && !g.desc.f64 => {
            if require && std::env::var("FIBERNET_REQUIRE_F64").is_ok_and(|v| v == "1") {
                panic!("FIBERNET_REQUIRE_F64=1 but {} has no SHADER_F64", g.desc);
            }
            eprintln!("notice: {} has no SHADER_F64; f64 GPU test not run", g.desc);
            None
        }
        Ok(g) => Some(g),
        Err(e) => {
            if require {
                panic!("FIBERNET_REQUIRE_GPU=1 but no usable GPU adapter: {e}");
            }
            eprintln!("notice: no GPU adapter ({e}); GPU test not run");
            None
        }
    }
}

/// Where a run is asked to solve (the one enum for `--backend` and the scene field `backend`;
/// a record's `backend` says where it did: `cpu`, `gpu`, or `gpu+cpu` for the hybrid).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    /// A hardware GPU adapter if one can run the solve, else the CPU.
    Auto,
    /// Any GPU adapter (lavapipe included), or an error saying why not.
    Gpu,
    /// The CPU.
    Cpu,
}

/// The GPU a run should use, per `backend`: `Cpu` none; `Auto` a hardware adapter that can run
/// this solve, else none (with a one-line notice on stderr; software adapters such as lavapipe
/// count as none); `Gpu` any adapter that can run it, else `Err` with the reason.
pub fn select(
    backend: Backend,
    opts: &SolveOptions,
    precision: Precision,
) -> std::result::Result<Option<Gpu>, String> {
    let forced = match backend {
        Backend::Cpu => return Ok(None),
        Backend::Gpu => true,
        Backend::Auto => false,
    };
    match DevicePlan::new(opts, precision) {
        // Newton on the device has not been measured on hardware yet: `auto` keeps it on the CPU
        // until a measurement shows it pays (results/gpu/README.md).
        Ok(plan) if plan.program == Program::Newton && !forced => return Ok(None),
        Ok(_) => {}
        Err(_) if !forced => return Ok(None),
        Err(GpuError::Unsupported(why)) => return Err(why),
        Err(e) => return Err(e.to_string()),
    }
    let gpu = match Gpu::open() {
        Ok(g) => g,
        Err(e) if forced => return Err(e.to_string()),
        Err(e) => {
            eprintln!("fibernet: {e}; running on the CPU");
            return Ok(None);
        }
    };
    if precision == Precision::F64 && !gpu.desc.f64 {
        let e = GpuError::NoF64(gpu.desc.name.clone());
        if forced {
            return Err(e.to_string());
        }
        eprintln!("fibernet: {e}; running on the CPU");
        return Ok(None);
    }
    if !forced && gpu.desc.software {
        eprintln!(
            "fibernet: only a software adapter ({}) was found; running on the CPU (--backend gpu uses it)",
            gpu.desc
        );
        return Ok(None);
    }
    eprintln!("fibernet: using GPU {}", gpu.desc);
    Ok(Some(gpu))
}
