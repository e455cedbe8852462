//! `fibernet check-hard`: the hard-case suite.

use rayon::prelude::*;
use std::process::ExitCode;

pub(crate) fn cmd_check_hard(full: bool) -> ExitCode {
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
