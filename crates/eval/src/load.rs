//! Blobs, checkpoints and demonstrations read from disk, the file named in every error; the
//! checks a model must pass before it drives Bittle.

use std::path::Path;

use dt_model::{is_bc_checkpoint, BcCheckpoint, Checkpoint, Normalization};
use dt_runtime::Trajectory;
use dt_sim::{ACTION_DIM, STATE_DIM};

use crate::error::{EvalError, Result};

/// Reads a blob's bytes (parse them with [`parse_blob`]).
pub fn read_blob(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|source| EvalError::Read {
        path: path.into(),
        source,
    })
}

/// Parses the bytes of the blob at `path`.
pub fn parse_blob<'a>(path: &Path, bytes: &'a [u8]) -> Result<dt_runtime::Model<'a>> {
    dt_runtime::Model::parse(bytes).map_err(|e| EvalError::file(path, e))
}

/// A decision transformer or a BC baseline.
#[derive(Debug)]
pub enum AnyCheckpoint {
    /// A decision transformer.
    Dt(Checkpoint),
    /// The BC baseline.
    Bc(BcCheckpoint),
}

/// Loads either kind of checkpoint.
pub fn read_any_checkpoint(path: &Path) -> Result<AnyCheckpoint> {
    let named = |e: dt_model::ModelError| EvalError::file(path, e);
    let bytes = read_blob(path)?;
    if is_bc_checkpoint(&bytes) {
        return Ok(AnyCheckpoint::Bc(
            BcCheckpoint::from_safetensors(&bytes).map_err(named)?,
        ));
    }
    Ok(AnyCheckpoint::Dt(
        Checkpoint::load_bytes(path, &bytes).map_err(named)?,
    ))
}

/// Loads a decision-transformer checkpoint (a BC checkpoint is an error).
pub fn read_checkpoint(path: &Path) -> Result<Checkpoint> {
    match read_any_checkpoint(path)? {
        AnyCheckpoint::Dt(ck) => Ok(ck),
        AnyCheckpoint::Bc(_) => Err(EvalError::file(
            path,
            "a behaviour-cloning checkpoint; this needs a decision transformer",
        )),
    }
}

/// Reads every episode of `dir` as a plain trajectory (a bad file is an error naming it).
pub fn load_trajectories(dir: &Path) -> Result<Vec<Trajectory>> {
    dt_expert::load_trajectories(dir).map_err(|e| {
        EvalError::invalid(format!(
            "reading demonstrations (make them with `tinydt collect --out {}`): {e}",
            dir.display()
        ))
    })
}

/// Checks a model's observation and action sizes fit Bittle (`what` names the model).
pub fn check_sizes(what: &str, state_dim: usize, act_dim: usize) -> Result<()> {
    if state_dim != STATE_DIM || act_dim != ACTION_DIM {
        return Err(EvalError::invalid(format!("{what}: the model takes {state_dim} observations and gives {act_dim} actions; Bittle needs {STATE_DIM} and {ACTION_DIM}")));
    }
    Ok(())
}

/// A blob's normalisation.
pub fn blob_normalization(model: &dt_runtime::Model<'_>) -> Normalization {
    let c = model.config();
    let (s, a) = (c.state_dim, c.act_dim);
    Normalization {
        state_mean: (0..s).map(|i| model.state_norm(i).0).collect(),
        state_std: (0..s).map(|i| model.state_norm(i).1).collect(),
        action_offset: (0..a).map(|i| model.action_norm(i).0).collect(),
        action_scale: (0..a).map(|i| model.action_norm(i).1).collect(),
        return_scale: c.return_scale,
        return_horizon: c.return_horizon,
    }
}

/// The return a model with `norm` and episodes of `max_ep_len` steps is conditioned on by
/// default ([`Normalization::default_target`]). A checkpoint without our metadata has none.
pub fn default_target(norm: &Normalization, max_ep_len: usize) -> Option<f32> {
    let identity =
        *norm == Normalization::identity(norm.state_mean.len(), norm.action_offset.len());
    (!identity).then(|| norm.default_target(max_ep_len))
}

/// The return `policy` (its name) is conditioned on: `requested` (finite), or the model's
/// default.
pub fn target_return(
    requested: Option<f32>,
    policy: &str,
    norm: &Normalization,
    max_ep_len: usize,
) -> Result<f32> {
    match (requested, default_target(norm, max_ep_len)) {
        (Some(r), _) if r.is_finite() => Ok(r),
        (Some(r), _) => Err(EvalError::invalid(format!(
            "--target-return {r}: must be a finite number"
        ))),
        (None, Some(r)) => Ok(r),
        (None, None) => Err(EvalError::invalid(format!(
            "{policy}: the model carries no normalisation (saved by transformers?), so it has no \
             default target return; pass --target-return R"
        ))),
    }
}

/// The IK expert of `gait` at `velocity`, no action noise, paced for the servos of `env`.
pub fn builtin_expert(
    model: &dt_sim::RobotModel,
    env: &dt_sim::EnvConfig,
    gait: dt_expert::GaitKind,
    velocity: f32,
) -> Result<dt_expert::Expert> {
    let command = dt_expert::Command {
        gait: gait.gait(),
        velocity,
        action_noise: 0.0,
        seed: 0,
    };
    Ok(dt_expert::Expert::new(model, command)?.paced_for(env.servo.max_speed)?)
}
