//! A scalar model of the AVX-512F and AVX-512 VNNI intrinsics `avx512.rs` uses, with the
//! instructions' semantics (fused multiply-add rounded once, masked loads that do not touch
//! masked-off lanes, `vpdpbusd`'s unsigned × signed bytes summed into wrapping i32 lanes), so
//! that the AVX-512 kernels are compiled and tested on CPUs without AVX-512.
#![allow(non_camel_case_types, unsafe_code)]

/// Sixteen f32 lanes.
#[derive(Debug, Clone, Copy)]
pub(crate) struct __m512([f32; 16]);

/// Sixty-four bytes, read as sixteen i32 lanes.
#[derive(Debug, Clone, Copy)]
pub(crate) struct __m512i([i32; 16]);

/// Sixteen bytes.
#[derive(Debug, Clone, Copy)]
pub(crate) struct __m128i([u8; 16]);

fn map2(a: __m512, b: __m512, f: impl Fn(f32, f32) -> f32) -> __m512 {
    __m512(core::array::from_fn(|i| f(a.0[i], b.0[i])))
}

/// `VXORPS` of a register with itself.
pub(crate) fn _mm512_setzero_ps() -> __m512 {
    __m512([0.0; 16])
}

/// `VBROADCASTSS`.
pub(crate) fn _mm512_set1_ps(v: f32) -> __m512 {
    __m512([v; 16])
}

/// `VPBROADCASTD`.
pub(crate) fn _mm512_set1_epi32(v: i32) -> __m512i {
    __m512i([v; 16])
}

/// `VADDPS`.
pub(crate) fn _mm512_add_ps(a: __m512, b: __m512) -> __m512 {
    map2(a, b, |x, y| x + y)
}

/// `VMULPS`.
pub(crate) fn _mm512_mul_ps(a: __m512, b: __m512) -> __m512 {
    map2(a, b, |x, y| x * y)
}

/// `VFMADD231PS`: `a · b + c` per lane, rounded once.
pub(crate) fn _mm512_fmadd_ps(a: __m512, b: __m512, c: __m512) -> __m512 {
    __m512(core::array::from_fn(|i| libm::fmaf(a.0[i], b.0[i], c.0[i])))
}

/// `VANDPS` with the sign bit cleared: |a| per lane.
pub(crate) fn _mm512_abs_ps(a: __m512) -> __m512 {
    __m512(a.0.map(f32::abs))
}

/// `VMAXPS`: the second operand unless the first is greater (so NaN in either gives the
/// second).
pub(crate) fn _mm512_max_ps(a: __m512, b: __m512) -> __m512 {
    map2(a, b, |x, y| if x > y { x } else { y })
}

/// The largest lane (a shuffle-and-`VMAXPS` sequence; exact in any order).
pub(crate) fn _mm512_reduce_max_ps(a: __m512) -> f32 {
    a.0.iter()
        .fold(f32::NEG_INFINITY, |m, &v| if v > m { v } else { m })
}

/// `VCVTPS2DQ` with the default rounding, to nearest even; NaN and values out of the i32
/// range give the "integer indefinite" `i32::MIN`, as the instruction does.
pub(crate) fn _mm512_cvtps_epi32(a: __m512) -> __m512i {
    __m512i(a.0.map(|v| {
        let r = super::portable::round_even(v);
        // NaN is in no range.
        if !(-2_147_483_648.0..2_147_483_648.0).contains(&r) {
            i32::MIN
        } else {
            r as i32
        }
    }))
}

/// `VPADDD`, wrapping.
pub(crate) fn _mm512_add_epi32(a: __m512i, b: __m512i) -> __m512i {
    __m512i(core::array::from_fn(|i| a.0[i].wrapping_add(b.0[i])))
}

/// `VPMOVDB`: the low byte of each i32 lane.
pub(crate) fn _mm512_cvtepi32_epi8(a: __m512i) -> __m128i {
    __m128i(a.0.map(|v| v as u8))
}

/// `VMOVDQU` store of sixteen bytes, any alignment.
///
/// # Safety
/// `p` points to sixteen writable bytes.
pub(crate) unsafe fn _mm_storeu_si128(p: *mut __m128i, v: __m128i) {
    // SAFETY: the caller guarantees sixteen writable bytes at `p`.
    unsafe { core::ptr::write_unaligned(p as *mut [u8; 16], v.0) }
}

/// `VCVTDQ2PS`, round to nearest even (exact below 2²⁴).
pub(crate) fn _mm512_cvtepi32_ps(a: __m512i) -> __m512 {
    __m512(a.0.map(|v| v as f32))
}

/// `VPDPBUSD`: each i32 lane of `src` plus the four products of `a`'s unsigned bytes and
/// `b`'s signed bytes in that lane, wrapping.
pub(crate) fn _mm512_dpbusd_epi32(src: __m512i, a: __m512i, b: __m512i) -> __m512i {
    __m512i(core::array::from_fn(|i| {
        let (x, y) = (a.0[i].to_le_bytes(), b.0[i].to_le_bytes());
        (0..4).fold(src.0[i], |acc, t| {
            acc.wrapping_add(x[t] as i32 * y[t] as i8 as i32)
        })
    }))
}

/// `VMOVUPS` load, any alignment.
///
/// # Safety
/// `p` points to sixteen readable f32.
pub(crate) unsafe fn _mm512_loadu_ps(p: *const f32) -> __m512 {
    // SAFETY: the caller guarantees sixteen readable f32 at `p`.
    __m512(unsafe { core::ptr::read_unaligned(p as *const [f32; 16]) })
}

