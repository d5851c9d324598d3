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

pub(super) use crate::kernels::RowSet;
