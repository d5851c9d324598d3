//! dt-compress: quantization (1–8 bits), pruning, fine-tuning and honest size accounting,
//! exporting to the dt-runtime blob.
//!
//! Not built yet: this crate is the subject of the compression issue. It will depend on
//! dt-model and dt-runtime only (see ARCHITECTURE.md).
