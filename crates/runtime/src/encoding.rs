//! How a tensor's values are stored, and the byte layout that follows from it.

/// How a group's range maps to codes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scheme {
    /// Codes centred on zero, no zero point (1 bit: sign times mean magnitude). Stored as 0.
    Symmetric = 0,
    /// Codes over `[min(0, min), max(0, max)]` with a per-group zero point. Stored as 1.
    Asymmetric = 1,
}

/// Which values share a scale.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Granularity {
    /// One scale for the whole tensor.
    Tensor,
    /// One scale per row (per output channel of a linear layer, per timestep of the embedding).
    Channel,
    /// One scale per run of this many values along a row (the last run of a row may be shorter).
    Group(u16),
}

/// How the stored values are represented.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Values {
    /// IEEE single precision.
    F32,
    /// IEEE half precision.
    F16,
    /// Uniform quantization (see [`crate::quant`]), codes packed at `bits` each.
    Quant {
        /// Bits per code, 1 to 8.
        bits: u8,
        /// Symmetric or asymmetric.
        scheme: Scheme,
        /// Which values share a scale.
        granularity: Granularity,
    },
}

/// A tensor's encoding: its values, stored dense or sparse.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Encoding {
    /// How the (non-zero, when sparse) values are represented.
    pub values: Values,
    /// Sparse: a bitmask of the non-zero positions, then only those values, as a 1-row
    /// tensor (per-channel scales are not allowed: groups run over the list of non-zeros).
    pub sparse: bool,
}

impl Encoding {
    /// Dense f32.
    pub const F32: Encoding = Encoding {
        values: Values::F32,
        sparse: false,
    };
    /// Dense f16.
    pub const F16: Encoding = Encoding {
        values: Values::F16,
        sparse: false,
    };

    /// Every dense quantized encoding: 1 to 8 bits, both schemes, per tensor, per channel
    /// and per group of each of `group_sizes` (for tests and sweeps over what a blob can hold).
    pub fn every_quantized(group_sizes: &[u16]) -> impl Iterator<Item = Encoding> + '_ {
        let granularities = [Granularity::Tensor, Granularity::Channel]
            .into_iter()
            .chain(group_sizes.iter().map(|&g| Granularity::Group(g)));
        let schemes = [Scheme::Symmetric, Scheme::Asymmetric];
        (1..=8u8).flat_map(move |bits| {
            let granularities = granularities.clone();
            schemes.into_iter().flat_map(move |scheme| {
                granularities
                    .clone()
                    .map(move |g| Encoding::quant(bits, scheme, g))
            })
        })
    }

    /// Dense uniform quantization.
    pub fn quant(bits: u8, scheme: Scheme, granularity: Granularity) -> Encoding {
        Encoding {
            values: Values::Quant {
                bits,
                scheme,
                granularity,
            },
            sparse: false,
        }
    }

    /// Bits per stored value (before scales), for size accounting.
    pub fn bits(&self) -> u8 {
        match self.values {
            Values::F32 => 32,
            Values::F16 => 16,
            Values::Quant { bits, .. } => bits,
        }
    }

    /// The scheme and granularity of a quantized encoding (`None` for floats).
    pub fn quantization(&self) -> Option<(Scheme, Granularity)> {
        match self.values {
            Values::Quant {
                scheme,
                granularity,
                ..
            } => Some((scheme, granularity)),
            Values::F32 | Values::F16 => None,
        }
    }
}

/// Byte lengths of the parts of a tensor's data, in the order they are stored:
/// sparsity mask, scales (f16), zero points (u8), values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Layout {
    /// Bitmask bytes (sparse only): one bit per element, row-major, least significant first.
    pub mask: usize,
    /// Scale bytes: 2 per group.
    pub scales: usize,
    /// Zero-point bytes: 1 per group (asymmetric only).
    pub zeros: usize,
    /// Value bytes: f32, f16 or packed codes (each row starts on a byte when dense).
    pub values: usize,
}

impl Layout {
    /// Total bytes (saturating: `usize::MAX` stands for "more than this target can address").
    pub fn total(&self) -> usize {
        self.mask
            .saturating_add(self.scales)
            .saturating_add(self.zeros)
            .saturating_add(self.values)
    }
}

