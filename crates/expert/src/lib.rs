//! dt-expert: expert gaits from leg inverse kinematics, gait selection, demonstration
//! collection and the MCAP episode writer and reader.

mod collect;
mod episode_file;
mod error;
mod expert;
mod gait;
mod kinematics;
mod mcap_read;
mod selection;

pub use collect::{
    collect, collect_episode, collect_range, episode_expert, episode_file_name, record_episode,
    sim_settings, write_dataset_index, Actor, CollectConfig, DatasetIndex, IndexEntry, Recording,
    Robot,
};
pub use dt_runtime::Trajectory;
pub use episode_file::schema as topic_schema;
pub use episode_file::{
    episodes_in, inspect_episode, load_trajectories, read_episode, read_episode_file, read_poses,
    Episode, EpisodeMeta, EpisodeWriter, FileSummary, OnBadFile, Pose, StepMessages, StepRecord,
    TopicCount, SCHEMAS,
};
pub use error::ExpertError;
pub use expert::{Command, Expert, StrideChange, PEAK_OVER_LIMIT};
pub use gait::{Gait, GaitKind, MAX_STRIDE};
pub use kinematics::{bittle_legs, Leg, LegSolution};
pub use selection::{gait_outcomes, score_gaits, select, GaitOutcome, GaitScore, SelectConfig};
