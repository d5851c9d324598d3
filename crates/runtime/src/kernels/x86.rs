//! AVX2 + FMA kernels for x86-64: f32 panels of 16 output channels (each input broadcast
//! against a panel row, fused multiply-adds along the reduction), int8 panels (`vpmaddubsw`,
//! or `vpdpbusd` with AVX-VNNI), and the decoders, quantizer and LayerNorm the forward pass
//! runs around them.
//!
//! The only `unsafe` of the crate lives here: calling `#[target_feature]` functions (sound
//! because [`super::Kernel`] hands out the AVX2 kernel only after [`available`] said yes) and
//! unaligned loads through pointers whose ranges are checked before the loop.
#![allow(unsafe_code)]

use core::arch::x86_64::{
    __m128i, __m256, __m256i, _mm256_add_epi16, _mm256_add_epi32, _mm256_add_ps, _mm256_and_si256,
    _mm256_andnot_ps, _mm256_castps256_ps128, _mm256_cvtepi32_ps, _mm256_cvtph_ps,
    _mm256_cvtps_epi32, _mm256_dpbusd_avx_epi32, _mm256_extractf128_ps, _mm256_fmadd_ps,
    _mm256_loadu_ps, _mm256_loadu_si256, _mm256_madd_epi16, _mm256_maddubs_epi16, _mm256_max_ps,
    _mm256_mul_ps, _mm256_packs_epi32, _mm256_packus_epi16, _mm256_permute2f128_ps,
    _mm256_permutevar8x32_epi32, _mm256_set1_epi16, _mm256_set1_epi32, _mm256_set1_ps,
    _mm256_setr_epi32, _mm256_setzero_ps, _mm256_setzero_si256, _mm256_shuffle_ps,
    _mm256_srlv_epi32, _mm256_storeu_ps, _mm256_storeu_si256, _mm256_sub_ps, _mm256_unpackhi_ps,
    _mm256_unpacklo_ps, _mm_add_ps, _mm_add_ss, _mm_and_si128, _mm_cvtss_f32, _mm_loadu_si128,
    _mm_max_ps, _mm_max_ss, _mm_movehl_ps, _mm_set1_epi8, _mm_set_ss, _mm_shuffle_ps, _mm_sqrt_ss,
    _mm_srli_epi16, _mm_storeu_si128, _mm_sub_epi8, _mm_unpackhi_epi8, _mm_unpacklo_epi8,
};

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

/// Output channels of an AVX2 panel: two 8-lane vectors.
pub(crate) const PANEL: usize = 16;

/// One panel product of [`PANEL`] lanes (see [`super::PanelProduct`]): each input value
/// broadcast against a panel row, each output one fused multiply-add chain in order along k.
pub(crate) fn panel(p: &super::PanelProduct<'_>, c: &mut [f32], ldc: usize, accumulate: bool) {
    assert!(p.panel.len() >= p.k_len * PANEL && p.nr <= PANEL && p.bias.len() >= PANEL);
    assert!(p.m == 0 || (p.m - 1) * p.lda + p.k_len <= p.a.len());
    assert!(p.m == 0 || (p.m - 1) * ldc + p.nr <= c.len());
    // SAFETY: AVX2 and FMA were detected before this kernel was handed out; the ranges every
    // load touches were checked just above, and stores go through slices.
    unsafe { panel_avx2(p, c, ldc, accumulate) }
}

/// Calls `$rows::<R>` (or `$rows::<R, $mode>`) over the rows of `$p`, `$mr` at a time
/// (`$mr` at most 6), then the rest in one call.
macro_rules! tiles {
    ($p:ident, $c:ident, $ldc:ident, $acc:ident, $rows:ident, $mr:literal $(, $mode:ident)?) => {{
        let mut i = 0;
        while i + $mr <= $p.m {
            $rows::<$mr $(, $mode)?>($p, i, $c, $ldc, $acc);
            i += $mr;
        }
        match $p.m - i {
            5 => $rows::<5 $(, $mode)?>($p, i, $c, $ldc, $acc),
            4 => $rows::<4 $(, $mode)?>($p, i, $c, $ldc, $acc),
            3 => $rows::<3 $(, $mode)?>($p, i, $c, $ldc, $acc),
            2 => $rows::<2 $(, $mode)?>($p, i, $c, $ldc, $acc),
            1 => $rows::<1 $(, $mode)?>($p, i, $c, $ldc, $acc),
            _ => {}
        }
    }};
}

#[target_feature(enable = "avx2,fma")]
fn panel_avx2(p: &super::PanelProduct<'_>, c: &mut [f32], ldc: usize, accumulate: bool) {
    tiles!(p, c, ldc, accumulate, panel_rows, 6);
}

