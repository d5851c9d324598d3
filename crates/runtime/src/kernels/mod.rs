//! The matrix kernels of the forward pass: portable and NEON ones that multiply rows, and on
//! x86-64 AVX2, AVX-VNNI, AVX-512F and AVX-512 VNNI ones that multiply panels.
//!
//! Every linear layer is `C = A · Wᵀ (+ bias)` with `A` the activations of all tokens and `W`
//! stored `[out, in]`. A row kernel gets [`NR`] rows of `W` decoded to f32 (whatever their
//! encoding) and multiplies them with every token's row; a panel kernel gets
//! [`Kernel::panel_width`] rows laid out `[k][width]` (decoded per product, or packed once), so
//! each weight is decoded at most once per product and used by every token.

#[cfg(target_arch = "x86_64")]
pub(crate) mod avx512;
#[cfg(all(test, target_arch = "x86_64"))]
mod avx512_model;
#[cfg(all(test, target_arch = "x86_64"))]
mod checks;
#[cfg(any(target_arch = "aarch64", test))]
mod neon;
#[cfg(all(test, not(target_arch = "aarch64")))]
mod neon_model;
mod portable;
#[cfg(target_arch = "x86_64")]
mod x86;

/// A run of whole quantization groups of one row: codes of `bits` bits packed from the first
/// group's first code, one f16 scale (little-endian bytes) and, asymmetric, one zero point per
/// group of `group` codes (a multiple of 8, so every group starts on a byte).
#[derive(Debug, Clone, Copy)]
pub(crate) struct CodeGroups<'a> {
    pub bits: u8,
    pub packed: &'a [u8],
    pub scales: &'a [u8],
    pub zeros: Option<&'a [u8]>,
    pub group: usize,
}

/// Rows of `W` decoded and multiplied at a time.
pub const NR: usize = 4;

/// A set of token rows of the stacked contexts: row `i` of the set is row
/// `first + i · step` of the matrix.
#[derive(Debug, Clone, Copy)]
pub(crate) struct RowSet {
    pub(crate) first: usize,
    pub(crate) step: usize,
    pub(crate) count: usize,
}

impl RowSet {
    pub(crate) fn row(&self, i: usize) -> usize {
        self.first + i * self.step
    }
}

/// One attention head's columns in rows of keys then values: its keys from `offset`, its
/// values `att` (every head's width) further on.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Head {
    pub offset: usize,
    pub att: usize,
}

/// The left operand of a row product: `m` rows of `k_len` values, row `i` at `a[i·lda..]`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Rows<'a> {
    pub a: &'a [f32],
    pub lda: usize,
    pub m: usize,
    pub k_len: usize,
}

/// The right operand of a row product: `nr` (at most [`NR`]) weight rows of `k_len` values
/// each, row `j` at `w[j·k_len..]`, and a bias for each.
#[derive(Debug, Clone, Copy)]
pub(crate) struct WeightRows<'a> {
    pub w: &'a [f32],
    pub nr: usize,
    pub bias: &'a [f32; NR],
}

/// The int8 left operand: `m` rows of `k_len` codes (`qa`), one scale per 32 of them (`da`).
#[derive(Debug, Clone, Copy)]
pub(crate) struct RowsQ8<'a> {
    pub qa: &'a [i8],
    pub da: &'a [f32],
    pub m: usize,
    pub k_len: usize,
}

/// The int8 right operand: `nr` weight rows of `k_len` codes (`qw`), one scale per 32 of them
/// (`dw`), and a bias for each.
#[derive(Debug, Clone, Copy)]
pub(crate) struct WeightRowsQ8<'a> {
    pub qw: &'a [i8],
    pub dw: &'a [f32],
    pub nr: usize,
    pub bias: &'a [f32; NR],
}

/// Where a product's results go: output `(i, j)` at `c[i·ldc + j]`, added to what is there
/// with `accumulate`, else written over it.
#[derive(Debug)]
pub(crate) struct Out<'a> {
    pub c: &'a mut [f32],
    pub ldc: usize,
    pub accumulate: bool,
}

impl Out<'_> {
    /// Output `(i, j)` becomes `v` (or gains it).
    #[inline(always)]
    pub fn put(&mut self, i: usize, j: usize, v: f32) {
        let o = &mut self.c[i * self.ldc + j];
        *o = if self.accumulate { *o + v } else { v };
    }
}

