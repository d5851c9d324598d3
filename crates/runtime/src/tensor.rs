//! A validated, zero-copy view of one stored tensor, and decoding of its rows to f32.

use crate::bytes::{f32_at, u16_at};
use crate::encoding::{layout, Encoding, Granularity, Values};
use crate::f16::f16_to_f32;
use crate::kernels::Kernel;
use crate::names::Slot;
use crate::quant::{max_code, packed_len, unpack};
use crate::Error;
use crate::Scheme;

/// One tensor of a parsed blob: shape, encoding and borrowed bytes.
///
/// Linear weights are `[out, in]` (rows are output channels); vectors are `[1, n]`.
#[derive(Debug, Clone, Copy)]
pub struct Tensor<'a> {
    rows: usize,
    cols: usize,
    encoding: Encoding,
    mask: &'a [u8],
    scales: &'a [u8],
    zeros: &'a [u8],
    values: &'a [u8],
    /// Stored values: `rows · cols` dense, the mask's population when sparse.
    stored: usize,
}

/// Number of set bits among the first `bits` bits of `mask` (least significant first).
fn popcount_prefix(mask: &[u8], bits: usize) -> usize {
    let full = bits / 8;
    let mut n = 0usize;
    let mut words = mask[..full].chunks_exact(8);
    for w in &mut words {
        n += u64::from_le_bytes([w[0], w[1], w[2], w[3], w[4], w[5], w[6], w[7]]).count_ones()
            as usize;
    }
    n += words
        .remainder()
        .iter()
        .map(|b| b.count_ones() as usize)
        .sum::<usize>();
    let rest = bits % 8;
    if rest > 0 {
        n += (mask[full] & ((1u8 << rest) - 1)).count_ones() as usize;
    }
    n
}

#[inline(always)]
fn bit(mask: &[u8], i: usize) -> bool {
    mask[i / 8] >> (i % 8) & 1 == 1
}

/// The quantization parameters a tensor table entry may hold.
fn check_encoding(slot: Slot, encoding: Encoding) -> Result<(), Error> {
    let Values::Quant {
        bits, granularity, ..
    } = encoding.values
    else {
        return Ok(());
    };
    let bad = |what| Err(Error::BadQuantization { tensor: slot, what });
    if !(1..=8).contains(&bits) {
        return bad("bit width must be 1 to 8");
    }
    if granularity == Granularity::Group(0) {
        return bad("group size is 0");
    }
    if encoding.sparse && granularity == Granularity::Channel {
        return bad("a sparse tensor cannot have per-channel scales");
    }
    Ok(())
}

/// A sparse tensor's bitmask of `count` positions at the start of `data`; with
/// `full_check`, its padding bits must be 0 and its population `stored`.
fn sparse_mask(
    slot: Slot,
    data: &[u8],
    count: usize,
    stored: usize,
    full_check: bool,
) -> Result<&[u8], Error> {
    let mask_len = count.div_ceil(8);
    let mask = data.get(..mask_len).ok_or(Error::DataLength {
        tensor: slot,
        expected: mask_len,
        found: data.len(),
    })?;
    if full_check {
        if !count.is_multiple_of(8) && mask[mask_len - 1] >> (count % 8) != 0 {
            return Err(Error::MaskPadding(slot));
        }
        if popcount_prefix(mask, count) != stored {
            return Err(Error::BadQuantization {
                tensor: slot,
                what: "the mask's population differs from the stored count",
            });
        }
    }
    Ok(mask)
}

/// What a tensor's table entry says of it: `rows × cols` values with `encoding`, `stored` of
/// them kept (all but a sparse tensor's zeros).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Shape {
    pub rows: usize,
    pub cols: usize,
    pub encoding: Encoding,
    pub stored: usize,
}

