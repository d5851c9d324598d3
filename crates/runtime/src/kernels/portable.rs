//! Plain-Rust kernels: eight independent partial sums per dot product, which compilers turn
//! into SIMD on any target (SSE2, NEON, ...), then a fixed pairwise reduction, so the result
//! is the same on every target.

use super::{Head, Out, Rows, RowsQ8, WeightRows, WeightRowsQ8};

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

/// Sum of `f(x)` with 32 partial sums (independent chains a compiler keeps in vector
/// registers), halved pairwise down to one, then the tail in order: the same on every target.
#[inline]
fn sum(x: &[f32], f: impl Fn(f32) -> f32) -> f32 {
    const N: usize = 32;
    let mut acc = [0.0f32; N];
    let mut chunks = x.chunks_exact(N);
    for c in &mut chunks {
        for l in 0..N {
            acc[l] += f(c[l]);
        }
    }
    // Halved with fixed widths (vector adds, no loop): lane l takes lane l + width.
    let h16: [f32; 16] = core::array::from_fn(|l| acc[l] + acc[l + 16]);
    let h8: [f32; 8] = core::array::from_fn(|l| h16[l] + h16[l + 8]);
    let h4: [f32; 4] = core::array::from_fn(|l| h8[l] + h8[l + 4]);
    let h2: [f32; 2] = core::array::from_fn(|l| h4[l] + h4[l + 2]);
    chunks
        .remainder()
        .iter()
        .fold(h2[0] + h2[1], |s, v| s + f(*v))
}

/// `e^v` for every `v` of `x`, in place: Cephes' `expf` (the argument split by `ln 2` in two
/// parts, a degree-5 polynomial, the power of two built in the exponent bits), within 2 ulp
/// of the correctly rounded value for `v ≥ −87.3` (0 below, where `e^v` is too), in plain
/// multiplies and adds that vectorise (no fused multiply-adds, no branches), so the same
/// values on every target.
#[inline]
pub(crate) fn exp_in_place(x: &mut [f32]) {
    const LOG2E: f32 = core::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    const P: [f32; 6] = [
        1.987_569_1e-4,
        1.398_199_9e-3,
        8.333_452e-3,
        4.166_579_6e-2,
        0.166_666_65,
        0.5,
    ];
    const MAGIC: f32 = 12_582_912.0;
    for v in x.iter_mut() {
        let x = if *v < -87.0 { -87.0 } else { *v };
        let x = if x > 88.0 { 88.0 } else { x };
        // n = round(x / ln 2), as a float and, from the magic number's low bits, as an integer.
        let t = x * LOG2E + MAGIC;
        let n = t - MAGIC;
        let ni = t.to_bits() as i32 - MAGIC.to_bits() as i32;
        let r = (x - n * LN2_HI) - n * LN2_LO;
        let mut p = P[0];
        for c in &P[1..] {
            p = p * r + c;
        }
        let y = (p * r * r + r) + 1.0;
        let scale = f32::from_bits(((ni + 127) << 23) as u32);
        *v = if *v < -87.0 { 0.0 } else { y * scale };
    }
}

/// A causal softmax row: `row[..=pos]` scaled by `inv_scale`, then `e^(v − max)` normalised
/// to sum 1 (the sum as 32 partial sums, as LayerNorm's), `row[pos + 1..]` zero.
#[inline]
pub(crate) fn softmax_row(row: &mut [f32], pos: usize, inv_scale: f32) {
    let (live, rest) = row.split_at_mut(pos + 1);
    for sc in live.iter_mut() {
        *sc *= inv_scale;
    }
    // The maximum as 8 partial maxima (exact in any order), so it vectorises.
    let mut m = [f32::NEG_INFINITY; LANES];
    let mut chunks = live.chunks_exact(LANES);
    for c in &mut chunks {
        for l in 0..LANES {
            m[l] = if c[l] > m[l] { c[l] } else { m[l] };
        }
    }
    let max = chunks
        .remainder()
        .iter()
        .chain(&m)
        .fold(f32::NEG_INFINITY, |a, v| if *v > a { *v } else { a });
    for sc in live.iter_mut() {
        *sc -= max;
    }
    exp_in_place(live);
    let total = sum(live, |v| v);
    let inv_total = 1.0 / total;
    for sc in live.iter_mut() {
        *sc *= inv_total;
    }
    rest.fill(0.0);
}