/// The most outputs any kernel computes in one product ([`Kernel::panel_outputs`]).
pub(crate) const MAX_PANEL: usize = 64;

/// One panel product: `c[i·ldc + j] (+)= bias[j] + Σₖ a[i·lda + k] · panel[k·width + j]` for
/// `i < m`, `j < nr`, `k < k_len`, `width` the kernel's [`Kernel::panel_width`]; outputs
/// `j ≥ width` (up to [`Kernel::panel_outputs`]) from a second panel, `stride` values on:
/// `panel[stride + k·width + j − width]`.
#[derive(Debug)]
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
pub(crate) struct PanelProduct<'a> {
    pub a: &'a [f32],
    pub lda: usize,
    pub m: usize,
    pub k_len: usize,
    /// `k_len · width` values, columns past `nr` zero (and a second panel `stride` on
    /// when `nr > width`).
    pub panel: &'a [f32],
    /// At least `width` values (`2 · width` for two panels).
    pub bias: &'a [f32],
    pub nr: usize,
    /// Where the second panel starts, and where a packed tensor's next panel does (which a
    /// kernel may prefetch): 0 when there is neither.
    pub stride: usize,
}

/// Codes of 4 consecutive inputs of one output channel, side by side for `width` channels:
/// an int8 panel's layout is `[k / 32][8][width][4]` i8 values.
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
pub(crate) const fn q8_panel_index(width: usize, k: usize, j: usize) -> usize {
    ((k / 4) * width + j) * 4 + k % 4
}

/// One int8 panel product of a kernel's `width` lanes: for `i < m`, `j < nr`,
/// `c[i·ldc + j] (+)= bias[j] + Σ_b da[i·nb + b] · dw[b·width + j] · Σ_{t<32} qa[i][32b+t] · w[j][32b+t]`,
/// `nb = k_len / 32`, the weights in `panel` ([`q8_panel_index`]) and
/// `wsum128[b·width + j] = −128 · Σ_t w[j][32b+t]`, an i32 whose bits sit in an f32 slot (the
/// scratch is f32): the correction for multiplying the activations as unsigned bytes
/// `qa + 128`, the value each block's integer sum starts from. `qa` holds those unsigned
/// bytes (`code ^ 0x80` as bits), as [`Kernel::quantize_q8_biased`] writes them.
#[derive(Debug)]
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
pub(crate) struct PanelQ8<'a> {
    pub qa: &'a [i8],
    pub da: &'a [f32],
    pub m: usize,
    pub k_len: usize,
    pub panel: &'a [i8],
    pub dw: &'a [f32],
    pub wsum128: &'a [f32],
    /// At least `width` values.
    pub bias: &'a [f32],
    pub nr: usize,
    /// The largest |code| of the panel (AVX2 sums 8 products of codes up to 8 in i16).
    pub max_code: u32,
}

/// The scalar meaning of an int8 panel product of `width` lanes (the same operations in the
/// same order), for tests.
#[cfg(all(test, target_arch = "x86_64"))]
pub(crate) fn panel_q8_model(
    p: &PanelQ8<'_>,
    width: usize,
    c: &mut [f32],
    ldc: usize,
    accumulate: bool,
) {
    let nb = p.k_len / 32;
    for i in 0..p.m {
        for j in 0..p.nr {
            let mut acc = 0.0f32;
            for b in 0..nb {
                let mut dot = 0i32;
                for t in 0..32 {
                    let k = b * 32 + t;
                    let a = p.qa[i * p.k_len + k] as u8 as i32;
                    dot += a * p.panel[q8_panel_index(width, k, j)] as i32;
                }
                let start = p.wsum128[b * width + j].to_bits() as i32;
                let exact = (start + dot) as f32;
                acc = libm::fmaf(exact, p.da[i * nb + b] * p.dw[b * width + j], acc);
            }
            let v = acc + p.bias[j];
            let o = &mut c[i * ldc + j];
            *o = if accumulate { *o + v } else { v };
        }
    }
}

