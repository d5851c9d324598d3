//! A policy on seeded randomised episodes: results in index order, the same whatever the
//! thread count or batch.

use std::sync::Arc;

use dt_model::{BcModel, DecisionTransformer, Normalization};
use dt_sim::{
    evaluate as sim_evaluate, evaluate_batched, EnvConfig, EpisodeResult, EvalConfig, Policy,
    RobotModel, RuntimeBatch, Stand, Trot, Watch,
};

use crate::error::{EvalError, Result};
use crate::load::{
    blob_normalization, builtin_expert, check_sizes, parse_blob, read_any_checkpoint, read_blob,
    target_return, AnyCheckpoint,
};
use crate::spec::{PolicyRun, PolicySpec};

/// Episodes a worker serves together when a batch of 0 is asked for: the fastest measured
/// (BENCHMARKS.md, `tinydt eval --batch`).
pub const DEFAULT_BATCH: usize = 16;

/// `batch`, 0 meaning [`DEFAULT_BATCH`].
pub fn batch_or_default(batch: usize) -> usize {
    if batch == 0 {
        DEFAULT_BATCH
    } else {
        batch
    }
}

/// A policy read and checked, ready to run: one episode at a time ([`LoadedPolicy::policy`],
/// a robot's loop) or many ([`LoadedPolicy::evaluate`]).
#[derive(Debug)]
pub struct LoadedPolicy {
    name: String,
    kind: Kind,
}

#[derive(Debug)]
enum Kind {
    Stand,
    Trot,
    Expert(Box<dt_expert::Expert>),
    Blob(Blob),
    Dt {
        model: Box<DecisionTransformer>,
        norm: Normalization,
        target: f32,
    },
    Bc {
        model: Box<BcModel>,
        norm: Normalization,
    },
}

impl LoadedPolicy {
    /// Reads `run`'s policy (a blob or checkpoint from disk, the expert built for `robot` and
    /// the servos of `env`) and checks it fits Bittle and has a finite target.
    pub fn load(run: &PolicyRun, robot: &RobotModel, env: &EnvConfig) -> Result<LoadedPolicy> {
        let name = run.spec.name();
        let target = |norm: &Normalization, max_ep_len| {
            target_return(run.target_return, &name, norm, max_ep_len)
        };
        let kind = match &run.spec {
            PolicySpec::Stand => Kind::Stand,
            PolicySpec::Trot => Kind::Trot,
            PolicySpec::Expert { gait, velocity } => {
                // No action noise, so every episode's expert is the same: built (legs, stride
                // scan) once and cloned.
                Kind::Expert(Box::new(builtin_expert(robot, env, *gait, *velocity)?))
            }
            PolicySpec::Blob { path, int8 } => {
                let bytes = read_blob(path)?;
                let blob = parse_blob(path, &bytes)?;
                let c = *blob.config();
                check_sizes(&name, c.state_dim, c.act_dim)?;
                let target = target(&blob_normalization(&blob), c.max_ep_len)?;
                RuntimeBatch::new(blob, blob_plan(*int8, 1), target)
                    .map_err(|e| EvalError::file(path, e))?;
                Kind::Blob(Blob {
                    bytes,
                    target,
                    int8: *int8,
                })
            }
            PolicySpec::Checkpoint { path } => {
                let build = |e| EvalError::file(path, format!("cannot build the model: {e}"));
                match read_any_checkpoint(path)? {
                    AnyCheckpoint::Dt(ck) => {
                        let target = target(&ck.normalization, ck.config.max_ep_len)?;
                        check_sizes(&name, ck.config.state_dim, ck.config.act_dim)?;
                        let model = Box::new(ck.model().map_err(build)?);
                        crate::CandlePolicy::new(&model, &ck.normalization, target)?;
                        Kind::Dt {
                            model,
                            norm: ck.normalization,
                            target,
                        }
                    }
                    AnyCheckpoint::Bc(ck) => {
                        check_sizes(&name, ck.config.state_dim, ck.config.act_dim)?;
                        Kind::Bc {
                            model: Box::new(ck.model().map_err(build)?),
                            norm: ck.normalization,
                        }
                    }
                }
            }
        };
        Ok(LoadedPolicy { name, kind })
    }

