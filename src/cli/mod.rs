//! The subcommands that live in the binary: each file holds a command's arguments and its
//! `cmd_*` function; `main.rs` only parses and dispatches. (The ensemble commands' arguments
//! live beside their code in the library: `sweep`, `summary`, `figures`, `render`.)

pub(crate) mod bench;
pub(crate) mod check;
pub(crate) mod export;
pub(crate) mod run;
pub(crate) mod scene;

use std::process::ExitCode;

/// A bad input: the message on stderr, exit code 2.
pub(crate) fn bad_input(e: impl std::fmt::Display) -> ExitCode {
    eprintln!("error: {e}");
    ExitCode::from(2)
}
