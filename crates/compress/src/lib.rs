//! dt-compress: turns a checkpoint into a compressed `.tdt` blob for dt-runtime.
//!
//! Quantization itself is defined once, in `dt_runtime::quant`; this crate decides which
//! tensors get which encoding, converts between transformers' layout and the runtime's, and
//! gives the fake-quantized checkpoint whose weights are bit for bit the runtime's.

mod error;
pub mod export;

pub use error::{CompressError, Result};
pub use export::{fake_quantize, import_blob, to_blob, ExportOptions, Targets};
