//! The decision transformer's forward pass over caller-provided scratch.
//!
//! Exactly the reference model (Hugging Face `DecisionTransformerModel`, GPT-2 blocks), with
//! three exact savings: padding tokens are not computed (masked keys get zero weight and
//! padded queries never reach a real token), the last action token is dropped (causal
//! attention: nothing before it sees it), and the last block computes keys and values for every
//! token but the rest only for the last state token, the one the action is read from.

use crate::kernels::{Kernel, NR};
use crate::model::Model;
use crate::names::{Global, Part, Slot};
use crate::tensor::Tensor;
use crate::Error;

/// Queries computed at a time in the attention of a non-final block.
const QUERY_CHUNK: usize = 8;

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

/// Sizes of the scratch regions, in f32 values.
#[derive(Debug, Clone, Copy)]
struct Sizes {
    tokens: usize,
    hidden: usize,
    xn: usize,
    kv: usize,
    q: usize,
    wbuf_k: usize,
}

impl Sizes {
    fn of(model: &Model<'_>) -> Sizes {
        let c = model.config();
        let tokens = 3 * c.context - 1;
        let att = model.max_attention();
        let mlp_chunk = model.max_mlp().min(2 * att);
        Sizes {
            tokens,
            hidden: c.hidden,
            xn: tokens * c.hidden.max(c.state_dim).max(c.act_dim),
            kv: tokens * 2 * att,
            q: (QUERY_CHUNK * att).max(c.hidden).max(c.act_dim),
            wbuf_k: c
                .hidden
                .max(att)
                .max(mlp_chunk)
                .max(c.state_dim)
                .max(c.act_dim),
        }
    }

    fn total(&self) -> usize {
        self.tokens * self.hidden + self.xn + self.kv + self.q + self.tokens + NR * self.wbuf_k
    }
}

impl Sizes {
    /// Extra f32 values of the int8 mode: one scale per 32 activations and weights.
    fn q8_scales(&self) -> usize {
        (self.tokens + NR) * self.wbuf_k.div_ceil(32)
    }

    /// i8 values of the int8 mode: quantized activations and weight rows.
    fn q8_codes(&self) -> usize {
        (self.tokens + NR) * self.wbuf_k
    }
}

/// The scratch split into its regions.
struct Scratch<'s> {
    x: &'s mut [f32],
    xn: &'s mut [f32],
    kv: &'s mut [f32],
    q: &'s mut [f32],
    scores: &'s mut [f32],
    exec: Exec<'s>,
}

/// How the matrix products run: the kernel, its decode buffer and, in the int8 mode, the
/// buffers of quantized activations and weights.
struct Exec<'s> {
    kernel: Kernel,
    wbuf: &'s mut [f32],
    q8: Option<Q8Buffers<'s>>,
}

struct Q8Buffers<'s> {
    qa: &'s mut [i8],
    da: &'s mut [f32],
    qw: &'s mut [i8],
    dw: &'s mut [f32],
}

impl<'s> Scratch<'s> {
    fn split(
        sizes: &Sizes,
        kernel: Kernel,
        scratch: &'s mut [f32],
        qscratch: Option<&'s mut [i8]>,
    ) -> Scratch<'s> {
        let (x, rest) = scratch.split_at_mut(sizes.tokens * sizes.hidden);
        let (xn, rest) = rest.split_at_mut(sizes.xn);
        let (kv, rest) = rest.split_at_mut(sizes.kv);
        let (q, rest) = rest.split_at_mut(sizes.q);
        let (scores, rest) = rest.split_at_mut(sizes.tokens);
        let (wbuf, rest) = rest.split_at_mut(NR * sizes.wbuf_k);
        let q8 = qscratch.map(|codes| {
            let blocks = sizes.wbuf_k.div_ceil(32);
            let (da, rest) = rest.split_at_mut(sizes.tokens * blocks);
            let (dw, _) = rest.split_at_mut(NR * blocks);
            let (qa, rest) = codes.split_at_mut(sizes.tokens * sizes.wbuf_k);
            let (qw, _) = rest.split_at_mut(NR * sizes.wbuf_k);
            Q8Buffers { qa, da, qw, dw }
        });
        Scratch {
            x,
            xn,
            kv,
            q,
            scores,
            exec: Exec { kernel, wbuf, q8 },
        }
    }
}

