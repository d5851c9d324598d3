//! Checkpoints: safetensors in transformers' `DecisionTransformerModel` layout, with a
//! `config.json` beside them and our normalisation in the metadata.
//!
//! The file is written by hand (the format is a little-endian u64 header length, a JSON
//! header, then the raw tensors) so that the same weights always give the same bytes: keys
//! sorted, tensors in name order. Reading goes through the `safetensors` crate, which
//! validates the header and every offset.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;

use serde::{Deserialize, Serialize};
use serde_json::{json, Value};

use crate::config::DtConfig;
use crate::error::{ModelError, Result};
use crate::model::DecisionTransformer;
use crate::norm::Normalization;

/// One named f32 tensor, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Param {
    /// Shape.
    pub shape: Vec<usize>,
    /// Values.
    pub data: Vec<f32>,
}

/// All tensors of a model by name (sorted).
pub type Weights = BTreeMap<String, Param>;

/// What we store in the safetensors metadata under the key `tinydt`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct TinydtMetadata {
    config: DtConfig,
    normalization: Normalization,
}

/// A loaded checkpoint: config, normalisation and weights.
#[derive(Debug, Clone)]
pub struct Checkpoint {
    /// The model configuration.
    pub config: DtConfig,
    /// Normalisation (identity for a checkpoint saved by transformers).
    pub normalization: Normalization,
    /// Every tensor, by transformers' name.
    pub weights: Weights,
}

/// Every tensor name and shape the config implies, in transformers' layout.
pub fn expected_tensors(cfg: &DtConfig) -> Vec<(String, Vec<usize>)> {
    let (h, s, a, m) = (cfg.hidden, cfg.state_dim, cfg.act_dim, cfg.mlp);
    let mut v: Vec<(String, Vec<usize>)> = vec![
        ("embed_timestep.weight".into(), vec![cfg.max_ep_len, h]),
        ("embed_return.weight".into(), vec![h, 1]),
        ("embed_return.bias".into(), vec![h]),
        ("embed_state.weight".into(), vec![h, s]),
        ("embed_state.bias".into(), vec![h]),
        ("embed_action.weight".into(), vec![h, a]),
        ("embed_action.bias".into(), vec![h]),
        ("embed_ln.weight".into(), vec![h]),
        ("embed_ln.bias".into(), vec![h]),
        ("encoder.wte.weight".into(), vec![1, h]),
        ("encoder.wpe.weight".into(), vec![cfg.n_positions(), h]),
        ("encoder.ln_f.weight".into(), vec![h]),
        ("encoder.ln_f.bias".into(), vec![h]),
        ("predict_state.weight".into(), vec![s, h]),
        ("predict_state.bias".into(), vec![s]),
        ("predict_action.0.weight".into(), vec![a, h]),
        ("predict_action.0.bias".into(), vec![a]),
        ("predict_return.weight".into(), vec![1, h]),
        ("predict_return.bias".into(), vec![1]),
    ];
    for i in 0..cfg.n_layer {
        let p = format!("encoder.h.{i}.");
        for (name, shape) in [
            ("ln_1.weight", vec![h]),
            ("ln_1.bias", vec![h]),
            ("attn.c_attn.weight", vec![h, 3 * h]),
            ("attn.c_attn.bias", vec![3 * h]),
            ("attn.c_proj.weight", vec![h, h]),
            ("attn.c_proj.bias", vec![h]),
            ("ln_2.weight", vec![h]),
            ("ln_2.bias", vec![h]),
            ("mlp.c_fc.weight", vec![h, m]),
            ("mlp.c_fc.bias", vec![m]),
            ("mlp.c_proj.weight", vec![m, h]),
            ("mlp.c_proj.bias", vec![h]),
        ] {
            v.push((format!("{p}{name}"), shape));
        }
    }
    v
}

/// The `config.json` path beside a checkpoint.
pub fn config_path(checkpoint: &Path) -> PathBuf {
    checkpoint.with_file_name("config.json")
}

