//! The pipeline's report: `report.json`, `report.md` and `plots/*.svg`, built from the files
//! the stages wrote (so the numbers in the report are the numbers in the files).

use std::fmt::Write;
use std::path::Path;

use anyhow::Context;
use dt_compress::Variant;
use serde_json::{json, Value};

use crate::pipeline::{PipelineConfig, StageTime};
use crate::plot::{bar_chart, box_plot, line_chart, Series};

fn read_json(path: &Path) -> anyhow::Result<Value> {
    let bytes = std::fs::read(path).with_context(|| format!("{}: cannot read", path.display()))?;
    serde_json::from_slice(&bytes).with_context(|| format!("{}: not JSON", path.display()))
}

/// The paper's numbers where it gives them (Isaac Gym, fp32 pickle sizes).
fn paper_reference(name: &str) -> (&'static str, &'static str) {
    match name {
        "fp32" => ("196.5 (mean of 250)", "0%"),
        "q4" => ("≈ fp32 (median)", "≈ 30%"),
        "p" => ("lower median", "≈ 9%"),
        "p_q4" | "q4_p" => ("Q4+P > P+Q4", "≈ 30%"),
        "p_ft_q4" => ("> P+Q4", "≈ 30%"),
        _ => ("", ""),
    }
}

fn returns(eval: &Value) -> Vec<f64> {
    eval["episodes"]
        .as_array()
        .map(|a| a.iter().filter_map(|e| e["return"].as_f64()).collect())
        .unwrap_or_default()
}

fn loss_series(csv: &Path) -> Vec<(f64, f64)> {
    let Ok(text) = std::fs::read_to_string(csv) else {
        return Vec::new();
    };
    let raw: Vec<(f64, f64)> = text
        .lines()
        .skip(1)
        .filter_map(|l| {
            let mut it = l.split(',');
            Some((it.next()?.parse().ok()?, it.next()?.parse().ok()?))
        })
        .collect();
    // A trailing mean over 50 steps: the batch loss is noisy.
    crate::train::moving_mean(&raw, 50)
}

