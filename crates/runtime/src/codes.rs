//! The C ABI's error codes, defined once: each [`Error`] variant's number, and every code's
//! `DT_ERR_*` name and message. `capi/include/dt_runtime.h` spells the same table as `#define`s
//! (a test reads the header against [`CODES`]); the C library's `dt_error_message` reads it.

use crate::Error;

/// One error code of the C ABI.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Code {
    /// Its value (0 is success, errors are negative).
    pub value: i32,
    /// Its name in `dt_runtime.h`.
    pub name: &'static str,
    /// What it means, NUL-terminated for C (see [`Code::text`]).
    pub message: &'static str,
}

impl Code {
    /// The message without its NUL.
    pub fn text(&self) -> &'static str {
        self.message.trim_end_matches('\0')
    }
}

macro_rules! codes {
    ($($value:literal $name:literal $message:literal,)*) => {
        /// Every code of the C ABI, success first.
        pub const CODES: &[Code] = &[
            $(Code { value: $value, name: $name, message: concat!($message, "\0") },)*
        ];
    };
}

codes! {
    0 "DT_OK" "ok",
    -1 "DT_ERR_TRUNCATED" "the blob is truncated",
    -2 "DT_ERR_BAD_MAGIC" "not a tinydt blob (bad magic; expected TINYDT)",
    -3 "DT_ERR_UNSUPPORTED_VERSION" "the blob's format version is not supported (this runtime reads 1 and 2)",
    -4 "DT_ERR_LENGTH_MISMATCH" "the payload length differs from the header's (truncated or padded file)",
    -5 "DT_ERR_CRC_MISMATCH" "CRC mismatch: the blob is corrupted",
    -6 "DT_ERR_BAD_CONFIG" "bad config in the blob",
    -7 "DT_ERR_BAD_NUMBER" "a number in the blob is out of range, NaN or infinite",
    -8 "DT_ERR_TENSOR_COUNT" "the tensor table has the wrong number of entries",
    -9 "DT_ERR_TENSOR_NAME" "a tensor table entry has the wrong name",
    -10 "DT_ERR_BAD_SHAPE" "a tensor has another shape than the config implies",
    -11 "DT_ERR_UNKNOWN_ENCODING" "a tensor has an unknown encoding",
    -12 "DT_ERR_BAD_QUANTIZATION" "a tensor has a bad quantization",
    -13 "DT_ERR_DATA_OUT_OF_BOUNDS" "a tensor's data lies outside the data section",
    -14 "DT_ERR_DATA_LENGTH" "a tensor's data length does not fit its shape and encoding",
    -15 "DT_ERR_NON_FINITE_TENSOR" "a tensor holds a NaN or an infinity",
    -16 "DT_ERR_MASK_PADDING" "a sparsity mask has bits past the last element",
    -17 "DT_ERR_SCRATCH_TOO_SMALL" "the scratch memory is too small for this model",
    -18 "DT_ERR_BAD_INPUT" "bad input",
    -19 "DT_ERR_NON_FINITE_INPUT" "NaN or infinity in the observation or the reward",
    -20 "DT_ERR_TIMESTEP_OUT_OF_RANGE" "the episode is longer than the model's timestep embedding",
    -21 "DT_ERR_UNENCODABLE" "the model cannot be encoded",
    -22 "DT_ERR_OTHER" "other runtime error",
    -23 "DT_ERR_TOO_LARGE" "the model needs more memory than this target can address",
    -24 "DT_ERR_INPUT_OUT_OF_RANGE" "an input is outside what the sensor or joint can report (a corrupted reading)",
    -25 "DT_ERR_OVERFLOW" "the inputs drive the model past f32's range; the action is the neutral one",
    -100 "DT_ERR_NULL" "a pointer argument is NULL",
    -101 "DT_ERR_MISALIGNED" "the memory block is not 16-byte aligned",
    -102 "DT_ERR_MEMORY_TOO_SMALL" "the memory block is smaller than dt_policy_memory_bytes() or dt_estimator_memory_bytes()",
    -103 "DT_ERR_BAD_SETTINGS" "an estimator setting is not finite and positive (period, gravity) or a leg value is not finite",
    -104 "DT_ERR_OVERLAP" "two buffers overlap (the observation and the action, or the blob and the memory)",
}

