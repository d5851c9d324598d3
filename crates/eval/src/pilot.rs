//! A dt-sim [`Policy`] as a [`dt_bittle::Pilot`]: what `tinydt drive` hands the robot's
//! control loop, usable from any program driving a Bittle.

use dt_bittle::Pilot;
use dt_sim::{Action, History, ImuReading, Policy, RewardConfig, State};

/// `policy` driving a robot: it keeps the history the policy reads (the states the driver
/// observed, the actions commanded, the rewards estimated with `reward`).
pub struct SimPilot<'a> {
    name: String,
    policy: &'a mut dyn Policy,
    history: History,
    reward: RewardConfig,
}

impl std::fmt::Debug for SimPilot<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimPilot")
            .field("name", &self.name)
            .finish_non_exhaustive()
    }
}

impl<'a> SimPilot<'a> {
    /// `policy` (named `name` in errors), its rewards as `reward` scores them.
    pub fn new(name: &str, policy: &'a mut dyn Policy, reward: RewardConfig) -> Self {
        SimPilot {
            name: name.into(),
            policy,
            history: History::default(),
            reward,
        }
    }

    /// What the policy has seen so far.
    pub fn history(&self) -> &History {
        &self.history
    }
}

impl Pilot for SimPilot<'_> {
    fn name(&self) -> &str {
        &self.name
    }

    fn start(&mut self, state: &State) {
        self.history = History {
            dt: dt_bittle::CONTROL_DT,
            states: vec![*state],
            ..History::default()
        };
    }

    fn act(&mut self, state: &State) -> Result<Action, String> {
        match self.history.states.last_mut() {
            Some(last) => *last = *state,
            None => self.history.states.push(*state),
        }
        self.policy.act(&self.history).map_err(|e| e.to_string())
    }

    fn reward(&self, reading: &ImuReading, action: &Action, previous: &Action, turned: f32) -> f32 {
        self.reward.reward(reading, action, previous, turned)
    }

    fn record(&mut self, action: &Action, reward: f32, next: &State) {
        self.history.actions.push(*action);
        self.history.rewards.push(reward);
        self.history.states.push(*next);
    }
}