/// Writes the report into `dir` and returns `report.json`'s value.
pub fn write(
    dir: &Path,
    cfg: &PipelineConfig,
    stages: &[StageTime],
    variants: &[(String, String, Variant)],
    total_seconds: f64,
) -> anyhow::Result<Value> {
    let eval = dir.join("eval");
    let records = read_json(&dir.join("models").join("variants.json"))?;
    let records = records.as_array().cloned().unwrap_or_default();
    let policy = |name: &str| -> anyhow::Result<Value> {
        let e = read_json(&eval.join(format!("{name}.json")))?;
        Ok(json!({
            "reward": e["summary"]["reward"],
            "fall_rate": e["summary"]["fall_rate"],
            "forward_speed": e["summary"]["forward_speed"],
        }))
    };
    let mut out_variants = Vec::new();
    let mut evals = Vec::new();
    for (name, label, _) in variants {
        let rec = records
            .iter()
            .find(|r| r["name"] == name.as_str())
            .with_context(|| format!("models/variants.json has no `{name}`"))?;
        let e = read_json(&eval.join(format!("{name}.json")))?;
        let blob_bytes = rec["file_bytes"].as_u64().unwrap_or(0);
        out_variants.push(json!({
            "name": name,
            "label": label,
            "bits": rec["bits"],
            "prune": rec["prune"],
            "file": format!("models/{name}.tdt"),
            "file_bytes": blob_bytes,
            "params": rec["params"],
            "sparsity": rec["sparsity"],
            "size_reduction": rec["size_reduction"],
            "us_per_action": e["us_per_action"],
            "memory_bytes": blob_bytes + e["scratch_bytes"].as_u64().unwrap_or(0),
            "reward": e["summary"]["reward"],
            "fall_rate": e["summary"]["fall_rate"],
        }));
        evals.push((name.clone(), label.clone(), e));
    }
    let gaits = read_json(&dir.join("gaits.json"))?;
    let report = json!({
        "preset": cfg.preset,
        "seed": cfg.seed,
        "config": cfg,
        "stages": stages,
        "total_seconds": total_seconds,
        "gaits": gaits["selected"],
        "fp32_safetensors_bytes": records.first().map(|r| r["fp32_safetensors_bytes"].clone()),
        "expert": policy("expert")?,
        "bc": policy("bc")?,
        "variants": out_variants,
    });

    let plots = dir.join("plots");
    std::fs::create_dir_all(&plots)?;
    let group = |names: &[&str]| -> Vec<(String, Vec<f64>)> {
        names
            .iter()
            .filter_map(|n| evals.iter().find(|(name, _, _)| name == n))
            .map(|(_, label, e)| (label.clone(), returns(e)))
            .collect()
    };
    let mut bit_names = vec!["fp32".to_string()];
    bit_names.extend(cfg.bits.iter().map(|b| format!("q{b}")));
    let bit_refs: Vec<&str> = bit_names.iter().map(String::as_str).collect();
    let save =
        |name: &str, svg: String| crate::blob_cmds::write_atomic(&plots.join(name), svg.as_bytes());
    save(
        "reward_per_bits.svg",
        box_plot(
            "Return per episode after uniform quantization (per group)",
            "episode return",
            &group(&bit_refs),
        ),
    )?;
    save(
        "reward_per_combination.svg",
        box_plot(
            "Return per episode: quantization, pruning and fine-tuning",
            "episode return",
            &group(&["fp32", "q4", "p", "p_q4", "q4_p", "p_ft_q4", "qat4"]),
        ),
    )?;
    let bars: Vec<(String, f64)> = report["variants"]
        .as_array()
        .map(|v| {
            v.iter()
                .map(|x| {
                    (
                        x["label"].as_str().unwrap_or("").to_string(),
                        100.0 * x["size_reduction"].as_f64().unwrap_or(0.0),
                    )
                })
                .collect()
        })
        .unwrap_or_default();
    save(
        "size_reduction.svg",
        bar_chart(
            "File size reduction against the fp32 safetensors checkpoint",
            "reduction (%)",
            &bars,
        ),
    )?;
    let models = dir.join("models");
    save(
        "training_loss.svg",
        line_chart(
            "Training loss (moving mean over 50 steps)",
            "step",
            "action MSE, normalised (log scale)",
            &[
                Series {
                    label: "decision transformer",
                    points: loss_series(&models.join("dt.loss.csv")),
                    colour: "#08519c",
                },
                Series {
                    label: "BC baseline",
                    points: loss_series(&models.join("bc.loss.csv")),
                    colour: "#e6550d",
                },
            ],
            true,
        ),
    )?;
    let strips: Vec<(String, std::path::PathBuf)> = ["expert", "fp32", "q4"]
        .iter()
        .map(|n| {
            (
                n.to_string(),
                eval.join(format!("{n}-{}", dt_expert::episode_file_name(0))),
            )
        })
        .filter(|(_, p)| p.exists())
        .collect();
    if !strips.is_empty() {
        save("filmstrip.svg", crate::render::filmstrip_of(&strips)?)?;
    }

    crate::blob_cmds::write_atomic(
        &dir.join("report.json"),
        serde_json::to_vec_pretty(&report)?.as_slice(),
    )?;
    crate::blob_cmds::write_atomic(
        &dir.join("report.md"),
        markdown(&report, !strips.is_empty()).as_bytes(),
    )?;
    Ok(report)
}

fn stat(v: &Value, key: &str) -> String {
    v["reward"][key]
        .as_f64()
        .map(|x| format!("{x:.1}"))
        .unwrap_or_default()
}

