//! Constants and field codes of the `.tdt` format (documented in the crate docs).

use crate::encoding::Scheme;
use crate::encoding::{Encoding, Granularity, Values};
use crate::names::{Slot, NAME_BYTES};
use crate::Error;

/// The first six bytes of every blob.
pub const MAGIC: [u8; 6] = *b"TINYDT";
pub use crate::version::VERSION;

/// The version a blob with return horizon `horizon` is written as.
pub fn version_for(horizon: usize) -> u16 {
    if horizon == 0 {
        1
    } else {
        VERSION
    }
}
/// Header bytes: magic, version, payload length, CRC-32.
pub const HEADER_BYTES: usize = 16;
/// Config block bytes at the start of the payload.
pub const CONFIG_BYTES: usize = 32;
/// Bytes of one layer record (heads, MLP width).
pub const LAYER_BYTES: usize = 4;
/// Bytes of one tensor table entry.
pub const ENTRY_BYTES: usize = 76;

/// Encoding code bit marking a sparse tensor.
pub(crate) const SPARSE_BIT: u8 = 0x80;

/// A tensor table entry as stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Entry {
    pub name: [u8; NAME_BYTES],
    pub encoding: Encoding,
    pub rows: u32,
    pub cols: u32,
    pub stored: u32,
    pub offset: u32,
    pub length: u32,
}

impl Entry {
    /// The name without its zero padding.
    pub fn name(&self) -> &[u8] {
        let end = self.name.iter().position(|b| *b == 0).unwrap_or(NAME_BYTES);
        &self.name[..end]
    }

    /// Decodes an entry (`bytes` is exactly [`ENTRY_BYTES`] long).
    pub fn decode(bytes: &[u8], slot: Slot) -> Result<Entry, Error> {
        let mut name = [0u8; NAME_BYTES];
        name.copy_from_slice(&bytes[..NAME_BYTES]);
        let f = &bytes[NAME_BYTES..];
        let u32_at = |i: usize| u32::from_le_bytes([f[i], f[i + 1], f[i + 2], f[i + 3]]);
        let (code, bits, scheme, gran) = (f[0], f[1], f[2], f[3]);
        let group = u16::from_le_bytes([f[4], f[5]]);
        if f[6] != 0 || f[7] != 0 {
            return Err(Error::BadQuantization {
                tensor: slot,
                what: "reserved entry bytes are not zero",
            });
        }
        let values = match code & !SPARSE_BIT {
            0 | 1 if bits != 0 || scheme != 0 || gran != 0 || group != 0 => {
                return Err(Error::BadQuantization {
                    tensor: slot,
                    what: "a float tensor carries quantization fields",
                })
            }
            0 => Values::F32,
            1 => Values::F16,
            2 => {
                let scheme = match scheme {
                    0 => Scheme::Symmetric,
                    1 => Scheme::Asymmetric,
                    _ => {
                        return Err(Error::BadQuantization {
                            tensor: slot,
                            what: "unknown scheme code",
                        })
                    }
                };
                let granularity = match (gran, group) {
                    (0, 0) => Granularity::Tensor,
                    (1, 0) => Granularity::Channel,
                    (2, g) => Granularity::Group(g),
                    _ => {
                        return Err(Error::BadQuantization {
                            tensor: slot,
                            what: "unknown granularity code",
                        })
                    }
                };
                Values::Quant {
                    bits,
                    scheme,
                    granularity,
                }
            }
            _ => return Err(Error::UnknownEncoding { tensor: slot, code }),
        };
        Ok(Entry {
            name,
            encoding: Encoding {
                values,
                sparse: code & SPARSE_BIT != 0,
            },
            rows: u32_at(8),
            cols: u32_at(12),
            stored: u32_at(16),
            offset: u32_at(20),
            length: u32_at(24),
        })
    }

    /// Encodes the entry into `out` (exactly [`ENTRY_BYTES`] long).
    #[cfg(feature = "alloc")]
    pub fn encode(&self, out: &mut [u8]) {
        out[..NAME_BYTES].copy_from_slice(&self.name);
        let f = &mut out[NAME_BYTES..];
        let (code, bits, scheme, gran, group) = match self.encoding.values {
            Values::F32 => (0, 0, 0, 0, 0),
            Values::F16 => (1, 0, 0, 0, 0),
            Values::Quant {
                bits,
                scheme,
                granularity,
            } => {
                let s = scheme as u8;
                let (g, size) = match granularity {
                    Granularity::Tensor => (0, 0),
                    Granularity::Channel => (1, 0),
                    Granularity::Group(size) => (2, size),
                };
                (2, bits, s, g, size)
            }
        };
        f[0] = code | if self.encoding.sparse { SPARSE_BIT } else { 0 };
        f[1] = bits;
        f[2] = scheme;
        f[3] = gran;
        f[4..6].copy_from_slice(&group.to_le_bytes());
        f[6..8].fill(0);
        for (i, v) in [self.rows, self.cols, self.stored, self.offset, self.length]
            .into_iter()
            .enumerate()
        {
            f[8 + 4 * i..12 + 4 * i].copy_from_slice(&v.to_le_bytes());
        }
    }
}
