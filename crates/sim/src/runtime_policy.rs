//! dt-runtime's policies as simulator policies (feature `runtime`): evaluate a `.tdt` blob
//! exactly as a robot runs it, its window and returns-to-go included.

use dt_runtime::{BatchPolicy as RuntimeBatchPolicy, Model, OwnedPolicy, Plan};

use crate::env::{Action, ACTION_DIM, STATE_DIM};
use crate::policy::{BatchPolicy, History, Policy, PolicyError};

fn runtime_error(e: dt_runtime::Error) -> PolicyError {
    PolicyError(e.to_string())
}

/// Checks that `model` reads Bittle's observation and gives its action.
fn check_dims(model: &Model<'_>) -> Result<(), PolicyError> {
    let c = model.config();
    if c.state_dim != STATE_DIM || c.act_dim != ACTION_DIM {
        return Err(PolicyError(format!(
            "the model takes {} observations and gives {} actions; Bittle needs {STATE_DIM} and {ACTION_DIM}",
            c.state_dim, c.act_dim
        )));
    }
    Ok(())
}

/// The newest observation of `history` and the reward of the action before it.
fn newest(history: &History) -> (&[f32], f32) {
    let state = history.states.last().map_or(&[][..], |s| &s[..]);
    (state, history.rewards.last().copied().unwrap_or(0.0))
}

/// A `.tdt` model run by [`dt_runtime::OwnedPolicy`], one episode per policy: each
/// [`Policy::act`] hands it the newest observation and the last reward.
#[derive(Debug)]
pub struct RuntimePolicy<'m> {
    policy: OwnedPolicy<'m>,
}

impl<'m> RuntimePolicy<'m> {
    /// A policy for `model` running `plan`, conditioned on `target_return`.
    pub fn new(model: Model<'m>, plan: Plan, target_return: f32) -> Result<Self, PolicyError> {
        check_dims(&model)?;
        let policy = OwnedPolicy::with_plan(model, plan, target_return).map_err(runtime_error)?;
        Ok(RuntimePolicy { policy })
    }
}

impl Policy for RuntimePolicy<'_> {
    fn act(&mut self, history: &History) -> Result<Action, PolicyError> {
        let (observation, reward) = newest(history);
        let mut action = [0.0; ACTION_DIM];
        self.policy
            .act(observation, reward, &mut action)
            .map_err(runtime_error)?;
        Ok(action)
    }
}

/// A `.tdt` model run by [`dt_runtime::BatchPolicy`]: the episodes of a lockstep group are
/// served by one forward pass per step, each exactly as a [`RuntimePolicy`] of its own.
#[derive(Debug)]
pub struct RuntimeBatch<'m> {
    policy: RuntimeBatchPolicy<'m>,
    target_return: f32,
}

impl<'m> RuntimeBatch<'m> {
    /// `plan.batch` slots of `model`, each episode conditioned on `target_return`.
    pub fn new(model: Model<'m>, plan: Plan, target_return: f32) -> Result<Self, PolicyError> {
        check_dims(&model)?;
        let policy = RuntimeBatchPolicy::new(model, plan, target_return).map_err(runtime_error)?;
        Ok(RuntimeBatch {
            policy,
            target_return,
        })
    }
}

impl BatchPolicy for RuntimeBatch<'_> {
    fn start(&mut self, slot: usize, _index: usize) -> Result<(), PolicyError> {
        if slot >= self.policy.slots() {
            return Err(PolicyError(format!(
                "slot {slot} past a batch of {}",
                self.policy.slots()
            )));
        }
        self.policy
            .reset(slot, self.target_return)
            .map_err(|e| PolicyError(e.to_string()))
    }

    fn act(
        &mut self,
        slots: &[usize],
        histories: &[&History],
        actions: &mut [Action],
    ) -> Result<(), PolicyError> {
        let (observations, rewards): (Vec<&[f32]>, Vec<f32>) =
            histories.iter().map(|h| newest(h)).unzip();
        // Bittle's actions are fixed-size arrays: the runtime writes them in place.
        self.policy
            .act(slots, &observations, &rewards, actions.as_flattened_mut())
            .map_err(runtime_error)?;
        Ok(())
    }
}
