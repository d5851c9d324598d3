//! A scalar model of the NEON intrinsics `neon.rs` uses, with the instructions' exact
//! semantics, so that the NEON kernel is compiled and tested on machines that are not aarch64.
#![allow(non_camel_case_types, unsafe_code)]

/// Four f32 lanes.
#[derive(Debug, Clone, Copy)]
pub(crate) struct float32x4_t([f32; 4]);

/// `LD1 {v.4s}`: four f32 from memory, any alignment.
///
/// # Safety
/// `p` points to four readable f32.
pub(crate) unsafe fn vld1q_f32(p: *const f32) -> float32x4_t {
    // SAFETY: the caller guarantees four readable f32 at `p`.
    float32x4_t(unsafe { core::ptr::read_unaligned(p as *const [f32; 4]) })
}

/// `FMLA`: `a + b · c` per lane, rounded once.
pub(crate) fn vfmaq_f32(a: float32x4_t, b: float32x4_t, c: float32x4_t) -> float32x4_t {
    float32x4_t(core::array::from_fn(|i| b.0[i].mul_add(c.0[i], a.0[i])))
}

/// `FADD` per lane.
pub(crate) fn vaddq_f32(a: float32x4_t, b: float32x4_t) -> float32x4_t {
    float32x4_t(core::array::from_fn(|i| a.0[i] + b.0[i]))
}

/// `DUP`: one value in every lane.
pub(crate) fn vdupq_n_f32(v: f32) -> float32x4_t {
    float32x4_t([v; 4])
}

/// `FADDP` twice: `(a₀ + a₁) + (a₂ + a₃)`.
pub(crate) fn vaddvq_f32(a: float32x4_t) -> f32 {
    (a.0[0] + a.0[1]) + (a.0[2] + a.0[3])
}
