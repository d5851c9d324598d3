//! AVX2 + FMA kernels for x86-64: a 3-token × 4-output register block, eight lanes along the
//! reduction, fused multiply-adds.
//!
//! The only `unsafe` of the crate lives here: calling `#[target_feature]` functions (sound
//! because [`super::Kernel`] hands out the AVX2 kernel only after [`available`] said yes) and
//! unaligned loads through pointers whose ranges are checked before the loop.
#![allow(unsafe_code)]

use core::arch::x86_64::{
    __m128i, __m256, __m256i, _mm256_add_ps, _mm256_and_si256, _mm256_castps256_ps128,
    _mm256_cvtepi32_ps, _mm256_cvtph_ps, _mm256_extractf128_ps, _mm256_fmadd_ps, _mm256_loadu_ps,
    _mm256_loadu_si256, _mm256_madd_epi16, _mm256_maddubs_epi16, _mm256_mul_ps, _mm256_set1_epi16,
    _mm256_set1_epi32, _mm256_set1_ps, _mm256_setr_epi32, _mm256_setzero_ps, _mm256_sign_epi8,
    _mm256_srlv_epi32, _mm256_storeu_ps, _mm256_sub_ps, _mm_add_ps, _mm_add_ss, _mm_and_si128,
    _mm_cvtss_f32, _mm_loadu_si128, _mm_movehl_ps, _mm_set1_epi8, _mm_shuffle_ps, _mm_srli_epi16,
    _mm_storeu_si128, _mm_sub_epi8, _mm_unpackhi_epi8, _mm_unpacklo_epi8,
};

use super::NR;

