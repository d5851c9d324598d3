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

use crate::kernels::{Kernel, MAX_PANEL, NR};
use crate::model::Model;
use crate::names::{Global, Part, Slot};
use crate::tensor::Tensor;
use crate::Error;

/// Queries computed at a time in the attention of a non-final block when serving one
/// context with a row kernel (it keeps a microcontroller's scratch small).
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

/// How a forward pass runs: which kernel, how many contexts at once, and whether the
/// activations are quantized to int8 (ggml `Q8_0` style) before the integer products.
///
/// The scratch a pass needs depends on all three: ask [`Model::scratch_len_for`] and
/// [`Model::qscratch_len_for`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Plan {
    /// The kernel of the matrix products.
    pub kernel: Kernel,
    /// Contexts served by one pass (1 or more).
    pub batch: usize,
    /// Int8 activations for the products whose weights allow it (see [`Model::infer_q8`]).
    pub int8: bool,
}

impl Plan {
    /// One context at a time in f32 with `kernel`.
    pub const fn new(kernel: Kernel) -> Plan {
        Plan {
            kernel,
            batch: 1,
            int8: false,
        }
    }

    /// The same plan serving `batch` contexts at once.
    pub const fn with_batch(self, batch: usize) -> Plan {
        Plan { batch, ..self }
    }

    /// The same plan with int8 activations (`true`) or f32 ones.
    pub const fn with_int8(self, int8: bool) -> Plan {
        Plan { int8, ..self }
    }
}

/// Sizes of the scratch regions for a plan, in f32 values (i8 for the int8 codes).
#[derive(Debug, Clone, Copy)]
struct Sizes {
    /// Rows of every context together.
    rows: usize,
    hidden: usize,
    xn: usize,
    kv: usize,
    q: usize,
    /// Query rows computed at a time.
    q_rows: usize,
    wbuf_k: usize,
    /// f32 values of the weight decode buffer.
    wbuf: usize,
    /// f32 values of attention scores.
    scores: usize,
    /// Rows of i8 weight codes and of their per-32 f32 values the int8 mode keeps.
    q8_weight_rows: (usize, usize),
    int8: bool,
}

impl Sizes {
    fn of(model: &Model<'_>, plan: &Plan) -> Sizes {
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
    fn total(&self) -> usize {
        let float = self.rows * self.hidden + self.xn + self.kv + self.q + self.scores + self.wbuf;
        float + if self.int8 { self.q8_scales() } else { 0 }
    }

    /// Extra f32 values of the int8 mode: one scale per 32 activations, and per 32 weights of
    /// the decoded rows (an int8 panel also keeps their scales and sums side by side).
    fn q8_scales(&self) -> usize {
        (self.rows + self.q8_weight_rows.1) * self.wbuf_k.div_ceil(32)
    }

    /// i8 values of the int8 mode: quantized activations and weight rows.
    fn q8_codes(&self) -> usize {
        if self.int8 {
            (self.rows + self.q8_weight_rows.0) * self.wbuf_k
        } else {
            0
        }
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
    #[cfg_attr(not(all(feature = "alloc", target_arch = "x86_64")), allow(dead_code))]
    pack: PackRef<'s>,
}

/// A model's packed weights, when it has them.
#[cfg(feature = "alloc")]
pub(crate) type PackRef<'p> = Option<&'p crate::packed::Pack>;
/// Without `alloc` nothing is packed.
#[cfg(not(feature = "alloc"))]
pub(crate) type PackRef<'p> = Option<&'p core::convert::Infallible>;

/// The packed form of the weight in `slot`, if the model has one.
#[cfg(all(feature = "alloc", target_arch = "x86_64"))]
fn packed(pack: PackRef<'_>, slot: Slot) -> Option<&crate::packed::PackedTensor> {
    pack?.get(slot)
}

/// The decoded values of the vector in `slot`, if the model packed them.
#[cfg(target_arch = "x86_64")]
fn packed_values(pack: PackRef<'_>, slot: Slot) -> Option<&[f32]> {
    #[cfg(feature = "alloc")]
    if let Some(crate::packed::PackedTensor::Values(v)) = packed(pack, slot) {
        return Some(v);
    }
    let _ = (pack, slot);
    None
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

/// The activations a product reads: `m` rows, row `i` at `a[i·lda ..]`.
#[derive(Clone, Copy)]
struct Input<'a> {
    a: &'a [f32],
    lda: usize,
    m: usize,
    /// The previous product read the same rows, unchanged, as its whole input: in the int8
    /// mode their codes are still in the buffers and are not quantized again.
    quantized: bool,
}

/// The part of a weight tensor a product uses: output rows `outputs.0 .. outputs.1`,
/// columns `k0 .. k0 + k_len`, and the bias of those outputs.
#[derive(Clone, Copy)]
struct Weights<'t> {
    /// Where `w` sits in the table (to find its packed form).
    #[cfg_attr(not(all(feature = "alloc", target_arch = "x86_64")), allow(dead_code))]
    slot: Slot,
    w: Tensor<'t>,
    k0: usize,
    k_len: usize,
    outputs: (usize, usize),
    bias: Option<Tensor<'t>>,
    /// Where the bias sits in the table (to find its packed values).
    #[cfg_attr(not(all(feature = "alloc", target_arch = "x86_64")), allow(dead_code))]
    bias_slot: Slot,
}

impl<'t> Weights<'t> {
    /// All of the weight in slot `w` (every output, every column) with the bias in `b`.
    fn all(model: &Model<'t>, w: Slot, b: Slot) -> Result<Weights<'t>, Error> {
        let (weight, bias) = (model.tensor(w)?, model.tensor(b)?);
        Ok(Weights {
            slot: w,
            w: weight,
            k0: 0,
            k_len: weight.cols(),
            outputs: (0, weight.rows()),
            bias: Some(bias),
            bias_slot: b,
        })
    }
}

impl Weights<'_> {
    /// Calls `f(n, nr, bias)` for each block of `W` consecutive outputs (`nr ≤ W` in the
    /// last), in order, with the block's bias decoded (zeros past `nr`, and without a bias).
    fn blocks<const W: usize>(&self, kernel: Kernel, mut f: impl FnMut(usize, usize, &[f32; W])) {
        self.blocks_of((kernel, None), W, |n, nr, bias| {
            f(n, nr, bias.try_into().expect("W values"))
        });
    }

