//! Uniform quantization, defined once: how scales and zero points are chosen, how a value is
//! rounded to a code, how a code is dequantized and how codes are packed.
//!
//! dt-compress quantizes through these functions and dequantizes through [`dequantize`], so
//! the weights it evaluates in candle are bit for bit the ones this runtime computes.
//!
//! **Rules.** A group is the set of values sharing one scale (a whole tensor, a row, or a run
//! of `G` values of a row). Scales are stored as f16: the scale is computed in f32, rounded to
//! the nearest f16 (ties to even), and the codes are chosen against that rounded scale.
//! Rounding is to nearest, halves away from zero (`libm::roundf`), then clamped to the range.
//!
//! | scheme | bits | scale `s` | code `q` | value |
//! |---|---|---|---|---|
//! | symmetric | 1 | mean of \|w\| | 1 if w ≥ 0 else 0 | `s` if q = 1 else `-s` |
//! | symmetric | 2–8 | max \|w\| / (2^(b−1) − 1) | clamp(round(w/s), −2^(b−1), 2^(b−1) − 1) + 2^(b−1) | (q − 2^(b−1)) · s |
//! | asymmetric | 1–8 | (hi − lo) / (2^b − 1), lo = min(0, min w), hi = max(0, max w) | clamp(round(w/s) + z, 0, 2^b − 1), z = clamp(round(−lo/s), 0, 2^b − 1) | (q − z) · s |
//!
//! A zero scale (an all-zero group) gives codes that dequantize to 0. The asymmetric range
//! always holds 0, so pruned weights stay exactly 0.

pub use crate::encoding::packed_len;
use crate::encoding::Scheme;
use crate::f16::{f16_to_f32, f32_to_f16};
use crate::Error;

/// The scale (as f16 bits) and zero point of one group.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GroupParams {
    /// The scale, as IEEE half-precision bits.
    pub scale: u16,
    /// The zero point (0 for symmetric schemes).
    pub zero: u8,
}

/// Largest code for `bits`.
#[inline]
pub fn max_code(bits: u8) -> u8 {
    ((1u16 << bits) - 1) as u8
}

/// Chooses the scale and zero point of a group of `values` (all finite).
pub fn choose_params(values: &[f32], bits: u8, scheme: Scheme) -> Result<GroupParams, Error> {
    if !(1..=8).contains(&bits) {
        return Err(Error::Unencodable("bit width must be 1 to 8"));
    }
    if values.iter().any(|v| !v.is_finite()) {
        return Err(Error::Unencodable("a weight is NaN or infinite"));
    }
    // The asymmetric range always holds 0, so zero stays exact.
    let lo = values.iter().fold(0.0f32, |m, v| m.min(*v));
    let hi = values.iter().fold(0.0f32, |m, v| m.max(*v));
    let raw = match (scheme, bits) {
        (Scheme::Symmetric, 1) => {
            let sum: f64 = values.iter().map(|v| v.abs() as f64).sum();
            if values.is_empty() {
                0.0
            } else {
                (sum / values.len() as f64) as f32
            }
        }
        (Scheme::Symmetric, _) => hi.max(-lo) / ((1u32 << (bits - 1)) - 1) as f32,
        (Scheme::Asymmetric, _) => (hi - lo) / max_code(bits) as f32,
    };
    let scale = f32_to_f16(raw);
    let s = f16_to_f32(scale);
    if !s.is_finite() {
        return Err(Error::Unencodable("a group's scale exceeds the f16 range"));
    }
    let zero = match scheme {
        Scheme::Asymmetric if s > 0.0 => {
            libm::roundf(-lo / s).clamp(0.0, max_code(bits) as f32) as u8
        }
        _ => 0,
    };
    Ok(GroupParams { scale, zero })
}