impl<'a> Tensor<'a> {
    /// Validates `data` as a tensor of `shape` and returns the view.
    pub(crate) fn new(
        slot: Slot,
        shape: Shape,
        data: &'a [u8],
        full_check: bool,
    ) -> Result<Self, Error> {
        let Shape {
            rows,
            cols,
            encoding,
            stored,
        } = shape;
        check_encoding(slot, encoding)?;
        let count = rows.checked_mul(cols).ok_or(Error::TooLarge(
            "a tensor has more elements than this target can address",
        ))?;
        let mask = if encoding.sparse {
            sparse_mask(slot, data, count, stored, full_check)?
        } else if stored != count {
            return Err(Error::BadQuantization {
                tensor: slot,
                what: "a dense tensor's stored count differs from rows times columns",
            });
        } else {
            &data[..0]
        };
        let l = layout(rows, cols, encoding, stored);
        if data.len() != l.total() {
            return Err(Error::DataLength {
                tensor: slot,
                expected: l.total(),
                found: data.len(),
            });
        }
        let (_, rest) = data.split_at(l.mask);
        let (scales, rest) = rest.split_at(l.scales);
        let (zeros, values) = rest.split_at(l.zeros);
        let t = Tensor {
            rows,
            cols,
            encoding,
            mask,
            scales,
            zeros,
            values,
            stored,
        };
        if full_check {
            t.check_numbers(slot)?;
        }
        Ok(t)
    }

    fn check_numbers(&self, slot: Slot) -> Result<(), Error> {
        match self.encoding.values {
            Values::F32 => {
                if (0..self.stored).any(|i| !f32_at(self.values, i).is_finite()) {
                    return Err(Error::NonFinite(slot));
                }
            }
            Values::F16 => {
                // Exponent all ones: infinity or NaN.
                if (0..self.stored).any(|i| u16_at(self.values, i) & 0x7c00 == 0x7c00) {
                    return Err(Error::NonFinite(slot));
                }
            }
            Values::Quant { bits, .. } => {
                let n = self.scales.len() / 2;
                if (0..n).any(|i| {
                    let s = f16_to_f32(u16_at(self.scales, i));
                    !s.is_finite() || s < 0.0
                }) {
                    return Err(Error::BadQuantization {
                        tensor: slot,
                        what: "a scale is negative, NaN or infinite",
                    });
                }
                if self.zeros.iter().any(|z| *z > max_code(bits)) {
                    return Err(Error::BadQuantization {
                        tensor: slot,
                        what: "a zero point is past the largest code",
                    });
                }
            }
        }
        Ok(())
    }

    /// Rows (output channels).
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Columns (inputs).
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// The encoding.
    pub fn encoding(&self) -> Encoding {
        self.encoding
    }

    /// Number of stored values (all of them when dense, the non-zeros when sparse).
    pub fn stored(&self) -> usize {
        self.stored
    }

    /// Bytes of data (mask, scales, zero points and values).
    pub fn data_bytes(&self) -> usize {
        self.mask.len() + self.scales.len() + self.zeros.len() + self.values.len()
    }

    #[inline]
    fn group(&self, g: usize) -> (f32, u8) {
        let s = f16_to_f32(u16_at(self.scales, g));
        let z = self.zeros.get(g).copied().unwrap_or(0);
        (s, z)
    }

