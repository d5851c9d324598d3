//! `tinydt bench train`: training steps per second of the decision transformer on synthetic
//! data, candle inference actions per second, and (with `--pytorch`) the same model, batch,
//! loss and optimizer in PyTorch in the same run.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::bail;
use clap::Args;
use dt_model::{Checkpoint, Dataset, DtConfig, TrainConfig, Trainer, Trajectory};
use dt_sim::{ACTION_DIM, STATE_DIM};
use rand::{Rng, SeedableRng};
use serde_json::{json, Value};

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

/// Synthetic episodes: random states, smooth actions, random rewards.
fn synthetic(episodes: usize, len: usize) -> Vec<Trajectory> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    (0..episodes)
        .map(|_| Trajectory {
            states: (0..len * STATE_DIM)
                .map(|_| rng.random_range(-1.0..1.0))
                .collect(),
            actions: (0..len * ACTION_DIM)
                .map(|i| ((i / ACTION_DIM) as f32 * 0.1).sin() * 0.5)
                .collect(),
            rewards: (0..len).map(|_| rng.random_range(0.0..0.5)).collect(),
        })
        .collect()
}

fn median(v: Vec<f64>) -> f64 {
    dt_sim::Summary::of(&v).median
}

/// Median seconds per training step after 3 warm-up steps.
fn time_training(
    trainer: &mut Trainer<Checkpoint>,
    data: &Dataset,
    steps: usize,
) -> anyhow::Result<f64> {
    for _ in 0..3 {
        trainer.step(data)?;
    }
    let mut times = Vec::with_capacity(steps);
    while !trainer.is_done() {
        let t = Instant::now();
        trainer.step(data)?;
        times.push(t.elapsed().as_secs_f64());
    }
    Ok(median(times))
}

/// Median seconds of candle's forward on one full K-step context, as a policy runs it.
fn time_inference(init: &Checkpoint, norm: &dt_model::Normalization) -> anyhow::Result<f64> {
    let model = init.model()?;
    let k = init.config.context;
    let ctx = dt_runtime::OwnedContext {
        states: vec![0.1f32; k * STATE_DIM],
        actions: vec![0.0f32; (k - 1) * ACTION_DIM],
        returns_to_go: (0..k).map(|i| 100.0 - i as f32).collect(),
        timesteps: (0..k as u32).map(|t| 500 + t).collect(),
    };
    model.act(norm, &ctx.view())?;
    let mut inf = Vec::new();
    for _ in 0..200 {
        let t = Instant::now();
        model.act(norm, &ctx.view())?;
        inf.push(t.elapsed().as_secs_f64());
    }
    Ok(median(inf))
}

/// Runs `tinydt bench train`.
pub fn run(args: &TrainBenchArgs) -> anyhow::Result<()> {
    if args.steps == 0 || args.batch_size == 0 {
        bail!("--steps and --batch-size must be positive");
    }
    let cfg = DtConfig::preset(&args.preset)?;
    let data = Dataset::new(synthetic(20, cfg.max_ep_len), STATE_DIM, ACTION_DIM)?;
    let norm = data.normalization(dt_model::DEFAULT_RETURN_HORIZON, cfg.max_ep_len);
    let init = Checkpoint::init(&cfg, norm.clone(), 0)?;
    let schedule = TrainConfig {
        steps: args.steps + 3,
        batch_size: args.batch_size,
        ..TrainConfig::default()
    };
    let mut trainer = Trainer::new(init.clone(), norm.clone(), schedule)?;
    let step_s = time_training(&mut trainer, &data, args.steps)?;
    let tokens = (args.batch_size * 3 * cfg.context) as f64;
    let act_s = time_inference(&init, &norm)?;
    let k = cfg.context;

    let mut out = json!({
        "preset": args.preset,
        "batch_size": args.batch_size,
        "context": k,
        "params": init.weights.values().map(|p| p.data.len()).sum::<usize>(),
        "threads": std::thread::available_parallelism().map_or(1, |n| n.get()),
        "steps_per_s": 1.0 / step_s,
        "ms_per_step": 1e3 * step_s,
        "tokens_per_s": tokens / step_s,
        "inference_actions_per_s": 1.0 / act_s,
    });
    if let Some(python) = &args.pytorch {
        let py = pytorch(python, args)?;
        let ratio = (1.0 / step_s) / py["steps_per_s"].as_f64().unwrap_or(f64::NAN);
        out["pytorch"] = py;
        out["speedup_over_pytorch"] = json!(ratio);
    }
    if args.json {
        println!("{out}");
    } else {
        println!(
            "train {} (batch {}, K {k}): {:.2} steps/s ({:.1} ms/step), {:.0} tokens/s; candle inference {:.0} actions/s",
            args.preset,
            args.batch_size,
            1.0 / step_s,
            1e3 * step_s,
            tokens / step_s,
            1.0 / act_s
        );
        if let Some(py) = out.get("pytorch") {
            println!(
                "pytorch {} steps/s: candle is {:.2}x pytorch",
                py["steps_per_s"], out["speedup_over_pytorch"]
            );
        }
    }
    Ok(())
}

fn pytorch(python: &std::path::Path, args: &TrainBenchArgs) -> anyhow::Result<Value> {
    // Our trainer uses every core (one shard per core), so PyTorch gets them all too.
    let threads = std::thread::available_parallelism()
        .map(|n| n.get().to_string())
        .unwrap_or_else(|_| "1".into());
    let (batch, steps) = (args.batch_size.to_string(), args.steps.to_string());
    crate::python_bench::python_bench(
        "--pytorch",
        python,
        "train_pytorch.py",
        &[
            "--preset",
            &args.preset,
            "--batch-size",
            &batch,
            "--steps",
            &steps,
            "--threads",
            &threads,
        ],
    )
}
