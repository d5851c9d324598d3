//! The behaviour-cloning baseline: an MLP from the last `history` states to the action, as
//! the reference implementation's `MLPBCModel` (follow-up work found filtered BC matches the
//! decision transformer on locomotion, so the pipeline reports both).
//!
//! Its checkpoint is safetensors with its own tensor names (`layers.{i}`, `head`) and the
//! config and normalisation under the metadata key `tinydt_bc`; it has no `config.json`,
//! being nothing transformers knows.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{DType, Device, Module, Tensor};
use candle_nn::VarBuilder;
use serde::{Deserialize, Serialize};

use crate::checkpoint::{read_safetensors, write_atomic, write_safetensors, Param, Weights};
use crate::dataset::Sample;
use crate::dropout::Dropout;
use crate::error::{ModelError, Result};
use crate::layers::Linear;
use crate::norm::Normalization;

/// The metadata key that marks a BC checkpoint.
pub const BC_METADATA_KEY: &str = "tinydt_bc";

/// Whether safetensors bytes carry BC metadata (reads the header only).
pub fn is_bc_checkpoint(bytes: &[u8]) -> bool {
    safetensors::SafeTensors::read_metadata(bytes)
        .ok()
        .and_then(|(_, h)| {
            h.metadata()
                .as_ref()
                .map(|m| m.contains_key(BC_METADATA_KEY))
        })
        .unwrap_or(false)
}

/// Shape of the BC baseline.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BcConfig {
    /// Observation size. Default 17.
    pub state_dim: usize,
    /// Action size. Default 8.
    pub act_dim: usize,
    /// States it reads, the current one last. Default: the decision transformer's K.
    pub history: usize,
    /// Width of each hidden layer. Default 256.
    pub hidden: usize,
    /// Hidden layers (ReLU). Default 2.
    pub n_layer: usize,
    /// Dropout after each hidden layer during training. Default 0.1.
    pub dropout: f32,
}

impl BcConfig {
    /// The baseline for a decision transformer of context `k`.
    pub fn with_history(k: usize) -> BcConfig {
        BcConfig {
            state_dim: 17,
            act_dim: 8,
            history: k,
            hidden: 256,
            n_layer: 2,
            dropout: 0.1,
        }
    }

    /// Checks the sizes are usable.
    pub fn validate(&self) -> Result<()> {
        let sizes = [
            self.state_dim,
            self.act_dim,
            self.history,
            self.hidden,
            self.n_layer,
        ];
        if sizes.iter().any(|s| *s == 0 || *s > 1 << 16) {
            return Err(ModelError::Config(format!(
                "BC sizes must be 1 to 65536: {self:?}"
            )));
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return Err(ModelError::Config(format!(
                "BC dropout {} is not in [0, 1)",
                self.dropout
            )));
        }
        Ok(())
    }

    /// Every tensor name and shape.
    pub fn expected_tensors(&self) -> Vec<(String, Vec<usize>)> {
        let mut v = Vec::new();
        let mut width = self.history * self.state_dim;
        for i in 0..self.n_layer {
            v.push((format!("layers.{i}.weight"), vec![self.hidden, width]));
            v.push((format!("layers.{i}.bias"), vec![self.hidden]));
            width = self.hidden;
        }
        v.push(("head.weight".into(), vec![self.act_dim, width]));
        v.push(("head.bias".into(), vec![self.act_dim]));
        v
    }
}

/// The MLP.
#[derive(Debug, Clone)]
pub struct BcModel {
    cfg: BcConfig,
    layers: Vec<Linear>,
    head: Linear,
}

