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
/// Writes one line to stdout (locked, flushed): a reader that closed the pipe (`| head`) ends
/// the program quietly with exit 0; any other write error ends it with exit 1.
pub(crate) fn emit(line: &str) {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    if let Err(e) = writeln!(out, "{line}").and_then(|_| out.flush()) {
        if e.kind() == std::io::ErrorKind::BrokenPipe {
            std::process::exit(0);
        }
        eprintln!("error: writing to stdout: {e}");
        std::process::exit(1);
    }
}

pub(crate) fn bad_input(e: impl std::fmt::Display) -> ExitCode {
    eprintln!("error: {e}");
    ExitCode::from(2)
}

/// Ensemble commands report any failure as one line and exit 2.
pub(crate) fn ensemble_cmd(r: anyhow::Result<()>) -> anyhow::Result<ExitCode> {
    match r {
        Ok(()) => Ok(ExitCode::SUCCESS),
        Err(e) => Ok(bad_input(format!("{e:#}"))),
    }
}

/// A check: exit 1 when it found problems, 2 when it could not run.
pub(crate) fn check_cmd(r: anyhow::Result<bool>) -> anyhow::Result<ExitCode> {
    match r {
        Ok(false) => Ok(ExitCode::SUCCESS),
        Ok(true) => Ok(ExitCode::from(1)),
        Err(e) => Ok(bad_input(format!("{e:#}"))),
    }
}

/// Sets XDG_RUNTIME_DIR if unset: the Vulkan loader complains on stderr without it, and nothing
/// here needs a real one.
pub(crate) fn quiet_vulkan_loader() {
    if std::env::var_os("XDG_RUNTIME_DIR").is_none() {
        std::env::set_var("XDG_RUNTIME_DIR", std::env::temp_dir());
    }
}