/// `out[d · width + j] = src[j · stride + d]` for `j < rows`, `d < cols`, and zero for
/// `rows ≤ j < width`: `rows` rows of `src` laid out as the columns of a panel.
#[inline]
pub(crate) fn transpose_rows(
    src: &[f32],
    stride: usize,
    (rows, cols): (usize, usize),
    width: usize,
    out: &mut [f32],
) {
    let src = &src[..(rows.max(1) - 1) * stride + cols];
    for (d, dst) in out[..cols * width].chunks_exact_mut(width).enumerate() {
        let (live, zero) = dst.split_at_mut(rows);
        for (j, o) in live.iter_mut().enumerate() {
            *o = src[j * stride + d];
        }
        zero.fill(0.0);
    }
}

/// LayerNorm of one row `x` into `out` with weight `w` and bias `b`: the mean and the
/// variance as 32 partial sums each, the same on every target.
#[inline]
pub(crate) fn layer_norm(x: &[f32], w: &[f32], b: &[f32], eps: f32, out: &mut [f32]) {
    let (mean, inv) = layer_norm_stats(x, eps);
    for (((o, v), w), b) in out.iter_mut().zip(x).zip(w).zip(b) {
        *o = (v - mean) * inv * w + b;
    }
}

/// [`layer_norm`]'s mean of `x` and `1 / √(var + eps)`.
#[inline]
fn layer_norm_stats(x: &[f32], eps: f32) -> (f32, f32) {
    let n = x.len() as f32;
    let mean = sum(x, |v| v) / n;
    let var = sum(x, |v| (v - mean) * (v - mean)) / n;
    (mean, 1.0 / libm::sqrtf(var + eps))
}

/// [`layer_norm`] with `out` the row `x` itself.
#[inline]
pub(crate) fn layer_norm_in_place(x: &mut [f32], w: &[f32], b: &[f32], eps: f32) {
    let (mean, inv) = layer_norm_stats(x, eps);
    for ((v, w), b) in x.iter_mut().zip(w).zip(b) {
        *v = (*v - mean) * inv * w + b;
    }
}

/// Causal attention of one query `q` (`hd` values) over the keys and values `kv` (rows
/// `0 .. scores.len()`, each `2·att` wide: keys then values; this head's at `offset`) into
/// `out`, with `dot` the kernel's dot product.
#[inline]
pub(crate) fn attend(
    q: &[f32],
    kv: &[f32],
    head: Head,
    scores: &mut [f32],
    out: &mut [f32],
    dot: impl Fn(&[f32], &[f32]) -> f32,
) {
    let Head { offset, att } = head;
    let hd = q.len();
    let scale = libm::sqrtf(hd as f32);
    let mut max = f32::NEG_INFINITY;
    for (key, sc) in scores.iter_mut().enumerate() {
        let k = &kv[key * 2 * att + offset..][..hd];
        *sc = dot(q, k) / scale;
        max = max.max(*sc);
    }
    let mut total = 0.0f32;
    for sc in scores.iter_mut() {
        *sc = libm::expf(*sc - max);
        total += *sc;
    }
    for sc in scores.iter_mut() {
        *sc /= total;
    }
    // Each output is Σ_key p·v in key order from 0; COLS outputs at a time stay in registers.
    const COLS: usize = 32;
    for (c, out) in out.chunks_mut(COLS).enumerate() {
        let mut acc = [0.0f32; COLS];
        let (w, at) = (out.len(), att + offset + c * COLS);
        if w == COLS {
            for (key, p) in scores.iter().enumerate() {
                let v: &[f32; COLS] = kv[key * 2 * att + at..][..COLS]
                    .try_into()
                    .expect("COLS values");
                for l in 0..COLS {
                    acc[l] += p * v[l];
                }
            }
        } else {
            for (key, p) in scores.iter().enumerate() {
                let v = &kv[key * 2 * att + at..][..w];
                for (a, v) in acc.iter_mut().zip(v) {
                    *a += p * v;
                }
            }
        }
        out.copy_from_slice(&acc[..w]);
    }
}

pub(crate) fn block(rows: Rows<'_>, weights: WeightRows<'_>, mut out: Out<'_>) {
    let Rows { a, lda, m, k_len } = rows;
    let WeightRows { w, nr, bias } = weights;
    for i in 0..m {
        let row = &a[i * lda..i * lda + k_len];
        for j in 0..nr {
            out.put(i, j, dot(row, &w[j * k_len..(j + 1) * k_len]) + bias[j]);
        }
    }
}

pub(crate) fn nibbles(bytes: &[u8], zero: f32, s: f32, out: &mut [f32]) {
    for (pair, b) in out.chunks_exact_mut(2).zip(bytes) {
        pair[0] = ((b & 0x0f) as f32 - zero) * s;
        pair[1] = ((b >> 4) as f32 - zero) * s;
    }
    let n = out.len();
    if n % 2 == 1 {
        out[n - 1] = ((bytes[n / 2] & 0x0f) as f32 - zero) * s;
    }
}

