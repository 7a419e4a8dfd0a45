//! Writes the Rust-generated ONNX test models to `tests/cases/onnx/` (`cargo run -p
//! s2act-tests --bin make-onnx-cases`); a test checks the committed files match.

#![allow(clippy::print_stdout)] // a generator script reports what it wrote

fn main() -> std::io::Result<()> {
    let dir = s2act_tests::workspace_root().join("tests/cases/onnx");
    std::fs::create_dir_all(&dir)?;
    for case in s2act_tests::onnx_cases::all_cases() {
        let path = dir.join(format!("{}.onnx", case.name));
        std::fs::write(&path, &case.bytes)?;
        println!("wrote {} ({} bytes)", path.display(), case.bytes.len());
    }
    Ok(())
}
