//! The fibernet command line.

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand, ValueEnum};
use fibernet::netjson;
use fibernet::network::Network;
use fibernet::record::Provenance;
use fibernet::run::{check_against_newton, run_cpu, Precision};
use fibernet::scene::{Model, Scene};
use fibernet::solve::{Method, Presolve, SolveOptions, Stop};
use rayon::prelude::*;
use std::process::ExitCode;

/// Relax disordered elastic fiber networks with embedded contractile force dipoles and measure
/// how much of the dipoles' contraction reaches the clamped boundary (D_far).
///
/// Model: Kumar, Quint & Dasbiswas, "Cooperative effect of local active stresses on the
/// macroscopic contractility of elastic fiber networks". A triangular lattice disk of radius R2
/// is diluted with bond probability p; N_d contractile hexagons are placed inside R1; their six
/// radial bonds are shortened to `rest` in `steps` steps with an energy minimisation after each.
#[derive(Parser, Debug)]
#[command(
    name = "fibernet",
    version,
    about,
    long_about,
    allow_negative_numbers = true
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Run the hard-case suite and print its table: every method and precision on
    /// floppy, ill-conditioned, buckling and degenerate networks, each judged against the f64
    /// Newton reference. Exits 1 if any run is a silent wrong number (NaN, a panic, or a
    /// converged D_far that disagrees with Newton without its error estimate saying so).
    CheckHard {
        /// The sizes (R2 = 25; N_d = 40 in R2 = 16; the R2 = 50 case) instead of R2 = 10.
        #[arg(long)]
        full: bool,
    },
    /// Relax one realization (or --count of them in parallel) and print one JSON record each.
    ///
    /// Example: fibernet run --p 0.55 --kappa 1e-6 --model 1 --nd 10
    #[command(allow_negative_numbers = true)]
    Run(RunArgs),
    /// Build a realization and write its network JSON (nodes, fixed, bonds, triplets, dipoles).
    ///
    /// The file can be relaxed by `fibernet run --network FILE` or by any other program.
    #[command(allow_negative_numbers = true)]
    Export {
        #[command(flatten)]
        scene: SceneArgs,
        /// Output file ("-" for standard output).
        #[arg(long, short, default_value = "-")]
        out: String,
    },
    /// Run a sweep (scene file and/or flags) into a folder of JSON-line records; resumable.
    ///
    /// Example: fibernet sweep docs/example-scene.json --out runs/m1 (see docs/scene-format.md)
    #[command(allow_negative_numbers = true)]
    Sweep(Box<fibernet::sweep::SweepArgs>),
    /// Combine shard folders (sweep --shard I/N) into one, refusing different scenes or duplicates.
    Merge(Box<fibernet::sweep::MergeArgs>),
    /// Statistics of sweep folders: summary.json, summary.csv, fits.csv.
    Summarize(fibernet::summary::SummarizeArgs),
    /// Reproduce the paper's figures (fig2..fig6, figA1, all) and results/REPORT.md (REPORT-figN.md for one figure).
    Reproduce(fibernet::figures::ReproduceArgs),
    /// Draw one relaxed realization as SVG and PNG (bonds coloured by strain).
    Render(fibernet::render::RenderArgs),
    /// Speed against error: throughput and D_far error of every solver setting.
    ///
    /// For each backend x method (FIRE, CG, Newton) x precision x force tolerance, and the
    /// conventional approach (CG stopped on a relative energy change of 1e-7), measures
    /// realizations per second and the D_far error against an f64 Newton reference of the same
    /// networks; also the cost against system size. Writes speed-vs-error.json/.csv,
    /// pareto-*.svg/png and README.md into --out.
    Bench(BenchArgs),
}

