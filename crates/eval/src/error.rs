//! What can go wrong evaluating a policy, in the library's own words.

use std::path::PathBuf;

/// An evaluation error. Each names the file or the option it is about.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// A file that cannot be read.
    #[error("{}: cannot read", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// A file whose contents are wrong for what it is used as.
    #[error("{}: {message}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        message: String,
    },
    /// A request that makes no sense (an unknown policy name, a non-finite target, ...).
    #[error("{0}")]
    Invalid(String),
    /// A rollout failed (the policy or the simulator).
    #[error("evaluation failed")]
    Rollout(#[from] dt_sim::RolloutError),
    /// The IK expert could not be built.
    #[error(transparent)]
    Expert(#[from] dt_expert::ExpertError),
    /// A model or its data.
    #[error(transparent)]
    Model(#[from] dt_model::ModelError),
    /// dt-runtime refused a blob or a context.
    #[error(transparent)]
    Runtime(#[from] dt_runtime::Error),
}

impl EvalError {
    /// A [`EvalError::File`] error about `path`.
    pub fn file(path: impl Into<PathBuf>, message: impl std::fmt::Display) -> EvalError {
        EvalError::File {
            path: path.into(),
            message: message.to_string(),
        }
    }

    /// An [`EvalError::Invalid`] error.
    pub fn invalid(message: impl Into<String>) -> EvalError {
        EvalError::Invalid(message.into())
    }
}

/// A result with [`EvalError`].
pub type Result<T, E = EvalError> = std::result::Result<T, E>;
