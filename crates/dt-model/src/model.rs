//! The decision transformer of Chen et al. (2021), laid out as transformers'
//! `DecisionTransformerModel` so that checkpoints are interchangeable.

use candle_core::{DType, Device, Module, Tensor};
use candle_nn::{Init, VarBuilder};
use dt_runtime::Context;

use crate::block::Block;
use crate::config::DtConfig;
use crate::dropout::Dropout;
use crate::error::{ModelError, Result};
use crate::layers::{Embedding, LayerNorm, Linear};
use crate::norm::Normalization;

/// A batch of (padded) trajectory windows, already normalised.
#[derive(Debug, Clone)]
pub struct Batch {
    /// `[b, n, state_dim]` f32.
    pub states: Tensor,
    /// `[b, n, act_dim]` f32.
    pub actions: Tensor,
    /// `[b, n, 1]` f32.
    pub returns_to_go: Tensor,
    /// `[b, n]` u32.
    pub timesteps: Tensor,
    /// `[b, n]` f32: 1 for real steps, 0 for padding.
    pub mask: Tensor,
}

/// The decision transformer.
#[derive(Debug, Clone)]
pub struct DecisionTransformer {
    cfg: DtConfig,
    embed_timestep: Embedding,
    embed_return: Linear,
    embed_state: Linear,
    embed_action: Linear,
    embed_ln: LayerNorm,
    blocks: Vec<Block>,
    ln_f: LayerNorm,
    predict_action: Linear,
    device: Device,
}

