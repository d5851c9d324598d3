//! The decision transformer's forward pass over caller-provided scratch, for one context or
//! for a batch of contexts served together.
//!
//! Exactly the reference model (Hugging Face `DecisionTransformerModel`, GPT-2 blocks), with
//! three exact savings: padding tokens are not computed (masked keys get zero weight and
//! padded queries never reach a real token), the last action token is dropped (causal
//! attention: nothing before it sees it), and the last block computes keys and values for every
//! token but the rest only for the last state token, the one the action is read from.
//!
//! A batch stacks its contexts' tokens into one matrix, so every weight is decoded once per
//! batch and multiplied with every context's tokens. Each output row is computed by the same
//! operations in the same order whatever else shares its batch, so a context's action is bit
//! for bit the same alone or in any batch.

mod attention;
mod embed;
mod linear;
mod mlp;
mod norm;
mod scratch;

use crate::kernels::Kernel;
use crate::model::Model;
use crate::names::{Global, Slot};
use crate::plan::Plan;
use crate::Error;

use attention::{BlockAt, Queries, Stack};
use norm::{ln_params, RowSet};
pub(crate) use scratch::PackRef;
use scratch::{Scratch, Sizes};

/// The context the model sees: the last `n ≤ K` timesteps, oldest first, raw (the model
/// normalises states and actions and scales returns itself).
#[derive(Debug, Clone, Copy)]
pub struct Context<'c> {
    /// `n · state_dim` observations.
    pub states: &'c [f32],
    /// `n · act_dim` actions (the last one, not yet taken, is ignored), or `(n − 1) · act_dim`.
    pub actions: &'c [f32],
    /// `n` returns-to-go.
    pub returns_to_go: &'c [f32],
    /// `n` timesteps (each below the model's `max_ep_len`).
    pub timesteps: &'c [u32],
}

/// The lengths of a pass's buffers, for [`Model::check_pass`].
#[derive(Debug, Clone, Copy)]
struct BufferLens {
    scratch: usize,
    qscratch: usize,
    actions: usize,
}

/// Block 0's queries, keys and values of one context's tokens, kept from earlier passes over
/// the same window: rows of [`Model::carry_width`] values (queries, then keys and values),
/// one per token from the context's first. The first `valid` rows hold what this pass would
/// compute for those tokens (nothing in a window changes once pushed, so a sliding window
/// keeps all but its newest three tokens); the pass computes the rest and writes them.
#[derive(Debug)]
pub(crate) struct Carried<'c> {
    pub(crate) qkv: &'c mut [f32],
    pub(crate) valid: usize,
}

/// The contexts of one pass, and block 0's projections carried for each (where a policy
/// keeps them: one [`Carried`] per context).
#[derive(Debug)]
pub(crate) struct Pass<'p, 'c> {
    pub(crate) contexts: &'p [Context<'p>],
    pub(crate) carried: Option<&'p mut [Carried<'c>]>,
}

impl<'p> Pass<'p, '_> {
    /// `contexts` with nothing carried.
    pub(crate) fn of(contexts: &'p [Context<'p>]) -> Self {
        Pass {
            contexts,
            carried: None,
        }
    }
}

/// The caller's memory for a pass: `scratch` f32 values and, on the int8 path, `qscratch`
/// i8 codes.
#[derive(Debug)]
pub(crate) struct Buffers<'b> {
    pub(crate) scratch: &'b mut [f32],
    pub(crate) qscratch: &'b mut [i8],
}

