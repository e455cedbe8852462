//! `fibernet bench`: speed against error, and the GPU session plan.

use super::bad_input;
use anyhow::Result;
use clap::Args;
use fibernet::solve::{Method, Stop};
use std::process::ExitCode;

/// Speed against error: throughput and D_far error of every solver setting.
///
/// For each backend x method (FIRE, CG, Newton) x precision x force tolerance, and the
/// conventional approach (CG stopped on a relative energy change of 1e-7), measures
/// realizations per second and the D_far error against an f64 Newton reference of the same
/// networks; also the cost against system size. Writes speed-vs-error.json/.csv,
/// pareto-*.svg/png and README.md into --out.
#[derive(Args, Debug)]
pub(crate) struct BenchArgs {
    /// Small workload (R2 = 10, 4 realizations, 2 repeats) that finishes in a few minutes on 2
    /// cores; without it the paper's workload W (R2 = 25, N_d = 20) and its variants run.
    #[arg(long)]
    pub(crate) quick: bool,
    /// Output directory (default: results/bench for the full plan, results/bench/quick with
    /// --quick, results/bench/gpu-session with --gpu-session).
    #[arg(long)]
    pub(crate) out: Option<String>,
    /// Which backends to measure: cpu, gpu or both (gpu settings need an adapter; a software
    /// adapter is used only when asked for explicitly with gpu).
    #[arg(long, default_value = "both")]
    pub(crate) backends: String,
    /// Measure nothing: redraw the plot and README.md from --out/speed-vs-error.json.
    #[arg(long)]
    pub(crate) replot: bool,
    /// Peak memory bandwidth of the GPU in GB/s, for the roofline column of the batch-size
    /// study (default: known for H100, H200, A100, L40S by adapter name, else not shown).
    #[arg(long)]
    pub(crate) peak_gbs: Option<f64>,
    /// The short plan for a borrowed GPU machine, at most 6 minutes: W on the GPU with the hybrid
    /// and f64 FIRE/CG at two tolerances, the machine's own CPU Newton (all cores) and the
    /// conventional approach for the ratios, errors against the quasi-static Newton reference,
    /// batch sizes 256, 1024 and 4096; see benches/gpu-run.sh.
    #[arg(long, conflicts_with = "quick")]
    pub(crate) gpu_session: bool,
    /// With --gpu-session: R2 = 10 networks, 4 realizations, batches up to 64 (a software
    /// adapter runs the kit end to end in a few minutes).
    #[arg(long, requires = "gpu_session")]
    pub(crate) small: bool,
    /// Seconds one warm-up realization of a CG or FIRE setting may take before that setting, and
    /// the tighter tolerances of its series, are left out of the plan (listed in the report as not
    /// timed). Default: 10 with --quick, 60 for the full plan, no limit with --gpu-session.
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    pub(crate) warmup_budget: Option<f64>,
    /// Only these workloads of the plan (repeatable; e.g. --workload W).
    #[arg(long)]
    pub(crate) workload: Vec<String>,
    /// Only the Newton settings and the conventional rule (no CG/FIRE ladders, no size, thread
    /// or batch scaling): the speed-up at a stated error in minutes.
    #[arg(long)]
    pub(crate) newton_only: bool,
}

pub(crate) fn cmd_bench(mut a: BenchArgs) -> Result<ExitCode> {
    let out = a.out.take().unwrap_or_else(|| {
        if a.quick {
            "results/bench/quick".into()
        } else if a.gpu_session {
            "results/bench/gpu-session".into()
        } else {
            "results/bench".into()
        }
    });
    if let Some(b) = a.warmup_budget {
        if !(b.is_finite() && b > 0.0) {
            return Ok(bad_input(format!(
                "invalid --warmup-budget {b}: allowed is a positive number of seconds"
            )));
        }
    }
    if a.replot {
        let dir = std::path::Path::new(&out);
        let rep = fibernet::tools::bench::read_report(dir)?;
        fibernet::tools::bench::write_report(&rep, dir)?;
        return Ok(ExitCode::SUCCESS);
    }
    let (cpu, want_gpu, forced) = match a.backends.as_str() {
        "cpu" => (true, false, false),
        "gpu" => (false, true, true),
        "both" => (true, true, false),
        other => {
            return Ok(bad_input(format!(
                "invalid --backends {other:?}: allowed are cpu, gpu, both"
            )))
        }
    };
    let gpu = if want_gpu {
        match fibernet::gpu::Gpu::open() {
            Ok(g) if forced || !g.desc.software => {
                eprintln!("fibernet: using GPU {}", g.desc);
                Some(g)
            }
            Ok(g) => {
                eprintln!(
                    "fibernet: only a software adapter ({}); GPU settings skipped",
                    g.desc
                );
                None
            }
            Err(e) if forced => return Ok(bad_input(format!("--backends gpu: {e}"))),
            Err(e) => {
                eprintln!("fibernet: {e}; GPU settings skipped");
                None
            }
        }
    } else {
        None
    };
    let f64_ok = gpu.as_ref().is_some_and(|g| g.desc.f64);
    let mut plan = if a.gpu_session {
        fibernet::tools::bench::gpu_session_plan(f64_ok, a.small)
    } else {
        fibernet::tools::bench::plan(a.quick, cpu, gpu.is_some(), f64_ok)
    };
    plan.peak_gbs = a.peak_gbs;
    if !a.workload.is_empty() {
        let known: Vec<String> = plan.workloads.iter().map(|w| w.name.clone()).collect();
        if let Some(bad) = a.workload.iter().find(|w| !known.contains(w)) {
            return Ok(bad_input(format!(
                "invalid --workload {bad:?}: this plan has {}",
                known.join(", ")
            )));
        }
        plan.workloads.retain(|w| a.workload.contains(&w.name));
    }
    if a.newton_only {
        plan.settings
            .retain(|s| s.method == Method::Newton || matches!(s.stop, Stop::EnergyRel(_)));
        plan.scaling_r2.clear();
        plan.batch_sizes.clear();
        plan.thread_scaling = false;
    }
    if let Some(b) = a.warmup_budget {
        plan.warmup_budget_s = Some(b);
    }
    // A killed run keeps what it measured: the report is rewritten after every measurement.
    plan.checkpoint = Some(std::path::PathBuf::from(&out));
    let filters: String = a
        .workload
        .iter()
        .map(|w| format!(" --workload {w}"))
        .chain(a.newton_only.then(|| " --newton-only".to_string()))
        .collect();
    let command = format!(
        "fibernet bench{}{filters} --backends {} --out {}",
        if a.quick {
            " --quick"
        } else if a.gpu_session && a.small {
            " --gpu-session --small"
        } else if a.gpu_session {
            " --gpu-session"
        } else {
            ""
        },
        a.backends,
        out
    ) + &a
        .warmup_budget
        .map_or(String::new(), |b| format!(" --warmup-budget {b}"));
    let rep = fibernet::tools::bench::run_plan(&plan, gpu.as_ref(), &command)?;
    fibernet::tools::bench::write_report(&rep, std::path::Path::new(&out))?;
    print!("{}", fibernet::tools::bench::markdown(&rep));
    Ok(ExitCode::SUCCESS)
}
