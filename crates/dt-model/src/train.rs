//! Training: seeded batches, AdamW with warm-up and clipping, a loss log, and a state that
//! resumes a run exactly.
//!
//! Step `i` draws its batch and its dropout masks from a ChaCha8 stream seeded by the run
//! seed on stream `i`, so a run resumed at step `i` continues exactly as the uninterrupted
//! run would have.

use std::path::Path;

use candle_core::backprop::GradStore;
use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{VarBuilder, VarMap};
use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::bc::{BcCheckpoint, BcModel};
use crate::checkpoint::{read_safetensors, write_atomic, write_safetensors, Param, Weights};
use crate::dataset::{Dataset, Sample};
use crate::dropout::Dropout;
use crate::error::{ModelError, Result};
use crate::model::DecisionTransformer;
use crate::norm::Normalization;
use crate::optim::{clip_factor, grad_norm, scheduled_lr, AdamW, AdamWParams, LrSchedule};
use crate::Checkpoint;

/// How to train.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// Optimizer steps. Default 2000.
    pub steps: usize,
    /// Windows per batch. Default 64.
    pub batch_size: usize,
    /// Peak learning rate. Default 1e-3.
    pub lr: f64,
    /// Linear warm-up steps. Default 200.
    pub warmup_steps: usize,
    /// Global gradient-norm clip. Default 0.25 (the reference implementation's).
    pub grad_clip: f64,
    /// AdamW's decoupled weight decay. Default 1e-4.
    pub weight_decay: f64,
    /// Seed of batches and dropout.
    pub seed: u64,
    /// The learning rate at the last step as a fraction of `lr`, reached by a cosine from the
    /// end of the warm-up. Default 1 (constant after the warm-up, the DT paper's). Files from
    /// before it trained at a constant rate.
    #[serde(default = "constant")]
    pub final_lr_fraction: f64,
}

fn constant() -> f64 {
    1.0
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            steps: 2000,
            batch_size: 64,
            lr: 1e-3,
            warmup_steps: 200,
            grad_clip: 0.25,
            weight_decay: 1e-4,
            seed: 0,
            final_lr_fraction: 1.0,
        }
    }
}

impl TrainConfig {
    /// Checks the numbers make sense.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(ModelError::Config(m));
        if self.batch_size == 0 || self.batch_size > 1 << 16 {
            return bad(format!(
                "batch size {} is not in 1..=65536",
                self.batch_size
            ));
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return bad(format!("learning rate {} must be positive", self.lr));
        }
        if !(self.grad_clip.is_finite() && self.grad_clip > 0.0) {
            return bad(format!("gradient clip {} must be positive", self.grad_clip));
        }
        if !(self.final_lr_fraction.is_finite() && (0.0..=1.0).contains(&self.final_lr_fraction)) {
            return bad(format!(
                "final learning-rate fraction {} must be 0 to 1",
                self.final_lr_fraction
            ));
        }
        if !(self.weight_decay.is_finite() && self.weight_decay >= 0.0) {
            return bad(format!("weight decay {} must be ≥ 0", self.weight_decay));
        }
        Ok(())
    }

    /// The training schedule of a model preset (`quick`, `paper`), seed 0, batch 64.
    pub fn preset(name: &str) -> Result<TrainConfig> {
        let (steps, lr) = match name {
            "quick" | "tiny" => (3000, 1e-3),
            "paper" => (4000, 6e-4),
            other => {
                return Err(ModelError::Config(format!(
                    "unknown preset `{other}` (paper, quick, tiny)"
                )))
            }
        };
        Ok(TrainConfig {
            steps,
            lr,
            warmup_steps: steps / 10,
            ..TrainConfig::default()
        })
    }

    /// Whether a run saved with `self` may continue under `other` (only the step count may
    /// change).
    fn resumable_as(&self, other: &TrainConfig) -> bool {
        TrainConfig {
            steps: other.steps,
            ..self.clone()
        } == *other
    }
}

/// One logged step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LossPoint {
    /// Step number, from 1.
    pub step: usize,
    /// The batch loss before the update.
    pub loss: f32,
    /// The learning rate used.
    pub lr: f64,
    /// The gradient norm before clipping.
    pub grad_norm: f64,
    /// The gradient norm of the return token's embedding (`embed_return.*`) alone, before
    /// clipping: how much the loss asks of the return token (0 for BC, which has none).
    #[serde(default)]
    pub return_grad_norm: f64,
    /// The norm of the return token's embedding weights after the step: a token the model
    /// learns to ignore decays towards 0 under weight decay.
    #[serde(default)]
    pub return_embed_norm: f64,
}

