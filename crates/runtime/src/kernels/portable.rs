//! Plain-Rust kernels: eight independent partial sums per dot product, which compilers turn
//! into SIMD on any target (SSE2, NEON, ...), then a fixed pairwise reduction, so the result
//! is the same on every target.

use super::NR;

const LANES: usize = 8;

/// Dot product with eight partial sums, reduced pairwise.
#[inline]
pub(crate) fn dot(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f32; LANES];
    let mut ca = a.chunks_exact(LANES);
    let mut cb = b.chunks_exact(LANES);
    for (x, y) in (&mut ca).zip(&mut cb) {
        for l in 0..LANES {
            acc[l] += x[l] * y[l];
        }
    }
    let mut tail = 0.0f32;
    for (x, y) in ca.remainder().iter().zip(cb.remainder()) {
        tail += x * y;
    }
    let s4 = [
        acc[0] + acc[4],
        acc[1] + acc[5],
        acc[2] + acc[6],
        acc[3] + acc[7],
    ];
    (s4[0] + s4[2]) + (s4[1] + s4[3]) + tail
}

#[allow(clippy::too_many_arguments)]
pub(crate) fn block(
    a: &[f32],
    lda: usize,
    m: usize,
    k_len: usize,
    w: &[f32],
    nr: usize,
    bias: &[f32; NR],
    c: &mut [f32],
    ldc: usize,
    accumulate: bool,
) {
    for i in 0..m {
        let row = &a[i * lda..i * lda + k_len];
        for j in 0..nr {
            let v = dot(row, &w[j * k_len..(j + 1) * k_len]) + bias[j];
            let out = &mut c[i * ldc + j];
            *out = if accumulate { *out + v } else { v };
        }
    }
}
