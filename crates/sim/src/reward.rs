//! The paper's reward (equation 1), computed from what the IMU reports.

use crate::imu::ImuReading;

/// Coefficients of `r = a·v_xy − b·|v_z| − c·|ω_xy| + d·ω_z − e·|Δa|`, clipped at 0.
///
/// How each term is read from the IMU (body frame): `v_xy = √(vx² + vy²)` the horizontal speed;
/// `v_z = |vz|` the vertical speed's magnitude; `ω_xy = √(ωx² + ωy²)` the roll/pitch rate;
/// `ω_z` the signed yaw rate (counter-clockwise positive, as the paper writes it: the term is
/// a bonus, not a penalty); `Δa = ‖a_t − a_{t−1}‖₂` over the 8 joint targets (rad).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct RewardConfig {
    /// Weight of the horizontal speed. Default 2.
    pub horizontal_speed: f32,
    /// Weight of the vertical speed magnitude (a penalty). Default 1.
    pub vertical_speed: f32,
    /// Weight of the roll/pitch rate magnitude (a penalty). Default 0.05.
    pub roll_pitch_rate: f32,
    /// Weight of the signed yaw rate. Default 0.5.
    pub yaw_rate: f32,
    /// Weight of the action change norm (a penalty). Default 0.01.
    pub action_change: f32,
    /// Clip each step's reward at 0 from below, as the paper does. Default true.
    pub clip_at_zero: bool,
}

impl Default for RewardConfig {
    fn default() -> Self {
        Self {
            horizontal_speed: 2.0,
            vertical_speed: 1.0,
            roll_pitch_rate: 0.05,
            yaw_rate: 0.5,
            action_change: 0.01,
            clip_at_zero: true,
        }
    }
}

/// One step's reward split by the terms of the paper's equation, each with its sign.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepTerms {
    /// `+w · v_xy`.
    pub speed: f32,
    /// `−w · |v_z|`.
    pub vertical: f32,
    /// `−w · |ω_xy|`.
    pub tilt: f32,
    /// `+w · ω_z`.
    pub yaw: f32,
    /// `−w · ‖Δa‖`.
    pub smoothness: f32,
}

impl StepTerms {
    /// The sum before the clip, added in the equation's order (so the reward is bit for bit
    /// the equation's).
    pub fn unclipped(&self) -> f32 {
        self.speed + self.vertical + self.tilt + self.yaw + self.smoothness
    }
}

impl RewardConfig {
    /// The terms of one control step's reward.
    pub fn terms(&self, imu: &ImuReading, action: &[f32], previous_action: &[f32]) -> StepTerms {
        let [vx, vy, vz] = imu.linear_velocity;
        let [wx, wy, wz] = imu.angular_velocity;
        let delta = action
            .iter()
            .zip(previous_action)
            .map(|(a, b)| (a - b) * (a - b))
            .sum::<f32>()
            .sqrt();
        StepTerms {
            speed: self.horizontal_speed * (vx * vx + vy * vy).sqrt(),
            vertical: -(self.vertical_speed * vz.abs()),
            tilt: -(self.roll_pitch_rate * (wx * wx + wy * wy).sqrt()),
            yaw: self.yaw_rate * wz,
            smoothness: -(self.action_change * delta),
        }
    }

    /// The reward of a step with these terms: their sum, clipped at 0 if configured.
    pub fn total(&self, terms: &StepTerms) -> f32 {
        let r = terms.unclipped();
        if self.clip_at_zero {
            r.max(0.0)
        } else {
            r
        }
    }

    /// The reward for one control step.
    pub fn reward(&self, imu: &ImuReading, action: &[f32], previous_action: &[f32]) -> f32 {
        self.total(&self.terms(imu, action, previous_action))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_term_has_its_weight_and_the_sum_clips_at_zero() {
        let cfg = RewardConfig::default();
        let still = [0.0; 8];
        let reading = |v: [f32; 3], w: [f32; 3]| ImuReading {
            linear_velocity: v,
            angular_velocity: w,
            acceleration: [0.0, 0.0, 9.81],
        };
        let r = cfg.reward(&reading([0.3, 0.4, 0.0], [0.0; 3]), &still, &still);
        assert!((r - 1.0).abs() < 1e-6);
        let r = cfg.reward(&reading([0.3, 0.4, -0.1], [0.0; 3]), &still, &still);
        assert!((r - 0.9).abs() < 1e-6);
        let r = cfg.reward(&reading([0.5, 0.0, 0.0], [0.0, 2.0, 0.4]), &still, &still);
        assert!((r - (1.0 - 0.1 + 0.2)).abs() < 1e-6);
        let mut moved = [0.0; 8];
        moved[0] = 3.0;
        moved[1] = 4.0;
        let r = cfg.reward(&reading([0.5, 0.0, 0.0], [0.0; 3]), &moved, &still);
        assert!((r - 0.95).abs() < 1e-6);
        assert_eq!(
            cfg.reward(&reading([0.0, 0.0, 1.0], [0.0; 3]), &still, &still),
            0.0
        );
        let raw = RewardConfig {
            clip_at_zero: false,
            ..cfg
        };
        assert!(
            (raw.reward(&reading([0.0, 0.0, 1.0], [0.0; 3]), &still, &still) + 1.0).abs() < 1e-6
        );
    }
}
