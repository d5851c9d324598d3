//! Errors of the compression crate.

/// What can go wrong compressing or exporting a model.
#[derive(Debug, thiserror::Error)]
pub enum CompressError {
    /// The options do not make sense (the text says why).
    #[error("{0}")]
    Options(String),
    /// The model cannot be exported as it is (the text says why).
    #[error("cannot export: {0}")]
    Unsupported(String),
    /// The model crate failed.
    #[error(transparent)]
    Model(#[from] dt_model::ModelError),
    /// The runtime refused to encode or parse.
    #[error("blob: {0}")]
    Blob(#[from] dt_runtime::Error),
}

/// Results of this crate.
pub type Result<T> = std::result::Result<T, CompressError>;
