//! Training steps per second of the decision transformer on synthetic data, candle inference
//! actions per second, and (with a Python) the same model, batch, loss and optimizer in
//! PyTorch in the same run (`tinydt bench train`).

use std::path::PathBuf;
use std::time::Instant;

use dt_model::{Checkpoint, Dataset, DtConfig, TrainConfig, Trainer, Trajectory};
use dt_sim::{ACTION_DIM, STATE_DIM};
use rand::{Rng, SeedableRng};
use serde::Serialize;
use serde_json::Value;

use crate::error::bail;

/// What [`measure`] times.
#[derive(Debug, Clone)]
pub struct TrainOptions {
    /// Model preset: `paper` or `quick`.
    pub preset: String,
    /// Windows per batch.
    pub batch_size: usize,
    /// Timed training steps (after 3 warm-up steps).
    pub steps: usize,
    /// The Python interpreter to time PyTorch with (`benches/train_pytorch.py`).
    pub pytorch: Option<PathBuf>,
}

/// What `tinydt bench train --json` prints.
#[derive(Debug, Clone, Serialize)]
pub struct TrainBench {
    /// Model preset.
    pub preset: String,
    /// Windows per batch.
    pub batch_size: usize,
    /// Context length K.
    pub context: usize,
    /// Parameters of the model.
    pub params: usize,
    /// Cores the trainer uses.
    pub threads: usize,
    /// Training steps per second (median step).
    pub steps_per_s: f64,
    /// Milliseconds per training step.
    pub ms_per_step: f64,
    /// Tokens (3 a timestep) per second.
    pub tokens_per_s: f64,
    /// candle's forward on one full context, actions per second.
    pub inference_actions_per_s: f64,
    /// What the PyTorch script printed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pytorch: Option<Value>,
    /// Our steps/s over PyTorch's.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub speedup_over_pytorch: Option<f64>,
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

/// Median seconds per training step after 3 warm-up steps.
fn time_training(
    trainer: &mut Trainer<Checkpoint>,
    data: &Dataset,
    steps: usize,
) -> crate::Result<f64> {
    for _ in 0..3 {
        trainer.step(data)?;
    }
    let mut times = Vec::with_capacity(steps);
    while !trainer.is_done() {
        let t = Instant::now();
        trainer.step(data)?;
        times.push(t.elapsed().as_secs_f64());
    }
    Ok(dt_sim::Summary::of(&times).median)
}

/// Median seconds of candle's forward on one full K-step context, as a policy runs it.
fn time_inference(init: &Checkpoint, norm: &dt_model::Normalization) -> crate::Result<f64> {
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
    Ok(dt_sim::Summary::of(&inf).median)
}

/// Times training and inference of the `options.preset` model on synthetic data.
pub fn measure(options: &TrainOptions) -> crate::Result<TrainBench> {
    if options.steps == 0 || options.batch_size == 0 {
        bail!("--steps and --batch-size must be positive");
    }
    let cfg = DtConfig::preset(&options.preset)?;
    let data = Dataset::new(synthetic(20, cfg.max_ep_len), STATE_DIM, ACTION_DIM)?;
    let norm = data.normalization(dt_model::DEFAULT_RETURN_HORIZON, cfg.max_ep_len);
    let init = Checkpoint::init(&cfg, norm.clone(), 0)?;
    let schedule = TrainConfig {
        steps: options.steps + 3,
        batch_size: options.batch_size,
        ..TrainConfig::default()
    };
    let mut trainer = Trainer::new(init.clone(), norm.clone(), schedule)?;
    let step_s = time_training(&mut trainer, &data, options.steps)?;
    let tokens = (options.batch_size * 3 * cfg.context) as f64;
    let act_s = time_inference(&init, &norm)?;
    let pytorch = match &options.pytorch {
        Some(python) => Some(pytorch(python, options)?),
        None => None,
    };
    let speedup_over_pytorch = pytorch
        .as_ref()
        .map(|py| (1.0 / step_s) / py["steps_per_s"].as_f64().unwrap_or(f64::NAN));
    Ok(TrainBench {
        preset: options.preset.clone(),
        batch_size: options.batch_size,
        context: cfg.context,
        params: init.weights.values().map(|p| p.data.len()).sum::<usize>(),
        threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
        steps_per_s: 1.0 / step_s,
        ms_per_step: 1e3 * step_s,
        tokens_per_s: tokens / step_s,
        inference_actions_per_s: 1.0 / act_s,
        pytorch,
        speedup_over_pytorch,
    })
}

fn pytorch(python: &std::path::Path, options: &TrainOptions) -> crate::Result<Value> {
    // Our trainer uses every core (one shard per core), so PyTorch gets them all too.
    let threads = std::thread::available_parallelism()
        .map(|n| n.get().to_string())
        .unwrap_or_else(|_| "1".into());
    let (batch, steps) = (options.batch_size.to_string(), options.steps.to_string());
    super::python_bench(
        "--pytorch",
        python,
        "train_pytorch.py",
        &[
            "--preset",
            &options.preset,
            "--batch-size",
            &batch,
            "--steps",
            &steps,
            "--threads",
            &threads,
        ],
    )
}
