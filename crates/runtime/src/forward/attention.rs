//! Causal self-attention of a block: keys and values of every token, queries a chunk at a
//! time, scores and their softmax, on a row kernel or as panel products.

use super::linear::{linear, Dest, Input, Weights};
use super::norm::{ln_params, RowSet};
use super::scratch::Scratch;
use super::Carried;
#[cfg(target_arch = "x86_64")]
use crate::kernels::{Kernel, MAX_PANEL};
use crate::model::Model;
use crate::names::{Part, Slot};
use crate::tensor::Tensor;
use crate::Error;

/// Where the queries of one attention chunk are: rows `chunk.0 .. chunk.1` of `rows`, in
/// contexts of `tokens` rows, with `heads.0` heads of `heads.1` values in rows `hidden` wide.
#[cfg(target_arch = "x86_64")]
pub(super) struct AttentionRows {
    pub(super) rows: RowSet,
    pub(super) chunk: (usize, usize),
    pub(super) tokens: usize,
    pub(super) heads: (usize, usize),
    pub(super) hidden: usize,
}

/// The chunk's queries (rows `att` wide) and every context's keys and values (rows `2·att`).
#[cfg(target_arch = "x86_64")]
pub(super) struct Projected<'a> {
    pub(super) q: &'a [f32],
    pub(super) kv: &'a [f32],
}

/// An attention chunk's working memory: the scores of its queries, and a panel.
#[cfg(target_arch = "x86_64")]
pub(super) struct AttendWork<'a> {
    pub(super) scores: &'a mut [f32],
    pub(super) panel: &'a mut [f32],
}

/// Causal attention of a chunk of queries as panel products, context by context and head by
/// head: the scores of every query by every key up to the last query's (`Q·Kᵀ`, keys laid out
/// `width` at a time as panels), a softmax per query over its own keys (the later ones zero),
/// then `P·V` (values `width` columns at a time) into the queries' rows of `out`.
#[cfg(target_arch = "x86_64")]
pub(super) fn attend_panels(
    (kernel, width): (Kernel, usize),
    at: &AttentionRows,
    projected: Projected<'_>,
    work: AttendWork<'_>,
    out: &mut [f32],
) {
    let Projected { q, kv } = projected;
    let AttendWork { scores, panel } = work;
    let (n_head, hd) = at.heads;
    let (att, tokens) = (n_head * hd, at.tokens);
    let inv_scale = 1.0 / libm::sqrtf(hd as f32);
    let (i0, i1) = at.chunk;
    let mut ia = i0;
    while ia < i1 {
        // The chunk's queries of this context: ia .. ib.
        let context = at.rows.row(ia) / tokens;
        let mut ib = ia + 1;
        while ib < i1 && at.rows.row(ib) / tokens == context {
            ib += 1;
        }
        let group = QueryGroup {
            at,
            first: ia,
            m: ib - ia,
            keys: at.rows.row(ib - 1) % tokens + 1,
            kernel: (kernel, width),
        };
        let kv = &kv[context * tokens * 2 * att..];
        for head in 0..n_head {
            let off = head * hd;
            let q = &q[(ia - i0) * att + off..];
            group.scores(q, &kv[off..], scores, panel);
            for i in 0..group.m {
                let pos = at.rows.row(ia + i) % tokens;
                let row = &mut scores[i * tokens..i * tokens + group.keys];
                kernel.softmax_row(row, pos, inv_scale);
            }
            group.values(&kv[att + off..], scores, panel, &mut out[off..]);
        }
        ia = ib;
    }
}

/// One context's queries of an attention chunk: `m` rows of `at.rows` from `first`, which see
/// its first `keys` tokens.
#[cfg(target_arch = "x86_64")]
struct QueryGroup<'a> {
    at: &'a AttentionRows,
    first: usize,
    m: usize,
    keys: usize,
    kernel: (Kernel, usize),
}

