//! The decision transformer's configuration, its presets, and Hugging Face's `config.json`.

use serde::{Deserialize, Serialize};
use serde_json::{json, Value};

use crate::error::{ModelError, Result};

/// The MLP activation (Hugging Face's `activation_function`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    /// `relu` (the paper and the reference implementation).
    Relu,
    /// `gelu_new`: GPT-2's tanh approximation.
    GeluNew,
    /// `gelu`: the exact, erf-based GELU.
    Gelu,
}

impl Activation {
    /// The name transformers uses.
    pub fn hf_name(self) -> &'static str {
        match self {
            Activation::Relu => "relu",
            Activation::GeluNew => "gelu_new",
            Activation::Gelu => "gelu",
        }
    }

    /// The activation transformers' name stands for.
    pub fn from_hf_name(name: &str) -> Result<Activation> {
        match name {
            "relu" => Ok(Activation::Relu),
            "gelu_new" | "gelu_pytorch_tanh" => Ok(Activation::GeluNew),
            "gelu" => Ok(Activation::Gelu),
            other => Err(ModelError::Config(format!(
                "activation `{other}` is not supported (relu, gelu_new, gelu)"
            ))),
        }
    }
}

/// The runtime's name for the same activation.
impl From<Activation> for dt_runtime::Activation {
    fn from(a: Activation) -> Self {
        match a {
            Activation::Relu => dt_runtime::Activation::Relu,
            Activation::GeluNew => dt_runtime::Activation::GeluNew,
            Activation::Gelu => dt_runtime::Activation::Gelu,
        }
    }
}

impl From<dt_runtime::Activation> for Activation {
    fn from(a: dt_runtime::Activation) -> Self {
        match a {
            dt_runtime::Activation::Relu => Activation::Relu,
            dt_runtime::Activation::GeluNew => Activation::GeluNew,
            dt_runtime::Activation::Gelu => Activation::Gelu,
        }
    }
}

/// Shape and hyper-parameters of a decision transformer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DtConfig {
    /// Observation size. Default 17 (Bittle's state).
    pub state_dim: usize,
    /// Action size. Default 8 (Bittle's joints).
    pub act_dim: usize,
    /// Context length K in timesteps. Paper: 20.
    pub context: usize,
    /// Hidden size. Paper: 128.
    pub hidden: usize,
    /// Transformer blocks. Paper: 3.
    pub n_layer: usize,
    /// Attention heads. Paper: 1.
    pub n_head: usize,
    /// MLP width (transformers' `n_inner`). Default 4 × hidden.
    pub mlp: usize,
    /// Dropout on embeddings, attention and residuals during training. Paper: 0.1.
    pub dropout: f32,
    /// MLP activation. Paper: ReLU.
    pub activation: Activation,
    /// Rows of the timestep embedding: the longest episode, in control steps. Default 1000
    /// (20 s at 50 Hz).
    pub max_ep_len: usize,
    /// Whether the action head ends in tanh. Default true.
    pub action_tanh: bool,
    /// LayerNorm epsilon of the GPT-2 blocks. Default 1e-5.
    pub ln_eps: f32,
    /// Rows of GPT-2's (unused, zero) `wpe` when they are not the 3K tokens of a context:
    /// a transformers checkpoint made with its default `n_positions` (1024) has 1024.
    /// Default `None` (3K).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub positions: Option<usize>,
}

impl DtConfig {
    /// The paper's model: K 20, hidden 128, 3 blocks, 1 head, MLP 512, dropout 0.1, ReLU.
    pub fn paper() -> DtConfig {
        DtConfig {
            state_dim: 17,
            act_dim: 8,
            context: 20,
            hidden: 128,
            n_layer: 3,
            n_head: 1,
            mlp: 512,
            dropout: 0.1,
            activation: Activation::Relu,
            max_ep_len: 1000,
            action_tanh: true,
            ln_eps: 1e-5,
            positions: None,
        }
    }

