//! `tinydt train`: a decision transformer (or the BC baseline) on a directory of
//! demonstrations, with a loss log, a plot, checkpoints and `--resume`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context};
use clap::{Args, ValueEnum};
use dt_expert::{episodes_in, OnBadFile};
use dt_model::train::Learner;
use dt_model::{
    BcCheckpoint, BcConfig, Checkpoint, Dataset, DtConfig, LossPoint, Normalization, TrainConfig,
    Trainer, Trajectory,
};
use dt_sim::{ACTION_DIM, STATE_DIM};
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::json;

use crate::plot::{line_chart, Series};

/// Which model to train.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ModelKind {
    /// The decision transformer.
    Dt,
    /// The behaviour-cloning MLP baseline (on the best `--bc-top` of the episodes).
    Bc,
}

/// Train a decision transformer (or the BC baseline) on demonstrations.
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Directory of episode files (`tinydt collect --out DIR`).
    #[arg(long, value_name = "DIR")]
    pub data: PathBuf,
    /// The checkpoint to write (`.safetensors`). Beside it: `config.json` (decision
    /// transformer only), `NAME.loss.csv`, `NAME.loss.svg` and `NAME.state.safetensors` (what
    /// `--resume` continues from).
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// Model and training preset: `quick` (small model, trains in about a minute) or
    /// `paper` (the paper's K 20, hidden 128, 3 layers, 1 head).
    #[arg(long, default_value = "quick")]
    pub preset: String,
    /// `dt` (decision transformer) or `bc` (behaviour-cloning baseline).
    #[arg(long, value_enum, default_value_t = ModelKind::Dt)]
    pub model: ModelKind,
    /// Optimizer steps (default: the preset's).
    #[arg(long)]
    pub steps: Option<usize>,
    /// Windows per batch.
    #[arg(long, default_value_t = 64)]
    pub batch_size: usize,
    /// Peak learning rate (default: the preset's).
    #[arg(long)]
    pub lr: Option<f64>,
    /// Seed of the initial weights, batches and dropout.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// BC only: train on this best fraction of the episodes by return (filtered BC).
    #[arg(long, default_value_t = 0.5)]
    pub bc_top: f32,
    /// Save the checkpoint and the training state every N steps (0: only at the end).
    #[arg(long, default_value_t = 250)]
    pub checkpoint_every: usize,
    /// Continue the run saved in `NAME.state.safetensors` (same options; `--steps` may grow).
    #[arg(long)]
    pub resume: bool,
    /// Print one JSON object when done.
    #[arg(long)]
    pub json: bool,
}

/// The training schedule of a preset.
pub fn preset_schedule(preset: &str) -> anyhow::Result<TrainConfig> {
    Ok(match preset {
        "quick" => TrainConfig {
            steps: 1500,
            lr: 1e-3,
            warmup_steps: 150,
            ..TrainConfig::default()
        },
        "paper" => TrainConfig {
            steps: 4000,
            lr: 6e-4,
            warmup_steps: 400,
            ..TrainConfig::default()
        },
        other => bail!("--preset {other}: expected quick or paper"),
    })
}

/// Reads every episode of `dir` as a plain trajectory (a bad file is an error naming it).
pub fn load_trajectories(dir: &Path) -> anyhow::Result<Vec<Trajectory>> {
    let mut out = Vec::new();
    for t in episodes_in(dir, OnBadFile::Refuse, |_| {})? {
        let t = t?;
        out.push(Trajectory {
            states: t.states.iter().flatten().copied().collect(),
            actions: t.actions.iter().flatten().copied().collect(),
            rewards: t.rewards,
        });
    }
    if out.is_empty() {
        bail!(
            "{}: no episode files (*.mcap); run `tinydt collect --out {}` first",
            dir.display(),
            dir.display()
        );
    }
    Ok(out)
}

/// `NAME.suffix` beside `out` (`model.safetensors` → `model.loss.csv`).
pub fn sibling(out: &Path, suffix: &str) -> PathBuf {
    let stem = out
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "model".into());
    out.with_file_name(format!("{stem}.{suffix}"))
}

