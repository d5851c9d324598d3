//! dt-runtime's C ABI as firmware uses it: the static library (`crates/runtime/capi`, built as
//! its own no_std workspace) linked into a C program by the system `cc`, driving a policy step
//! by step, gives the actions `tinydt predict --portable` gives for the same contexts (within
//! 1e-5), and bad calls are error codes; the velocity estimator through the same library gives
//! dt-runtime's estimates. Without a C compiler the tests say so and skip.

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

/// Where the C programs are built for and how they run: the host's `cc`, or a cross compiler
/// with the emulator that runs its programs.
struct Toolchain {
    /// rustup's target for the library (`None`: the host).
    target: Option<&'static str>,
    cc: &'static str,
    /// The program and arguments a built program runs under (empty: run it directly).
    runner: Vec<&'static str>,
}

/// Where Debian's `libc6-arm64-cross` puts the aarch64 C library and loader (QEMU's `-L`).
const AARCH64_SYSROOT: &str = "/usr/aarch64-linux-gnu";

fn runs(program: &str) -> bool {
    Command::new(program).arg("--version").output().is_ok()
}

impl Toolchain {
    /// The host's `cc`, if there is one (else why the test `test` skips).
    fn host(test: &str) -> Option<Toolchain> {
        if !runs("cc") {
            eprintln!("SKIPPED {test}: no C compiler `cc` on PATH");
            return None;
        }
        Some(Toolchain {
            target: None,
            cc: "cc",
            runner: Vec::new(),
        })
    }

    /// A Raspberry Pi's: aarch64 Linux, under `qemu-aarch64` (else why `test` skips).
    fn aarch64(test: &str) -> Option<Toolchain> {
        let target = "aarch64-unknown-linux-gnu";
        let sysroot = Command::new("rustc")
            .args(["--print", "sysroot"])
            .output()
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
            .unwrap_or_default();
        let std_lib = Path::new(&sysroot).join("lib/rustlib").join(target);
        let cc = "aarch64-linux-gnu-gcc";
        let sysroot = Path::new(AARCH64_SYSROOT).is_dir();
        if !std_lib.is_dir() || !runs(cc) || !runs("qemu-aarch64") || !sysroot {
            eprintln!(
                "SKIPPED {test}: needs rustup's {target} target, {cc} and qemu-aarch64 with \
                 the aarch64 C library in {AARCH64_SYSROOT} (rustup target add {target}; \
                 Debian: apt-get install qemu-user gcc-aarch64-linux-gnu); .ci/run installs them"
            );
            return None;
        }
        Some(Toolchain {
            target: Some(target),
            cc,
            runner: vec!["qemu-aarch64", "-L", AARCH64_SYSROOT],
        })
    }

    /// A command that runs `program`.
    fn command(&self, program: &Path) -> Command {
        match self.runner.split_first() {
            None => Command::new(program),
            Some((emulator, args)) => {
                let mut cmd = Command::new(emulator);
                cmd.args(args).arg(program);
                cmd
            }
        }
    }
}

/// Builds the static library and the example `name` (`examples/NAME.c`) against it with
/// `tc`; returns the program.
fn build_example(dir: &Path, name: &str, tc: &Toolchain) -> PathBuf {
    let capi = concat!(env!("CARGO_MANIFEST_DIR"), "/../runtime/capi");
    let target_dir = concat!(env!("CARGO_TARGET_TMPDIR"), "/capi");
    let manifest = format!("{capi}/Cargo.toml");
    let mut args = vec![
        "build",
        "--release",
        "--locked",
        "--manifest-path",
        &manifest,
    ];
    args.extend(["--target-dir", target_dir]);
    if let Some(target) = tc.target {
        args.extend(["--target", target]);
    }
    let out = Command::new(env!("CARGO"))
        .args(&args)
        .env_remove("RUSTFLAGS")
        .output()
        .expect("run cargo");
    succeeded(&out, "the C ABI library does not build");
    let program = dir.join(name);
    let (include, source) = (
        format!("-I{capi}/include"),
        format!("{capi}/examples/{name}.c"),
    );
    let lib = match tc.target {
        Some(target) => format!("{target_dir}/{target}/release/libdt_runtime_capi.a"),
        None => format!("{target_dir}/release/libdt_runtime_capi.a"),
    };
    let out = Command::new(tc.cc)
        .args([
            "-O2", "-Wall", "-Wextra", "-Werror", &include, &source, &lib, "-lm", "-o",
        ])
        .arg(&program)
        .output()
        .expect("run the C compiler");
    succeeded(
        &out,
        "the C compiler cannot build the example against the library",
    );
    program
}