/// Whether this CPU runs AVX2 and FMA.
pub(crate) fn available() -> bool {
    #[cfg(feature = "std")]
    {
        std::is_x86_feature_detected!("avx2")
            && std::is_x86_feature_detected!("fma")
            && std::is_x86_feature_detected!("f16c")
    }
    #[cfg(not(feature = "std"))]
    {
        cfg!(all(
            target_feature = "avx2",
            target_feature = "fma",
            target_feature = "f16c"
        ))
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

/// The portable LayerNorm compiled for AVX2 (the same operations, so the same values).
#[inline]
pub(crate) fn layer_norm(x: &[f32], w: &[f32], b: &[f32], eps: f32, out: &mut [f32]) {
    // SAFETY: as for `block`.
    unsafe { layer_norm_avx2(x, w, b, eps, out) }
}

#[target_feature(enable = "avx2,fma")]
fn layer_norm_avx2(x: &[f32], w: &[f32], b: &[f32], eps: f32, out: &mut [f32]) {
    super::portable::layer_norm(x, w, b, eps, out)
}

/// The portable attention compiled for AVX2, with this kernel's dot product.
#[inline]
pub(crate) fn attend(
    q: &[f32],
    kv: &[f32],
    head: (usize, usize),
    scores: &mut [f32],
    out: &mut [f32],
) {
    // SAFETY: as for `block`.
    unsafe { attend_avx2(q, kv, head, scores, out) }
}

#[target_feature(enable = "avx2,fma")]
fn attend_avx2(q: &[f32], kv: &[f32], head: (usize, usize), scores: &mut [f32], out: &mut [f32]) {
    // The closure inherits this function's target features, so it calls `dot_avx2` safely.
    super::portable::attend(q, kv, head, scores, out, |a, b| dot_avx2(a, b))
}

#[inline]
pub(crate) fn nibbles(bytes: &[u8], zero: f32, s: f32, out: &mut [f32]) {
    // SAFETY: as for `block`.
    unsafe { nibbles_avx2(bytes, zero, s, out) }
}

#[inline]
pub(crate) fn halves(bytes: &[u8], out: &mut [f32]) {
    // SAFETY: as for `block` (the kernel is selected only when F16C is present too).
    unsafe { halves_avx2(bytes, out) }
}

#[inline]
pub(crate) fn nibble_groups(
    bytes: &[u8],
    scales: &[u8],
    zeros: Option<&[u8]>,
    group: usize,
    out: &mut [f32],
) {
    // SAFETY: as for `block`.
    unsafe { nibble_groups_avx2(bytes, scales, zeros, group, out) }
}

#[inline]
pub(crate) fn codes(bits: u8, packed: &[u8], value: (f32, f32, f32), out: &mut [f32]) {
    // SAFETY: as for `block`.
    unsafe { codes_avx2(bits, packed, value, out) }
}

#[inline]
pub(crate) fn code_groups(groups: &super::CodeGroups<'_>, out: &mut [f32]) {
    // SAFETY: as for `block`.
    unsafe { code_groups_avx2(groups, out) }
}

#[target_feature(enable = "avx2,fma,f16c")]
fn code_groups_avx2(groups: &super::CodeGroups<'_>, out: &mut [f32]) {
    super::portable::code_groups(groups, out)
}

/// The portable code decoder compiled for AVX2 (variable shifts on whole vectors).
#[target_feature(enable = "avx2,fma")]
fn codes_avx2(bits: u8, packed: &[u8], value: (f32, f32, f32), out: &mut [f32]) {
    super::portable::codes(bits, packed, value, out)
}

#[target_feature(enable = "avx2,fma,f16c")]
fn nibble_groups_avx2(
    bytes: &[u8],
    scales: &[u8],
    zeros: Option<&[u8]>,
    group: usize,
    out: &mut [f32],
) {
    super::portable::for_each_group(bytes, scales, zeros, group, out, |b, z, s, o| {
        nibbles_avx2(b, z, s, o)
    });
}

/// Stores eight f32 into `s[at..at + 8]`.
///
/// # Safety
/// `at + 8 <= s.len()`.
#[inline(always)]
unsafe fn store(s: &mut [f32], at: usize, v: __m256) {
    debug_assert!(at + 8 <= s.len());
    // SAFETY: the caller keeps `at + 8 <= s.len()`; storeu has no alignment requirement.
    unsafe { _mm256_storeu_ps(s.as_mut_ptr().add(at), v) }
}

#[target_feature(enable = "avx2,fma")]
#[inline]
fn nibbles_avx2(bytes: &[u8], zero: f32, s: f32, out: &mut [f32]) {
    let shifts = _mm256_setr_epi32(0, 4, 8, 12, 16, 20, 24, 28);
    let mask = _mm256_set1_epi32(0x0f);
    let (vz, vs) = (_mm256_set1_ps(zero), _mm256_set1_ps(s));
    let n8 = out.len() / 8;
    for i in 0..n8 {
        let b = &bytes[4 * i..4 * i + 4];
        let word = i32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        let codes = _mm256_and_si256(_mm256_srlv_epi32(_mm256_set1_epi32(word), shifts), mask);
        let v = _mm256_mul_ps(_mm256_sub_ps(_mm256_cvtepi32_ps(codes), vz), vs);
        // SAFETY: 8·i + 8 <= 8·n8 <= out.len().
        unsafe { store(out, 8 * i, v) };
    }
    for j in 8 * n8..out.len() {
        let code = (bytes[j / 2] >> (4 * (j % 2))) & 0x0f;
        out[j] = (code as f32 - zero) * s;
    }
}

#[target_feature(enable = "avx2,fma,f16c")]
fn halves_avx2(bytes: &[u8], out: &mut [f32]) {
    let n8 = out.len() / 8;
    for i in 0..n8 {
        let src = &bytes[16 * i..16 * i + 16];
        // SAFETY: `src` is exactly 16 bytes; loadu has no alignment requirement.
        let h = unsafe { _mm_loadu_si128(src.as_ptr() as *const __m128i) };
        // SAFETY: 8·i + 8 <= out.len().
        unsafe { store(out, 8 * i, _mm256_cvtph_ps(h)) };
    }
    for j in 8 * n8..out.len() {
        out[j] = crate::f16::f16_to_f32(u16::from_le_bytes([bytes[2 * j], bytes[2 * j + 1]]));
    }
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
    // Two independent chains (even and odd groups of 8), so the adds overlap.
    let mut acc = [_mm256_setzero_ps(); 2];
    let mut k = 0;
    while k < n8 {
        // SAFETY: k + 8 <= n8 <= len of both.
        let (x, y) = unsafe { (load(a, k), load(b, k)) };
        let h = (k / 8) % 2;
        acc[h] = _mm256_fmadd_ps(x, y, acc[h]);
        k += 8;
    }
    let mut s = hsum(_mm256_add_ps(acc[0], acc[1]));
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
    // Missing rows of a short last block repeat the last real one; their sums are not stored.
    let ws: [&[f32]; NR] = core::array::from_fn(|j| {
        let j = j.min(nr.saturating_sub(1));
        &w[j * k_len..(j + 1) * k_len]
    });
    let out = Out {
        bias,
        nr,
        ldc,
        accumulate,
    };
    let mut i = 0;
    while i + 3 <= m {
        micro::<3>(a, lda, i, k_len, &ws, c, &out);
        i += 3;
    }
    match m - i {
        2 => micro::<2>(a, lda, i, k_len, &ws, c, &out),
        1 => micro::<1>(a, lda, i, k_len, &ws, c, &out),
        _ => {}
    }
}

/// Where a micro-kernel's sums go.
struct Out<'b> {
    bias: &'b [f32; NR],
    nr: usize,
    ldc: usize,
    accumulate: bool,
}

/// Rows `i .. i + MR` of `a` times the `NR` rows `ws`, into `c`.
#[target_feature(enable = "avx2,fma")]
fn micro<const MR: usize>(
    a: &[f32],
    lda: usize,
    i: usize,
    k_len: usize,
    ws: &[&[f32]; NR],
    c: &mut [f32],
    out: &Out<'_>,
) {
    let k8 = k_len & !7;
    let rows: [&[f32]; MR] = core::array::from_fn(|r| &a[(i + r) * lda..(i + r) * lda + k_len]);
    let mut acc = [[_mm256_setzero_ps(); NR]; MR];
    let mut k = 0;
    while k < k8 {
        // SAFETY: every slice above is exactly k_len long and k + 8 <= k8 <= k_len.
        let x: [__m256; MR] = core::array::from_fn(|r| unsafe { load(rows[r], k) });
        for j in 0..NR {
            // SAFETY: as above.
            let y = unsafe { load(ws[j], k) };
            for r in 0..MR {
                acc[r][j] = _mm256_fmadd_ps(x[r], y, acc[r][j]);
            }
        }
        k += 8;
    }
    for r in 0..MR {
        for j in 0..out.nr {
            let mut s = hsum(acc[r][j]);
            for kk in k8..k_len {
                s += rows[r][kk] * ws[j][kk];
            }
            let v = s + out.bias[j];
            let o = &mut c[(i + r) * out.ldc + j];
            *o = if out.accumulate { *o + v } else { v };
        }
    }
}

#[inline]
pub(crate) fn quantize_q8(x: &[f32], codes: &mut [i8], scales: &mut [f32]) {
    // SAFETY: as for `block`.
    unsafe { quantize_q8_avx2(x, codes, scales) }
}

/// The portable quantizer compiled for AVX2: the same operations, vectorised.
#[target_feature(enable = "avx2,fma")]
fn quantize_q8_avx2(x: &[f32], codes: &mut [i8], scales: &mut [f32]) {
    super::portable::quantize_q8(x, codes, scales)
}

#[inline]
pub(crate) fn nibbles_i8(bytes: &[u8], zero: i8, out: &mut [i8]) {
    // SAFETY: as for `block`.
    unsafe { nibbles_i8_avx2(bytes, zero, out) }
}

#[target_feature(enable = "avx2,fma")]
fn nibbles_i8_avx2(bytes: &[u8], zero: i8, out: &mut [i8]) {
    let mask = _mm_set1_epi8(0x0f);
    let z = _mm_set1_epi8(zero);
    let n16 = out.len() / 32;
    for i in 0..n16 {
        let src = &bytes[16 * i..16 * i + 16];
        let dst = &mut out[32 * i..32 * i + 32];
        // SAFETY: `src` is 16 bytes and `dst` 32; unaligned loads and stores.
        unsafe {
            let b = _mm_loadu_si128(src.as_ptr() as *const __m128i);
            let lo = _mm_and_si128(b, mask);
            let hi = _mm_and_si128(_mm_srli_epi16::<4>(b), mask);
            let first = _mm_sub_epi8(_mm_unpacklo_epi8(lo, hi), z);
            let second = _mm_sub_epi8(_mm_unpackhi_epi8(lo, hi), z);
            _mm_storeu_si128(dst.as_mut_ptr() as *mut __m128i, first);
            _mm_storeu_si128(dst.as_mut_ptr().add(16) as *mut __m128i, second);
        }
    }
    for j in 32 * n16..out.len() {
        out[j] = ((bytes[j / 2] >> (4 * (j % 2))) & 0x0f) as i8 - zero;
    }
}

#[allow(clippy::too_many_arguments)]
#[inline]
pub(crate) fn block_q8(
    qa: &[i8],
    da: &[f32],
    m: usize,
    k_len: usize,
    qw: &[i8],
    dw: &[f32],
    nr: usize,
    bias: &[f32; NR],
    c: &mut [f32],
    ldc: usize,
    accumulate: bool,
) {
    let out = Out {
        bias,
        nr,
        ldc,
        accumulate,
    };
    let mut i = 0;
    while i + 2 <= m {
        // SAFETY: as for `block`.
        unsafe { micro_q8::<2>(qa, da, i, k_len, qw, dw, c, &out) };
        i += 2;
    }
    if i < m {
        // SAFETY: as for `block`.
        unsafe { micro_q8::<1>(qa, da, i, k_len, qw, dw, c, &out) };
    }
}

/// Loads 32 i8 from `s[at..at + 32]`.
///
/// # Safety
/// `at + 32 <= s.len()`.
#[inline(always)]
unsafe fn load_i8(s: &[i8], at: usize) -> __m256i {
    debug_assert!(at + 32 <= s.len());
    // SAFETY: the caller keeps `at + 32 <= s.len()`; unaligned load.
    unsafe { _mm256_loadu_si256(s.as_ptr().add(at) as *const __m256i) }
}

/// Rows `i .. i + MR` of the int8 activations times `NR` int8 weight rows.
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
fn micro_q8<const MR: usize>(
    qa: &[i8],
    da: &[f32],
    i: usize,
    k_len: usize,
    qw: &[i8],
    dw: &[f32],
    c: &mut [f32],
    out: &Out<'_>,
) {
    let nb = k_len / 32;
    let ones = _mm256_set1_epi16(1);
    let rows: [&[i8]; MR] = core::array::from_fn(|r| &qa[(i + r) * k_len..(i + r + 1) * k_len]);
    let ws: [&[i8]; NR] = core::array::from_fn(|j| {
        let j = j.min(out.nr.saturating_sub(1));
        &qw[j * k_len..(j + 1) * k_len]
    });
    let mut acc = [[_mm256_setzero_ps(); NR]; MR];
    for b in 0..nb {
        // SAFETY: every slice is k_len long and 32·b + 32 <= k_len.
        let w: [__m256i; NR] = core::array::from_fn(|j| unsafe { load_i8(ws[j], 32 * b) });
        let aw: [__m256i; NR] = core::array::from_fn(|j| _mm256_sign_epi8(w[j], w[j]));
        for r in 0..MR {
            // SAFETY: as above.
            let a = unsafe { load_i8(rows[r], 32 * b) };
            let d = da[(i + r) * nb + b];
            for j in 0..NR {
                let jj = j.min(out.nr.saturating_sub(1));
                // |w| · (a signed by w) = w · a, in pairs summed to i16, then to i32.
                let p = _mm256_maddubs_epi16(aw[j], _mm256_sign_epi8(a, w[j]));
                let p = _mm256_cvtepi32_ps(_mm256_madd_epi16(p, ones));
                acc[r][j] = _mm256_fmadd_ps(p, _mm256_set1_ps(d * dw[jj * nb + b]), acc[r][j]);
            }
        }
    }
    for r in 0..MR {
        for j in 0..out.nr {
            let v = hsum(acc[r][j]) + out.bias[j];
            let o = &mut c[(i + r) * out.ldc + j];
            *o = if out.accumulate { *o + v } else { v };
        }
    }
}

#[inline]
pub(crate) fn peak_probe(rounds: u64) -> f32 {
    // SAFETY: as for `block`.
    unsafe { peak_probe_avx2(rounds) }
}

#[target_feature(enable = "avx2,fma")]
fn peak_probe_avx2(rounds: u64) -> f32 {
    let mut acc = [_mm256_set1_ps(1.0); 12];
    let (b, c) = (_mm256_set1_ps(0.999_999), _mm256_set1_ps(1e-7));
    for _ in 0..rounds {
        for a in acc.iter_mut() {
            *a = _mm256_fmadd_ps(*a, b, c);
        }
    }
    acc.iter().map(|a| hsum(*a)).sum()
}