/// The variables of the return token's embedding among `vars`.
fn return_embedding(vars: &NamedVars) -> NamedVars {
    vars.iter()
        .filter(|(n, _)| n.starts_with("embed_return."))
        .cloned()
        .collect()
}

/// What can be trained: a model over a [`VarMap`] with a loss on sampled windows.
pub trait Learner: Sized + std::fmt::Debug + Sync {
    /// Builds the model over the variables of `vb`.
    fn build(&self, vb: VarBuilder<'_>) -> Result<Self::Model>;
    /// The model type.
    type Model: std::fmt::Debug + Sync;
    /// Steps in each window.
    fn window(&self) -> usize;
    /// Dropout probability during training.
    fn dropout(&self) -> f32;
    /// The summed squared error of `model` on a sample (the loss is this over
    /// [`Learner::targets`]).
    fn loss_sum(model: &Self::Model, sample: &Sample, drop: &mut Dropout) -> Result<Tensor>;
    /// How many target values of a sample the loss averages over.
    fn targets(&self, sample: &Sample) -> Result<f64>;
    /// Rows of the timestep embedding (timesteps are clamped below it).
    fn max_ep_len(&self) -> usize;
    /// The initial weights.
    fn weights(&self) -> &Weights;
    /// Writes this model with `weights` instead of its own as its kind of checkpoint.
    fn save_with(&self, weights: &Weights, path: &Path) -> Result<()>;
}

impl Learner for Checkpoint {
    type Model = DecisionTransformer;
    fn build(&self, vb: VarBuilder<'_>) -> Result<DecisionTransformer> {
        DecisionTransformer::new(&self.config, vb)
    }
    fn window(&self) -> usize {
        self.config.context
    }
    fn dropout(&self) -> f32 {
        self.config.dropout
    }
    fn loss_sum(
        model: &DecisionTransformer,
        sample: &Sample,
        drop: &mut Dropout,
    ) -> Result<Tensor> {
        let pred = model.forward(&sample.batch, drop)?;
        masked_sse(&pred, &sample.targets, &sample.batch.mask)
    }
    fn targets(&self, sample: &Sample) -> Result<f64> {
        let real = sample.batch.mask.sum_all()?.to_scalar::<f32>()? as f64;
        Ok(real * self.config.act_dim as f64)
    }
    fn max_ep_len(&self) -> usize {
        self.config.max_ep_len
    }
    fn weights(&self) -> &Weights {
        &self.weights
    }
    fn save_with(&self, weights: &Weights, path: &Path) -> Result<()> {
        Checkpoint {
            weights: weights.clone(),
            ..self.clone()
        }
        .save(path)
    }
}

impl Learner for BcCheckpoint {
    type Model = BcModel;
    fn build(&self, vb: VarBuilder<'_>) -> Result<BcModel> {
        BcModel::new(&self.config, vb)
    }
    fn window(&self) -> usize {
        self.config.history
    }
    fn dropout(&self) -> f32 {
        self.config.dropout
    }
    fn loss_sum(model: &BcModel, sample: &Sample, drop: &mut Dropout) -> Result<Tensor> {
        model.loss_sum(sample, drop)
    }
    fn targets(&self, sample: &Sample) -> Result<f64> {
        Ok((sample.batch.states.dim(0)? * self.config.act_dim) as f64)
    }
    fn max_ep_len(&self) -> usize {
        usize::MAX
    }
    fn weights(&self) -> &Weights {
        &self.weights
    }
    fn save_with(&self, weights: &Weights, path: &Path) -> Result<()> {
        BcCheckpoint {
            weights: weights.clone(),
            ..self.clone()
        }
        .save(path)
    }
}

/// Squared error summed over the real (mask 1) steps: `Σ mask·(p − t)²`.
pub fn masked_sse(pred: &Tensor, target: &Tensor, mask: &Tensor) -> Result<Tensor> {
    let sq = (pred - target)?.sqr()?.broadcast_mul(&mask.unsqueeze(2)?)?;
    Ok(sq.sum_all()?)
}

/// The batch is cut into this many shards, each run forward and backward on its own thread
/// when there are cores for it, and their gradients summed in shard order. The count is
/// fixed, so the result does not depend on the number of threads.
pub const SHARDS: usize = 2;

/// Rows `[start, start + len)` of every tensor of a sample.
fn shard(s: &Sample, start: usize, len: usize) -> Result<Sample> {
    let b = &s.batch;
    Ok(Sample {
        batch: crate::model::Batch {
            states: b.states.narrow(0, start, len)?,
            actions: b.actions.narrow(0, start, len)?,
            returns_to_go: b.returns_to_go.narrow(0, start, len)?,
            timesteps: b.timesteps.narrow(0, start, len)?,
            mask: b.mask.narrow(0, start, len)?,
        },
        targets: s.targets.narrow(0, start, len)?,
    })
}

/// The weights the forward pass sees, from the trained (latent) ones: fake quantization for
/// quantization-aware training.
pub type WeightTransform = Box<dyn Fn(&Weights) -> Result<Weights> + Send + Sync>;

/// A training run in progress.
pub struct Trainer<L: Learner> {
    learner: L,
    model: L::Model,
    vars: Vec<(String, Var)>,
    opt: AdamW,
    cfg: TrainConfig,
    norm: Normalization,
    log: Vec<LossPoint>,
    masks: Vec<(usize, Tensor)>,
    transform: Option<WeightTransform>,
    pools: ShardPools,
    /// The return token's embedding variables (none for BC), for the log.
    return_vars: NamedVars,
    /// A decision transformer whose actions replace the demonstrations' as targets
    /// ([`Trainer::distill_from`]).
    teacher: Option<DecisionTransformer>,
}

/// One single-thread pool per shard (one pool in all on a one-core machine, or when the run
/// was given one thread), made on first use: the explicit home of candle's threads during a
/// step.
#[derive(Default)]
struct ShardPools {
    pools: std::sync::OnceLock<Vec<rayon::ThreadPool>>,
    /// Threads asked for (0: one per shard, as far as there are cores).
    threads: usize,
}

impl ShardPools {
    fn get_or_try_init(&self) -> Result<&[rayon::ThreadPool]> {
        if let Some(p) = self.pools.get() {
            return Ok(p);
        }
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let threads = if self.threads == 0 {
            cores
        } else {
            self.threads
        };
        let pools = (0..SHARDS.min(threads))
            .map(|_| rayon::ThreadPoolBuilder::new().num_threads(1).build())
            .collect::<std::result::Result<Vec<_>, _>>()
            .map_err(|e| ModelError::Config(format!("cannot start a training thread: {e}")))?;
        Ok(self.pools.get_or_init(|| pools))
    }
}

impl<L: Learner> std::fmt::Debug for Trainer<L> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Trainer")
            .field("learner", &self.learner)
            .field("step", &self.step_count())
            .field("masks", &self.masks.len())
            .field("transform", &self.transform.is_some())
            .finish()
    }
}