impl BcModel {
    /// Builds (or loads) the model under `vb`.
    pub fn new(cfg: &BcConfig, vb: VarBuilder<'_>) -> Result<BcModel> {
        cfg.validate()?;
        let mut width = cfg.history * cfg.state_dim;
        let mut layers = Vec::new();
        for i in 0..cfg.n_layer {
            layers.push(Linear::new(width, cfg.hidden, vb.pp("layers").pp(i))?);
            width = cfg.hidden;
        }
        Ok(BcModel {
            cfg: cfg.clone(),
            layers,
            head: Linear::new(width, cfg.act_dim, vb.pp("head"))?,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &BcConfig {
        &self.cfg
    }

    /// Normalised actions `[b, act_dim]` (after tanh) from normalised states
    /// `[b, history, state_dim]` and their mask `[b, history]` (padding reads as zero).
    pub fn forward(&self, states: &Tensor, mask: &Tensor, drop: &mut Dropout) -> Result<Tensor> {
        let (b, _, _) = states.dims3()?;
        let mut x = states
            .broadcast_mul(&mask.unsqueeze(2)?)?
            .reshape((b, self.cfg.history * self.cfg.state_dim))?;
        for l in &self.layers {
            x = drop.apply(&crate::fused::relu(&l.forward(&x)?)?)?;
        }
        Ok(self.head.forward(&x)?.tanh()?)
    }

    /// Sum of squared errors on the last action of each window.
    pub fn loss_sum(&self, sample: &Sample, drop: &mut Dropout) -> Result<Tensor> {
        let b = &sample.batch;
        let h = self.cfg.history;
        let pred = self.forward(&b.states, &b.mask, drop)?;
        let target = sample.targets.narrow(1, h - 1, 1)?.squeeze(1)?;
        Ok((pred - target)?.sqr()?.sum_all()?)
    }

    /// The raw action for the last `n ≤ history` raw states (oldest first).
    pub fn act(&self, norm: &Normalization, states: &[f32]) -> Result<Vec<f32>> {
        let (sd, h) = (self.cfg.state_dim, self.cfg.history);
        let n = states.len() / sd;
        if n == 0 || n > h || states.len() != n * sd {
            return Err(ModelError::BadInput(format!(
                "BC needs 1 to {h} states of {sd} values, got {} values",
                states.len()
            )));
        }
        if states.iter().any(|v| !v.is_finite()) {
            return Err(ModelError::BadInput("NaN or infinity in the states".into()));
        }
        let mut x = vec![0.0f32; h * sd];
        let mut mask = vec![0.0f32; h];
        for (i, v) in states.iter().enumerate() {
            let j = i % sd;
            x[(h - n) * sd + i] = (v - norm.state_mean[j]) / norm.state_std[j];
        }
        mask[h - n..].fill(1.0);
        let dev = Device::Cpu;
        let y = self
            .forward(
                &Tensor::from_vec(x, (1, h, sd), &dev)?,
                &Tensor::from_vec(mask, (1, h), &dev)?,
                &mut Dropout::off(),
            )?
            .flatten_all()?
            .to_vec1::<f32>()?;
        Ok(norm.denormalize_action(&y))
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct BcMetadata {
    config: BcConfig,
    normalization: Normalization,
}

/// A BC checkpoint: config, normalisation and weights.
#[derive(Debug, Clone)]
pub struct BcCheckpoint {
    /// Shape.
    pub config: BcConfig,
    /// Normalisation (states and actions; the return scale is unused).
    pub normalization: Normalization,
    /// Tensors by name.
    pub weights: Weights,
}

impl BcCheckpoint {
    /// A fresh model from `seed`: weights and biases uniform in ±1/√fan_in, as PyTorch's
    /// `nn.Linear`, from a ChaCha8 stream in name order.
    pub fn init(config: &BcConfig, normalization: Normalization, seed: u64) -> Result<Self> {
        use rand::{Rng, SeedableRng};
        config.validate()?;
        normalization.validate(config.state_dim, config.act_dim)?;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut expected = config.expected_tensors();
        expected.sort();
        let mut weights = Weights::new();
        let fan_in: HashMap<String, usize> = config
            .expected_tensors()
            .into_iter()
            .filter(|(n, _)| n.ends_with(".weight"))
            .map(|(n, s)| (n.trim_end_matches(".weight").to_string(), s[1]))
            .collect();
        for (name, shape) in expected {
            let layer = name.rsplit_once('.').map(|(l, _)| l).unwrap_or(&name);
            let bound = 1.0 / (fan_in[layer] as f32).sqrt();
            let n: usize = shape.iter().product();
            let data = (0..n).map(|_| rng.random_range(-bound..bound)).collect();
            weights.insert(name, Param { shape, data });
        }
        Ok(BcCheckpoint {
            config: config.clone(),
            normalization,
            weights,
        })
    }

    /// Checks names, shapes and finiteness.
    pub fn validate(&self) -> Result<()> {
        self.config.validate()?;
        self.normalization
            .validate(self.config.state_dim, self.config.act_dim)?;
        crate::checkpoint::check_tensors(&self.weights, &self.config.expected_tensors())
    }

    /// The candle model on the CPU.
    pub fn model(&self) -> Result<BcModel> {
        let device = Device::Cpu;
        let map = crate::checkpoint::tensors(&self.weights, &device)?;
        BcModel::new(
            &self.config,
            VarBuilder::from_tensors(map, DType::F32, &device),
        )
    }

    /// The safetensors bytes (deterministic).
    pub fn to_safetensors(&self) -> Result<Vec<u8>> {
        let meta = serde_json::to_string(&BcMetadata {
            config: self.config.clone(),
            normalization: self.normalization.clone(),
        })
        .map_err(|e| ModelError::Config(e.to_string()))?;
        write_safetensors(&self.weights, &[(BC_METADATA_KEY, &meta)])
    }

    /// Parses safetensors bytes written by [`BcCheckpoint::to_safetensors`].
    pub fn from_safetensors(bytes: &[u8]) -> Result<BcCheckpoint> {
        let (weights, metadata) = read_safetensors(bytes)?;
        let meta = metadata.get(BC_METADATA_KEY).ok_or_else(|| {
            ModelError::Config(format!(
                "no `{BC_METADATA_KEY}` metadata: not a BC checkpoint"
            ))
        })?;
        let meta: BcMetadata = serde_json::from_str(meta)
            .map_err(|e| ModelError::Config(format!("{BC_METADATA_KEY} metadata: {e}")))?;
        let ck = BcCheckpoint {
            config: meta.config,
            normalization: meta.normalization,
            weights,
        };
        ck.validate()?;
        Ok(ck)
    }

    /// Writes `path` through a `.partial` file.
    pub fn save(&self, path: &Path) -> Result<()> {
        self.validate()?;
        write_atomic(path, &self.to_safetensors()?)
    }
}
