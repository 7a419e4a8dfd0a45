//! `s2act-compile`: compile an ONNX policy into a Loihi placement program.

#![allow(clippy::print_stdout, clippy::print_stderr)] // a command-line tool prints by design

fn main() -> std::process::ExitCode {
    eprintln!("error: s2act-compile is not built yet (ONNX import lands with the compiler front half)");
    std::process::ExitCode::from(2)
}