#[derive(Args, Debug, Clone)]
struct SceneArgs {
    /// Outer radius R2 of the disk, in lattice spacings. Nodes with R2-dr <= |r| < R2+dr are
    /// clamped.
    #[arg(long, allow_hyphen_values = true, default_value_t = 25.0)]
    r2: f64,
    /// Radius R1 of the inner region holding the dipole centres (must be < R2 - 1).
    #[arg(long, allow_hyphen_values = true, default_value_t = 12.0)]
    r1: f64,
    /// Half-width of the clamped ring. 0.5 reproduces the paper's node counts (2347 at R2 = 25);
    /// the paper's text prints 0.1.
    #[arg(long, allow_hyphen_values = true, default_value_t = 0.5)]
    dr: f64,
    /// Bond occupation probability p in [0, 1].
    #[arg(long, allow_hyphen_values = true, default_value_t = 0.55)]
    p: f64,
    /// Reduced bending stiffness kappa_tilde = kappa/(mu r0^2), >= 0.
    #[arg(long, allow_hyphen_values = true, default_value_t = 1e-6)]
    kappa: f64,
    /// Dipole model: 1 = transverse bonds removed, 2 = each present with probability p,
    /// 3 = all present.
    #[arg(long, allow_hyphen_values = true, default_value_t = 1)]
    model: u32,
    /// Number of dipoles N_d.
    #[arg(long, allow_hyphen_values = true, default_value_t = 1)]
    nd: usize,
    /// Final rest length of the radial dipole bonds (fraction of the lattice spacing).
    #[arg(long, allow_hyphen_values = true, default_value_t = 0.9)]
    rest: f64,
    /// Number of equal rest-length steps of the contraction protocol.
    #[arg(long, allow_hyphen_values = true, default_value_t = 10)]
    steps: u32,
    /// Master seed of every random stream.
    #[arg(long, allow_hyphen_values = true, default_value_t = 0)]
    seed: u64,
    /// Index of the inner network (dilution of bonds with both ends inside R1).
    #[arg(long, allow_hyphen_values = true, default_value_t = 0)]
    inner: u64,
    /// Index of the dipole placement.
    #[arg(long, allow_hyphen_values = true, default_value_t = 0)]
    placement: u64,
    /// Index of the outer-annulus network (dilution of all other bonds).
    #[arg(long, allow_hyphen_values = true, default_value_t = 0)]
    annulus: u64,
    /// Rule set: paper (the paper's text, default), authors-code (every rule of the authors'
    /// public code, which made the paper's numbers), or rule names joined by + to switch rules
    /// on one at a time: second-shell, prune-all, p1-transverse, outer-patch, ring-dfar,
    /// sign-error. docs/rules.md says what each does and what it changes.
    #[arg(long, default_value = "paper")]
    rules: fibernet::rules::Rules,
}

impl SceneArgs {
    fn scene(&self) -> Result<Scene, fibernet::error::Error> {
        let s = Scene {
            r2: self.r2,
            r1: self.r1,
            dr: self.dr,
            p: self.p,
            kappa: self.kappa,
            model: Model::from_number(self.model)?,
            nd: self.nd,
            rest: self.rest,
            steps: self.steps,
            seed: self.seed,
            inner: self.inner,
            placement: self.placement,
            annulus: self.annulus,
            rules: self.rules,
        };
        s.validate()?;
        Ok(s)
    }
}

#[derive(ValueEnum, Clone, Copy, Debug)]
enum MethodArg {
    Fire,
    Cg,
    Newton,
}

#[derive(ValueEnum, Clone, Copy, Debug)]
enum PrecisionArg {
    F32,
    F64,
}

