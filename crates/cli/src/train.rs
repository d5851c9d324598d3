//! `tinydt train`: a decision transformer (or the BC baseline) on a directory of
//! demonstrations, with a loss log, a plot, checkpoints and `--resume`.

use std::path::PathBuf;

use anyhow::{bail, Context};
use clap::{Args, ValueEnum};
use dt_eval::load::load_trajectories;
use dt_model::{sibling, Dataset, DtConfig, ModelKind, TrainConfig, TrainOutcome, TrainRun};
use dt_sim::{ACTION_DIM, STATE_DIM};
use dt_study::Progress;

/// Which model to train (`--model`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ModelArg {
    /// The decision transformer.
    Dt,
    /// The behaviour-cloning MLP baseline (on the best `--bc-top` of the episodes).
    Bc,
}

impl From<ModelArg> for ModelKind {
    fn from(m: ModelArg) -> ModelKind {
        match m {
            ModelArg::Dt => ModelKind::Dt,
            ModelArg::Bc => ModelKind::Bc,
        }
    }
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
    /// Model and training preset: `tiny` (the board's model: 50 Hz on Bittle's ESP32), `quick` (small model, trains in about a minute) or
    /// `paper` (the paper's K 20, hidden 128, 3 layers, 1 head).
    #[arg(long, default_value = "quick")]
    pub preset: String,
    /// `dt` (decision transformer) or `bc` (behaviour-cloning baseline).
    #[arg(long, value_enum, default_value_t = ModelArg::Dt)]
    pub model: ModelArg,
    /// Optimizer steps (default: the preset's).
    #[arg(long)]
    pub steps: Option<usize>,
    /// Windows per batch.
    #[arg(long, default_value_t = 64)]
    pub batch_size: usize,
    /// Peak learning rate (default: the preset's).
    #[arg(long)]
    pub lr: Option<f64>,
    /// The learning rate at the last step, as a fraction of the peak: a cosine from the end
    /// of the warm-up (1: constant, the DT paper's schedule).
    #[arg(long, value_name = "F", default_value_t = 1.0)]
    pub final_lr: f64,
    /// Seed of the initial weights, batches and dropout.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// BC only: train on this best fraction of the episodes by return (filtered BC).
    #[arg(long, default_value_t = 0.5)]
    pub bc_top: f32,
    /// What the decision transformer's return token measures: the mean reward per step over
    /// the next N control steps (a policy then asks for the rate the rest of its target
    /// needs), or with 0 the classic return to the episode's end.
    #[arg(long, value_name = "N", default_value_t = dt_model::DEFAULT_RETURN_HORIZON)]
    pub return_horizon: usize,
    /// Save the checkpoint and the training state every N steps (0: only at the end).
    #[arg(long, default_value_t = 250)]
    pub checkpoint_every: usize,
    /// Continue the run saved in `NAME.state.safetensors` (same options; `--steps` may grow).
    #[arg(long)]
    pub resume: bool,
    /// Distil a trained decision transformer into this one: its actions on the demonstrations'
    /// windows are the targets (how the pipeline trains the board's `tiny` from its `dt`). The
    /// teacher must come from the same demonstrations and `--return-horizon`.
    #[arg(long, value_name = "DT.safetensors")]
    pub distill_from: Option<PathBuf>,
    /// Print one JSON object when done.
    #[arg(long)]
    pub json: bool,
}

/// Runs `tinydt train`.
pub fn run(args: &TrainArgs) -> anyhow::Result<()> {
    let name = args.data.display().to_string();
    let data = Dataset::new(load_trajectories(&args.data)?, STATE_DIM, ACTION_DIM)
        .map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
    let v = train_on(&train_run(args)?, &data, true)?;
    if args.json {
        println!("{}", dt_study::records::to_json_line(&v)?);
    } else {
        println!(
            "trained {} ({} parameters) on {} episodes ({} steps): {} steps in {:.1} s, final loss {:.5}",
            args.out.display(),
            v.params,
            v.episodes,
            v.dataset_steps,
            v.steps,
            v.seconds,
            v.final_loss,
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

/// The run `args` describe, its flags checked here so errors name them.
pub fn train_run(args: &TrainArgs) -> anyhow::Result<TrainRun> {
    if args.out.extension().and_then(|e| e.to_str()) != Some("safetensors") {
        bail!(
            "--out {}: the checkpoint must be a .safetensors file",
            args.out.display()
        );
    }
    if !(args.bc_top > 0.0 && args.bc_top <= 1.0) {
        bail!("--bc-top {}: must be a fraction in (0, 1]", args.bc_top);
    }
    let state = sibling(&args.out, "state.safetensors");
    if args.resume && !state.exists() {
        bail!(
            "--resume: {} does not exist (nothing to resume; drop --resume to start afresh)",
            state.display()
        );
    }
    let preset = |e| anyhow::anyhow!("--preset {}: {e}", args.preset);
    let mut schedule = TrainConfig::preset(&args.preset).map_err(preset)?;
    schedule.seed = args.seed;
    schedule.batch_size = args.batch_size;
    if let Some(s) = args.steps {
        schedule.steps = s;
    }
    schedule.final_lr_fraction = args.final_lr;
    if let Some(lr) = args.lr {
        schedule.lr = lr;
    }
    schedule.validate().context("training options")?;
    Ok(TrainRun {
        kind: args.model.into(),
        model: DtConfig::preset(&args.preset).map_err(preset)?,
        schedule,
        bc_top: args.bc_top,
        return_horizon: args.return_horizon,
        out: args.out.clone(),
        checkpoint_every: args.checkpoint_every,
        resume: args.resume,
        distill_from: args.distill_from.clone(),
        threads: 0,
    })
}

/// Trains `run` on `data` and returns what `--json` prints; `progress` shows a bar. The loss
/// plot (`NAME.loss.svg`) is drawn at every checkpoint.
pub fn train_on(run: &TrainRun, data: &Dataset, progress: bool) -> anyhow::Result<TrainOutcome> {
    let counter = if progress {
        crate::progress::Bars.counter(run.schedule.steps as u64, "steps")
    } else {
        Box::new(dt_study::Quiet)
    };
    Ok(dt_study::training::train(
        run,
        data,
        &*counter,
        &mut |_| Ok(()),
    )?)
}