/// The number of scale groups of a `rows × cols` dense tensor.
pub fn group_count(rows: usize, cols: usize, granularity: Granularity) -> usize {
    match granularity {
        Granularity::Tensor => 1,
        Granularity::Channel => rows,
        Granularity::Group(g) => rows.saturating_mul(cols.div_ceil(g.max(1) as usize)),
    }
}

/// The layout of a `rows × cols` tensor with `encoding`; `nnz` is the number of stored
/// values when sparse (ignored when dense). Every product saturates, so a shape too large for
/// this target's `usize` (a 32-bit microcontroller's) never wraps to a small layout.
pub fn layout(rows: usize, cols: usize, encoding: Encoding, nnz: usize) -> Layout {
    let (mask, v_rows, v_cols) = if encoding.sparse {
        (rows.saturating_mul(cols).div_ceil(8), 1, nnz)
    } else {
        (0, rows, cols)
    };
    let count = v_rows.saturating_mul(v_cols);
    match encoding.values {
        Values::F32 => Layout {
            mask,
            values: count.saturating_mul(4),
            ..Layout::default()
        },
        Values::F16 => Layout {
            mask,
            values: count.saturating_mul(2),
            ..Layout::default()
        },
        Values::Quant {
            bits,
            scheme,
            granularity,
        } => {
            let groups = group_count(v_rows, v_cols, granularity);
            Layout {
                mask,
                scales: groups.saturating_mul(2),
                zeros: if scheme == Scheme::Asymmetric {
                    groups
                } else {
                    0
                },
                values: v_rows.saturating_mul(packed_len(v_cols, bits)),
            }
        }
    }
}

/// A short description: `f32`, `f16`, `int4 sym g32`, `int8 asym channel`, with ` sparse`
/// appended for sparse storage.
impl core::fmt::Display for Encoding {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self.values {
            Values::F32 => f.write_str("f32")?,
            Values::F16 => f.write_str("f16")?,
            Values::Quant {
                bits,
                scheme,
                granularity,
            } => {
                let s = ["sym", "asym"][scheme as usize];
                write!(f, "int{bits} {s} ")?;
                match granularity {
                    Granularity::Tensor => f.write_str("tensor")?,
                    Granularity::Channel => f.write_str("channel")?,
                    Granularity::Group(n) => write!(f, "g{n}")?,
                }
            }
        }
        if self.sparse {
            f.write_str(" sparse")?;
        }
        Ok(())
    }
}

/// Bytes that `count` codes of `bits` take, packed.
#[inline]
pub fn packed_len(count: usize, bits: u8) -> usize {
    // Saturating: on a 32-bit target a hostile shape must not wrap to a small length (a
    // saturated one matches no real data length, so the parser refuses it).
    count.saturating_mul(bits as usize).div_ceil(8)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn int4_group_layout() {
        let e = Encoding::quant(4, Scheme::Symmetric, Granularity::Group(32));
        let l = layout(384, 128, e, 0);
        assert_eq!(l.values, 384 * 64);
        assert_eq!(l.scales, 384 * 4 * 2);
        assert_eq!(l.zeros, 0);
    }

    #[test]
    fn odd_widths_pad_each_row() {
        let e = Encoding::quant(3, Scheme::Asymmetric, Granularity::Channel);
        let l = layout(5, 17, e, 0);
        assert_eq!(l.values, 5 * 7);
        assert_eq!(l.scales, 10);
        assert_eq!(l.zeros, 5);
    }

    #[test]
    fn sparse_stores_mask_and_non_zeros() {
        let e = Encoding {
            values: Values::F16,
            sparse: true,
        };
        let l = layout(10, 10, e, 30);
        assert_eq!(
            l,
            Layout {
                mask: 13,
                scales: 0,
                zeros: 0,
                values: 60
            }
        );
    }

    #[cfg(feature = "alloc")]
    #[test]
    fn encodings_describe_themselves() {
        use alloc::string::ToString;
        let q = Encoding::quant(4, Scheme::Symmetric, Granularity::Group(32));
        assert_eq!(q.to_string(), "int4 sym g32");
        let a = Encoding {
            sparse: true,
            ..Encoding::quant(8, Scheme::Asymmetric, Granularity::Channel)
        };
        assert_eq!(a.to_string(), "int8 asym channel sparse");
        assert_eq!(Encoding::F16.to_string(), "f16");
    }
}
