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
