//! Owned data: one episode as plain arrays (what the episode reader, dt-expert, produces and
//! training, dt-model, consumes, defined here so neither needs the other), and an owned
//! context window.

use alloc::vec::Vec;

use crate::Context;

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
}