/// Adds the bias to rows `i ..` of sums (two 8-lane halves each) and stores their first `nr`
/// lanes into `c` (row stride `ldc`), added to what is there when `accumulate`.
#[target_feature(enable = "avx2,fma")]
#[inline]
fn store_rows<const R: usize>(
    acc: &[[__m256; 2]; R],
    (bias, nr): (&[f32], usize),
    i: usize,
    out: super::Out<'_>,
) {
    let super::Out { c, ldc, accumulate } = out;
    if nr == PANEL {
        // Whole rows in vectors: the same sums as below (`s + b`, then `o + v`).
        let bias = &bias[..PANEL];
        // SAFETY: `bias` holds 16 values.
        let b = unsafe {
            [
                _mm256_loadu_ps(bias.as_ptr()),
                _mm256_loadu_ps(bias.as_ptr().add(8)),
            ]
        };
        for (r, acc) in acc.iter().enumerate() {
            let row = &mut c[(i + r) * ldc..][..PANEL];
            for (h, (acc, b)) in acc.iter().zip(b).enumerate() {
                // SAFETY: `row` holds 16 values.
                unsafe {
                    let at = row.as_mut_ptr().add(8 * h);
                    let mut v = _mm256_add_ps(*acc, b);
                    if accumulate {
                        v = _mm256_add_ps(_mm256_loadu_ps(at), v);
                    }
                    _mm256_storeu_ps(at, v);
                }
            }
        }
        return;
    }
    for (r, acc) in acc.iter().enumerate() {
        let mut sums = [0.0f32; PANEL];
        // SAFETY: `sums` holds 16 values.
        unsafe {
            _mm256_storeu_ps(sums.as_mut_ptr(), acc[0]);
            _mm256_storeu_ps(sums.as_mut_ptr().add(8), acc[1]);
        }
        let row = &mut c[(i + r) * ldc..][..nr];
        for ((o, s), b) in row.iter_mut().zip(&sums).zip(bias) {
            let v = s + b;
            *o = if accumulate { *o + v } else { v };
        }
    }
}

/// Rows `i .. i + R` of `a` times the panel into `c`: 2·R accumulators of 8 lanes.
#[target_feature(enable = "avx2,fma")]
#[inline]
fn panel_rows<const R: usize>(
    p: &super::PanelProduct<'_>,
    i: usize,
    c: &mut [f32],
    ldc: usize,
    accumulate: bool,
) {
    let mut acc = [[_mm256_setzero_ps(); 2]; R];
    let (a, w) = (p.a.as_ptr(), p.panel.as_ptr());
    for k in 0..p.k_len {
        // SAFETY: k < k_len and the panel holds k_len · PANEL values (checked by `panel`).
        let (w0, w1) = unsafe {
            (
                _mm256_loadu_ps(w.add(k * PANEL)),
                _mm256_loadu_ps(w.add(k * PANEL + 8)),
            )
        };
        for (r, acc) in acc.iter_mut().enumerate() {
            // SAFETY: (i + r) · lda + k < (m − 1) · lda + k_len <= a.len() (checked).
            let x = _mm256_set1_ps(unsafe { *a.add((i + r) * p.lda + k) });
            acc[0] = _mm256_fmadd_ps(x, w0, acc[0]);
            acc[1] = _mm256_fmadd_ps(x, w1, acc[1]);
        }
    }
    store_rows(&acc, (p.bias, p.nr), i, super::Out { c, ldc, accumulate });
}

/// The portable causal softmax row compiled for AVX2 (the same values).
#[inline]
pub(crate) fn softmax_row(row: &mut [f32], pos: usize, inv_scale: f32) {
    // SAFETY: the AVX2 kernel is only handed out after `available()` said yes.
    unsafe { softmax_row_avx2(row, pos, inv_scale) }
}

#[target_feature(enable = "avx2,fma")]
fn softmax_row_avx2(row: &mut [f32], pos: usize, inv_scale: f32) {
    super::portable::softmax_row(row, pos, inv_scale)
}

/// The portable transpose into a panel compiled for AVX2.
#[inline]
pub(crate) fn transpose_rows(
    src: &[f32],
    stride: usize,
    shape: (usize, usize),
    width: usize,
    out: &mut [f32],
) {
    // SAFETY: the AVX2 kernel is only handed out after `available()` said yes.
    unsafe { transpose_rows_avx2(src, stride, shape, width, out) }
}