impl Model<'_> {
    /// f32 values of scratch [`Model::infer`] needs (for the full context of K timesteps,
    /// with the fastest kernel of this CPU).
    pub fn scratch_len(&self) -> usize {
        self.scratch_len_for(&Plan::new(Kernel::best()))
    }

    /// f32 values of scratch a pass with `plan` needs (for full contexts of K timesteps).
    pub fn scratch_len_for(&self, plan: &Plan) -> usize {
        Sizes::of(self, plan).total()
    }

    /// i8 values of the second scratch a pass with `plan` needs (0 unless `plan.int8`).
    pub fn qscratch_len_for(&self, plan: &Plan) -> usize {
        Sizes::of(self, plan).q8_codes()
    }

    /// Multiply-accumulates of one action with a full context of K timesteps, as this
    /// runtime computes it (embeddings, every block, attention included, the head).
    pub fn macs_per_action(&self) -> u64 {
        let c = self.config();
        let (k, h, sd, ad) = (
            c.context as u64,
            c.hidden as u64,
            c.state_dim as u64,
            c.act_dim as u64,
        );
        let t = 3 * k - 1;
        let mut macs = k * sd * h + k * h + (k - 1) * ad * h + h * ad;
        for l in 0..c.n_layer {
            let shape = self.layer(l);
            let (nh, hd, m) = (shape.n_head as u64, c.head_dim as u64, shape.mlp as u64);
            let att = nh * hd;
            macs += if l + 1 < c.n_layer {
                t * h * 3 * att + t * (t + 1) / 2 * hd * nh * 2 + t * att * h + 2 * t * h * m
            } else {
                t * h * 2 * att + h * att + t * hd * nh * 2 + att * h + 2 * h * m
            };
        }
        macs
    }

    /// [`Model::macs_per_action`] of a policy's step on a full, sliding window: block 0's
    /// queries, keys and values are projected for its three new tokens only, the window's
    /// older ones carried from the step before.
    pub fn carried_macs_per_action(&self) -> u64 {
        let c = self.config();
        let (t, h) = (3 * c.context as i64 - 1, c.hidden as i64);
        let att = self.carry_width() as i64 / 3;
        let (old, new) = ((t - 3).max(0), t.min(3));
        let saved = if c.n_layer > 1 {
            old * h * 3 * att
        } else {
            // The last block projects one query; carried, each new token's.
            old * h * 2 * att - (new - 1) * h * att
        };
        (self.macs_per_action() as i64 - saved) as u64
    }

    /// Bytes of scratch [`Model::infer`] needs.
    pub fn scratch_bytes(&self) -> usize {
        4 * self.scratch_len()
    }

    /// Computes the action for `context` into `action` (`act_dim` values) with the fastest
    /// kernel of this CPU. Never allocates; `scratch` needs [`Model::scratch_len`] values.
    pub fn infer(
        &self,
        context: &Context<'_>,
        scratch: &mut [f32],
        action: &mut [f32],
    ) -> Result<(), Error> {
        self.infer_with(Kernel::best(), context, scratch, action)
    }

    /// [`Model::infer`] with a chosen kernel.
    pub fn infer_with(
        &self,
        kernel: Kernel,
        ctx: &Context<'_>,
        scratch: &mut [f32],
        action: &mut [f32],
    ) -> Result<(), Error> {
        let plan = Plan::new(kernel);
        self.infer_batch(&plan, core::slice::from_ref(ctx), scratch, &mut [], action)
    }

    /// f32 values of scratch [`Model::infer_q8`] needs.
    pub fn scratch_len_q8(&self) -> usize {
        self.scratch_len_for(&Plan::new(Kernel::best()).with_int8(true))
    }

    /// i8 values of the second scratch [`Model::infer_q8`] needs.
    pub fn qscratch_len(&self) -> usize {
        self.qscratch_len_for(&Plan::new(Kernel::best()).with_int8(true))
    }

    /// The int8-activation mode (ggml `Q8_0` style): before each matrix product whose
    /// weights are dense codes with one scale per 32 inputs, the activations are quantized
    /// to i8 in blocks of 32 and the product runs in integers, one f32 scale per block pair.
    /// Other products (float or sparse weights, inputs not a multiple of 32) run in f32.
    /// Approximate: not the exact-parity mode. `scratch` needs [`Model::scratch_len_q8`]
    /// values and `qscratch` [`Model::qscratch_len`].
    pub fn infer_q8(
        &self,
        kernel: Kernel,
        ctx: &Context<'_>,
        scratch: &mut [f32],
        qscratch: &mut [i8],
        action: &mut [f32],
    ) -> Result<(), Error> {
        let plan = Plan::new(kernel).with_int8(true);
        self.infer_batch(&plan, core::slice::from_ref(ctx), scratch, qscratch, action)
    }

    /// Computes the actions of `contexts` (all of the same length, at most `plan.batch` of
    /// them) in one pass into `actions` (`act_dim` values per context, in order). Never
    /// allocates: `scratch` needs [`Model::scratch_len_for`] values and `qscratch`
    /// [`Model::qscratch_len_for`] (none unless `plan.int8`). Each action is bit for bit
    /// the one the same plan gives that context alone.
    pub fn infer_batch(
        &self,
        plan: &Plan,
        contexts: &[Context<'_>],
        scratch: &mut [f32],
        qscratch: &mut [i8],
        actions: &mut [f32],
    ) -> Result<(), Error> {
        self.run(
            plan,
            None,
            Pass::of(contexts),
            Buffers { scratch, qscratch },
            actions,
        )
    }

    /// f32 values per token a policy carries from step to step: block 0's query, key and value.
    pub(crate) fn carry_width(&self) -> usize {
        3 * self.layer(0).n_head * self.config().head_dim
    }

    /// [`Model::infer_batch`] with the weights packed in `pack` (made for this model and
    /// plan), where it has them, and block 0's projections of each context's leading tokens
    /// carried from earlier passes, where given (one [`Carried`] per context).
    pub(crate) fn run(
        &self,
        plan: &Plan,
        pack: PackRef<'_>,
        pass: Pass<'_, '_>,
        buffers: Buffers<'_>,
        actions: &mut [f32],
    ) -> Result<(), Error> {
        let Pass {
            contexts,
            mut carried,
        } = pass;
        let Buffers { scratch, qscratch } = buffers;
        let c = *self.config();
        let b = contexts.len();
        let lens = BufferLens {
            scratch: scratch.len(),
            qscratch: qscratch.len(),
            actions: actions.len(),
        };
        let (n, sizes) = self.check_pass(plan, contexts, carried.as_deref(), lens)?;
        let tokens = 3 * n - 1;
        let mut s = Scratch::split(&sizes, (plan.kernel, pack), scratch, qscratch);
        for (e, ctx) in contexts.iter().enumerate() {
            self.embed(ctx, e * tokens, &mut s)?;
        }
        let g = |g: Global| self.tensor(Slot::Global(g));
        let (w, bias) = (g(Global::EmbedLnWeight)?, g(Global::EmbedLnBias)?);
        let (wv, bv) = ln_params(plan.kernel, &w, &bias, s.exec.wbuf);
        let every = RowSet {
            first: 0,
            step: 1,
            count: b * tokens,
        };
        (plan.kernel).layer_norm_rows(s.x, None, every, (wv, bv), c.ln_eps);
        for layer in 0..c.n_layer {
            let last = layer + 1 == c.n_layer;
            let rows = if last {
                RowSet {
                    first: tokens - 1,
                    step: tokens,
                    count: b,
                }
            } else {
                RowSet {
                    first: 0,
                    step: 1,
                    count: b * tokens,
                }
            };
            let queries = Queries {
                rows: sizes.q_rows,
                carried: carried.as_deref_mut().filter(|_| layer == 0),
            };
            let at = BlockAt {
                layer: layer as u16,
                stack: Stack { tokens, b },
                rows,
                queries,
            };
            self.block(at, &mut s)?;
        }
        self.head(tokens, b, &mut s, actions)
    }

    /// Checks a pass's batch, each context, the action buffer, both scratches and the carried
    /// projections, in that order; returns the contexts' timesteps and the scratch's sizes.
    fn check_pass(
        &self,
        plan: &Plan,
        contexts: &[Context<'_>],
        carried: Option<&[Carried<'_>]>,
        lens: BufferLens,
    ) -> Result<(usize, Sizes), Error> {
        let b = contexts.len();
        if b == 0 || b > plan.batch.max(1) {
            return Err(Error::BadInput(
                "a batch must hold 1 to plan.batch contexts",
            ));
        }
        let n = self.check_context(&contexts[0])?;
        for ctx in &contexts[1..] {
            if self.check_context(ctx)? != n {
                return Err(Error::BadInput(
                    "every context of a batch must hold the same number of timesteps",
                ));
            }
        }
        if lens.actions != b * self.config().act_dim {
            return Err(Error::BadInput(
                "the action buffer must hold act_dim values per context",
            ));
        }
        let sizes = Sizes::of(self, plan);
        let (needed, got) = (sizes.total(), lens.scratch);
        if got < needed {
            return Err(Error::ScratchTooSmall { needed, got });
        }
        let (needed, got) = (sizes.q8_codes(), lens.qscratch);
        if got < needed {
            return Err(Error::ScratchTooSmall { needed, got });
        }
        let tokens = 3 * n - 1;
        if let Some(carried) = carried {
            let rows = tokens * self.carry_width();
            if carried.len() != b
                || carried
                    .iter()
                    .any(|k| k.qkv.len() < rows || k.valid > tokens)
            {
                return Err(Error::BadInput(
                    "carried projections must hold one context's tokens each",
                ));
            }
        }
        Ok((n, sizes))
    }

    fn check_context(&self, ctx: &Context<'_>) -> Result<usize, Error> {
        let c = self.config();
        let n = ctx.returns_to_go.len();
        if n == 0 || n > c.context {
            return Err(Error::BadInput("the context must hold 1 to K timesteps"));
        }
        if ctx.states.len() != n * c.state_dim {
            return Err(Error::BadInput("states must hold n · state_dim values"));
        }
        if ctx.actions.len() != n * c.act_dim && ctx.actions.len() != (n - 1) * c.act_dim {
            return Err(Error::BadInput(
                "actions must hold n · act_dim or (n − 1) · act_dim values",
            ));
        }
        if ctx.timesteps.len() != n {
            return Err(Error::BadInput("timesteps must hold n values"));
        }
        let finite = |s: &[f32]| s.iter().all(|v| v.is_finite());
        if !(finite(ctx.states) && finite(ctx.actions) && finite(ctx.returns_to_go)) {
            return Err(Error::NonFiniteInput);
        }
        if let Some(&t) = ctx.timesteps.iter().find(|t| **t as usize >= c.max_ep_len) {
            return Err(Error::TimestepOutOfRange {
                timestep: t,
                max: c.max_ep_len as u32,
            });
        }
        Ok(n)
    }
}