/// `c[i·ldc + (n − n0)] (+)= bias[n] + Σₖ a[i·lda + k] · W[n][k0 + k]` for `i < m`,
/// `n0 ≤ n < n1`, `k < k_len`.
#[allow(clippy::too_many_arguments)]
fn linear(
    exec: &mut Exec<'_>,
    a: &[f32],
    lda: usize,
    m: usize,
    w: &Tensor<'_>,
    k0: usize,
    k_len: usize,
    rows: (usize, usize),
    bias: Option<&Tensor<'_>>,
    c: &mut [f32],
    ldc: usize,
    accumulate: bool,
) {
    let kernel = exec.kernel;
    let (n0, n1) = rows;
    let mut wd = w.decoder_with(kernel);
    let mut bd = bias.map(|b| b.decoder_with(kernel));
    let mut q8 = match exec.q8.as_mut() {
        Some(q) if w.q8_eligible(k0, k_len) => {
            let nb = k_len / 32;
            for i in 0..m {
                kernel.quantize_q8(
                    &a[i * lda..i * lda + k_len],
                    &mut q.qa[i * k_len..(i + 1) * k_len],
                    &mut q.da[i * nb..(i + 1) * nb],
                );
            }
            Some(q)
        }
        _ => None,
    };
    let mut n = n0;
    while n < n1 {
        let nr = NR.min(n1 - n);
        let mut bv = [0.0f32; NR];
        if let Some(bd) = bd.as_mut() {
            bd.decode(0, n, &mut bv[..nr]);
        }
        let out = &mut c[n - n0..];
        if let Some(q) = q8.as_mut() {
            let nb = k_len / 32;
            for j in 0..nr {
                w.decode_i8(
                    kernel,
                    n + j,
                    k0,
                    &mut q.qw[j * k_len..(j + 1) * k_len],
                    &mut q.dw[j * nb..(j + 1) * nb],
                );
            }
            let (qa, da) = (&q.qa[..m * k_len], &q.da[..m * nb]);
            let (qw, dw) = (&q.qw[..nr * k_len], &q.dw[..nr * nb]);
            kernel.block_q8(qa, da, m, k_len, qw, dw, nr, &bv, out, ldc, accumulate);
        } else {
            for j in 0..nr {
                wd.decode(n + j, k0, &mut exec.wbuf[j * k_len..(j + 1) * k_len]);
            }
            let wrows = &exec.wbuf[..nr * k_len];
            kernel.block(a, lda, m, k_len, wrows, nr, &bv, out, ldc, accumulate);
        }
        n += nr;
    }
}

/// Decodes a LayerNorm's weight and bias (`[1, n]` each) into `buf` (≥ 2n values).
fn ln_params<'b>(
    kernel: Kernel,
    w: &Tensor<'_>,
    b: &Tensor<'_>,
    buf: &'b mut [f32],
) -> (&'b [f32], &'b [f32]) {
    let n = w.cols();
    let (wv, rest) = buf.split_at_mut(n);
    w.decoder_with(kernel).decode(0, 0, wv);
    b.decoder_with(kernel).decode(0, 0, &mut rest[..n]);
    (wv, &rest[..n])
}

/// LayerNorm of `x` (one row) into `out` with decoded weight `w` and bias `b`.
fn layer_norm(x: &[f32], w: &[f32], b: &[f32], eps: f32, out: &mut [f32]) {
    let n = x.len() as f32;
    let mean = x.iter().sum::<f32>() / n;
    let var = x.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / n;
    let inv = 1.0 / libm::sqrtf(var + eps);
    for (((o, v), w), b) in out.iter_mut().zip(x).zip(w).zip(b) {
        *o = (v - mean) * inv * w + b;
    }
}

/// LayerNorm of rows `rows` of `x` into the same rows of `out` (stride: the norm's width).
fn layer_norm_rows(
    x: &[f32],
    out: &mut [f32],
    rows: core::ops::Range<usize>,
    ln: (&[f32], &[f32]),
    eps: f32,
) {
    let h = ln.0.len();
    for r in rows {
        layer_norm(
            &x[r * h..(r + 1) * h],
            ln.0,
            ln.1,
            eps,
            &mut out[r * h..(r + 1) * h],
        );
    }
}

