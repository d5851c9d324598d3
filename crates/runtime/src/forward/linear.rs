//! Matrix products: a linear layer's outputs for stacked input rows, on a row kernel, on f32
//! panels, or on int8 panels, with the weights decoded here or packed ahead.

#[cfg(all(feature = "alloc", target_arch = "x86_64"))]
use super::scratch::packed;
use super::scratch::Exec;
#[cfg(target_arch = "x86_64")]
use super::scratch::{packed_values, PackRef, Q8Buffers};
use crate::kernels::{Kernel, Out, Rows, RowsQ8, WeightRows, WeightRowsQ8, MAX_PANEL, NR};
use crate::model::Model;
use crate::names::Slot;
use crate::tensor::Tensor;
use crate::Error;

/// The activations a product reads: `m` rows, row `i` at `a[i·lda ..]`.
#[derive(Clone, Copy)]
pub(super) struct Input<'a> {
    pub(super) a: &'a [f32],
    pub(super) lda: usize,
    pub(super) m: usize,
    /// The previous product read the same rows, unchanged, as its whole input: in the int8
    /// mode their codes are still in the buffers and are not quantized again.
    pub(super) quantized: bool,
}

/// The part of a weight tensor a product uses: output rows `outputs.0 .. outputs.1`,
/// columns `k0 .. k0 + k_len`, and the bias of those outputs.
#[derive(Clone, Copy)]
pub(super) struct Weights<'t> {
    /// Where `w` sits in the table (to find its packed form).
    #[cfg_attr(not(all(feature = "alloc", target_arch = "x86_64")), allow(dead_code))]
    pub(super) slot: Slot,
    pub(super) w: Tensor<'t>,
    pub(super) k0: usize,
    pub(super) k_len: usize,
    pub(super) outputs: (usize, usize),
    pub(super) bias: Option<Tensor<'t>>,
    /// Where the bias sits in the table (to find its packed values).
    #[cfg_attr(not(all(feature = "alloc", target_arch = "x86_64")), allow(dead_code))]
    pub(super) bias_slot: Slot,
}

impl<'t> Weights<'t> {
    /// All of the weight in slot `w` (every output, every column) with the bias in `b`.
    pub(super) fn all(model: &Model<'t>, w: Slot, b: Slot) -> Result<Weights<'t>, Error> {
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
pub(super) struct Dest<'c> {
    pub(super) c: &'c mut [f32],
    pub(super) ldc: usize,
    pub(super) accumulate: bool,
}

impl<'c> Dest<'c> {
    pub(super) fn set(c: &'c mut [f32], ldc: usize) -> Dest<'c> {
        Dest {
            c,
            ldc,
            accumulate: false,
        }
    }

    pub(super) fn add(c: &'c mut [f32], ldc: usize) -> Dest<'c> {
        Dest {
            c,
            ldc,
            accumulate: true,
        }
    }
}

/// Whether a product runs in the int8 mode, and on int8 panels: where it does, the input
/// rows are quantized into the buffers (unless the previous product left their codes there).
fn quantize_input(exec: &mut Exec<'_>, input: Input<'_>, weights: &Weights<'_>) -> (bool, bool) {
    let kernel = exec.kernel;
    let Input {
        a,
        lda,
        m,
        quantized,
    } = input;
    let (w, k0, k_len) = (weights.w, weights.k0, weights.k_len);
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
    (int8, panels_q8)
}

/// `dest[i][n − n0] (+)= bias[n] + Σₖ a[i][k] · W[n][k0 + k]` for the input's rows and the
/// weights' outputs: NR weight rows decoded at a time, each multiplied with every input row.
pub(super) fn linear(exec: &mut Exec<'_>, input: Input<'_>, weights: Weights<'_>, dest: Dest<'_>) {
    let kernel = exec.kernel;
    let Input { a, lda, m, .. } = input;
    let Weights {
        w,
        k0,
        k_len,
        outputs: (n0, _),
        ..
    } = weights;
    let (int8, panels_q8) = quantize_input(exec, input, &weights);
    // Only x86's kernels have int8 panels.
    #[cfg(not(target_arch = "x86_64"))]
    let _ = panels_q8;
    let (ldc, accumulate) = (dest.ldc, dest.accumulate);
    #[cfg(target_arch = "x86_64")]
    if let Some(width) = kernel.panel_width() {
        if !int8 {
            linear_panels(exec, width, input, weights, dest);
            return;
        }
        if let (true, Some(q)) = (panels_q8, exec.q8.as_mut()) {
            let on = PanelKernel {
                kernel,
                width,
                pack: exec.pack,
            };
            linear_q8_panels(on, q, input.m, weights, dest);
            return;
        }
    }
    let mut q8 = if int8 { exec.q8.as_mut() } else { None };
    let mut wd = w.decoder_with(kernel);
    let wbuf = &mut *exec.wbuf;
    weights.blocks::<NR>(kernel, |n, nr, bias| {
        let out = Out {
            c: &mut dest.c[n - n0..],
            ldc,
            accumulate,
        };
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
            let rows = RowsQ8 { qa, da, m, k_len };
            let weights = WeightRowsQ8 { qw, dw, nr, bias };
            kernel.block_q8(rows, weights, out);
        } else {
            for j in 0..nr {
                wd.decode(n + j, k0, &mut wbuf[j * k_len..(j + 1) * k_len]);
            }
            let wrows = &wbuf[..nr * k_len];
            let rows = Rows { a, lda, m, k_len };
            let weights = WeightRows { w: wrows, nr, bias };
            kernel.block(rows, weights, out);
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
    use crate::packed::{fill_f32_panel, Block};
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
    if let Some((cols, panels)) = packed(exec.pack, weights.slot).and_then(|p| p.f32_panels()) {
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
        let block = Block { n, nr, k0, k_len };
        fill_f32_panel(&mut wd, width, block, rows, panel);
        product((panel, 0), nr, bias, &mut dest, n);
    });
}

/// A panel kernel, its panels' width, and the model's packed weights (where packed).
#[cfg(target_arch = "x86_64")]
struct PanelKernel<'p> {
    kernel: Kernel,
    width: usize,
    pack: PackRef<'p>,
}

/// [`linear`] in the int8 mode on a kernel with int8 panels: the activations are already
/// quantized in `q`; `width` weight rows at a time as i8 codes laid out for the kernel's
/// integer products, with their per-32 scales and sums, packed or decoded here (as
/// [`linear_panels`]).
#[cfg(target_arch = "x86_64")]
fn linear_q8_panels(
    on: PanelKernel<'_>,
    q: &mut Q8Buffers<'_>,
    m: usize,
    weights: Weights<'_>,
    dest: Dest<'_>,
) {
    use crate::kernels::PanelQ8;
    use crate::packed::{fill_q8_panel, Block, Q8Panel};
    let PanelKernel {
        kernel,
        width,
        pack,
    } = on;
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
    if let Some(crate::packed::Q8Panels {
        cols,
        panels,
        dw,
        wsum128,
    }) = packed(pack, weights.slot).and_then(|p| p.q8_panels())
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
        let out = Q8Panel {
            panel: &mut *panel,
            dw: &mut *dw,
            wsum128: &mut *wsum128,
            row: &mut *row,
            row_scales: &mut *rest,
        };
        let block = Block { n, nr, k0, k_len };
        fill_q8_panel((kernel, width), &w, block, out);
        product((panel, dw, wsum128), nr, bias, &mut dest, n);
    });
}
