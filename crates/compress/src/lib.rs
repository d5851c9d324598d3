//! dt-compress: turns a checkpoint into a compressed `.tdt` blob for dt-runtime: uniform
//! quantization (1–8 bits), pruning (unstructured L1, structured L2 on neurons and heads),
//! fine-tuning after pruning and quantization-aware fine-tuning, in either order; and size
//! accounting ([`BlobStats`]).
//!
//! Quantization itself is defined once, in `dt_runtime::quant`; this crate decides which
//! tensors get which encoding, converts between transformers' layout and the runtime's, and
//! gives the fake-quantized checkpoint whose weights are bit for bit the runtime's.

mod error;
mod export;
mod prune;
mod size;
mod variant;

pub use error::{BadOption, CompressError, Result};
pub use export::{
    checkpoint_config, fake_quantize, import_blob, runtime_config, structure, to_blob,
    ExportOptions, Structure, Targets,
};
pub use prune::{
    l1_unstructured, l2_structured, prune, sparsity, units_to_prune, Masks, PruneSpec, Pruned,
};
pub use size::BlobStats;
pub use variant::{compress, Compressed, Order, Variant};