impl DecisionTransformer {
    /// Builds the model under `vb`, creating (randomly initialised, GPT-2 style) or loading
    /// every tensor of transformers' layout, those our forward pass does not use included
    /// (`predict_state`, `predict_return`, `encoder.wte`, `encoder.wpe` as zeros).
    pub fn new(cfg: &DtConfig, vb: VarBuilder<'_>) -> Result<Self> {
        cfg.validate()?;
        let h = cfg.hidden;
        let enc = vb.pp("encoder");
        enc.get_with_hints(
            (1, h),
            "wte.weight",
            Init::Randn {
                mean: 0.0,
                stdev: 0.02,
            },
        )?;
        enc.get_with_hints((cfg.n_positions(), h), "wpe.weight", Init::Const(0.0))?;
        Linear::new(h, cfg.state_dim, vb.pp("predict_state"))?;
        Linear::new(h, 1, vb.pp("predict_return"))?;
        let blocks = (0..cfg.n_layer)
            .map(|i| Block::new(cfg, enc.pp("h").pp(i.to_string())))
            .collect::<Result<Vec<_>>>()?;
        Ok(DecisionTransformer {
            cfg: cfg.clone(),
            embed_timestep: Embedding::new(cfg.max_ep_len, h, vb.pp("embed_timestep"))?,
            embed_return: Linear::new(1, h, vb.pp("embed_return"))?,
            embed_state: Linear::new(cfg.state_dim, h, vb.pp("embed_state"))?,
            embed_action: Linear::new(cfg.act_dim, h, vb.pp("embed_action"))?,
            // transformers' embed_ln is a plain nn.LayerNorm: eps 1e-5 whatever the config.
            embed_ln: LayerNorm::new(h, 1e-5, vb.pp("embed_ln"))?,
            blocks,
            ln_f: LayerNorm::new(h, cfg.ln_eps as f64, enc.pp("ln_f"))?,
            predict_action: Linear::new(h, cfg.act_dim, vb.pp("predict_action").pp("0"))?,
            device: vb.device().clone(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &DtConfig {
        &self.cfg
    }

    /// Predicted actions (normalised, after tanh) for every state token: `[b, n, act_dim]`.
    /// `drop` is [`Dropout::off`] for inference; training passes a seeded one.
    pub fn forward(&self, batch: &Batch, drop: &mut Dropout) -> Result<Tensor> {
        let (b, n, _) = batch.states.dims3()?;
        let h = self.cfg.hidden;
        let time = self.embed_timestep.forward(&batch.timesteps)?;
        let r = (self.embed_return.forward(&batch.returns_to_go)? + &time)?;
        let s = (self.embed_state.forward(&batch.states)? + &time)?;
        let a = (self.embed_action.forward(&batch.actions)? + &time)?;
        // (R₀, s₀, a₀, R₁, ...): stack on a new axis after time, then flatten.
        let tokens = Tensor::stack(&[r, s, a], 2)?.reshape((b, 3 * n, h))?;
        let x = self.embed_ln.forward(&tokens)?;
        let mut x = drop.apply(&x)?;
        let allowed = self.allowed(&batch.mask, b, n)?;
        let (last, rest) = self.blocks.split_last().ok_or_else(|| {
            ModelError::Config("a decision transformer needs at least one block".into())
        })?;
        for block in rest {
            x = block.forward(&x, &allowed, drop)?;
        }
        // The last block only for the state tokens: their rows of the mask.
        let state_rows = allowed
            .reshape((b, 1, n, 3, 3 * n))?
            .narrow(3, 1, 1)?
            .squeeze(3)?
            .contiguous()?;
        let x = last.forward_state_tokens(&x, &state_rows, drop)?;
        let state_tokens = self.ln_f.forward(&x)?;
        let y = self.predict_action.forward(&state_tokens)?;
        Ok(if self.cfg.action_tanh { y.tanh()? } else { y })
    }

    /// `[b, 1, 3n, 3n]` u8: query `i` may attend to key `j` when `j ≤ i` and `j` is real.
    fn allowed(&self, mask: &Tensor, b: usize, n: usize) -> Result<Tensor> {
        let t = 3 * n;
        let causal: Vec<u8> = (0..t * t).map(|k| ((k % t) <= (k / t)) as u8).collect();
        let causal = Tensor::from_vec(causal, (1, 1, t, t), &self.device)?;
        let keys = Tensor::stack(&[mask, mask, mask], 2)?
            .reshape((b, 1, 1, t))?
            .to_dtype(DType::U8)?;
        Ok(causal.broadcast_mul(&keys)?)
    }

    /// The raw action for one raw context (normalising inputs and the output with `norm`).
    pub fn act(&self, norm: &Normalization, ctx: &Context<'_>) -> Result<Vec<f32>> {
        let c = &self.cfg;
        let (sd, ad) = (c.state_dim, c.act_dim);
        let n = ctx.returns_to_go.len();
        let bad = |m: &str| Err(ModelError::BadInput(m.to_string()));
        if n == 0 || n > c.context {
            return bad(&format!(
                "the context must hold 1 to {} timesteps",
                c.context
            ));
        }
        if ctx.states.len() != n * sd || ctx.timesteps.len() != n {
            return bad("states must hold n·state_dim values and timesteps n values");
        }
        if ctx.actions.len() != n * ad && ctx.actions.len() != (n - 1) * ad {
            return bad("actions must hold n·act_dim or (n−1)·act_dim values");
        }
        let all = ctx
            .states
            .iter()
            .chain(ctx.actions)
            .chain(ctx.returns_to_go);
        if all.into_iter().any(|v| !v.is_finite()) {
            return bad("NaN or infinity in the context");
        }
        if let Some(t) = ctx.timesteps.iter().find(|t| **t as usize >= c.max_ep_len) {
            return bad(&format!("timestep {t} is past max_ep_len {}", c.max_ep_len));
        }
        let states: Vec<f32> = ctx
            .states
            .iter()
            .enumerate()
            .map(|(i, v)| (v - norm.state_mean[i % sd]) / norm.state_std[i % sd])
            .collect();
        let actions: Vec<f32> = (0..n * ad)
            .map(|i| {
                if i < (n - 1) * ad {
                    (ctx.actions[i] - norm.action_offset[i % ad]) / norm.action_scale[i % ad]
                } else {
                    0.0
                }
            })
            .collect();
        let rtg: Vec<f32> = ctx
            .returns_to_go
            .iter()
            .map(|r| r / norm.return_scale)
            .collect();
        let dev = &self.device;
        let batch = Batch {
            states: Tensor::from_vec(states, (1, n, sd), dev)?,
            actions: Tensor::from_vec(actions, (1, n, ad), dev)?,
            returns_to_go: Tensor::from_vec(rtg, (1, n, 1), dev)?,
            timesteps: Tensor::from_vec(ctx.timesteps.to_vec(), (1, n), dev)?,
            mask: Tensor::ones((1, n), DType::F32, dev)?,
        };
        let y = self
            .forward(&batch, &mut Dropout::off())?
            .narrow(1, n - 1, 1)?
            .flatten_all()?
            .to_vec1::<f32>()?;
        Ok(norm.denormalize_action(&y))
    }
}
