//! The fibernet command line.

mod cli;

use anyhow::Result;
use clap::{Parser, Subcommand};
use cli::bench::{cmd_bench, BenchArgs};
use cli::export::ExportArgs;
use cli::run::{cmd_run, RunArgs};
use std::process::ExitCode;

/// Relax disordered elastic fiber networks with embedded contractile force dipoles and measure
/// how much of the dipoles' contraction reaches the clamped boundary (D_far).
///
/// Model: Kumar, Quint & Dasbiswas, "Cooperative effect of local active stresses on the
/// macroscopic contractility of elastic fiber networks". A triangular lattice disk of radius R2
/// is diluted with bond probability p; N_d contractile hexagons are placed inside R1; their six
/// radial bonds are shortened to `rest` in `steps` steps with an energy minimisation after each.
#[derive(Parser, Debug)]
#[command(name = "fibernet", version, about, long_about)]
#[command(allow_negative_numbers = true)]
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
    CheckHard(cli::check::CheckArgs),
    /// Run the quasi-static branch suite: does each solver setting end in the minimum that finer
    /// protocols end in? Writes results/accuracy/branch.md; exits 1 if the default does not.
    CheckBranch(cli::check::BranchArgs),
    /// Relax one realization (or --count of them in parallel) and print one JSON record each.
    ///
    /// Example: fibernet run --p 0.55 --kappa 1e-6 --model 1 --nd 10
    #[command(allow_negative_numbers = true)]
    Run(RunArgs),
    /// Build a realization and write its network JSON (nodes, fixed, bonds, triplets, dipoles).
    ///
    /// The file can be relaxed by `fibernet run --network FILE` or by any other program.
    #[command(allow_negative_numbers = true)]
    Export(ExportArgs),
    /// Run a sweep (scene file and/or flags) into a folder of JSON-line records; resumable.
    ///
    /// Example: fibernet sweep docs/example-scene.json --out runs/m1 (see docs/scene-format.md)
    #[command(allow_negative_numbers = true)]
    Sweep(Box<fibernet::ensemble::sweep::SweepArgs>),
    /// Combine shard folders (sweep --shard I/N) into one, refusing different scenes or duplicates.
    Merge(Box<fibernet::ensemble::sweep::MergeArgs>),
    /// Check sweep folders for corrupt, duplicate, foreign and torn record lines (exit 1 if any);
    /// --repair moves them into DIR/rejected.jsonl and keeps every good line as it was.
    CheckFolder(fibernet::ensemble::sweep::CheckFolderArgs),
    /// Statistics of sweep folders: summary.json, summary.csv, fits.csv.
    Summarize(fibernet::ensemble::summary::SummarizeArgs),
    /// Figures of your own sweep folders (D_far against N_d, p_eff, energy ratios) and plot.md.
    Plot(fibernet::report::study::PlotArgs),
    /// Reproduce the paper's figures (fig2..fig6, figA1, all) and results/REPORT.md (REPORT-figN.md for one figure).
    Reproduce(fibernet::report::figures::ReproduceArgs),
    /// Draw one relaxed realization as SVG and PNG (bonds coloured by strain).
    Render(fibernet::report::render::RenderArgs),
    Bench(BenchArgs),
}

fn main() -> ExitCode {
    cli::quiet_vulkan_loader();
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
        Cmd::CheckHard(a) => Ok(cli::check::cmd_check_hard(&a)),
        Cmd::CheckBranch(a) => cli::check::cmd_check_branch(&a),
        Cmd::Export(a) => cli::export::cmd_export(&a),
        Cmd::Sweep(a) => cli::ensemble_cmd(fibernet::ensemble::sweep::cmd_sweep(&a)),
        Cmd::Merge(a) => cli::ensemble_cmd(fibernet::ensemble::sweep::cmd_merge(&a)),
        Cmd::CheckFolder(a) => cli::check_cmd(fibernet::ensemble::sweep::cmd_check_folder(&a)),
        Cmd::Summarize(a) => cli::ensemble_cmd(fibernet::ensemble::summary::cmd_summarize(&a)),
        Cmd::Plot(a) => cli::ensemble_cmd(fibernet::report::study::cmd_plot(&a)),
        Cmd::Reproduce(a) => cli::ensemble_cmd(fibernet::report::figures::cmd_reproduce(&a)),
        Cmd::Render(a) => cli::ensemble_cmd(fibernet::report::render::cmd_render(&a)),
        Cmd::Bench(a) => cmd_bench(a),
    }
}
