//! dt-sim: the simulated Petoi Bittle quadruped.
//!
//! A URDF ([`RobotModel`], the bundled one written from `shared/bittle-facts.md`) becomes a
//! rapier3d reduced-coordinate multibody ([`Physics`]) with PD position servos
//! ([`ServoConfig`]: the paper's gains or realistic P1S ones). [`Env`] wraps it as the
//! paper's task: 8 joint targets in at 50 Hz, a 17-value IMU state and the paper's reward out
//! ([`RewardConfig`]), with per-episode randomisation from a seed ([`RandomizationConfig`]),
//! IMU noise and bias ([`ImuConfig`]) and fall detection ([`TerminationConfig`]). Any
//! [`Policy`] runs in it, one episode at a time ([`run_episode`]) or many in parallel with
//! results independent of the thread count ([`evaluate`]).

pub mod env;
pub mod error;
pub mod imu;
pub mod parallel;
pub mod physics;
pub mod policy;
pub mod randomization;
pub mod reward;
pub mod rng;
pub mod robot;
pub mod rollout;
#[cfg(feature = "runtime")]
pub mod runtime_policy;
pub mod servo;
pub mod stats;

pub use env::{
    make_state, Action, Env, EnvConfig, State, Step, StepInfo, TerminationConfig, ACTION_DIM,
    BALANCE_POSE, BITTLE_FEET, BITTLE_JOINTS, STATE_DIM,
};
pub use error::{SimError, UrdfError};
pub use imu::{Imu, ImuConfig, ImuReading};
pub use parallel::{map_indexed, PoolError, Threads};
pub use physics::{Friction, Physics, PhysicsConfig};
pub use policy::{BatchPolicy, EachEpisode, History, Policy, PolicyError, Stand, Trot};
pub use randomization::{EpisodeParams, Push, RandomizationConfig};
pub use reward::RewardConfig;
pub use rng::{episode_seed, Rng};
pub use robot::{RobotModel, BITTLE_URDF};
pub use rollout::{
    evaluate, evaluate_batched, run_episode, EpisodeResult, EvalConfig, EvalSummary, RolloutError,
    Transition,
};
#[cfg(feature = "runtime")]
pub use runtime_policy::{RuntimeBatch, RuntimePolicy};
pub use servo::ServoConfig;
pub use stats::Summary;
