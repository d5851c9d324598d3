//! The study as a library: what `tinydt pipeline` runs, from Rust.
//!
//! - [`PipelineConfig`] (in [`run_config`]): a run's every setting, its presets and checks.
//! - [`pipeline`]: the stages, each skipped when its output is up to date.
//! - [`catalogue`]: the variants a run makes, evaluates and reports, named once.
//! - [`records`]: the typed files a run's stages write and read back.
//! - [`shards`]: the parts of sharded `gaits` and `eval` runs, joined.
//! - [`stamp`]: the digests that tell a stage its inputs are unchanged.
//! - [`training`]: training with a counter and a loss plot.
//! - [`bench`](mod@bench): the speed measurements (runtime, training, physics) and their baselines.
//! - [`board`]: a blob's cost on Bittle's own board, measured under QEMU.
//! - [`report`]: `report.json`, `report.md` and the plots, from a run's records.
//! - [`plot`], [`filmstrip`]: the SVG charts and the side-view filmstrip.
//! - [`Progress`]: how long work says how far it is ([`Quiet`] for none).
//! - [`StudyError`]: what can go wrong, with [`Context`] saying what the study was doing.
//!
//! The quick preset's study, stopped after the evaluation, from a program:
//!
//! ```no_run
//! use dt_study::pipeline::{self, Request, Robot, Stage};
//! let model = std::sync::Arc::new(dt_sim::RobotModel::bittle());
//! let request = Request {
//!     cfg: dt_study::PipelineConfig::preset("quick")?,
//!     dir: "runs/from-rust".into(),
//!     robot: Robot {
//!         model,
//!         env: dt_sim::EnvConfig::default(),
//!         urdf: dt_sim::BITTLE_URDF.to_string(),
//!     },
//!     force: false,
//!     last: Some(Stage::Evaluate),
//!     shard: None,
//!     tinydt: None,
//! };
//! let report = pipeline::run(&request, &dt_study::Quiet)?;
//! assert!(report.is_none(), "stopped before the report");
//! let q4: dt_study::records::EvalRecord =
//!     dt_study::records::read_json("runs/from-rust/eval/q4.json".as_ref())?;
//! println!("Q4: mean return {:.1}", q4.summary.reward.mean);
//! # Ok::<(), dt_study::StudyError>(())
//! ```

pub mod bench;
pub mod board;
pub mod catalogue;
mod error;
pub mod filmstrip;
pub mod pipeline;
pub mod plot;
mod progress;
pub mod records;
pub mod report;
pub mod run_config;
pub mod shards;
mod stage;
pub mod stamp;
pub mod training;

pub use error::{error_line, Context, Result, StudyError};
pub use progress::{Counter, Progress, Quiet};
pub use run_config::PipelineConfig;
