//! dt-model: the decision transformer in candle, laid out as Hugging Face transformers'
//! `DecisionTransformerModel` (same tensor names and shapes, so checkpoints load in both),
//! and its checkpoints.
//!
//! Also the behaviour-cloning baseline ([`BcModel`]) and training: [`Trainer`] step by step
//! (seeded, deterministic and resumable), or [`train`] for a whole run with its checkpoints,
//! training state and loss log on disk.
//!
//! It takes plain trajectories and knows nothing of MCAP or the simulator.

mod attention;
pub mod bc;
mod block;
pub mod checkpoint;
pub mod config;
pub mod dataset;
mod dropout;
mod error;
mod fit;
mod fused;
mod layers;
mod matmul;
mod mlp;
mod model;
pub mod norm;
pub mod optim;
pub mod train;

pub use bc::{BcCheckpoint, BcConfig, BcModel};
pub use checkpoint::{Checkpoint, Param, Weights};
pub use config::{Activation, DtConfig};
pub use dataset::{Dataset, Sample, Trajectory};
pub use dropout::Dropout;
pub use error::{ModelError, Result};
pub use fit::{loss_csv, read_loss_csv, sibling, train, ModelKind, TrainOutcome, TrainRun};
pub use model::{Batch, DecisionTransformer};
pub use norm::Normalization;
pub use train::{LossPoint, TrainConfig, Trainer};
