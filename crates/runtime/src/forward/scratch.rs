//! The scratch a pass runs in, split into its regions, and what the products run with.

use crate::kernels::{Kernel, NR};
use crate::model::Model;
#[cfg(target_arch = "x86_64")]
use crate::names::Slot;
use crate::plan::Plan;

/// Queries computed at a time in the attention of a non-final block when serving one
/// context with a row kernel (it keeps a microcontroller's scratch small).
const QUERY_CHUNK: usize = 8;

/// Sizes of the scratch regions for a plan, in f32 values (i8 for the int8 codes).
#[derive(Debug, Clone, Copy)]
pub(super) struct Sizes {
    /// Rows of every context together.
    pub(super) rows: usize,
    pub(super) hidden: usize,
    pub(super) xn: usize,
    pub(super) kv: usize,
    pub(super) q: usize,
    /// Query rows computed at a time.
    pub(super) q_rows: usize,
    pub(super) wbuf_k: usize,
    /// f32 values of the weight decode buffer.
    pub(super) wbuf: usize,
    /// f32 values of attention scores.
    pub(super) scores: usize,
    /// Rows of i8 weight codes and of their per-32 f32 values the int8 mode keeps.
    pub(super) q8_weight_rows: (usize, usize),
    pub(super) int8: bool,
}

impl Sizes {
    pub(super) fn of(model: &Model<'_>, plan: &Plan) -> Sizes {
        let c = model.config();
        let b = plan.batch.max(1);
        let tokens = 3 * c.context - 1;
        let rows = b * tokens;
        let att = model.max_attention();
        let mlp_chunk = model.max_mlp().min(2 * att);
        // One context on a microcontroller's kernel computes its queries a few rows at a time
        // (small scratch, the query weights decoded once per chunk); a batch, or any host
        // kernel with panels (whose scratch is larger anyway), computes them all at once.
        let q_rows = if b == 1 && plan.kernel.panel_width().is_none() {
            QUERY_CHUNK
        } else {
            rows
        };
        let wbuf_k = c
            .hidden
            .max(att)
            .max(mlp_chunk)
            .max(c.state_dim)
            .max(c.act_dim);
        // A panel kernel needs the panel and 8 decoded rows, and its attention a panel of
        // keys or values (`[hd or tokens][p]`); the row kernel NR rows.
        let wbuf = match plan.kernel.panel_width() {
            Some(p) => ((p + 8) * wbuf_k)
                .max(NR * wbuf_k)
                .max(p * tokens.max(c.head_dim)),
            None => NR * wbuf_k,
        };
        // A panel kernel's attention keeps a context's scores, every query by every key.
        let scores = match plan.kernel.panel_width() {
            Some(_) => tokens * tokens,
            None => tokens,
        };
        let q8_weight_rows = if plan.kernel.int8_panels() {
            let p = plan.kernel.panel_width().unwrap_or(NR);
            (p + 1, 2 * p + 1)
        } else {
            (NR, NR)
        };
        Sizes {
            q8_weight_rows,
            rows,
            hidden: c.hidden,
            xn: rows * c.hidden.max(c.state_dim).max(c.act_dim),
            kv: rows * 2 * att,
            q: (q_rows * att).max(c.hidden).max(b * c.act_dim),
            q_rows,
            wbuf_k,
            wbuf,
            scores,
            int8: plan.int8,
        }
    }

    /// f32 values in all.
    pub(super) fn total(&self) -> usize {
        let float = self.rows * self.hidden + self.xn + self.kv + self.q + self.scores + self.wbuf;
        float + if self.int8 { self.q8_scales() } else { 0 }
    }

    /// Extra f32 values of the int8 mode: one scale per 32 activations, and per 32 weights of
    /// the decoded rows (an int8 panel also keeps their scales and sums side by side).
    fn q8_scales(&self) -> usize {
        (self.rows + self.q8_weight_rows.1) * self.wbuf_k.div_ceil(32)
    }