#[derive(Args, Debug)]
struct RunArgs {
    #[command(flatten)]
    scene: SceneArgs,
    /// Relax this network file instead of building one from the scene options.
    #[arg(long)]
    network: Option<String>,
    /// Number of realizations: placement and annulus indices run over i = 0..count
    /// (placement = placement + i, annulus = annulus + i), in parallel.
    #[arg(long, default_value_t = 1)]
    count: usize,
    /// Minimiser: newton (exact sparse Hessian, the f64 reference and the fastest CPU method;
    /// f64 only, CPU only), cg (Polak–Ribière+ conjugate gradient) or fire (FIRE 2.0); the GPU
    /// backend runs cg and fire.
    #[arg(long, value_enum, default_value = "newton")]
    method: MethodArg,
    /// Floating-point precision of the solve (observables are always evaluated in f64).
    #[arg(long, value_enum, default_value = "f64")]
    precision: PrecisionArg,
    /// Stop rule: force:TOL stops when the largest force on a free node is below TOL times the
    /// dipole force scale (default 1e-10 in f64, 2e-5 in f32); energy-rel:TOL stops on a relative
    /// energy change below TOL (the authors' rule, kept to measure its error).
    #[arg(long)]
    stop: Option<String>,
    /// Iteration cap per protocol step.
    #[arg(long, default_value_t = 2_000_000)]
    max_iter: usize,
    /// Newton: do not start each protocol step from the tangent predictor of the previous step's
    /// minimum (first-order continuation in the rest lengths, on by default: it follows the
    /// quasi-static branch and takes about a quarter of the iterations on W). Without it Newton
    /// starts each step from the previous step's minimum, as fibernet did before.
    #[arg(long)]
    no_predictor: bool,
    /// The predictor is the default; the flag is accepted so that older commands still run.
    #[arg(long, hide = true)]
    predictor: bool,
    /// Newton: relax each protocol step first with FIRE or CG to a loose stop, then polish with
    /// Newton from there (the numerics of the GPU-CPU hybrid), e.g. fire:force:1e-4 or
    /// cg:force:1e-4 (results/accuracy/basins.md measures the loose tolerances).
    #[arg(long, value_name = "METHOD:STOP")]
    presolve: Option<String>,
    /// Also solve each realization with the f64 Newton reference (force tolerance 1e-12) and
    /// record the measured D_far error as `d_far_check` (this D_far minus Newton's).
    #[arg(long, value_enum)]
    check_against: Option<CheckArg>,
    /// Where to solve: auto (a hardware GPU adapter if there is one, named on stderr, else the
    /// CPU with a one-line notice; software adapters such as lavapipe count as none), gpu (any
    /// adapter, lavapipe included; exit code 2 with the reason if none can run the solve) or cpu.
    #[arg(long, value_enum, default_value = "auto")]
    backend: BackendArg,
    /// GPU layout: multi (one dispatch per kernel per iteration; measured faster on lavapipe)
    /// or persistent (one workgroup per realization looping inside one dispatch).
    #[arg(long, value_enum, default_value = "multi")]
    gpu_layout: GpuLayoutArg,
    /// Write the relaxed state (displacements and positions of every node, JSON; format in
    /// src/state.rs) to FILE: the final state, or every protocol step with --save-steps. One
    /// realization (--count 1), on the CPU.
    #[arg(long)]
    save_state: Option<String>,
    /// With --save-state: keep the state after every protocol step, not just the last.
    #[arg(long, requires = "save_state")]
    save_steps: bool,
    /// Start from the last state in FILE (written by --save-state for the same network): the
    /// protocol resumes at that state's step, so a converged final state costs zero iterations
    /// and gives the same record. One realization, on the CPU.
    #[arg(long)]
    start_from: Option<String>,
}

#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum BackendArg {
    Auto,
    Gpu,
    Cpu,
}

#[derive(ValueEnum, Clone, Copy, Debug)]
enum GpuLayoutArg {
    Persistent,
    Multi,
}

/// The GPU to run on, per `--backend`; `Err` is the exit code for `--backend gpu` failures.
fn select_gpu(
    backend: BackendArg,
    opts: &SolveOptions,
    precision: Precision,
) -> std::result::Result<Option<fibernet::gpu::Gpu>, ExitCode> {
    let name = match backend {
        BackendArg::Auto => "auto",
        BackendArg::Gpu => "gpu",
        BackendArg::Cpu => "cpu",
    };
    fibernet::gpu::select(name, opts, precision)
        .map_err(|e| bad_input(format!("--backend gpu: {e}")))
}

