//! `fibernet run`: one realization (or `--count` of them) to JSON records, on the CPU or the GPU.

use super::bad_input;
use super::scene::SceneArgs;
use anyhow::Result;
use clap::{Args, ValueEnum};
use fibernet::gpu::Backend;
use fibernet::model::netjson;
use fibernet::model::network::Network;
use fibernet::run::options::RunSettings;
use fibernet::run::record::Provenance;
use fibernet::run::{check_against_newton, record_cpu, Precision};
use fibernet::solve::{Method, SolveOptions};
use rayon::prelude::*;
use std::process::ExitCode;

#[derive(Args, Debug)]
pub(crate) struct RunArgs {
    #[command(flatten)]
    pub(crate) scene: SceneArgs,
    /// Relax this network file instead of building one from the scene options.
    #[arg(long)]
    pub(crate) network: Option<String>,
    /// Number of realizations: placement and annulus indices run over i = 0..count
    /// (placement = placement + i, annulus = annulus + i), in parallel.
    #[arg(long, default_value_t = 1)]
    pub(crate) count: usize,
    /// Minimiser: newton (exact sparse Hessian, the f64 reference and the fastest CPU method;
    /// f64 only, CPU only), cg (Polak–Ribière+ conjugate gradient) or fire (FIRE 2.0); the GPU
    /// backend runs cg and fire.
    #[arg(long, value_enum, default_value = "newton")]
    pub(crate) method: Method,
    /// Floating-point precision of the solve (observables are always evaluated in f64).
    #[arg(long, value_enum, default_value = "f64")]
    pub(crate) precision: Precision,
    /// Stop rule: force:TOL stops when the largest force on a free node is below TOL times the
    /// dipole force scale (default 1e-12 for f64 Newton, 1e-10 for f64 CG and FIRE, 2e-5 in f32);
    /// energy-rel:TOL stops on a relative
    /// energy change below TOL (the authors' rule, kept to measure its error).
    #[arg(long)]
    pub(crate) stop: Option<String>,
    /// Iteration cap per protocol step.
    #[arg(long, default_value_t = 2_000_000)]
    pub(crate) max_iter: usize,
    /// Newton: do not start each protocol step from the tangent predictor of the previous step's
    /// minimum (first-order continuation in the rest lengths, on by default: it follows the
    /// quasi-static branch and takes about a quarter of the iterations on W). Without it Newton
    /// starts each step from the previous step's minimum, as fibernet did before.
    #[arg(long)]
    pub(crate) no_predictor: bool,
    /// Newton: do not subdivide a protocol step whose solve shows that it was too big to follow
    /// the quasi-static branch (protocol step control, on by default; records list the
    /// sub-steps of each protocol step as `substeps`). Measured trade-off: on W the predictor
    /// alone runs 1.7x faster with all realizations on the branch (results/bench), but on the
    /// small varied networks of the branch suite it leaves the branch on 15 of 381 counted
    /// cases against the default's 2 (results/accuracy/branch.md).
    #[arg(long)]
    pub(crate) no_step_control: bool,
    /// Newton's factorisation on the CPU: node-block-auto (the default: the 2x2-block simplicial
    /// factor where it is sparse, faer's supernodal one where it is dense), node-block-simplicial,
    /// node-block-supernodal, node-block, auto, simplicial or supernodal. They give the same
    /// minimum; they round differently, so a record's own (its `factorization` field) reproduces
    /// it bit for bit.
    #[arg(long, value_name = "NAME")]
    pub(crate) factorization: Option<String>,
    /// The predictor is the default; the flag is accepted so that older commands still run.
    #[arg(long, hide = true)]
    pub(crate) predictor: bool,
    /// Newton: relax each protocol step first with FIRE or CG to a loose stop, then polish with
    /// Newton from there (the numerics of the GPU-CPU hybrid), e.g. fire:force:1e-4 or
    /// cg:force:1e-4 (results/accuracy/basins.md measures the loose tolerances).
    #[arg(long, value_name = "METHOD:STOP")]
    pub(crate) presolve: Option<String>,
    /// Also solve each realization with the f64 Newton reference (force tolerance 1e-12) and
    /// record the measured D_far error as `d_far_check` (this D_far minus Newton's).
    #[arg(long, value_enum)]
    pub(crate) check_against: Option<CheckArg>,
    /// Accuracy target of the records' verdict: a record is `usable` when it converged and its
    /// estimated D_far error (`d_far_err_est`) is at most this fraction of its D_far, in (0, 1].
    #[arg(long, default_value_t = fibernet::run::record::DEFAULT_ACCURACY)]
    pub(crate) accuracy: f64,
    /// Where to solve: auto (a hardware GPU adapter if there is one, named on stderr, else the
    /// CPU with a one-line notice; software adapters such as lavapipe count as none), gpu (any
    /// adapter, lavapipe included; exit code 2 with the reason if none can run the solve) or cpu.
    #[arg(long, value_enum, default_value = "auto")]
    pub(crate) backend: Backend,
    /// GPU layout: multi (one dispatch per kernel per iteration; measured faster on lavapipe)
    /// or persistent (one workgroup per realization looping inside one dispatch).
    #[arg(long, value_enum, default_value = "multi")]
    pub(crate) gpu_layout: GpuLayoutArg,
    /// GPU: at most N realizations on the device at once (default: as many as the adapter's
    /// buffer limits allow; Newton on the device 1,024, each with a host thread, and at most
    /// as many as its binding holds: 2,437 of W in 4 GiB). Each finished realization's slot
    /// takes the next one.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    pub(crate) gpu_slots: Option<u64>,
    /// GPU: run the realizations in sub-batches one after another, each waiting for its slowest,
    /// instead of refilling finished slots (for comparison; results are the same bit for bit).
    #[arg(long)]
    pub(crate) gpu_no_refill: bool,
    /// GPU Newton's factor (`results/gpu/README.md` models both). Both end in CPU Newton's
    /// minimum; records name it (`factorization`: device-sparse or device-band).
    #[arg(long, value_enum, default_value = "sparse")]
    pub(crate) gpu_factor: fibernet::gpu::DeviceFactor,
    /// Write the relaxed state (displacements and positions of every node, JSON; format in
    /// src/run/state.rs) to FILE: the final state, or every protocol step with --save-steps. One
    /// realization (--count 1), on the CPU.
    #[arg(long)]
    pub(crate) save_state: Option<String>,
    /// With --save-state: keep the state after every protocol step, not just the last.
    #[arg(long, requires = "save_state")]
    pub(crate) save_steps: bool,
    /// Start from the last state in FILE (written by --save-state for the same network): the
    /// protocol resumes at that state's step, so a converged final state costs zero iterations
    /// and gives the same record. One realization, on the CPU.
    #[arg(long)]
    pub(crate) start_from: Option<String>,
}

