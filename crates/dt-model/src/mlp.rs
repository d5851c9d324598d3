//! GPT-2's MLP (`mlp.c_fc`, `mlp.c_proj`).

use candle_core::{Module, Tensor};
use candle_nn::VarBuilder;

use crate::config::{Activation, DtConfig};
use crate::dropout::Dropout;
use crate::error::Result;
use crate::layers::{Conv1D, INIT_STD};

/// `c_proj(act(c_fc(x)))`.
#[derive(Debug, Clone)]
pub struct Mlp {
    c_fc: Conv1D,
    c_proj: Conv1D,
    activation: Activation,
}

impl Mlp {
    /// Loads or creates the block's MLP under `vb` (`mlp`).
    pub fn new(cfg: &DtConfig, vb: VarBuilder<'_>) -> Result<Self> {
        let proj_std = INIT_STD / (2.0 * cfg.n_layer as f64).sqrt();
        Ok(Mlp {
            c_fc: Conv1D::new(cfg.hidden, cfg.mlp, INIT_STD, vb.pp("c_fc"))?,
            c_proj: Conv1D::new(cfg.mlp, cfg.hidden, proj_std, vb.pp("c_proj"))?,
            activation: cfg.activation,
        })
    }

    /// `x` `[b, t, h]`.
    pub fn forward(&self, x: &Tensor, drop: &mut Dropout) -> Result<Tensor> {
        let h = self.c_fc.forward(x)?;
        let h = match self.activation {
            Activation::Relu => crate::fused::relu(&h)?,
            Activation::GeluNew => h.gelu()?,
            Activation::Gelu => h.gelu_erf()?,
        };
        drop.apply(&self.c_proj.forward(&h)?)
    }
}
