//! NEON kernels for aarch64 (Raspberry Pi 3/4/5, Apple silicon): the AVX2 kernel's 3-token ×
//! 4-output register block, each sum in two `float32x4_t` (eight lanes), fused multiply-adds.
//!
//! On aarch64 this compiles against `core::arch::aarch64`. Elsewhere it is compiled for the
//! tests only, against `neon_model.rs`: the same six intrinsics written in scalar Rust with
//! the instructions' exact semantics (fused `vfmaq_f32`, pairwise `vaddvq_f32`), so the
//! kernel's logic is tested against the portable one on every machine.
#![allow(unsafe_code)]

#[cfg(target_arch = "aarch64")]
use core::arch::aarch64::{float32x4_t, vaddq_f32, vaddvq_f32, vdupq_n_f32, vfmaq_f32, vld1q_f32};

#[cfg(not(target_arch = "aarch64"))]
use super::neon_model::{float32x4_t, vaddq_f32, vaddvq_f32, vdupq_n_f32, vfmaq_f32, vld1q_f32};

use super::{Out, Rows, WeightRows, NR};

/// Four f32 from `s[at..at + 4]` (bounds-checked by the slice).
#[inline(always)]
fn load(s: &[f32], at: usize) -> float32x4_t {
    let four = &s[at..at + 4];
    // SAFETY: `four` is exactly four f32; vld1q_f32 has no alignment requirement.
    #[allow(unused_unsafe)]
    unsafe {
        vld1q_f32(four.as_ptr())
    }
}

/// `acc + a · b`, fused.
#[inline(always)]
fn fma(acc: float32x4_t, a: float32x4_t, b: float32x4_t) -> float32x4_t {
    // SAFETY: NEON is part of every aarch64 target this module is built for.
    #[allow(unused_unsafe)]
    unsafe {
        vfmaq_f32(acc, a, b)
    }
}

#[inline(always)]
fn zero() -> float32x4_t {
    // SAFETY: as for `fma`.
    #[allow(unused_unsafe)]
    unsafe {
        vdupq_n_f32(0.0)
    }
}

/// Sum of the eight lanes of `(lo, hi)`.
#[inline(always)]
fn hsum(lo: float32x4_t, hi: float32x4_t) -> f32 {
    // SAFETY: as for `fma`.
    #[allow(unused_unsafe)]
    unsafe {
        vaddvq_f32(vaddq_f32(lo, hi))
    }
}

pub(crate) fn dot(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let n8 = n & !7;
    let (mut lo, mut hi) = (zero(), zero());
    let mut k = 0;
    while k < n8 {
        lo = fma(lo, load(a, k), load(b, k));
        hi = fma(hi, load(a, k + 4), load(b, k + 4));
        k += 8;
    }
    let mut s = hsum(lo, hi);
    for i in n8..n {
        s += a[i] * b[i];
    }
    s
}

pub(crate) fn block(rows: Rows<'_>, weights: WeightRows<'_>, mut out: Out<'_>) {
    let WeightRows { w, nr, .. } = weights;
    let k_len = rows.k_len;
    let ws: [&[f32]; NR] = core::array::from_fn(|j| {
        let j = j.min(nr.saturating_sub(1));
        &w[j * k_len..(j + 1) * k_len]
    });
    let mut i = 0;
    while i + 3 <= rows.m {
        micro::<3>(&rows, i, &ws, &weights, &mut out);
        i += 3;
    }
    match rows.m - i {
        2 => micro::<2>(&rows, i, &ws, &weights, &mut out),
        1 => micro::<1>(&rows, i, &ws, &weights, &mut out),
        _ => {}
    }
}

/// Rows `i..i + MR` of the product, against the weight rows `ws`.
#[inline(always)]
fn micro<const MR: usize>(
    rows: &Rows<'_>,
    i: usize,
    ws: &[&[f32]; NR],
    weights: &WeightRows<'_>,
    out: &mut Out<'_>,
) {
    let Rows { a, lda, k_len, .. } = *rows;
    let WeightRows { nr, bias, .. } = *weights;
    let k8 = k_len & !7;
    let rows: [&[f32]; MR] = core::array::from_fn(|r| &a[(i + r) * lda..(i + r) * lda + k_len]);
    let mut acc = [[(zero(), zero()); NR]; MR];
    let mut k = 0;
    while k < k8 {
        let x: [(float32x4_t, float32x4_t); MR] =
            core::array::from_fn(|r| (load(rows[r], k), load(rows[r], k + 4)));
        for j in 0..NR {
            let y = (load(ws[j], k), load(ws[j], k + 4));
            for r in 0..MR {
                acc[r][j].0 = fma(acc[r][j].0, x[r].0, y.0);
                acc[r][j].1 = fma(acc[r][j].1, x[r].1, y.1);
            }
        }
        k += 8;
    }
    for r in 0..MR {
        for j in 0..nr {
            let mut s = hsum(acc[r][j].0, acc[r][j].1);
            for kk in k8..k_len {
                s += rows[r][kk] * ws[j][kk];
            }
            out.put(i + r, j, s + bias[j]);
        }
    }
}
