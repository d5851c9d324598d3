//! Policies: what chooses the next action, and the two built in for testing.

use crate::env::{Action, State, BALANCE_POSE};

/// What a policy may know of the episode so far: the states it saw (`states[t]` is the
/// state before action `t`), the actions it took and the rewards they earned, plus the
/// control period. At decision time there is one more state than actions.
#[derive(Debug, Clone, Default)]
pub struct History {
    /// States s_0 … s_t.
    pub states: Vec<State>,
    /// Actions a_0 … a_{t−1}.
    pub actions: Vec<Action>,
    /// Rewards r_0 … r_{t−1}.
    pub rewards: Vec<f32>,
    /// Control period (s).
    pub dt: f32,
}

impl History {
    /// The current time step t (number of actions taken).
    pub fn t(&self) -> usize {
        self.actions.len()
    }

    /// Episode time of the next action (s).
    pub fn time(&self) -> f32 {
        self.t() as f32 * self.dt
    }
}

/// A policy failed to produce an action (a model error, say).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("policy failed: {0}")]
pub struct PolicyError(pub String);

/// Chooses the next action from the episode's history.
pub trait Policy {
    /// The next action.
    fn act(&mut self, history: &History) -> Result<Action, PolicyError>;
}

/// Chooses actions for several episodes at once, for lockstep evaluation
/// ([`crate::evaluate_batched`]): each slot runs one episode at a time.
pub trait BatchPolicy {
    /// Starts episode `index` (its index in the run) in `slot`.
    fn start(&mut self, slot: usize, index: usize) -> Result<(), PolicyError>;

    /// The next action of the episode in each slot of `slots` (distinct), whose history is
    /// `histories[i]`, into `actions[i]`.
    fn act(
        &mut self,
        slots: &[usize],
        histories: &[&History],
        actions: &mut [Action],
    ) -> Result<(), PolicyError>;
}

/// Any [`Policy`] as a [`BatchPolicy`]: a policy of its own for each episode, made by
/// `make(index)` when the episode starts.
#[derive(Debug)]
pub struct EachEpisode<P, F> {
    make: F,
    slots: Vec<Option<P>>,
}

impl<P: Policy, F: Fn(usize) -> P> EachEpisode<P, F> {
    /// Slots whose episodes get their policies from `make`.
    pub fn new(make: F) -> Self {
        EachEpisode {
            make,
            slots: Vec::new(),
        }
    }
}

impl<P: Policy, F: Fn(usize) -> P> BatchPolicy for EachEpisode<P, F> {
    fn start(&mut self, slot: usize, index: usize) -> Result<(), PolicyError> {
        if self.slots.len() <= slot {
            self.slots.resize_with(slot + 1, || None);
        }
        self.slots[slot] = Some((self.make)(index));
        Ok(())
    }

    fn act(
        &mut self,
        slots: &[usize],
        histories: &[&History],
        actions: &mut [Action],
    ) -> Result<(), PolicyError> {
        for ((&slot, history), action) in slots.iter().zip(histories).zip(actions.iter_mut()) {
            let policy = self
                .slots
                .get_mut(slot)
                .and_then(Option::as_mut)
                .ok_or_else(|| PolicyError(format!("slot {slot} has no episode")))?;
            *action = policy.act(history)?;
        }
        Ok(())
    }
}

/// Holds the balance pose.
#[derive(Debug, Clone, Copy, Default)]
pub struct Stand;

impl Policy for Stand {
    fn act(&mut self, _: &History) -> Result<Action, PolicyError> {
        Ok(BALANCE_POSE)
    }
}

/// An open-loop trot: diagonal leg pairs (LF+RB, RF+LB) half a period apart, the shoulder
/// swinging sinusoidally about the balance pose and the knee folding to lift the foot while it
/// swings forward. No feedback at all: a baseline and a test of the physics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trot {
    /// Gait period (s). Default 0.5.
    pub period: f32,
    /// Shoulder swing amplitude (rad). Default 0.3.
    pub shoulder_amplitude: f32,
    /// Extra knee fold at mid-swing (rad). Default 0.4: with less the rear feet drag
    /// (they carry more of the body) and never leave the floor.
    pub knee_lift: f32,
}

impl Default for Trot {
    fn default() -> Self {
        Self {
            period: 0.5,
            shoulder_amplitude: 0.3,
            knee_lift: 0.4,
        }
    }
}

impl Trot {
    /// The action at time `t` (s).
    pub fn at(&self, t: f32) -> Action {
        // Legs LF, RF, RB, LB: LF and RB move together, RF and LB half a period later.
        const PHASE: [f32; 4] = [0.0, 0.5, 0.0, 0.5];
        let mut a = BALANCE_POSE;
        for (leg, phase) in PHASE.iter().enumerate() {
            let p = std::f32::consts::TAU * (t / self.period + phase);
            // The shoulder angle rises (foot moves back: stance) while cos p > 0 and falls
            // (foot swings forward) while cos p < 0; the knee folds during the swing.
            a[leg] += self.shoulder_amplitude * p.sin();
            a[leg + 4] -= self.knee_lift * (-p.cos()).max(0.0);
        }
        a
    }
}

impl Policy for Trot {
    fn act(&mut self, history: &History) -> Result<Action, PolicyError> {
        Ok(self.at(history.time()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trot_moves_diagonal_pairs_together_and_opposite_pairs_apart() {
        let trot = Trot::default();
        for i in 0..20 {
            let a = trot.at(i as f32 * 0.02);
            assert!((a[0] - a[2]).abs() < 1e-6 && (a[1] - a[3]).abs() < 1e-6);
            assert!((a[0] - BALANCE_POSE[0] + a[1] - BALANCE_POSE[1]).abs() < 1e-5);
        }
    }
}