    /// i8 values of the int8 mode: quantized activations and weight rows.
    pub(super) fn q8_codes(&self) -> usize {
        if self.int8 {
            (self.rows + self.q8_weight_rows.0) * self.wbuf_k
        } else {
            0
        }
    }
}

/// The scratch split into its regions.
pub(super) struct Scratch<'s> {
    pub(super) x: &'s mut [f32],
    pub(super) xn: &'s mut [f32],
    pub(super) kv: &'s mut [f32],
    pub(super) q: &'s mut [f32],
    pub(super) scores: &'s mut [f32],
    pub(super) exec: Exec<'s>,
}

/// How the matrix products run: the kernel, its decode buffer and, in the int8 mode, the
/// buffers of quantized activations and weights.
pub(super) struct Exec<'s> {
    pub(super) kernel: Kernel,
    pub(super) wbuf: &'s mut [f32],
    pub(super) q8: Option<Q8Buffers<'s>>,
    #[cfg_attr(not(all(feature = "alloc", target_arch = "x86_64")), allow(dead_code))]
    pub(super) pack: PackRef<'s>,
}

/// A model's packed weights, when it has them.
#[cfg(feature = "alloc")]
pub(crate) type PackRef<'p> = Option<&'p crate::packed::Pack>;
/// Without `alloc` nothing is packed.
#[cfg(not(feature = "alloc"))]
pub(crate) type PackRef<'p> = Option<&'p core::convert::Infallible>;

/// The packed form of the weight in `slot`, if the model has one.
#[cfg(all(feature = "alloc", target_arch = "x86_64"))]
pub(super) fn packed(pack: PackRef<'_>, slot: Slot) -> Option<&crate::packed::PackedTensor> {
    pack?.get(slot)
}

/// The decoded values of the vector in `slot`, if the model packed them.
#[cfg(target_arch = "x86_64")]
pub(super) fn packed_values(pack: PackRef<'_>, slot: Slot) -> Option<&[f32]> {
    #[cfg(feature = "alloc")]
    if let Some(v) = packed(pack, slot).and_then(|p| p.values()) {
        return Some(v);
    }
    let _ = (pack, slot);
    None
}

pub(super) struct Q8Buffers<'s> {
    pub(super) qa: &'s mut [i8],
    pub(super) da: &'s mut [f32],
    pub(super) qw: &'s mut [i8],
    pub(super) dw: &'s mut [f32],
}

impl<'s> Scratch<'s> {
    pub(super) fn split(
        sizes: &Sizes,
        (kernel, pack): (Kernel, PackRef<'s>),
        scratch: &'s mut [f32],
        qscratch: &'s mut [i8],
    ) -> Scratch<'s> {
        let (x, rest) = scratch.split_at_mut(sizes.rows * sizes.hidden);
        let (xn, rest) = rest.split_at_mut(sizes.xn);
        let (kv, rest) = rest.split_at_mut(sizes.kv);
        let (q, rest) = rest.split_at_mut(sizes.q);
        let (scores, rest) = rest.split_at_mut(sizes.scores);
        let (wbuf, rest) = rest.split_at_mut(sizes.wbuf);
        let q8 = sizes.int8.then(|| {
            let blocks = sizes.wbuf_k.div_ceil(32);
            let (da, rest) = rest.split_at_mut(sizes.rows * blocks);
            let (dw, _) = rest.split_at_mut(sizes.q8_weight_rows.1 * blocks);
            let (qa, rest) = qscratch.split_at_mut(sizes.rows * sizes.wbuf_k);
            let (qw, _) = rest.split_at_mut(sizes.q8_weight_rows.0 * sizes.wbuf_k);
            Q8Buffers { qa, da, qw, dw }
        });
        Scratch {
            x,
            xn,
            kv,
            q,
            scores,
            exec: Exec {
                kernel,
                wbuf,
                q8,
                pack,
            },
        }
    }
}
