//! The paper's reward (equation 1), and a forward-walking one beside it, computed from what
//! the IMU reports.

use crate::imu::ImuReading;

/// Which reward an environment pays.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "lowercase"))]
pub enum RewardKind {
    /// The paper's equation 1: any horizontal speed, and the yaw rate as a bonus.
    #[default]
    Paper,
    /// Speed along the episode's starting heading, with lateral speed and the yaw rate's
    /// magnitude penalised (the paper's vertical, tilt and smoothness terms kept): what a
    /// robot meant to walk forward wants. The heading is the gyro's yaw integrated from the
    /// episode's start, so it stays IMU-only.
    Forward,
}

impl RewardKind {
    /// `paper` or `forward`.
    pub fn name(&self) -> &'static str {
        match self {
            RewardKind::Paper => "paper",
            RewardKind::Forward => "forward",
        }
    }

    /// The kind named `name`.
    pub fn parse(name: &str) -> Option<RewardKind> {
        [RewardKind::Paper, RewardKind::Forward]
            .into_iter()
            .find(|k| k.name() == name)
    }
}

/// Coefficients of `r = a·v_xy − b·|v_z| − c·|ω_xy| + d·ω_z − e·|Δa|`, clipped at 0 (the paper),
/// or of `r = a·v_f − f·|v_l| − b·|v_z| − c·|ω_xy| − d·|ω_z| − e·|Δa|` (`RewardKind::Forward`).
///
/// How each term is read from the IMU (body frame): `v_xy = √(vx² + vy²)` the horizontal speed;
/// `v_z = |vz|` the vertical speed's magnitude; `ω_xy = √(ωx² + ωy²)` the roll/pitch rate;
/// `ω_z` the signed yaw rate (counter-clockwise positive, as the paper writes it: the term is
/// a bonus, not a penalty); `Δa = ‖a_t − a_{t−1}‖₂` over the 8 joint targets (rad). The forward
/// reward turns `(vx, vy)` by the heading ψ turned since the episode's start (the gyro's yaw
/// integrated) into `v_f` along the starting heading and `v_l` across it, and penalises the
/// yaw rate's magnitude.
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
    /// The paper's reward or the forward one. Default the paper's.
    pub kind: RewardKind,
    /// Weight of the lateral speed's magnitude (a penalty; the forward reward only). Default 1.
    pub lateral_speed: f32,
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
            kind: RewardKind::Paper,
            lateral_speed: 1.0,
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
    /// `−w · |v_l|`: speed across the starting heading (the forward reward; 0 in the paper's).
    pub lateral: f32,
}

impl StepTerms {
    /// The sum before the clip, added in the equation's order (so the paper's reward is bit
    /// for bit the equation's: its lateral term, 0, comes last).
    pub fn unclipped(&self) -> f32 {
        self.speed + self.vertical + self.tilt + self.yaw + self.smoothness + self.lateral
    }
}

impl RewardConfig {
    /// The forward reward with its default weights (the paper's for the terms both have).
    pub fn forward() -> RewardConfig {
        RewardConfig {
            kind: RewardKind::Forward,
            ..RewardConfig::default()
        }
    }

    /// The reward of `kind` with the default weights.
    pub fn of_kind(kind: RewardKind) -> RewardConfig {
        match kind {
            RewardKind::Paper => RewardConfig::default(),
            RewardKind::Forward => RewardConfig::forward(),
        }
    }

