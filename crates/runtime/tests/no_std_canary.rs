//! dt-runtime needs no std: the canary crate (`canary/`, `#![no_std]`, its own panic handler,
//! its own workspace so no feature of another crate unifies in) must build. If anything in
//! dt-runtime's dependency tree linked std, it would fail with a duplicate `panic_impl`.

use std::process::Command;

#[test]
fn canary_builds_without_std() {
    let manifest = concat!(env!("CARGO_MANIFEST_DIR"), "/canary/Cargo.toml");
    let target = concat!(env!("CARGO_TARGET_TMPDIR"), "/canary");
    let out = Command::new(env!("CARGO"))
        .args([
            "build",
            "--locked",
            "--manifest-path",
            manifest,
            "--target-dir",
            target,
        ])
        .env_remove("RUSTFLAGS")
        .output()
        .expect("run cargo");
    assert!(
        out.status.success(),
        "the no_std canary does not build:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