/// The code of `name`, a name of [`CODES`]. Evaluated in a `const` block, a name not there
/// is a compile error.
pub const fn code_of(name: &str) -> i32 {
    let mut i = 0;
    while i < CODES.len() {
        if const_eq(CODES[i].name, name) {
            return CODES[i].value;
        }
        i += 1;
    }
    panic!("not a name of CODES")
}

const fn const_eq(a: &str, b: &str) -> bool {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    if a.len() != b.len() {
        return false;
    }
    let mut i = 0;
    while i < a.len() {
        if a[i] != b[i] {
            return false;
        }
        i += 1;
    }
    true
}

/// The message of `code` (NUL-terminated), or of an unknown code.
pub fn message(code: i32) -> &'static str {
    CODES
        .iter()
        .find(|c| c.value == code)
        .map_or("unknown error code\0", |c| c.message)
}

impl Error {
    /// This error's code in the C ABI ([`CODES`]).
    pub fn code(&self) -> i32 {
        match self {
            Error::Truncated { .. } => const { code_of("DT_ERR_TRUNCATED") },
            Error::BadMagic => const { code_of("DT_ERR_BAD_MAGIC") },
            Error::UnsupportedVersion(_) => const { code_of("DT_ERR_UNSUPPORTED_VERSION") },
            Error::LengthMismatch { .. } => const { code_of("DT_ERR_LENGTH_MISMATCH") },
            Error::CrcMismatch { .. } => const { code_of("DT_ERR_CRC_MISMATCH") },
            Error::BadConfig(_) => const { code_of("DT_ERR_BAD_CONFIG") },
            Error::BadNumber(_) => const { code_of("DT_ERR_BAD_NUMBER") },
            Error::TensorCount { .. } => const { code_of("DT_ERR_TENSOR_COUNT") },
            Error::TensorName(_) => const { code_of("DT_ERR_TENSOR_NAME") },
            Error::BadShape { .. } => const { code_of("DT_ERR_BAD_SHAPE") },
            Error::UnknownEncoding { .. } => const { code_of("DT_ERR_UNKNOWN_ENCODING") },
            Error::BadQuantization { .. } => const { code_of("DT_ERR_BAD_QUANTIZATION") },
            Error::DataOutOfBounds(_) => const { code_of("DT_ERR_DATA_OUT_OF_BOUNDS") },
            Error::DataLength { .. } => const { code_of("DT_ERR_DATA_LENGTH") },
            Error::NonFinite(_) => const { code_of("DT_ERR_NON_FINITE_TENSOR") },
            Error::MaskPadding(_) => const { code_of("DT_ERR_MASK_PADDING") },
            Error::ScratchTooSmall { .. } => const { code_of("DT_ERR_SCRATCH_TOO_SMALL") },
            Error::BadInput(_) => const { code_of("DT_ERR_BAD_INPUT") },
            Error::NonFiniteInput => const { code_of("DT_ERR_NON_FINITE_INPUT") },
            Error::TimestepOutOfRange { .. } => const { code_of("DT_ERR_TIMESTEP_OUT_OF_RANGE") },
            Error::Unencodable(_) => const { code_of("DT_ERR_UNENCODABLE") },
            Error::TooLarge(_) => const { code_of("DT_ERR_TOO_LARGE") },
            Error::InputOutOfRange(_) => const { code_of("DT_ERR_INPUT_OUT_OF_RANGE") },
            Error::Overflow => const { code_of("DT_ERR_OVERFLOW") },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_are_distinct_named_and_terminated() {
        for (i, a) in CODES.iter().enumerate() {
            assert!(
                a.message.ends_with('\0') && !a.text().contains('\0'),
                "{a:?}"
            );
            assert!(a.name.starts_with("DT_"), "{a:?}");
            for b in &CODES[i + 1..] {
                assert!(a.value != b.value && a.name != b.name, "{a:?} {b:?}");
            }
        }
        assert_eq!(code_of("DT_ERR_OVERFLOW"), -25);
        assert_eq!(message(-9999), "unknown error code\0");
        assert_eq!(Error::BadMagic.code(), -2);
        assert_eq!(Error::Overflow.code(), -25);
    }
}
