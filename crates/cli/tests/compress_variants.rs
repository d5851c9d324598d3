//! `tinydt compress` for the paper's variants as a user runs them: pruning (P), P+Q, Q+P,
//! fine-tuning after pruning (P+FT+Q) and quantization-aware fine-tuning, each blob
//! evaluated through dt-runtime; and clear errors for options that do not fit together.

use std::path::{Path, PathBuf};
mod common;

use std::process::Output;

use common::{collected, fails_with, ok, tinydt};

/// Two demonstrations and a decision transformer trained a few steps on them, made once.
fn setup() -> (PathBuf, PathBuf) {
    static ONCE: std::sync::Once = std::sync::Once::new();
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join("compress_variants");
    let (data, model) = (d.join("demos"), d.join("models").join("dt.safetensors"));
    ONCE.call_once(|| {
        let _ = std::fs::remove_dir_all(&d);
        collected(&data, "2");
        let (data, out) = (data.to_str().unwrap(), model.to_str().unwrap());
        let mut args = vec!["train", "--data", data, "--out", out];
        args.extend(["--steps", "10", "--batch-size", "8", "--json"]);
        ok(&tinydt(&args));
    });
    (data, model)
}

fn compress(model: &Path, out: &Path, extra: &[&str]) -> Output {
    common::compress(model, out, &[&["--json"], extra].concat())
}

#[test]
fn every_variant_writes_a_blob_that_runs() {
    let (data, model) = setup();
    let dir = model.parent().unwrap().to_path_buf();
    let fp32 = ok(&compress(&model, &dir.join("fp32.tdt"), &[]));
    let prune = ["--prune-unstructured", "0.3", "--prune-structured", "0.25"];
    let p = ok(&compress(&model, &dir.join("p.tdt"), &prune));
    // 25% of 256 neurons leave each block; a third of the rest of the connections are zero.
    assert_eq!(p["layers"][0]["mlp"], 192);
    assert!(p["params"].as_u64() < fp32["params"].as_u64());
    assert!(p["sparsity"].as_f64().unwrap() > 0.1);
    let pq: Vec<&str> = prune.iter().copied().chain(["--bits", "4"]).collect();
    let pq4 = ok(&compress(&model, &dir.join("pq4.tdt"), &pq));
    assert!(pq4["file_bytes"].as_u64() < p["file_bytes"].as_u64());
    let qp: Vec<&str> = pq.iter().copied().chain(["--order", "qp"]).collect();
    let q4p = ok(&compress(&model, &dir.join("q4p.tdt"), &qp));
    assert_eq!(q4p["prune"]["order"], "qp");
    let ft: Vec<&str> = pq
        .iter()
        .copied()
        .chain(["--data", data.to_str().unwrap(), "--finetune-steps", "4"])
        .collect();
    let pftq = ok(&compress(&model, &dir.join("pftq4.tdt"), &ft));
    assert_eq!(pftq["finetune_steps"], 4);
    assert!(pftq["finetune_final_loss"].as_f64().unwrap().is_finite());
    // Fine-tuning held the pruned weights at zero: the structure is unchanged.
    assert_eq!(pftq["layers"], pq4["layers"]);
    assert!(pftq["sparsity"].as_f64().unwrap() >= pq4["sparsity"].as_f64().unwrap() - 1e-9);
    // Without --finetune-steps, --data means 20% of the model's own 10 training steps.
    let data_s = data.to_str().unwrap();
    let args = ["--bits", "4", "--prune-unstructured", "0.2"];
    let args = [&args[..], &["--data", data_s]].concat();
    let default_ft = ok(&compress(&model, &dir.join("pft_default.tdt"), &args));
    assert_eq!(default_ft["finetune_steps"], 2);
    let qat = ok(&compress(
        &model,
        &dir.join("qat4.tdt"),
        &[
            "--bits",
            "4",
            "--qat",
            "--data",
            data_s,
            "--finetune-steps",
            "3",
        ],
    ));
    assert_eq!(qat["qat"], true);
    for name in ["fp32", "p", "pq4", "q4p", "pftq4", "qat4"] {
        let blob = dir.join(format!("{name}.tdt"));
        let e = ok(&tinydt(&[
            "eval",
            "--policy",
            blob.to_str().unwrap(),
            "--episodes",
            "1",
            "--json",
        ]));
        assert_eq!(e["reward"]["n"], 1, "{name}");
    }
}

#[test]
fn options_that_do_not_fit_are_one_clear_error() {
    let (data, model) = setup();
    let out = model.parent().unwrap().join("bad.tdt");
    fails_with(
        &compress(&model, &out, &["--prune-structured", "1.5"]),
        "--prune-structured",
    );
    fails_with(
        &compress(&model, &out, &["--qat", "--data", data.to_str().unwrap()]),
        "needs --bits",
    );
    fails_with(
        &compress(&model, &out, &["--bits", "4", "--qat"]),
        "--finetune-steps",
    );
    fails_with(
        &compress(&model, &out, &["--finetune-steps", "3"]),
        "--data",
    );
    fails_with(
        &compress(&model, &out, &["--order", "qp"]),
        "--order qp needs --bits",
    );
    assert!(!out.exists(), "no blob after a failure");
}