/// What a resumed run needs beyond the weights: the step, the log and the moments.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct StateMeta {
    config: TrainConfig,
    step: usize,
    log: Vec<LossPoint>,
}

const STATE_KEY: &str = "tinydt_train";

impl<L: Learner> Trainer<L> {
    /// A run from `learner`'s initial weights.
    pub fn new(learner: L, norm: Normalization, cfg: TrainConfig) -> Result<Self> {
        cfg.validate()?;
        let (model, vars) = build_vars(&learner, learner.weights())?;
        let opt = AdamW::new(AdamWParams {
            weight_decay: cfg.weight_decay,
            ..AdamWParams::default()
        });
        Ok(Trainer {
            learner,
            model,
            return_vars: return_embedding(&vars),
            vars,
            opt,
            cfg,
            norm,
            log: Vec::new(),
            masks: Vec::new(),
            transform: None,
            pools: ShardPools::default(),
            teacher: None,
        })
    }

    /// Holds the weights where `masks` (by tensor name, 1 keep, 0 pruned) is 0 at zero:
    /// applied now and after every step (fine-tuning after pruning).
    pub fn hold_masks(
        &mut self,
        masks: &std::collections::BTreeMap<String, Vec<f32>>,
    ) -> Result<()> {
        self.masks.clear();
        for (name, mask) in masks {
            let i = self
                .vars
                .iter()
                .position(|(n, _)| n == name)
                .ok_or_else(|| ModelError::MissingTensor(name.clone()))?;
            let t = self.vars[i].1.as_tensor();
            if mask.len() != t.elem_count() {
                return Err(ModelError::BadShape {
                    name: name.clone(),
                    expected: t.dims().to_vec(),
                    found: vec![mask.len()],
                });
            }
            self.masks
                .push((i, Tensor::from_slice(mask, t.dims(), t.device())?));
        }
        self.apply_masks()
    }