fn markdown(r: &Value, filmstrip: bool) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# tinydt run: preset `{}`, seed {}\n",
        r["preset"].as_str().unwrap_or(""),
        r["seed"]
    );
    let _ = writeln!(
        s,
        "Gaits kept: {}. Every policy below ran on the same {} randomised evaluation episodes. \
         Variants run through dt-runtime (the deployable path). Sizes are the bytes of each `.tdt` \
         file against the fp32 safetensors checkpoint ({} bytes); the paper's sizes were fp32 \
         pickles, so its reductions are not comparable byte for byte.\n",
        r["gaits"], r["expert"]["reward"]["n"], r["fp32_safetensors_bytes"]
    );
    let _ = writeln!(s, "## Results\n");
    let _ = writeln!(
        s,
        "| policy | bits | file bytes | params | size reduction | µs/action | memory bytes | mean return | std | median | p25 | p75 | fall rate | paper: reward | paper: size reduction |"
    );
    let _ = writeln!(
        s,
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    );
    for (name, label) in [("expert", "expert (IK)"), ("bc", "BC baseline")] {
        let v = &r[name];
        let _ = writeln!(
            s,
            "| {label} | | | | | | | {} | {} | {} | {} | {} | {:.1}% | | |",
            stat(v, "mean"),
            stat(v, "std"),
            stat(v, "median"),
            stat(v, "p25"),
            stat(v, "p75"),
            100.0 * v["fall_rate"].as_f64().unwrap_or(0.0)
        );
    }
    for v in r["variants"].as_array().into_iter().flatten() {
        let (pr, ps) = paper_reference(v["name"].as_str().unwrap_or(""));
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {:.1}% | {:.0} | {} | {} | {} | {} | {} | {} | {:.1}% | {pr} | {ps} |",
            v["label"].as_str().unwrap_or(""),
            v["bits"].as_u64().map(|b| b.to_string()).unwrap_or_else(|| "32".into()),
            v["file_bytes"],
            v["params"],
            100.0 * v["size_reduction"].as_f64().unwrap_or(0.0),
            v["us_per_action"].as_f64().unwrap_or(f64::NAN),
            v["memory_bytes"],
            stat(v, "mean"),
            stat(v, "std"),
            stat(v, "median"),
            stat(v, "p25"),
            stat(v, "p75"),
            100.0 * v["fall_rate"].as_f64().unwrap_or(0.0)
        );
    }
    let _ = writeln!(s, "\n## Plots\n");
    let _ = writeln!(s, "Return per bit width (the paper's Fig. 2):\n\n![reward per bit width](plots/reward_per_bits.svg)\n");
    let _ = writeln!(s, "Quantization and pruning combined (Fig. 3):\n\n![reward per combination](plots/reward_per_combination.svg)\n");
    let _ = writeln!(
        s,
        "Size reduction (Fig. 4):\n\n![size reduction](plots/size_reduction.svg)\n"
    );
    let _ = writeln!(
        s,
        "Training loss:\n\n![training loss](plots/training_loss.svg)\n"
    );
    if filmstrip {
        let _ = writeln!(s, "One evaluation episode from the side, expert beside fp32 beside Q4 (Fig. 1):\n\n![filmstrip](plots/filmstrip.svg)\n");
    }
    let _ = writeln!(
        s,
        "## Time per stage\n\n| stage | seconds | |\n|---|---|---|"
    );
    for st in r["stages"].as_array().into_iter().flatten() {
        let _ = writeln!(
            s,
            "| {} | {:.1} | {} |",
            st["name"].as_str().unwrap_or(""),
            st["seconds"].as_f64().unwrap_or(0.0),
            if st["skipped"].as_bool() == Some(true) {
                "up to date, skipped this run"
            } else {
                ""
            }
        );
    }
    let _ = writeln!(
        s,
        "\nTotal this run: {:.1} s.\n",
        r["total_seconds"].as_f64().unwrap_or(0.0)
    );
    let _ = writeln!(
        s,
        "## Files\n\n- `config.toml`: the resolved configuration of this run\n- `demos/`: the demonstrations (MCAP, open in Foxglove with `assets/foxglove-layout.json`)\n- `models/`: `dt.safetensors` (+ `config.json`, loads in transformers), `bc.safetensors`, one `.tdt` per variant, `variants.json`\n- `eval/`: per-policy results (`NAME.json`, every episode) and evaluation episodes of the expert, fp32 and Q4 as MCAP"
    );
    s
}

/// A few lines for the terminal.
pub fn summary(r: &Value) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<10} {:>10} {:>9} {:>10} {:>9}",
        "policy", "bytes", "reduction", "return", "falls"
    );
    for (name, v) in [("expert", &r["expert"]), ("bc", &r["bc"])] {
        let _ = writeln!(
            s,
            "{:<10} {:>10} {:>9} {:>10} {:>8.1}%",
            name,
            "",
            "",
            stat(v, "mean"),
            100.0 * v["fall_rate"].as_f64().unwrap_or(0.0)
        );
    }
    for v in r["variants"].as_array().into_iter().flatten() {
        let _ = writeln!(
            s,
            "{:<10} {:>10} {:>8.1}% {:>10} {:>8.1}%",
            v["label"].as_str().unwrap_or(""),
            v["file_bytes"],
            100.0 * v["size_reduction"].as_f64().unwrap_or(0.0),
            stat(v, "mean"),
            100.0 * v["fall_rate"].as_f64().unwrap_or(0.0)
        );
    }
    let times: Vec<String> = r["stages"]
        .as_array()
        .into_iter()
        .flatten()
        .map(|t| {
            format!(
                "{} {:.1} s",
                t["name"].as_str().unwrap_or(""),
                t["seconds"].as_f64().unwrap_or(0.0)
            )
        })
        .collect();
    let _ = write!(
        s,
        "stages: {}; total {:.1} s",
        times.join(", "),
        r["total_seconds"].as_f64().unwrap_or(0.0)
    );
    s
}