#[cfg(target_arch = "x86_64")]
impl QueryGroup<'_> {
    /// `scores[i][j] = q_i · k_j` for `j < keys`, keys `width` at a time as panels (`q`: the
    /// head's queries, rows `att` apart; `keys`: the head's keys, rows `2 att` apart).
    fn scores(&self, q: &[f32], keys: &[f32], scores: &mut [f32], panel: &mut [f32]) {
        use crate::kernels::PanelProduct;
        let (kernel, width) = self.kernel;
        let (at, tokens) = (self.at, self.at.tokens);
        let (n_head, hd) = at.heads;
        let att = n_head * hd;
        let zero = [0.0f32; MAX_PANEL];
        for k0 in (0..self.keys).step_by(width) {
            let nr = width.min(self.keys - k0);
            // Queries before key k0 see none of these keys (causal): skip their rows.
            let skip = (0..self.m)
                .take_while(|&i| at.rows.row(self.first + i) % tokens < k0)
                .count();
            let p = &mut panel[..hd * width];
            let keys_at = &keys[k0 * 2 * att..];
            kernel.transpose_rows(keys_at, 2 * att, (nr, hd), width, p);
            let product = PanelProduct {
                a: &q[skip * att..],
                lda: att,
                m: self.m - skip,
                k_len: hd,
                panel: p,
                bias: &zero,
                nr,
                stride: 0,
            };
            kernel.panel(&product, &mut scores[skip * tokens + k0..], tokens, false);
        }
    }

    /// `out_i = Σ_j p_ij · v_j` (`values`: the head's values, rows `2 att` apart; `out`: the
    /// head's columns of the queries' rows), `width` value columns at a time, for the queries
    /// whose keys end in one block of `width` together (each sums over the keys up to that
    /// block's end: the later ones are zeros, which add nothing).
    fn values(&self, values: &[f32], scores: &[f32], panel: &mut [f32], out: &mut [f32]) {
        use crate::kernels::PanelProduct;
        let (kernel, width) = self.kernel;
        let (at, tokens) = (self.at, self.at.tokens);
        let (n_head, hd) = at.heads;
        let att = n_head * hd;
        let zero = [0.0f32; MAX_PANEL];
        for c0 in (0..hd).step_by(width) {
            let nr = width.min(hd - c0);
            let p = &mut panel[..self.keys * width];
            for (j, dst) in p.chunks_exact_mut(width).enumerate() {
                let v = &values[j * 2 * att + c0..][..nr];
                dst[..nr].copy_from_slice(v);
                dst[nr..].fill(0.0);
            }
            let mut g0 = 0;
            while g0 < self.m {
                let row = |i: usize| at.rows.row(self.first + i) % tokens;
                let end = (row(g0) / width + 1) * width;
                let g1 = g0 + (g0..self.m).take_while(|&i| row(i) < end).count();
                let product = PanelProduct {
                    a: &scores[g0 * tokens..],
                    lda: tokens,
                    m: g1 - g0,
                    k_len: end.min(self.keys),
                    panel: p,
                    bias: &zero,
                    nr,
                    stride: 0,
                };
                let first = at.rows.row(self.first + g0) * at.hidden + c0;
                let ldc = at.rows.step * at.hidden;
                kernel.panel(&product, &mut out[first..], ldc, false);
                g0 = g1;
            }
        }
    }
}

/// One block's attention weights and sizes, as its steps share them.
#[derive(Clone, Copy)]
struct Layer<'t> {
    /// The model's hidden size.
    hidden: usize,
    /// Attention width: heads × head size.
    att: usize,
    /// Heads and their size.
    heads: (usize, usize),
    /// `ln_1`'s weight and bias.
    ln: (Tensor<'t>, Tensor<'t>),
    /// The keys' and values' part of the QKV projection.
    kv_weights: Weights<'t>,
    /// The queries' part.
    q_weights: Weights<'t>,
}

/// The stacked contexts a block runs on: `b` of `tokens` rows each.
#[derive(Clone, Copy)]
pub(super) struct Stack {
    pub(super) tokens: usize,
    pub(super) b: usize,
}