    /// The terms of one control step's reward; `heading` is the yaw turned since the episode
    /// began (rad, the gyro's yaw rate integrated; only the forward reward reads it).
    pub fn terms(
        &self,
        imu: &ImuReading,
        action: &[f32],
        previous_action: &[f32],
        heading: f32,
    ) -> StepTerms {
        let [vx, vy, vz] = imu.linear_velocity;
        let [wx, wy, wz] = imu.angular_velocity;
        let delta = action
            .iter()
            .zip(previous_action)
            .map(|(a, b)| (a - b) * (a - b))
            .sum::<f32>()
            .sqrt();
        let vertical = -(self.vertical_speed * vz.abs());
        let tilt = -(self.roll_pitch_rate * (wx * wx + wy * wy).sqrt());
        let smoothness = -(self.action_change * delta);
        match self.kind {
            RewardKind::Paper => StepTerms {
                speed: self.horizontal_speed * (vx * vx + vy * vy).sqrt(),
                vertical,
                tilt,
                yaw: self.yaw_rate * wz,
                smoothness,
                lateral: 0.0,
            },
            RewardKind::Forward => {
                // The body frame turned by ψ: its velocity in the starting frame.
                let (sin, cos) = heading.sin_cos();
                let forward = vx * cos - vy * sin;
                let across = vx * sin + vy * cos;
                StepTerms {
                    speed: self.horizontal_speed * forward,
                    vertical,
                    tilt,
                    yaw: -(self.yaw_rate * wz.abs()),
                    smoothness,
                    lateral: -(self.lateral_speed * across.abs()),
                }
            }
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

    /// The reward for one control step (see [`RewardConfig::terms`]).
    pub fn reward(
        &self,
        imu: &ImuReading,
        action: &[f32],
        previous_action: &[f32],
        heading: f32,
    ) -> f32 {
        self.total(&self.terms(imu, action, previous_action, heading))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A reading at velocity `v` and angular velocity `w`, gravity straight down.
    fn reading(v: [f32; 3], w: [f32; 3]) -> ImuReading {
        ImuReading {
            linear_velocity: v,
            angular_velocity: w,
            acceleration: [0.0, 0.0, 9.81],
        }
    }

    #[test]
    fn each_term_has_its_weight_and_the_sum_clips_at_zero() {
        let cfg = RewardConfig::default();
        let still = [0.0; 8];
        let r = cfg.reward(&reading([0.3, 0.4, 0.0], [0.0; 3]), &still, &still, 0.0);
        assert!((r - 1.0).abs() < 1e-6);
        let r = cfg.reward(&reading([0.3, 0.4, -0.1], [0.0; 3]), &still, &still, 0.0);
        assert!((r - 0.9).abs() < 1e-6);
        let r = cfg.reward(
            &reading([0.5, 0.0, 0.0], [0.0, 2.0, 0.4]),
            &still,
            &still,
            0.0,
        );
        assert!((r - (1.0 - 0.1 + 0.2)).abs() < 1e-6);
        let mut moved = [0.0; 8];
        moved[0] = 3.0;
        moved[1] = 4.0;
        let r = cfg.reward(&reading([0.5, 0.0, 0.0], [0.0; 3]), &moved, &still, 0.0);
        assert!((r - 0.95).abs() < 1e-6);
        assert_eq!(
            cfg.reward(&reading([0.0, 0.0, 1.0], [0.0; 3]), &still, &still, 0.0),
            0.0
        );
        let raw = RewardConfig {
            clip_at_zero: false,
            ..cfg
        };
        assert!(
            (raw.reward(&reading([0.0, 0.0, 1.0], [0.0; 3]), &still, &still, 0.0) + 1.0).abs()
                < 1e-6
        );
    }

    #[test]
    fn the_forward_reward_pays_progress_along_the_starting_heading() {
        let fwd = RewardConfig {
            clip_at_zero: false,
            ..RewardConfig::forward()
        };
        let still = [0.0; 8];
        // Straight ahead at 0.1 m/s: 0.2, as the paper's.
        let ahead = fwd.reward(&reading([0.1, 0.0, 0.0], [0.0; 3]), &still, &still, 0.0);
        assert!((ahead - 0.2).abs() < 1e-6, "{ahead}");
        // Sideways at 0.1 m/s: the paper pays 0.2; forward pays −0.1.
        let side = reading([0.0, 0.1, 0.0], [0.0; 3]);
        assert!((RewardConfig::default().reward(&side, &still, &still, 0.0) - 0.2).abs() < 1e-6);
        assert!((fwd.reward(&side, &still, &still, 0.0) + 0.1).abs() < 1e-6);
        // Turned a quarter to the left and walking along the body's x: across the start.
        let turned = fwd.terms(
            &reading([0.1, 0.0, 0.0], [0.0; 3]),
            &still,
            &still,
            std::f32::consts::FRAC_PI_2,
        );
        assert!(
            turned.speed.abs() < 1e-6 && (turned.lateral + 0.1).abs() < 1e-6,
            "{turned:?}"
        );
        // Turning either way costs; the paper pays a left turn.
        let left = reading([0.0; 3], [0.0, 0.0, 0.4]);
        let right = reading([0.0; 3], [0.0, 0.0, -0.4]);
        assert!((fwd.reward(&left, &still, &still, 0.0) + 0.2).abs() < 1e-6);
        assert!((fwd.reward(&right, &still, &still, 0.0) + 0.2).abs() < 1e-6);
        assert!((RewardConfig::default().reward(&left, &still, &still, 0.0) - 0.2).abs() < 1e-6);
        // Clipped at 0 like the paper's.
        assert_eq!(
            RewardConfig::forward().reward(&side, &still, &still, 0.0),
            0.0
        );
        assert_eq!(RewardKind::parse("forward"), Some(RewardKind::Forward));
        assert_eq!(RewardKind::parse("fast"), None);
    }
}
