//! `tinydt train` as a user runs it: the checkpoint, its config.json, the loss log and plot;
//! `--resume` continuing exactly; the BC baseline; `eval` of both; and clear errors.

use std::path::{Path, PathBuf};
mod common;

use std::process::Output;

use common::{collected, eval_json, fails_with, ok, tinydt, workdir as fresh};

/// Two demonstrations, collected once for the whole test binary.
fn demos() -> PathBuf {
    collected(
        &Path::new(env!("CARGO_TARGET_TMPDIR")).join("train_demos"),
        "2",
    )
}

fn train(data: &Path, out: &Path, extra: &[&str]) -> Output {
    let (data, out) = (data.to_str().unwrap(), out.to_str().unwrap());
    let mut args = vec!["train", "--data", data, "--out", out];
    args.extend(["--batch-size", "8", "--checkpoint-every", "5", "--json"]);
    args.extend_from_slice(extra);
    tinydt(&args)
}

#[test]
fn train_writes_a_checkpoint_log_and_plot_and_resumes_exactly() {
    let data = demos();
    let d = fresh("train_dt");
    let straight = d.join("straight.safetensors");
    let v = ok(&train(&data, &straight, &["--steps", "12"]));
    assert_eq!(v["steps"], 12);
    assert_eq!(v["kind"], "dt");
    assert!(v["final_loss"].as_f64().unwrap().is_finite());
    assert!(d.join("config.json").exists());
    let csv = std::fs::read_to_string(d.join("straight.loss.csv")).unwrap();
    assert_eq!(csv.lines().count(), 13, "header + one row a step");
    let svg = std::fs::read_to_string(d.join("straight.loss.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("<polyline"));
    assert!(d.join("straight.state.safetensors").exists());
    let leftovers = dt_files::partials_in(&d).unwrap();
    assert!(leftovers.is_empty(), "{leftovers:?}");

    // 7 steps, then --resume to 12: the same bytes as 12 straight.
    let split = d.join("split.safetensors");
    ok(&train(&data, &split, &["--steps", "7"]));
    ok(&train(&data, &split, &["--steps", "12", "--resume"]));
    assert_eq!(
        std::fs::read(&split).unwrap(),
        std::fs::read(&straight).unwrap(),
        "resumed run matches"
    );
    assert_eq!(
        std::fs::read_to_string(d.join("split.loss.csv")).unwrap(),
        csv
    );

    // The trained model drives the simulator, conditioned on the best demonstration return.
    let e: serde_json::Value =
        serde_json::from_str(&eval_json(straight.to_str().unwrap(), &["--episodes", "1"])).unwrap();
    assert_eq!(e["reward"]["n"], 1);
}

#[test]
fn the_bc_baseline_trains_and_evaluates() {
    let data = demos();
    let d = fresh("train_bc");
    let out = d.join("bc.safetensors");
    let v = ok(&train(
        &data,
        &out,
        &["--model", "bc", "--steps", "10", "--bc-top", "0.5"],
    ));
    assert_eq!(v["kind"], "bc");
    assert_eq!(v["episodes"], 1, "the best half of two episodes");
    assert!(
        !d.join("config.json").exists(),
        "BC is not a transformers model"
    );
    let e: serde_json::Value =
        serde_json::from_str(&eval_json(out.to_str().unwrap(), &["--episodes", "1"])).unwrap();
    assert_eq!(e["reward"]["n"], 1);
    // predict needs a decision transformer, and says so.
    let ctx = d.join("ctx.json");
    std::fs::write(
        &ctx,
        r#"{"states": [[0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,9.8]], "actions": [], "returns_to_go": [1], "timesteps": [0]}"#,
    )
    .unwrap();
    let (model, context) = (out.to_str().unwrap(), ctx.to_str().unwrap());
    let predict = tinydt(&["predict", "--model", model, "--context", context]);
    fails_with(&predict, "behaviour-cloning checkpoint");
}

#[test]
fn bad_training_input_is_one_clear_error() {
    let d = fresh("train_bad");
    let empty = d.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let out = d.join("m.safetensors");
    fails_with(&train(&empty, &out, &["--steps", "2"]), "no episode files");
    fails_with(
        &train(&d.join("missing"), &out, &["--steps", "2"]),
        "missing",
    );
    let broken = d.join("broken");
    std::fs::create_dir_all(&broken).unwrap();
    std::fs::write(broken.join("episode-000000.mcap"), b"not an mcap file").unwrap();
    fails_with(
        &train(&broken, &out, &["--steps", "2"]),
        "episode-000000.mcap",
    );
    let data = demos();
    fails_with(
        &train(&data, &d.join("m.bin"), &["--steps", "2"]),
        ".safetensors",
    );
    fails_with(
        &train(&data, &out, &["--steps", "2", "--resume"]),
        "nothing to resume",
    );
    fails_with(
        &train(&data, &out, &["--steps", "2", "--lr=-1"]),
        "learning rate",
    );
    // A return horizon longer than an episode is refused before training, not at export.
    fails_with(
        &train(&data, &out, &["--steps", "2", "--return-horizon", "5000"]),
        "return horizon 5000",
    );
    assert!(!out.exists(), "no output after a failure");
}