/// How a block's attention makes its queries: `rows` at a time, from block 0's `carried`
/// projections where a policy keeps them.
pub(super) struct Queries<'q, 'c> {
    pub(super) rows: usize,
    pub(super) carried: Option<&'q mut [Carried<'c>]>,
}

/// One block's run: which block, over which stacked contexts, for which rows, and how its
/// attention makes its queries (what the block and its attention both take).
pub(super) struct BlockAt<'q, 'c> {
    pub(super) layer: u16,
    pub(super) stack: Stack,
    pub(super) rows: RowSet,
    pub(super) queries: Queries<'q, 'c>,
}

impl Model<'_> {
    /// `x += attention(ln_1(x))` for `at.rows`: keys and values of every row of the `b` contexts
    /// of `tokens` rows, then queries `q_rows` at a time; each chunk's output overwrites its
    /// own (already consumed) rows of `xn`. With `carried` projections (block 0), only the
    /// tokens they do not hold are normalised and projected, into them, and the keys, values
    /// and queries are read from them.
    pub(super) fn attention(&self, at: BlockAt<'_, '_>, s: &mut Scratch<'_>) -> Result<(), Error> {
        let BlockAt {
            layer,
            stack,
            rows,
            queries:
                Queries {
                    rows: q_rows,
                    mut carried,
                },
        } = at;
        let h = self.config().hidden;
        let shape = self.layer(layer as usize);
        let hd = self.config().head_dim;
        let att = shape.n_head * hd;
        let slot = |p: Part| Slot::Layer(layer, p);
        let qkv = Weights::all(self, slot(Part::AttnWeight), slot(Part::AttnBias))?;
        let l = Layer {
            hidden: h,
            att,
            heads: (shape.n_head, hd),
            ln: (
                self.tensor(slot(Part::Ln1Weight))?,
                self.tensor(slot(Part::Ln1Bias))?,
            ),
            kv_weights: Weights {
                outputs: (att, 3 * att),
                ..qkv
            },
            q_weights: Weights {
                outputs: (0, att),
                ..qkv
            },
        };
        match carried.as_deref_mut() {
            Some(carried) => self.project_carried(&l, stack, carried, s),
            None => self.project_keys_values(&l, stack, s),
        }
        let mut i0 = 0;
        while i0 < rows.count {
            let i1 = (i0 + q_rows).min(rows.count);
            attend_chunk(&l, stack, (rows, (i0, i1)), carried.as_deref(), s);
            i0 = i1;
        }
        let (first, lda) = (rows.first * h, rows.step * h);
        let proj = Weights::all(self, slot(Part::AttnProjWeight), slot(Part::AttnProjBias))?;
        let input = Input {
            a: &s.xn[first..],
            lda,
            m: rows.count,
            quantized: false,
        };
        let dest = Dest::add(&mut s.x[first..], lda);
        linear(&mut s.exec, input, proj, dest);
        Ok(())
    }

    /// Block 0 with carried projections: each context's tokens the carry lacks (its last
    /// rows) normalised and projected into the carry, then every token's keys and values
    /// copied from it into `s.kv`.
    fn project_carried(
        &self,
        l: &Layer<'_>,
        Stack { tokens, .. }: Stack,
        carried: &mut [Carried<'_>],
        s: &mut Scratch<'_>,
    ) {
        let c = self.config();
        let (h, att) = (c.hidden, l.att);
        let width = 3 * att;
        let ln = ln_params(s.exec.kernel, &l.ln.0, &l.ln.1, s.exec.wbuf);
        // Each context's new tokens: its last rows.
        let new = |e: usize, valid: usize| RowSet {
            first: e * tokens + valid,
            step: 1,
            count: tokens - valid,
        };
        for (e, carried) in carried.iter().enumerate() {
            let rows = new(e, carried.valid);
            s.exec
                .kernel
                .layer_norm_rows(s.x, Some(s.xn), rows, ln, c.ln_eps);
        }
        for (e, carried) in carried.iter_mut().enumerate() {
            let (valid, qkv) = (carried.valid, &mut *carried.qkv);
            if valid < tokens {
                let new = new(e, valid);
                let input = Input {
                    a: &s.xn[new.first * h..],
                    lda: h,
                    m: new.count,
                    quantized: false,
                };
                let dest = Dest::set(&mut qkv[valid * width + att..], width);
                linear(&mut s.exec, input, l.kv_weights, dest);
                // The same rows: their codes are made.
                let input = Input {
                    quantized: true,
                    ..input
                };
                let dest = Dest::set(&mut qkv[valid * width..], width);
                linear(&mut s.exec, input, l.q_weights, dest);
            }
            let kv = &mut s.kv[e * tokens * 2 * att..][..tokens * 2 * att];
            for (dst, src) in kv.chunks_exact_mut(2 * att).zip(qkv.chunks_exact(width)) {
                dst.copy_from_slice(&src[att..]);
            }
        }
    }

    /// Every row normalised, and its keys and values projected into `s.kv`.
    fn project_keys_values(&self, l: &Layer<'_>, Stack { tokens, b }: Stack, s: &mut Scratch<'_>) {
        let c = self.config();
        let ln = ln_params(s.exec.kernel, &l.ln.0, &l.ln.1, s.exec.wbuf);
        let all = RowSet {
            first: 0,
            step: 1,
            count: b * tokens,
        };
        s.exec
            .kernel
            .layer_norm_rows(s.x, Some(s.xn), all, ln, c.ln_eps);
        let input = Input {
            a: s.xn,
            lda: c.hidden,
            m: b * tokens,
            quantized: false,
        };
        linear(&mut s.exec, input, l.kv_weights, Dest::set(s.kv, 2 * l.att));
    }
}