impl Model<'_> {
    /// f32 values of scratch [`Model::infer`] needs (for the full context of K timesteps).
    pub fn scratch_len(&self) -> usize {
        Sizes::of(self).total()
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

    /// [`Model::infer`] with a chosen kernel.
    pub fn infer_with(
        &self,
        kernel: Kernel,
        ctx: &Context<'_>,
        scratch: &mut [f32],
        action: &mut [f32],
    ) -> Result<(), Error> {
        self.run(kernel, ctx, scratch, None, action)
    }

    /// f32 values of scratch [`Model::infer_q8`] needs.
    pub fn scratch_len_q8(&self) -> usize {
        let sizes = Sizes::of(self);
        sizes.total() + sizes.q8_scales()
    }

    /// i8 values of the second scratch [`Model::infer_q8`] needs.
    pub fn qscratch_len(&self) -> usize {
        Sizes::of(self).q8_codes()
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
        let needed = self.qscratch_len();
        if qscratch.len() < needed {
            return Err(Error::ScratchTooSmall {
                needed,
                got: qscratch.len(),
            });
        }
        self.run(kernel, ctx, scratch, Some(qscratch), action)
    }

    fn run(
        &self,
        kernel: Kernel,
        ctx: &Context<'_>,
        scratch: &mut [f32],
        qscratch: Option<&mut [i8]>,
        action: &mut [f32],
    ) -> Result<(), Error> {
        let c = *self.config();
        let n = self.check_context(ctx)?;
        if action.len() != c.act_dim {
            return Err(Error::BadInput(
                "the action buffer must hold act_dim values",
            ));
        }
        let sizes = Sizes::of(self);
        let needed = sizes.total()
            + if qscratch.is_some() {
                sizes.q8_scales()
            } else {
                0
            };
        if scratch.len() < needed {
            return Err(Error::ScratchTooSmall {
                needed,
                got: scratch.len(),
            });
        }
        let mut s = Scratch::split(&sizes, kernel, scratch, qscratch);
        let h = c.hidden;
        let tokens = 3 * n - 1;
        let g = |g: Global| self.tensor(Slot::Global(g));

        // Embeddings: each token kind into its rows of x (stride 3h between timesteps).
        let (sd, ad) = (c.state_dim, c.act_dim);
        for i in 0..n {
            for j in 0..sd {
                let (mean, std) = self.state_norm(j);
                s.xn[i * sd + j] = (ctx.states[i * sd + j] - mean) / std;
            }
        }
        let (w, b) = (g(Global::StateWeight)?, g(Global::StateBias)?);
        linear(
            &mut s.exec,
            s.xn,
            sd,
            n,
            &w,
            0,
            sd,
            (0, h),
            Some(&b),
            &mut s.x[h..],
            3 * h,
            false,
        );
        for i in 0..n {
            s.xn[i] = ctx.returns_to_go[i] / c.return_scale;
        }
        let (w, b) = (g(Global::ReturnWeight)?, g(Global::ReturnBias)?);
        linear(
            &mut s.exec,
            s.xn,
            1,
            n,
            &w,
            0,
            1,
            (0, h),
            Some(&b),
            s.x,
            3 * h,
            false,
        );
        if n > 1 {
            for i in 0..n - 1 {
                for j in 0..ad {
                    let (offset, scale) = self.action_norm(j);
                    s.xn[i * ad + j] = (ctx.actions[i * ad + j] - offset) / scale;
                }
            }
            let (w, b) = (g(Global::ActionWeight)?, g(Global::ActionBias)?);
            let out = &mut s.x[2 * h..];
            linear(
                &mut s.exec,
                s.xn,
                ad,
                n - 1,
                &w,
                0,
                ad,
                (0, h),
                Some(&b),
                out,
                3 * h,
                false,
            );
        }
        let mut temb = g(Global::TimestepEmbedding)?.decoder_with(kernel);
        for (i, &t) in ctx.timesteps.iter().enumerate() {
            let e = &mut s.q[..h];
            temb.decode(t as usize, 0, e);
            for r in 3 * i..(3 * i + 3).min(tokens) {
                for (x, e) in s.x[r * h..(r + 1) * h].iter_mut().zip(e.iter()) {
                    *x += e;
                }
            }
        }
        let (w, b) = (g(Global::EmbedLnWeight)?, g(Global::EmbedLnBias)?);
        let (wv, bv) = ln_params(kernel, &w, &b, s.exec.wbuf);
        for r in 0..tokens {
            let row = &mut s.q[..h];
            row.copy_from_slice(&s.x[r * h..(r + 1) * h]);
            layer_norm(row, wv, bv, c.ln_eps, &mut s.x[r * h..(r + 1) * h]);
        }

        for layer in 0..c.n_layer {
            self.block(kernel, layer as u16, tokens, layer + 1 == c.n_layer, &mut s)?;
        }

        // Final LayerNorm and the action head, on the last state token only.
        let last = tokens - 1;
        let (w, b) = (g(Global::FinalLnWeight)?, g(Global::FinalLnBias)?);
        let (wv, bv) = ln_params(kernel, &w, &b, s.exec.wbuf);
        layer_norm(
            &s.x[last * h..(last + 1) * h],
            wv,
            bv,
            c.ln_eps,
            &mut s.xn[..h],
        );
        let (w, b) = (
            g(Global::PredictActionWeight)?,
            g(Global::PredictActionBias)?,
        );
        linear(
            &mut s.exec,
            s.xn,
            h,
            1,
            &w,
            0,
            h,
            (0, ad),
            Some(&b),
            s.q,
            ad,
            false,
        );
        for (j, out) in action.iter_mut().enumerate() {
            let y = if c.action_tanh {
                libm::tanhf(s.q[j])
            } else {
                s.q[j]
            };
            let (offset, scale) = self.action_norm(j);
            *out = offset + scale * y;
        }
        Ok(())
    }

    /// One GPT-2 block over `tokens` rows of `s.x`; the final block updates only the last row.
    fn block(
        &self,
        kernel: Kernel,
        layer: u16,
        tokens: usize,
        last_block: bool,
        s: &mut Scratch<'_>,
    ) -> Result<(), Error> {
        let c = self.config();
        let h = c.hidden;
        let hd = c.head_dim;
        let shape = self.layer(layer as usize);
        let att = shape.n_head * hd;
        let t = |p: Part| self.tensor(Slot::Layer(layer, p));
        let first = if last_block { tokens - 1 } else { 0 };

        // Attention: keys and values of every token, then queries a chunk at a time; each
        // chunk's output overwrites its own (already consumed) rows of xn.
        let (ln_w, ln_b) = (t(Part::Ln1Weight)?, t(Part::Ln1Bias)?);
        let ln = ln_params(kernel, &ln_w, &ln_b, s.exec.wbuf);
        layer_norm_rows(s.x, s.xn, 0..tokens, ln, c.ln_eps);
        let (w, b) = (t(Part::AttnWeight)?, t(Part::AttnBias)?);
        linear(
            &mut s.exec,
            s.xn,
            h,
            tokens,
            &w,
            0,
            h,
            (att, 3 * att),
            Some(&b),
            s.kv,
            2 * att,
            false,
        );
        let scale = libm::sqrtf(hd as f32);
        let mut r0 = first;
        while r0 < tokens {
            let r1 = (r0 + QUERY_CHUNK).min(tokens);
            let q_rows = &s.xn[r0 * h..];
            linear(
                &mut s.exec,
                q_rows,
                h,
                r1 - r0,
                &w,
                0,
                h,
                (0, att),
                Some(&b),
                s.q,
                att,
                false,
            );
            for r in r0..r1 {
                for head in 0..shape.n_head {
                    let q = &s.q[(r - r0) * att + head * hd..][..hd];
                    let scores = &mut s.scores[..=r];
                    let mut max = f32::NEG_INFINITY;
                    for (key, sc) in scores.iter_mut().enumerate() {
                        let k = &s.kv[key * 2 * att + head * hd..][..hd];
                        *sc = kernel.dot(q, k) / scale;
                        max = max.max(*sc);
                    }
                    let mut sum = 0.0f32;
                    for sc in scores.iter_mut() {
                        *sc = libm::expf(*sc - max);
                        sum += *sc;
                    }
                    let out = &mut s.xn[r * h + head * hd..][..hd];
                    out.fill(0.0);
                    for (key, sc) in scores.iter().enumerate() {
                        let p = sc / sum;
                        let v = &s.kv[key * 2 * att + att + head * hd..][..hd];
                        for (o, v) in out.iter_mut().zip(v) {
                            *o += p * v;
                        }
                    }
                }
            }
            r0 = r1;
        }
        let rows = tokens - first;
        let (w, b) = (t(Part::AttnProjWeight)?, t(Part::AttnProjBias)?);
        let (a, x) = (&s.xn[first * h..], &mut s.x[first * h..]);
        linear(
            &mut s.exec,
            a,
            h,
            rows,
            &w,
            0,
            att,
            (0, h),
            Some(&b),
            x,
            h,
            true,
        );

        // MLP, a chunk of neurons at a time: x += act(ln_2(x) · Wfc) · Wproj.
        let (ln_w, ln_b) = (t(Part::Ln2Weight)?, t(Part::Ln2Bias)?);
        let ln = ln_params(kernel, &ln_w, &ln_b, s.exec.wbuf);
        layer_norm_rows(s.x, s.xn, first..tokens, ln, c.ln_eps);
        let (fc_w, fc_b) = (t(Part::FcWeight)?, t(Part::FcBias)?);
        let (pj_w, pj_b) = (t(Part::MlpProjWeight)?, t(Part::MlpProjBias)?);
        let mlp = shape.mlp;
        let chunk = self.max_mlp().min(2 * self.max_attention()).min(mlp);
        let mut n0 = 0;
        while n0 < mlp {
            let n1 = (n0 + chunk).min(mlp);
            let width = n1 - n0;
            let a = &s.xn[first * h..];
            linear(
                &mut s.exec,
                a,
                h,
                rows,
                &fc_w,
                0,
                h,
                (n0, n1),
                Some(&fc_b),
                s.kv,
                width,
                false,
            );
            for v in s.kv[..rows * width].iter_mut() {
                *v = c.activation.apply(*v);
            }
            let bias = if n0 == 0 { Some(&pj_b) } else { None };
            let x = &mut s.x[first * h..];
            linear(
                &mut s.exec,
                s.kv,
                width,
                rows,
                &pj_w,
                n0,
                width,
                (0, h),
                bias,
                x,
                h,
                true,
            );
            n0 = n1;
        }
        Ok(())
    }
}