pub(crate) fn halves(bytes: &[u8], out: &mut [f32]) {
    for (o, h) in out.iter_mut().zip(bytes.chunks_exact(2)) {
        *o = crate::f16::f16_to_f32(u16::from_le_bytes([h[0], h[1]]));
    }
}

pub(crate) fn nibble_groups(
    bytes: &[u8],
    scales: &[u8],
    zeros: Option<&[u8]>,
    group: usize,
    out: &mut [f32],
) {
    for_each_group(bytes, scales, zeros, group, out, nibbles);
}

/// Splits a row of 4-bit groups into `(codes, zero, scale, out)` runs for `decode`: the one
/// walk over groups every kernel's `nibble_groups` shares.
#[inline(always)]
pub(crate) fn for_each_group(
    bytes: &[u8],
    scales: &[u8],
    zeros: Option<&[u8]>,
    group: usize,
    out: &mut [f32],
    mut decode: impl FnMut(&[u8], f32, f32, &mut [f32]),
) {
    for (g, chunk) in out.chunks_mut(group).enumerate() {
        let s = crate::f16::f16_to_f32(u16::from_le_bytes([scales[2 * g], scales[2 * g + 1]]));
        let zero = zeros.map_or(8.0, |z| z[g] as f32);
        let b = &bytes[g * group / 2..(g * group + chunk.len()).div_ceil(2)];
        decode(b, zero, s, chunk);
    }
}

/// Round half to even for |v| < 2²²: adding and subtracting 1.5·2²³ leaves the integer.
#[inline(always)]
pub(crate) fn round_even(v: f32) -> f32 {
    const MAGIC: f32 = 12_582_912.0;
    (v + MAGIC) - MAGIC
}

#[inline]
pub(crate) fn quantize_q8(x: &[f32], codes: &mut [i8], scales: &mut [f32]) {
    for ((block, q), d) in x
        .chunks_exact(32)
        .zip(codes.chunks_exact_mut(32))
        .zip(scales.iter_mut())
    {
        // The largest |x| as 8 partial maxima (exact in any order), so it vectorises.
        let mut m = [0.0f32; LANES];
        for c in block.chunks_exact(LANES) {
            for l in 0..LANES {
                m[l] = m[l].max(c[l].abs());
            }
        }
        let amax = m.iter().fold(0.0f32, |a, v| a.max(*v));
        *d = amax / 127.0;
        let id = if amax > 0.0 { 127.0 / amax } else { 0.0 };
        for (q, v) in q.iter_mut().zip(block) {
            *q = round_even(v * id).clamp(-127.0, 127.0) as i32 as i8;
        }
    }
}

/// [`quantize_q8`] with the codes stored as unsigned bytes `code + 128` (bits `code ^ 0x80`),
/// the operand `vpdpbusd` takes.
#[inline]
pub(crate) fn quantize_q8_biased(x: &[f32], codes: &mut [i8], scales: &mut [f32]) {
    quantize_q8(x, codes, scales);
    for q in codes[..x.len()].iter_mut() {
        *q = (*q as u8 ^ 0x80) as i8;
    }
}

pub(crate) fn nibbles_i8(bytes: &[u8], zero: i8, out: &mut [i8]) {
    for (pair, b) in out.chunks_exact_mut(2).zip(bytes) {
        pair[0] = (b & 0x0f) as i8 - zero;
        pair[1] = (b >> 4) as i8 - zero;
    }
}

pub(crate) fn block_q8(rows: RowsQ8<'_>, weights: WeightRowsQ8<'_>, mut out: Out<'_>) {
    let RowsQ8 { qa, da, m, k_len } = rows;
    let WeightRowsQ8 { qw, dw, nr, bias } = weights;
    let nb = k_len / 32;
    for i in 0..m {
        for j in 0..nr {
            let mut acc = 0.0f32;
            for b in 0..nb {
                let a = &qa[i * k_len + 32 * b..i * k_len + 32 * b + 32];
                let w = &qw[j * k_len + 32 * b..j * k_len + 32 * b + 32];
                let dot: i32 = a.iter().zip(w).map(|(x, y)| *x as i32 * *y as i32).sum();
                acc += da[i * nb + b] * dw[j * nb + b] * dot as f32;
            }
            out.put(i, j, acc + bias[j]);
        }
    }
}