/// Runs `tinydt train`.
pub fn run(args: &TrainArgs) -> anyhow::Result<()> {
    let name = args.data.display().to_string();
    let data = Dataset::new(load_trajectories(&args.data)?, STATE_DIM, ACTION_DIM)
        .map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
    let v = train_on(args, &data, true)?;
    if args.json {
        println!("{v}");
    } else {
        println!(
            "trained {} ({} parameters) on {} episodes ({} steps): {} steps in {:.1} s, final loss {:.5}",
            args.out.display(),
            v["params"],
            v["episodes"],
            v["dataset_steps"],
            v["steps"],
            v["seconds"].as_f64().unwrap_or(0.0),
            v["final_loss"].as_f64().unwrap_or(f64::NAN),
        );
        println!(
            "loss log {} and plot {}; evaluate with: tinydt eval --policy {}",
            sibling(&args.out, "loss.csv").display(),
            sibling(&args.out, "loss.svg").display(),
            args.out.display()
        );
    }
    Ok(())
}

/// Trains as `args` say on `data` (the directory in `args.data` is not read) and returns the
/// summary `--json` prints; `progress` shows a bar.
pub fn train_on(
    args: &TrainArgs,
    data: &Dataset,
    progress: bool,
) -> anyhow::Result<serde_json::Value> {
    if args.out.extension().and_then(|e| e.to_str()) != Some("safetensors") {
        bail!(
            "--out {}: the checkpoint must be a .safetensors file",
            args.out.display()
        );
    }
    let mut cfg = preset_schedule(&args.preset)?;
    cfg.seed = args.seed;
    cfg.batch_size = args.batch_size;
    if let Some(s) = args.steps {
        cfg.steps = s;
    }
    if let Some(lr) = args.lr {
        cfg.lr = lr;
    }
    cfg.validate().context("training options")?;
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("{}: cannot create", dir.display()))?;
    }
    let model_cfg = DtConfig::preset(&args.preset)?;
    let started = Instant::now();
    let summary = match args.model {
        ModelKind::Dt => {
            let norm = data.normalization();
            let init = Checkpoint::init(&model_cfg, norm.clone(), args.seed)?;
            let (trainer, log) = train_loop(args, init, norm.clone(), cfg.clone(), data, progress)?;
            let ck = Checkpoint {
                config: model_cfg.clone(),
                normalization: norm,
                weights: trainer.weights()?,
            };
            ck.save(&args.out)?;
            (
                log,
                data.trajectories().len(),
                data.steps(),
                params(&ck.weights),
            )
        }
        ModelKind::Bc => {
            let best = data
                .best_fraction(args.bc_top)
                .map_err(|e| anyhow::anyhow!("--bc-top: {e}"))?;
            // Normalise with the whole dataset, as the decision transformer does.
            let norm = data.normalization();
            let bc_cfg = BcConfig {
                dropout: model_cfg.dropout,
                ..BcConfig::with_history(model_cfg.context)
            };
            let init = BcCheckpoint::init(&bc_cfg, norm.clone(), args.seed)?;
            let (trainer, log) =
                train_loop(args, init, norm.clone(), cfg.clone(), &best, progress)?;
            let ck = BcCheckpoint {
                config: bc_cfg,
                normalization: norm,
                weights: trainer.weights()?,
            };
            ck.save(&args.out)?;
            (
                log,
                best.trajectories().len(),
                best.steps(),
                params(&ck.weights),
            )
        }
    };
    let (log, episodes, steps, n_params) = summary;
    let seconds = started.elapsed().as_secs_f64();
    Ok(json!({
        "model": args.out.display().to_string(),
        "kind": match args.model { ModelKind::Dt => "dt", ModelKind::Bc => "bc" },
        "preset": args.preset,
        "steps": log.last().map(|p| p.step).unwrap_or(0),
        "final_loss": tail_mean(&log),
        "seconds": seconds,
        "params": n_params,
        "episodes": episodes,
        "dataset_steps": steps,
        "best_return": data.best_return(),
        "loss_csv": sibling(&args.out, "loss.csv").display().to_string(),
        "loss_svg": sibling(&args.out, "loss.svg").display().to_string(),
    }))
}

fn params(w: &dt_model::Weights) -> usize {
    w.values().map(|p| p.data.len()).sum()
}

/// The mean loss over the last 5% of the log (at least one point).
fn tail_mean(log: &[LossPoint]) -> f64 {
    let n = (log.len() / 20).max(1).min(log.len());
    if n == 0 {
        return f64::NAN;
    }
    log[log.len() - n..]
        .iter()
        .map(|p| p.loss as f64)
        .sum::<f64>()
        / n as f64
}