    /// A decoder for rows of this tensor (fast when rows are visited in order).
    pub fn decoder(&self) -> RowDecoder<'a> {
        self.decoder_with(Kernel::portable())
    }

    /// A decoder that uses `kernel`'s vectorised conversions (same values, bit for bit).
    pub fn decoder_with(&self, kernel: Kernel) -> RowDecoder<'a> {
        RowDecoder {
            tensor: *self,
            kernel,
            bit: 0,
            nz: 0,
        }
    }

    /// The f16 scales (as bytes) and, asymmetric only, the zero points of `groups` groups
    /// from group `first`.
    fn group_params(
        &self,
        scheme: Scheme,
        first: usize,
        groups: usize,
    ) -> (&'a [u8], Option<&'a [u8]>) {
        let zeros = match scheme {
            Scheme::Symmetric => None,
            Scheme::Asymmetric => Some(&self.zeros[first..first + groups]),
        };
        (&self.scales[2 * first..2 * (first + groups)], zeros)
    }

    /// Decodes a dense run of row `row` starting at `col0` into `out`.
    fn decode_dense(&self, kernel: Kernel, row: usize, col0: usize, out: &mut [f32]) {
        match self.encoding.values {
            Values::F32 => {
                let base = row * self.cols + col0;
                for (j, o) in out.iter_mut().enumerate() {
                    *o = f32_at(self.values, base + j);
                }
            }
            Values::F16 => {
                let base = 2 * (row * self.cols + col0);
                kernel.halves(&self.values[base..base + 2 * out.len()], out);
            }
            Values::Quant {
                bits,
                scheme,
                granularity,
            } => {
                let row_bytes = packed_len(self.cols, bits);
                let packed = &self.values[row * row_bytes..(row + 1) * row_bytes];
                let (first_group, group_len) = match granularity {
                    Granularity::Tensor => (0, usize::MAX),
                    Granularity::Channel => (row, usize::MAX),
                    Granularity::Group(g) => (row * self.cols.div_ceil(g as usize), g as usize),
                };
                if let Granularity::Group(g) = granularity {
                    let g = g as usize;
                    let nibbles = bits == 4 && g.is_multiple_of(2);
                    if col0.is_multiple_of(g) && (nibbles || g.is_multiple_of(8)) {
                        // Whole groups (each starting on a byte): one kernel call a row, the
                        // hot path for 4-bit codes.
                        let (scales, zeros) = self.group_params(
                            scheme,
                            first_group + col0 / g,
                            out.len().div_ceil(g),
                        );
                        if nibbles {
                            let packed = &packed[col0 / 2..(col0 + out.len()).div_ceil(2)];
                            kernel.nibble_groups(packed, scales, zeros, g, out);
                        } else {
                            let groups = crate::kernels::CodeGroups {
                                bits,
                                packed: &packed[col0 * bits as usize / 8..],
                                scales,
                                zeros,
                                group: g,
                            };
                            kernel.code_groups(&groups, out);
                        }
                        return;
                    }
                }
                let mut col = col0;
                let mut done = 0;
                while done < out.len() {
                    let in_group = if group_len == usize::MAX {
                        out.len() - done
                    } else {
                        (group_len - col % group_len).min(out.len() - done)
                    };
                    let g = if group_len == usize::MAX {
                        first_group
                    } else {
                        first_group + col / group_len
                    };
                    let (s, z) = self.group(g);
                    let seg = &mut out[done..done + in_group];
                    let run = CodeRun {
                        packed,
                        col,
                        bits,
                        scheme,
                    };
                    decode_codes(kernel, run, (s, z), seg);
                    col += in_group;
                    done += in_group;
                }
            }
        }
    }
}

impl Tensor<'_> {
    /// Decodes the stored values `first .. first + out.len()` of a sparse tensor (its list
    /// of non-zeros, one row with groups running along it).
    fn decode_values(&self, kernel: Kernel, first: usize, out: &mut [f32]) {
        let list = Tensor {
            rows: 1,
            cols: self.stored,
            encoding: Encoding {
                sparse: false,
                ..self.encoding
            },
            ..*self
        };
        list.decode_dense(kernel, 0, first, out);
    }

    /// Whether columns `k0 .. k0 + k_len` can feed the int8 kernel: dense codes whose value
    /// `code − zero` fits an i8, one scale per 32-column block, blocks aligned.
    pub(crate) fn q8_eligible(&self, k0: usize, k_len: usize) -> bool {
        let bits = self.encoding.bits();
        let Some((scheme, granularity)) = self.encoding.quantization() else {
            return false;
        };
        let fits = match scheme {
            Scheme::Symmetric => bits <= 8,
            Scheme::Asymmetric => bits <= 7,
        };
        let blocks = match granularity {
            Granularity::Tensor | Granularity::Channel => true,
            Granularity::Group(g) => g % 32 == 0,
        };
        !self.encoding.sparse && fits && blocks && k0.is_multiple_of(32) && k_len.is_multiple_of(32)
    }

    /// Whether columns `k0 .. k0 + k_len` can feed `kernel`'s int8 panels: eligible for the
    /// int8 mode, on a kernel with int8 panels, every `code − zero` within its limit.
    pub(crate) fn int8_panels_with(&self, kernel: Kernel, k0: usize, k_len: usize) -> bool {
        let largest = self.largest_code();
        self.q8_eligible(k0, k_len) && largest > 0 && largest <= kernel.int8_code_limit()
    }

    /// The largest |code − zero| of a quantized tensor (0 for floats).
    pub(crate) fn largest_code(&self) -> u32 {
        let bits = self.encoding.bits() as u32;
        match self.encoding.quantization() {
            Some((_, _)) if bits == 1 => 1,
            Some((Scheme::Symmetric, _)) => 1 << (bits - 1),
            Some((Scheme::Asymmetric, _)) => (1 << bits) - 1,
            None => 0,
        }
    }

    /// Row `row`, columns `k0 .. k0 + out.len()`, as i8 values `code − zero` (1 bit: ±1)
    /// and one f32 scale per 32 columns, so that value = `out[i] · scales[i / 32]` exactly
    /// as [`crate::quant::dequantize`] gives it. Only for [`Tensor::q8_eligible`] ranges.
    pub(crate) fn decode_i8(
        &self,
        kernel: Kernel,
        row: usize,
        k0: usize,
        out: &mut [i8],
        scales: &mut [f32],
    ) {
        let bits = self.encoding.bits();
        let Some((scheme, granularity)) = self.encoding.quantization() else {
            return;
        };
        let row_bytes = packed_len(self.cols, bits);
        let packed = &self.values[row * row_bytes..(row + 1) * row_bytes];
        for (b, (block, scale)) in out.chunks_mut(32).zip(scales.iter_mut()).enumerate() {
            let col = k0 + 32 * b;
            let g = match granularity {
                Granularity::Tensor => 0,
                Granularity::Channel => row,
                Granularity::Group(size) => {
                    row * self.cols.div_ceil(size as usize) + col / size as usize
                }
            };
            let (s, z) = self.group(g);
            *scale = s;
            let zero = match scheme {
                Scheme::Symmetric => 1i32 << (bits - 1),
                Scheme::Asymmetric => z as i32,
            };
            if bits == 4 {
                kernel.nibbles_i8(&packed[col / 2..col / 2 + 16], zero as i8, block);
            } else if bits == 1 && scheme == Scheme::Symmetric {
                for (j, o) in block.iter_mut().enumerate() {
                    *o = 2 * unpack(packed, col + j, 1) as i8 - 1;
                }
            } else {
                for (j, o) in block.iter_mut().enumerate() {
                    *o = (unpack(packed, col + j, bits) as i32 - zero) as i8;
                }
            }
        }
    }
}

