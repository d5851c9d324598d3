//! One episode as plain arrays: what the episode reader (dt-expert) produces and training
//! (dt-model) consumes, defined here so neither needs the other.

use alloc::vec::Vec;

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