fn train_loop<L: Learner + Clone + SaveAs>(
    args: &TrainArgs,
    init: L,
    norm: Normalization,
    cfg: TrainConfig,
    data: &Dataset,
    progress: bool,
) -> anyhow::Result<(Trainer<L>, Vec<LossPoint>)> {
    let state_path = sibling(&args.out, "state.safetensors");
    let mut trainer = if args.resume {
        if !state_path.exists() {
            bail!(
                "--resume: {} does not exist (nothing to resume; drop --resume to start afresh)",
                state_path.display()
            );
        }
        Trainer::resume(init.clone(), norm.clone(), cfg.clone(), &state_path)
            .map_err(|e| anyhow::anyhow!("{}: {e}", state_path.display()))?
    } else {
        Trainer::new(init.clone(), norm.clone(), cfg.clone())?
    };
    let save = |t: &Trainer<L>| -> anyhow::Result<()> {
        init.save_with(&t.weights()?, &args.out)?;
        t.save_state(&state_path)?;
        write_log(&args.out, t.log())
    };
    let bar = if progress {
        ProgressBar::new(cfg.steps as u64)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {wide_bar} {pos}/{len} steps (eta {eta}) {msg}",
        )
        .expect("valid template"),
    );
    bar.set_position(trainer.step_count() as u64);
    while !trainer.is_done() {
        let p = trainer.step(data)?;
        bar.set_position(p.step as u64);
        if p.step % 10 == 0 {
            bar.set_message(format!("loss {:.5}", p.loss));
        }
        if args.checkpoint_every > 0 && p.step % args.checkpoint_every == 0 {
            save(&trainer)?;
        }
    }
    bar.finish_and_clear();
    save(&trainer)?;
    let log = trainer.log().to_vec();
    Ok((trainer, log))
}

/// Saving a model's weights with its own kind of checkpoint.
pub trait SaveAs {
    /// Writes `weights` as this model's checkpoint at `path`.
    fn save_with(&self, weights: &dt_model::Weights, path: &Path) -> anyhow::Result<()>;
}

impl SaveAs for Checkpoint {
    fn save_with(&self, weights: &dt_model::Weights, path: &Path) -> anyhow::Result<()> {
        let ck = Checkpoint {
            weights: weights.clone(),
            ..self.clone()
        };
        ck.save(path)
            .with_context(|| format!("{}: cannot save", path.display()))
    }
}

impl SaveAs for BcCheckpoint {
    fn save_with(&self, weights: &dt_model::Weights, path: &Path) -> anyhow::Result<()> {
        let ck = BcCheckpoint {
            weights: weights.clone(),
            ..self.clone()
        };
        ck.save(path)
            .with_context(|| format!("{}: cannot save", path.display()))
    }
}

/// Writes `NAME.loss.csv` and `NAME.loss.svg` beside `out`.
fn write_log(out: &Path, log: &[LossPoint]) -> anyhow::Result<()> {
    let mut csv = String::from("step,loss,lr,grad_norm\n");
    for p in log {
        csv.push_str(&format!("{},{},{},{}\n", p.step, p.loss, p.lr, p.grad_norm));
    }
    dt_model::checkpoint::write_atomic(&sibling(out, "loss.csv"), csv.as_bytes())?;
    let raw: Vec<(f64, f64)> = log.iter().map(|p| (p.step as f64, p.loss as f64)).collect();
    let svg = line_chart(
        "Training loss (action MSE, normalised)",
        "step",
        "loss (log scale)",
        &[
            Series {
                label: "batch loss",
                points: raw.clone(),
                colour: "#9ecae1",
            },
            Series {
                label: "moving mean (50)",
                points: moving_mean(&raw, 50),
                colour: "#08519c",
            },
        ],
        true,
    );
    dt_model::checkpoint::write_atomic(&sibling(out, "loss.svg"), svg.as_bytes())?;
    Ok(())
}

/// Trailing mean over `w` points.
pub fn moving_mean(points: &[(f64, f64)], w: usize) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(points.len());
    let mut sum = 0.0;
    for (i, (x, y)) in points.iter().enumerate() {
        sum += y;
        if i >= w {
            sum -= points[i - w].1;
        }
        out.push((*x, sum / (i + 1).min(w) as f64));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn siblings_share_the_stem() {
        assert_eq!(
            sibling(Path::new("runs/a/dt.safetensors"), "loss.csv"),
            PathBuf::from("runs/a/dt.loss.csv")
        );
    }

    #[test]
    fn the_moving_mean_trails() {
        let m = moving_mean(&[(1.0, 2.0), (2.0, 4.0), (3.0, 6.0)], 2);
        assert_eq!(m, vec![(1.0, 2.0), (2.0, 3.0), (3.0, 5.0)]);
    }
}
