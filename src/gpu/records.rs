//! The top of the GPU flow: [`run_records`] plans the solve once ([`DevicePlan::new`]), hands the
//! batch to the program's driver ([`relax_batch_gpu`]: [`engine`](super::engine) for FIRE and
//! CG, [`hybrid`](super::hybrid), [`newton`](super::newton)) and writes the records, rerunning on
//! the CPU what the device did not finish.

use super::adapter::Gpu;
use super::batch::BatchItem;
use super::outcome::BatchOutcome;
use super::plan::{DevicePlan, Program};
use super::types::GpuReal;
use super::{engine, hybrid, newton, GpuError, GpuOptions};
use crate::model::energy::Terms;
use crate::model::network::Network;
use crate::model::observe::observe;
use crate::run::record::{Provenance, Record};
use crate::run::{run_cpu, Precision};
use crate::solve::{Relaxed, SolveOptions};
use std::time::Instant;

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
    let plan = DevicePlan::new(opts, precision);
    let out = match &plan {
        Ok(plan) => relax_planned(gpu, &nets, plan, opts, precision, gopts),
        Err(e) => BatchOutcome::failed(nets.len(), e.clone()),
    };
    let wall = t0.elapsed().as_secs_f64() / jobs.len().max(1) as f64;
    let missing = out.results.iter().filter(|r| r.is_none()).count();
    if out.slot_iterations > 0 {
        let newton = matches!(&plan, Ok(p) if p.program == Program::Newton);
        eprintln!(
            "fibernet: GPU {} {}, slots busy {:.1} % of them",
            out.iterations,
            if newton {
                "Newton rounds (one request per busy slot)"
            } else {
                "device iterations"
            },
            100.0 * out.busy_iterations() as f64 / out.slot_iterations as f64
        );
    }
    if let Some(e) = &out.error {
        eprintln!("fibernet: GPU run failed: {e}; rerunning {missing} unfinished realization(s) on the CPU");
    }
    jobs.par_iter()
        .zip(out.results.par_iter())
        .map(|((net, prov), res)| match (res, &plan) {
            (Some(rel), Ok(plan)) => {
                gpu_record(gpu, plan, gopts, net, prov, opts, precision, rel, wall)
            }
            _ => cpu_record(net, prov, opts, precision),
        })
        .collect()
}

/// The record of `net`'s result `rel` on the device under `plan`.
#[allow(clippy::too_many_arguments)]
fn gpu_record(
    gpu: &Gpu,
    plan: &DevicePlan,
    gopts: &GpuOptions,
    net: &Network,
    prov: &Provenance,
    opts: &SolveOptions,
    precision: Precision,
    rel: &Relaxed<f64>,
    wall: f64,
) -> Record {
    let mut p = prov.clone();
    p.backend = plan.backend().into();
    p.adapter = gpu.desc.name.clone();
    p.factorization = (plan.program == Program::Newton).then(|| gopts.factor.record_name().into());
    let terms = Terms::<f64>::new(net);
    let obs = observe(net, &terms, &rel.u);
    let done = SolveOptions {
        step_control: plan.step_control(opts),
        ..*opts
    };
    let mut rec = Record::new(&p, net, &done, precision.name(), rel, &obs, wall);
    crate::run::finish_record(&mut rec, net, &terms, &rel.u);
    rec
}

/// The CPU fallback: `net` relaxed on the CPU, its record saying so.
fn cpu_record(
    net: &Network,
    prov: &Provenance,
    opts: &SolveOptions,
    precision: Precision,
) -> Record {
    let mut p = prov.clone();
    p.backend = "cpu".into();
    p.adapter = "cpu".into();
    run_cpu(net, &p, opts, precision)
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
    match DevicePlan::new(opts, precision) {
        Ok(plan) => relax_planned(gpu, nets, &plan, opts, precision, gopts),
        Err(e) => BatchOutcome::failed(nets.len(), e),
    }
}

/// [`relax_batch_gpu`] under `plan` (made from `opts` and `precision`).
fn relax_planned(
    gpu: &Gpu,
    nets: &[&Network],
    plan: &DevicePlan,
    opts: &SolveOptions,
    precision: Precision,
    gopts: &GpuOptions,
) -> BatchOutcome {
    match (plan.program, precision) {
        // The plan holds Newton to f64.
        (Program::Newton, _) => newton::relax_newton_batches(gpu, nets, opts, gopts),
        (_, Precision::F32) => relax_in::<f32>(gpu, nets, plan, opts, gopts),
        (_, Precision::F64) => relax_in::<f64>(gpu, nets, plan, opts, gopts),
    }
}

/// The FIRE/CG programs of `plan` (alone or as the hybrid's loose stage) in precision `T`.
fn relax_in<T: GpuReal>(
    gpu: &Gpu,
    nets: &[&Network],
    plan: &DevicePlan,
    opts: &SolveOptions,
    gopts: &GpuOptions,
) -> BatchOutcome {
    let failure = || gpu.failure();
    let on = match gpu.ctx::<T>(&failure) {
        Ok(on) => on,
        Err(e) => return BatchOutcome::failed(nets.len(), e),
    };
    let terms: Vec<Terms<T>> = nets.iter().map(|n| Terms::<T>::new(n)).collect();
    let items: Vec<BatchItem<T>> = BatchItem::all(nets, &terms);
    let out = match plan.program {
        Program::Minimizer(stage) => engine::relax_stage_on(&on, &items, plan, stage, gopts),
        Program::Hybrid(stage) => {
            hybrid::relax_planned_on(&on, nets, &items, plan, stage, opts, gopts)
        }
        Program::Newton => BatchOutcome::failed(
            nets.len(),
            GpuError::Unsupported("Newton runs through gpu::newton".into()),
        ),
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
