//! What can go wrong running the study, in the library's own words.
//!
//! The domain crates' errors pass through as they are; [`StudyError::Context`] says what the
//! study was doing when one happened (the file, the stage, the variant), as a line of its own
//! before the cause, so that a caller printing the chain (`context: cause: ...`) reads the
//! same line the CLI prints.

use std::fmt::Display;

/// A study error: a refused request, a domain crate's error, or either of those with what the
/// study was doing when it happened.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    /// A request or a record that makes no sense (a bad config value, a missing variant, a
    /// record from another run, ...).
    #[error("{0}")]
    Invalid(String),
    /// What the study was doing when `source` happened.
    #[error("{context}")]
    Context {
        /// The file, stage or variant, and what was being done with it.
        context: String,
        /// What went wrong.
        #[source]
        source: Box<StudyError>,
    },
    /// A file or directory operation.
    #[error(transparent)]
    Io(#[from] std::io::Error),
    /// A record that is not valid JSON or not the expected record.
    #[error(transparent)]
    Json(#[from] serde_json::Error),
    /// A config file that is not valid TOML or not a run config.
    #[error(transparent)]
    Toml(#[from] toml::de::Error),
    /// A config that cannot be written as TOML.
    #[error(transparent)]
    TomlWrite(#[from] toml::ser::Error),
    /// Loading or evaluating a policy.
    #[error(transparent)]
    Eval(#[from] dt_eval::EvalError),
    /// A model, its training or its data.
    #[error(transparent)]
    Model(#[from] dt_model::ModelError),
    /// Compressing a model.
    #[error(transparent)]
    Compress(#[from] dt_compress::CompressError),
    /// The experts, their demonstrations or an episode file.
    #[error(transparent)]
    Expert(#[from] dt_expert::ExpertError),
    /// The simulator or its robot model.
    #[error(transparent)]
    Sim(#[from] dt_sim::SimError),
    /// A policy that could not act.
    #[error(transparent)]
    Policy(#[from] dt_sim::PolicyError),
    /// A rollout (the policy or the simulator).
    #[error(transparent)]
    Rollout(#[from] dt_sim::RolloutError),
    /// dt-runtime refused a blob or a context.
    #[error(transparent)]
    Runtime(#[from] dt_runtime::Error),
}

impl StudyError {
    /// A [`StudyError::Invalid`] error.
    pub fn invalid(message: impl Into<String>) -> StudyError {
        StudyError::Invalid(message.into())
    }
}

/// A result with [`StudyError`].
pub type Result<T, E = StudyError> = std::result::Result<T, E>;

/// Says what the study was doing when an error happened (or, on an `Option`, what is missing).
pub trait Context<T> {
    /// The error, or `None`, with `context` before it.
    fn context(self, context: impl Display) -> Result<T>;
    /// [`Context::context`] with the context made only on an error.
    fn with_context<C: Display>(self, context: impl FnOnce() -> C) -> Result<T>;
}

impl<T, E: Into<StudyError>> Context<T> for std::result::Result<T, E> {
    fn context(self, context: impl Display) -> Result<T> {
        self.with_context(|| context)
    }

    fn with_context<C: Display>(self, context: impl FnOnce() -> C) -> Result<T> {
        self.map_err(|e| StudyError::Context {
            context: context().to_string(),
            source: Box::new(e.into()),
        })
    }
}

impl<T> Context<T> for Option<T> {
    fn context(self, context: impl Display) -> Result<T> {
        self.ok_or_else(|| StudyError::Invalid(context.to_string()))
    }

    fn with_context<C: Display>(self, context: impl FnOnce() -> C) -> Result<T> {
        self.ok_or_else(|| StudyError::Invalid(context().to_string()))
    }
}

/// The one line an error prints: `e` and its causes joined by `: `, each cause once. Many
/// errors already show their source in their own message (`{path}: {source}`), so printing
/// every cause (as anyhow's `{:#}` does) would print that source twice; a cause whose text
/// the line already holds is left out.
pub fn error_line(e: &dyn std::error::Error) -> String {
    let mut line = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        let text = c.to_string();
        if !line.contains(&text) {
            line.push_str(": ");
            line.push_str(&text);
        }
        cause = c.source();
    }
    line
}

/// Returns a [`StudyError::Invalid`] built like `format!`.
macro_rules! bail {
    ($($arg:tt)*) => {
        return Err($crate::error::StudyError::Invalid(format!($($arg)*)))
    };
}
pub(crate) use bail;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_context_reads_before_its_cause() {
        let e: Result<()> = Err(StudyError::invalid("no such variant"));
        let e = e.context("models/variants.json").unwrap_err();
        assert_eq!(error_line(&e), "models/variants.json: no such variant");
        let missing: Result<u8> = None.context("eval/q4.json is missing");
        assert_eq!(error_line(&missing.unwrap_err()), "eval/q4.json is missing");
    }
}