#[test]
fn a_c_program_acts_as_tinydt_predict_does() {
    if let Some(tc) = Toolchain::host("a_c_program_acts_as_tinydt_predict_does") {
        acts_as_predict(&tc, "c_abi");
    }
}

#[test]
fn a_c_program_on_a_raspberry_pi_acts_as_tinydt_predict_does() {
    if let Some(tc) =
        Toolchain::aarch64("a_c_program_on_a_raspberry_pi_acts_as_tinydt_predict_does")
    {
        acts_as_predict(&tc, "c_abi_aarch64");
    }
}

/// The example `act` built with `tc` steps a policy as `tinydt predict --portable` acts on the
/// same contexts, and a corrupted blob is an error code.
fn acts_as_predict(tc: &Toolchain, name: &str) {
    let d = workdir(name);
    let program = build_example(&d, "act", tc);
    let (_, blob) = int4_blob(&d);
    let target = 150.0f32;
    let out = tc
        .command(&program)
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
        // The example's memory holds the carry: from step 1 on the policy projects only the
        // new tokens, and acts as a whole pass over its window still.
        assert_eq!(line["carrying"], true, "step {t}");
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
    let out = tc
        .command(&program)
        .args([bad.to_str().unwrap(), "1", "1"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("CRC mismatch"));
}

#[test]
fn a_c_program_estimates_the_velocity_dt_runtime_does() {
    if let Some(tc) = Toolchain::host("a_c_program_estimates_the_velocity_dt_runtime_does") {
        estimates_as_dt_runtime(&tc, "c_abi_estimator");
    }
}

#[test]
fn a_c_program_on_a_raspberry_pi_estimates_the_velocity_dt_runtime_does() {
    let test = "a_c_program_on_a_raspberry_pi_estimates_the_velocity_dt_runtime_does";
    if let Some(tc) = Toolchain::aarch64(test) {
        estimates_as_dt_runtime(&tc, "c_abi_estimator_aarch64");
    }
}

/// The example `estimate` built with `tc` gives dt-runtime's velocity estimates.
fn estimates_as_dt_runtime(tc: &Toolchain, name: &str) {
    let d = workdir(name);
    let program = build_example(&d, "estimate", tc);
    // A trot-like sweep of the joints with a swaying body, 300 periods.
    let balance = std::f32::consts::FRAC_PI_6;
    let inputs: Vec<[f32; 14]> = (0..300)
        .map(|t| {
            let phase = t as f32 * 0.02 * std::f32::consts::TAU / 0.5;
            let mut v = [0.0f32; 14];
            v[..3].copy_from_slice(&[0.2 * phase.sin(), 0.3 * phase.cos(), 0.05]);
            v[3..6].copy_from_slice(&[0.4 * phase.cos(), 0.1, 9.81 + 0.8 * phase.sin()]);
            for leg in 0..4 {
                let s = if leg % 2 == 0 { 1.0 } else { -1.0 };
                v[6 + leg] = balance + 0.25 * s * phase.sin();
                v[10 + leg] = balance + 0.3 * (s * phase.cos()).max(0.0);
            }
            v
        })
        .collect();
    let text: String = inputs
        .iter()
        .map(|v| v.map(|x| format!("{x:.9e}")).join(" ") + "\n")
        .collect();
    let mut child = tc
        .command(&program)
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    use std::io::Write;
    child
        .stdin
        .take()
        .unwrap()
        .write_all(text.as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    succeeded(&out, "the C estimator failed");
    let got: Vec<Vec<f64>> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(got.len(), inputs.len() - 1);
    // The same inputs, as the text carried them, through dt-runtime itself.
    let parsed: Vec<Vec<f32>> = text
        .lines()
        .map(|l| l.split(' ').map(|x| x.parse().unwrap()).collect())
        .collect();
    let mut e = dt_runtime::VelocityEstimator::bittle();
    let three = |v: &[f32]| [v[0], v[1], v[2]];
    let joints = |v: &[f32]| -> [f32; 8] { v[6..14].try_into().unwrap() };
    e.reset(three(&parsed[0][3..]), &joints(&parsed[0]))
        .unwrap();
    let mut moved = 0.0f64;
    for (t, (line, c)) in parsed[1..].iter().zip(&got).enumerate() {
        let want = e.update(three(line), three(&line[3..]), &joints(line));
        for i in 0..3 {
            assert!(
                (c[i] - want[i] as f64).abs() <= 1e-6,
                "period {t}: C {c:?} vs {want:?}"
            );
        }
        moved += (want[0] as f64).abs();
    }
    assert!(moved > 1.0, "the sweep should move the estimate: {moved}");
}
