//! Every way a blob or an inference call can be wrong.

use core::fmt;

use crate::names::Slot;

/// What went wrong parsing a blob, writing one, or running inference.
///
/// Every variant is precise enough to say what to fix; `Display` gives one line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Error {
    /// The blob ends before the field it was reading (`at`: byte offset, `needed`: bytes).
    Truncated {
        /// Byte offset of the field that does not fit.
        at: usize,
        /// Bytes the field needs.
        needed: usize,
    },
    /// The first six bytes are not `TINYDT`: not a tinydt blob.
    BadMagic,
    /// A format version this runtime does not read.
    UnsupportedVersion(u16),
    /// The header's payload length disagrees with the blob's size.
    LengthMismatch {
        /// Payload length the header states.
        header: usize,
        /// Payload bytes actually present.
        actual: usize,
    },
    /// The payload's CRC-32 is not the one the header stores: the file is corrupted.
    CrcMismatch {
        /// CRC stored in the header.
        stored: u32,
        /// CRC computed over the payload.
        computed: u32,
    },
    /// A configuration field is out of range (the text names the field and the rule).
    BadConfig(&'static str),
    /// A configuration or normalisation value is NaN or infinite, or a scale is not positive.
    BadNumber(&'static str),
    /// The tensor table does not have one entry per tensor the config needs.
    TensorCount {
        /// Entries the config needs.
        expected: usize,
        /// Entries the table has.
        found: usize,
    },
    /// A table entry's name is not the tensor expected at its position.
    TensorName(Slot),
    /// A tensor's shape does not fit the config.
    BadShape {
        /// The tensor.
        tensor: Slot,
        /// The shape the config implies.
        expected: [u32; 2],
        /// The shape the table gives.
        found: [u32; 2],
    },
    /// An encoding code this runtime does not know.
    UnknownEncoding {
        /// The tensor.
        tensor: Slot,
        /// The code found.
        code: u8,
    },
    /// Quantization parameters that make no sense (the text names the problem).
    BadQuantization {
        /// The tensor.
        tensor: Slot,
        /// What is wrong.
        what: &'static str,
    },
    /// A tensor's data lies outside the data section.
    DataOutOfBounds(Slot),
    /// A tensor's data length is not what its shape and encoding need.
    DataLength {
        /// The tensor.
        tensor: Slot,
        /// Bytes the shape and encoding need.
        expected: usize,
        /// Bytes the table gives.
        found: usize,
    },
    /// A tensor holds a NaN or an infinity (a value or a scale).
    NonFinite(Slot),
    /// A sparse tensor's bitmask has bits set past the last element.
    MaskPadding(Slot),
    /// The caller's scratch buffer is too small (`needed` and `got` are f32 counts).
    ScratchTooSmall {
        /// f32 values needed.
        needed: usize,
        /// f32 values given.
        got: usize,
    },
    /// An input slice has the wrong length or the context is empty or too long.
    BadInput(&'static str),
    /// An input value (state, action, return-to-go) is NaN or infinite.
    NonFiniteInput,
    /// A timestep is past the model's maximum episode length.
    TimestepOutOfRange {
        /// The timestep given.
        timestep: u32,
        /// The model's maximum episode length.
        max: u32,
    },
    /// Writing: a value cannot be encoded (the text says why).
    Unencodable(&'static str),
    /// The model needs more memory (a tensor's elements, a scratch or window) than this
    /// target's address space holds: on a 32-bit microcontroller a size that would wrap.
    TooLarge(&'static str),
    /// An input value is finite but outside what the sensor or joint can physically report
    /// (the text names the bound): a corrupted reading, refused like a NaN.
    InputOutOfRange(&'static str),
    /// The inputs drove the model past f32's range (a return token of 1e38, say): the action
    /// would have been NaN or infinite, so each is its neutral value (the action offset).
    Overflow,
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Truncated { at, needed } => {
                write!(f, "truncated: {needed} bytes needed at offset {at}")
            }
            Error::BadMagic => write!(f, "not a tinydt blob (bad magic; expected `TINYDT`)"),
            Error::UnsupportedVersion(v) => {
                write!(
                    f,
                    "format version {v} is not supported (this runtime reads 1 to {})",
                    crate::version::VERSION
                )
            }
            Error::LengthMismatch { header, actual } => write!(
                f,
                "payload is {actual} bytes but the header says {header} (truncated or padded file)"
            ),
            Error::CrcMismatch { stored, computed } => write!(
                f,
                "CRC mismatch (stored {stored:#010x}, computed {computed:#010x}): the file is corrupted"
            ),
            Error::BadConfig(what) => write!(f, "bad config: {what}"),
            Error::BadNumber(what) => write!(f, "bad number: {what}"),
            Error::TensorCount { expected, found } => write!(
                f,
                "tensor table has {found} entries but the config needs {expected}"
            ),
            Error::TensorName(slot) => write!(f, "table entry for `{slot}` has another name"),
            Error::BadShape {
                tensor,
                expected,
                found,
            } => write!(
                f,
                "tensor `{tensor}` has shape {found:?} but the config needs {expected:?}"
            ),
            Error::UnknownEncoding { tensor, code } => {
                write!(f, "tensor `{tensor}` has unknown encoding code {code}")
            }
            Error::BadQuantization { tensor, what } => {
                write!(f, "tensor `{tensor}`: bad quantization: {what}")
            }
            Error::DataOutOfBounds(slot) => {
                write!(f, "tensor `{slot}`: data lies outside the data section")
            }
            Error::DataLength {
                tensor,
                expected,
                found,
            } => write!(
                f,
                "tensor `{tensor}`: data is {found} bytes but its shape and encoding need {expected}"
            ),
            Error::NonFinite(slot) => write!(f, "tensor `{slot}` holds a NaN or an infinity"),
            Error::MaskPadding(slot) => {
                write!(f, "tensor `{slot}`: sparsity mask has bits past the last element")
            }
            Error::ScratchTooSmall { needed, got } => write!(
                f,
                "scratch holds {got} f32 values but this model needs {needed}"
            ),
            Error::BadInput(what) => write!(f, "bad input: {what}"),
            Error::NonFiniteInput => write!(f, "bad input: NaN or infinity in the context"),
            Error::TimestepOutOfRange { timestep, max } => write!(
                f,
                "timestep {timestep} is past the model's maximum episode length {max}"
            ),
            Error::Unencodable(what) => write!(f, "cannot encode: {what}"),
            Error::TooLarge(what) => write!(f, "too large for this target: {what}"),
            Error::InputOutOfRange(what) => write!(f, "bad input: {what}"),
            Error::Overflow => write!(
                f,
                "the inputs drive the model past f32's range; the action is the neutral one"
            ),
        }
    }
}

impl core::error::Error for Error {}