#[derive(Args, Debug)]
struct BenchArgs {
    /// Small workload (R2 = 10, 4 realizations, 2 repeats) that finishes in a few minutes on 2
    /// cores; without it the paper's workload W (R2 = 25, N_d = 20) and its variants run.
    #[arg(long)]
    quick: bool,
    /// Output directory (default: results/bench for the full plan, results/bench/quick with
    /// --quick, results/bench/gpu-session with --gpu-session).
    #[arg(long)]
    out: Option<String>,
    /// Which backends to measure: cpu, gpu or both (gpu settings need an adapter; a software
    /// adapter is used only when asked for explicitly with gpu).
    #[arg(long, default_value = "both")]
    backends: String,
    /// Measure nothing: redraw the plot and README.md from --out/speed-vs-error.json.
    #[arg(long)]
    replot: bool,
    /// Peak memory bandwidth of the GPU in GB/s, for the roofline column of the batch-size
    /// study (default: known for H100, H200, A100, L40S by adapter name, else not shown).
    #[arg(long)]
    peak_gbs: Option<f64>,
    /// The short plan for a borrowed GPU machine, at most 6 minutes: W on the GPU with the hybrid
    /// and f64 FIRE/CG at two tolerances, the machine's own CPU Newton (all cores) and the
    /// conventional approach for the ratios, errors against the quasi-static Newton reference,
    /// batch sizes 256, 1024 and 4096; see benches/gpu-run.sh.
    #[arg(long, conflicts_with = "quick")]
    gpu_session: bool,
    /// With --gpu-session: R2 = 10 networks, 4 realizations, batches up to 64 (a software
    /// adapter runs the kit end to end in a few minutes).
    #[arg(long, requires = "gpu_session")]
    small: bool,
    /// Seconds one warm-up realization of a CG or FIRE setting may take before that setting, and
    /// the tighter tolerances of its series, are left out of the plan (listed in the report as not
    /// timed). Default: 10 with --quick, 60 for the full plan, no limit with --gpu-session.
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    warmup_budget: Option<f64>,
    /// Only these workloads of the plan (repeatable; e.g. --workload W).
    #[arg(long)]
    workload: Vec<String>,
    /// Only the Newton settings and the conventional rule (no CG/FIRE ladders, no size, thread
    /// or batch scaling): the speed-up at a stated error in minutes.
    #[arg(long)]
    newton_only: bool,
}

fn cmd_bench(mut a: BenchArgs) -> Result<ExitCode> {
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
        let rep = fibernet::bench::read_report(dir)?;
        fibernet::bench::write_report(&rep, dir)?;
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
        fibernet::bench::gpu_session_plan(f64_ok, a.small)
    } else {
        fibernet::bench::plan(a.quick, cpu, gpu.is_some(), f64_ok)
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
    let rep = fibernet::bench::run_plan(&plan, gpu.as_ref(), &command)?;
    fibernet::bench::write_report(&rep, std::path::Path::new(&out))?;
    print!("{}", fibernet::bench::markdown(&rep));
    Ok(ExitCode::SUCCESS)
}

#[derive(ValueEnum, Clone, Copy, Debug)]
enum CheckArg {
    Newton,
}

fn cmd_check_hard(full: bool) -> ExitCode {
    let cases = fibernet::hard::cases(full);
    let rows: Vec<_> = cases
        .par_iter()
        .flat_map(|c| fibernet::hard::run_case(c, full))
        .collect();
    for c in &cases {
        println!("- {}: {}", c.name, c.what);
    }
    println!();
    print!("{}", fibernet::hard::table(&rows));
    let bad = rows.iter().filter(|r| !r.verdict.ok()).count();
    println!("\n{} runs, {} failed", rows.len(), bad);
    if bad == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    }
}

