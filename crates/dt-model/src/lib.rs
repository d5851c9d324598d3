//! dt-model: the decision transformer in candle, laid out as Hugging Face transformers'
//! `DecisionTransformerModel` (same tensor names and shapes, so checkpoints load in both),
//! and its checkpoints.
//!
//! It takes plain trajectories and knows nothing of MCAP or the simulator.

mod attention;
mod block;
pub mod checkpoint;
pub mod config;
mod error;
mod layers;
mod mlp;
mod model;
pub mod norm;

pub use checkpoint::{Checkpoint, Param, Weights};
pub use config::{Activation, DtConfig};
pub use error::{ModelError, Result};
pub use model::{Batch, DecisionTransformer, RawContext};
pub use norm::Normalization;