/// Codes of one packed row from column `col`: `bits` bits each, quantized by `scheme`.
#[derive(Clone, Copy)]
struct CodeRun<'a> {
    packed: &'a [u8],
    col: usize,
    bits: u8,
    scheme: Scheme,
}

/// Dequantizes the codes `col..col + out.len()` of `run` with one scale `s` (and zero `z`).
#[inline]
fn decode_codes(kernel: Kernel, run: CodeRun<'_>, (s, z): (f32, u8), out: &mut [f32]) {
    let CodeRun {
        packed,
        col,
        bits,
        scheme,
    } = run;
    if bits == 4 && col.is_multiple_of(2) {
        // The hot path: two codes a byte.
        let zero = match scheme {
            Scheme::Symmetric => 8.0,
            Scheme::Asymmetric => z as f32,
        };
        let bytes = &packed[col / 2..(col + out.len()).div_ceil(2)];
        kernel.nibbles(bytes, zero, s, out);
        return;
    }
    // value = (code · step − offset) · s, exactly `dequantize_with` (small integers are exact
    // in f32): 1-bit symmetric codes mean ±s, the others code − zero.
    let (step, offset) = match (scheme, bits) {
        (Scheme::Symmetric, 1) => (2.0, 1.0),
        (Scheme::Symmetric, _) => (1.0, (1u32 << (bits - 1)) as f32),
        (Scheme::Asymmetric, _) => (1.0, z as f32),
    };
    let value = |code: u8| (code as f32 * step - offset) * s;
    // Codes one at a time up to a multiple of 8 (8 codes of `bits` bits fill `bits` whole
    // bytes), then 8 at a time from one little-endian word, then the rest.
    let head = ((8 - col % 8) % 8).min(out.len());
    for (j, o) in out[..head].iter_mut().enumerate() {
        *o = value(unpack(packed, col + j, bits));
    }
    let body = (out.len() - head) / 8 * 8;
    let first_byte = (col + head) * bits as usize / 8;
    let dst = &mut out[head..head + body];
    kernel.codes(bits, &packed[first_byte..], (step, offset, s), dst);
    for (j, o) in out.iter_mut().enumerate().skip(head + body) {
        *o = value(unpack(packed, col + j, bits));
    }
}

/// Decodes runs of a tensor's rows to f32; remembers where it is in a sparse tensor's mask so
/// that visiting rows in order costs one pass over the mask.
#[derive(Debug, Clone)]
pub struct RowDecoder<'a> {
    tensor: Tensor<'a>,
    kernel: Kernel,
    /// Mask position counted so far and the number of non-zeros before it.
    bit: usize,
    nz: usize,
}

