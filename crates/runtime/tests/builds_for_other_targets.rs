//! dt-runtime builds, and runs, where the robot's code runs, not only on this host:
//! - without std: the C ABI library (`capi/`, `#![no_std]`, its own panic handler, its own
//!   workspace so no feature of another crate unifies in) must build; if anything in
//!   dt-runtime's dependency tree linked std, it would fail with a duplicate `panic_impl`;
//! - for a microcontroller: the same library for `thumbv7em-none-eabihf` (Cortex-M4F);
//! - for a 32-bit target (i686, native on an x86-64 Linux host): the malformed-blob tests and
//!   the library's unit tests run where `usize` is 32 bits, as on the Cortex-M4F and the ESP32
//!   (a shape whose element count wraps there must be refused, not read);
//! - for aarch64: the NEON kernel is compiled for real (warnings denied), not only through the
//!   scalar model of its intrinsics; and from an x86-64 host, dt-runtime's whole test suite
//!   runs as aarch64 code under QEMU's user-mode emulator, so the NEON kernel's real
//!   instructions give the actions every other kernel gives (a Raspberry Pi's path).
//!
//! The cross targets need rustup's standard library for them; the test installs it with
//! `rustup target add` when it is missing, and says loudly that it skipped when it cannot
//! (.ci/run installs both). The aarch64 run also needs Debian's `qemu-user` and
//! `gcc-aarch64-linux-gnu` (the linker and the C library); without them it says SKIPPED.

use std::path::Path;
use std::process::Command;

const AARCH64: &str = "aarch64-unknown-linux-gnu";
const I686: &str = "i686-unknown-linux-gnu";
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

/// Where Debian's `libc6-arm64-cross` (pulled in by `gcc-aarch64-linux-gnu`) puts the aarch64
/// C library and dynamic loader, which QEMU's `-L` needs to start a dynamically linked program.
const AARCH64_SYSROOT: &str = "/usr/aarch64-linux-gnu";

/// Whether `program` runs (`--version`).
fn runs(program: &str) -> bool {
    Command::new(program)
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success())
}

#[test]
fn the_runtime_passes_its_tests_as_aarch64_code_under_qemu() {
    let test = "the_runtime_passes_its_tests_as_aarch64_code_under_qemu";
    if !cfg!(target_arch = "x86_64") {
        // On aarch64 itself the suite runs natively, NEON kernel included.
        eprintln!("{test}: runs from an x86-64 host only (this one runs the suite natively)");
        return;
    }
    if !installed_or_added(AARCH64, test) {
        return;
    }
    let linker = "aarch64-linux-gnu-gcc";
    if !runs("qemu-aarch64") || !runs(linker) || !Path::new(AARCH64_SYSROOT).is_dir() {
        eprintln!(
            "SKIPPED {test}: needs qemu-aarch64 and {linker} with the aarch64 C library in \
             {AARCH64_SYSROOT} (Debian: apt-get install qemu-user gcc-aarch64-linux-gnu); \
             .ci/run installs them"
        );
        return;
    }
    let manifest = concat!(env!("CARGO_MANIFEST_DIR"), "/Cargo.toml");
    let target_dir = concat!(env!("CARGO_TARGET_TMPDIR"), "/aarch64-run");
    let key = "target.aarch64-unknown-linux-gnu";
    let linker_config = format!("{key}.linker=\"{linker}\"");
    let runner_config = format!("{key}.runner=[\"qemu-aarch64\", \"-L\", \"{AARCH64_SYSROOT}\"]");
    let out = Command::new(env!("CARGO"))
        .args(["test", "--locked", "--features", "std", "--target", AARCH64])
        .args(["--manifest-path", manifest, "--target-dir", target_dir])
        .args(["--config", &linker_config, "--config", &runner_config])
        .env_remove("RUSTFLAGS")
        .output()
        .expect("run cargo");
    let stdout = String::from_utf8_lossy(&out.stdout);
    // cargo stops at the first failing test binary, whose failures close its output.
    let tail = |text: &str| {
        let lines: Vec<&str> = text.lines().collect();
        lines[lines.len().saturating_sub(60)..].join("\n")
    };
    assert!(
        out.status.success(),
        "dt-runtime's tests fail as aarch64 code under QEMU:\n{}\n{}",
        tail(&stdout),
        tail(&String::from_utf8_lossy(&out.stderr))
    );
    // The emulated CPU picked the NEON kernel, so every test that runs each kernel ran it.
    assert!(
        stdout.contains("neon_is_the_fastest_kernel_on_aarch64 ... ok"),
        "the aarch64 run did not check that it runs the NEON kernel:\n{stdout}"
    );
}

/// Whether `cc -m32` builds a program that runs here (a 32-bit C library and a kernel that
/// runs 32-bit programs).
fn runs_32_bit_programs() -> bool {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"));
    let (source, program) = (dir.join("m32.c"), dir.join("m32"));
    std::fs::write(
        &source,
        "int main(void) { return sizeof(void *) == 4 ? 0 : 1; }\n",
    )
    .unwrap();
    Command::new("cc")
        .args([
            "-m32",
            source.to_str().unwrap(),
            "-o",
            program.to_str().unwrap(),
        ])
        .output()
        .is_ok_and(|o| o.status.success())
        && Command::new(&program).status().is_ok_and(|s| s.success())
}

#[test]
fn the_runtime_refuses_malformed_blobs_as_32_bit_code() {
    let test = "the_runtime_refuses_malformed_blobs_as_32_bit_code";
    if !cfg!(all(target_arch = "x86_64", target_os = "linux")) {
        eprintln!("{test}: runs from an x86-64 Linux host only");
        return;
    }
    if !installed_or_added(I686, test) {
        return;
    }
    if !runs_32_bit_programs() {
        eprintln!(
            "SKIPPED {test}: `cc -m32` cannot build a 32-bit program that runs here (Debian: \
             apt-get install gcc-multilib); .ci/run installs it"
        );
        return;
    }
    let manifest = concat!(env!("CARGO_MANIFEST_DIR"), "/Cargo.toml");
    let target_dir = concat!(env!("CARGO_TARGET_TMPDIR"), "/i686-run");
    let out = Command::new(env!("CARGO"))
        .args(["test", "--locked", "--features", "std", "--target", I686])
        .args([
            "--lib",
            "--test",
            "malformed_blobs_are_errors",
            "--test",
            "golden_blob",
        ])
        .args(["--manifest-path", manifest, "--target-dir", target_dir])
        .env_remove("RUSTFLAGS")
        .output()
        .expect("run cargo");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "dt-runtime's tests fail as 32-bit code:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("a_shape_that_wraps_a_32_bit_usize_is_refused ... ok"),
        "the 32-bit run did not check the wrapping shape:\n{stdout}"
    );
}