    /// dt-runtime's refusal of this policy's blob, naming it.
    fn refused(&self, e: impl std::fmt::Display) -> EvalError {
        EvalError::invalid(format!("{}: {e}", self.name))
    }

    /// Its name as `--policy` gives it.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The policy for one episode (a blob runs on its fastest kernel, one context at a time).
    pub fn policy(&self) -> Result<Box<dyn Policy + '_>> {
        Ok(match &self.kind {
            Kind::Stand => Box::new(Stand),
            Kind::Trot => Box::new(Trot::default()),
            Kind::Expert(e) => Box::new(e.as_ref().clone()),
            Kind::Blob(b) => {
                let (blob, plan) = (b.model()?, blob_plan(b.int8, 1));
                let policy = dt_sim::RuntimePolicy::new(blob, plan, b.target);
                Box::new(policy.map_err(|e| self.refused(e))?)
            }
            Kind::Dt {
                model,
                norm,
                target,
            } => Box::new(crate::CandlePolicy::new(model, norm, *target)?),
            Kind::Bc { model, norm } => Box::new(crate::BcPolicy::new(model, norm)),
        })
    }

    /// Runs it on `config.episodes` randomised episodes (results in index order), `watch`
    /// seeing them as they run.
    pub fn evaluate(
        &self,
        robot: &Arc<RobotModel>,
        env: &EnvConfig,
        config: EvalConfig,
        watch: Watch<'_>,
    ) -> Result<Vec<EpisodeResult>> {
        let results = match &self.kind {
            Kind::Stand => sim_evaluate(robot, env, config, |_| Stand, watch),
            Kind::Trot => sim_evaluate(robot, env, config, |_| Trot::default(), watch),
            Kind::Expert(e) => sim_evaluate(robot, env, config, |_| e.as_ref().clone(), watch),
            Kind::Blob(b) => {
                let blob = b.model()?;
                let batch = |n| RuntimeBatch::new(blob, blob_plan(b.int8, n), b.target);
                // The largest batch this run serves, checked once: a smaller one of the same
                // model and target cannot fail to build.
                batch(config.batch.max(1)).map_err(|e| self.refused(e))?;
                let make = |n| batch(n).expect("checked model");
                evaluate_batched(robot, env, config, make, watch)
            }
            Kind::Dt {
                model,
                norm,
                target,
            } => {
                let make =
                    |_| crate::CandlePolicy::new(model, norm, *target).expect("checked target");
                sim_evaluate(robot, env, config, make, watch)
            }
            Kind::Bc { model, norm } => {
                let make = |_| crate::BcPolicy::new(model, norm);
                sim_evaluate(robot, env, config, make, watch)
            }
        };
        Ok(results?)
    }
}

/// A blob read and checked by [`LoadedPolicy::load`].
#[derive(Debug)]
struct Blob {
    bytes: Vec<u8>,
    target: f32,
    int8: bool,
}

impl Blob {
    fn model(&self) -> Result<dt_runtime::Model<'_>> {
        Ok(dt_runtime::Model::parse(&self.bytes)?)
    }
}

/// The plan a blob runs with: the fastest kernel, `batch` contexts a call.
fn blob_plan(int8: bool, batch: usize) -> dt_runtime::Plan {
    dt_runtime::Plan::new(dt_runtime::Kernel::best())
        .with_batch(batch)
        .with_int8(int8)
}

/// Runs `run` on `config.episodes` randomised episodes (results in index order), `watch`
/// seeing them as they run ([`Watch::NONE`]: nothing).
pub fn evaluate(
    robot: &Arc<RobotModel>,
    env: &EnvConfig,
    config: EvalConfig,
    run: &PolicyRun,
    watch: Watch<'_>,
) -> Result<Vec<EpisodeResult>> {
    LoadedPolicy::load(run, robot, env)?.evaluate(robot, env, config, watch)
}

/// A policy file's CRC-32 and length (`builtin` for stand, trot and the expert): what a
/// shard's part records so that parts of different files are not merged.
pub fn policy_digest(spec: &PolicySpec) -> Result<String> {
    match spec.file() {
        None => Ok("builtin".into()),
        Some(p) => {
            let bytes = read_blob(p)?;
            Ok(format!(
                "crc32 {:08x}, {} bytes",
                crc32fast::hash(&bytes),
                bytes.len()
            ))
        }
    }
}
