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

/// A change of stride during an episode: from `at` seconds on, the stride moves to
/// `fraction` of the gait's longest reachable stride (its reach) over 0.5 s.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StrideChange {
    /// When the change starts (s from the episode's start).
    pub at: f32,
    /// The new stride as a fraction of the reach, in [0, 1].
    pub fraction: f32,
}

/// A gait-following policy: feet on the gait's trajectories around the balance stance, joint
/// angles from inverse kinematics. Open loop apart from the clock.
#[derive(Debug, Clone)]
pub struct Expert {
    legs: [Leg; 4],
    neutral: [[f32; 2]; 4],
    command: Command,
    stride: f32,
    reach: f32,
    changes: Vec<StrideChange>,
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

/// How far a gait's peak joint speed may exceed the servo's speed limit
/// ([`Expert::paced_for`]). The peak lasts a moment at mid-swing; a slewed set point that
/// falls behind there catches up before touchdown while the peak is under twice the limit.
/// Measured with the P1S (4.2 rad/s, BENCHMARKS.md): the 0.6 s trot (peak 6.7 rad/s) and walks
/// of 1.0–1.4 s (peaks 7–10) move at 0.06–0.14 m/s; the 0.7 s walk (14) turns on the spot; and
/// slowing every gait to a peak of 4.2 (a factor of 1) halves their speed.
pub const PEAK_OVER_LIMIT: f32 = 2.0;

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
            reach,
            changes: Vec::new(),
            rng: Rng::new(command.seed, 0x6578_7065_7274),
            clamped_steps: 0,
        })
    }

    /// The stride the command maps to (m).
    pub fn stride(&self) -> f32 {
        self.stride
    }

    /// The longest stride every leg reaches without clamping a joint (m).
    pub fn reach(&self) -> f32 {
        self.reach
    }

    /// The same expert following `changes` (in time order, fractions in [0, 1]) instead of
    /// its command's constant stride: the stride starts at zero, and each change moves it from
    /// where it is to `fraction · reach` over 0.5 s. Call before
    /// [`Expert::paced_for`], which then paces the gait for the full reach, so every
    /// episode of a gait keeps the same period whatever its strides.
    pub fn with_stride_changes(mut self, changes: &[StrideChange]) -> Result<Expert, ExpertError> {
        let ordered = changes.windows(2).all(|w| w[0].at <= w[1].at);
        let sane = changes
            .iter()
            .all(|c| c.at.is_finite() && c.at >= 0.0 && (0.0..=1.0).contains(&c.fraction));
        if !(ordered && sane) {
            return Err(ExpertError::Command(
                "stride changes must be in time order, at t ≥ 0, with fractions in [0, 1]".into(),
            ));
        }
        self.changes = changes.to_vec();
        Ok(self)
    }

    /// The stride changes it follows (empty: the command's constant stride).
    pub fn stride_changes(&self) -> &[StrideChange] {
        &self.changes
    }

    /// The stride at time `t` (m, before the start-up lift ramp).
    pub fn stride_at(&self, t: f32) -> f32 {
        let ramp =
            |from: f32, to: f32, since: f32| from + (to - from) * (since / RAMP).clamp(0.0, 1.0);
        if self.changes.is_empty() {
            return ramp(0.0, self.stride, t);
        }
        // (stride when the current change began, its target, its start)
        let mut current = (0.0f32, 0.0f32, 0.0f32);
        for c in self.changes.iter().take_while(|c| c.at <= t) {
            let (from, to, at) = current;
            current = (ramp(from, to, c.at - at), c.fraction * self.reach, c.at);
        }
        let (from, to, at) = current;
        ramp(from, to, t - at)
    }

    /// The mean commanded forward speed over the first `seconds` (m/s): the stride's mean
    /// over the stance time.
    pub fn mean_commanded_speed(&self, seconds: f32) -> f32 {
        const N: usize = 1000;
        let g = &self.command.gait;
        let sum: f32 = (0..N)
            .map(|k| self.stride_at(seconds * (k as f32 + 0.5) / N as f32))
            .sum();
        sum / N as f32 / (g.duty * g.period)
    }

    /// The command it follows (after [`Expert::paced_for`], with the paced gait).
    pub fn command(&self) -> &Command {
        &self.command
    }

    /// Fastest any joint target moves over one cycle of the gait (rad/s), from the inverse
    /// kinematics sampled 400 times a cycle.
    pub fn peak_joint_speed(&self) -> Result<f32, ExpertError> {
        const N: usize = 400;
        let gait = &self.command.gait;
        let stride = if self.changes.is_empty() {
            self.stride
        } else {
            self.reach
        };
        let angles = |t: f32| self.solve(t, stride, 1.0).map(|(a, _)| a);
        let dt = gait.period / N as f32;
        let mut previous = angles(0.0)?;
        let mut peak = 0.0f32;
        for k in 1..=N {
            let next = angles(k as f32 * dt)?;
            for (a, b) in next.iter().zip(&previous) {
                peak = peak.max((a - b).abs() / dt);
            }
            previous = next;
        }
        Ok(peak)
    }

    /// The same expert with its gait slowed, stride kept, so that no joint target moves faster
    /// than [`PEAK_OVER_LIMIT`] times `max_joint_speed` (rad/s; a servo's speed limit, `None`
    /// for none). A servo that cannot follow its target lags behind it and the planned
    /// footfalls never happen: the 0.7 s walk asks for 14 rad/s at mid-swing, where the P1S
    /// tracks 4.2, and turns on the spot. The commanded speed drops with the period.
    pub fn paced_for(mut self, max_joint_speed: Option<f32>) -> Result<Expert, ExpertError> {
        let Some(limit) = max_joint_speed.filter(|v| v.is_finite() && *v > 0.0) else {
            return Ok(self);
        };
        let limit = limit * PEAK_OVER_LIMIT;
        let peak = self.peak_joint_speed()?;
        if peak > limit {
            // Joint trajectories keep their shape in phase: speeds scale as 1 / period.
            self.command.gait.period *= peak / limit;
        }
        Ok(self)
    }

    /// The joint targets at time `t` (s), without noise.
    pub fn targets(&mut self, t: f32) -> Result<Action, ExpertError> {
        let (action, clamped) = self.solve(t, self.stride_at(t), (t / RAMP).min(1.0))?;
        self.clamped_steps += clamped as usize;
        Ok(action)
    }

    /// The joint angles that put every foot on the gait at time `t` with `stride` and the
    /// lift scaled by `lift`, and whether any had to be clamped to its limit.
    fn solve(&self, t: f32, stride: f32, lift: f32) -> Result<(Action, bool), ExpertError> {
        let mut action = BALANCE_POSE;
        let mut clamped = false;
        for i in 0..4 {
            let d = self.command.gait.foot_offset(i, t, stride);
            let target = [self.neutral[i][0] + d[0], self.neutral[i][1] + d[1] * lift];
            let s = self.legs[i].inverse(target)?;
            clamped |= s.clamped[0] || s.clamped[1];
            action[i] = s.angles[0];
            action[4 + i] = s.angles[1];
        }
        Ok((action, clamped))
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gait::GaitKind;

    fn expert(kind: GaitKind) -> Expert {
        let command = Command {
            gait: kind.gait(),
            velocity: 0.2,
            action_noise: 0.0,
            seed: 0,
        };
        Expert::new(&RobotModel::bittle(), command).unwrap()
    }

    #[test]
    fn stride_changes_ramp_from_where_the_stride_is() {
        let e = expert(GaitKind::Trot);
        let r = e.reach();
        assert!(r > 0.02, "{r}");
        // The constant command ramps up from zero over RAMP.
        assert_eq!(e.stride_at(0.0), 0.0);
        assert!((e.stride_at(0.25) - 0.5 * e.stride()).abs() < 1e-6);
        assert_eq!(e.stride_at(3.0), e.stride());
        let c = |at, fraction| StrideChange { at, fraction };
        let s = e
            .clone()
            .with_stride_changes(&[c(0.0, 1.0), c(2.0, 0.0), c(2.25, 0.5)])
            .unwrap();
        assert!((s.stride_at(0.25) - 0.5 * r).abs() < 1e-6);
        assert!((s.stride_at(1.0) - r).abs() < 1e-6);
        // Halfway down to zero when the next change starts: from 0.5·r to 0.5·r, flat.
        assert!((s.stride_at(2.25) - 0.5 * r).abs() < 1e-6);
        assert!((s.stride_at(2.5) - 0.5 * r).abs() < 1e-6);
        assert!((s.stride_at(9.0) - 0.5 * r).abs() < 1e-6);
        assert!(e
            .clone()
            .with_stride_changes(&[c(1.0, 0.5), c(0.5, 0.5)])
            .is_err());
        assert!(e.clone().with_stride_changes(&[c(0.0, 1.5)]).is_err());
        // Full reach the whole time commands reach / stance.
        let full = e.clone().with_stride_changes(&[c(0.0, 1.0)]).unwrap();
        let g = full.command().gait;
        let v = full.mean_commanded_speed(20.0);
        assert!((v - r / (g.duty * g.period)).abs() < 0.02 * v, "{v}");
    }

    #[test]
    fn pacing_slows_a_gait_to_what_the_servo_can_follow_and_keeps_the_stride() {
        let walk = expert(GaitKind::Walk);
        let peak = walk.peak_joint_speed().unwrap();
        assert!(peak > 2.0 * 4.2, "the 0.7 s walk outruns the P1S: {peak}");
        let paced = walk.clone().paced_for(Some(4.2)).unwrap();
        let limit = PEAK_OVER_LIMIT * 4.2;
        let after = paced.peak_joint_speed().unwrap();
        assert!((after - limit).abs() < 0.02 * limit, "{after} vs {limit}");
        assert_eq!(paced.stride(), walk.stride());
        assert!(paced.command().gait.period > walk.command().gait.period);
        // No limit, or one the gait stays under: unchanged.
        let free = walk.clone().paced_for(None).unwrap();
        assert_eq!(free.command(), walk.command());
        let trot = expert(GaitKind::Trot);
        assert_eq!(
            trot.clone().paced_for(Some(4.2)).unwrap().command(),
            trot.command()
        );
    }
}