    /// Small enough that the quick pipeline trains in about a minute: K 10, hidden 64,
    /// 2 blocks, 2 heads, MLP 256.
    pub fn quick() -> DtConfig {
        DtConfig {
            context: 10,
            hidden: 64,
            n_layer: 2,
            n_head: 2,
            mlp: 256,
            ..DtConfig::paper()
        }
    }

    /// The model for the robot's own board: K 10, hidden 32, 2 blocks, 1 head, MLP 128. Sized
    /// by the Cortex-M4F instruction count (`crates/runtime/mcu/run-qemu.sh`) to act within
    /// 20 ms on Bittle's 240 MHz ESP32 (50 Hz), its blob and scratch within the ESP32's RAM.
    pub fn tiny() -> DtConfig {
        DtConfig {
            context: 10,
            hidden: 32,
            n_layer: 2,
            n_head: 1,
            mlp: 128,
            ..DtConfig::paper()
        }
    }

    /// A preset by name (`paper`, `quick`, `tiny`).
    pub fn preset(name: &str) -> Result<DtConfig> {
        match name {
            "paper" => Ok(DtConfig::paper()),
            "quick" => Ok(DtConfig::quick()),
            "tiny" => Ok(DtConfig::tiny()),
            other => Err(ModelError::Config(format!(
                "unknown preset `{other}` (paper, quick, tiny)"
            ))),
        }
    }

    /// Size of one attention head.
    pub fn head_dim(&self) -> usize {
        self.hidden / self.n_head
    }

    /// Rows of GPT-2's `wpe`: the 3K tokens of a full context unless set otherwise.
    pub fn n_positions(&self) -> usize {
        self.positions.unwrap_or(3 * self.context)
    }

