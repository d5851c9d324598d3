//! `compress`, `inspect`, `predict`, `eval --policy FILE` and `bench runtime` as a user runs
//! them, on a small checkpoint, including the bad-input paths.

use std::path::{Path, PathBuf};
mod common;

use std::process::Output;

use common::{
    compress, eval_json, fails, int4_blob, ok_text as ok, small_checkpoint, tinydt, workdir,
};
use dt_model::{Checkpoint, DtConfig, Normalization};

fn context_file(dir: &Path) -> PathBuf {
    let states: Vec<Vec<f32>> = (0..3)
        .map(|i| {
            (0..17)
                .map(|j| ((i * 17 + j) as f32 * 0.37).sin())
                .collect()
        })
        .collect();
    let actions: Vec<Vec<f32>> = (0..3)
        .map(|i| (0..8).map(|j| ((i * 8 + j) as f32 * 0.11).cos()).collect())
        .collect();
    let v = serde_json::json!({"states": states, "actions": actions, "returns_to_go": [90.0, 88.5, 87.0], "timesteps": [5, 6, 7]});
    let path = dir.join("context.json");
    std::fs::write(&path, v.to_string()).unwrap();
    path
}

fn action(out: &Output) -> Vec<f64> {
    let v: serde_json::Value = serde_json::from_str(&ok(out)).unwrap();
    v["action"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

#[test]
fn compress_inspect_predict_agree() {
    let d = workdir("compress_inspect_predict");
    let ck = small_checkpoint(&d);
    let (fp32, int4) = (d.join("fp32.tdt"), d.join("int4.tdt"));
    let ck_s = ck.to_str().unwrap();
    let v: serde_json::Value =
        serde_json::from_str(&ok(&compress(&ck, &fp32, &["--json"]))).unwrap();
    assert_eq!(
        v["file_bytes"].as_u64().unwrap(),
        std::fs::metadata(&fp32).unwrap().len()
    );
    let w: serde_json::Value =
        serde_json::from_str(&ok(&compress(&ck, &int4, &["--bits", "4", "--json"]))).unwrap();
    assert!(w["size_reduction"].as_f64().unwrap() > 0.7, "{w}");
    assert!(w["file_bytes"].as_u64() < v["file_bytes"].as_u64());
    assert_eq!(w["params"], v["params"]);
    assert!(!d.join("int4.tdt.partial").exists());

    let info: serde_json::Value =
        serde_json::from_str(&ok(&tinydt(&["inspect", int4.to_str().unwrap(), "--json"]))).unwrap();
    assert_eq!(info["tensors"].as_array().unwrap().len(), 9 + 12 * 2 + 4);
    assert_eq!(
        info["blob_bytes"].as_u64().unwrap(),
        std::fs::metadata(&int4).unwrap().len()
    );
    assert!(info["tensors"][0]["encoding"]
        .as_str()
        .unwrap()
        .starts_with("int4"));
    assert!(
        ok(&tinydt(&["inspect", int4.to_str().unwrap()])).contains("encoder.h.1.mlp.c_proj.weight")
    );

    let ctx = context_file(&d);
    let ctx_s = ctx.to_str().unwrap();
    let predict = |model: &str, extra: &[&str]| {
        let mut args = vec!["predict", "--model", model, "--context", ctx_s, "--json"];
        args.extend_from_slice(extra);
        action(&tinydt(&args))
    };
    let candle = predict(ck_s, &[]);
    let runtime = predict(fp32.to_str().unwrap(), &[]);
    let portable = predict(fp32.to_str().unwrap(), &["--portable"]);
    assert_eq!(candle.len(), 8);
    for ((c, r), p) in candle.iter().zip(&runtime).zip(&portable) {
        assert!(
            (c - r).abs() <= 1e-5 * c.abs().max(1.0),
            "{candle:?} vs {runtime:?}"
        );
        assert!(
            (c - p).abs() <= 1e-5 * c.abs().max(1.0),
            "{candle:?} vs {portable:?}"
        );
    }
    assert_eq!(predict(int4.to_str().unwrap(), &[]).len(), 8);
}

#[test]
fn eval_runs_a_blob_and_a_checkpoint() {
    let d = workdir("eval_models");
    let (ck, blob) = int4_blob(&d);
    let blob_s = blob.to_str().unwrap();
    for policy in [blob_s, ck.to_str().unwrap()] {
        let args = [
            "--episodes",
            "2",
            "--target-return",
            "150",
            "--no-randomization",
        ];
        let v: serde_json::Value = serde_json::from_str(&eval_json(policy, &args)).unwrap();
        assert_eq!(v["reward"]["n"], 2);
    }
    // Lockstep batches and threads change nothing: the same JSON, byte for byte.
    let run = |batch: &str, threads: &str| {
        let args = [
            "--episodes",
            "5",
            "--seed",
            "4",
            "--batch",
            batch,
            "--threads",
            threads,
        ];
        eval_json(blob_s, &args)
    };
    let one = run("1", "1");
    assert_eq!(run("4", "2"), one);
    assert_eq!(run("3", "2"), one);
    // A silly thread count is lowered, with a note, not a crash.
    let out = tinydt(&[
        "eval",
        "--policy",
        blob.to_str().unwrap(),
        "--episodes",
        "2",
        "--threads",
        "99999",
        "--json",
    ]);
    ok(&out);
    assert!(String::from_utf8_lossy(&out.stderr).contains("--threads 99999 lowered to 2"));
    // Without --target-return: the model's return scale (training's best demonstration return).
    eval_json(blob_s, &["--episodes", "1"]);
    // A model without normalisation (as transformers saves one) has no default.
    let bare_dir = workdir("eval_bare");
    let cfg = DtConfig {
        context: 2,
        hidden: 16,
        n_layer: 1,
        n_head: 1,
        mlp: 32,
        ..DtConfig::quick()
    };
    let bare = bare_dir.join("bare.safetensors");
    Checkpoint::init(&cfg, Normalization::identity(17, 8), 1)
        .unwrap()
        .save(&bare)
        .unwrap();
    fails(
        &tinydt(&[
            "eval",
            "--policy",
            bare.to_str().unwrap(),
            "--episodes",
            "1",
        ]),
        "--target-return",
    );
}

#[test]
fn bench_runtime_reports_every_field() {
    let d = workdir("bench_runtime");
    let (_, blob) = int4_blob(&d);
    let v: serde_json::Value = serde_json::from_str(&ok(&tinydt(&[
        "bench",
        "runtime",
        "--model",
        blob.to_str().unwrap(),
        "--iterations",
        "14",
        "--json",
    ])))
    .unwrap();
    for key in [
        "us_per_action",
        "portable_us_per_action",
        "candle_us_per_action",
        "blob_bytes",
        "scratch_bytes",
        "macs_per_action",
    ] {
        assert!(v[key].is_number(), "{key} missing in {v}");
    }
    // Fractions of the best peak probe of the run: positive wherever they are measured.
    for key in [
        "peak_gmacs_per_sec",
        "fraction_of_peak",
        "batched_fraction_of_peak",
        "best_fraction_of_peak",
    ] {
        assert!(v[key].as_f64().is_some_and(|f| f > 0.0), "{key}: {v}");
    }
    // The fastest of the 7 runs is no slower than their median.
    let (best, median) = (
        v["best_us_per_action"].as_f64(),
        v["us_per_action"].as_f64(),
    );
    assert!(best.unwrap() <= median.unwrap(), "{v}");
    let (best, median) = (
        v["q8_best_us_per_action"].as_f64(),
        v["q8_us_per_action"].as_f64(),
    );
    assert!(best.unwrap() <= median.unwrap(), "{v}");
    // The ESP32 figure is measured on the emulated board, or says why not.
    match v["esp32"].as_object() {
        Some(b) => {
            assert!(
                b["instructions_per_action"].as_u64().unwrap() > 10_000,
                "{v}"
            );
            assert!(b["esp32_ms"].as_f64().unwrap() > 0.0, "{v}");
        }
        None => {
            let why = v["esp32_not_measured"].as_str().unwrap();
            eprintln!("SKIPPED the board run in bench_runtime_reports_every_field: {why}");
        }
    }
    assert!(v["max_abs_diff_vs_candle"].as_f64().unwrap() <= 1e-5);
}

#[test]
fn bench_runtime_measures_the_kernel_it_is_asked_for() {
    let d = workdir("bench_runtime_kernel");
    let (_, blob) = int4_blob(&d);
    let bench = |kernel: &str| {
        let model = blob.to_str().unwrap();
        tinydt(&[
            "bench",
            "runtime",
            "--model",
            model,
            "--iterations",
            "7",
            "--no-board",
            "--kernel",
            kernel,
            "--json",
        ])
    };
    // The portable kernel runs everywhere and has no int8 panels, so no int8 peak.
    let v: serde_json::Value = serde_json::from_str(&ok(&bench("portable"))).unwrap();
    assert_eq!(v["kernel"], "portable", "{v}");
    assert!(v["q8_peak_gmacs_per_sec"].is_null(), "{v}");
    // A kernel with int8 panels measures its own integer multiplier's peak (`vpmaddubsw`
    // on AVX2), so its int8 path has a fraction of peak.
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2")
        && std::arch::is_x86_feature_detected!("fma")
        && std::arch::is_x86_feature_detected!("f16c")
    {
        let v: serde_json::Value = serde_json::from_str(&ok(&bench("avx2"))).unwrap();
        assert_eq!(v["kernel"], "avx2", "{v}");
        for key in ["q8_peak_gmacs_per_sec", "q8_fraction_of_peak"] {
            assert!(v[key].as_f64().is_some_and(|f| f > 0.0), "{key}: {v}");
        }
    }
    // A kernel this CPU lacks is refused in one line that names the ones it has.
    let absent = if cfg!(target_arch = "aarch64") {
        "avx2"
    } else {
        "neon"
    };
    fails(
        &bench(absent),
        "this CPU does not run that kernel; it runs portable",
    );
}

#[test]
fn bad_files_and_arguments_get_one_clear_line() {
    let d = workdir("bad_inputs");
    let (ck, blob) = int4_blob(&d);
    let mut bytes = std::fs::read(&blob).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x40;
    let bad = d.join("corrupt.tdt");
    std::fs::write(&bad, &bytes).unwrap();
    fails(
        &tinydt(&["inspect", bad.to_str().unwrap()]),
        "corrupt.tdt: CRC mismatch",
    );
    let short = d.join("short.tdt");
    std::fs::write(&short, &bytes[..100]).unwrap();
    fails(&tinydt(&["inspect", short.to_str().unwrap()]), "short.tdt");

    let ck_bytes = std::fs::read(&ck).unwrap();
    let cut = d.join("cut.safetensors");
    std::fs::write(&cut, &ck_bytes[..ck_bytes.len() - 10]).unwrap();
    let out = d.join("never.tdt");
    fails(&compress(&cut, &out, &[]), "cut.safetensors");
    assert!(!out.exists(), "no output is left behind");

    let ctx = d.join("bad_context.json");
    std::fs::write(
        &ctx,
        r#"{"states": [[1.0, 2.0]], "actions": [], "returns_to_go": [1.0], "timesteps": [0]}"#,
    )
    .unwrap();
    let predict = || {
        let (model, context) = (blob.to_str().unwrap(), ctx.to_str().unwrap());
        tinydt(&["predict", "--model", model, "--context", context])
    };
    fails(&predict(), "bad_context.json: states[0] has 2 values");
    std::fs::write(&ctx, r#"{"states": [[1.0]], "oops": 1}"#).unwrap();
    fails(&predict(), "bad_context.json");

    fails(&compress(&ck, &d.join("x.bin"), &[]), ".tdt");
    let clap = compress(&ck, &blob, &["--bits", "9"]);
    assert_eq!(clap.status.code(), Some(2));
    fails(&tinydt(&["eval", "--policy", "walk"]), "--policy walk");
}

#[test]
fn a_target_sweep_reports_achieved_against_target() {
    let d = workdir("eval_sweep");
    let (ck, blob) = int4_blob(&d);
    let demos = common::collected(&d.join("demos"), "2");
    let (blob_s, demos_s) = (blob.to_str().unwrap(), demos.to_str().unwrap());
    let text = eval_json(
        blob_s,
        &[
            "--target-sweep",
            "2",
            "--episodes",
            "1",
            "--demos",
            demos_s,
            "--probe",
            demos_s,
        ],
    );
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let points = v["points"].as_array().unwrap();
    // Two targets in the demonstrations' range, then the best and 1.25 × the best.
    assert_eq!(points.len(), 4, "{v}");
    assert_eq!(points[0]["in_range"], true);
    assert_eq!(points[3]["in_range"], false);
    let best = points[2]["target"].as_f64().unwrap();
    assert!((points[3]["target"].as_f64().unwrap() - 1.25 * best).abs() < 1e-6 * best);
    assert!(v["probe"]["windows"].as_u64().unwrap() > 0);
    assert!(v["probe"]["sensitivity"].as_f64().unwrap() >= 0.0);
    // A checkpoint sweeps too (through candle), without the blob-only probe.
    let ck_text = eval_json(
        ck.to_str().unwrap(),
        &["--target-sweep", "2", "--episodes", "1", "--demos", demos_s],
    );
    let c: serde_json::Value = serde_json::from_str(&ck_text).unwrap();
    assert!(c["probe"].is_null());
    // Nonsense is one clear error.
    let eval = |extra: &[&str]| {
        let mut args = vec!["eval", "--policy", blob_s, "--target-sweep", "2"];
        args.extend_from_slice(extra);
        tinydt(&args)
    };
    common::fails(
        &eval(&["--target-return", "5", "--demos", demos_s]),
        "--target-return",
    );
    common::fails(&eval(&["--demos", d.to_str().unwrap()]), "dataset.json");
    let trot = tinydt(&["eval", "--policy", "trot", "--target-sweep", "2"]);
    common::fails(&trot, "not a decision transformer");
}
