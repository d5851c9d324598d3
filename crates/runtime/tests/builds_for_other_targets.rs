//! dt-runtime builds where the robot's code runs, not only on this host:
//! - without std: the canary crate (`canary/`, `#![no_std]`, its own panic handler, its own
//!   workspace so no feature of another crate unifies in) must build; if anything in
//!   dt-runtime's dependency tree linked std, it would fail with a duplicate `panic_impl`;
//! - for aarch64: the NEON kernel is compiled for real (warnings denied), not only through the
//!   scalar model of its intrinsics. That needs rustup's aarch64 standard library; the test
//!   installs it with `rustup target add` when it is missing, and says loudly that it skipped
//!   when it cannot (.ci/run installs it).

use std::path::Path;
use std::process::Command;

const AARCH64: &str = "aarch64-unknown-linux-gnu";

/// Runs cargo with `args` (and `rustflags`, replacing the caller's) and asserts it succeeds.
fn cargo_succeeds(what: &str, args: &[&str], rustflags: Option<&str>) {
    let mut cmd = Command::new(env!("CARGO"));
    cmd.args(args).env_remove("RUSTFLAGS");
    if let Some(flags) = rustflags {
        cmd.env("RUSTFLAGS", flags);
    }
    let out = cmd.output().expect("run cargo");
    assert!(
        out.status.success(),
        "{what}:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn canary_builds_without_std() {
    let manifest = concat!(env!("CARGO_MANIFEST_DIR"), "/canary/Cargo.toml");
    let target = concat!(env!("CARGO_TARGET_TMPDIR"), "/canary");
    let args = [
        "build",
        "--locked",
        "--manifest-path",
        manifest,
        "--target-dir",
        target,
    ];
    cargo_succeeds("the no_std canary does not build", &args, None);
}

fn aarch64_installed() -> bool {
    let Ok(out) = Command::new("rustc").args(["--print", "sysroot"]).output() else {
        return false;
    };
    let sysroot = String::from_utf8_lossy(&out.stdout).trim().to_string();
    Path::new(&sysroot)
        .join("lib/rustlib")
        .join(AARCH64)
        .join("lib")
        .is_dir()
}

#[test]
fn the_neon_kernel_compiles_for_aarch64() {
    if !aarch64_installed() {
        let added = Command::new("rustup")
            .args(["target", "add", AARCH64])
            .status()
            .map(|s| s.success())
            .unwrap_or(false);
        if !added || !aarch64_installed() {
            eprintln!(
                "SKIPPED the_neon_kernel_compiles_for_aarch64: the {AARCH64} standard library is \
                 not installed and `rustup target add {AARCH64}` failed (offline, or no rustup); \
                 .ci/run installs it"
            );
            return;
        }
    }
    let manifest = concat!(env!("CARGO_MANIFEST_DIR"), "/Cargo.toml");
    let target_dir = concat!(env!("CARGO_TARGET_TMPDIR"), "/aarch64");
    let mut args = vec![
        "check",
        "--locked",
        "--features",
        "std",
        "--target",
        AARCH64,
    ];
    args.extend(["--manifest-path", manifest, "--target-dir", target_dir]);
    let what = format!("dt-runtime does not compile for {AARCH64}");
    cargo_succeeds(&what, &args, Some("-D warnings"));
}
