//! Models as `dt_sim::Policy`: a `.tdt` blob through dt-runtime (the deployable path) or a
//! `.safetensors` checkpoint through candle, conditioned on a target return.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use dt_model::is_bc_checkpoint;
use dt_model::{BcCheckpoint, BcModel, Checkpoint, DecisionTransformer, Normalization};
use dt_runtime::{Window, WindowShape};
use dt_sim::{Action, History, Policy, PolicyError, ACTION_DIM, STATE_DIM};

/// What `--policy` accepts, for its help.
pub const POLICY_HELP: &str = "The policy: `stand` (hold the balance pose), `trot` (open-loop trot, period 0.5 s), `expert` (the inverse-kinematics expert, see --gait and --velocity), a `.tdt` blob (run by dt-runtime, the deployable path) or a `.safetensors` checkpoint (a decision transformer or the BC baseline, run by candle).";

/// The options of `--policy` that `eval` and `drive` share.
#[derive(Debug, Clone, clap::Args)]
pub struct PolicyArgs {
    /// The expert's gait (walk, trot, pace, bound, pronk, gallop).
    #[arg(long, default_value = "trot")]
    pub gait: String,
    /// The expert's commanded forward speed (m/s).
    #[arg(long, default_value_t = 0.2)]
    pub velocity: f32,
    /// Return a decision transformer is conditioned on, decremented by each reward.
    /// Default: the best demonstration return, which training stores in the model.
    #[arg(long, value_name = "R")]
    pub target_return: Option<f32>,
}

/// A policy given on the command line.
#[derive(Debug, Clone)]
pub enum PolicySource {
    /// A built-in policy by name (`stand`, `trot`).
    Builtin(String),
    /// A runtime blob.
    Blob(PathBuf),
    /// A candle checkpoint.
    Checkpoint(PathBuf),
}

impl PolicySource {
    /// `stand`, `trot`, `expert`, `FILE.tdt` or `FILE.safetensors`.
    pub fn parse(s: &str) -> anyhow::Result<PolicySource> {
        match s {
            "stand" | "trot" | "expert" => return Ok(PolicySource::Builtin(s.to_string())),
            _ => {}
        }
        let path = PathBuf::from(s);
        match path.extension().and_then(|e| e.to_str()) {
            Some("tdt") => Ok(PolicySource::Blob(path)),
            Some("safetensors") => Ok(PolicySource::Checkpoint(path)),
            _ => bail!(
                "--policy {s}: expected stand, trot, expert, a .tdt blob or a .safetensors checkpoint"
            ),
        }
    }
}

/// Reads a blob's bytes, with the file named in any error (parse them with [`parse_blob`]).
pub fn read_blob(path: &Path) -> anyhow::Result<Vec<u8>> {
    std::fs::read(path).with_context(|| format!("{}: cannot read", path.display()))
}

/// Parses the bytes of the blob at `path`, naming the file in any error.
pub fn parse_blob<'a>(path: &Path, bytes: &'a [u8]) -> anyhow::Result<dt_runtime::Model<'a>> {
    dt_runtime::Model::parse(bytes).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

/// Loads a decision-transformer checkpoint, with the file named in any error.
pub fn read_checkpoint(path: &Path) -> anyhow::Result<Checkpoint> {
    match read_any_checkpoint(path)? {
        AnyCheckpoint::Dt(ck) => Ok(ck),
        AnyCheckpoint::Bc(_) => bail!(
            "{}: a behaviour-cloning checkpoint; this needs a decision transformer",
            path.display()
        ),
    }
}

/// A decision transformer or a BC baseline.
#[derive(Debug)]
pub enum AnyCheckpoint {
    /// A decision transformer.
    Dt(Checkpoint),
    /// The BC baseline.
    Bc(BcCheckpoint),
}

/// Loads either kind of checkpoint, with the file named in any error.
pub fn read_any_checkpoint(path: &Path) -> anyhow::Result<AnyCheckpoint> {
    let named = |e: dt_model::ModelError| anyhow::anyhow!("{}: {e}", path.display());
    let bytes = std::fs::read(path).with_context(|| format!("{}: cannot read", path.display()))?;
    if is_bc_checkpoint(&bytes) {
        return Ok(AnyCheckpoint::Bc(
            BcCheckpoint::from_safetensors(&bytes).map_err(named)?,
        ));
    }
    Ok(AnyCheckpoint::Dt(Checkpoint::load(path).map_err(named)?))
}

/// The return a model with `norm` and episodes of `max_ep_len` steps is conditioned on by
/// default ([`Normalization::default_target`]). A checkpoint without our metadata has none.
pub fn default_target(norm: &Normalization, max_ep_len: usize) -> Option<f32> {
    let identity =
        *norm == Normalization::identity(norm.state_mean.len(), norm.action_offset.len());
    (!identity).then(|| norm.default_target(max_ep_len))
}