impl RowDecoder<'_> {
    /// Writes elements `col0 .. col0 + out.len()` of row `row` into `out`.
    ///
    /// The caller keeps `row < rows` and `col0 + out.len() <= cols` (the forward pass does
    /// by construction; slicing panics otherwise, it never reads out of bounds).
    pub fn decode(&mut self, row: usize, col0: usize, out: &mut [f32]) {
        let t = self.tensor;
        if !t.encoding.sparse {
            t.decode_dense(self.kernel, row, col0, out);
            return;
        }
        let start = row * t.cols + col0;
        if start < self.bit {
            self.bit = 0;
            self.nz = 0;
        }
        // Count the non-zeros between the last position and `start`.
        while self.bit < start && !self.bit.is_multiple_of(8) {
            self.nz += bit(t.mask, self.bit) as usize;
            self.bit += 1;
        }
        if self.bit < start {
            let from = self.bit / 8;
            let to = start / 8;
            self.nz += popcount_prefix(&t.mask[from..], (to - from) * 8);
            self.bit = to * 8;
            while self.bit < start {
                self.nz += bit(t.mask, self.bit) as usize;
                self.bit += 1;
            }
        }
        // The run's non-zeros are consecutive in the value list. Up to a byte boundary one
        // at a time, then 64 positions at a time: their non-zeros decoded together, then put
        // in place from the mask word's set bits.
        let mut nz = self.nz;
        let mut j = 0;
        while j < out.len() && !(start + j).is_multiple_of(8) {
            out[j] = 0.0;
            if bit(t.mask, start + j) {
                t.decode_values(self.kernel, nz, &mut out[j..j + 1]);
                nz += 1;
            }
            j += 1;
        }
        // SPAN positions at a time: their non-zeros decoded in one run, then placed word by
        // word from the mask.
        const SPAN: usize = 256;
        let mut values = [0.0f32; SPAN];
        while j < out.len() {
            let n = (out.len() - j).min(SPAN);
            let first = (start + j) / 8;
            let mask = &t.mask[first..first + n.div_ceil(8)];
            let mut words = [0u64; SPAN / 64];
            for (w, bytes) in words.iter_mut().zip(mask.chunks(8)) {
                let mut b = [0u8; 8];
                b[..bytes.len()].copy_from_slice(bytes);
                *w = u64::from_le_bytes(b);
            }
            let (full, rest) = (n / 64, n % 64);
            if rest > 0 {
                words[full] &= (1u64 << rest) - 1;
            }
            let count: usize = words.iter().map(|w| w.count_ones() as usize).sum();
            t.decode_values(self.kernel, nz, &mut values[..count]);
            self.kernel
                .expand(&values[..count], &words, &mut out[j..j + n]);
            nz += count;
            j += n;
        }
        self.bit = start + out.len();
        self.nz = nz;
    }
}

