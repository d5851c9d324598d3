//! Evaluate the study's policies from Rust, without the `tinydt` binary.
//!
//! - [`PolicySpec`]: what to run (stand, trot, the IK expert with its gait and speed, a
//!   `.tdt` blob with its plan, a decision-transformer or BC checkpoint), parsed from the
//!   names the CLI takes or built directly.
//! - [`load`]: blobs, checkpoints and demonstrations read with the file named in every error.
//! - [`CandlePolicy`], [`BcPolicy`]: candle checkpoints as a [`dt_sim::Policy`].
//! - [`evaluate`]: a policy on seeded randomised episodes (a [`Watch`] sees them run), a blob's
//!   episodes served in lockstep batches by dt-runtime.
//! - [`conditioning`]: does a decision transformer obey its target return (the sweep and the
//!   return token's probe).
//! - [`SimPilot`]: any of them driving a real Bittle through [`dt_bittle::Driver`].
//! - [`selection`]: a model chosen among its training snapshots by how they walk.
//! - [`collect_parts`]: a collection split into shards, indexed once every shard is in.
//! - [`shard`]: one share of a run's episodes, and the parts of a sharded evaluation merged
//!   back into exactly the unsharded results.
//!
//! ```no_run
//! use dt_eval::{evaluate, PolicySpec, Watch};
//! let model = std::sync::Arc::new(dt_sim::RobotModel::bittle());
//! let env = dt_sim::EnvConfig::default();
//! let spec = PolicySpec::blob("runs/quick/models/q4.tdt");
//! let results = evaluate(&model, &env, dt_sim::EvalConfig::new(20, 0), &spec.run(), Watch::NONE)?;
//! println!("{}", dt_sim::EvalSummary::of(&results).reward.mean);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod adapters;
pub mod collect_parts;
pub mod conditioning;
mod error;
mod evaluate;
pub mod load;
mod pilot;
pub mod selection;
pub mod shard;
mod spec;

pub use adapters::{BcPolicy, CandlePolicy};
pub use conditioning::{Conditioning, DemoReturns, Measurement, RobotEnv, SweepPoint, TokenProbe};
pub use dt_sim::Watch;
pub use error::EvalError;
pub use evaluate::{batch_or_default, evaluate, policy_digest, LoadedPolicy, DEFAULT_BATCH};
pub use pilot::SimPilot;
pub use spec::{PolicyRun, PolicySpec, POLICY_NAMES};
