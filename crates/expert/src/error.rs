//! Errors of the expert crate.

/// What can go wrong with gaits, demonstrations or their files.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ExpertError {
    /// The robot description does not have a two-link planar leg where one is expected.
    #[error("leg geometry: {0}")]
    Geometry(String),
    /// A foot target is out of the leg's reach.
    #[error("foot target {distance:.4} m from the shoulder is out of reach ({min:.4}–{max:.4} m)")]
    Unreachable {
        /// Distance asked for.
        distance: f32,
        /// Shortest reach.
        min: f32,
        /// Longest reach.
        max: f32,
    },
    /// An unknown gait name.
    #[error("unknown gait `{0}` (walk, trot, pace, bound, pronk, gallop)")]
    UnknownGait(String),
    /// A commanded velocity the gait cannot produce.
    #[error("{0}")]
    Command(String),
    /// The simulator failed.
    #[error(transparent)]
    Sim(#[from] dt_sim::SimError),
    /// A rollout failed.
    #[error(transparent)]
    Rollout(#[from] dt_sim::RolloutError),
    /// The worker threads could not be started.
    #[error(transparent)]
    Pool(#[from] dt_sim::PoolError),
    /// An episode file is malformed (the text names the file and the problem).
    #[error("{path}: {what}")]
    BadFile {
        /// The file.
        path: String,
        /// What is wrong.
        what: String,
    },
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The error.
        source: std::io::Error,
    },
}
