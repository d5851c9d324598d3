//! AVX2 + FMA kernels for x86-64: a 3-token × 4-output register block, eight lanes along the
//! reduction, fused multiply-adds.
//!
//! The only `unsafe` of the crate lives here: calling `#[target_feature]` functions (sound
//! because [`super::Kernel`] hands out the AVX2 kernel only after [`available`] said yes) and
//! unaligned loads through pointers whose ranges are checked before the loop.
#![allow(unsafe_code)]

use core::arch::x86_64::{
    __m256, _mm256_castps256_ps128, _mm256_extractf128_ps, _mm256_fmadd_ps, _mm256_loadu_ps,
    _mm256_setzero_ps, _mm_add_ps, _mm_add_ss, _mm_cvtss_f32, _mm_movehl_ps, _mm_shuffle_ps,
};

use super::NR;

/// Whether this CPU runs AVX2 and FMA.
pub(crate) fn available() -> bool {
    #[cfg(feature = "std")]
    {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
    }
    #[cfg(not(feature = "std"))]
    {
        cfg!(all(target_feature = "avx2", target_feature = "fma"))
    }
}

#[allow(clippy::too_many_arguments)]
#[inline]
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
    // SAFETY: the AVX2 kernel is only selected after `available()` confirmed AVX2 and FMA.
    unsafe { block_avx2(a, lda, m, k_len, w, nr, bias, c, ldc, accumulate) }
}

#[inline]
pub(crate) fn dot(a: &[f32], b: &[f32]) -> f32 {
    // SAFETY: as for `block`.
    unsafe { dot_avx2(a, b) }
}

#[target_feature(enable = "avx2,fma")]
fn hsum(v: __m256) -> f32 {
    let s = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps::<1>(v));
    let s = _mm_add_ps(s, _mm_movehl_ps(s, s));
    _mm_cvtss_f32(_mm_add_ss(s, _mm_shuffle_ps::<1>(s, s)))
}

/// Loads eight f32 from `s[at..at + 8]`.
///
/// # Safety
/// `at + 8 <= s.len()`.
#[inline(always)]
unsafe fn load(s: &[f32], at: usize) -> __m256 {
    debug_assert!(at + 8 <= s.len());
    // SAFETY: the caller keeps `at + 8 <= s.len()`; loadu has no alignment requirement.
    unsafe { _mm256_loadu_ps(s.as_ptr().add(at)) }
}

#[target_feature(enable = "avx2,fma")]
fn dot_avx2(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let n8 = n & !7;
    let mut acc = _mm256_setzero_ps();
    let mut k = 0;
    while k < n8 {
        // SAFETY: k + 8 <= n8 <= len of both.
        let (x, y) = unsafe { (load(a, k), load(b, k)) };
        acc = _mm256_fmadd_ps(x, y, acc);
        k += 8;
    }
    let mut s = hsum(acc);
    for i in n8..n {
        s += a[i] * b[i];
    }
    s
}

#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
fn block_avx2(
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
    const MR: usize = 3;
    let k8 = k_len & !7;
    let ws: [&[f32]; NR] = core::array::from_fn(|j| {
        let j = j.min(nr.saturating_sub(1));
        &w[j * k_len..(j + 1) * k_len]
    });
    let mut i = 0;
    if nr == NR {
        while i + MR <= m {
            let rows: [&[f32]; MR] =
                core::array::from_fn(|r| &a[(i + r) * lda..(i + r) * lda + k_len]);
            let mut acc = [[_mm256_setzero_ps(); NR]; MR];
            let mut k = 0;
            while k < k8 {
                // SAFETY: every slice above is exactly k_len long and k + 8 <= k8 <= k_len.
                let x: [__m256; MR] = core::array::from_fn(|r| unsafe { load(rows[r], k) });
                let y: [__m256; NR] = core::array::from_fn(|j| unsafe { load(ws[j], k) });
                for r in 0..MR {
                    for j in 0..NR {
                        acc[r][j] = _mm256_fmadd_ps(x[r], y[j], acc[r][j]);
                    }
                }
                k += 8;
            }
            for r in 0..MR {
                for j in 0..NR {
                    let mut s = hsum(acc[r][j]);
                    for kk in k8..k_len {
                        s += rows[r][kk] * ws[j][kk];
                    }
                    let v = s + bias[j];
                    let out = &mut c[(i + r) * ldc + j];
                    *out = if accumulate { *out + v } else { v };
                }
            }
            i += MR;
        }
    }
    for i in i..m {
        let row = &a[i * lda..i * lda + k_len];
        for j in 0..nr {
            let v = dot_avx2(row, ws[j]) + bias[j];
            let out = &mut c[i * ldc + j];
            *out = if accumulate { *out + v } else { v };
        }
    }
}
