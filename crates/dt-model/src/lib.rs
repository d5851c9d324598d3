//! dt-model: the decision transformer and the MLP behaviour-cloning baseline in candle, their
//! training and their Hugging Face-compatible checkpoints.
//!
//! Not built yet: this crate is the subject of the decision-transformer issue. It will depend
//! on candle-core and candle-nn only (see ARCHITECTURE.md).