#[derive(ValueEnum, Clone, Copy, Debug)]
pub(crate) enum GpuLayoutArg {
    Persistent,
    Multi,
}

/// The GPU to run on, per `--backend`; `Err` is the exit code for `--backend gpu` failures.
pub(crate) fn select_gpu(
    backend: Backend,
    opts: &SolveOptions,
    precision: Precision,
) -> std::result::Result<Option<fibernet::gpu::Gpu>, ExitCode> {
    fibernet::gpu::select(backend, opts, precision)
        .map_err(|e| bad_input(format!("--backend gpu: {e}")))
}

#[derive(ValueEnum, Clone, Copy, Debug)]
pub(crate) enum CheckArg {
    Newton,
}

/// `run --save-state` / `--start-from`: one realization on the CPU.
pub(crate) fn cmd_run_state(
    a: &RunArgs,
    jobs: &[(Network, Provenance)],
    opts: &SolveOptions,
    precision: Precision,
) -> Result<ExitCode> {
    if jobs.len() != 1 {
        return Ok(bad_input(
            "--save-state and --start-from work on one realization: use --count 1",
        ));
    }
    if matches!(a.backend, Backend::Gpu) {
        return Ok(bad_input(
            "--backend gpu: --save-state and --start-from run on the CPU (use --backend cpu)",
        ));
    }
    let (net, prov) = &jobs[0];
    let start = match &a.start_from {
        None => None,
        Some(path) => {
            let text = match std::fs::read_to_string(path) {
                Ok(t) => t,
                Err(e) => return Ok(bad_input(format!("--start-from {path}: {e}"))),
            };
            match fibernet::run::state::from_json(&text, net) {
                Ok(s) => Some(s),
                Err(e) => return Ok(bad_input(format!("--start-from {path}: {e}"))),
            }
        }
    };
    let mut kept = Vec::new();
    let mut r =
        fibernet::run::run_cpu_from(net, prov, opts, precision, start.as_ref(), &mut |s, u| {
            if a.save_steps || s == net.steps {
                kept.push(fibernet::run::state::Saved {
                    step: s,
                    u: u.to_vec(),
                    prev: None,
                });
            }
        });
    if a.check_against.is_some() {
        check_against_newton(net, &mut r);
    }
    r.judge(a.accuracy);
    if let Some(path) = &a.save_state {
        let scene = prov
            .scene
            .as_ref()
            .map(|s| serde_json::to_value(fibernet::run::record::SceneEcho::from(s)))
            .transpose()?;
        let text = fibernet::run::state::to_json(net, scene.as_ref(), &kept);
        fibernet::io::write(std::path::Path::new(path), (text + "\n").as_bytes())?;
    }
    super::emit(&r.to_json());
    Ok(ExitCode::SUCCESS)
}