/// `run --save-state` / `--start-from`: one realization on the CPU.
fn cmd_run_state(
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
    if matches!(a.backend, BackendArg::Gpu) {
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
            match fibernet::state::from_json(&text, net) {
                Ok(s) => Some(s),
                Err(e) => return Ok(bad_input(format!("--start-from {path}: {e}"))),
            }
        }
    };
    let mut kept = Vec::new();
    let mut r =
        fibernet::run::run_cpu_from(net, prov, opts, precision, start.as_ref(), &mut |s, u| {
            if a.save_steps || s == net.steps {
                kept.push(fibernet::state::Saved {
                    step: s,
                    u: u.to_vec(),
                });
            }
        });
    if a.check_against.is_some() {
        check_against_newton(net, &mut r);
    }
    if let Some(path) = &a.save_state {
        let scene = prov
            .scene
            .as_ref()
            .map(|s| serde_json::to_value(fibernet::record::SceneEcho::from(s)))
            .transpose()?;
        let text = fibernet::state::to_json(net, scene.as_ref(), &kept);
        std::fs::write(path, text + "\n").with_context(|| format!("writing {path}"))?;
    }
    println!("{}", r.to_json());
    Ok(ExitCode::SUCCESS)
}

fn bad_input(e: impl std::fmt::Display) -> ExitCode {
    eprintln!("error: {e}");
    ExitCode::from(2)
}

fn main() -> ExitCode {
    if std::env::var_os("XDG_RUNTIME_DIR").is_none() {
        // The Vulkan loader complains on stderr without it; nothing here needs a real one.
        std::env::set_var("XDG_RUNTIME_DIR", std::env::temp_dir());
    }
    let cli = Cli::parse();
    match real_main(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(1)
        }
    }
}