    fn apply_masks(&self) -> Result<()> {
        for (i, m) in &self.masks {
            let v = &self.vars[*i].1;
            v.set(&(v.as_tensor() * m)?)?;
        }
        Ok(())
    }

    /// Trains through `transform`: each step's forward and backward pass see
    /// `transform(weights)` and the gradient updates the weights themselves (the
    /// straight-through estimator, when `transform` is fake quantization).
    pub fn train_through(&mut self, transform: WeightTransform) {
        self.transform = Some(transform);
    }

    fn set_weights(&self, w: &Weights) -> Result<()> {
        for (name, var) in &self.vars {
            if let Some(p) = w.get(name) {
                let t = var.as_tensor();
                var.set(&Tensor::from_slice(&p.data, t.dims(), t.device())?)?;
            }
        }
        Ok(())
    }

    /// A run continued from a state file written by [`Trainer::save_state`]. Only
    /// `cfg.steps` may differ from the saved run's config.
    pub fn resume(learner: L, norm: Normalization, cfg: TrainConfig, path: &Path) -> Result<Self> {
        cfg.validate()?;
        let io = |source| ModelError::Io {
            path: path.display().to_string(),
            source,
        };
        let bytes = std::fs::read(path).map_err(io)?;
        let (tensors, metadata) = read_safetensors(&bytes)?;
        let meta: StateMeta = metadata
            .get(STATE_KEY)
            .ok_or_else(|| ModelError::Config("not a training state (no metadata)".into()))
            .and_then(|m| {
                serde_json::from_str(m)
                    .map_err(|e| ModelError::Config(format!("training state: {e}")))
            })?;
        if !meta.config.resumable_as(&cfg) {
            return Err(ModelError::Config(format!(
                "the saved run was trained with {:?}; only the step count may change on resume",
                meta.config
            )));
        }
        let (params, moments): (Weights, Weights) = tensors
            .into_iter()
            .partition(|(n, _)| n.starts_with("param."));
        let params: Weights = params
            .into_iter()
            .map(|(n, p)| (n["param.".len()..].to_string(), p))
            .collect();
        crate::checkpoint::check_tensors(&params, &shapes(learner.weights()))?;
        let (model, vars) = build_vars(&learner, &params)?;
        let opt = AdamW::restore(
            AdamWParams {
                weight_decay: cfg.weight_decay,
                ..AdamWParams::default()
            },
            meta.step as u64,
            &moments,
            &vars,
        )?;
        Ok(Trainer {
            learner,
            model,
            return_vars: return_embedding(&vars),
            vars,
            opt,
            cfg,
            norm,
            log: meta.log,
            masks: Vec::new(),
            transform: None,
            pools: ShardPools::default(),
            teacher: None,
        })
    }

    /// Steps done so far.
    pub fn step_count(&self) -> usize {
        self.opt.steps() as usize
    }

    /// Whether every configured step is done.
    pub fn is_done(&self) -> bool {
        self.step_count() >= self.cfg.steps
    }

    /// The loss log.
    pub fn log(&self) -> &[LossPoint] {
        &self.log
    }

    /// The model being trained.
    pub fn model(&self) -> &L::Model {
        &self.model
    }