/// `VMOVDQU32` load, any alignment.
///
/// # Safety
/// `p` points to sixty-four readable bytes.
pub(crate) unsafe fn _mm512_loadu_si512(p: *const __m512i) -> __m512i {
    // SAFETY: the caller guarantees sixty-four readable bytes at `p`.
    let bytes = unsafe { core::ptr::read_unaligned(p as *const [u8; 64]) };
    __m512i(core::array::from_fn(|i| {
        i32::from_le_bytes([
            bytes[4 * i],
            bytes[4 * i + 1],
            bytes[4 * i + 2],
            bytes[4 * i + 3],
        ])
    }))
}

/// `VMOVUPS` masked load: lanes whose mask bit is 0 are zero and their memory is not read.
///
/// # Safety
/// Every lane whose mask bit is 1 is readable at `p` plus its index.
pub(crate) unsafe fn _mm512_maskz_loadu_ps(mask: u16, p: *const f32) -> __m512 {
    __m512(core::array::from_fn(|i| {
        if mask >> i & 1 == 1 {
            // SAFETY: the caller guarantees the lanes the mask selects are readable.
            unsafe { core::ptr::read_unaligned(p.add(i)) }
        } else {
            0.0
        }
    }))
}

/// `VMOVUPS` store, any alignment.
///
/// # Safety
/// `p` points to sixteen writable f32.
pub(crate) unsafe fn _mm512_storeu_ps(p: *mut f32, v: __m512) {
    // SAFETY: the caller guarantees sixteen writable f32 at `p`.
    unsafe { core::ptr::write_unaligned(p as *mut [f32; 16], v.0) }
}

/// `VMOVUPS` masked store: only the lanes whose mask bit is 1 are written.
///
/// # Safety
/// Every lane whose mask bit is 1 is writable at `p` plus its index.
pub(crate) unsafe fn _mm512_mask_storeu_ps(p: *mut f32, mask: u16, v: __m512) {
    for (i, x) in v.0.iter().enumerate() {
        if mask >> i & 1 == 1 {
            // SAFETY: the caller guarantees the lanes the mask selects are writable.
            unsafe { core::ptr::write_unaligned(p.add(i), *x) }
        }
    }
}

/// `VEXPANDPS` load: the lanes whose mask bit is 1 take consecutive values from `p`, in
/// order; the others are zero. Only as many values as set bits are read.
///
/// # Safety
/// `p` points to `mask.count_ones()` readable f32.
pub(crate) unsafe fn _mm512_maskz_expandloadu_ps(mask: u16, p: *const f32) -> __m512 {
    let mut taken = 0;
    __m512(core::array::from_fn(|i| {
        if mask >> i & 1 == 1 {
            // SAFETY: the caller guarantees `mask.count_ones()` readable values at `p`.
            let v = unsafe { core::ptr::read_unaligned(p.add(taken)) };
            taken += 1;
            v
        } else {
            0.0
        }
    }))
}

/// `VSHUFF32X4`: 128-bit chunks `imm[1:0]`, `imm[3:2]` of `a`, then `imm[5:4]`, `imm[7:6]` of
/// `b`.
pub(crate) fn _mm512_shuffle_f32x4<const IMM: i32>(a: __m512, b: __m512) -> __m512 {
    let pick =
        |v: &__m512, chunk: i32, lane: usize| v.0[4 * ((IMM >> (2 * chunk)) & 3) as usize + lane];
    __m512(core::array::from_fn(|i| {
        let (chunk, lane) = ((i / 4) as i32, i % 4);
        if chunk < 2 {
            pick(&a, chunk, lane)
        } else {
            pick(&b, chunk, lane)
        }
    }))
}

/// `VPERMILPS` with an immediate: within each 128-bit chunk, lane `l` takes lane
/// `imm[2l + 1 : 2l]`.
pub(crate) fn _mm512_permute_ps<const IMM: i32>(a: __m512) -> __m512 {
    __m512(core::array::from_fn(|i| {
        let (base, lane) = (i / 4 * 4, i % 4);
        a.0[base + ((IMM >> (2 * lane)) & 3) as usize]
    }))
}

/// `VDIVPS`, correctly rounded.
pub(crate) fn _mm512_div_ps(a: __m512, b: __m512) -> __m512 {
    map2(a, b, |x, y| x / y)
}

/// The predicate "equal, ordered, quiet" of `VCMPPS`.
pub(crate) const _CMP_EQ_OQ: i32 = 0x00;
/// The predicate "greater than, ordered, quiet" of `VCMPPS`.
pub(crate) const _CMP_GT_OQ: i32 = 0x1e;

/// `VCMPPS` into a mask, with the two predicates the kernels use: the lanes where `a == b`
/// (`_CMP_EQ_OQ`) or `a > b` (`_CMP_GT_OQ`), false for NaN.
pub(crate) fn _mm512_cmp_ps_mask<const IMM: i32>(a: __m512, b: __m512) -> u16 {
    let holds = |x: f32, y: f32| match IMM {
        _CMP_EQ_OQ => x == y,
        _CMP_GT_OQ => x > y,
        _ => panic!("the model has only _CMP_EQ_OQ and _CMP_GT_OQ"),
    };
    (0..16).fold(0u16, |m, i| m | ((holds(a.0[i], b.0[i]) as u16) << i))
}

/// `VDIVPS` under a zeroing mask: `a / b` where `k` is set, 0 elsewhere.
pub(crate) fn _mm512_maskz_div_ps(k: u16, a: __m512, b: __m512) -> __m512 {
    __m512(core::array::from_fn(|i| {
        if k >> i & 1 == 1 {
            a.0[i] / b.0[i]
        } else {
            0.0
        }
    }))
}
