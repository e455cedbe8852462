//! `fibernet check-hard`: the hard-case suite.

use clap::Args;
use rayon::prelude::*;
use std::process::ExitCode;

#[derive(Args, Debug)]
pub(crate) struct CheckArgs {
    /// The sizes (R2 = 25; N_d = 40 in R2 = 16; the R2 = 50 case) instead of R2 = 10.
    #[arg(long)]
    pub(crate) full: bool,
}

pub(crate) fn cmd_check_hard(a: &CheckArgs) -> ExitCode {
    let full = a.full;
    let cases = fibernet::tools::hard::cases(full);
    let rows: Vec<_> = cases
        .par_iter()
        .flat_map(|c| fibernet::tools::hard::run_case(c, full))
        .collect();
    for c in &cases {
        println!("- {}: {}", c.name, c.what);
    }
    println!();
    print!("{}", fibernet::tools::hard::table(&rows));
    let bad = rows.iter().filter(|r| !r.verdict.ok()).count();
    println!("\n{} runs, {} failed", rows.len(), bad);
    if bad == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    }
}

/// Small realizations (R2 = 6..12) relaxed by each solver setting and by three references,
/// Newton with the default options but no step control on protocols 8, 16 and 32 times finer. A
/// setting is off-branch on a case when its D_far differs from the 8x reference by more than 1e-6
/// relative (the report also says whether the bond tensions put it in another basin); a case
/// whose 8x reference differs from the 16x or the 32x one, or whose 8x reference estimates its
/// own D_far error above 1e-6, is "unsettled": reported, not counted. The settings: default (Newton, 10 steps), no predictor,
/// no step control, 20 steps.
///
/// Writes a Markdown report (the command, a per-setting table of off-branch counts, worst D_far
/// and tension errors, non-converged runs and cost, then every off-branch, unsettled and
/// unbuildable case as a `fibernet run` line that reproduces it) and prints it. Exits 1 when the
/// default setting is off-branch, or does not converge, on a counted case.
///
/// Example: fibernet check-branch --cases 400 --seed 0 --out results/accuracy/branch.md
#[derive(Args, Debug)]
pub(crate) struct BranchArgs {
    /// Number of realizations (case 0 is the example; scenes that cannot be built are
    /// replaced by further draws and listed).
    #[arg(long, default_value_t = 400)]
    pub(crate) cases: usize,
    /// Seed of the case draw: the same seed gives the same cases.
    #[arg(long, default_value_t = 0)]
    pub(crate) seed: u64,
    /// Where to write the Markdown report (its folder is created); the raw numbers of every case
    /// and run go beside it with the extension .csv.
    #[arg(long, default_value = "results/accuracy/branch.md")]
    pub(crate) out: String,
}

pub(crate) fn cmd_check_branch(a: &BranchArgs) -> anyhow::Result<ExitCode> {
    use anyhow::Context;
    use fibernet::tools::branch;
    let t0 = std::time::Instant::now();
    let (cases, skipped) = branch::cases(a.cases, a.seed);
    let settings = branch::settings();
    let results = branch::run_all(&cases, &settings);
    let command = format!(
        "fibernet check-branch --cases {} --seed {} --out {}",
        a.cases, a.seed, a.out
    );
    let md = branch::report(
        &command,
        t0.elapsed().as_secs_f64(),
        &settings,
        &results,
        &skipped,
    );
    if let Some(dir) = std::path::Path::new(&a.out).parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    std::fs::write(&a.out, &md).with_context(|| format!("writing {}", a.out))?;
    let csv = std::path::Path::new(&a.out).with_extension("csv");
    std::fs::write(&csv, branch::csv(&settings, &results))
        .with_context(|| format!("writing {}", csv.display()))?;
    print!("{md}");
    let bad = branch::failures(&results, 0);
    let flagged = results
        .iter()
        .filter(|r| bad.contains(&r.case.id))
        .filter(|r| !r.runs[0].usable())
        .count();
    eprintln!(
        "{} cases; the default is off-branch or not converged on {} counted case(s){}, {flagged} \
         of them flagged not usable by their own records; report in {}",
        results.len(),
        bad.len(),
        if bad.is_empty() {
            String::new()
        } else {
            format!(" ({bad:?})")
        },
        a.out
    );
    Ok(if bad.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
