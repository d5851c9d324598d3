//! dt-runtime's C ABI as firmware uses it: the static library (`crates/runtime/capi`, built as
//! its own no_std workspace) linked into a C program by the system `cc`, driving a policy step
//! by step, gives the actions `tinydt predict --portable` gives for the same contexts (within
//! 1e-5), and bad calls are error codes. Without a C compiler the test says so and skips.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::{int4_blob, ok, tinydt, workdir};

/// Asserts `out` succeeded, printing its stderr under `what` if not.
fn succeeded(out: &std::process::Output, what: &str) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "{what} ({:?}):\n{err}",
        out.status.code()
    );
}

fn have_cc() -> bool {
    Command::new("cc").arg("--version").output().is_ok()
}

/// Builds the static library and the example against it; returns the program.
fn build_example(dir: &Path) -> PathBuf {
    let capi = concat!(env!("CARGO_MANIFEST_DIR"), "/../runtime/capi");
    let target = concat!(env!("CARGO_TARGET_TMPDIR"), "/capi");
    let manifest = format!("{capi}/Cargo.toml");
    let mut args = vec![
        "build",
        "--release",
        "--locked",
        "--manifest-path",
        &manifest,
    ];
    args.extend(["--target-dir", target]);
    let out = Command::new(env!("CARGO"))
        .args(&args)
        .env_remove("RUSTFLAGS")
        .output()
        .expect("run cargo");
    succeeded(&out, "the C ABI library does not build");
    let program = dir.join("act");
    let (include, source) = (
        format!("-I{capi}/include"),
        format!("{capi}/examples/act.c"),
    );
    let lib = format!("{target}/release/libdt_runtime_capi.a");
    let out = Command::new("cc")
        .args([
            "-O2", "-Wall", "-Wextra", "-Werror", &include, &source, &lib, "-lm", "-o",
        ])
        .arg(&program)
        .output()
        .expect("run cc");
    succeeded(&out, "cc cannot build the example against the library");
    program
}

#[test]
fn a_c_program_acts_as_tinydt_predict_does() {
    if !have_cc() {
        eprintln!("SKIPPED a_c_program_acts_as_tinydt_predict_does: no C compiler `cc` on PATH");
        return;
    }
    let d = workdir("c_abi");
    let program = build_example(&d);
    let (_, blob) = int4_blob(&d);
    let target = 150.0f32;
    let out = Command::new(&program)
        .args([blob.to_str().unwrap(), "3", &target.to_string()])
        .output()
        .unwrap();
    succeeded(&out, "the C program failed");
    let lines: Vec<serde_json::Value> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 3);
    let floats = |v: &serde_json::Value| -> Vec<f32> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap() as f32)
            .collect()
    };
    let mut rtg = target;
    let (mut states, mut actions, mut returns) = (Vec::new(), Vec::new(), Vec::new());
    for (t, line) in lines.iter().enumerate() {
        if t > 0 {
            rtg -= line["reward"].as_f64().unwrap() as f32;
        }
        states.push(floats(&line["observation"]));
        returns.push(rtg);
        let context = serde_json::json!({
            "states": states, "actions": actions, "returns_to_go": returns,
            "timesteps": (0..=t).collect::<Vec<_>>(),
        });
        let ctx = d.join(format!("ctx{t}.json"));
        std::fs::write(&ctx, context.to_string()).unwrap();
        let (model, context) = (blob.to_str().unwrap(), ctx.to_str().unwrap());
        let args = [
            "predict",
            "--model",
            model,
            "--context",
            context,
            "--portable",
            "--json",
        ];
        let want = floats(&ok(&tinydt(&args))["action"]);
        let got = floats(&line["action"]);
        assert_eq!(
            (got.len(), want.len()),
            (8, 8),
            "step {t}: {got:?} vs {want:?}"
        );
        for (g, w) in got.iter().zip(&want) {
            assert!(
                (g - w).abs() <= 1e-5 * w.abs().max(1.0),
                "step {t}: C {got:?} vs {want:?}"
            );
        }
        actions.push(got);
    }
    // A corrupted blob is a negative code and a message, not a crash.
    let mut bytes = std::fs::read(&blob).unwrap();
    bytes[20] ^= 0xff;
    let bad = d.join("bad.tdt");
    std::fs::write(&bad, bytes).unwrap();
    let out = Command::new(&program)
        .args([bad.to_str().unwrap(), "1", "1"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("CRC mismatch"));
}
