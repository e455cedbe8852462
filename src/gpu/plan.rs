//! What the device runs for a solve, checked once: [`DevicePlan::new`] turns `SolveOptions` and
//! a precision into a [`Program`] (FIRE/CG alone, the hybrid, or Newton on the band kernels), or
//! says why the device cannot run them. [`select`](super::select) asks it before opening an
//! adapter, and every driver takes its program, its stage (method code and force tolerance),
//! its batch parameters ([`DevicePlan::params`]) and its chunk budget ([`DevicePlan::chunks`])
//! from it.

use super::batch::Batch;
use super::types::{GpuReal, Params, METHOD_CG, METHOD_FIRE};
use super::GpuError;
use crate::run::Precision;
use crate::solve::{Method, MinimizerParams, SolveOptions, Stop};

/// The FIRE or CG iteration the device runs: its method code (`METHOD_FIRE`, `METHOD_CG`) and
/// its force tolerance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stage {
    pub code: u32,
    pub tol: f64,
}

/// What the device runs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Program {
    /// FIRE or CG to the solve's own tolerance ([`engine`](super::engine)).
    Minimizer(Stage),
    /// The hybrid ([`hybrid`](super::hybrid)): FIRE or CG to the loose stage's tolerance, every
    /// protocol step polished by host Newton.
    Hybrid(Stage),
    /// Newton with its linear algebra on the band kernels ([`newton`](super::newton)), in f64.
    Newton,
}

/// What the device runs for one solve: its program and the minimiser's iteration cap.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DevicePlan {
    pub program: Program,
    pub max_iter: usize,
}

/// Whether `opts` asks for the GPU–CPU hybrid ([`hybrid`](super::hybrid)): Newton after a loose
/// FIRE/CG stage, which the device runs.
pub fn is_hybrid(opts: &SolveOptions) -> bool {
    opts.method == Method::Newton && opts.presolve.is_some()
}

/// The precision of the device type `T`.
pub fn precision_of<T: GpuReal>() -> Precision {
    if T::NEEDS_F64 {
        Precision::F64
    } else {
        Precision::F32
    }
}

impl DevicePlan {
    /// The plan of `opts` in `precision`, or why the device cannot run it: FIRE and CG (alone or
    /// as the hybrid's loose stage) with the `force:TOL` stop rule and the default minimiser
    /// parameters (the kernels are compiled with them, `device::shader_source`); Newton without
    /// a loose stage in f64 with the `force:TOL` stop rule.
    pub fn new(opts: &SolveOptions, precision: Precision) -> Result<DevicePlan, GpuError> {
        let program = match (opts.method, opts.presolve) {
            (Method::Newton, Some(p)) => Program::Hybrid(stage(p.method, p.stop, opts)?),
            (Method::Newton, None) => {
                if precision != Precision::F64 {
                    return Err(unsupported("Newton runs on the GPU in f64 only"));
                }
                if !matches!(opts.stop, Stop::Force(_)) {
                    return Err(unsupported(
                        "the GPU Newton supports only the force:TOL stop rule",
                    ));
                }
                Program::Newton
            }
            (Method::Fire | Method::Cg, _) => {
                Program::Minimizer(stage(opts.method, opts.stop, opts)?)
            }
        };
        Ok(DevicePlan {
            program,
            max_iter: opts.max_iter,
        })
    }

    /// The record's `backend`: "gpu+cpu" for the hybrid (its loose stage ran on the device, its
    /// Newton polish on the host), else "gpu".
    pub fn backend(&self) -> &'static str {
        match self.program {
            Program::Hybrid(_) => "gpu+cpu",
            Program::Minimizer(_) | Program::Newton => "gpu",
        }
    }

    /// Whether the device subdivides protocol steps as `opts.step_control` asks: the device
    /// Newton runs the CPU Newton's protocol, step control included; FIRE, CG and the hybrid's
    /// host polish run whole protocol steps.
    pub fn step_control(&self, opts: &SolveOptions) -> bool {
        opts.step_control && self.program == Program::Newton
    }

    /// Batch parameters of `stage` for `b`: `iters` iterations per persistent dispatch and
    /// workgroup size `wg`.
    pub fn params<T>(&self, b: &Batch<T>, stage: Stage, iters: u32, wg: u32) -> Params {
        params_for(b, stage.code, self.max_iter, iters, wg)
    }

    /// Device iterations a protocol step of `stage` may take (CG counts every line-search
    /// evaluation as a device iteration).
    fn iterations_per_step(&self, stage: Stage) -> u64 {
        if stage.code == METHOD_FIRE {
            self.max_iter as u64 + 3
        } else {
            (self.max_iter as u64 + 2) * 34
        }
    }

    /// Chunks of `k` iterations a realization of `steps` protocol steps may take on the device:
    /// its iterations plus two chunks for the refill's hand-over, and in the hybrid two chunks
    /// more per step (the hand-over to the host and back). A safety net only: a realization at
    /// its iteration cap ends by itself.
    pub fn chunks(&self, steps: u64, k: u32) -> u64 {
        let k = k as u64;
        match self.program {
            Program::Minimizer(s) => (steps * self.iterations_per_step(s)).div_ceil(k) + 2,
            Program::Hybrid(s) => steps * (self.iterations_per_step(s).div_ceil(k) + 3) + 2,
            // The device Newton runs rounds, not chunks.
            Program::Newton => 0,
        }
    }

    /// The chunk budget of a queue of realizations of `steps` protocol steps through refilled
    /// slots: every realization one after another ([`DevicePlan::chunks`]), plus the refill
    /// delays.
    pub fn queue_chunks(&self, steps: impl Iterator<Item = u64>, k: u32) -> u64 {
        steps.map(|s| self.chunks(s, k)).sum::<u64>() + 2
    }
}

/// A `force:TOL` FIRE or CG stage with the parameters the kernels were compiled with.
fn stage(method: Method, stop: Stop, opts: &SolveOptions) -> Result<Stage, GpuError> {
    let d = MinimizerParams::default();
    let (code, same) = match method {
        Method::Fire => (METHOD_FIRE, opts.params.fire == d.fire),
        Method::Cg => (METHOD_CG, opts.params.cg == d.cg),
        Method::Newton => {
            return Err(unsupported(&format!(
                "method {} has no GPU version",
                method.name()
            )))
        }
    };
    let Stop::Force(tol) = stop else {
        return Err(unsupported(
            "the GPU solver supports only the force:TOL stop rule",
        ));
    };
    if !same {
        return Err(GpuError::Params(format!(
            "the GPU kernels are compiled with the default {} parameters; these differ: run on the CPU",
            method.name()
        )));
    }
    Ok(Stage { code, tol })
}

fn unsupported(why: &str) -> GpuError {
    GpuError::Unsupported(why.to_string())
}

/// Batch parameters for a device method code, iteration cap `max_iter`, `iters` iterations
/// per persistent dispatch and workgroup size `wg`.
pub fn params_for<T>(b: &Batch<T>, method: u32, max_iter: usize, iters: u32, wg: u32) -> Params {
    Params {
        iters,
        method,
        wg,
        max_iter: max_iter.min(u32::MAX as usize) as u32,
        ..b.params
    }
}
