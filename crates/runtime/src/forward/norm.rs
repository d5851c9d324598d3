//! LayerNorm over sets of token rows.

use crate::kernels::Kernel;
use crate::tensor::Tensor;

/// Decodes a LayerNorm's weight and bias (`[1, n]` each) into `buf` (≥ 2n values).
pub(super) fn ln_params<'b>(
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
pub(super) struct RowSet {
    pub(super) first: usize,
    pub(super) step: usize,
    pub(super) count: usize,
}

impl RowSet {
    pub(super) fn row(&self, i: usize) -> usize {
        self.first + i * self.step
    }
}

/// LayerNorm of the rows `rows` of `x` (width `h`) into the same rows of `out`.
pub(super) fn layer_norm_rows(
    kernel: Kernel,
    (x, out): (&mut [f32], &mut [f32]),
    rows: RowSet,
    ln: (&[f32], &[f32]),
    eps: f32,
) {
    let set = (rows.first, rows.step, rows.count);
    kernel.layer_norm_rows(x, Some(out), set, ln, eps);
}