impl Tensor<'_> {
    /// Decodes the whole tensor, row-major, into `out` (`rows · cols` values): exactly the
    /// values the forward pass computes with.
    pub fn decode_into(&self, out: &mut [f32]) -> Result<(), Error> {
        if out.len() != self.rows * self.cols {
            return Err(Error::BadInput("the output must hold rows · cols values"));
        }
        let mut d = self.decoder();
        for (r, row) in out.chunks_mut(self.cols.max(1)).enumerate() {
            d.decode(r, 0, row);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::encoding::{group_count, layout};
    use crate::f16::f32_to_f16;
    use crate::names::{Global, Slot};
    use crate::quant::{dequantize_with, max_code, pack};

    /// Pseudo-random bytes.
    fn noise(n: usize, seed: u32) -> impl Iterator<Item = u8> {
        let mut s = seed | 1;
        (0..n).map(move |_| {
            s ^= s << 13;
            s ^= s >> 17;
            s ^= s << 5;
            (s >> 24) as u8
        })
    }

    /// A `rows × cols` quantized tensor's bytes (sparse: every third element zero) and the
    /// values every element must decode to, element by element.
    fn tensor_bytes(
        rows: usize,
        cols: usize,
        encoding: Encoding,
        data: &mut [u8],
        want: &mut [f32],
    ) -> usize {
        let bits = encoding.bits();
        let (scheme, granularity) = encoding.quantization().expect("a quantized encoding");
        let count = rows * cols;
        let keep = |i: usize| !encoding.sparse || i % 3 != 1;
        let nnz = (0..count).filter(|&i| keep(i)).count();
        let l = layout(rows, cols, encoding, nnz);
        let (v_rows, v_cols) = if encoding.sparse {
            (1, nnz)
        } else {
            (rows, cols)
        };
        let groups = group_count(v_rows, v_cols, granularity);
        data[..l.total()].fill(0);
        for i in 0..count {
            if keep(i) {
                data[i / 8] |= (encoding.sparse as u8) << (i % 8);
            }
        }
        let (scales, rest) = data[l.mask..].split_at_mut(l.scales);
        let (zeros, values) = rest.split_at_mut(l.zeros);
        for g in 0..groups {
            let h = f32_to_f16(0.25 + g as f32 * 0.125);
            scales[2 * g..2 * g + 2].copy_from_slice(&h.to_le_bytes());
        }
        for (z, r) in zeros.iter_mut().zip(noise(groups, 7)) {
            *z = (r as u16 % (max_code(bits) as u16 + 1)) as u8;
        }
        let row_bytes = packed_len(v_cols, bits);
        let mut codes = [0u8; 512];
        for r in 0..v_rows {
            for (c, n) in codes[..v_cols].iter_mut().zip(noise(v_cols, 3 + r as u32)) {
                *c = n & max_code(bits);
            }
            pack(
                &codes[..v_cols],
                bits,
                &mut values[r * row_bytes..(r + 1) * row_bytes],
            );
        }
        let mut nz = 0;
        for (i, want) in want[..count].iter_mut().enumerate() {
            *want = if keep(i) {
                let (vr, vc) = if encoding.sparse {
                    (0, nz)
                } else {
                    (i / cols, i % cols)
                };
                nz += 1;
                let g = match granularity {
                    Granularity::Tensor => 0,
                    Granularity::Channel => vr,
                    Granularity::Group(s) => vr * v_cols.div_ceil(s as usize) + vc / s as usize,
                };
                let sc = f16_to_f32(u16::from_le_bytes([scales[2 * g], scales[2 * g + 1]]));
                let z = zeros.get(g).copied().unwrap_or(0);
                let code = unpack(&values[vr * row_bytes..], vc, bits);
                dequantize_with(code, sc, z, bits, scheme)
            } else {
                0.0
            };
        }
        l.total()
    }

    #[test]
    fn every_width_decodes_any_run_as_element_by_element() {
        let (rows, cols) = (3, 45);
        let mut data = [0u8; 2048];
        let mut want = [0.0f32; 135];
        let slot = Slot::Global(Global::StateWeight);
        for dense in Encoding::every_quantized(&[16]) {
            for sparse in [false, true] {
                if sparse
                    && matches!(
                        dense.values,
                        Values::Quant {
                            granularity: Granularity::Channel,
                            ..
                        }
                    )
                {
                    continue;
                }
                let encoding = Encoding { sparse, ..dense };
                let n = tensor_bytes(rows, cols, encoding, &mut data, &mut want);
                let nnz = if sparse {
                    (0..rows * cols).filter(|i| i % 3 != 1).count()
                } else {
                    rows * cols
                };
                let shape = Shape {
                    rows,
                    cols,
                    encoding,
                    stored: nnz,
                };
                let t = Tensor::new(slot, shape, &data[..n], true).unwrap();
                for kernel in [Kernel::portable()].into_iter().chain(Kernel::avx2()) {
                    let mut d = t.decoder_with(kernel);
                    for row in 0..rows {
                        for col0 in 0..cols {
                            for len in [1, 7, 8, 9, 17, cols - col0] {
                                let len = len.min(cols - col0);
                                let mut out = [f32::NAN; 45];
                                d.decode(row, col0, &mut out[..len]);
                                let w = &want[row * cols + col0..row * cols + col0 + len];
                                assert_eq!(
                                    out[..len]
                                        .iter()
                                        .map(|v| v.to_bits())
                                        .collect::<heapless_vec::V>(),
                                    w.iter().map(|v| v.to_bits()).collect::<heapless_vec::V>(),
                                    "{encoding:?} row {row} col {col0} len {len}"
                                );
                            }
                        }
                    }
                }
            }
        }
    }

    /// A fixed-capacity vector of bits for comparisons without `alloc`.
    mod heapless_vec {
        #[derive(Debug, PartialEq)]
        pub struct V([u32; 64], usize);
        impl FromIterator<u32> for V {
            fn from_iter<I: IntoIterator<Item = u32>>(it: I) -> V {
                let mut v = V([0; 64], 0);
                for x in it {
                    v.0[v.1] = x;
                    v.1 += 1;
                }
                v
            }
        }
    }
}