impl Checkpoint {
    /// A freshly initialised model, GPT-2 style, from `seed` (candle's CPU generator cannot
    /// be seeded, so the values come from our own ChaCha8 stream, tensor by tensor in name
    /// order): weights normal with std 0.02 (0.02/√(2·n_layer) for the residual projections),
    /// biases 0, LayerNorm weights 1, `wpe` 0.
    pub fn init(config: &DtConfig, normalization: Normalization, seed: u64) -> Result<Checkpoint> {
        use rand::{Rng, SeedableRng};
        config.validate()?;
        normalization.validate(config.state_dim, config.act_dim)?;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut normal = move |std: f64| -> f32 {
            // Box–Muller; u1 in (0, 1] keeps the logarithm finite.
            let u1: f64 = 1.0 - rng.random::<f64>();
            let u2: f64 = rng.random::<f64>();
            (std * (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
        };
        let mut expected = expected_tensors(config);
        expected.sort();
        let proj_std = crate::layers::INIT_STD / (2.0 * config.n_layer as f64).sqrt();
        let mut weights = Weights::new();
        for (name, shape) in expected {
            let n: usize = shape.iter().product();
            let data = if name == "encoder.wpe.weight" || name.ends_with(".bias") {
                vec![0.0; n]
            } else if name.contains("ln") && name.ends_with(".weight") {
                vec![1.0; n]
            } else if name.ends_with("c_proj.weight") {
                (0..n).map(|_| normal(proj_std)).collect()
            } else {
                (0..n).map(|_| normal(crate::layers::INIT_STD)).collect()
            };
            weights.insert(name, Param { shape, data });
        }
        Ok(Checkpoint {
            config: config.clone(),
            normalization,
            weights,
        })
    }

    /// Builds the candle model on the CPU.
    pub fn model(&self) -> Result<DecisionTransformer> {
        let device = Device::Cpu;
        let vb = VarBuilder::from_tensors(tensors(&self.weights, &device)?, DType::F32, &device);
        DecisionTransformer::new(&self.config, vb)
    }

    /// Checks every tensor the config needs is present, with its shape, and finite.
    pub fn validate(&self) -> Result<()> {
        self.config.validate()?;
        self.normalization
            .validate(self.config.state_dim, self.config.act_dim)?;
        check_tensors(&self.weights, &expected_tensors(&self.config))
    }

    /// The safetensors bytes (deterministic).
    pub fn to_safetensors(&self) -> Result<Vec<u8>> {
        let meta = TinydtMetadata {
            config: self.config.clone(),
            normalization: self.normalization.clone(),
        };
        let meta = serde_json::to_string(&meta)
            .map_err(|e| ModelError::Config(format!("cannot serialise metadata: {e}")))?;
        write_safetensors(&self.weights, &[("tinydt", &meta)])
    }

    /// Parses safetensors bytes; `hf_config` is the `config.json` beside it, if any. A file
    /// without our metadata (saved by transformers) needs `config.json` and gets identity
    /// normalisation and return scale 1.
    pub fn from_safetensors(bytes: &[u8], hf_config: Option<&Value>) -> Result<Checkpoint> {
        let (weights, metadata) = read_safetensors(bytes)?;
        let ours: Option<TinydtMetadata> = match metadata.get("tinydt") {
            Some(s) => Some(
                serde_json::from_str(s)
                    .map_err(|e| ModelError::Config(format!("tinydt metadata: {e}")))?,
            ),
            None => None,
        };
        let from_json = hf_config.map(DtConfig::from_hf_json).transpose()?;
        let (config, normalization) = match (ours, from_json) {
            (Some(m), Some(j)) => {
                let mut j = j;
                // transformers does not know dropout is unused at inference; compare shapes.
                j.dropout = m.config.dropout;
                if j != m.config {
                    return Err(ModelError::Config(format!(
                        "config.json disagrees with the checkpoint's own config ({:?} vs {:?})",
                        j, m.config
                    )));
                }
                (m.config, m.normalization)
            }
            (Some(m), None) => (m.config, m.normalization),
            (None, Some(j)) => {
                let n = Normalization::identity(j.state_dim, j.act_dim);
                (j, n)
            }
            (None, None) => {
                return Err(ModelError::Config(
                    "the checkpoint has no tinydt metadata and no config.json beside it".into(),
                ))
            }
        };
        let ck = Checkpoint {
            config,
            normalization,
            weights,
        };
        ck.validate()?;
        Ok(ck)
    }

    /// Loads `path` and the `config.json` beside it (when present).
    pub fn load(path: &Path) -> Result<Checkpoint> {
        let bytes = std::fs::read(path).map_err(|source| ModelError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Checkpoint::load_bytes(path, &bytes)
    }

    /// [`Checkpoint::load`] of `path`'s `bytes`, already read (the `config.json` beside it
    /// read here, when present).
    pub fn load_bytes(path: &Path, bytes: &[u8]) -> Result<Checkpoint> {
        let io = |p: &Path, source| ModelError::Io {
            path: p.display().to_string(),
            source,
        };
        let cfg_path = config_path(path);
        let hf = if cfg_path.exists() {
            let text = std::fs::read_to_string(&cfg_path).map_err(|e| io(&cfg_path, e))?;
            Some(
                serde_json::from_str::<Value>(&text)
                    .map_err(|e| ModelError::Config(format!("{}: {e}", cfg_path.display())))?,
            )
        } else {
            None
        };
        Checkpoint::from_safetensors(bytes, hf.as_ref())
    }

    /// Writes `path` and `config.json` beside it, each through a `.partial` file renamed
    /// when complete.
    pub fn save(&self, path: &Path) -> Result<()> {
        self.validate()?;
        write_atomic(path, &self.to_safetensors()?)?;
        let json = serde_json::to_vec_pretty(&self.config.to_hf_json())
            .map_err(|e| ModelError::Config(e.to_string()))?;
        write_atomic(&config_path(path), &json)
    }
}

/// Writes `bytes` to `path` through a `.partial` file of this call's own, synced and renamed
/// once complete ([`dt_files::write_atomic`]), its error naming `path`.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    dt_files::write_atomic(path, bytes).map_err(|source| ModelError::Io {
        path: path.display().to_string(),
        source,
    })
}