/// [`super::portable::transpose_rows`] in 8 × 8 tiles (eight row loads, the unpack, shuffle
/// and lane-permute transpose, eight column stores), the edges one value at a time.
#[target_feature(enable = "avx2,fma")]
fn transpose_rows_avx2(
    src: &[f32],
    stride: usize,
    (rows, cols): (usize, usize),
    width: usize,
    out: &mut [f32],
) {
    let src = &src[..(rows.max(1) - 1) * stride + cols];
    let out = &mut out[..cols * width];
    for dst in out.chunks_exact_mut(width) {
        dst[rows..].fill(0.0);
    }
    let (rows8, cols8) = (rows / 8 * 8, cols / 8 * 8);
    for j0 in (0..rows8).step_by(8) {
        for d0 in (0..cols8).step_by(8) {
            // SAFETY: rows j0 .. j0 + 8 < rows and columns d0 .. d0 + 8 <= cols lie in `src`.
            let r: [__m256; 8] =
                core::array::from_fn(|i| unsafe { load(src, (j0 + i) * stride + d0) });
            let t = [
                _mm256_unpacklo_ps(r[0], r[1]),
                _mm256_unpackhi_ps(r[0], r[1]),
                _mm256_unpacklo_ps(r[2], r[3]),
                _mm256_unpackhi_ps(r[2], r[3]),
                _mm256_unpacklo_ps(r[4], r[5]),
                _mm256_unpackhi_ps(r[4], r[5]),
                _mm256_unpacklo_ps(r[6], r[7]),
                _mm256_unpackhi_ps(r[6], r[7]),
            ];
            let u = [
                _mm256_shuffle_ps(t[0], t[2], 0x44),
                _mm256_shuffle_ps(t[0], t[2], 0xee),
                _mm256_shuffle_ps(t[1], t[3], 0x44),
                _mm256_shuffle_ps(t[1], t[3], 0xee),
                _mm256_shuffle_ps(t[4], t[6], 0x44),
                _mm256_shuffle_ps(t[4], t[6], 0xee),
                _mm256_shuffle_ps(t[5], t[7], 0x44),
                _mm256_shuffle_ps(t[5], t[7], 0xee),
            ];
            let c = [
                _mm256_permute2f128_ps(u[0], u[4], 0x20),
                _mm256_permute2f128_ps(u[1], u[5], 0x20),
                _mm256_permute2f128_ps(u[2], u[6], 0x20),
                _mm256_permute2f128_ps(u[3], u[7], 0x20),
                _mm256_permute2f128_ps(u[0], u[4], 0x31),
                _mm256_permute2f128_ps(u[1], u[5], 0x31),
                _mm256_permute2f128_ps(u[2], u[6], 0x31),
                _mm256_permute2f128_ps(u[3], u[7], 0x31),
            ];
            for (k, c) in c.iter().enumerate() {
                let dst = &mut out[(d0 + k) * width + j0..][..8];
                // SAFETY: `dst` holds 8 values.
                unsafe { _mm256_storeu_ps(dst.as_mut_ptr(), *c) };
            }
        }
    }
    // The edges: rows past the last whole tile of 8, and columns past it for the others.
    for j in 0..rows {
        let from = if j < rows8 { cols8 } else { 0 };
        for d in from..cols {
            out[d * width + j] = src[j * stride + d];
        }
    }
}

/// The portable LayerNorm compiled for AVX2 (the same operations, so the same values).
#[inline]
pub(crate) fn layer_norm(x: &[f32], w: &[f32], b: &[f32], eps: f32, out: &mut [f32]) {
    let n = x.len();
    assert!(w.len() >= n && b.len() >= n && out.len() >= n);
    // SAFETY: the AVX2 kernel is only handed out after `available()` said yes; n values of
    // each are there (checked above), and `out` is another slice than `x`.
    unsafe { layer_norm_avx2(x.as_ptr(), out.as_mut_ptr(), n, (w, b), eps) }
}

/// [`layer_norm`] with `out` the row `x` itself.
#[inline]
pub(crate) fn layer_norm_in_place(x: &mut [f32], w: &[f32], b: &[f32], eps: f32) {
    let n = x.len();
    assert!(w.len() >= n && b.len() >= n);
    let p = x.as_mut_ptr();
    // SAFETY: as for `layer_norm`; each value of the row is read before its place is
    // written.
    unsafe { layer_norm_avx2(p, p, n, (w, b), eps) }
}

/// [`super::portable::layer_norm`] in 8-lane vectors, the same values bit for bit: its 32
/// partial sums are four vectors, halved in the same pairs (upper 16 onto lower 16, then 8,
/// then 4, 2 and 1), the tail added in order, no fused multiply-adds. `n` values at `x`
/// into `n` at `out`, which is either `x` itself or does not overlap it.
///
/// # Safety
/// AVX2 and FMA are available; `x`, `out`, `w` and `b` hold `n` values each.
#[target_feature(enable = "avx2,fma")]
unsafe fn layer_norm_avx2(
    x: *const f32,
    out: *mut f32,
    n: usize,
    (w, b): (&[f32], &[f32]),
    eps: f32,
) {
    let (mean, inv) = {
        // SAFETY: the caller's promise; this view of the row ends before anything is written.
        let row = unsafe { core::slice::from_raw_parts(x, n) };
        ln_stats(row, eps)
    };
    let (m, vi) = (_mm256_set1_ps(mean), _mm256_set1_ps(inv));
    let body8 = n / 8 * 8;
    for c in (0..body8).step_by(8) {
        // SAFETY: c + 8 <= body8 <= n (the caller's promise for all four).
        unsafe {
            let t = _mm256_mul_ps(_mm256_sub_ps(_mm256_loadu_ps(x.add(c)), m), vi);
            let t = _mm256_add_ps(_mm256_mul_ps(t, load(w, c)), load(b, c));
            _mm256_storeu_ps(out.add(c), t);
        }
    }
    for i in body8..n {
        // SAFETY: i < n.
        unsafe { *out.add(i) = (*x.add(i) - mean) * inv * w[i] + b[i] };
    }
}