/// The code of `w` in a group with `params`.
#[inline]
pub fn quantize(w: f32, params: GroupParams, bits: u8, scheme: Scheme) -> u8 {
    let s = f16_to_f32(params.scale);
    match (scheme, bits) {
        (Scheme::Symmetric, 1) => (w >= 0.0) as u8,
        (Scheme::Symmetric, _) => {
            let off = 1i32 << (bits - 1);
            if s == 0.0 {
                return off as u8;
            }
            let q = libm::roundf(w / s).clamp(-(off as f32), (off - 1) as f32) as i32;
            (q + off) as u8
        }
        (Scheme::Asymmetric, _) => {
            if s == 0.0 {
                return params.zero;
            }
            let q = libm::roundf(w / s) + params.zero as f32;
            q.clamp(0.0, max_code(bits) as f32) as u8
        }
    }
}

/// The value of `code` in a group with `params`: the one definition every path uses.
#[inline]
pub fn dequantize(code: u8, params: GroupParams, bits: u8, scheme: Scheme) -> f32 {
    let s = f16_to_f32(params.scale);
    dequantize_with(code, s, params.zero, bits, scheme)
}

/// [`dequantize`] with the scale already converted to f32 (the kernels' inner loop).
#[inline(always)]
pub(crate) fn dequantize_with(code: u8, s: f32, zero: u8, bits: u8, scheme: Scheme) -> f32 {
    match (scheme, bits) {
        (Scheme::Symmetric, 1) => {
            if code & 1 == 1 {
                s
            } else {
                -s
            }
        }
        (Scheme::Symmetric, _) => (code as i32 - (1i32 << (bits - 1))) as f32 * s,
        (Scheme::Asymmetric, _) => (code as i32 - zero as i32) as f32 * s,
    }
}

/// Packs `codes` of `bits` each into `out` (length [`packed_len`]), least significant bit
/// first: code `i` occupies bits `i·b .. (i+1)·b` of the little-endian bit stream.
pub fn pack(codes: &[u8], bits: u8, out: &mut [u8]) {
    out.fill(0);
    for (i, &code) in codes.iter().enumerate() {
        let bit = i * bits as usize;
        let (byte, shift) = (bit / 8, bit % 8);
        let v = ((code & max_code(bits)) as u16) << shift;
        out[byte] |= v as u8;
        if shift + bits as usize > 8 {
            out[byte + 1] |= (v >> 8) as u8;
        }
    }
}