fn real_main(cli: Cli) -> Result<ExitCode> {
    match cli.cmd {
        Cmd::Run(a) => cmd_run(a),
        Cmd::CheckHard { full } => Ok(cmd_check_hard(full)),
        Cmd::Export { scene, out } => {
            let scene = match scene.scene() {
                Ok(s) => s,
                Err(e) => return Ok(bad_input(e)),
            };
            let net = match Network::build(&scene) {
                Ok(n) => n,
                Err(e) => return Ok(bad_input(e)),
            };
            let text = netjson::to_json(&net);
            if out == "-" {
                println!("{text}");
            } else {
                std::fs::write(&out, text + "\n").with_context(|| format!("writing {out}"))?;
            }
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Sweep(a) => ensemble_cmd(fibernet::sweep::cmd_sweep(&a)),
        Cmd::Merge(a) => ensemble_cmd(fibernet::sweep::cmd_merge(&a)),
        Cmd::Summarize(a) => ensemble_cmd(fibernet::summary::cmd_summarize(&a)),
        Cmd::Reproduce(a) => ensemble_cmd(fibernet::figures::cmd_reproduce(&a)),
        Cmd::Render(a) => ensemble_cmd(fibernet::render::cmd_render(&a)),
        Cmd::Bench(a) => cmd_bench(a),
    }
}

/// Ensemble commands report any failure as one line and exit 2.
fn ensemble_cmd(r: Result<()>) -> Result<ExitCode> {
    match r {
        Ok(()) => Ok(ExitCode::SUCCESS),
        Err(e) => Ok(bad_input(format!("{e:#}"))),
    }
}

fn cmd_run(a: RunArgs) -> Result<ExitCode> {
    let scene = match a.scene.scene() {
        Ok(s) => s,
        Err(e) => return Ok(bad_input(e)),
    };
    let method = match a.method {
        MethodArg::Fire => Method::Fire,
        MethodArg::Cg => Method::Cg,
        MethodArg::Newton => Method::Newton,
    };
    let precision = match a.precision {
        PrecisionArg::F32 => Precision::F32,
        PrecisionArg::F64 => Precision::F64,
    };
    if method == Method::Newton && precision == Precision::F32 {
        return Ok(bad_input(
            "--method newton runs in f64 only (it is the reference solver): use --precision f64",
        ));
    }
    let mut opts = match precision {
        Precision::F32 => SolveOptions::default_for::<f32>(method),
        Precision::F64 => SolveOptions::default_for::<f64>(method),
    };
    if let Some(s) = &a.stop {
        opts.stop = match Stop::parse(s) {
            Ok(s) => s,
            Err(e) => return Ok(bad_input(e)),
        };
    }
    if a.max_iter == 0 {
        return Ok(bad_input("invalid --max-iter = 0: must be >= 1"));
    }
    opts.max_iter = a.max_iter;
    opts.predictor = method == Method::Newton && !a.no_predictor;
    if a.predictor && a.no_predictor {
        return Ok(bad_input(
            "--predictor and --no-predictor contradict each other",
        ));
    }
    if let Some(p) = &a.presolve {
        if method != Method::Newton {
            return Ok(bad_input(format!(
                "--presolve {p} needs --method newton (it is the loose stage before Newton)"
            )));
        }
        opts.presolve = match Presolve::parse(p) {
            Ok(p) => Some(p),
            Err(e) => return Ok(bad_input(format!("--presolve: {e}"))),
        };
    }
    if a.count == 0 {
        return Ok(bad_input("invalid --count = 0: must be >= 1"));
    }
    let mut jobs = Vec::with_capacity(a.count);
    for i in 0..a.count as u64 {
        let (net, source) = match &a.network {
            Some(path) => {
                let text = match std::fs::read_to_string(path) {
                    Ok(t) => t,
                    Err(e) => return Ok(bad_input(format!("{path}: {e}"))),
                };
                match netjson::from_json(&text) {
                    Ok(n) => (n, path.clone()),
                    Err(e) => return Ok(bad_input(format!("{path}: {e}"))),
                }
            }
            None => {
                let mut s = scene.clone();
                s.placement += i;
                s.annulus += i;
                match Network::build(&s) {
                    Ok(n) => (n, "lattice".to_string()),
                    Err(e) => return Ok(bad_input(e)),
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
    if a.save_state.is_some() || a.start_from.is_some() {
        return cmd_run_state(&a, &jobs, &opts, precision);
    }
    // The authors' bending gradient has no GPU version.
    let sign_error = jobs.iter().any(|(n, _)| n.rules.sign_error);
    let gpu = match a.backend {
        BackendArg::Gpu if sign_error => {
            return Ok(bad_input(
                "--backend gpu: rule sign-error runs on the CPU only (use --backend cpu)",
            ))
        }
        BackendArg::Auto if sign_error => None,
        b => match select_gpu(b, &opts, precision) {
            Ok(g) => g,
            Err(code) => return Ok(code),
        },
    };
    let records: Vec<String> = if let Some(gpu) = &gpu {
        let gopts = fibernet::gpu::GpuOptions {
            layout: match a.gpu_layout {
                GpuLayoutArg::Persistent => fibernet::gpu::Layout::Persistent,
                GpuLayoutArg::Multi => fibernet::gpu::Layout::MultiDispatch,
            },
            ..Default::default()
        };
        let mut recs = fibernet::gpu::run_records(gpu, &jobs, &opts, precision, &gopts);
        if a.check_against.is_some() {
            recs.par_iter_mut()
                .zip(jobs.par_iter())
                .for_each(|(r, (net, _))| check_against_newton(net, r));
        }
        recs.iter().map(|r| r.to_json()).collect()
    } else {
        jobs.par_iter()
            .map(|(net, prov)| {
                let mut r = run_cpu(net, prov, &opts, precision);
                if a.check_against.is_some() {
                    check_against_newton(net, &mut r);
                }
                r.to_json()
            })
            .collect()
    };
    for r in records {
        println!("{r}");
    }
    Ok(ExitCode::SUCCESS)
}