    /// The loss of `sample` and its gradients, summed over [`SHARDS`] slices of the batch
    /// run in parallel, each with its own dropout seed.
    fn loss_and_gradients(&self, sample: &Sample, seeds: &[u64]) -> Result<(f32, GradStore)> {
        let total = self.learner.targets(sample)?;
        let b = self.cfg.batch_size;
        let per = b.div_ceil(SHARDS);
        let parts: Vec<(usize, usize, u64)> = (0..SHARDS)
            .map(|k| (k * per, per.min(b.saturating_sub(k * per)), seeds[k]))
            .filter(|(_, len, _)| *len > 0)
            .collect();
        let run = |(start, len, seed): (usize, usize, u64)| -> Result<(f32, GradStore)> {
            let mut part = shard(sample, start, len)?;
            if let Some(teacher) = &self.teacher {
                // The teacher's actions on the same windows, without dropout or gradient.
                part.targets = teacher.forward(&part.batch, &mut Dropout::off())?.detach();
            }
            let mut drop = Dropout::seeded(self.learner.dropout(), seed);
            let loss = (L::loss_sum(&self.model, &part, &mut drop)? / total)?;
            Ok((loss.to_scalar::<f32>()?, loss.backward()?))
        };
        // Each shard runs in its own one-thread pool, so candle's matrix products (which ask
        // rayon for as many threads as there are cores) stay on that shard's thread.
        let pools = self.pools.get_or_try_init()?;
        let results: Vec<Result<(f32, GradStore)>> = if pools.len() > 1 {
            std::thread::scope(|scope| {
                let handles: Vec<_> = parts
                    .iter()
                    .zip(pools)
                    .map(|(p, pool)| scope.spawn(move || pool.install(|| run(*p))))
                    .collect();
                handles
                    .into_iter()
                    .map(|h| {
                        h.join().unwrap_or_else(|_| {
                            Err(ModelError::Config("a training thread panicked".into()))
                        })
                    })
                    .collect()
            })
        } else {
            parts.iter().map(|p| pools[0].install(|| run(*p))).collect()
        };
        let mut value = 0.0f32;
        let mut grads: Option<GradStore> = None;
        for r in results {
            let (v, g) = r?;
            value += v;
            grads = Some(match grads {
                None => g,
                Some(acc) => self.add_gradients(acc, &g)?,
            });
        }
        let grads = grads.ok_or_else(|| ModelError::Config("empty batch".into()))?;
        Ok((value, grads))
    }

    /// `acc + g`, variable by variable.
    fn add_gradients(&self, mut acc: GradStore, g: &GradStore) -> Result<GradStore> {
        for (_, var) in &self.vars {
            if let Some(x) = g.get(var.as_tensor()) {
                let sum = match acc.get(var.as_tensor()) {
                    Some(a) => (a + x)?,
                    None => x.clone(),
                };
                acc.insert(var.as_tensor(), sum);
            }
        }
        Ok(acc)
    }

    /// One optimizer step on a batch from `data`.
    pub fn step(&mut self, data: &Dataset) -> Result<LossPoint> {
        let i = self.step_count();
        let mut rng = ChaCha8Rng::seed_from_u64(self.cfg.seed);
        rng.set_stream(i as u64);
        let sample = data.sample(
            &self.norm,
            self.learner.window(),
            self.cfg.batch_size,
            self.learner.max_ep_len(),
            &mut rng,
        )?;
        let seeds: Vec<u64> = (0..SHARDS).map(|_| rng.next_u64()).collect();
        let latent = match &self.transform {
            Some(f) => {
                let w = self.weights()?;
                self.set_weights(&f(&w)?)?;
                Some(w)
            }
            None => None,
        };
        let (value, grads) = self.loss_and_gradients(&sample, &seeds)?;

        if let Some(w) = latent {
            self.set_weights(&w)?;
        }
        let norm = grad_norm(&self.vars, &grads)?;
        let return_grad_norm = grad_norm(&self.return_vars, &grads)?;
        if !value.is_finite() || !norm.is_finite() {
            return Err(ModelError::Diverged { step: i + 1 });
        }
        let schedule = LrSchedule {
            lr: self.cfg.lr,
            warmup_steps: self.cfg.warmup_steps,
            steps: self.cfg.steps,
            final_lr_fraction: self.cfg.final_lr_fraction,
        };
        let lr = scheduled_lr(&schedule, i);
        self.opt.step(
            &self.vars,
            &grads,
            lr,
            clip_factor(norm, self.cfg.grad_clip),
        )?;
        self.apply_masks()?;
        let mut embed_sq = 0.0f64;
        for (_, v) in &self.return_vars {
            embed_sq += v.as_tensor().sqr()?.sum_all()?.to_scalar::<f32>()? as f64;
        }
        let point = LossPoint {
            step: i + 1,
            loss: value,
            lr,
            grad_norm: norm,
            return_grad_norm,
            return_embed_norm: embed_sq.sqrt(),
        };
        self.log.push(point);
        Ok(point)
    }

