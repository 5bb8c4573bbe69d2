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

/// Runs `cambium simulate ARGS -o PREFIX -q` and checks it succeeded.
#[allow(dead_code)] // not every test file simulates
pub fn simulate(prefix: &std::path::Path, args: &[&str]) {
    let mut all = vec!["simulate"];
    all.extend_from_slice(args);
    all.extend_from_slice(&["-o", prefix.to_str().unwrap(), "-q"]);
    let (code, _, err) = cambium(&all);
    assert_eq!(code, 0, "{err}");
}
