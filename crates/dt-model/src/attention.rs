//! GPT-2 causal self-attention (`attn.c_attn`, `attn.c_proj`).

use candle_core::{Module, Tensor};
use candle_nn::VarBuilder;

use crate::config::DtConfig;
use crate::dropout::Dropout;
use crate::error::Result;
use crate::fused::masked_softmax;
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

    /// `x` `[b, t, h]`; `allowed` `[b, 1, tq, t]` (u8: 1 where query may see key), its rows
    /// the queries: every token, or with `state_queries` only the state tokens (1, 4, 7, …),
    /// all the last block needs. Returns `[b, tq, h]`.
    pub fn forward(
        &self,
        x: &Tensor,
        allowed: &Tensor,
        state_queries: bool,
        drop: &mut Dropout,
    ) -> Result<Tensor> {
        let (b, t, h) = x.dims3()?;
        let (nh, hd) = (self.n_head, self.head_dim);
        let qkv = self.c_attn.forward(x)?;
        // q, k and v are strided views of `qkv` (`[b, heads, tokens, hd]`), which the
        // products read in place: a copy of each, three a block, was most of a step's memory
        // traffic.
        let parts = qkv.reshape((b, t, 3, nh, hd))?;
        let part = |i: usize| -> Result<Tensor> {
            Ok(parts.narrow(2, i, 1)?.squeeze(2)?.transpose(1, 2)?)
        };
        let (q, tq) = if state_queries {
            // The state tokens' queries: every third token's first part.
            let n = t / 3;
            let tokens = qkv.reshape((b, n, 3, 3, nh, hd))?;
            let q = tokens
                .narrow(2, 1, 1)?
                .squeeze(2)?
                .narrow(2, 0, 1)?
                .squeeze(2)?;
            (q.transpose(1, 2)?, n)
        } else {
            (part(0)?, t)
        };
        let (k, v) = (part(1)?, part(2)?);
        // Masked with a finite floor, never -inf: a fully masked (padding) row stays finite.
        let weights = masked_softmax(
            &crate::matmul::matmul(&q, &k.t()?)?,
            allowed,
            1.0 / (hd as f64).sqrt(),
        )?;
        let weights = drop.apply(&weights)?;
        let y = crate::matmul::matmul(&weights, &v)?
            .transpose(1, 2)?
            .reshape((b, tq, h))?;
        drop.apply(&self.c_proj.forward(&y)?)
    }
}