    /// Checks the sizes fit together.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: &str| Err(ModelError::Config(m.to_string()));
        if self.state_dim == 0 || self.act_dim == 0 || self.context == 0 || self.max_ep_len == 0 {
            return bad("state_dim, act_dim, context and max_ep_len must be positive");
        }
        if self.hidden == 0 || self.n_layer == 0 || self.n_head == 0 || self.mlp == 0 {
            return bad("hidden, n_layer, n_head and mlp must be positive");
        }
        // The runtime's limits: anything larger is a corrupted or hostile config.json (and
        // would overflow the shape arithmetic).
        let limits = [
            (self.state_dim, 1024, "state_dim"),
            (self.act_dim, 256, "act_dim"),
            (self.context, 1024, "max_length (K)"),
            (self.hidden, 4096, "hidden_size"),
            (self.n_layer, 64, "n_layer"),
            (self.max_ep_len, 1 << 20, "max_ep_len"),
            (self.n_positions(), 1 << 20, "n_positions"),
            (self.mlp, 16 * self.hidden.min(4096), "n_inner"),
        ];
        if let Some((v, max, name)) = limits.iter().find(|(v, max, _)| v > max) {
            return Err(ModelError::Config(format!(
                "{name} is {v}; at most {max} is supported"
            )));
        }
        if !self.hidden.is_multiple_of(self.n_head) {
            return bad("hidden must be a multiple of n_head");
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return bad("dropout must be in [0, 1)");
        }
        if !(self.ln_eps > 0.0 && self.ln_eps.is_finite()) {
            return bad("ln_eps must be positive");
        }
        Ok(())
    }

    /// transformers' `DecisionTransformerConfig` as `config.json` (plus `max_length`, our K,
    /// which transformers keeps as an extra attribute).
    pub fn to_hf_json(&self) -> Value {
        json!({
            "architectures": ["DecisionTransformerModel"],
            "model_type": "decision_transformer",
            "state_dim": self.state_dim,
            "act_dim": self.act_dim,
            "hidden_size": self.hidden,
            "max_ep_len": self.max_ep_len,
            "action_tanh": self.action_tanh,
            "vocab_size": 1,
            "n_positions": self.n_positions(),
            "n_layer": self.n_layer,
            "n_head": self.n_head,
            "n_inner": self.mlp,
            "activation_function": self.activation.hf_name(),
            "resid_pdrop": self.dropout,
            "embd_pdrop": self.dropout,
            "attn_pdrop": self.dropout,
            "layer_norm_epsilon": self.ln_eps,
            "initializer_range": 0.02,
            "scale_attn_weights": true,
            "use_cache": true,
            "scale_attn_by_inverse_layer_idx": false,
            "reorder_and_upcast_attn": false,
            "max_length": self.context,
            "torch_dtype": "float32",
        })
    }

    /// Reads transformers' `config.json`. K comes from `max_length`; transformers 5 leaves
    /// that out when it saves, so without it K is `n_positions / 3` when that divides evenly,
    /// else 20 (the reference implementation's default).
    pub fn from_hf_json(v: &Value) -> Result<DtConfig> {
        let get = |k: &str| v.get(k).filter(|x| !x.is_null());
        let int = |k: &str, default: Option<usize>| -> Result<usize> {
            match get(k) {
                Some(x) => x
                    .as_u64()
                    .map(|x| x as usize)
                    .ok_or_else(|| ModelError::Config(format!("`{k}` must be a whole number"))),
                None => default.ok_or_else(|| ModelError::Config(format!("`{k}` is missing"))),
            }
        };
        if get("scale_attn_by_inverse_layer_idx").and_then(Value::as_bool) == Some(true)
            || get("reorder_and_upcast_attn").and_then(Value::as_bool) == Some(true)
        {
            return Err(ModelError::Config(
                "scale_attn_by_inverse_layer_idx and reorder_and_upcast_attn are not supported"
                    .into(),
            ));
        }
        let hidden = int("hidden_size", Some(128))?;
        let activation = match get("activation_function") {
            Some(a) => Activation::from_hf_name(a.as_str().unwrap_or(""))?,
            None => Activation::Relu,
        };
        let n_positions = int("n_positions", Some(1024))?;
        let k_default = if n_positions % 3 == 0 && n_positions > 0 {
            n_positions / 3
        } else {
            20
        };
        let context = int("max_length", Some(k_default))?;
        let cfg = DtConfig {
            state_dim: int("state_dim", Some(17))?,
            act_dim: int("act_dim", Some(4))?,
            context,
            positions: (n_positions != 3 * context).then_some(n_positions),
            hidden,
            n_layer: int("n_layer", Some(3))?,
            n_head: int("n_head", Some(1))?,
            mlp: int("n_inner", Some(hidden.saturating_mul(4)))?,
            dropout: get("resid_pdrop").and_then(Value::as_f64).unwrap_or(0.1) as f32,
            activation,
            max_ep_len: int("max_ep_len", Some(4096))?,
            action_tanh: get("action_tanh").and_then(Value::as_bool).unwrap_or(true),
            ln_eps: get("layer_norm_epsilon")
                .and_then(Value::as_f64)
                .unwrap_or(1e-5) as f32,
        };
        cfg.validate()?;
        Ok(cfg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hf_json_round_trips() {
        for cfg in [DtConfig::paper(), DtConfig::quick()] {
            assert_eq!(DtConfig::from_hf_json(&cfg.to_hf_json()).unwrap(), cfg);
        }
    }

    #[test]
    fn transformers_defaults_fill_gaps() {
        let cfg = DtConfig::from_hf_json(&json!({"state_dim": 11, "act_dim": 3})).unwrap();
        assert_eq!(
            (cfg.hidden, cfg.mlp, cfg.context, cfg.max_ep_len),
            (128, 512, 20, 4096)
        );
    }

    #[test]
    fn bad_configs_are_refused() {
        assert!(DtConfig::from_hf_json(&json!({"hidden_size": 10, "n_head": 3})).is_err());
        assert!(DtConfig::from_hf_json(&json!({"activation_function": "swish"})).is_err());
        assert!(DtConfig::from_hf_json(&json!({"n_layer": -1})).is_err());
        assert!(DtConfig::from_hf_json(&json!({"hidden_size": u64::MAX / 2})).is_err());
        assert!(DtConfig::from_hf_json(&json!({"max_length": 1u64 << 62})).is_err());
    }
}
