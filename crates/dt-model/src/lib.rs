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
mod bc;
mod block;
mod checkpoint;
mod config;
mod dataset;
mod dropout;
mod error;
mod fit;
mod fused;
mod layers;
mod matmul;
mod mlp;
mod model;
mod norm;
mod optim;
mod train;

pub use bc::{is_bc_checkpoint, BcCheckpoint, BcConfig, BcModel};
pub use checkpoint::{config_path, write_atomic, Checkpoint, Param, Weights};
pub use config::{Activation, DtConfig};
pub use dataset::{Dataset, Sample};
pub use dropout::Dropout;
pub use dt_runtime::Trajectory;
pub use error::{ModelError, Result};
pub use fit::{
    loss_csv, read_loss_csv, sibling, train, ModelKind, TrainOutcome, TrainRun,
    DEFAULT_RETURN_HORIZON,
};
pub use model::{Batch, DecisionTransformer};
pub use norm::Normalization;
pub use train::{saved_steps, Learner, LossPoint, TrainConfig, Trainer, WeightTransform};
