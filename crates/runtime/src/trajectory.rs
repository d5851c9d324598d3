//! Owned data: one episode as plain arrays (what the episode reader, dt-expert, produces and
//! training, dt-model, consumes, defined here so neither needs the other), and an owned
//! context window.

use alloc::vec::Vec;

use crate::{Config, Context};

/// A [`Context`] that owns its arrays (for tools and tests; the robot's window is
/// [`crate::Window`]).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct OwnedContext {
    /// `n · state_dim` observations.
    pub states: Vec<f32>,
    /// `n · act_dim` or `(n − 1) · act_dim` actions.
    pub actions: Vec<f32>,
    /// `n` returns-to-go.
    pub returns_to_go: Vec<f32>,
    /// `n` timesteps.
    pub timesteps: Vec<u32>,
}

impl OwnedContext {
    /// A full context of `config`'s K steps with fixed, varied values: the steady state of an
    /// episode, what timings use (`tinydt bench runtime`, the pipeline's µs per action).
    /// Timesteps end 500 steps in, or earlier when the model's episodes are shorter.
    pub fn full(config: &Config) -> OwnedContext {
        let (k, sd, ad) = (config.context, config.state_dim, config.act_dim);
        let first = config.max_ep_len.saturating_sub(k).min(500) as u32;
        OwnedContext {
            states: (0..k * sd)
                .map(|i| ((i * 7919) % 200) as f32 / 100.0 - 1.0)
                .collect(),
            actions: (0..(k - 1) * ad)
                .map(|i| ((i * 104_729) % 200) as f32 / 200.0 - 0.5)
                .collect(),
            returns_to_go: (0..k).map(|i| 200.0 - i as f32).collect(),
            timesteps: (0..k as u32)
                .map(|i| (first + i).min(config.max_ep_len as u32 - 1))
                .collect(),
        }
    }

    /// The borrowed view the model reads.
    pub fn view(&self) -> Context<'_> {
        Context {
            states: &self.states,
            actions: &self.actions,
            returns_to_go: &self.returns_to_go,
            timesteps: &self.timesteps,
        }
    }
}

/// One episode as plain arrays, one row per control step.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Trajectory {
    /// `len · state_dim` observations; row `t` is the state before action `t`.
    pub states: Vec<f32>,
    /// `len · act_dim` actions.
    pub actions: Vec<f32>,
    /// `len` rewards.
    pub rewards: Vec<f32>,
}

impl Trajectory {
    /// Number of steps.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// Whether it has no step.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// The sum of the rewards (accumulated in f64).
    pub fn total_return(&self) -> f32 {
        self.rewards.iter().map(|r| *r as f64).sum::<f64>() as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use alloc::vec;

    #[test]
    fn the_return_is_the_sum_of_the_rewards() {
        let t = Trajectory {
            states: vec![0.0; 6],
            actions: vec![0.0; 4],
            rewards: vec![1.5, 2.5],
        };
        assert_eq!((t.len(), t.is_empty(), t.total_return()), (2, false, 4.0));
        assert!(Trajectory::default().is_empty());
    }

    #[test]
    fn a_full_context_fits_short_episodes_too() {
        let config = Config {
            state_dim: 3,
            act_dim: 2,
            context: 5,
            hidden: 8,
            n_layer: 1,
            head_dim: 8,
            max_ep_len: 4,
            activation: crate::Activation::Relu,
            action_tanh: true,
            ln_eps: 1e-5,
            return_scale: 1.0,
            return_horizon: 0,
        };
        let c = OwnedContext::full(&config);
        assert_eq!(
            (c.states.len(), c.actions.len(), c.returns_to_go.len()),
            (15, 8, 5)
        );
        assert!(c.timesteps.iter().all(|t| *t < 4), "{:?}", c.timesteps);
        let long = OwnedContext::full(&Config {
            max_ep_len: 1000,
            ..config
        });
        assert_eq!(long.timesteps, [500, 501, 502, 503, 504]);
    }
}