/// The mean of `x` and `1 / √(var + eps)`, as the portable LayerNorm computes them.
#[target_feature(enable = "avx2,fma")]
fn ln_stats(x: &[f32], eps: f32) -> (f32, f32) {
    let n = x.len();
    let body = n / 32 * 32;
    let sum = |f: &dyn Fn(__m256) -> __m256, g: &dyn Fn(f32) -> f32| {
        let mut acc = [_mm256_setzero_ps(); 4];
        for c in (0..body).step_by(32) {
            for (l, acc) in acc.iter_mut().enumerate() {
                // SAFETY: c + 8l + 8 <= body <= n.
                *acc = _mm256_add_ps(*acc, f(unsafe { load(x, c + 8 * l) }));
            }
        }
        let h16 = [_mm256_add_ps(acc[0], acc[2]), _mm256_add_ps(acc[1], acc[3])];
        let h8 = _mm256_add_ps(h16[0], h16[1]);
        let h4 = _mm_add_ps(_mm256_castps256_ps128(h8), _mm256_extractf128_ps(h8, 1));
        let h2 = _mm_add_ps(h4, _mm_movehl_ps(h4, h4));
        let h1 = _mm_add_ss(h2, _mm_shuffle_ps(h2, h2, 1));
        x[body..].iter().fold(_mm_cvtss_f32(h1), |s, v| s + g(*v))
    };
    let nf = n as f32;
    let mean = sum(&|v| v, &|v| v) / nf;
    let m = _mm256_set1_ps(mean);
    let var = sum(
        &|v| {
            let d = _mm256_sub_ps(v, m);
            _mm256_mul_ps(d, d)
        },
        &|v| (v - mean) * (v - mean),
    ) / nf;
    (
        mean,
        1.0 / _mm_cvtss_f32(_mm_sqrt_ss(_mm_set_ss(var + eps))),
    )
}

#[inline]
pub(crate) fn nibbles(bytes: &[u8], zero: f32, s: f32, out: &mut [f32]) {
    // SAFETY: the AVX2 kernel is only handed out after `available()` said yes.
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
    // SAFETY: the AVX2 kernel is only handed out after `available()` said yes.
    unsafe { nibble_groups_avx2(bytes, scales, zeros, group, out) }
}

#[inline]
pub(crate) fn codes(bits: u8, packed: &[u8], value: (f32, f32, f32), out: &mut [f32]) {
    // SAFETY: the AVX2 kernel is only handed out after `available()` said yes.
    unsafe { codes_avx2(bits, packed, value, out) }
}

