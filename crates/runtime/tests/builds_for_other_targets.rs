//! dt-runtime builds where the robot's code runs, not only on this host:
//! - without std: the C ABI library (`capi/`, `#![no_std]`, its own panic handler, its own
//!   workspace so no feature of another crate unifies in) must build; if anything in
//!   dt-runtime's dependency tree linked std, it would fail with a duplicate `panic_impl`;
//! - for a microcontroller: the same library for `thumbv7em-none-eabihf` (Cortex-M4F);
//! - for aarch64: the NEON kernel is compiled for real (warnings denied), not only through the
//!   scalar model of its intrinsics.
//!
//! The cross targets need rustup's standard library for them; the test installs it with
//! `rustup target add` when it is missing, and says loudly that it skipped when it cannot
//! (.ci/run installs both).

use std::path::Path;
use std::process::Command;

const AARCH64: &str = "aarch64-unknown-linux-gnu";
const CORTEX_M4F: &str = "thumbv7em-none-eabihf";
const CAPI: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/capi/Cargo.toml");
const CAPI_TARGET_DIR: &str = concat!(env!("CARGO_TARGET_TMPDIR"), "/capi");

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

fn installed(target: &str) -> bool {
    let Ok(out) = Command::new("rustc").args(["--print", "sysroot"]).output() else {
        return false;
    };
    let sysroot = String::from_utf8_lossy(&out.stdout).trim().to_string();
    let lib = Path::new(&sysroot)
        .join("lib/rustlib")
        .join(target)
        .join("lib");
    lib.is_dir()
}

/// Whether rustup's standard library for `target` is there, adding it if it can; says why
/// `test` skips if not.
fn installed_or_added(target: &str, test: &str) -> bool {
    if installed(target) {
        return true;
    }
    let added = Command::new("rustup")
        .args(["target", "add", target])
        .status()
        .is_ok_and(|s| s.success());
    if added && installed(target) {
        return true;
    }
    eprintln!(
        "SKIPPED {test}: the {target} standard library is not installed and `rustup target add \
         {target}` failed (offline, or no rustup); .ci/run installs it"
    );
    false
}

/// Builds the C library with `extra` flags.
fn build_capi(what: &str, extra: &[&str]) {
    let mut args = vec!["build", "--locked", "--manifest-path", CAPI];
    args.extend(["--target-dir", CAPI_TARGET_DIR]);
    args.extend_from_slice(extra);
    cargo_succeeds(what, &args, None);
}

#[test]
fn the_c_library_builds_without_std() {
    build_capi("the no_std C library does not build", &[]);
}

#[test]
fn the_c_library_builds_for_a_cortex_m4f() {
    if installed_or_added(CORTEX_M4F, "the_c_library_builds_for_a_cortex_m4f") {
        let what = "the C library does not build for a Cortex-M4F";
        build_capi(what, &["--release", "--target", CORTEX_M4F]);
    }
}

#[test]
fn the_neon_kernel_compiles_for_aarch64() {
    if !installed_or_added(AARCH64, "the_neon_kernel_compiles_for_aarch64") {
        return;
    }
    let manifest = concat!(env!("CARGO_MANIFEST_DIR"), "/Cargo.toml");
    let target_dir = concat!(env!("CARGO_TARGET_TMPDIR"), "/aarch64");
    let mut args = vec!["check", "--locked", "--features", "std"];
    args.extend(["--target", AARCH64]);
    args.extend(["--manifest-path", manifest, "--target-dir", target_dir]);
    let what = format!("dt-runtime does not compile for {AARCH64}");
    cargo_succeeds(&what, &args, Some("-D warnings"));
}
