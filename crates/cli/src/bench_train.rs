//! `tinydt bench train`: training steps per second of the decision transformer on synthetic
//! data, candle inference actions per second, and (with `--pytorch`) the same model, batch,
//! loss and optimizer in PyTorch in the same run ([`dt_study::bench::train`]).

use std::path::PathBuf;

use clap::Args;
use dt_study::bench::train::{measure, TrainOptions};

/// Options of `tinydt bench train`.
#[derive(Debug, Args)]
pub struct TrainBenchArgs {
    /// Model preset: `paper` or `quick`.
    #[arg(long, default_value = "paper")]
    pub preset: String,
    /// Windows per batch.
    #[arg(long, default_value_t = 64)]
    pub batch_size: usize,
    /// Timed training steps (after 3 warm-up steps).
    #[arg(long, default_value_t = 20)]
    pub steps: usize,
    /// Also time PyTorch: the Python interpreter to run `benches/train_pytorch.py` with
    /// (it needs torch and transformers).
    #[arg(long, value_name = "PYTHON")]
    pub pytorch: Option<PathBuf>,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Runs `tinydt bench train`.
pub fn run(args: &TrainBenchArgs) -> anyhow::Result<()> {
    let out = measure(&TrainOptions {
        preset: args.preset.clone(),
        batch_size: args.batch_size,
        steps: args.steps,
        pytorch: args.pytorch.clone(),
    })?;
    if args.json {
        println!("{}", dt_study::records::to_json_line(&out)?);
        return Ok(());
    }
    println!(
        "train {} (batch {}, K {}): {:.2} steps/s ({:.1} ms/step), {:.0} tokens/s; candle inference {:.0} actions/s",
        out.preset,
        out.batch_size,
        out.context,
        out.steps_per_s,
        out.ms_per_step,
        out.tokens_per_s,
        out.inference_actions_per_s
    );
    if let (Some(py), Some(ratio)) = (&out.pytorch, out.speedup_over_pytorch) {
        println!(
            "pytorch {} steps/s: candle is {ratio:.2}x pytorch",
            py["steps_per_s"]
        );
    }
    Ok(())
}