#[inline]
pub(crate) fn code_groups(groups: &super::CodeGroups<'_>, out: &mut [f32]) {
    // SAFETY: the AVX2 kernel is only handed out after `available()` said yes.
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

/// The portable biased quantizer (the int8 panels' unsigned bytes) compiled for AVX2.
#[inline]
pub(crate) fn quantize_q8_biased(x: &[f32], codes: &mut [i8], scales: &mut [f32]) {
    // SAFETY: the AVX2 kernel is only handed out after `available()` said yes.
    unsafe { quantize_q8_biased_avx2(x, codes, scales) }
}

/// [`super::portable::quantize_q8_biased`] with 8-lane vectors, the same codes bit for bit:
/// the maximum is exact in any order, `vcvtps2dq` rounds half to even as `round_even`, and the
/// packs (i32 → i16 → u8, then a lane permutation) keep the values, all in 1..=255.
#[target_feature(enable = "avx2,fma")]
fn quantize_q8_biased_avx2(x: &[f32], codes: &mut [i8], scales: &mut [f32]) {
    let sign = _mm256_set1_ps(-0.0);
    let bias = _mm256_set1_epi32(128);
    let order = _mm256_setr_epi32(0, 4, 1, 5, 2, 6, 3, 7);
    let blocks = x.chunks_exact(32).zip(codes.chunks_exact_mut(32));
    for ((block, q), d) in blocks.zip(scales.iter_mut()) {
        // SAFETY: `block` holds 32 values.
        let v: [__m256; 4] = core::array::from_fn(|i| unsafe { load(block, 8 * i) });
        let abs = v.map(|v| _mm256_andnot_ps(sign, v));
        let m = _mm256_max_ps(_mm256_max_ps(abs[0], abs[1]), _mm256_max_ps(abs[2], abs[3]));
        let m = _mm_max_ps(_mm256_castps256_ps128(m), _mm256_extractf128_ps(m, 1));
        let m = _mm_max_ps(m, _mm_movehl_ps(m, m));
        let m = _mm_max_ss(m, _mm_shuffle_ps(m, m, 1));
        let amax = _mm_cvtss_f32(m);
        *d = amax / 127.0;
        let id = if amax > 0.0 { 127.0 / amax } else { 0.0 };
        // A block so small that 127 / its largest value overflows has infinite products,
        // which the conversion would not clamp as the portable code does: it goes through
        // that code. In every other block |v · 127 / max| < 127.5, so the conversion lands
        // in −127 ..= 127 unclamped.
        if id.is_infinite() {
            super::portable::quantize_q8_biased(block, q, core::slice::from_mut(d));
            continue;
        }
        let id = _mm256_set1_ps(id);
        let r = v.map(|v| _mm256_add_epi32(_mm256_cvtps_epi32(_mm256_mul_ps(v, id)), bias));
        let words = _mm256_packus_epi16(
            _mm256_packs_epi32(r[0], r[1]),
            _mm256_packs_epi32(r[2], r[3]),
        );
        let bytes = _mm256_permutevar8x32_epi32(words, order);
        // SAFETY: `q` holds 32 bytes.
        unsafe { _mm256_storeu_si256(q.as_mut_ptr() as *mut __m256i, bytes) };
    }
}

/// One int8 panel product of [`PANEL`] lanes ([`super::PanelQ8`]): `vpmaddubsw` multiplies
/// the activations' unsigned bytes with the codes (|code| ≤ 64, so each i16 pair sum is
/// exact: 2 · 255 · 64 < 2¹⁵) and `vpmaddwd` by ones sums each channel's four products in
/// i32; the blocks of 32 are then scaled as the VNNI kernel's.
pub(crate) fn panel_q8(p: &super::PanelQ8<'_>, c: &mut [f32], ldc: usize, accumulate: bool) {
    check_q8(p, c, ldc);
    // SAFETY: AVX2 was detected before this kernel was handed out; the ranges every load
    // touches were checked just above, and stores go through slices.
    unsafe { panel_q8_avx2(p, c, ldc, accumulate) }
}

/// Whether this CPU also runs AVX-VNNI (256-bit `vpdpbusd`, VEX-encoded).
pub(crate) fn vnni_available() -> bool {
    #[cfg(feature = "std")]
    {
        available() && std::is_x86_feature_detected!("avxvnni")
    }
    #[cfg(not(feature = "std"))]
    {
        available() && cfg!(target_feature = "avxvnni")
    }
}

/// [`panel_q8`] with AVX-VNNI: each channel's four products summed by one `vpdpbusd` (any
/// i8 code), six rows at a time.
pub(crate) fn panel_q8_vnni(p: &super::PanelQ8<'_>, c: &mut [f32], ldc: usize, accumulate: bool) {
    check_q8(p, c, ldc);
    // SAFETY: AVX2 and AVX-VNNI were detected before this kernel was handed out; the ranges
    // every load touches were checked just above, and stores go through slices.
    unsafe { panel_q8_avxvnni(p, c, ldc, accumulate) }
}

#[target_feature(enable = "avx2,fma,avxvnni")]
fn panel_q8_avxvnni(p: &super::PanelQ8<'_>, c: &mut [f32], ldc: usize, accumulate: bool) {
    tiles!(p, c, ldc, accumulate, panel_q8_rows_vnni, 6, VNNI);
}

/// A throughput probe of AVX-VNNI: `rounds` rounds of 12 independent 256-bit `vpdpbusd`.
pub(crate) fn int8_peak_probe(rounds: u64) -> i32 {
    // SAFETY: only called on a kernel handed out after `vnni_available` said yes.
    unsafe { int8_peak_probe_avxvnni(rounds) }
}

#[target_feature(enable = "avx2,avxvnni")]
fn int8_peak_probe_avxvnni(rounds: u64) -> i32 {
    let mut acc = [_mm256_setzero_si256(); 12];
    let (a, b) = (
        _mm256_set1_epi32(0x0101_0101),
        _mm256_set1_epi32(0x01ff_01ff),
    );
    for _ in 0..rounds {
        for acc in acc.iter_mut() {
            *acc = _mm256_dpbusd_avx_epi32(*acc, a, b);
        }
    }
    sum_lanes(&acc)
}

/// A throughput probe of the AVX2 int8 products: `rounds` rounds of 12 independent 256-bit
/// `vpmaddubsw` (32 u8 × i8 multiply-accumulates each, pairs summed to i16), each fed its own
/// previous result as the unsigned bytes (so nothing is loop-invariant), the work of the
/// AVX2 int8 panels' integer multiplier.
pub(crate) fn int8_peak_probe_avx2(rounds: u64) -> i32 {
    // SAFETY: only called on a kernel handed out after `available` said yes.
    unsafe { maddubs_probe(rounds) }
}

#[target_feature(enable = "avx2")]
fn maddubs_probe(rounds: u64) -> i32 {
    let mut acc = [_mm256_setzero_si256(); 12];
    for (i, acc) in acc.iter_mut().enumerate() {
        *acc = _mm256_set1_epi16(probe_start(i as i16));
    }
    // Opaque starting values: nothing can be folded at compile time.
    let mut acc = core::hint::black_box(acc);
    let w = core::hint::black_box(_mm256_set1_epi32(PROBE_WEIGHTS as i32));
    for _ in 0..rounds {
        for acc in acc.iter_mut() {
            *acc = _mm256_maddubs_epi16(*acc, w);
        }
    }
    sum_lanes(&acc)
}

/// The weights of [`int8_peak_probe_avx2`]: bytes −1, 1, −1, 1 (little-endian).
const PROBE_WEIGHTS: u32 = 0x01ff_01ff;

/// Every i16 lane's starting value in the `i`-th chain of [`int8_peak_probe_avx2`].
const fn probe_start(i: i16) -> i16 {
    37 * (i + 1) + 5
}

/// The wrapping sum of every i32 lane of `acc` (the probes' checksum).
fn sum_lanes(acc: &[__m256i]) -> i32 {
    let mut total = 0i32;
    for v in acc {
        let mut l = [0i32; 8];
        // SAFETY: `l` holds 8 values.
        unsafe { _mm256_storeu_si256(l.as_mut_ptr() as *mut __m256i, *v) };
        total = l.iter().fold(total, |a, b| a.wrapping_add(*b));
    }
    total
}

/// The ranges an int8 panel product touches, checked before its unchecked loads.
fn check_q8(p: &super::PanelQ8<'_>, c: &[f32], ldc: usize) {
    let nb = p.k_len / 32;
    assert!(p.k_len.is_multiple_of(32) && p.nr <= PANEL && p.bias.len() >= PANEL);
    assert!(p.qa.len() >= p.m * p.k_len && p.da.len() >= p.m * nb);
    assert!(p.panel.len() >= p.k_len * PANEL);
    assert!(p.dw.len() >= nb * PANEL && p.wsum128.len() >= nb * PANEL);
    assert!(p.m == 0 || (p.m - 1) * ldc + p.nr <= c.len());
}

#[target_feature(enable = "avx2,fma")]
fn panel_q8_avx2(p: &super::PanelQ8<'_>, c: &mut [f32], ldc: usize, accumulate: bool) {
    // Codes up to 8: a block's 8 pair sums of at most 2 · 255 · 8 stay below 2¹⁵, so they add
    // up in i16 and are widened once per block. Wider codes widen every pair sum.
    if p.max_code <= 8 {
        tiles!(p, c, ldc, accumulate, panel_q8_rows, 6, NARROW);
    } else {
        tiles!(p, c, ldc, accumulate, panel_q8_rows, 5, WIDE);
    }
}

/// How an int8 panel's products are summed: pairs widened to i32 at once, pairs kept in i16
/// for a block (codes up to 8), or `vpdpbusd` (AVX-VNNI).
const WIDE: u8 = 0;
const NARROW: u8 = 1;
const VNNI: u8 = 2;

/// Defines `$name::<R, MODE>`, rows `i .. i + R` of the int8 activations times the int8 panel
/// into `c`, compiled with `$features`; `$vnni` is the `VNNI` mode's step (the `vpdpbusd` of
/// the broadcast `$a` with the weights `$w0`, `$w1` into the sums `$dot`).
macro_rules! q8_rows {
    ($name:ident, $features:literal, |$dot:ident, $a:ident, $w0:ident, $w1:ident| $vnni:block) => {
#[target_feature(enable = $features)]
#[inline]
fn $name<const R: usize, const MODE: u8>(
    p: &super::PanelQ8<'_>,
    i: usize,
    c: &mut [f32],
    ldc: usize,
    accumulate: bool,
) {
    let nb = p.k_len / 32;
    // The accumulators live in a stack tile, loaded and stored once per block (volatile, so
    // that LLVM keeps them there): the registers hold the R rows' sums, two weight rows and
    // a broadcast, and each weight row is loaded once for all R rows.
    let mut tile = [[_mm256_setzero_ps(); 2]; R];
    let t = tile.as_mut_ptr() as *mut __m256;
    let (qa, w) = (p.qa.as_ptr(), p.panel.as_ptr());
    let (dw, wsum, da) = (p.dw.as_ptr(), p.wsum128.as_ptr(), p.da.as_ptr());
    let ones = _mm256_set1_epi16(1);
    // SAFETY (every block's loads): b · PANEL + 16 <= nb · PANEL <= dw.len(), wsum128.len()
    // (checked by `check_q8`).
    let start = |b: usize, h: usize| unsafe {
        _mm256_loadu_si256(wsum.add(b * PANEL + 8 * h) as *const __m256i)
    };
    for b in 0..nb {
        // Each sum starts from −128 · Σw, so it ends as the exact Σ qa · w (in `NARROW`
        // mode the start is added with the block's widened pair sums).
        let mut dots: [[__m256i; 2]; R] = if MODE == NARROW {
            [[_mm256_setzero_si256(); 2]; R]
        } else {
            [[start(b, 0), start(b, 1)]; R]
        };
        for kk in 0..8 {
            let at = (b * 8 + kk) * PANEL * 4;
            // SAFETY: at + 64 <= k_len · PANEL <= panel.len() (checked by `check_q8`).
            let (w0, w1) = unsafe {
                (
                    _mm256_loadu_si256(w.add(at) as *const __m256i),
                    _mm256_loadu_si256(w.add(at + 32) as *const __m256i),
                )
            };
            for (r, dot) in dots.iter_mut().enumerate() {
                let o = (i + r) * p.k_len + b * 32 + kk * 4;
                // SAFETY: o + 4 <= m · k_len <= qa.len() (checked).
                let four = unsafe { (qa.add(o) as *const i32).read_unaligned() };
                let a = _mm256_set1_epi32(four);
                if MODE == VNNI {
                    let ($dot, $a, $w0, $w1) = (dot, a, w0, w1);
                    $vnni
                    continue;
                }
                let (p0, p1) = (_mm256_maddubs_epi16(a, w0), _mm256_maddubs_epi16(a, w1));
                if MODE == NARROW {
                    dot[0] = _mm256_add_epi16(dot[0], p0);
                    dot[1] = _mm256_add_epi16(dot[1], p1);
                } else {
                    dot[0] = _mm256_add_epi32(dot[0], _mm256_madd_epi16(p0, ones));
                    dot[1] = _mm256_add_epi32(dot[1], _mm256_madd_epi16(p1, ones));
                }
            }
        }
        for (r, dot) in dots.iter().enumerate() {
            // SAFETY: (i + r) · nb + b < m · nb <= da.len() (checked).
            let da = _mm256_set1_ps(unsafe { *da.add((i + r) * nb + b) });
            for (h, &dot) in dot.iter().enumerate() {
                let dot = if MODE == NARROW {
                    _mm256_add_epi32(start(b, h), _mm256_madd_epi16(dot, ones))
                } else {
                    dot
                };
                // SAFETY: see `start`; 2r + h < 2R, inside the tile.
                unsafe {
                    let s = _mm256_mul_ps(da, _mm256_loadu_ps(dw.add(b * PANEL + 8 * h)));
                    let at = t.add(2 * r + h);
                    // Exact: |sums| < 2^24, so the i32 → f32 conversion is.
                    let exact = _mm256_cvtepi32_ps(dot);
                    at.write_volatile(_mm256_fmadd_ps(exact, s, at.read_volatile()));
                }
            }
        }
    }
    store_rows(&tile, (p.bias, p.nr), i, super::Out { c, ldc, accumulate });
}
    };
}

q8_rows!(panel_q8_rows, "avx2,fma", |dot, a, w0, w1| {
    let _ = (dot, a, w0, w1);
});
q8_rows!(panel_q8_rows_vnni, "avx2,fma,avxvnni", |dot, a, w0, w1| {
    dot[0] = _mm256_dpbusd_avx_epi32(dot[0], a, w0);
    dot[1] = _mm256_dpbusd_avx_epi32(dot[1], a, w1);
});

#[inline]
pub(crate) fn nibbles_i8(bytes: &[u8], zero: i8, out: &mut [i8]) {
    // SAFETY: the AVX2 kernel is only handed out after `available()` said yes.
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

#[inline]
pub(crate) fn peak_probe(rounds: u64) -> f32 {
    // SAFETY: the AVX2 kernel is only handed out after `available()` said yes.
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

#[cfg(test)]
mod tests {
    extern crate std;

    use super::super::checks::{check_int8_panels, check_panels, check_quantizer};
    use super::*;

    #[test]
    fn the_avx2_int8_probe_is_vpmaddubsw_chains() {
        if !available() {
            return;
        }
        // The scalar meaning: each chain's i16 lanes (two bytes, low first, as u8) times the
        // weight bytes (as i8), pairs summed with i16 saturation, fed back `rounds` times;
        // the checksum wraps over every i32 lane (two i16 lanes, low first).
        let w = PROBE_WEIGHTS.to_le_bytes().map(|b| b as i8 as i32);
        for rounds in 0..6u64 {
            let mut total = 0i32;
            for i in 0..12 {
                let mut v = probe_start(i);
                for _ in 0..rounds {
                    let [lo, hi] = v.to_le_bytes();
                    let pair = lo as i32 * w[0] + hi as i32 * w[1];
                    v = pair.clamp(i16::MIN as i32, i16::MAX as i32) as i16;
                }
                let lane = (v as u16 as u32 | ((v as u16 as u32) << 16)) as i32;
                total = (0..8).fold(total, |t, _| t.wrapping_add(lane));
            }
            assert_eq!(int8_peak_probe_avx2(rounds), total, "{rounds} rounds");
        }
    }

    #[test]
    fn the_quantizer_gives_the_portable_codes() {
        if available() {
            check_quantizer("avx2", quantize_q8_biased);
        }
    }

    #[test]
    fn int8_panels_are_their_scalar_model() {
        if available() {
            // Codes up to 64 (pair sums widened at once), and up to 8 (sums kept in i16).
            check_int8_panels(PANEL, 64, "avx2", panel_q8);
            check_int8_panels(PANEL, 8, "avx2", panel_q8);
        }
        if vnni_available() {
            check_int8_panels(PANEL, 128, "avx-vnni", panel_q8_vnni);
        }
    }

    #[test]
    fn panels_are_fused_chains_in_order() {
        if available() {
            check_panels(PANEL, false, "avx2", panel);
        }
    }

    #[test]
    fn transposes_give_the_portable_panels() {
        if !available() {
            return;
        }
        let src: std::vec::Vec<f32> = (0..70 * 50).map(|i| i as f32 * 0.5 - 7.0).collect();
        for (rows, cols, width) in [
            (1, 1, 16),
            (7, 9, 16),
            (8, 8, 16),
            (16, 45, 16),
            (9, 17, 32),
            (32, 48, 32),
        ] {
            let mut want = std::vec![9.0f32; cols * width];
            let mut got = want.clone();
            super::super::portable::transpose_rows(&src, 50, (rows, cols), width, &mut want);
            transpose_rows(&src, 50, (rows, cols), width, &mut got);
            assert_eq!(got, want, "rows {rows} cols {cols} width {width}");
        }
    }

    #[test]
    fn layer_norm_gives_the_portable_values() {
        if !available() {
            return;
        }
        let mut next = super::super::checks::xorshift(31);
        let mut value = move || (next() % 20001) as f32 * 1e-3 - 10.0;
        for n in [1usize, 7, 8, 31, 32, 33, 64, 100, 128, 200] {
            let x: std::vec::Vec<f32> = (0..n).map(|_| value()).collect();
            let w: std::vec::Vec<f32> = (0..n).map(|_| value()).collect();
            let b: std::vec::Vec<f32> = (0..n).map(|_| value()).collect();
            let (mut want, mut got) = (std::vec![0.0f32; n], std::vec![0.0f32; n]);
            super::super::portable::layer_norm(&x, &w, &b, 1e-5, &mut want);
            layer_norm(&x, &w, &b, 1e-5, &mut got);
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<std::vec::Vec<_>>();
            assert_eq!(bits(&got), bits(&want), "n {n}");
        }
    }

    #[test]
    fn layer_norms_of_many_rows_give_each_row_the_portable_values() {
        let Some(avx2) = super::super::Kernel::avx2() else {
            return;
        };
        let portable = super::super::Kernel::portable();
        let mut next = super::super::checks::xorshift(47);
        let mut value = move || (next() % 20001) as f32 * 1e-3 - 10.0;
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<std::vec::Vec<_>>();
        for (h, count, step) in [
            (128, 9, 1),
            (33, 6, 3),
            (64, 1, 1),
            (100, 4, 2),
            (32, 13, 1),
        ] {
            let rows = (count - 1) * step + 1;
            let x: std::vec::Vec<f32> = (0..rows * h).map(|_| value()).collect();
            let w: std::vec::Vec<f32> = (0..h).map(|_| value()).collect();
            let b: std::vec::Vec<f32> = (0..h).map(|_| value()).collect();
            let mut want = std::vec![7.0f32; rows * h];
            for i in 0..count {
                let r = &(i * step * h..(i * step + 1) * h);
                super::super::portable::layer_norm(
                    &x[r.clone()],
                    &w,
                    &b,
                    1e-5,
                    &mut want[r.clone()],
                );
            }
            let set = crate::kernels::RowSet {
                first: 0,
                step,
                count,
            };
            for (what, kernel) in [("avx2", avx2), ("portable", portable)] {
                let mut got = std::vec![7.0f32; rows * h];
                let mut src = x.clone();
                kernel.layer_norm_rows(&mut src, Some(&mut got), set, (&w, &b), 1e-5);
                assert_eq!(
                    bits(&got),
                    bits(&want),
                    "{what} into out: h {h} count {count} step {step}"
                );
                assert_eq!(src, x, "{what}: the input is left alone");
                // In place: the rows of the set normalised, the rows between them untouched.
                let mut inplace = x.clone();
                kernel.layer_norm_rows(&mut inplace, None, set, (&w, &b), 1e-5);
                for r in 0..rows {
                    let from = if r % step == 0 { &want } else { &x };
                    let (got, want) = (&inplace[r * h..][..h], &from[r * h..][..h]);
                    assert_eq!(bits(got), bits(want), "{what} in place: row {r} of h {h}");
                }
            }
        }
    }
}
