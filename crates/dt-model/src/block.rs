//! One GPT-2 block: `x + attn(ln_1(x))`, then `x + mlp(ln_2(x))`.

use candle_core::{Module, Tensor};
use candle_nn::VarBuilder;

use crate::attention::Attention;
use crate::config::DtConfig;
use crate::dropout::Dropout;
use crate::error::Result;
use crate::layers::LayerNorm;
use crate::mlp::Mlp;

/// A pre-LayerNorm transformer block.
#[derive(Debug, Clone)]
pub struct Block {
    ln_1: LayerNorm,
    attn: Attention,
    ln_2: LayerNorm,
    mlp: Mlp,
}

impl Block {
    /// Loads or creates block `encoder.h.{i}` under `vb`.
    pub fn new(cfg: &DtConfig, vb: VarBuilder<'_>) -> Result<Self> {
        let eps = cfg.ln_eps as f64;
        Ok(Block {
            ln_1: LayerNorm::new(cfg.hidden, eps, vb.pp("ln_1"))?,
            attn: Attention::new(cfg, vb.pp("attn"))?,
            ln_2: LayerNorm::new(cfg.hidden, eps, vb.pp("ln_2"))?,
            mlp: Mlp::new(cfg, vb.pp("mlp"))?,
        })
    }

    /// `x` `[b, t, h]`, `allowed` `[b, 1, t, t]`: every token out.
    pub fn forward(&self, x: &Tensor, allowed: &Tensor, drop: &mut Dropout) -> Result<Tensor> {
        let x = (x + self
            .attn
            .forward(&self.ln_1.forward(x)?, allowed, false, drop)?)?;
        Ok((&x + self.mlp.forward(&self.ln_2.forward(&x)?, drop)?)?)
    }

    /// As [`Block::forward`] but only the state tokens out (`[b, t/3, h]`), with `allowed`
    /// holding only their rows (`[b, 1, t/3, t]`): the last block, whose other outputs
    /// nothing reads.
    pub fn forward_state_tokens(
        &self,
        x: &Tensor,
        allowed: &Tensor,
        drop: &mut Dropout,
    ) -> Result<Tensor> {
        let (b, t, h) = x.dims3()?;
        let states = x.reshape((b, t / 3, 3, h))?.narrow(2, 1, 1)?.squeeze(2)?;
        let y = self
            .attn
            .forward(&self.ln_1.forward(x)?, allowed, true, drop)?;
        let x = (states + y)?;
        Ok((&x + self.mlp.forward(&self.ln_2.forward(&x)?, drop)?)?)
    }
}
