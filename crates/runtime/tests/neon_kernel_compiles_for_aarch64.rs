//! The NEON kernel is compiled for real aarch64 (with warnings denied), not only through the
//! scalar model of its intrinsics: `cargo check --target aarch64-unknown-linux-gnu` of this
//! crate must pass. It needs rustup's aarch64 standard library; the test installs it with
//! `rustup target add` when it is missing, and says loudly that it skipped when it cannot.

use std::path::Path;
use std::process::Command;

const TARGET: &str = "aarch64-unknown-linux-gnu";

fn target_installed() -> bool {
    let Ok(out) = Command::new("rustc").args(["--print", "sysroot"]).output() else {
        return false;
    };
    let sysroot = String::from_utf8_lossy(&out.stdout).trim().to_string();
    Path::new(&sysroot)
        .join("lib/rustlib")
        .join(TARGET)
        .join("lib")
        .is_dir()
}

#[test]
fn the_neon_kernel_compiles_for_aarch64() {
    if !target_installed() {
        let added = Command::new("rustup")
            .args(["target", "add", TARGET])
            .status()
            .map(|s| s.success())
            .unwrap_or(false);
        if !added || !target_installed() {
            eprintln!(
                "SKIPPED the_neon_kernel_compiles_for_aarch64: the {TARGET} standard library is \
                 not installed and `rustup target add {TARGET}` failed (offline, or no rustup); \
                 .ci/run installs it"
            );
            return;
        }
    }
    let manifest = concat!(env!("CARGO_MANIFEST_DIR"), "/Cargo.toml");
    let target_dir = concat!(env!("CARGO_TARGET_TMPDIR"), "/aarch64");
    let out = Command::new(env!("CARGO"))
        .args(["check", "--locked", "--features", "std", "--target", TARGET])
        .args(["--manifest-path", manifest, "--target-dir", target_dir])
        .env("RUSTFLAGS", "-D warnings")
        .output()
        .expect("run cargo");
    assert!(
        out.status.success(),
        "dt-runtime does not compile for {TARGET}:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
