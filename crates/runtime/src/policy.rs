//! A stateful policy: keeps the last K timesteps and turns observations into actions.

use crate::forward::Context;
use crate::kernels::Kernel;
use crate::model::Model;
use crate::Error;

/// Runs a model step by step over an episode, in memory the caller provides.
///
/// Each [`Policy::act`] appends the observation (and the return-to-go, decremented by the
/// reward of the previous step) to a window of the last K timesteps, runs the model and
/// remembers the action it returns. When the window is full, the oldest timestep slides out.
/// Timesteps past the model's `max_ep_len` reuse its last embedding row.
#[derive(Debug)]
pub struct Policy<'m, 'b> {
    model: Model<'m>,
    kernel: Kernel,
    scratch: &'b mut [f32],
    states: &'b mut [f32],
    actions: &'b mut [f32],
    returns: &'b mut [f32],
    timesteps: &'b mut [u32],
    len: usize,
    step: u32,
    return_to_go: f32,
}

impl<'m, 'b> Policy<'m, 'b> {
    /// f32 values of `memory` a policy for `model` needs: its scratch plus the window.
    pub fn memory_len(model: &Model<'_>) -> usize {
        let c = model.config();
        model.scratch_len() + c.context * (c.state_dim + c.act_dim + 1)
    }

    /// A policy over `memory` ([`Policy::memory_len`] values) and `timesteps` (K values),
    /// conditioned on `target_return`, using the fastest kernel of this CPU.
    pub fn new(
        model: Model<'m>,
        memory: &'b mut [f32],
        timesteps: &'b mut [u32],
        target_return: f32,
    ) -> Result<Self, Error> {
        let c = *model.config();
        let needed = Self::memory_len(&model);
        if memory.len() < needed {
            return Err(Error::ScratchTooSmall {
                needed,
                got: memory.len(),
            });
        }
        if timesteps.len() < c.context {
            return Err(Error::BadInput("timesteps must hold K values"));
        }
        if !target_return.is_finite() {
            return Err(Error::NonFiniteInput);
        }
        let (scratch, rest) = memory.split_at_mut(model.scratch_len());
        let (states, rest) = rest.split_at_mut(c.context * c.state_dim);
        let (actions, rest) = rest.split_at_mut(c.context * c.act_dim);
        let (returns, _) = rest.split_at_mut(c.context);
        Ok(Policy {
            model,
            kernel: Kernel::best(),
            scratch,
            states,
            actions,
            returns,
            timesteps: &mut timesteps[..c.context],
            len: 0,
            step: 0,
            return_to_go: target_return,
        })
    }

    /// Uses `kernel` for the matrix products.
    pub fn with_kernel(mut self, kernel: Kernel) -> Self {
        self.kernel = kernel;
        self
    }

    /// Starts a new episode conditioned on `target_return`.
    pub fn reset(&mut self, target_return: f32) {
        self.len = 0;
        self.step = 0;
        self.return_to_go = target_return;
    }

    /// The return-to-go the next step will be conditioned on.
    pub fn return_to_go(&self) -> f32 {
        self.return_to_go
    }

    /// The next action for `observation` into `action`; `last_reward` is the reward the
    /// previous action earned (ignored on the first step of an episode).
    pub fn act(
        &mut self,
        observation: &[f32],
        last_reward: f32,
        action: &mut [f32],
    ) -> Result<(), Error> {
        let c = *self.model.config();
        let (sd, ad, k) = (c.state_dim, c.act_dim, c.context);
        if observation.len() != sd {
            return Err(Error::BadInput(
                "the observation must hold state_dim values",
            ));
        }
        if action.len() != ad {
            return Err(Error::BadInput(
                "the action buffer must hold act_dim values",
            ));
        }
        if !last_reward.is_finite() || observation.iter().any(|v| !v.is_finite()) {
            return Err(Error::NonFiniteInput);
        }
        let rtg = if self.step > 0 {
            self.return_to_go - last_reward
        } else {
            self.return_to_go
        };
        if self.len == k {
            self.states.copy_within(sd.., 0);
            self.actions.copy_within(ad.., 0);
            self.returns.copy_within(1.., 0);
            self.timesteps.copy_within(1.., 0);
            self.len -= 1;
        }
        let i = self.len;
        self.states[i * sd..(i + 1) * sd].copy_from_slice(observation);
        self.actions[i * ad..(i + 1) * ad].fill(0.0);
        self.returns[i] = rtg;
        self.timesteps[i] = self.step.min(c.max_ep_len as u32 - 1);
        let n = i + 1;
        let ctx = Context {
            states: &self.states[..n * sd],
            actions: &self.actions[..n * ad],
            returns_to_go: &self.returns[..n],
            timesteps: &self.timesteps[..n],
        };
        self.model
            .infer_with(self.kernel, &ctx, self.scratch, action)?;
        self.actions[i * ad..(i + 1) * ad].copy_from_slice(action);
        self.len = n;
        self.step = self.step.saturating_add(1);
        self.return_to_go = rtg;
        Ok(())
    }
}

/// A [`Policy`] that allocates its own memory.
#[cfg(feature = "alloc")]
#[derive(Debug)]
pub struct OwnedPolicy<'m> {
    model: Model<'m>,
    kernel: Kernel,
    memory: alloc::vec::Vec<f32>,
    timesteps: alloc::vec::Vec<u32>,
    state: (usize, u32, f32),
}

#[cfg(feature = "alloc")]
impl<'m> OwnedPolicy<'m> {
    /// A policy for `model` conditioned on `target_return`.
    pub fn new(model: Model<'m>, target_return: f32) -> Result<Self, Error> {
        if !target_return.is_finite() {
            return Err(Error::NonFiniteInput);
        }
        Ok(OwnedPolicy {
            model,
            kernel: Kernel::best(),
            memory: alloc::vec![0.0; Policy::memory_len(&model)],
            timesteps: alloc::vec![0; model.config().context],
            state: (0, 0, target_return),
        })
    }

    /// Uses `kernel` for the matrix products.
    pub fn with_kernel(mut self, kernel: Kernel) -> Self {
        self.kernel = kernel;
        self
    }

    /// Starts a new episode conditioned on `target_return`.
    pub fn reset(&mut self, target_return: f32) {
        self.state = (0, 0, target_return);
    }

    /// See [`Policy::act`].
    pub fn act(
        &mut self,
        observation: &[f32],
        last_reward: f32,
        action: &mut [f32],
    ) -> Result<(), Error> {
        let (len, step, rtg) = self.state;
        let mut p = Policy::new(self.model, &mut self.memory, &mut self.timesteps, rtg)?
            .with_kernel(self.kernel);
        p.len = len;
        p.step = step;
        p.act(observation, last_reward, action)?;
        self.state = (p.len, p.step, p.return_to_go);
        Ok(())
    }
}
