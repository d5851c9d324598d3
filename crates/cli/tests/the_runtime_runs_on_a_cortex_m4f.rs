//! dt-runtime on a microcontroller: `crates/runtime/mcu/run-qemu.sh` builds the bare-metal
//! program for a Cortex-M4F, runs a blob's forward pass in QEMU's mps2-an386 machine and
//! compares the action with `tinydt predict --portable`: within 1e-4, with the instructions one
//! action took. Without QEMU, python3 or rustup's thumbv7em target the test says so and skips
//! (.ci/run installs them).

mod common;

use std::process::Command;

use common::{int4_blob, workdir};

fn have(program: &str, arg: &str) -> bool {
    Command::new(program).arg(arg).output().is_ok()
}

#[test]
fn a_blob_acts_on_a_cortex_m4f_as_on_the_host() {
    let target = "thumbv7em-none-eabihf";
    let sysroot = Command::new("rustc").args(["--print", "sysroot"]).output();
    let installed = sysroot.is_ok_and(|o| {
        let root = String::from_utf8_lossy(&o.stdout).trim().to_string();
        std::path::Path::new(&root)
            .join("lib/rustlib")
            .join(target)
            .is_dir()
    });
    let missing: Vec<&str> = [
        (!have("qemu-system-arm", "--version")).then_some("qemu-system-arm"),
        (!have("python3", "--version")).then_some("python3"),
        (!installed).then_some("rustup's thumbv7em-none-eabihf target"),
    ]
    .into_iter()
    .flatten()
    .collect();
    if !missing.is_empty() {
        eprintln!("SKIPPED a_blob_acts_on_a_cortex_m4f_as_on_the_host: no {missing:?}");
        return;
    }
    let d = workdir("cortex_m4f");
    let (_, blob) = int4_blob(&d);
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../runtime/mcu/run-qemu.sh");
    let out = Command::new(script)
        .arg(&blob)
        .env("TINYDT", env!("CARGO_BIN_EXE_tinydt"))
        .env(
            "CARGO_TARGET_DIR",
            concat!(env!("CARGO_TARGET_TMPDIR"), "/mcu"),
        )
        .env_remove("RUSTFLAGS")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "run-qemu.sh failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["target"], "thumbv7em-none-eabihf");
    assert!(v["max_abs_diff"].as_f64().unwrap() <= 1e-4, "{v}");
    assert!(
        v["instructions_per_action"].as_u64().unwrap() > 10_000,
        "{v}"
    );
    assert_eq!(v["action"].as_array().unwrap().len(), 8);
    // A policy step that carries block 0's projections does less than a whole pass.
    let (whole, step) = (
        v["instructions_per_action"].as_u64().unwrap(),
        v["policy_instructions_per_action"].as_u64().unwrap(),
    );
    assert!(step > 10_000 && step < whole, "{v}");
}
