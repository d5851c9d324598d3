//! AVX-512F kernels for x86-64: output channels along the vector lanes. The caller decodes
//! [`PANEL`] weight rows and lays them out as a panel `[k][PANEL]`; each input value is
//! broadcast and multiplied with a whole panel row, so no horizontal sums are needed and
//! every output is one fused multiply-add chain along the reduction, in order.
//!
//! `unsafe` here: calling `#[target_feature]` functions (sound because [`super::Kernel`]
//! hands out this kernel only after [`available`] said yes) and unaligned vector loads and
//! stores at offsets checked against the slices' lengths.
#![allow(unsafe_code)]

use core::arch::x86_64::{
    _mm512_add_ps, _mm512_fmadd_ps, _mm512_set1_ps, _mm512_setzero_ps, _mm512_storeu_ps,
};

/// Output channels of a panel: two 16-lane vectors.
pub(crate) const PANEL: usize = 32;

/// Rows an f32 tile multiplies at once: its sums take 2 · MR of the 32 vector registers for
/// one panel, 4 · MR for a pair.
const MR: usize = 6;

/// Whether this CPU runs AVX-512F (and the AVX2 kernel's F16C and FMA, for the decoders).
pub(crate) fn available() -> bool {
    #[cfg(feature = "std")]
    {
        std::is_x86_feature_detected!("avx512f") && super::x86::available()
    }
    #[cfg(not(feature = "std"))]
    {
        cfg!(target_feature = "avx512f") && super::x86::available()
    }
}

/// Whether this CPU also runs AVX-512 VNNI (`vpdpbusd`: four u8 × i8 products summed into
/// each i32 lane), for the int8 panels.
pub(crate) fn vnni_available() -> bool {
    #[cfg(feature = "std")]
    {
        available() && std::is_x86_feature_detected!("avx512vnni")
    }
    #[cfg(not(feature = "std"))]
    {
        available() && cfg!(target_feature = "avx512vnni")
    }
}

pub(crate) use super::PanelQ8;

/// Runs `p` into `c` (row stride `ldc`), adding to it when `accumulate`.
pub(crate) fn panel_q8(p: &PanelQ8<'_>, c: &mut [f32], ldc: usize, accumulate: bool) {
    let nb = p.k_len / 32;
    assert!(p.k_len.is_multiple_of(32) && p.nr <= PANEL && p.bias.len() >= PANEL);
    assert!(p.qa.len() >= p.m * p.k_len && p.da.len() >= p.m * nb);
    assert!(p.panel.len() >= p.k_len * PANEL);
    assert!(p.dw.len() >= nb * PANEL && p.wsum128.len() >= nb * PANEL);
    assert!(p.m == 0 || (p.m - 1) * ldc + p.nr <= c.len());
    // SAFETY: AVX-512F and VNNI were detected before this kernel was handed out; the ranges
    // every load and store touches were checked just above.
    unsafe { native::panel_q8_vnni(p, c, ldc, accumulate) }
}

pub(crate) use super::PanelProduct;

/// Runs `p` into `c` (row stride `ldc`), adding to it when `accumulate`.
///
/// Up to two panels: outputs `PANEL ..` come from the panel [`PanelProduct::stride`] values
/// on.
pub(crate) fn panel(p: &PanelProduct<'_>, c: &mut [f32], ldc: usize, accumulate: bool) {
    let (panels, len) = if p.nr > PANEL {
        (2, p.stride + p.k_len * PANEL)
    } else {
        (1, p.k_len * PANEL)
    };
    assert!(p.nr <= 2 * PANEL && p.panel.len() >= len && p.bias.len() >= panels * PANEL);
    assert!(p.m == 0 || (p.m - 1) * p.lda + p.k_len <= p.a.len());
    assert!(p.m == 0 || (p.m - 1) * ldc + p.nr <= c.len());
    // SAFETY: AVX-512F was detected before this kernel was handed out; the ranges every
    // load and store touches were checked just above.
    unsafe { native::panel_avx512(p, c, ldc, accumulate) }
}