    /// Distillation: from now on the targets are `teacher`'s actions on each sampled window
    /// (its eval-mode forward pass), not the demonstrations'. For a decision transformer learner
    /// whose windows the teacher reads with the same normalisation (the caller checks it); the
    /// teacher's context may be longer than the windows (it sees them left-padded).
    pub fn distill_from(&mut self, teacher: DecisionTransformer) {
        self.teacher = Some(teacher);
    }

    /// Runs the batch's shards on at most `threads` threads (0, the default: one per
    /// shard, as far as there are cores), so that two runs can share a machine side by side.
    /// The results do not depend on it. Takes effect before the first step.
    pub fn set_threads(&mut self, threads: usize) {
        if self.pools.pools.get().is_none() {
            self.pools.threads = threads;
        }
    }

    /// The current weights.
    pub fn weights(&self) -> Result<Weights> {
        let mut w = Weights::new();
        for (name, var) in &self.vars {
            let t = var.as_tensor();
            w.insert(
                name.clone(),
                Param {
                    shape: t.dims().to_vec(),
                    data: t.flatten_all()?.to_vec1()?,
                },
            );
        }
        Ok(w)
    }

    /// Writes everything [`Trainer::resume`] needs to `path` (through a `.partial` file).
    pub fn save_state(&self, path: &Path) -> Result<()> {
        let mut tensors: Weights = self
            .weights()?
            .into_iter()
            .map(|(n, p)| (format!("param.{n}"), p))
            .collect();
        tensors.extend(self.opt.state()?);
        let meta = serde_json::to_string(&StateMeta {
            config: self.cfg.clone(),
            step: self.step_count(),
            log: self.log.clone(),
        })
        .map_err(|e| ModelError::Config(e.to_string()))?;
        write_atomic(path, &write_safetensors(&tensors, &[(STATE_KEY, &meta)])?)
    }
}

/// Trainable variables by name, in name order.
type NamedVars = Vec<(String, Var)>;

/// The steps a run saved in a training state file had taken.
pub fn saved_steps(path: &Path) -> Result<usize> {
    let bytes = std::fs::read(path).map_err(|source| ModelError::Io {
        path: path.display().to_string(),
        source,
    })?;
    let (_, header) = safetensors::SafeTensors::read_metadata(&bytes)
        .map_err(|e| ModelError::Safetensors(e.to_string()))?;
    let meta: StateMeta = header
        .metadata()
        .as_ref()
        .and_then(|m| m.get(STATE_KEY))
        .and_then(|m| serde_json::from_str(m).ok())
        .ok_or_else(|| ModelError::Config("not a training state".into()))?;
    Ok(meta.step)
}

fn shapes(w: &Weights) -> Vec<(String, Vec<usize>)> {
    w.iter()
        .map(|(n, p)| (n.clone(), p.shape.clone()))
        .collect()
}

/// The model over fresh variables holding `weights`, and those variables in name order.
fn build_vars<L: Learner>(learner: &L, weights: &Weights) -> Result<(L::Model, NamedVars)> {
    let dev = Device::Cpu;
    let varmap = VarMap::new();
    {
        let mut data = varmap
            .data()
            .lock()
            .map_err(|_| ModelError::Config("variable map lock poisoned".into()))?;
        for (name, p) in weights {
            let t = Tensor::from_slice(&p.data, p.shape.as_slice(), &dev)?;
            data.insert(name.clone(), Var::from_tensor(&t)?);
        }
    }
    let model = learner.build(VarBuilder::from_varmap(&varmap, DType::F32, &dev))?;
    let data = varmap
        .data()
        .lock()
        .map_err(|_| ModelError::Config("variable map lock poisoned".into()))?;
    if data.len() != weights.len() {
        return Err(ModelError::Config(
            "the model created tensors that were not in its weights".into(),
        ));
    }
    let mut vars: Vec<(String, Var)> = data.iter().map(|(n, v)| (n.clone(), v.clone())).collect();
    vars.sort_by(|a, b| a.0.cmp(&b.0));
    Ok((model, vars))
}
