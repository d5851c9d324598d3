//! Helpers the CLI tests share: run `tinydt`, read its output, expect one clear error, make
//! scratch folders and small models, run the robot emulator.
#![allow(dead_code)] // each test binary uses its own subset

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use dt_model::{Checkpoint, DtConfig, Normalization};

/// Runs the built `tinydt` with `args`.
pub fn tinydt(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_tinydt"))
        .args(args)
        .output()
        .expect("tinydt runs")
}

/// Asserts success and returns stdout.
pub fn ok_text(out: &Output) -> String {
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout.clone()).unwrap()
}

/// Asserts success and parses stdout as JSON.
pub fn ok(out: &Output) -> serde_json::Value {
    serde_json::from_str(&ok_text(out)).unwrap()
}

/// Asserts failure with one stderr line containing `needle`.
pub fn fails_with(out: &Output, needle: &str) {
    assert!(!out.status.success(), "expected a failure");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(needle), "stderr: {err}");
    assert_eq!(err.trim().lines().count(), 1, "one error line: {err}");
}

/// Asserts exit code 1 with one stderr line containing `needle`.
pub fn fails(out: &Output, needle: &str) {
    assert_eq!(
        out.status.code(),
        Some(1),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    fails_with(out, needle);
}

/// A fresh, empty scratch folder `name` under the test target directory.
pub fn workdir(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A small decision transformer (K 4, hidden 32, 2 blocks) saved in `dir`.
pub fn small_checkpoint(dir: &Path) -> PathBuf {
    let cfg = DtConfig {
        context: 4,
        hidden: 32,
        n_layer: 2,
        n_head: 2,
        mlp: 64,
        max_ep_len: 1000,
        ..DtConfig::quick()
    };
    let mut norm = Normalization::identity(17, 8);
    norm.return_scale = 100.0;
    let ck = Checkpoint::init(&cfg, norm, 3).unwrap();
    let path = dir.join("model.safetensors");
    ck.save(&path).unwrap();
    path
}

/// `tinydt compress --model MODEL --out OUT EXTRA...`.
pub fn compress(model: &Path, out: &Path, extra: &[&str]) -> Output {
    let (model, out) = (model.to_str().unwrap(), out.to_str().unwrap());
    let mut args = vec!["compress", "--model", model, "--out", out];
    args.extend_from_slice(extra);
    tinydt(&args)
}

/// The small checkpoint and its int4 blob, in `dir`.
pub fn int4_blob(dir: &Path) -> (PathBuf, PathBuf) {
    let ck = small_checkpoint(dir);
    let blob = dir.join("m.tdt");
    ok_text(&compress(&ck, &blob, &["--bits", "4"]));
    (ck, blob)
}

/// `tinydt eval --policy POLICY EXTRA... --json`, which must succeed.
pub fn eval_json(policy: &str, extra: &[&str]) -> String {
    let mut args = vec!["eval", "--policy", policy];
    args.extend_from_slice(extra);
    args.push("--json");
    ok_text(&tinydt(&args))
}

/// `episodes` demonstrations collected into `dir`, afresh the first time this test binary
/// asks for `dir` (the tests of one binary run in parallel and share it).
pub fn collected(dir: &Path, episodes: &str) -> PathBuf {
    static DONE: std::sync::Mutex<Vec<PathBuf>> = std::sync::Mutex::new(Vec::new());
    let mut done = DONE.lock().unwrap_or_else(|e| e.into_inner());
    if !done.iter().any(|d| d == dir) {
        let _ = std::fs::remove_dir_all(dir);
        let out = dir.to_str().unwrap();
        ok(&tinydt(&[
            "collect",
            "--episodes",
            episodes,
            "--out",
            out,
            "--json",
        ]));
        done.push(dir.to_path_buf());
    }
    dir.to_path_buf()
}

/// A running `tinydt emulate` on `dir/bittle`, killed when dropped.
pub struct Emulated {
    child: Child,
    link: PathBuf,
    summary: PathBuf,
}

impl Emulated {
    pub fn start(dir: &Path, extra: &[&str]) -> Emulated {
        let link = dir.join("bittle");
        let summary = dir.join("emulator.json");
        let child = Command::new(env!("CARGO_BIN_EXE_tinydt"))
            .args(["emulate", "--once", "--no-randomization", "--link"])
            .arg(&link)
            .arg("--summary")
            .arg(&summary)
            .args(extra)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("tinydt emulate starts");
        let t = Instant::now();
        while !link.exists() {
            assert!(t.elapsed() < Duration::from_secs(20), "no emulator link");
            std::thread::sleep(Duration::from_millis(20));
        }
        Emulated {
            child,
            link,
            summary,
        }
    }

    pub fn port(&self) -> &str {
        self.link.to_str().unwrap()
    }

    /// Waits for `--once` to end; returns the emulator's stderr and its drives.
    pub fn finish(mut self) -> (String, serde_json::Value) {
        let t = Instant::now();
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                assert!(status.success(), "emulator failed");
                break;
            }
            assert!(
                t.elapsed() < Duration::from_secs(20),
                "emulator did not end"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
        let mut err = String::new();
        use std::io::Read;
        self.child
            .stderr
            .take()
            .unwrap()
            .read_to_string(&mut err)
            .unwrap();
        let drives = serde_json::from_slice(&std::fs::read(&self.summary).unwrap()).unwrap();
        (err, drives)
    }
}

impl Drop for Emulated {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// `tinydt drive` on `port` as the tests run it: deterministic robot, a short boot wait.
pub fn drive_command(port: &str) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_tinydt"));
    c.args([
        "drive",
        "--no-randomization",
        "--boot-wait",
        "0.2",
        "--port",
        port,
    ]);
    c
}