pub(crate) fn cmd_run(a: RunArgs) -> Result<ExitCode> {
    let scene = match a.scene.scene() {
        Ok(s) => s,
        Err(e) => return Ok(bad_input(e)),
    };
    let (opts, precision) = match solve_options(&a) {
        Ok(x) => x,
        Err(code) => return Ok(code),
    };
    let jobs = match jobs(&a, &scene) {
        Ok(j) => j,
        Err(code) => return Ok(code),
    };
    if a.save_state.is_some() || a.start_from.is_some() {
        return cmd_run_state(&a, &jobs, &opts, precision);
    }
    // The authors' bending gradient has no GPU version.
    let sign_error = jobs.iter().any(|(n, _)| n.rules.sign_error);
    let gpu = match a.backend {
        Backend::Gpu if sign_error => {
            return Ok(bad_input(
                "--backend gpu: rule sign-error runs on the CPU only (use --backend cpu)",
            ))
        }
        Backend::Auto if sign_error => None,
        b => match select_gpu(b, &opts, precision) {
            Ok(g) => g,
            Err(code) => return Ok(code),
        },
    };
    for r in records(&a, &jobs, &opts, precision, gpu.as_ref()) {
        super::emit(&r.to_string());
    }
    Ok(ExitCode::SUCCESS)
}

/// The settings of the flags ([`RunSettings`], shared with other front ends).
pub(crate) fn settings(a: &RunArgs) -> RunSettings {
    RunSettings {
        method: a.method,
        precision: a.precision,
        stop: a.stop.clone(),
        max_iter: a.max_iter,
        predictor: !a.no_predictor,
        step_control: !a.no_step_control,
        presolve: a.presolve.clone(),
        factorization: a.factorization.clone(),
        accuracy: a.accuracy,
    }
}

/// A refused setting as the command line names it: `--max-iter`, not `max_iter`.
fn flag_error(e: fibernet::error::Error) -> ExitCode {
    match e {
        fibernet::error::Error::Param {
            field,
            value,
            allowed,
        } => bad_input(format!(
            "invalid --{} {value}: {allowed}",
            field.replace('_', "-")
        )),
        e => bad_input(e),
    }
}

/// The solver settings and precision of the flags; Err: the exit code of a bad combination.
fn solve_options(a: &RunArgs) -> std::result::Result<(SolveOptions, Precision), ExitCode> {
    if a.predictor && a.no_predictor {
        return Err(bad_input(
            "--predictor and --no-predictor contradict each other",
        ));
    }
    settings(a).solve_options().map_err(flag_error)
}

/// The `--count` networks to relax with their provenance: the network file each time, or the
/// scene's realizations with placement and annulus indices counted up from the scene's.
fn jobs(
    a: &RunArgs,
    scene: &fibernet::model::scene::Scene,
) -> std::result::Result<Vec<(Network, Provenance)>, ExitCode> {
    if a.count == 0 {
        return Err(bad_input("invalid --count = 0: must be >= 1"));
    }
    let mut jobs = Vec::with_capacity(a.count);
    for i in 0..a.count as u64 {
        let (net, source) = match &a.network {
            Some(path) => {
                let text = match std::fs::read_to_string(path) {
                    Ok(t) => t,
                    Err(e) => return Err(bad_input(format!("{path}: {e}"))),
                };
                match netjson::from_json(&text) {
                    Ok(n) => (n, path.clone()),
                    Err(e) => return Err(bad_input(format!("{path}: {e}"))),
                }
            }
            None => {
                let mut s = scene.clone();
                s.placement += i;
                s.annulus += i;
                match Network::build(&s) {
                    Ok(n) => (n, "lattice".to_string()),
                    Err(e) => return Err(bad_input(e)),
                }
            }
        };
        let scene = a.network.is_none().then(|| {
            let mut s = scene.clone();
            s.placement += i;
            s.annulus += i;
            s
        });
        jobs.push((net, Provenance::cpu(&source, scene)));
    }
    Ok(jobs)
}

/// Relaxes the jobs (on `gpu` when there is one, else on the CPU's threads), checked against
/// Newton when asked; one JSON record line each, in order.
fn records(
    a: &RunArgs,
    jobs: &[(Network, Provenance)],
    opts: &SolveOptions,
    precision: Precision,
    gpu: Option<&fibernet::gpu::Gpu>,
) -> Vec<String> {
    if let Some(gpu) = gpu {
        let gopts = fibernet::gpu::GpuOptions {
            layout: match a.gpu_layout {
                GpuLayoutArg::Persistent => fibernet::gpu::Layout::Persistent,
                GpuLayoutArg::Multi => fibernet::gpu::Layout::MultiDispatch,
            },
            slots: a.gpu_slots.map(|n| n as usize),
            refill: !a.gpu_no_refill,
            factor: a.gpu_factor,
            ..Default::default()
        };
        let mut recs = fibernet::gpu::run_records(gpu, jobs, opts, precision, &gopts);
        if a.check_against.is_some() {
            recs.par_iter_mut()
                .zip(jobs.par_iter())
                .for_each(|(r, (net, _))| check_against_newton(net, r));
        }
        recs.iter_mut()
            .map(|r| {
                r.judge(a.accuracy);
                r.to_json()
            })
            .collect()
    } else {
        jobs.par_iter()
            .map(|(net, prov)| {
                record_cpu(
                    net,
                    prov,
                    opts,
                    precision,
                    a.check_against.is_some(),
                    a.accuracy,
                )
                .to_json()
            })
            .collect()
    }
}