/// The code at index `i` of a packed stream.
#[inline(always)]
pub fn unpack(packed: &[u8], i: usize, bits: u8) -> u8 {
    let bit = i * bits as usize;
    let (byte, shift) = (bit / 8, bit % 8);
    let mut v = (packed[byte] as u16) >> shift;
    if shift + bits as usize > 8 {
        v |= (packed[byte + 1] as u16) << (8 - shift);
    }
    (v as u8) & max_code(bits)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::f16::round_to_f16;

    fn values(seed: u32, n: usize) -> impl Iterator<Item = f32> {
        let mut s = seed.wrapping_mul(2_654_435_761) | 1;
        (0..n).map(move |_| {
            s ^= s << 13;
            s ^= s >> 17;
            s ^= s << 5;
            (s as f32 / u32::MAX as f32) * 2.0 - 1.0
        })
    }

    #[test]
    fn pack_round_trips_every_width() {
        for bits in 1..=8u8 {
            for n in [1usize, 2, 3, 7, 8, 9, 31, 32, 33, 100] {
                let codes: [u8; 100] = core::array::from_fn(|i| {
                    ((i * 37 + bits as usize * 11) as u8) & max_code(bits)
                });
                let codes = &codes[..n];
                let mut packed = [0u8; 100];
                let packed = &mut packed[..packed_len(n, bits)];
                pack(codes, bits, packed);
                for (i, &c) in codes.iter().enumerate() {
                    assert_eq!(unpack(packed, i, bits), c, "bits {bits} n {n} i {i}");
                }
            }
        }
    }

    /// Golden vectors: the packing must never change (blobs in the field depend on it).
    #[test]
    fn packing_golden_vectors() {
        let mut out = [0u8; 4];
        pack(&[1, 2, 3, 15, 0, 7, 8, 9], 4, &mut out);
        assert_eq!(out, [0x21, 0xf3, 0x70, 0x98]);
        let mut out = [0u8; 3];
        pack(&[5, 1, 7, 2, 6, 3, 0, 4], 3, &mut out);
        // Codes 5 1 7 2 6 3 0 4 at 3 bits, least significant bit first, cross byte edges.
        assert_eq!(out, [0b1100_1101, 0b1110_0101, 0b1000_0001]);
        let mut out = [0u8; 1];
        pack(&[1, 0, 1, 1, 0, 0, 0, 1], 1, &mut out);
        assert_eq!(out, [0b1000_1101]);
        let p = choose_params(&[0.7, -0.35, 0.1, 0.0], 4, Scheme::Symmetric).unwrap();
        assert_eq!(
            p,
            GroupParams {
                scale: f32_to_f16(0.1),
                zero: 0
            }
        );
        let codes: [u8; 4] =
            core::array::from_fn(|i| quantize([0.7, -0.35, 0.1, 0.0][i], p, 4, Scheme::Symmetric));
        assert_eq!(codes, [15, 4, 9, 8]);
    }

    #[test]
    fn error_is_within_half_a_step() {
        for bits in 2..=8u8 {
            for scheme in [Scheme::Symmetric, Scheme::Asymmetric] {
                for seed in 0..20 {
                    let group: [f32; 32] = {
                        let mut it = values(seed + bits as u32 * 100, 32);
                        core::array::from_fn(|_| it.next().unwrap() * (seed + 1) as f32)
                    };
                    let p = choose_params(&group, bits, scheme).unwrap();
                    let s = f16_to_f32(p.scale);
                    for &w in &group {
                        let d = dequantize(quantize(w, p, bits, scheme), p, bits, scheme);
                        // Half a step, plus what rounding the scale to f16 can move the top code.
                        let bound = 0.5 * s + w.abs() * 1.0e-3 + 1e-6;
                        assert!((d - w).abs() <= bound, "bits {bits} {scheme:?} w {w} d {d}");
                    }
                }
            }
        }
    }

    #[test]
    fn one_bit_is_sign_times_mean_magnitude() {
        let group = [0.5f32, -1.5, 2.0, -0.0];
        let p = choose_params(&group, 1, Scheme::Symmetric).unwrap();
        assert_eq!(f16_to_f32(p.scale), round_to_f16(1.0));
        let d: [f32; 4] = core::array::from_fn(|i| {
            dequantize(
                quantize(group[i], p, 1, Scheme::Symmetric),
                p,
                1,
                Scheme::Symmetric,
            )
        });
        // -0.0 >= 0.0, so it takes the positive code.
        assert_eq!(d, [1.0, -1.0, 1.0, 1.0]);
    }

    #[test]
    fn asymmetric_keeps_zero_exact() {
        for bits in 1..=8u8 {
            let group = [0.0f32, 0.3, 0.9, 0.0, 0.1];
            let p = choose_params(&group, bits, Scheme::Asymmetric).unwrap();
            let d = dequantize(
                quantize(0.0, p, bits, Scheme::Asymmetric),
                p,
                bits,
                Scheme::Asymmetric,
            );
            assert_eq!(d, 0.0, "bits {bits}");
        }
    }

    #[test]
    fn zero_group_dequantizes_to_zero() {
        for bits in 1..=8u8 {
            for scheme in [Scheme::Symmetric, Scheme::Asymmetric] {
                let p = choose_params(&[0.0; 4], bits, scheme).unwrap();
                let d = dequantize(quantize(0.0, p, bits, scheme), p, bits, scheme);
                assert_eq!(d.abs(), 0.0);
            }
        }
    }

    #[test]
    fn refuses_non_finite_and_huge() {
        assert!(choose_params(&[f32::NAN], 4, Scheme::Symmetric).is_err());
        assert!(choose_params(&[1.0e9], 4, Scheme::Symmetric).is_err());
        assert!(choose_params(&[1.0], 9, Scheme::Symmetric).is_err());
    }
}
