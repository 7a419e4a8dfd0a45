//! The s2act command-line tools: `s2act` (subcommands) and `s2act-compile`.
//!
//! Each subcommand is a module under [`cmd`] with an `Options` struct (clap) and a `run`
//! function; the binaries only parse arguments and map errors to exit codes.

#![allow(clippy::print_stdout, clippy::print_stderr)] // a command-line tool prints by design

pub mod args;
pub mod calibrate;
pub mod cmd;
pub mod fidelity;
pub mod interrupt;
pub mod io;
pub mod plot;
pub mod policy;

/// Exit status of a command that ran: 0 for success, 1 for "differences found" (like `diff`).
/// Errors are reported by the binaries with status 2.
pub type Status = u8;

/// The process exit code of a command's result: its status, or 2 after printing the error
/// with its whole chain of context (file, node or layer first).
pub fn exit_code(result: anyhow::Result<Status>) -> std::process::ExitCode {
    match result {
        Ok(status) => std::process::ExitCode::from(status),
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::from(2)
        }
    }
}