/// `weights` as candle tensors on `device`, by name (what a `VarBuilder` reads).
pub(crate) fn tensors(weights: &Weights, device: &Device) -> Result<HashMap<String, Tensor>> {
    let mut map = HashMap::new();
    for (name, p) in weights {
        map.insert(
            name.clone(),
            Tensor::from_slice(&p.data, p.shape.as_slice(), device)?,
        );
    }
    Ok(map)
}

/// safetensors bytes for `weights` (in name order, 8-byte aligned data) with `format: pt`
/// and `metadata` in the header: the same input always gives the same bytes.
pub fn write_safetensors(weights: &Weights, metadata: &[(&str, &str)]) -> Result<Vec<u8>> {
    let mut meta = serde_json::Map::new();
    meta.insert("format".into(), json!("pt"));
    for (k, v) in metadata {
        meta.insert((*k).into(), json!(v));
    }
    let mut header = serde_json::Map::new();
    header.insert("__metadata__".into(), Value::Object(meta));
    let mut offset = 0usize;
    for (name, p) in weights {
        let len = 4 * p.data.len();
        header.insert(
            name.clone(),
            json!({ "dtype": "F32", "shape": p.shape, "data_offsets": [offset, offset + len] }),
        );
        offset += len;
    }
    let mut header = serde_json::to_vec(&Value::Object(header))
        .map_err(|e| ModelError::Config(format!("cannot serialise header: {e}")))?;
    // Pad the header with spaces so the data starts 8-byte aligned, as transformers does.
    while (8 + header.len()) % 8 != 0 {
        header.push(b' ');
    }
    let mut out = Vec::with_capacity(8 + header.len() + offset);
    out.extend_from_slice(&(header.len() as u64).to_le_bytes());
    out.extend_from_slice(&header);
    for p in weights.values() {
        for v in &p.data {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    Ok(out)
}

/// Every tensor (F32 only) and the header metadata of safetensors bytes; the `safetensors`
/// crate checks the header and every offset.
pub fn read_safetensors(bytes: &[u8]) -> Result<(Weights, BTreeMap<String, String>)> {
    let st = safetensors::SafeTensors::deserialize(bytes)
        .map_err(|e| ModelError::Safetensors(e.to_string()))?;
    let (_, header) = safetensors::SafeTensors::read_metadata(bytes)
        .map_err(|e| ModelError::Safetensors(e.to_string()))?;
    let metadata = header
        .metadata()
        .as_ref()
        .map(|m| m.iter().map(|(k, v)| (k.clone(), v.clone())).collect())
        .unwrap_or_default();
    let mut weights = Weights::new();
    for (name, view) in st.tensors() {
        if view.dtype() != safetensors::Dtype::F32 {
            return Err(ModelError::BadDtype {
                name,
                dtype: format!("{:?}", view.dtype()),
            });
        }
        let data = view
            .data()
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        weights.insert(
            name,
            Param {
                shape: view.shape().to_vec(),
                data,
            },
        );
    }
    Ok((weights, metadata))
}

/// Checks every `(name, shape)` of `expected` is in `weights` with that shape, and finite.
pub fn check_tensors(weights: &Weights, expected: &[(String, Vec<usize>)]) -> Result<()> {
    for (name, shape) in expected {
        let p = weights
            .get(name)
            .ok_or_else(|| ModelError::MissingTensor(name.clone()))?;
        if &p.shape != shape {
            return Err(ModelError::BadShape {
                name: name.clone(),
                expected: shape.clone(),
                found: p.shape.clone(),
            });
        }
        if p.data.iter().any(|v| !v.is_finite()) {
            return Err(ModelError::NonFinite(name.clone()));
        }
    }
    Ok(())
}