/// Codes of `bits` bits (1–8), 8 at a time from one `bits`-byte little-endian word, as
/// `(code · step − offset) · scale` into `out` (a multiple of 8 long).
#[inline(always)]
pub(crate) fn codes(
    bits: u8,
    packed: &[u8],
    (step, offset, scale): (f32, f32, f32),
    out: &mut [f32],
) {
    match bits {
        1 => words::<1>(packed, out, step, offset, scale),
        2 => words::<2>(packed, out, step, offset, scale),
        3 => words::<3>(packed, out, step, offset, scale),
        4 => words::<4>(packed, out, step, offset, scale),
        5 => words::<5>(packed, out, step, offset, scale),
        6 => words::<6>(packed, out, step, offset, scale),
        7 => words::<7>(packed, out, step, offset, scale),
        _ => words::<8>(packed, out, step, offset, scale),
    }
}

#[inline(always)]
fn words<const B: usize>(packed: &[u8], out: &mut [f32], step: f32, offset: f32, scale: f32) {
    let mask = (1u64 << B) - 1;
    for (chunk, bytes) in out.chunks_exact_mut(8).zip(packed.chunks_exact(B)) {
        let mut word = [0u8; 8];
        word[..B].copy_from_slice(bytes);
        let word = u64::from_le_bytes(word);
        for (j, o) in chunk.iter_mut().enumerate() {
            let code = ((word >> (j * B)) & mask) as u8;
            *o = (code as f32 * step - offset) * scale;
        }
    }
}

/// [`codes`] over consecutive groups, each with its f16 scale and (asymmetric) zero point:
/// exactly `quant::dequantize_with` for every code.
#[inline(always)]
pub(crate) fn code_groups(groups: &super::CodeGroups<'_>, out: &mut [f32]) {
    match groups.bits {
        1 => walk_groups::<1>(groups, out),
        2 => walk_groups::<2>(groups, out),
        3 => walk_groups::<3>(groups, out),
        4 => walk_groups::<4>(groups, out),
        5 => walk_groups::<5>(groups, out),
        6 => walk_groups::<6>(groups, out),
        7 => walk_groups::<7>(groups, out),
        _ => walk_groups::<8>(groups, out),
    }
}

#[inline(always)]
fn walk_groups<const B: usize>(groups: &super::CodeGroups<'_>, out: &mut [f32]) {
    let g = groups.group;
    for (i, chunk) in out.chunks_mut(g).enumerate() {
        let h = u16::from_le_bytes([groups.scales[2 * i], groups.scales[2 * i + 1]]);
        let scale = crate::f16::f16_to_f32(h);
        let (step, offset) = match (groups.zeros, B) {
            (None, 1) => (2.0, 1.0),
            (None, _) => (1.0, (1u32 << (B - 1)) as f32),
            (Some(z), _) => (1.0, z[i] as f32),
        };
        let bytes = &groups.packed[i * g * B / 8..];
        let whole = chunk.len() / 8 * 8;
        words::<B>(bytes, &mut chunk[..whole], step, offset, scale);
        for (j, o) in chunk.iter_mut().enumerate().skip(whole) {
            let code = crate::quant::unpack(bytes, j, B as u8);
            *o = (code as f32 * step - offset) * scale;
        }
    }
}

/// Set bits among the first `len` bits of `words` (least significant first).
#[inline]
#[cfg(target_arch = "x86_64")]
pub(crate) fn set_bits(words: &[u64], len: usize) -> usize {
    let (full, rest) = (len / 64, len % 64);
    let mut n: usize = words[..full].iter().map(|w| w.count_ones() as usize).sum();
    if rest > 0 {
        n += (words[full] & ((1u64 << rest) - 1)).count_ones() as usize;
    }
    n
}

/// `values` (consecutive) placed at the set bits of `words` in `out`, zeros elsewhere.
pub(crate) fn expand(values: &[f32], words: &[u64], out: &mut [f32]) {
    out.fill(0.0);
    let mut k = 0;
    for (w, &word) in words.iter().enumerate().take(out.len().div_ceil(64)) {
        let lanes = (out.len() - 64 * w).min(64);
        let mut word = if lanes == 64 {
            word
        } else {
            word & ((1u64 << lanes) - 1)
        };
        while word != 0 {
            out[64 * w + word.trailing_zeros() as usize] = values[k];
            k += 1;
            word &= word - 1;
        }
    }
}

#[cfg(test)]
mod exp_tests {
    #[test]
    fn exp_is_within_two_ulp_of_libm() {
        let mut x: [f32; 2001] = core::array::from_fn(|i| -100.0 + i as f32 * 0.05);
        let want = x.map(libm::expf);
        super::exp_in_place(&mut x);
        for (i, (got, want)) in x.iter().zip(&want).enumerate() {
            let v = -100.0 + i as f32 * 0.05;
            if v < -87.0 {
                assert_eq!(*got, 0.0);
                continue;
            }
            let ulp = (got.to_bits() as i64 - want.to_bits() as i64).abs();
            assert!(ulp <= 2, "e^{v}: {got} vs {want} ({ulp} ulp)");
        }
    }
}
