//! The expert: a gait turned into joint targets through the legs' inverse kinematics.

use dt_sim::{Action, History, Policy, PolicyError, Rng, RobotModel, BALANCE_POSE};

use crate::error::ExpertError;
use crate::gait::Gait;
use crate::kinematics::{bittle_legs, Leg};

/// What an expert is asked to do.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    /// The gait.
    pub gait: Gait,
    /// Commanded forward speed (m/s).
    pub velocity: f32,
    /// Standard deviation of Gaussian noise added to every joint target (rad).
    pub action_noise: f32,
    /// Seed of that noise.
    pub seed: u64,
}

/// A gait-following policy: feet on the gait's trajectories around the balance stance, joint
/// angles from inverse kinematics. Open loop apart from the clock.
#[derive(Debug, Clone)]
pub struct Expert {
    legs: [Leg; 4],
    neutral: [[f32; 2]; 4],
    command: Command,
    stride: f32,
    rng: Rng,
    /// Control steps at which some joint target had to be clamped to its limit.
    pub clamped_steps: usize,
}

/// The longest stride (m, at most [`crate::gait::MAX_STRIDE`]) for which every point of every
/// leg's trajectory is reachable without clamping a joint: found by scanning in 1 mm steps.
pub fn max_stride(legs: &[Leg; 4], neutral: &[[f32; 2]; 4], gait: &Gait) -> f32 {
    let ok = |stride: f32| {
        (0..4).all(|i| {
            (0..=40).all(|k| {
                let t = gait.period * k as f32 / 40.0;
                let d = gait.foot_offset(i, t, stride);
                let target = [neutral[i][0] + d[0], neutral[i][1] + d[1]];
                matches!(legs[i].inverse(target), Ok(s) if s.clamped == [false, false])
            })
        })
    };
    let mut best = 0.0;
    let mut s = 0.001;
    while s <= crate::gait::MAX_STRIDE + 1e-6 && ok(s) {
        best = s;
        s += 0.001;
    }
    best
}

/// Seconds over which the stride ramps up from zero at the start of an episode.
const RAMP: f32 = 0.5;

impl Expert {
    /// An expert for the robot `model` (legs read from its URDF).
    pub fn new(model: &RobotModel, command: Command) -> Result<Expert, ExpertError> {
        if !command.velocity.is_finite()
            || !command.action_noise.is_finite()
            || command.action_noise < 0.0
        {
            return Err(ExpertError::Command(
                "velocity and noise must be finite, noise ≥ 0".into(),
            ));
        }
        let legs = bittle_legs(model)?;
        let neutral =
            core::array::from_fn(|i| legs[i].forward([BALANCE_POSE[i], BALANCE_POSE[4 + i]]));
        let reach = max_stride(&legs, &neutral, &command.gait);
        let (stride, _) = command.gait.stride_for(command.velocity);
        let stride = stride.clamp(-reach, reach);
        Ok(Expert {
            legs,
            neutral,
            command,
            stride,
            rng: Rng::new(command.seed, 0x6578_7065_7274),
            clamped_steps: 0,
        })
    }

    /// The stride the command maps to (m).
    pub fn stride(&self) -> f32 {
        self.stride
    }

    /// The joint targets at time `t` (s), without noise.
    pub fn targets(&mut self, t: f32) -> Result<Action, ExpertError> {
        let ramp = (t / RAMP).min(1.0);
        let mut action = BALANCE_POSE;
        let mut clamped = false;
        for i in 0..4 {
            let d = self.command.gait.foot_offset(i, t, ramp * self.stride);
            let target = [self.neutral[i][0] + d[0], self.neutral[i][1] + d[1] * ramp];
            let s = self.legs[i].inverse(target)?;
            clamped |= s.clamped[0] || s.clamped[1];
            action[i] = s.angles[0];
            action[4 + i] = s.angles[1];
        }
        self.clamped_steps += clamped as usize;
        Ok(action)
    }
}

impl Policy for Expert {
    fn act(&mut self, history: &History) -> Result<Action, PolicyError> {
        let mut a = self
            .targets(history.time())
            .map_err(|e| PolicyError(e.to_string()))?;
        if self.command.action_noise > 0.0 {
            for v in a.iter_mut() {
                *v += self.rng.normal(self.command.action_noise);
            }
        }
        Ok(a)
    }
}
