//! A miniature `tinydt pipeline` (a few episodes, a few training steps) end to end: every
//! artefact exists and parses, the report's numbers are the files' numbers, a second run
//! skips every stage, and a changed option redoes only the stages after it.

use std::path::Path;
mod common;

use std::process::Output;

use common::{ok, tinydt};

use serde_json::Value;

fn json_file(p: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display())))
        .unwrap()
}

const MINI: &str =
    "gait_episodes = 1\ndemos = 3\ntrain_steps = 8\neval_episodes = 2\nbits = [4, 1]\n\
                    heldout_episodes = 1\nsweep_targets = 2\nsweep_episodes = 1\n";

fn pipeline(dir: &Path, config: &Path) -> Output {
    let (config, dir) = (config.to_str().unwrap(), dir.to_str().unwrap());
    tinydt(&["pipeline", "--config", config, "--out", dir, "--json"])
}

#[test]
fn a_miniature_pipeline_makes_every_artefact_and_they_agree() {
    let root = common::workdir("pipeline_e2e");
    let config = root.join("mini.toml");
    std::fs::write(&config, MINI).unwrap();
    let dir = root.join("run");
    let report = ok(&pipeline(&dir, &config));

    // The report on disk is the one printed; the resolved config is written and applied.
    assert_eq!(
        json_file(&dir.join("report.json"))["variants"],
        report["variants"]
    );
    let resolved: toml::Table = std::fs::read_to_string(dir.join("config.toml"))
        .unwrap()
        .parse()
        .unwrap();
    assert_eq!(resolved["demos"].as_integer(), Some(3));
    assert_eq!(resolved["preset"].as_str(), Some("quick"));
    assert_eq!(report["preset"], "quick");
    let stages: Vec<&str> = report["stages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["name"].as_str().unwrap())
        .collect();
    assert_eq!(
        stages,
        [
            "gaits",
            "collect",
            "train",
            "compress",
            "evaluate",
            "conditioning",
            "report"
        ]
    );

    // The conditioning sweep: fp32 and Q4 at the two targets, the best and past it, with the
    // probe on the held-out episode.
    let c = &report["conditioning"];
    for (i, name) in ["fp32", "q4"].iter().enumerate() {
        let p = &c["policies"][i];
        assert_eq!(p["policy"], *name);
        assert_eq!(p["points"].as_array().unwrap().len(), 4);
        assert!(p["probe"]["windows"].as_u64().unwrap() > 0);
    }
    assert!(c["demos_p10"].as_f64().unwrap() <= c["demos_p90"].as_f64().unwrap());
    assert!(dir.join("heldout/dataset.json").exists());
    assert!(dir.join("plots/conditioning.svg").exists());

    // Demonstrations.
    let mcaps = std::fs::read_dir(dir.join("demos"))
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .path()
                .extension()
                .and_then(|x| x.to_str())
                == Some("mcap")
        })
        .count();
    assert_eq!(mcaps, 3);
    assert!(dir.join("demos/dataset.json").exists());

    // Models and variants: the report's bytes are the files' bytes.
    for f in [
        "dt.safetensors",
        "config.json",
        "bc.safetensors",
        "dt.loss.csv",
        "bc.loss.csv",
    ] {
        assert!(dir.join("models").join(f).exists(), "{f}");
    }
    let fp32 = std::fs::metadata(dir.join("models/dt.safetensors"))
        .unwrap()
        .len();
    let variants = report["variants"].as_array().unwrap();
    let names: Vec<&str> = variants
        .iter()
        .map(|v| v["name"].as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        ["fp32", "q4", "q1", "p", "p_q4", "q4_p", "p_ft_q4", "qat4", "tiny", "tiny_q8"]
    );
    for v in variants {
        let name = v["name"].as_str().unwrap();
        let blob = dir.join(v["file"].as_str().unwrap());
        let bytes = std::fs::metadata(&blob).unwrap().len();
        assert_eq!(v["file_bytes"].as_u64(), Some(bytes), "{name}");
        let reduction = 1.0 - bytes as f64 / fp32 as f64;
        assert!(
            (v["size_reduction"].as_f64().unwrap() - reduction).abs() < 1e-12,
            "{name}"
        );
        let eval = json_file(&dir.join("eval").join(format!("{name}.json")));
        assert_eq!(v["reward"], eval["summary"]["reward"], "{name}");
        assert_eq!(v["reward"]["n"], 2, "{name}");
        assert!(v["us_per_action"].as_f64().unwrap() > 0.0);
        for key in ["n", "mean", "std", "median", "p25", "p75", "min", "max"] {
            assert!(v["reward"][key].is_number(), "{name}: reward.{key}");
        }
        let inspected = ok(&tinydt(&["inspect", blob.to_str().unwrap(), "--json"]));
        assert_eq!(inspected["file_bytes"].as_u64().unwrap_or(bytes), bytes);
    }
    assert!(variants[1]["file_bytes"].as_u64() < variants[0]["file_bytes"].as_u64());
    for who in ["expert", "bc"] {
        let eval = json_file(&dir.join("eval").join(format!("{who}.json")));
        assert_eq!(report[who]["reward"], eval["summary"]["reward"]);
    }
    // Every policy says how it moved, and its terms add up to its mean return.
    let policies = [&report["expert"], &report["bc"]]
        .into_iter()
        .chain(variants);
    for p in policies {
        for key in [
            "forward_speed",
            "lateral_drift",
            "heading_change",
            "distance",
        ] {
            assert!(p[key]["p25"].is_number(), "{key} in {p}");
        }
        let t = &p["terms"];
        let total: f64 = ["speed", "vertical", "tilt", "yaw", "smoothness", "clip"]
            .iter()
            .map(|k| t[*k].as_f64().unwrap())
            .sum();
        assert!(
            (total - p["reward"]["mean"].as_f64().unwrap()).abs() < 1e-6,
            "{t}"
        );
        assert_eq!(p["gait"]["duty_factor"].as_array().unwrap().len(), 4);
    }
    // The board's model: the best of its distilled students' snapshots, and every variant's
    // time on the ESP32 measured on the emulated Cortex-M4F (where QEMU is installed).
    let train = json_file(&dir.join("models/train.json"));
    let tiny = &train["tiny"]["selection"];
    let candidates = tiny["candidates"].as_array().unwrap();
    // Six snapshots of the one student the quick preset distils.
    assert_eq!(resolved["tiny_students"].as_integer(), Some(1));
    assert_eq!(candidates.len(), 6, "{tiny}");
    chosen_by_the_floor(tiny);
    // The decision transformer: its snapshots from the second half of training scored the
    // same way, the chosen one copied to dt.safetensors.
    let dt = &train["dt_selection"];
    let dt_candidates = dt["candidates"].as_array().unwrap();
    assert!(!dt_candidates.is_empty(), "{dt}");
    assert!(
        dt_candidates[0]["q4"]["forward_speed"].is_f64(),
        "the Q4 of each is scored: {dt}"
    );
    chosen_by_the_floor(dt);
    let chosen_file = dt_candidates[dt["chosen"].as_u64().unwrap() as usize]["file"]
        .as_str()
        .unwrap();
    assert_eq!(
        std::fs::read(chosen_file).unwrap(),
        std::fs::read(dir.join("models/dt.safetensors")).unwrap()
    );
    assert!(dir.join("models/board/tiny.safetensors").exists());
    assert_eq!(report["imu"], "estimated");
    for v in variants {
        match v["esp32_ms"].as_f64() {
            Some(ms) => {
                let instructions = v["instructions_per_action"].as_f64().unwrap();
                assert!((ms - instructions / 240e3).abs() < 1e-6 * ms, "{v}");
            }
            None => eprintln!(
                "SKIPPED the ESP32 figures of {}: the board run is unavailable (see the \
                 pipeline's message above: qemu-system-arm or the thumbv7em-none-eabihf target)",
                v["name"]
            ),
        }
    }
    let (tiny_ms, fp32_ms) = (
        variants.iter().find(|v| v["name"] == "tiny").unwrap()["esp32_ms"].as_f64(),
        variants[0]["esp32_ms"].as_f64(),
    );
    if let (Some(t), Some(f)) = (tiny_ms, fp32_ms) {
        assert!(t < 20.0 && t < f, "tiny {t} ms, fp32 {f} ms");
    }
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    for heading in [
        "**Q4 against fp32**",
        "## How each policy moves",
        "## Return by reward term",
        "## On the robot's board",
    ] {
        assert!(md.contains(heading), "report.md lacks {heading}");
    }
    for plot in ["return_and_speed.svg", "reward_terms.svg"] {
        assert!(dir.join("plots").join(plot).exists(), "{plot}");
    }

    // Evaluation episodes as MCAP, readable by inspect and render.
    for who in ["expert", "fp32", "q4"] {
        let ep = dir.join("eval").join(format!("{who}-episode-000000.mcap"));
        let v = ok(&tinydt(&["inspect", ep.to_str().unwrap(), "--json"]));
        assert!(v.is_object(), "{who}");
    }
    let strip = root.join("strip.svg");
    let out = tinydt(&[
        "render",
        dir.join("eval/expert-episode-000000.mcap")
            .to_str()
            .unwrap(),
        "--out",
        strip.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(std::fs::read_to_string(&strip).unwrap().contains("<line"));

    // Plots and the markdown report.
    for p in [
        "reward_per_bits.svg",
        "reward_per_combination.svg",
        "size_reduction.svg",
        "training_loss.svg",
        "filmstrip.svg",
    ] {
        let svg = std::fs::read_to_string(dir.join("plots").join(p)).unwrap();
        assert!(
            svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"),
            "{p}"
        );
    }
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    for v in variants {
        assert!(md.contains(v["label"].as_str().unwrap()));
    }
    assert!(md.contains("plots/filmstrip.svg"));

    // Again: every stage is up to date.
    let again = pipeline(&dir, &config);
    let err = String::from_utf8_lossy(&again.stderr).into_owned();
    assert_eq!(err.matches("up to date, skipped").count(), 6, "{err}");
    assert_eq!(ok(&again)["variants"], report["variants"]);

    // More evaluation episodes: evaluation runs again, and so does training, because the
    // board's students are chosen on min(eval_episodes, 16) of them (the train stamp left
    // that count out, and a test asserted the skip); the demonstrations stay.
    std::fs::write(
        &config,
        MINI.replace("eval_episodes = 2", "eval_episodes = 3"),
    )
    .unwrap();
    let more = pipeline(&dir, &config);
    let err = String::from_utf8_lossy(&more.stderr).into_owned();
    for line in [
        "[1/7] gaits: up to date",
        "[2/7] collect: up to date",
        "[3/7] train: done",
        "[5/7] evaluate: done",
    ] {
        assert!(err.contains(line), "{line}: {err}");
    }
    let more = ok(&more);
    assert_eq!(more["variants"][0]["reward"]["n"], 3);

    // A deleted blob: compress runs again, makes the same bytes, so evaluation stays skipped.
    let q1 = dir.join("models").join("q1.tdt");
    let before = std::fs::read(&q1).unwrap();
    std::fs::remove_file(&q1).unwrap();
    let redo = pipeline(&dir, &config);
    let err = String::from_utf8_lossy(&redo.stderr).into_owned();
    ok(&redo);
    assert!(err.contains("[4/7] compress: done"), "{err}");
    assert!(err.contains("[5/7] evaluate: up to date"), "{err}");
    assert!(err.contains("[6/7] conditioning: up to date"), "{err}");
    assert_eq!(std::fs::read(&q1).unwrap(), before);

    // A second training draw: only its own stages run, on the same demonstrations; the report
    // gives each policy's value in both draws and their interval.
    let (c, d) = (config.to_str().unwrap(), dir.to_str().unwrap());
    let two = tinydt(&[
        "pipeline", "--config", c, "--out", d, "--json", "--seeds", "2",
    ]);
    let err = String::from_utf8_lossy(&two.stderr).into_owned();
    let two = ok(&two);
    for line in [
        "[3/7] train: up to date",
        "[3/7] train (draw 2): decision",
        "[6/7] conditioning (draw 2): done",
    ] {
        assert!(err.contains(line), "{line}: {err}");
    }
    assert!(!err.contains("collect: done"), "{err}");
    let study = &two["seed_study"];
    assert_eq!(study["seeds"].as_array().unwrap().len(), 2, "{study}");
    assert_eq!(study["seeds"][0], 0);
    let names: Vec<&str> = study["policies"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["bc", "fp32", "q4", "tiny"], "{study}");
    let fp32 = &study["policies"][1];
    assert_eq!(
        fp32["reward"]["values"][0],
        two["variants"][0]["reward"]["mean"]
    );
    assert!(
        fp32["conditioning_error"]["values"]
            .as_array()
            .unwrap()
            .len()
            == 2
    );
    let low = fp32["reward"]["low"].as_f64().unwrap();
    assert!(low <= fp32["reward"]["mean"].as_f64().unwrap());
    assert!(dir.join("draws/d1/models/dt.safetensors").exists());
    assert!(dir.join("plots/seed_study_return.svg").exists());
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(md.contains("## Training draws"), "{md}");
}

#[test]
fn bad_pipeline_input_is_one_clear_error() {
    let root = common::workdir("pipeline_bad");
    let config = root.join("bad.toml");
    std::fs::write(&config, "demos = 3\nnot_an_option = 1\n").unwrap();
    let out = pipeline(&root.join("run"), &config);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("not_an_option") && err.contains("bad.toml"),
        "{err}"
    );
    std::fs::write(&config, "bits = [9]\n").unwrap();
    let out = pipeline(&root.join("run"), &config);
    assert!(String::from_utf8_lossy(&out.stderr).contains("bits 9"));
    std::fs::write(&config, "tiny_students = 0\n").unwrap();
    let out = pipeline(&root.join("run"), &config);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("tiny_students 0"),
        "{err}"
    );
    std::fs::write(&config, "tiny_steps_factor = 9223372036854775807\n").unwrap();
    let out = pipeline(&root.join("run"), &config);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("too many steps"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    let out = tinydt(&[
        "pipeline",
        "--preset",
        "huge",
        "--out",
        root.join("run").to_str().unwrap(),
    ]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("expected quick or paper"));
    let bogus = root.join("bogus.mcap");
    std::fs::write(&bogus, b"nope").unwrap();
    let out = tinydt(&[
        "render",
        bogus.to_str().unwrap(),
        "--out",
        root.join("x.svg").to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("bogus.mcap"), "{err}");
    assert!(!root.join("x.svg").exists());
}

/// The selection `s` chose by its rule: each candidate judged by the worse of its fp32 and Q4
/// scores, the best return among those at the floor and within the drift cap, else at the
/// floor, else the fastest.
fn chosen_by_the_floor(s: &serde_json::Value) {
    let f = |v: &serde_json::Value, k: &str| v[k].as_f64().unwrap();
    let floor = f(s, "floor_fraction") * f(s, "expert_speed");
    let cap = f(s, "expert_drift") + 0.3;
    let worst = |c: &serde_json::Value| {
        let mut w = (
            f(c, "selection_return"),
            f(c, "forward_speed"),
            f(c, "lateral_drift").abs(),
        );
        if c["q4"].is_object() {
            let q = &c["q4"];
            w = (
                w.0.min(f(q, "selection_return")),
                w.1.min(f(q, "forward_speed")),
                w.2.max(f(q, "lateral_drift").abs()),
            );
        }
        w
    };
    let candidates = s["candidates"].as_array().unwrap();
    let ws: Vec<_> = candidates.iter().map(worst).collect();
    let pick = |keep: &dyn Fn(&(f64, f64, f64)) -> bool, key: &dyn Fn(&(f64, f64, f64)) -> f64| {
        ws.iter()
            .filter(|w| keep(w))
            .map(key)
            .fold(None, |m: Option<f64>, v| Some(m.map_or(v, |m| m.max(v))))
    };
    let chosen = ws[s["chosen"].as_u64().unwrap() as usize];
    if let Some(best) = pick(&|w| w.1 >= floor && w.2 <= cap, &|w| w.0) {
        assert_eq!(chosen.0, best, "{s}");
    } else if let Some(best) = pick(&|w| w.1 >= floor, &|w| w.0) {
        assert_eq!(chosen.0, best, "{s}");
    } else {
        assert_eq!(Some(chosen.1), pick(&|_| true, &|w| w.1), "{s}");
    }
}
