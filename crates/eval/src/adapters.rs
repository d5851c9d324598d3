//! Candle checkpoints as a [`dt_sim::Policy`].

use dt_model::{BcModel, DecisionTransformer, Normalization};
use dt_runtime::{Window, WindowShape};
use dt_sim::{Action, History, Policy, PolicyError, ACTION_DIM};

use crate::error::{EvalError, Result};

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
    ) -> Result<Self> {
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
            .map_err(|e| EvalError::invalid(e.to_string()))?;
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