/// The return `policy` is conditioned on: `requested` (`--target-return`, finite), or the
/// model's default (the best demonstration return, or with a return horizon the best reward
/// rate held throughout).
pub fn target_return(
    requested: Option<f32>,
    policy: &str,
    norm: &Normalization,
    max_ep_len: usize,
) -> anyhow::Result<f32> {
    match (requested, default_target(norm, max_ep_len)) {
        (Some(r), _) if r.is_finite() => Ok(r),
        (Some(r), _) => bail!("--target-return {r}: must be a finite number"),
        (None, Some(r)) => Ok(r),
        (None, None) => bail!(
            "{policy}: the model carries no normalisation (saved by transformers?), so it has no \
             default target return; pass --target-return R"
        ),
    }
}

/// The `expert` policy of `eval` and `drive`: the IK expert of `gait` at `velocity`, no
/// action noise, paced for the servos of `env`.
pub fn builtin_expert(
    model: &std::sync::Arc<dt_sim::RobotModel>,
    env: &dt_sim::EnvConfig,
    gait: &str,
    velocity: f32,
) -> anyhow::Result<dt_expert::Expert> {
    let command = dt_expert::Command {
        gait: dt_expert::GaitKind::parse(gait)?.gait(),
        velocity,
        action_noise: 0.0,
        seed: 0,
    };
    Ok(dt_expert::Expert::new(model, command)?.paced_for(env.servo.max_speed)?)
}

fn to_action(v: &[f32]) -> Result<Action, PolicyError> {
    let mut a = [0.0; ACTION_DIM];
    if v.len() != ACTION_DIM {
        return Err(PolicyError(format!(
            "the model gives {} actions, Bittle has 8",
            v.len()
        )));
    }
    a.copy_from_slice(v);
    Ok(a)
}

/// Checks a model's observation and action sizes fit Bittle.
pub fn check_sizes(what: &str, state_dim: usize, act_dim: usize) -> anyhow::Result<()> {
    if state_dim != STATE_DIM || act_dim != ACTION_DIM {
        bail!("{what}: the model takes {state_dim} observations and gives {act_dim} actions; Bittle needs {STATE_DIM} and {ACTION_DIM}");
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

/// A checkpoint run by candle, its context kept by dt-runtime's [`Window`] (the same window
/// a robot keeps), so candle and a blob see the same context.
#[derive(Debug)]
pub struct CandlePolicy<'a> {
    model: &'a DecisionTransformer,
    norm: &'a Normalization,
    window: Window<Vec<f32>, Vec<u32>>,
}

impl<'a> CandlePolicy<'a> {
    /// A policy for `model` conditioned on `target` (finite).
    pub fn new(
        model: &'a DecisionTransformer,
        norm: &'a Normalization,
        target: f32,
    ) -> anyhow::Result<Self> {
        let c = model.config();
        let shape = WindowShape {
            state_dim: c.state_dim,
            act_dim: c.act_dim,
            context: c.context,
            max_ep_len: c.max_ep_len,
            return_horizon: norm.return_horizon,
            return_scale: norm.return_scale,
        };
        let memory = vec![0.0; Window::<Vec<f32>, Vec<u32>>::memory_len(shape)];
        let window = Window::new(shape, memory, vec![0; c.context], target)
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        Ok(CandlePolicy {
            model,
            norm,
            window,
        })
    }
}

impl Policy for CandlePolicy<'_> {
    fn act(&mut self, history: &History) -> Result<Action, PolicyError> {
        let fail = |e: &dyn std::fmt::Display| PolicyError(e.to_string());
        let observation = history.states.last().map_or(&[][..], |s| &s[..]);
        let reward = history.rewards.last().copied().unwrap_or(0.0);
        self.window
            .push(observation, reward)
            .map_err(|e| fail(&e))?;
        let a = self
            .model
            .act(self.norm, &self.window.context())
            .map_err(|e| fail(&e))?;
        let action = to_action(&a)?;
        self.window.record(&action);
        Ok(action)
    }
}

/// The BC baseline run by candle on the last `history` states.
#[derive(Debug)]
pub struct BcPolicy<'a> {
    model: &'a BcModel,
    norm: &'a Normalization,
}

impl<'a> BcPolicy<'a> {
    /// A policy for `model`.
    pub fn new(model: &'a BcModel, norm: &'a Normalization) -> Self {
        BcPolicy { model, norm }
    }
}

impl Policy for BcPolicy<'_> {
    fn act(&mut self, history: &History) -> Result<Action, PolicyError> {
        let h = self.model.config().history;
        let t = history.t();
        let first = (t + 1).saturating_sub(h);
        let states: Vec<f32> = history.states[first..=t]
            .iter()
            .flatten()
            .copied()
            .collect();
        let a = self
            .model
            .act(self.norm, &states)
            .map_err(|e| PolicyError(e.to_string()))?;
        to_action(&a)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn policy_names_parse() {
        assert!(matches!(
            PolicySource::parse("trot"),
            Ok(PolicySource::Builtin(_))
        ));
        assert!(matches!(
            PolicySource::parse("m.tdt"),
            Ok(PolicySource::Blob(_))
        ));
        assert!(matches!(
            PolicySource::parse("m.safetensors"),
            Ok(PolicySource::Checkpoint(_))
        ));
        assert!(PolicySource::parse("walk").is_err());
    }
}
