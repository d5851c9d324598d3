//! GPT-2 causal self-attention (`attn.c_attn`, `attn.c_proj`).

use candle_core::{Module, Tensor, D};
use candle_nn::VarBuilder;

use crate::config::DtConfig;
use crate::dropout::Dropout;
use crate::error::Result;
use crate::layers::{Conv1D, INIT_STD};

/// Multi-head causal self-attention with fused q, k, v projection.
#[derive(Debug, Clone)]
pub struct Attention {
    c_attn: Conv1D,
    c_proj: Conv1D,
    n_head: usize,
    head_dim: usize,
}

impl Attention {
    /// Loads or creates the block's attention under `vb` (`attn`).
    pub fn new(cfg: &DtConfig, vb: VarBuilder<'_>) -> Result<Self> {
        let h = cfg.hidden;
        // GPT-2 scales the residual projections' init by 1/sqrt(2·n_layer).
        let proj_std = INIT_STD / (2.0 * cfg.n_layer as f64).sqrt();
        Ok(Attention {
            c_attn: Conv1D::new(h, 3 * h, INIT_STD, vb.pp("c_attn"))?,
            c_proj: Conv1D::new(h, h, proj_std, vb.pp("c_proj"))?,
            n_head: cfg.n_head,
            head_dim: cfg.head_dim(),
        })
    }

    /// `x` `[b, t, h]`; `allowed` `[b, 1, t, t]` (u8: 1 where query may see key).
    pub fn forward(&self, x: &Tensor, allowed: &Tensor, drop: &mut Dropout) -> Result<Tensor> {
        let (b, t, h) = x.dims3()?;
        let (nh, hd) = (self.n_head, self.head_dim);
        let qkv = self.c_attn.forward(x)?;
        let split = |i: usize| -> Result<Tensor> {
            Ok(qkv
                .narrow(2, i * h, h)?
                .reshape((b, t, nh, hd))?
                .transpose(1, 2)?
                .contiguous()?)
        };
        let (q, k, v) = (split(0)?, split(1)?, split(2)?);
        let scores = (q.matmul(&k.t()?)? / (hd as f64).sqrt())?;
        // A finite floor, never -inf: a fully masked (padding) row stays finite.
        let floor = Tensor::new(f32::MIN, scores.device())?.broadcast_as(scores.shape())?;
        let scores = allowed
            .broadcast_as(scores.shape())?
            .where_cond(&scores, &floor)?;
        let weights = candle_nn::ops::softmax(&scores, D::Minus1)?;
        let weights = drop.apply(&weights)?;
        let y = weights.matmul(&v)?.transpose(1, 2)?.reshape((b, t, h))?;
        drop.apply(&self.c_proj.forward(&y)?)
    }
}
