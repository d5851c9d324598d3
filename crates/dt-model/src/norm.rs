//! Input and output normalisation that travels with a checkpoint.

use serde::{Deserialize, Serialize};

use crate::error::{ModelError, Result};

/// How raw observations, actions and returns map to what the network sees.
///
/// The network sees `(s − state_mean) / state_std`, `(a − action_offset) / action_scale` and
/// `return token / return_scale`; its tanh output `y` means the action
/// `action_offset + action_scale · y`. The return token is the return-to-go (horizon 0) or
/// the mean reward per step over the next `return_horizon` steps ([`dt_runtime::return_token`]
/// is how a policy makes it from a target).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Normalization {
    /// Per-component observation mean.
    pub state_mean: Vec<f32>,
    /// Per-component observation standard deviation (positive).
    pub state_std: Vec<f32>,
    /// Per-joint action offset (the middle of the joint's range).
    pub action_offset: Vec<f32>,
    /// Per-joint action scale (half the joint's range; positive).
    pub action_scale: Vec<f32>,
    /// Return tokens are divided by this (positive). With a horizon: the 99th percentile of
    /// the demonstrations' reward rates, which is also the most a policy asks for.
    pub return_scale: f32,
    /// What the return token measures: 0 the classic return-to-go (to the episode's end),
    /// H > 0 the mean reward per step over the next H steps. Checkpoints saved before it
    /// existed read as 0.
    #[serde(default)]
    pub return_horizon: usize,
}

impl Normalization {
    /// The model's normalised output `y` as actions: `offset + scale · y`.
    pub fn denormalize_action(&self, y: &[f32]) -> Vec<f32> {
        y.iter()
            .enumerate()
            .map(|(j, v)| self.action_offset[j] + self.action_scale[j] * v)
            .collect()
    }

    /// No normalisation: what a checkpoint saved by transformers implies.
    pub fn identity(state_dim: usize, act_dim: usize) -> Normalization {
        Normalization {
            state_mean: vec![0.0; state_dim],
            state_std: vec![1.0; state_dim],
            action_offset: vec![0.0; act_dim],
            action_scale: vec![1.0; act_dim],
            return_scale: 1.0,
            return_horizon: 0,
        }
    }

    /// The target return a policy is conditioned on by default, for episodes of
    /// `max_ep_len` steps: the best demonstration return (horizon 0), or the best reward
    /// rate held for a whole episode.
    pub fn default_target(&self, max_ep_len: usize) -> f32 {
        dt_runtime::default_target(self.return_scale, self.return_horizon, max_ep_len)
    }

    /// Checks lengths, finiteness and positivity.
    pub fn validate(&self, state_dim: usize, act_dim: usize) -> Result<()> {
        let bad = |m: &str| Err(ModelError::Config(format!("normalisation: {m}")));
        if self.state_mean.len() != state_dim || self.state_std.len() != state_dim {
            return bad("state_mean and state_std need state_dim values");
        }
        if self.action_offset.len() != act_dim || self.action_scale.len() != act_dim {
            return bad("action_offset and action_scale need act_dim values");
        }
        let all = self
            .state_mean
            .iter()
            .chain(&self.state_std)
            .chain(&self.action_offset)
            .chain(&self.action_scale)
            .chain(std::iter::once(&self.return_scale));
        if all.into_iter().any(|v| !v.is_finite()) {
            return bad("a value is NaN or infinite");
        }
        let positive = self
            .state_std
            .iter()
            .chain(&self.action_scale)
            .chain(std::iter::once(&self.return_scale))
            .all(|v| *v > 0.0);
        if !positive {
            return bad("state_std, action_scale and return_scale must be positive");
        }
        Ok(())
    }
}
