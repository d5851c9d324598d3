//! Errors of the model crate.

/// What can go wrong building, loading or running a model.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ModelError {
    /// A tensor the config needs is not in the checkpoint.
    #[error("tensor `{0}` is missing from the checkpoint")]
    MissingTensor(String),
    /// A tensor has another shape than the config implies.
    #[error("tensor `{name}` has shape {found:?} but the config needs {expected:?}")]
    BadShape {
        /// Tensor name.
        name: String,
        /// Shape the config implies.
        expected: Vec<usize>,
        /// Shape found.
        found: Vec<usize>,
    },
    /// A tensor is not stored as f32.
    #[error("tensor `{name}` is {dtype}, only F32 checkpoints are supported")]
    BadDtype {
        /// Tensor name.
        name: String,
        /// Its dtype.
        dtype: String,
    },
    /// A tensor holds NaN or infinity.
    #[error("tensor `{0}` holds a NaN or an infinity")]
    NonFinite(String),
    /// The checkpoint file is not valid safetensors.
    #[error("not a valid safetensors file: {0}")]
    Safetensors(String),
    /// The config is invalid, or two configs disagree.
    #[error("config: {0}")]
    Config(String),
    /// An input has the wrong shape or holds NaN.
    #[error("bad input: {0}")]
    BadInput(String),
    /// Training produced a NaN or infinite loss or gradient.
    #[error("training diverged at step {step}: the loss or a gradient is NaN or infinite (try a lower learning rate)")]
    Diverged {
        /// The step (from 1).
        step: usize,
    },
    /// A candle operation failed.
    #[error("candle: {0}")]
    Candle(#[from] candle_core::Error),
    /// A caller's checkpoint hook (`on_save`) failed; its error as it is.
    #[error(transparent)]
    Hook(Box<dyn std::error::Error + Send + Sync>),
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The error.
        source: std::io::Error,
    },
}

/// Results of this crate.
pub type Result<T> = std::result::Result<T, ModelError>;
