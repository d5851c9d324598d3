//! dt-sim: the simulated Petoi Bittle quadruped.
//!
//! A URDF ([`RobotModel`], the bundled one written from `assets/bittle.urdf`, written from the robot's published geometry and masses) becomes a
//! rapier3d reduced-coordinate multibody ([`Physics`]) with PD position servos
//! ([`ServoConfig`]: the paper's gains or realistic P1S ones). [`Env`] wraps it as the
//! paper's task: 8 joint targets in at 50 Hz, a 17-value IMU state and the paper's reward out
//! ([`RewardConfig`]), with per-episode randomisation from a seed ([`RandomizationConfig`]),
//! IMU noise and bias ([`ImuConfig`]) and fall detection ([`TerminationConfig`]). Any
//! [`Policy`] runs in it, one episode at a time ([`run_episode`]) or many in parallel with
//! results independent of the thread count ([`evaluate`]).

mod env;
mod error;
mod imu;
mod legs;
mod metrics;
mod parallel;
mod physics;
mod policy;
mod randomization;
mod reward;
mod rng;
mod robot;
mod rollout;
#[cfg(feature = "runtime")]
mod runtime_policy;
mod servo;
mod stats;

/// dt-runtime's on-board velocity estimator, which the IMU model runs for
/// [`ImuVelocity::Estimated`].
pub use dt_runtime::{EstimatorConfig, LegGeometry, VelocityEstimator};
pub use env::{
    make_state, Action, Env, EnvConfig, State, Step, StepInfo, TerminationConfig, ACTION_DIM,
    BALANCE_POSE, BITTLE_FEET, BITTLE_JOINTS, STATE_DIM,
};
pub use error::{SimError, UrdfError};
pub use imu::{exact_reading, Imu, ImuConfig, ImuReading, ImuVelocity};
pub use legs::{LegPoints, Legs};
pub use metrics::{
    roll_pitch, stock_gait_similarity, yaw, GaitMetrics, RewardTerms, BITTLE_TROT, BITTLE_WALK,
};
pub use parallel::{
    available_cores, map_indexed, tests_support, PoolError, Threads, MAX_THREADS_PER_CORE,
};
pub use physics::{Friction, Physics, PhysicsConfig};
pub use policy::{BatchPolicy, EachEpisode, History, Policy, PolicyError, Stand, Trot};
pub use randomization::{EpisodeParams, Push, RandomizationConfig};
pub use reward::{RewardConfig, RewardKind, StepTerms};
pub use rng::{episode_seed, Rng};
pub use robot::{
    pose_from_urdf, Body, CollisionShape, Joint, JointKind, RobotModel, Shape, BITTLE_URDF,
};
pub use rollout::{
    evaluate, evaluate_batched, run_episode, EpisodeResult, EvalConfig, EvalSummary, OnStep,
    RolloutError, Transition, Watch,
};
#[cfg(feature = "runtime")]
pub use runtime_policy::{RuntimeBatch, RuntimePolicy};
pub use servo::ServoConfig;
pub use stats::{quantile, Summary};