    /// [`Weights::blocks`] for blocks of `width ≤ MAX_PANEL` outputs (`bias` holds `width`),
    /// the bias taken from `packed` (all its values, decoded once) when given.
    fn blocks_of(
        &self,
        (kernel, packed): (Kernel, Option<&[f32]>),
        width: usize,
        mut f: impl FnMut(usize, usize, &[f32]),
    ) {
        let (n0, n1) = self.outputs;
        let mut bd = self.bias.map(|b| b.decoder_with(kernel));
        let mut n = n0;
        while n < n1 {
            let nr = width.min(n1 - n);
            let mut bias = [0.0f32; MAX_PANEL];
            match (packed, bd.as_mut()) {
                (Some(values), Some(_)) => bias[..nr].copy_from_slice(&values[n..n + nr]),
                (None, Some(bd)) => bd.decode(0, n, &mut bias[..nr]),
                _ => {}
            }
            f(n, nr, &bias[..width]);
            n += nr;
        }
    }
}

/// Where a product goes: `c[i·ldc + (n − n0)]`, added to what is there when `accumulate`.
struct Dest<'c> {
    c: &'c mut [f32],
    ldc: usize,
    accumulate: bool,
}

impl<'c> Dest<'c> {
    fn set(c: &'c mut [f32], ldc: usize) -> Dest<'c> {
        Dest {
            c,
            ldc,
            accumulate: false,
        }
    }

    fn add(c: &'c mut [f32], ldc: usize) -> Dest<'c> {
        Dest {
            c,
            ldc,
            accumulate: true,
        }
    }
}

/// `dest[i][n − n0] (+)= bias[n] + Σₖ a[i][k] · W[n][k0 + k]` for the input's rows and the
/// weights' outputs: NR weight rows decoded at a time, each multiplied with every input row.
fn linear(exec: &mut Exec<'_>, input: Input<'_>, weights: Weights<'_>, dest: Dest<'_>) {
    let kernel = exec.kernel;
    let Input {
        a,
        lda,
        m,
        quantized,
    } = input;
    let Weights {
        w,
        k0,
        k_len,
        outputs: (n0, _),
        ..
    } = weights;
    // The int8 panels, where this kernel has them for these codes; else, on a row kernel,
    // its int8 products (or f32 ones for codes the int8 mode does not take).
    let panels_q8 = exec.q8.is_some() && w.int8_panels_with(kernel, k0, k_len);
    // A panel kernel multiplies codes its int8 panels cannot take (8-bit ones on AVX2) in
    // f32 panels: the row kernel's int8 products would decode them per product.
    let int8_rows = kernel.panel_width().is_none() && w.q8_eligible(k0, k_len);
    let int8 = match exec.q8.as_mut() {
        Some(q) if panels_q8 || int8_rows => {
            let nb = k_len / 32;
            // Rows the previous product quantized keep their codes. Rows side by side are
            // one run of blocks: one call, whose blocks the core overlaps.
            let (rows, len) = if lda == k_len {
                (1, m * k_len)
            } else {
                (m, k_len)
            };
            let fresh = if quantized { 0..0 } else { 0..rows };
            for i in fresh {
                let (x, codes) = (&a[i * lda..i * lda + len], &mut q.qa[i * k_len..][..len]);
                let scales = &mut q.da[i * nb..][..len / 32];
                // The int8 panels take the codes as unsigned bytes.
                if panels_q8 {
                    kernel.quantize_q8_biased(x, codes, scales);
                } else {
                    kernel.quantize_q8(x, codes, scales);
                }
            }
            true
        }
        _ => false,
    };
    let (ldc, accumulate) = (dest.ldc, dest.accumulate);
    #[cfg(target_arch = "x86_64")]
    if let Some(width) = kernel.panel_width() {
        if !int8 {
            linear_panels(exec, width, input, weights, dest);
            return;
        }
        if let (true, Some(q)) = (panels_q8, exec.q8.as_mut()) {
            linear_q8_panels((kernel, width, exec.pack), q, input.m, weights, dest);
            return;
        }
    }
    let mut q8 = if int8 { exec.q8.as_mut() } else { None };
    let mut wd = w.decoder_with(kernel);
    let wbuf = &mut *exec.wbuf;
    weights.blocks::<NR>(kernel, |n, nr, bias| {
        let out = &mut dest.c[n - n0..];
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
            kernel.block_q8(qa, da, m, k_len, qw, dw, nr, bias, out, ldc, accumulate);
        } else {
            for j in 0..nr {
                wd.decode(n + j, k0, &mut wbuf[j * k_len..(j + 1) * k_len]);
            }
            let wrows = &wbuf[..nr * k_len];
            kernel.block(a, lda, m, k_len, wrows, nr, bias, out, ldc, accumulate);
        }
    });
}

/// [`linear`] on a panel kernel: `width` ([`Kernel::panel_width`]) weight rows at a time as a
/// panel `[k][width]` (columns past the last row zero), multiplied with every input row. The
/// panels come packed when the model is ([`crate::PackedModel`]) and the outputs start on a
/// panel, else are decoded here.
#[cfg(target_arch = "x86_64")]
fn linear_panels(
    exec: &mut Exec<'_>,
    width: usize,
    input: Input<'_>,
    weights: Weights<'_>,
    dest: Dest<'_>,
) {
    use crate::kernels::PanelProduct;
    use crate::packed::fill_f32_panel;
    let kernel = exec.kernel;
    let bias_values = packed_values(exec.pack, weights.bias_slot);
    let Weights {
        w,
        k0,
        k_len,
        outputs: (n0, _),
        ..
    } = weights;
    let product = |(panel, stride): (&[f32], usize), nr, bias: &[f32], dest: &mut Dest<'_>, n| {
        let product = PanelProduct {
            a: input.a,
            lda: input.lda,
            m: input.m,
            k_len,
            panel,
            bias,
            nr,
            stride,
        };
        kernel.panel(&product, &mut dest.c[n - n0..], dest.ldc, dest.accumulate);
    };
    let mut dest = dest;
    #[cfg(feature = "alloc")]
    if let Some(crate::packed::PackedTensor::F32 { cols, panels }) = packed(exec.pack, weights.slot)
    {
        if n0 % width == 0 {
            // Packed panels lie `cols · width` apart: a kernel that multiplies two at once
            // takes them in one product.
            let outputs = kernel.panel_outputs().unwrap_or(width);
            let stride = cols * width;
            weights.blocks_of((kernel, bias_values), outputs, |n, nr, bias| {
                let len = (nr - 1) / width * stride + k_len * width;
                let panel = &panels[(n / width) * stride + k0 * width..][..len];
                product((panel, stride), nr, bias, &mut dest, n);
            });
            return;
        }
    }
    let mut wd = w.decoder_with(kernel);
    let (panel, rows) = exec.wbuf.split_at_mut(width * k_len);
    weights.blocks_of((kernel, bias_values), width, |n, nr, bias| {
        fill_f32_panel(&mut wd, width, (n, nr), (k0, k_len), rows, panel);
        product((panel, 0), nr, bias, &mut dest, n);
    });
}

