//! `s2act-compile`: compile an ONNX policy into a Loihi placement program.

#![allow(clippy::print_stdout, clippy::print_stderr)] // a command-line tool prints by design

use std::process::ExitCode;

use clap::Parser;
use s2act_cli::cmd::compile;

fn main() -> ExitCode {
    let options = compile::Options::parse();
    s2act_cli::exit_code(compile::run(&options))
}

#[cfg(test)]
mod tests {
    #[test]
    fn cli_definition_is_consistent() {
        use clap::CommandFactory;
        s2act_cli::cmd::compile::Options::command().debug_assert();
    }
}
