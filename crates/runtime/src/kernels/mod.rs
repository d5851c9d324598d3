//! The matrix kernels of the forward pass: a portable one and, on x86-64, an AVX2 + FMA one.
//!
//! Every linear layer is `C = A · Wᵀ (+ bias)` with `A` the activations of all tokens and `W`
//! stored `[out, in]`. The caller decodes [`NR`] rows of `W` to f32 (whatever their encoding)
//! and the kernel multiplies them with every token's row, so each weight is decoded once per
//! call and used by every token.

mod portable;
#[cfg(target_arch = "x86_64")]
mod x86;

/// Rows of `W` decoded and multiplied at a time.
pub const NR: usize = 4;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Isa {
    Portable,
    #[cfg(target_arch = "x86_64")]
    Avx2,
}

/// Which kernel runs the matrix products.
///
/// The AVX2 kernel computes the same sums with fused multiply-adds in another order: its
/// outputs differ from the portable kernel's by rounding only (relative 1e-5 on actions is the
/// tolerance the tests hold it to).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Kernel(Isa);

impl Kernel {
    /// The portable kernel (plain Rust; auto-vectorised where the target allows).
    pub const fn portable() -> Kernel {
        Kernel(Isa::Portable)
    }

    /// The AVX2 + FMA kernel, if this CPU has both (detected at run time with the `std`
    /// feature, at compile time from `target_feature` without it).
    pub fn avx2() -> Option<Kernel> {
        #[cfg(target_arch = "x86_64")]
        {
            if x86::available() {
                return Some(Kernel(Isa::Avx2));
            }
        }
        None
    }

    /// The fastest kernel this CPU runs.
    pub fn best() -> Kernel {
        Kernel::avx2().unwrap_or(Kernel::portable())
    }

    /// A short name (`portable`, `avx2`).
    pub fn name(&self) -> &'static str {
        match self.0 {
            Isa::Portable => "portable",
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => "avx2",
        }
    }

    /// `c[i·ldc + j] = (accumulate ? c[i·ldc + j] : 0) + bias[j] + Σₖ a[i·lda + k] · w[j·k_len + k]`
    /// for `i < m`, `j < nr`, `k < k_len`.
    #[allow(clippy::too_many_arguments)]
    #[inline]
    pub(crate) fn block(
        &self,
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
        debug_assert!(nr <= NR && w.len() >= nr * k_len);
        match self.0 {
            Isa::Portable => portable::block(a, lda, m, k_len, w, nr, bias, c, ldc, accumulate),
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => x86::block(a, lda, m, k_len, w, nr, bias, c, ldc, accumulate),
        }
    }

    /// `out[i] = (code_i − zero) · s` for the 4-bit codes packed two a byte in `bytes`
    /// (low nibble first): [`crate::quant::dequantize`] for 4 bits, bit for bit.
    #[inline]
    pub(crate) fn nibbles(&self, bytes: &[u8], zero: f32, s: f32, out: &mut [f32]) {
        match self.0 {
            Isa::Portable => portable::nibbles(bytes, zero, s, out),
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => x86::nibbles(bytes, zero, s, out),
        }
    }

    /// [`Kernel::nibbles`] over consecutive groups of `group` codes, each with its f16 scale
    /// (`scales`, little-endian) and, when asymmetric, its zero point (else 8).
    #[inline]
    pub(crate) fn nibble_groups(
        &self,
        bytes: &[u8],
        scales: &[u8],
        zeros: Option<&[u8]>,
        group: usize,
        out: &mut [f32],
    ) {
        match self.0 {
            Isa::Portable => portable::nibble_groups(bytes, scales, zeros, group, out),
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => x86::nibble_groups(bytes, scales, zeros, group, out),
        }
    }

    /// Converts little-endian f16 values (`2 · out.len()` bytes) to f32, exactly.
    #[inline]
    pub(crate) fn halves(&self, bytes: &[u8], out: &mut [f32]) {
        match self.0 {
            Isa::Portable => portable::halves(bytes, out),
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => x86::halves(bytes, out),
        }
    }

    /// Dot product of two equal-length slices.
    #[inline]
    pub(crate) fn dot(&self, a: &[f32], b: &[f32]) -> f32 {
        match self.0 {
            Isa::Portable => portable::dot(a, b),
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => x86::dot(a, b),
        }
    }
}
