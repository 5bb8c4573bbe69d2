//! Shared by the end-to-end tests: run the `cambium` binary.

use std::process::Command;

/// Runs `cambium ARGS`: (exit code, stdout, stderr).
pub fn cambium(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_cambium"))
        .args(args)
        .output()
        .expect("run cambium");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}