/// [`linear`] in the int8 mode on a kernel with int8 panels: the activations are already
/// quantized in `q`; `width` weight rows at a time as i8 codes laid out for the kernel's
/// integer products, with their per-32 scales and sums, packed or decoded here (as
/// [`linear_panels`]).
#[cfg(target_arch = "x86_64")]
fn linear_q8_panels(
    (kernel, width, pack): (Kernel, usize, PackRef<'_>),
    q: &mut Q8Buffers<'_>,
    m: usize,
    weights: Weights<'_>,
    dest: Dest<'_>,
) {
    use crate::kernels::PanelQ8;
    use crate::packed::fill_q8_panel;
    let bias_values = packed_values(pack, weights.bias_slot);
    let Weights {
        w,
        k0,
        k_len,
        outputs: (n0, _),
        ..
    } = weights;
    let nb = k_len / 32;
    let (qa, da) = (&q.qa[..m * k_len], &q.da[..m * nb]);
    let product = |(panel, dw, wsum128): (&[i8], &[f32], &[f32]),
                   nr: usize,
                   bias: &[f32],
                   dest: &mut Dest<'_>,
                   n: usize| {
        let product = PanelQ8 {
            qa,
            da,
            m,
            k_len,
            panel,
            dw,
            wsum128,
            bias,
            nr,
            max_code: w.largest_code(),
        };
        kernel.panel_q8(&product, &mut dest.c[n - n0..], dest.ldc, dest.accumulate);
    };
    let mut dest = dest;
    #[cfg(feature = "alloc")]
    if let Some(crate::packed::PackedTensor::Q8 {
        cols,
        panels,
        dw,
        wsum128,
    }) = packed(pack, weights.slot)
    {
        if n0 % width == 0 {
            let cb = cols / 32;
            weights.blocks_of((kernel, bias_values), width, |n, nr, bias| {
                let p = n / width;
                let panel = &panels[p * cols * width + k0 * width..][..k_len * width];
                let at = (p * cb + k0 / 32) * width;
                let (dw, ws) = (&dw[at..at + nb * width], &wsum128[at..at + nb * width]);
                product((panel, dw, ws), nr, bias, &mut dest, n);
            });
            return;
        }
    }
    let (panel, row) = q.qw.split_at_mut(width * k_len);
    let (dw, rest) = q.dw.split_at_mut(width * nb);
    let (wsum128, rest) = rest.split_at_mut(width * nb);
    weights.blocks_of((kernel, bias_values), width, |n, nr, bias| {
        let sums = (&mut *dw, &mut *wsum128);
        fill_q8_panel(
            kernel,
            width,
            &w,
            (n, nr),
            (k0, k_len),
            (row, rest),
            panel,
            sums,
        );
        product((panel, dw, wsum128), nr, bias, &mut dest, n);
    });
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

/// A set of token rows of the stacked contexts: row `i` of the set is row
/// `first + i · step` of the matrix.
#[derive(Debug, Clone, Copy)]
struct RowSet {
    first: usize,
    step: usize,
    count: usize,
}

impl RowSet {
    fn row(&self, i: usize) -> usize {
        self.first + i * self.step
    }
}

/// LayerNorm of the rows `rows` of `x` (width `h`) into the same rows of `out`.
fn layer_norm_rows(
    kernel: Kernel,
    (x, out): (&mut [f32], &mut [f32]),
    rows: RowSet,
    ln: (&[f32], &[f32]),
    eps: f32,
) {
    let set = (rows.first, rows.step, rows.count);
    kernel.layer_norm_rows(x, Some(out), set, ln, eps);
}

/// Where the queries of one attention chunk are: rows `chunk.0 .. chunk.1` of `rows`, in
/// contexts of `tokens` rows, with `heads.0` heads of `heads.1` values in rows `hidden` wide.
#[cfg(target_arch = "x86_64")]
struct AttentionRows {
    rows: RowSet,
    chunk: (usize, usize),
    tokens: usize,
    heads: (usize, usize),
    hidden: usize,
}

/// Causal attention of a chunk of queries as panel products, context by context and head by
/// head: the scores of every query by every key up to the last query's (`Q·Kᵀ`, keys laid out
/// `width` at a time as panels), a softmax per query over its own keys (the later ones zero),
/// then `P·V` (values `width` columns at a time) into the queries' rows of `out`.
#[cfg(target_arch = "x86_64")]
fn attend_panels(
    (kernel, width): (Kernel, usize),
    at: &AttentionRows,
    (q, kv): (&[f32], &[f32]),
    scores: &mut [f32],
    panel: &mut [f32],
    out: &mut [f32],
) {
    use crate::kernels::PanelProduct;
    let (n_head, hd) = at.heads;
    let (att, tokens) = (n_head * hd, at.tokens);
    let zero = [0.0f32; MAX_PANEL];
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
        let m = ib - ia;
        let keys = at.rows.row(ib - 1) % tokens + 1;
        let kv = &kv[context * tokens * 2 * att..];
        for head in 0..n_head {
            let off = head * hd;
            // scores[i][j] = q_i · k_j for j < keys.
            for k0 in (0..keys).step_by(width) {
                let nr = width.min(keys - k0);
                // Queries before key k0 see none of these keys (causal): skip their rows.
                let skip = (0..m)
                    .take_while(|&i| at.rows.row(ia + i) % tokens < k0)
                    .count();
                let p = &mut panel[..hd * width];
                let keys_at = &kv[k0 * 2 * att + off..];
                kernel.transpose_rows(keys_at, 2 * att, (nr, hd), width, p);
                let product = PanelProduct {
                    a: &q[(ia - i0 + skip) * att + off..],
                    lda: att,
                    m: m - skip,
                    k_len: hd,
                    panel: p,
                    bias: &zero,
                    nr,
                    stride: 0,
                };
                kernel.panel(&product, &mut scores[skip * tokens + k0..], tokens, false);
            }
            for i in 0..m {
                let pos = at.rows.row(ia + i) % tokens;
                let row = &mut scores[i * tokens..i * tokens + keys];
                kernel.softmax_row(row, pos, inv_scale);
            }
            // out_i = Σ_j p_ij · v_j, `width` value columns at a time, for the queries whose
            // keys end in one block of `width` together (each sums over the keys up to that block's end:
            // the later ones are zeros, which add nothing).
            for c0 in (0..hd).step_by(width) {
                let nr = width.min(hd - c0);
                let p = &mut panel[..keys * width];
                for (j, dst) in p.chunks_exact_mut(width).enumerate() {
                    let v = &kv[j * 2 * att + att + off + c0..][..nr];
                    dst[..nr].copy_from_slice(v);
                    dst[nr..].fill(0.0);
                }
                let mut g0 = 0;
                while g0 < m {
                    let end = (at.rows.row(ia + g0) % tokens / width + 1) * width;
                    let g1 = g0
                        + (g0..m)
                            .take_while(|&i| at.rows.row(ia + i) % tokens < end)
                            .count();
                    let product = PanelProduct {
                        a: &scores[g0 * tokens..],
                        lda: tokens,
                        m: g1 - g0,
                        k_len: end.min(keys),
                        panel: p,
                        bias: &zero,
                        nr,
                        stride: 0,
                    };
                    let first = at.rows.row(ia + g0) * at.hidden + off + c0;
                    let ldc = at.rows.step * at.hidden;
                    kernel.panel(&product, &mut out[first..], ldc, false);
                    g0 = g1;
                }
            }
        }
        ia = ib;
    }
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
        self.run(plan, None, (contexts, None), scratch, qscratch, actions)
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
        (contexts, mut carried): (&[Context<'_>], Option<&mut [Carried<'_>]>),
        scratch: &mut [f32],
        qscratch: &mut [i8],
        actions: &mut [f32],
    ) -> Result<(), Error> {
        let c = *self.config();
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
        if actions.len() != b * c.act_dim {
            return Err(Error::BadInput(
                "the action buffer must hold act_dim values per context",
            ));
        }
        let sizes = Sizes::of(self, plan);
        let (needed, got) = (sizes.total(), scratch.len());
        if got < needed {
            return Err(Error::ScratchTooSmall { needed, got });
        }
        let (needed, got) = (sizes.q8_codes(), qscratch.len());
        if got < needed {
            return Err(Error::ScratchTooSmall { needed, got });
        }
        let tokens = 3 * n - 1;
        if let Some(carried) = carried.as_deref() {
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
        let mut s = Scratch::split(&sizes, (plan.kernel, pack), scratch, qscratch);
        for (e, ctx) in contexts.iter().enumerate() {
            self.embed(ctx, e * tokens, &mut s)?;
        }
        let g = |g: Global| self.tensor(Slot::Global(g));
        let (w, bias) = (g(Global::EmbedLnWeight)?, g(Global::EmbedLnBias)?);
        let (wv, bv) = ln_params(plan.kernel, &w, &bias, s.exec.wbuf);
        let every = (0, 1, b * tokens);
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
            let carried = carried.as_deref_mut().filter(|_| layer == 0);
            self.block(
                layer as u16,
                (tokens, b),
                rows,
                (sizes.q_rows, carried),
                &mut s,
            )?;
        }
        self.head(tokens, b, &mut s, actions)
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

    /// The embeddings of one context's tokens into rows `base ..` of `s.x`: returns, states
    /// and actions interleaved (stride 3 rows between timesteps), plus the timestep embedding.
    fn embed(&self, ctx: &Context<'_>, base: usize, s: &mut Scratch<'_>) -> Result<(), Error> {
        let c = *self.config();
        let (h, sd, ad) = (c.hidden, c.state_dim, c.act_dim);
        let n = ctx.returns_to_go.len();
        let tokens = 3 * n - 1;
        let g = |g: Global| self.tensor(Slot::Global(g));
        for i in 0..n {
            for j in 0..sd {
                let (mean, std) = self.state_norm(j);
                s.xn[i * sd + j] = (ctx.states[i * sd + j] - mean) / std;
            }
        }
        // Token 3i is the return, 3i + 1 the state, 3i + 2 the action of step i.
        let project = |s: &mut Scratch<'_>, (w, b): (Global, Global), width, rows, token| {
            let input = Input {
                a: s.xn,
                lda: width,
                m: rows,
                quantized: false,
            };
            let dest = Dest::set(&mut s.x[(base + token) * h..], 3 * h);
            let weights = Weights::all(self, Slot::Global(w), Slot::Global(b))?;
            linear(&mut s.exec, input, weights, dest);
            Ok::<(), Error>(())
        };
        project(s, (Global::StateWeight, Global::StateBias), sd, n, 1)?;
        for i in 0..n {
            s.xn[i] = ctx.returns_to_go[i] / c.return_scale;
        }
        project(s, (Global::ReturnWeight, Global::ReturnBias), 1, n, 0)?;
        if n > 1 {
            for i in 0..n - 1 {
                for j in 0..ad {
                    let (offset, scale) = self.action_norm(j);
                    s.xn[i * ad + j] = (ctx.actions[i * ad + j] - offset) / scale;
                }
            }
            project(s, (Global::ActionWeight, Global::ActionBias), ad, n - 1, 2)?;
        }
        let mut temb = g(Global::TimestepEmbedding)?.decoder_with(s.exec.kernel);
        let x = &mut s.x[base * h..];
        for (i, &t) in ctx.timesteps.iter().enumerate() {
            let e = &mut s.q[..h];
            temb.decode(t as usize, 0, e);
            for r in 3 * i..(3 * i + 3).min(tokens) {
                for (x, e) in x[r * h..(r + 1) * h].iter_mut().zip(e.iter()) {
                    *x += e;
                }
            }
        }
        Ok(())
    }

    /// Final LayerNorm and the action head on each context's last state token.
    fn head(
        &self,
        tokens: usize,
        b: usize,
        s: &mut Scratch<'_>,
        actions: &mut [f32],
    ) -> Result<(), Error> {
        let c = *self.config();
        let (h, ad) = (c.hidden, c.act_dim);
        let g = |g: Global| self.tensor(Slot::Global(g));
        let (w, bias) = (g(Global::FinalLnWeight)?, g(Global::FinalLnBias)?);
        let (wv, bv) = ln_params(s.exec.kernel, &w, &bias, s.exec.wbuf);
        for e in 0..b {
            let last = e * tokens + tokens - 1;
            let (src, dst) = (
                &s.x[last * h..(last + 1) * h],
                &mut s.xn[e * h..(e + 1) * h],
            );
            s.exec.kernel.layer_norm(src, wv, bv, c.ln_eps, dst);
        }
        let head = Weights::all(
            self,
            Slot::Global(Global::PredictActionWeight),
            Slot::Global(Global::PredictActionBias),
        )?;
        let input = Input {
            a: s.xn,
            lda: h,
            m: b,
            quantized: false,
        };
        linear(&mut s.exec, input, head, Dest::set(s.q, ad));
        for (i, out) in actions.iter_mut().enumerate() {
            let y = if c.action_tanh {
                libm::tanhf(s.q[i])
            } else {
                s.q[i]
            };
            let (offset, scale) = self.action_norm(i % ad);
            *out = offset + scale * y;
        }
        if actions.iter().any(|a| !a.is_finite()) {
            // Finite weights and inputs can still overflow f32 (a return token of 1e38, say):
            // never hand a NaN to a servo. Each action is its neutral value instead.
            for (i, out) in actions.iter_mut().enumerate() {
                *out = self.action_norm(i % ad).0;
            }
            return Err(Error::Overflow);
        }
        Ok(())
    }

    /// One GPT-2 block over `b` stacked contexts of `tokens` rows each: keys and values for
    /// every row, the rest for the rows of `rows` (all of them, or each context's last row in
    /// the final block).
    fn block(
        &self,
        layer: u16,
        (tokens, b): (usize, usize),
        rows: RowSet,
        queries: (usize, Option<&mut [Carried<'_>]>),
        s: &mut Scratch<'_>,
    ) -> Result<(), Error> {
        self.attention(layer, (tokens, b), rows, queries, s)?;
        self.mlp(layer, rows, s)
    }

    /// `x += attention(ln_1(x))` for `rows`: keys and values of every row of the `b` contexts
    /// of `tokens` rows, then queries `q_rows` at a time; each chunk's output overwrites its
    /// own (already consumed) rows of `xn`. With `carried` projections (block 0), only the
    /// tokens they do not hold are normalised and projected, into them, and the keys, values
    /// and queries are read from them.
    fn attention(
        &self,
        layer: u16,
        (tokens, b): (usize, usize),
        rows: RowSet,
        (q_rows, mut carried): (usize, Option<&mut [Carried<'_>]>),
        s: &mut Scratch<'_>,
    ) -> Result<(), Error> {
        let c = self.config();
        let (h, hd) = (c.hidden, c.head_dim);
        let kernel = s.exec.kernel;
        let shape = self.layer(layer as usize);
        let att = shape.n_head * hd;
        let t = |p: Part| self.tensor(Slot::Layer(layer, p));
        let all = RowSet {
            first: 0,
            step: 1,
            count: b * tokens,
        };
        let (first, lda) = (rows.first * h, rows.step * h);
        let (ln_w, ln_b) = (t(Part::Ln1Weight)?, t(Part::Ln1Bias)?);
        let ln = ln_params(kernel, &ln_w, &ln_b, s.exec.wbuf);
        let slot = |p: Part| Slot::Layer(layer, p);
        let qkv = Weights::all(self, slot(Part::AttnWeight), slot(Part::AttnBias))?;
        let kv_weights = Weights {
            outputs: (att, 3 * att),
            ..qkv
        };
        let q_weights = Weights {
            outputs: (0, att),
            ..qkv
        };
        match carried.as_deref_mut() {
            Some(carried) => {
                let width = 3 * att;
                // Each context's new tokens: its last rows.
                let new = |e: usize, valid: usize| RowSet {
                    first: e * tokens + valid,
                    step: 1,
                    count: tokens - valid,
                };
                for (e, carried) in carried.iter().enumerate() {
                    layer_norm_rows(kernel, (s.x, s.xn), new(e, carried.valid), ln, c.ln_eps);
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
                        linear(&mut s.exec, input, kv_weights, dest);
                        // The same rows: their codes are made.
                        let input = Input {
                            quantized: true,
                            ..input
                        };
                        linear(
                            &mut s.exec,
                            input,
                            q_weights,
                            Dest::set(&mut qkv[valid * width..], width),
                        );
                    }
                    let kv = &mut s.kv[e * tokens * 2 * att..][..tokens * 2 * att];
                    for (dst, src) in kv.chunks_exact_mut(2 * att).zip(qkv.chunks_exact(width)) {
                        dst.copy_from_slice(&src[att..]);
                    }
                }
            }
            None => {
                layer_norm_rows(kernel, (s.x, s.xn), all, ln, c.ln_eps);
                let input = Input {
                    a: s.xn,
                    lda: h,
                    m: b * tokens,
                    quantized: false,
                };
                linear(&mut s.exec, input, kv_weights, Dest::set(s.kv, 2 * att));
            }
        }
        let mut i0 = 0;
        while i0 < rows.count {
            let i1 = (i0 + q_rows).min(rows.count);
            match carried.as_deref() {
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
                        lda,
                        m: i1 - i0,
                        // All rows at once: the keys' and values' input, codes already made.
                        quantized: rows.count == b * tokens && i0 == 0 && i1 == rows.count,
                    };
                    linear(&mut s.exec, input, q_weights, Dest::set(s.q, att));
                }
            }
            #[cfg(target_arch = "x86_64")]
            if let Some(width) = kernel.panel_width() {
                let geometry = AttentionRows {
                    rows,
                    chunk: (i0, i1),
                    tokens,
                    heads: (shape.n_head, hd),
                    hidden: h,
                };
                let (kernel, qkv) = ((kernel, width), (&*s.q, &*s.kv));
                attend_panels(kernel, &geometry, qkv, s.scores, s.exec.wbuf, s.xn);
                i0 = i1;
                continue;
            }
            for i in i0..i1 {
                let r = rows.row(i);
                let (context, pos) = (r / tokens, r % tokens);
                let kv = &s.kv[context * tokens * 2 * att..];
                for head in 0..shape.n_head {
                    let q = &s.q[(i - i0) * att + head * hd..][..hd];
                    let out = &mut s.xn[r * h + head * hd..][..hd];
                    let scores = &mut s.scores[..=pos];
                    kernel.attend(q, kv, (head * hd, att), scores, out);
                }
            }
            i0 = i1;
        }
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

    /// `x += act(ln_2(x) · Wfc) · Wproj` for `rows`, a chunk of neurons at a time.
    fn mlp(&self, layer: u16, rows: RowSet, s: &mut Scratch<'_>) -> Result<(), Error> {
        let c = self.config();
        let h = c.hidden;
        let t = |p: Part| self.tensor(Slot::Layer(layer, p));
        let (first, lda) = (rows.first * h, rows.step * h);
        let (ln_w, ln_b) = (t(Part::Ln2Weight)?, t(Part::Ln2Bias)?);
        let ln = ln_params(s.exec.kernel, &ln_w, &ln_b, s.exec.wbuf);
        layer_norm_rows(s.exec.kernel, (s.x, s.xn), rows, ln, c.ln_eps);
        let slot = |p: Part| Slot::Layer(layer, p);
        let fc_all = Weights::all(self, slot(Part::FcWeight), slot(Part::FcBias))?;
        let proj_all = Weights::all(self, slot(Part::MlpProjWeight), slot(Part::MlpProjBias))?;
        let mlp = self.layer(layer as usize).mlp;
        let chunk = self.max_mlp().min(2 * self.max_attention()).min(mlp);
        let mut n0 = 0;
        while n0 < mlp {
            let n1 = (n0 + chunk).min(mlp);
            let width = n1 - n0;
            let input = Input {
                a: &s.xn[first..],
                lda,
                m: rows.count,
                quantized: false,
            };
            let fc = Weights {
                outputs: (n0, n1),
                ..fc_all
            };
            linear(&mut s.exec, input, fc, Dest::set(s.kv, width));
            for v in s.kv[..rows.count * width].iter_mut() {
                *v = c.activation.apply(*v);
            }
            let proj = Weights {
                k0: n0,
                k_len: width,
                bias: proj_all.bias.filter(|_| n0 == 0),
                ..proj_all
            };
            let input = Input {
                a: s.kv,
                lda: width,
                m: rows.count,
                quantized: false,
            };
            linear(&mut s.exec, input, proj, Dest::add(&mut s.x[first..], lda));
            n0 = n1;
        }
        Ok(())
    }
}