/// The scalar meaning of a panel product of `width` lanes (tests): each output one fused
/// multiply-add chain in order along the reduction, then the bias.
#[cfg(all(test, target_arch = "x86_64"))]
pub(crate) fn panel_model(
    p: &PanelProduct<'_>,
    width: usize,
    c: &mut [f32],
    ldc: usize,
    accumulate: bool,
) {
    for i in 0..p.m {
        for j in 0..p.nr {
            let (panel, jj) = if j < width {
                (p.panel, j)
            } else {
                (&p.panel[p.stride..], j - width)
            };
            let mut acc = 0.0f32;
            for k in 0..p.k_len {
                acc = libm::fmaf(p.a[i * p.lda + k], panel[k * width + jj], acc);
            }
            let v = acc + p.bias[j];
            let o = &mut c[i * ldc + j];
            *o = if accumulate { *o + v } else { v };
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Isa {
    Portable,
    #[cfg(target_arch = "x86_64")]
    Avx2,
    /// AVX-512F panels for the f32 products; the AVX2 code for the rest.
    #[cfg(target_arch = "x86_64")]
    Avx512,
    /// [`Isa::Avx512`] plus VNNI panels for the int8 products.
    #[cfg(target_arch = "x86_64")]
    Avx512Vnni,
    /// [`Isa::Avx2`] whose int8 panels run as AVX-VNNI `vpdpbusd` (256-bit, VEX).
    #[cfg(target_arch = "x86_64")]
    AvxVnni,
    #[cfg(any(target_arch = "aarch64", test))]
    Neon,
}

/// Which kernel runs the matrix products.
///
/// The AVX2 and NEON kernels compute the same sums with fused multiply-adds in another order:
/// their outputs differ from the portable kernel's by rounding only (relative 1e-5 on actions
/// is the tolerance the tests hold them to). Everything but the f32 matrix products (decoding,
/// int8 quantization) is bit for bit the same on every kernel.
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

    /// The AVX2 kernel with AVX-VNNI, if this CPU has it (Alder Lake and later cores without
    /// AVX-512): [`Kernel::avx2`] whose int8-mode products run as 256-bit `vpdpbusd`.
    pub fn avx_vnni() -> Option<Kernel> {
        #[cfg(target_arch = "x86_64")]
        {
            if x86::vnni_available() {
                return Some(Kernel(Isa::AvxVnni));
            }
        }
        None
    }

    /// The AVX-512F kernel, if this CPU has it (and AVX2, FMA and F16C): the f32 products
    /// with output channels along 16-lane vectors, everything else as the AVX2 kernel.
    pub fn avx512() -> Option<Kernel> {
        #[cfg(target_arch = "x86_64")]
        {
            if avx512::available() {
                return Some(Kernel(Isa::Avx512));
            }
        }
        None
    }

    /// The AVX-512 kernel with VNNI, if this CPU has it: [`Kernel::avx512`] whose int8-mode
    /// products run as `vpdpbusd` panels.
    pub fn avx512_vnni() -> Option<Kernel> {
        #[cfg(target_arch = "x86_64")]
        {
            if avx512::vnni_available() {
                return Some(Kernel(Isa::Avx512Vnni));
            }
        }
        None
    }

    /// The NEON kernel, on aarch64 targets with NEON (all of them but the soft-float ones).
    pub fn neon() -> Option<Kernel> {
        #[cfg(target_arch = "aarch64")]
        {
            if cfg!(target_feature = "neon") {
                return Some(Kernel(Isa::Neon));
            }
        }
        None
    }

    /// Every kernel this CPU runs, portable first (each gives the same actions to within
    /// rounding; tests run them all).
    pub fn available() -> impl Iterator<Item = Kernel> {
        [
            Some(Kernel::portable()),
            Kernel::avx2(),
            Kernel::avx_vnni(),
            Kernel::avx512(),
            Kernel::avx512_vnni(),
            Kernel::neon(),
        ]
        .into_iter()
        .flatten()
    }

    /// The name of every kernel on some target ([`Kernel::name`]), whether or not this CPU
    /// runs it.
    pub const NAMES: [&'static str; 6] = [
        "portable",
        "avx2",
        "avx-vnni",
        "avx512",
        "avx512-vnni",
        "neon",
    ];

    /// The kernel called `name` ([`Kernel::name`]), if this CPU runs it.
    pub fn named(name: &str) -> Option<Kernel> {
        Kernel::available().find(|k| k.name() == name)
    }

    /// The fastest kernel this CPU runs.
    pub fn best() -> Kernel {
        Kernel::avx512_vnni()
            .or_else(Kernel::avx512)
            .or_else(Kernel::avx_vnni)
            .or_else(Kernel::avx2)
            .or_else(Kernel::neon)
            .unwrap_or(Kernel::portable())
    }

    /// A short name (`portable`, `avx2`).
    pub fn name(&self) -> &'static str {
        match self.0 {
            Isa::Portable => "portable",
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => "avx2",
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => "avx512",
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512Vnni => "avx512-vnni",
            #[cfg(target_arch = "x86_64")]
            Isa::AvxVnni => "avx-vnni",
            #[cfg(any(target_arch = "aarch64", test))]
            Isa::Neon => "neon",
        }
    }

    /// `c[i·ldc + j] = (accumulate ? c[i·ldc + j] : 0) + bias[j] + Σₖ a[i·lda + k] · w[j·k_len + k]`
    /// for `i < m`, `j < nr`, `k < k_len`.
    #[inline]
    pub(crate) fn block(&self, a: Rows<'_>, w: WeightRows<'_>, out: Out<'_>) {
        debug_assert!(w.nr <= NR && w.w.len() >= w.nr * a.k_len);
        match self.0 {
            #[cfg(any(target_arch = "aarch64", test))]
            Isa::Neon => neon::block(a, w, out),
            // Portable; the x86 kernels multiply panels, never rows (see `Kernel::panel_width`).
            _ => portable::block(a, w, out),
        }
    }

    /// `out[i] = (code_i − zero) · s` for the 4-bit codes packed two a byte in `bytes`
    /// (low nibble first): [`crate::quant::dequantize`] for 4 bits, bit for bit.
    #[inline]
    pub(crate) fn nibbles(&self, bytes: &[u8], zero: f32, s: f32, out: &mut [f32]) {
        match self.0 {
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 | Isa::AvxVnni | Isa::Avx512 | Isa::Avx512Vnni => {
                x86::nibbles(bytes, zero, s, out)
            }
            // Portable and NEON: the portable code (auto-vectorised).
            _ => portable::nibbles(bytes, zero, s, out),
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
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 | Isa::AvxVnni | Isa::Avx512 | Isa::Avx512Vnni => {
                x86::nibble_groups(bytes, scales, zeros, group, out)
            }
            // Portable and NEON: the portable code (auto-vectorised).
            _ => portable::nibble_groups(bytes, scales, zeros, group, out),
        }
    }

    /// Codes of `bits` bits packed LSB first, 8 at a time from whole bytes, as
    /// `(code · step − offset) · scale` (`value`) into `out` (a multiple of 8 long); the
    /// same values on every kernel.
    #[inline]
    pub(crate) fn codes(&self, bits: u8, packed: &[u8], value: (f32, f32, f32), out: &mut [f32]) {
        match self.0 {
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 | Isa::AvxVnni | Isa::Avx512 | Isa::Avx512Vnni => {
                x86::codes(bits, packed, value, out)
            }
            _ => portable::codes(bits, packed, value, out),
        }
    }

    /// Dequantizes the whole groups `groups` into `out` (the last group may be short):
    /// exactly `quant::dequantize_with` for every code, on every kernel.
    #[inline]
    pub(crate) fn code_groups(&self, groups: &CodeGroups<'_>, out: &mut [f32]) {
        match self.0 {
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 | Isa::AvxVnni | Isa::Avx512 | Isa::Avx512Vnni => {
                x86::code_groups(groups, out)
            }
            _ => portable::code_groups(groups, out),
        }
    }

    /// Places `values` (consecutive) at the set bits of `words` (least significant first) in
    /// `out`, zeros elsewhere: a sparse run's non-zeros put in place.
    #[inline]
    pub(crate) fn expand(&self, values: &[f32], words: &[u64], out: &mut [f32]) {
        match self.0 {
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 | Isa::Avx512Vnni => avx512::expand(values, words, out),
            _ => portable::expand(values, words, out),
        }
    }

    /// Converts little-endian f16 values (`2 · out.len()` bytes) to f32, exactly.
    #[inline]
    pub(crate) fn halves(&self, bytes: &[u8], out: &mut [f32]) {
        match self.0 {
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 | Isa::AvxVnni | Isa::Avx512 | Isa::Avx512Vnni => x86::halves(bytes, out),
            // Portable and NEON: the portable code (auto-vectorised).
            _ => portable::halves(bytes, out),
        }
    }

    /// Quantizes `x` (a multiple of 32 long) to i8 blocks of 32, ggml `Q8_0` style:
    /// `d = max|x| / 127`, `q = clamp(round_half_even(x · (127 / max|x|)), −127, 127)`; the
    /// same codes on every kernel.
    #[inline]
    pub(crate) fn quantize_q8(&self, x: &[f32], codes: &mut [i8], scales: &mut [f32]) {
        // The row kernels' int8 products take these codes (the x86 kernels' panels take
        // `quantize_q8_biased`'s).
        portable::quantize_q8(x, codes, scales)
    }

    /// [`Kernel::quantize_q8`] for the int8 panels: the same codes stored as unsigned bytes
    /// `code + 128` (bits `code ^ 0x80`), `vpdpbusd`'s operand.
    #[inline]
    pub(crate) fn quantize_q8_biased(&self, x: &[f32], codes: &mut [i8], scales: &mut [f32]) {
        match self.0 {
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 | Isa::Avx512Vnni => avx512::quantize_q8_biased(x, codes, scales),
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 | Isa::AvxVnni => x86::quantize_q8_biased(x, codes, scales),
            _ => portable::quantize_q8_biased(x, codes, scales),
        }
    }

    /// `out[i] = code_i − zero` for the 4-bit codes packed two a byte in `bytes`.
    #[inline]
    pub(crate) fn nibbles_i8(&self, bytes: &[u8], zero: i8, out: &mut [i8]) {
        match self.0 {
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 | Isa::AvxVnni | Isa::Avx512 | Isa::Avx512Vnni => {
                x86::nibbles_i8(bytes, zero, out)
            }
            // Portable and NEON: the portable code (auto-vectorised).
            _ => portable::nibbles_i8(bytes, zero, out),
        }
    }

    /// The int8 product: `c[i·ldc + j] (+)= bias[j] + Σ_b da[i][b]·dw[j][b]·Σ_{32} qa·qw`,
    /// with `qa` `m × k_len` and `qw` `nr × k_len` i8 values, one scale per 32 of them.
    #[inline]
    pub(crate) fn block_q8(&self, a: RowsQ8<'_>, w: WeightRowsQ8<'_>, out: Out<'_>) {
        // Every row kernel runs the portable code (auto-vectorised); the x86 kernels
        // multiply int8 panels instead (see `Kernel::panel_width`).
        portable::block_q8(a, w, out)
    }

    /// A throughput probe for benchmarks: `rounds` rounds of 12 independent 8-lane fused
    /// multiply-adds on the AVX2 kernel (the most this core's FMA units can do, with no
    /// memory traffic), a scalar stand-in elsewhere. Returns the multiply-accumulates done and
    /// a value that depends on them all (so nothing is optimised away).
    pub fn peak_probe(&self, rounds: u64) -> (u64, f32) {
        match self.0 {
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 | Isa::AvxVnni => (rounds * 12 * 8, x86::peak_probe(rounds)),
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 | Isa::Avx512Vnni => (rounds * 24 * 16, avx512::peak_probe(rounds)),
            _ => {
                let mut acc = [1.0f32; 12];
                for _ in 0..rounds {
                    for a in acc.iter_mut() {
                        *a = *a * 0.999_999 + 1e-7;
                    }
                }
                (rounds * 12, acc.iter().sum())
            }
        }
    }

    /// The int8 products' throughput probe on a kernel with int8 panels: `rounds` rounds of
    /// independent `vpdpbusd` (24 of 512 bits with AVX-512 VNNI, 12 of 256 with AVX-VNNI) or,
    /// on the AVX2 kernel, of 12 `vpmaddubsw` (the integer multiplier its panels use). Returns
    /// the multiply-accumulates done and a value that depends on them all, or `None` on a
    /// kernel without int8 panels.
    pub fn int8_peak_probe(&self, rounds: u64) -> Option<(u64, i32)> {
        match self.0 {
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512Vnni => Some((rounds * 24 * 64, avx512::int8_peak_probe(rounds))),
            #[cfg(target_arch = "x86_64")]
            Isa::AvxVnni => Some((rounds * 12 * 32, x86::int8_peak_probe(rounds))),
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => Some((rounds * 12 * 32, x86::int8_peak_probe_avx2(rounds))),
            _ => {
                let _ = rounds;
                None
            }
        }
    }

    /// Output channels the f32 products compute at once from a panel of decoded weights
    /// (`[k][width]`), or `None` when this kernel multiplies [`NR`] decoded rows instead.
    #[inline]
    pub(crate) fn panel_width(&self) -> Option<usize> {
        match self.0 {
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 | Isa::AvxVnni => Some(x86::PANEL),
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 | Isa::Avx512Vnni => Some(avx512::PANEL),
            _ => None,
        }
    }

    /// The most outputs one f32 panel product takes: [`Kernel::panel_width`], or two panels'
    /// worth where the kernel multiplies pairs (AVX-512: four vectors per row, twice the
    /// multiply-adds per load of an input value).
    #[inline]
    #[cfg_attr(not(all(feature = "alloc", target_arch = "x86_64")), allow(dead_code))]
    pub(crate) fn panel_outputs(&self) -> Option<usize> {
        match self.0 {
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 | Isa::Avx512Vnni => Some(2 * avx512::PANEL),
            _ => self.panel_width(),
        }
    }

    /// Whether the int8 mode's products run as int8 panels ([`Kernel::panel_q8`]).
    #[inline]
    pub(crate) fn int8_panels(&self) -> bool {
        self.int8_code_limit() > 0
    }

    /// The largest |code − zero| this kernel's int8 panels multiply exactly (0: no int8
    /// panels). `vpdpbusd` sums u8 × i8 products in i32: any i8 code. AVX2's `vpmaddubsw`
    /// sums two products in a saturating i16: with activations up to 255, codes up to 64.
    pub(crate) fn int8_code_limit(&self) -> u32 {
        match self.0 {
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => 64,
            #[cfg(target_arch = "x86_64")]
            Isa::AvxVnni => 128,
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512Vnni => 128,
            _ => 0,
        }
    }

    /// An int8 panel product (only for kernels with [`Kernel::int8_panels`]).
    #[cfg(target_arch = "x86_64")]
    #[inline]
    pub(crate) fn panel_q8(&self, p: &PanelQ8<'_>, c: &mut [f32], ldc: usize, accumulate: bool) {
        match self.0 {
            Isa::Avx2 => x86::panel_q8(p, c, ldc, accumulate),
            Isa::AvxVnni => x86::panel_q8_vnni(p, c, ldc, accumulate),
            Isa::Avx512Vnni => avx512::panel_q8(p, c, ldc, accumulate),
            _ => {}
        }
    }

    /// A panel product (only for kernels with a [`Kernel::panel_width`]).
    #[cfg(target_arch = "x86_64")]
    #[inline]
    pub(crate) fn panel(&self, p: &PanelProduct<'_>, c: &mut [f32], ldc: usize, accumulate: bool) {
        match self.0 {
            Isa::Avx2 | Isa::AvxVnni => x86::panel(p, c, ldc, accumulate),
            Isa::Avx512 | Isa::Avx512Vnni => avx512::panel(p, c, ldc, accumulate),
            _ => {}
        }
    }

    /// LayerNorm of one row `x` into `out` (weight `w`, bias `b`): the same values on every
    /// kernel.
    #[inline]
    pub(crate) fn layer_norm(&self, x: &[f32], w: &[f32], b: &[f32], eps: f32, out: &mut [f32]) {
        match self.0 {
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 | Isa::AvxVnni | Isa::Avx512 | Isa::Avx512Vnni => {
                x86::layer_norm(x, w, b, eps, out)
            }
            _ => portable::layer_norm(x, w, b, eps, out),
        }
    }

    /// [`Kernel::layer_norm`] with `out` the row `x` itself.
    #[inline]
    pub(crate) fn layer_norm_in_place(&self, x: &mut [f32], w: &[f32], b: &[f32], eps: f32) {
        match self.0 {
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 | Isa::AvxVnni | Isa::Avx512 | Isa::Avx512Vnni => {
                x86::layer_norm_in_place(x, w, b, eps)
            }
            _ => portable::layer_norm_in_place(x, w, b, eps),
        }
    }

    /// LayerNorm of the rows `rows` (`ln.0.len()` values each) of `x` into the same rows of
    /// `out`, or of `x` itself when `out` is `None`: each row the values of
    /// [`Kernel::layer_norm`].
    #[inline]
    pub(crate) fn layer_norm_rows(
        &self,
        x: &mut [f32],
        mut out: Option<&mut [f32]>,
        rows: RowSet,
        (w, b): (&[f32], &[f32]),
        eps: f32,
    ) {
        let h = w.len();
        for i in 0..rows.count {
            let at = rows.row(i) * h;
            match out.as_deref_mut() {
                Some(out) => self.layer_norm(&x[at..][..h], w, b, eps, &mut out[at..][..h]),
                None => self.layer_norm_in_place(&mut x[at..][..h], w, b, eps),
            }
        }
    }

    /// Causal attention of one query `q` over the keys and values `kv` of one head (at
    /// `head` in rows `2·att` wide, `scores.len()` of them) into `out`:
    /// the scores are this kernel's dot products, the rest the same on every kernel.
    #[inline]
    pub(crate) fn attend(
        &self,
        q: &[f32],
        kv: &[f32],
        head: Head,
        scores: &mut [f32],
        out: &mut [f32],
    ) {
        // The x86 kernels attend with panel products instead (see `Kernel::panel_width`).
        portable::attend(q, kv, head, scores, out, |a, b| self.dot(a, b))
    }

    /// A causal softmax row (the attention's, on the panel kernels): `row[..=pos]` scaled by
    /// `inv_scale`, exponentiated from its maximum and normalised, the rest zero; the same
    /// values on every kernel.
    #[inline]
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    pub(crate) fn softmax_row(&self, row: &mut [f32], pos: usize, inv_scale: f32) {
        match self.0 {
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 | Isa::AvxVnni | Isa::Avx512 | Isa::Avx512Vnni => {
                x86::softmax_row(row, pos, inv_scale)
            }
            _ => portable::softmax_row(row, pos, inv_scale),
        }
    }

    /// `rows` rows of `src` (`stride` apart, `cols` values each) laid out as the first columns
    /// of a panel `[cols][width]` in `out`, zeros in the others.
    #[inline]
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    pub(crate) fn transpose_rows(
        &self,
        src: &[f32],
        stride: usize,
        shape: (usize, usize),
        width: usize,
        out: &mut [f32],
    ) {
        match self.0 {
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 | Isa::AvxVnni | Isa::Avx512 | Isa::Avx512Vnni => {
                x86::transpose_rows(src, stride, shape, width, out)
            }
            _ => portable::transpose_rows(src, stride, shape, width, out),
        }
    }

    /// Dot product of two equal-length slices.
    #[inline]
    pub(crate) fn dot(&self, a: &[f32], b: &[f32]) -> f32 {
        match self.0 {
            #[cfg(any(target_arch = "aarch64", test))]
            Isa::Neon => neon::dot(a, b),
            // Portable; the x86 kernels attend with panel products (see `Kernel::panel_width`).
            _ => portable::dot(a, b),
        }
    }
}

#[cfg(test)]
mod tests {
    /// Results `NR` a row, written over or added to.
    fn out(c: &mut [f32], accumulate: bool) -> Out<'_> {
        Out {
            c,
            ldc: NR,
            accumulate,
        }
    }

    use super::*;

    fn data(n: usize, seed: u32) -> impl Iterator<Item = f32> {
        let mut s = seed | 1;
        (0..n).map(move |_| {
            s ^= s << 13;
            s ^= s >> 17;
            s ^= s << 5;
            (s as f32 / u32::MAX as f32) * 2.0 - 1.0
        })
    }

    /// Every kernel this CPU runs, the portable one first.
    fn all() -> impl Iterator<Item = Kernel> {
        // The NEON kernel runs everywhere in tests (on its scalar model off aarch64).
        [Kernel::portable(), Kernel(Isa::Neon)]
            .into_iter()
            .chain(Kernel::avx2())
            .chain(Kernel::avx_vnni())
            .chain(Kernel::avx512())
            .chain(Kernel::avx512_vnni())
    }

    #[test]
    fn every_kernel_is_found_by_its_name() {
        for k in all() {
            assert!(
                Kernel::NAMES.contains(&k.name()),
                "{} is not in NAMES",
                k.name()
            );
        }
        for k in Kernel::available() {
            assert_eq!(Kernel::named(k.name()), Some(k));
        }
        assert_eq!(Kernel::named("avx3"), None);
    }

    #[test]
    fn float_products_agree() {
        let x: [f32; 7 * 45] = {
            let mut it = data(7 * 45, 9);
            core::array::from_fn(|_| it.next().unwrap())
        };
        let w: [f32; NR * 45] = {
            let mut it = data(NR * 45, 10);
            core::array::from_fn(|_| it.next().unwrap())
        };
        let bias = [0.5f32, -0.25, 0.125, 1.0];
        for k_len in [1usize, 7, 8, 16, 45] {
            for m in 1..=7 {
                for nr in 1..=NR {
                    let mut want = [0.0f32; 7 * NR];
                    let rows = Rows {
                        a: &x,
                        lda: 45,
                        m,
                        k_len,
                    };
                    let weights = WeightRows {
                        w: &w,
                        nr,
                        bias: &bias,
                    };
                    Kernel::portable().block(rows, weights, out(&mut want, false));
                    for kernel in all() {
                        let mut got = [1.0f32; 7 * NR];
                        kernel.block(rows, weights, out(&mut got, true));
                        for i in 0..m {
                            for j in 0..nr {
                                let (g, e) = (got[i * NR + j] - 1.0, want[i * NR + j]);
                                assert!(
                                    (g - e).abs() <= 1e-5 * e.abs().max(1.0),
                                    "{} k {k_len} m {m} nr {nr}",
                                    kernel.name()
                                );
                            }
                        }
                        let d = kernel.dot(&x[..k_len], &w[..k_len]);
                        let e = Kernel::portable().dot(&x[..k_len], &w[..k_len]);
                        assert!((d - e).abs() <= 1e-5 * e.abs().max(1.0));
                    }
                }
            }
        }
    }

    #[test]
    fn decoders_agree_bit_for_bit() {
        let bytes: [u8; 64] = core::array::from_fn(|i| (i * 37 + 11) as u8);
        for k in all() {
            let (mut a, mut b) = ([0.0f32; 101], [0.0f32; 101]);
            Kernel::portable().nibbles(&bytes, 8.0, 0.37, &mut a);
            k.nibbles(&bytes, 8.0, 0.37, &mut b);
            assert_eq!(a, b);
            let (mut a, mut b) = ([0i8; 96], [0i8; 96]);
            Kernel::portable().nibbles_i8(&bytes, 3, &mut a);
            k.nibbles_i8(&bytes, 3, &mut b);
            assert_eq!(a, b);
            let (mut a, mut b) = ([0.0f32; 29], [0.0f32; 29]);
            Kernel::portable().halves(&bytes[..58], &mut a);
            k.halves(&bytes[..58], &mut b);
            assert_eq!(a.map(f32::to_bits), b.map(f32::to_bits));
        }
    }

    #[test]
    fn int8_products_agree() {
        let (m, k_len, nr) = (5, 64, NR);
        let x: [f32; 5 * 64] = {
            let mut it = data(320, 3);
            core::array::from_fn(|_| it.next().unwrap())
        };
        let qw: [i8; NR * 64] = core::array::from_fn(|i| ((i * 29) % 17) as i8 - 8);
        let dw: [f32; NR * 2] = core::array::from_fn(|i| 0.01 * (i + 1) as f32);
        let bias = [0.5f32, -0.25, 0.125, 0.0];
        let mut reference = [0.0f32; 5 * NR];
        for kernel in all() {
            let (mut qa, mut da) = ([0i8; 320], [0.0f32; 10]);
            for i in 0..m {
                kernel.quantize_q8(
                    &x[i * 64..(i + 1) * 64],
                    &mut qa[i * 64..(i + 1) * 64],
                    &mut da[i * 2..(i + 1) * 2],
                );
            }
            let (mut pq, mut pd) = ([0i8; 320], [0.0f32; 10]);
            for i in 0..m {
                Kernel::portable().quantize_q8(
                    &x[i * 64..(i + 1) * 64],
                    &mut pq[i * 64..(i + 1) * 64],
                    &mut pd[i * 2..(i + 1) * 2],
                );
            }
            assert_eq!(qa, pq, "{}", kernel.name());
            assert_eq!(da, pd);
            let mut c = [0.0f32; 5 * NR];
            let out = Out {
                c: &mut c,
                ldc: NR,
                accumulate: false,
            };
            let a = RowsQ8 {
                qa: &qa,
                da: &da,
                m,
                k_len,
            };
            let w = WeightRowsQ8 {
                qw: &qw,
                dw: &dw,
                nr,
                bias: &bias,
            };
            kernel.block_q8(a, w, out);
            if kernel == Kernel::portable() {
                reference = c;
            }
            for (a, b) in c.iter().zip(&reference) {
                assert!(
                    (a - b).abs() <= 1e-5 * b.abs().max(1.0),
                    "{}: {c:?} vs {reference:?}",
                    kernel.name()
                );
            }
        }
    }
}
