//! Helpers the CLI tests share: run `tinydt`, read its JSON, expect one clear error.
#![allow(dead_code)] // each test binary uses its own subset

use std::process::{Command, Output};

/// Runs the built `tinydt` with `args`.
pub fn tinydt(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_tinydt"))
        .args(args)
        .output()
        .expect("tinydt runs")
}

/// Asserts success and parses stdout as JSON.
pub fn ok(out: &Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// Asserts failure with one stderr line containing `needle`.
pub fn fails_with(out: &Output, needle: &str) {
    assert!(!out.status.success(), "expected a failure");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(needle), "stderr: {err}");
    assert_eq!(err.trim().lines().count(), 1, "one error line: {err}");
}