/// Queries `i0 .. i1` of `rows` (from the carry, or projected from `s.xn`) attended over
/// their contexts' keys and values, their outputs into their rows of `s.xn`.
fn attend_chunk(
    l: &Layer<'_>,
    Stack { tokens, b }: Stack,
    (rows, (i0, i1)): (RowSet, (usize, usize)),
    carried: Option<&[Carried<'_>]>,
    s: &mut Scratch<'_>,
) {
    let kernel = s.exec.kernel;
    let ((n_head, hd), att) = (l.heads, l.att);
    let h = l.hidden;
    match carried {
        Some(carried) => {
            let q = s.q[..(i1 - i0) * att].chunks_exact_mut(att);
            for (i, q) in (i0..i1).zip(q) {
                let r = rows.row(i);
                let from = &carried[r / tokens].qkv[(r % tokens) * 3 * att..];
                q.copy_from_slice(&from[..att]);
            }
        }
        None => {
            let input = Input {
                a: &s.xn[rows.row(i0) * h..],
                lda: rows.step * h,
                m: i1 - i0,
                // All rows at once: the keys' and values' input, codes already made.
                quantized: rows.count == b * tokens && i0 == 0 && i1 == rows.count,
            };
            linear(&mut s.exec, input, l.q_weights, Dest::set(s.q, att));
        }
    }
    #[cfg(target_arch = "x86_64")]
    if let Some(width) = kernel.panel_width() {
        let geometry = AttentionRows {
            rows,
            chunk: (i0, i1),
            tokens,
            heads: l.heads,
            hidden: h,
        };
        let projected = Projected { q: s.q, kv: s.kv };
        let work = AttendWork {
            scores: s.scores,
            panel: s.exec.wbuf,
        };
        attend_panels((kernel, width), &geometry, projected, work, s.xn);
        return;
    }
    for i in i0..i1 {
        let r = rows.row(i);
        let (context, pos) = (r / tokens, r % tokens);
        let kv = &s.kv[context * tokens * 2 * att..];
        for head in 0..n_head {
            let q = &s.q[(i - i0) * att + head * hd..][..hd];
            let out = &mut s.xn[r * h + head * hd..][..hd];
            let scores = &mut s.scores[..=pos];
            let at = crate::kernels::Head {
                offset: head * hd,
                att,
            };
            kernel.attend(q, kv, at, scores, out);
        }
    }
}