/// The kernels' bodies, compiled twice: against `core::arch::x86_64` with the target features
/// (`$f32` for the f32 panels, `$q8` for the int8 ones), and in tests against
/// `avx512_model.rs`, a scalar model of the same intrinsics, without them, so their logic is
/// checked on CPUs that have no AVX-512 too.
macro_rules! kernels {
    (f32: $(#[$f32:meta])*; q8: $(#[$q8:meta])*;) => {
$(#[$q8])*
pub(crate) fn panel_q8_vnni(p: &super::PanelQ8<'_>, c: &mut [f32], ldc: usize, accumulate: bool) {
    const MR: usize = 8;
    let mut i = 0;
    while i + MR <= p.m {
        micro_q8::<MR>(p, i, c, ldc, accumulate);
        i += MR;
    }
    match p.m - i {
        7 => micro_q8::<7>(p, i, c, ldc, accumulate),
        6 => micro_q8::<6>(p, i, c, ldc, accumulate),
        5 => micro_q8::<5>(p, i, c, ldc, accumulate),
        4 => micro_q8::<4>(p, i, c, ldc, accumulate),
        3 => micro_q8::<3>(p, i, c, ldc, accumulate),
        2 => micro_q8::<2>(p, i, c, ldc, accumulate),
        1 => micro_q8::<1>(p, i, c, ldc, accumulate),
        0 => {}
        _ => unreachable!("fewer than MR rows remain"),
    }
}

/// Rows `i .. i + R` of the int8 activations times the int8 panel into `c`.
$(#[$q8])*
#[inline]
fn micro_q8<const R: usize>(
    p: &super::PanelQ8<'_>,
    i: usize,
    c: &mut [f32],
    ldc: usize,
    accumulate: bool,
) {
    let nb = p.k_len / 32;
    let mut acc = [[_mm512_setzero_ps(); 2]; R];
    let (qa, w) = (p.qa.as_ptr(), p.panel.as_ptr());
    let (dw, wsum, da) = (p.dw.as_ptr(), p.wsum128.as_ptr(), p.da.as_ptr());
    for b in 0..nb {
        // Each sum starts from −128 · Σw, so it ends as the exact Σ qa · w. Loaded per row,
        // as the scales below: the 2R sums and 2R accumulators need the registers.
        // SAFETY: b · super::PANEL + 32 <= nb · super::PANEL <= wsum128.len() (checked).
        let mut dots: [[__m512i; 2]; R] = core::array::from_fn(|_| unsafe {
            [
                _mm512_loadu_si512(wsum.add(b * super::PANEL) as *const _),
                _mm512_loadu_si512(wsum.add(b * super::PANEL + 16) as *const _),
            ]
        });
        for kk in 0..8 {
            let at = (b * 8 + kk) * super::PANEL * 4;
            // SAFETY: at + 128 <= k_len · super::PANEL <= panel.len() (checked by `panel_q8`).
            let (w0, w1) = unsafe {
                (
                    _mm512_loadu_si512(w.add(at) as *const _),
                    _mm512_loadu_si512(w.add(at + 64) as *const _),
                )
            };
            for (r, dot) in dots.iter_mut().enumerate() {
                let o = (i + r) * p.k_len + b * 32 + kk * 4;
                // SAFETY: o + 4 <= m · k_len <= qa.len() (checked).
                // The activations are unsigned bytes already (code + 128): one broadcast load.
                let four = unsafe { (qa.add(o) as *const i32).read_unaligned() };
                let a = _mm512_set1_epi32(four);
                dot[0] = _mm512_dpbusd_epi32(dot[0], a, w0);
                dot[1] = _mm512_dpbusd_epi32(dot[1], a, w1);
            }
        }
        for (r, (acc, dot)) in acc.iter_mut().zip(&dots).enumerate() {
            // SAFETY: (i + r) · nb + b < m · nb <= da.len(); b · super::PANEL + 32 <=
            // dw.len() (checked).
            let da = _mm512_set1_ps(unsafe { *da.add((i + r) * nb + b) });
            for h in 0..2 {
                let dw = unsafe { _mm512_loadu_ps(dw.add(b * super::PANEL + 16 * h)) };
                // Exact: |sums| < 2^24, so the i32 → f32 conversion is.
                let exact = _mm512_cvtepi32_ps(dot[h]);
                acc[h] = _mm512_fmadd_ps(exact, _mm512_mul_ps(da, dw), acc[h]);
            }
        }
    }
    store_rows(&acc, (p.bias, p.nr), i, crate::kernels::Out { c, ldc, accumulate });
}

$(#[$f32])*
pub(crate) fn panel_avx512(p: &super::PanelProduct<'_>, c: &mut [f32], ldc: usize, accumulate: bool) {
    if p.nr > super::PANEL {
        tiles::<4>(p, (c, ldc, accumulate));
    } else {
        tiles::<2>(p, (c, ldc, accumulate));
    }
}

/// The product in tiles of MR rows (the rest in one tile), each of `V` 16-lane vectors: two
/// for one panel, four for a pair.
$(#[$f32])*
#[inline]
fn tiles<const V: usize>(p: &super::PanelProduct<'_>, out: (&mut [f32], usize, bool)) {
    let (c, ldc, accumulate) = out;
    let tiles = p.m.div_ceil(super::MR);
    // The cache lines of the panels after these, shared out among the tiles (see `micro`);
    // none without a stride (a panel of the scratch, filled just before).
    let lines = if p.stride == 0 {
        0
    } else {
        V / 2 * p.k_len * super::PANEL / 16
    };
    let share = lines.div_ceil(tiles.max(1));
    let mut i = 0;
    for t in 0..tiles {
        let pf = ((t * share).min(lines), ((t + 1) * share).min(lines));
        let out = crate::kernels::Out {
            c: &mut *c,
            ldc,
            accumulate,
        };
        match p.m - i {
            1 => micro::<1, V>(p, i, out, pf),
            2 => micro::<2, V>(p, i, out, pf),
            3 => micro::<3, V>(p, i, out, pf),
            4 => micro::<4, V>(p, i, out, pf),
            5 => micro::<5, V>(p, i, out, pf),
            _ => micro::<{ super::MR }, V>(p, i, out, pf),
        }
        i += super::MR;
    }
}

/// Rows `i .. i + R` of `a` times the panel (`V` = 2) or the pair of panels (`V` = 4) into
/// `c`, prefetching the lines `pf.0 .. pf.1` of the panels that follow in memory (a packed
/// tensor's next ones, [`super::PanelProduct::stride`] apart), two per four steps: the
/// first tile of a panel would otherwise wait for it from memory.
$(#[$f32])*
#[inline]
fn micro<const R: usize, const V: usize>(
    p: &super::PanelProduct<'_>,
    i: usize,
    out: crate::kernels::Out<'_>,
    pf: (usize, usize),
) {
    let crate::kernels::Out { c, ldc, accumulate } = out;
    let mut acc = [[_mm512_setzero_ps(); V]; R];
    let a = p.a.as_ptr();
    // Vector v of step k: lanes 16·(v % 2) .. of row k of the first panel (v < 2) or the
    // second.
    let w = [p.panel.as_ptr(), p.panel.as_ptr().wrapping_add(p.stride)];
    let step = |acc: &mut [[__m512; V]; R], k: usize| {
        let wv: [__m512; V] = core::array::from_fn(|v| {
            // SAFETY: k < k_len, and each panel used holds k_len · super::PANEL values
            // (checked by `panel`).
            unsafe { _mm512_loadu_ps(w[v / 2].add(k * super::PANEL + 16 * (v % 2))) }
        });
        for (r, acc) in acc.iter_mut().enumerate() {
            // SAFETY: (i + r) · lda + k < (m − 1) · lda + k_len <= a.len() (checked).
            let x = _mm512_set1_ps(unsafe { *a.add((i + r) * p.lda + k) });
            for (acc, wv) in acc.iter_mut().zip(&wv) {
                *acc = _mm512_fmadd_ps(x, *wv, *acc);
            }
        }
    };
    // The panels that follow: one stride on (one panel) or two and three (a pair). A
    // prefetch never faults, so these addresses may lie past the tensor.
    let lines = p.k_len * super::PANEL / 16;
    let ahead = V / 2 * p.stride;
    let line_at = |l: usize| {
        let (panel, l) = if l < lines { (0, l) } else { (1, l - lines) };
        w[0].wrapping_add(ahead + panel * p.stride + 16 * l)
    };
    let mut line = pf.0;
    // Four steps per iteration: the loads take constant offsets, and the loop's own
    // instructions (which compete with the multiply-adds for ports) are a quarter.
    let mut k = 0;
    while k + 4 <= p.k_len {
        if line < pf.1 {
            prefetch(line_at(line));
            prefetch(line_at(line + 1));
            line += 2;
        }
        step(&mut acc, k);
        step(&mut acc, k + 1);
        step(&mut acc, k + 2);
        step(&mut acc, k + 3);
        k += 4;
    }
    while k < p.k_len {
        step(&mut acc, k);
        k += 1;
    }
    store_rows(&acc, (p.bias, p.nr), i, crate::kernels::Out { c, ldc, accumulate });
}

/// Adds the bias to rows `i ..` of sums (`V` 16-lane vectors each) and stores their first
/// `nr` lanes into `c` (row stride `ldc`), added to what is there when `accumulate`.
$(#[$f32])*
#[inline]
fn store_rows<const R: usize, const V: usize>(
    acc: &[[__m512; V]; R],
    (bias, nr): (&[f32], usize),
    i: usize,
    out: crate::kernels::Out<'_>,
) {
    let crate::kernels::Out { c, ldc, accumulate } = out;
    let bias: [__m512; V] = core::array::from_fn(|v| {
        // SAFETY: `bias` holds at least 16 · V values (checked by `panel`).
        unsafe { _mm512_loadu_ps(bias.as_ptr().add(16 * v)) }
    });
    for (r, acc) in acc.iter().enumerate() {
        let row = (i + r) * ldc;
        for v in 0..V {
            let lanes = nr.saturating_sub(16 * v).min(16);
            if lanes == 0 {
                continue;
            }
            let mask: u16 = if lanes == 16 {
                u16::MAX
            } else {
                (1u16 << lanes) - 1
            };
            let at = row + 16 * v;
            let mut sum = _mm512_add_ps(acc[v], bias[v]);
            // SAFETY: the lanes stored (masked to `lanes`) lie within row + nr <= c.len()
            // (every caller checks (m − 1) · ldc + nr <= c.len()).
            unsafe {
                let dst = c.as_mut_ptr().add(at);
                if accumulate {
                    sum = _mm512_add_ps(_mm512_maskz_loadu_ps(mask, dst), sum);
                }
                if lanes == 16 {
                    _mm512_storeu_ps(dst, sum);
                } else {
                    _mm512_mask_storeu_ps(dst, mask, sum);
                }
            }
        }
    }
}

/// [`super::portable::quantize_q8_biased`] with 16-lane vectors: the same codes, bit for bit
/// (the maximum is exact in any order, the conversion rounds half to even as `round_even`).
$(#[$f32])*
pub(crate) fn quantize_q8_biased_avx512(x: &[f32], codes: &mut [i8], scales: &mut [f32]) {
    // Four blocks at a time (a hidden row of 128 is one step): their maxima reduced together
    // and their scales divided in one vector; the rest one block at a time.
    let four = x.len() / 128;
    let groups = x.chunks_exact(128).zip(codes.chunks_exact_mut(128));
    for ((x, q), d) in groups.zip(scales.chunks_exact_mut(4)) {
        quantize_four(x, q, d);
    }
    let (x, codes, scales) = (&x[128 * four..], &mut codes[128 * four..], &mut scales[4 * four..]);
    quantize_blocks(x, codes, scales);
}

/// [`quantize_q8_biased_avx512`] one block of 32 at a time. A block whose largest |value|
/// is so small that 127 / it overflows goes through the portable code (its products are
/// infinite, which the conversion would not clamp as the portable code does); in every
/// other block |v · 127 / max| < 127.5, so the conversion lands in −127 ..= 127 unclamped.
$(#[$f32])*
fn quantize_blocks(x: &[f32], codes: &mut [i8], scales: &mut [f32]) {
    let blocks = x.chunks_exact(32).zip(codes.chunks_exact_mut(32));
    for ((block, q), d) in blocks.zip(scales.iter_mut()) {
        // SAFETY: `block` holds 32 values.
        let v = unsafe {
            [
                _mm512_loadu_ps(block.as_ptr()),
                _mm512_loadu_ps(block.as_ptr().add(16)),
            ]
        };
        let amax = _mm512_reduce_max_ps(_mm512_max_ps(_mm512_abs_ps(v[0]), _mm512_abs_ps(v[1])));
        // Two divisions side by side, not one after the other.
        *d = amax / 127.0;
        let id = if amax > 0.0 { 127.0 / amax } else { 0.0 };
        if id.is_infinite() {
            super::super::portable::quantize_q8_biased(block, q, core::slice::from_mut(d));
            continue;
        }
        let id = _mm512_set1_ps(id);
        for (h, v) in v.into_iter().enumerate() {
            store_codes(&mut q[16 * h..16 * h + 16], v, id);
        }
    }
}

/// The 16 codes of `v` at inverse scale `id`, as unsigned bytes `code + 128`, into `q`.
$(#[$f32])*
#[inline]
fn store_codes(q: &mut [i8], v: __m512, id: __m512) {
    let r = _mm512_cvtps_epi32(_mm512_mul_ps(v, id));
    let bytes = _mm512_cvtepi32_epi8(_mm512_add_epi32(r, _mm512_set1_epi32(128)));
    assert!(q.len() >= 16);
    // SAFETY: `q` holds at least the 16 bytes written.
    unsafe { _mm_storeu_si128(q.as_mut_ptr() as *mut _, bytes) };
}

/// Lane-wise maxima of chunks 0 and 2 and of chunks 1 and 3 of `x` (into chunks 0 and 1) and
/// of `y` (into chunks 2 and 3): each vector's 16 values folded to 8 partial maxima.
$(#[$f32])*
#[inline]
fn fold_max(x: __m512, y: __m512) -> __m512 {
    _mm512_max_ps(
        _mm512_shuffle_f32x4::<0x44>(x, y),
        _mm512_shuffle_f32x4::<0xEE>(x, y),
    )
}

/// Four blocks of 32 (`x`, 128 values) into `q` and `d` as the block loop of
/// [`quantize_blocks`] would: the same maxima (exact in any order), the same correctly
/// rounded divisions, the same conversions.
$(#[$f32])*
#[inline]
fn quantize_four(x: &[f32], q: &mut [i8], d: &mut [f32]) {
    // SAFETY: `x` holds 128 values.
    let v: [__m512; 8] = core::array::from_fn(|h| unsafe { _mm512_loadu_ps(x.as_ptr().add(16 * h)) });
    let m: [__m512; 4] =
        core::array::from_fn(|j| _mm512_max_ps(_mm512_abs_ps(v[2 * j]), _mm512_abs_ps(v[2 * j + 1])));
    // Chunk j of `c` holds four partial maxima of block j; then each chunk's four lanes.
    let (a, b) = (fold_max(m[0], m[1]), fold_max(m[2], m[3]));
    let c = _mm512_max_ps(
        _mm512_shuffle_f32x4::<0x88>(a, b),
        _mm512_shuffle_f32x4::<0xDD>(a, b),
    );
    let c = _mm512_max_ps(c, _mm512_permute_ps::<0x4E>(c));
    let amax = _mm512_max_ps(c, _mm512_permute_ps::<0xB1>(c));
    let positive = _mm512_cmp_ps_mask::<_CMP_GT_OQ>(amax, _mm512_setzero_ps());
    let id = _mm512_maskz_div_ps(positive, _mm512_set1_ps(127.0), amax);
    if _mm512_cmp_ps_mask::<_CMP_EQ_OQ>(id, _mm512_set1_ps(f32::INFINITY)) != 0 {
        // A block too small for its inverse (see `quantize_blocks`): block by block.
        quantize_blocks(x, q, d);
        return;
    }
    let mut scales = [0.0f32; 16];
    // SAFETY: `scales` holds 16 values.
    unsafe { _mm512_storeu_ps(scales.as_mut_ptr(), _mm512_div_ps(amax, _mm512_set1_ps(127.0))) };
    for (j, d) in d.iter_mut().enumerate() {
        *d = scales[4 * j];
    }
    let ids = [
        _mm512_shuffle_f32x4::<0x00>(id, id),
        _mm512_shuffle_f32x4::<0x55>(id, id),
        _mm512_shuffle_f32x4::<0xAA>(id, id),
        _mm512_shuffle_f32x4::<0xFF>(id, id),
    ];
    for (h, v) in v.into_iter().enumerate() {
        store_codes(&mut q[16 * h..16 * h + 16], v, ids[h / 2]);
    }
}

/// `values` (consecutive) placed at the set bits of `words` (least significant first) in
/// `out`, zeros elsewhere; `values` holds exactly as many as the bits set among `out`'s
/// positions.
$(#[$f32])*
pub(crate) fn expand_avx512(values: &[f32], words: &[u64], out: &mut [f32]) {
    let mut taken = 0usize;
    let mut i = 0;
    while i < out.len() {
        let lanes = (out.len() - i).min(16);
        let bits = ((words[i / 64] >> (i % 64)) & 0xffff) as u16;
        let mask = if lanes == 16 { bits } else { bits & ((1u16 << lanes) - 1) };
        // SAFETY: the expanding load reads `mask.count_ones()` values, all within `values`
        // (its length is the number of set bits of the whole run); the store writes `lanes`
        // values at out[i..i + lanes].
        unsafe {
            let v = _mm512_maskz_expandloadu_ps(mask, values.as_ptr().add(taken));
            if lanes == 16 {
                _mm512_storeu_ps(out.as_mut_ptr().add(i), v);
            } else {
                _mm512_mask_storeu_ps(out.as_mut_ptr().add(i), (1u16 << lanes) - 1, v);
            }
        }
        taken += mask.count_ones() as usize;
        i += lanes;
    }
}
    };
}

/// The kernels on the real intrinsics.
mod native {
    use core::arch::x86_64::{
        __m512, __m512i, _mm512_abs_ps, _mm512_add_epi32, _mm512_add_ps, _mm512_cmp_ps_mask,
        _mm512_cvtepi32_epi8, _mm512_cvtepi32_ps, _mm512_cvtps_epi32, _mm512_div_ps,
        _mm512_dpbusd_epi32, _mm512_fmadd_ps, _mm512_loadu_ps, _mm512_loadu_si512,
        _mm512_mask_storeu_ps, _mm512_maskz_div_ps, _mm512_maskz_expandloadu_ps,
        _mm512_maskz_loadu_ps, _mm512_max_ps, _mm512_mul_ps, _mm512_permute_ps,
        _mm512_reduce_max_ps, _mm512_set1_epi32, _mm512_set1_ps, _mm512_setzero_ps,
        _mm512_shuffle_f32x4, _mm512_storeu_ps, _mm_storeu_si128, _CMP_EQ_OQ, _CMP_GT_OQ,
    };
    #[inline(always)]
    fn prefetch(p: *const f32) {
        // SAFETY: a prefetch does not fault, whatever the address.
        unsafe {
            core::arch::x86_64::_mm_prefetch::<{ core::arch::x86_64::_MM_HINT_T0 }>(p as *const i8)
        }
    }
    kernels! {
        f32: #[target_feature(enable = "avx512f")];
        q8: #[target_feature(enable = "avx512f,avx512vnni")];
    }
}

/// The kernels on the scalar model of the intrinsics (tests only).
#[cfg(test)]
pub(crate) mod on_model {
    #![allow(unused_unsafe, clippy::missing_safety_doc)]
    // Every intrinsic `native` imports, modelled (and nothing else by those names).
    use super::super::avx512_model::*;
    fn prefetch(_: *const f32) {}
    kernels! {
        f32: ;
        q8: ;
    }
}

/// Places `values` at the set bits of `words` in `out` (see `expand_avx512`): the runs of a
/// sparse tensor, 16 positions per expanding load.
pub(crate) fn expand(values: &[f32], words: &[u64], out: &mut [f32]) {
    assert!(words.len() * 64 >= out.len());
    assert!(values.len() >= super::portable::set_bits(words, out.len()));
    // SAFETY: AVX-512F was detected before this kernel was handed out; the expanding loads
    // read at most `bits` values (checked above).
    unsafe { native::expand_avx512(values, words, out) }
}

/// Quantizes `x` (a multiple of 32 long) as [`super::portable::quantize_q8_biased`] does.
pub(crate) fn quantize_q8_biased(x: &[f32], codes: &mut [i8], scales: &mut [f32]) {
    assert!(codes.len() >= x.len() && scales.len() >= x.len() / 32);
    // SAFETY: AVX-512F was detected before this kernel was handed out; each store writes
    // within a 32-byte chunk of `codes`.
    unsafe { native::quantize_q8_biased_avx512(x, codes, scales) }
}

/// A throughput probe: `rounds` rounds of 24 independent 16-lane fused multiply-adds.
pub(crate) fn peak_probe(rounds: u64) -> f32 {
    // SAFETY: as for `panel`.
    unsafe { peak_probe_avx512(rounds) }
}

/// A throughput probe of the int8 panels: `rounds` rounds of 24 independent `vpdpbusd`
/// (64 u8 × i8 multiply-accumulates each). Returns a value that depends on them all.
pub(crate) fn int8_peak_probe(rounds: u64) -> i32 {
    // SAFETY: only called on a kernel handed out after `vnni_available` said yes.
    unsafe { int8_peak_probe_vnni(rounds) }
}

#[target_feature(enable = "avx512f,avx512vnni")]
fn int8_peak_probe_vnni(rounds: u64) -> i32 {
    use core::arch::x86_64::{
        _mm512_add_epi32, _mm512_dpbusd_epi32, _mm512_set1_epi32, _mm512_setzero_si512,
        _mm512_storeu_si512,
    };
    let mut acc = [_mm512_setzero_si512(); 24];
    let (a, b) = (
        _mm512_set1_epi32(0x0101_0101),
        _mm512_set1_epi32(0x01ff_01ff),
    );
    for _ in 0..rounds {
        for acc in acc.iter_mut() {
            *acc = _mm512_dpbusd_epi32(*acc, a, b);
        }
    }
    let mut s = _mm512_setzero_si512();
    for acc in acc {
        s = _mm512_add_epi32(s, acc);
    }
    let mut lanes = [0i32; 16];
    // SAFETY: `lanes` holds 16 values.
    unsafe { _mm512_storeu_si512(lanes.as_mut_ptr() as *mut _, s) };
    lanes.iter().fold(0i32, |a, b| a.wrapping_add(*b))
}

#[target_feature(enable = "avx512f")]
fn peak_probe_avx512(rounds: u64) -> f32 {
    let mut acc = [_mm512_set1_ps(1.0); 24];
    let (b, c) = (_mm512_set1_ps(0.999_999), _mm512_set1_ps(1e-7));
    for _ in 0..rounds {
        for a in acc.iter_mut() {
            *a = _mm512_fmadd_ps(*a, b, c);
        }
    }
    let mut s = _mm512_setzero_ps();
    for a in acc {
        s = _mm512_add_ps(s, a);
    }
    let mut lanes = [0.0f32; 16];
    // SAFETY: `lanes` holds 16 values.
    unsafe { _mm512_storeu_ps(lanes.as_mut_ptr(), s) };
    lanes.iter().sum()
}

#[cfg(test)]
mod tests {
    extern crate std;

    use super::*;

    use super::super::checks::{check_int8_panels, check_panels, check_quantizer};

    #[test]
    fn int8_panels_are_their_scalar_model() {
        check_int8_panels(PANEL, 128, "on the model", on_model::panel_q8_vnni);
        if vnni_available() {
            check_int8_panels(PANEL, 128, "native", super::panel_q8);
        }
    }

    #[test]
    fn the_quantizer_gives_the_portable_codes() {
        check_quantizer("on the model", on_model::quantize_q8_biased_avx512);
        if available() {
            check_quantizer("native", super::quantize_q8_biased);
        }
    }

    #[test]
    fn expanding_loads_place_values_as_the_portable_code() {
        let words = [
            0xdead_beef_0123_4567u64,
            0x8000_0000_0000_0001,
            0xffff_0000_ffff_0f0f,
        ];
        let values: std::vec::Vec<f32> = (0..200).map(|i| i as f32 + 0.5).collect();
        for len in [1, 15, 16, 17, 63, 64, 100, 150, 192] {
            let n = super::super::portable::set_bits(&words, len);
            let mut want = std::vec![9.0f32; len];
            super::super::portable::expand(&values[..n], &words, &mut want);
            let mut got = std::vec![9.0f32; len];
            on_model::expand_avx512(&values[..n], &words, &mut got);
            assert_eq!(got, want, "on the model: {len}");
            if available() {
                let mut native = std::vec![9.0f32; len];
                super::expand(&values[..n], &words, &mut native);
                assert_eq!(native, want, "native: {len}");
            }
        }
    }

    #[test]
    fn panels_are_fused_chains_in_order() {
        check_panels(PANEL, true, "on the model", on_model::panel_avx512);
        if available() {
            check_panels(PANEL, true, "native", super::panel);
        }
    }
}
