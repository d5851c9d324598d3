//! Per-episode domain randomisation, drawn from the episode's seed.

use crate::error::SimError;
use crate::physics::Friction;
use crate::rng::Rng;

/// Ranges of everything that changes from one episode to the next. Every range is sampled
/// uniformly unless its doc says otherwise; [`RandomizationConfig::none`] turns all of it off.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct RandomizationConfig {
    /// Initial x and y of the body, uniform in ± this (m). Default 0.1.
    pub position: f32,
    /// Initial yaw, uniform in ± this (rad). Default π (any heading).
    pub yaw: f32,
    /// Servo calibration offsets added to every command, normal with this standard deviation
    /// (rad), fixed for the episode. Default 0.02 (about 1°).
    pub joint_offset_std: f32,
    /// Static floor friction range. Default 0.6..1.2 (published Bittle work uses 0.5–1.25).
    pub static_friction: [f32; 2],
    /// Dynamic friction as a fraction of the static one. Default 0.7..1.0.
    pub dynamic_friction_ratio: [f32; 2],
    /// White noise on every joint command (rad, standard deviation) before scaling by the
    /// episode's noise factor. Default 0.01.
    pub action_noise_std: f32,
    /// The episode's noise factor, which scales action and IMU white noise. Default 0.5..1.5.
    pub noise_scale: [f32; 2],
    /// Scales the IMU bias ranges of [`crate::ImuConfig`]. Default 1.
    pub bias_scale: f32,
    /// Mean time between random pushes (s), exponentially distributed; `None` for no pushes.
    /// Default 4.
    pub push_interval: Option<f32>,
    /// Horizontal push force range (N), in a uniformly random direction. Default 0.2..0.6
    /// (for 0.1 s: a change of speed of 0.07–0.2 m/s on the 0.273 kg robot).
    pub push_force: [f32; 2],
    /// How long a push lasts (s). Default 0.1.
    pub push_duration: f32,
    /// No push before this time (s), so the robot settles first. Default 1.
    pub push_start: f32,
}

impl Default for RandomizationConfig {
    fn default() -> Self {
        Self {
            position: 0.1,
            yaw: std::f32::consts::PI,
            joint_offset_std: 0.02,
            static_friction: [0.6, 1.2],
            dynamic_friction_ratio: [0.7, 1.0],
            action_noise_std: 0.01,
            noise_scale: [0.5, 1.5],
            bias_scale: 1.0,
            push_interval: Some(4.0),
            push_force: [0.2, 0.6],
            push_duration: 0.1,
            push_start: 1.0,
        }
    }
}

/// A push: a constant horizontal force on the body for a while.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Push {
    /// First control step it acts on.
    pub start_step: usize,
    /// How many control steps it lasts.
    pub steps: usize,
    /// World-frame force (N).
    pub force: [f32; 3],
}

/// What one episode drew.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeParams {
    /// The episode seed.
    pub seed: u64,
    /// Initial body x, y (m).
    pub position: [f32; 2],
    /// Initial yaw (rad).
    pub yaw: f32,
    /// Per-joint command offsets (rad).
    pub joint_offsets: [f32; 8],
    /// Floor friction.
    pub friction: Friction,
    /// This episode's noise factor.
    pub noise_scale: f32,
    /// Pushes, in time order.
    pub pushes: Vec<Push>,
}

impl RandomizationConfig {
    /// No randomisation: the robot starts at the origin facing +x, friction 1.0/0.8, no noise,
    /// no offsets, no pushes.
    pub fn none() -> Self {
        Self {
            position: 0.0,
            yaw: 0.0,
            joint_offset_std: 0.0,
            static_friction: [1.0, 1.0],
            dynamic_friction_ratio: [0.8, 0.8],
            action_noise_std: 0.0,
            noise_scale: [1.0, 1.0],
            bias_scale: 0.0,
            push_interval: None,
            push_force: [0.0, 0.0],
            push_duration: 0.0,
            push_start: 0.0,
        }
    }

    /// Checks ranges are ordered, finite and non-negative where they must be.
    pub fn validate(&self) -> Result<(), SimError> {
        let scalars = [
            ("position", self.position),
            ("yaw", self.yaw),
            ("joint_offset_std", self.joint_offset_std),
            ("action_noise_std", self.action_noise_std),
            ("bias_scale", self.bias_scale),
            ("push_duration", self.push_duration),
            ("push_start", self.push_start),
        ];
        for (name, v) in scalars {
            if !v.is_finite() || v < 0.0 {
                return Err(SimError::Config(format!(
                    "randomization {name} must be finite and non-negative, got {v}"
                )));
            }
        }
        let ranges = [
            ("static_friction", self.static_friction),
            ("dynamic_friction_ratio", self.dynamic_friction_ratio),
            ("noise_scale", self.noise_scale),
            ("push_force", self.push_force),
        ];
        for (name, [lo, hi]) in ranges {
            if !lo.is_finite() || !hi.is_finite() || lo < 0.0 || lo > hi {
                return Err(SimError::Config(format!(
                    "randomization {name} must be an ordered non-negative range, got {lo}..{hi}"
                )));
            }
        }
        if let Some(i) = self.push_interval {
            if !i.is_finite() || i <= 0.0 {
                return Err(SimError::Config(format!(
                    "randomization push_interval must be positive, got {i}"
                )));
            }
        }
        Ok(())
    }

    /// Draws an episode's parameters from its seed. `control_dt` (s) and `max_steps` place the
    /// pushes on the control-step grid.
    pub fn sample(&self, seed: u64, control_dt: f32, max_steps: usize) -> EpisodeParams {
        let mut rng = Rng::new(seed, 1);
        let position = [rng.symmetric(self.position), rng.symmetric(self.position)];
        let yaw = rng.symmetric(self.yaw);
        let joint_offsets = [0; 8].map(|_| rng.normal(self.joint_offset_std));
        let mu_s = rng.uniform(self.static_friction[0], self.static_friction[1]);
        let ratio = rng.uniform(
            self.dynamic_friction_ratio[0],
            self.dynamic_friction_ratio[1],
        );
        let noise_scale = rng.uniform(self.noise_scale[0], self.noise_scale[1]);
        let mut pushes = Vec::new();
        if let Some(interval) = self.push_interval {
            let steps = ((self.push_duration / control_dt).round() as usize).max(1);
            let mut t = self.push_start + rng.exponential(interval);
            while (t / control_dt) < max_steps as f32 {
                let angle = rng.uniform(0.0, std::f32::consts::TAU);
                let magnitude = rng.uniform(self.push_force[0], self.push_force[1]);
                pushes.push(Push {
                    start_step: (t / control_dt) as usize,
                    steps,
                    force: [magnitude * angle.cos(), magnitude * angle.sin(), 0.0],
                });
                t += self.push_duration + rng.exponential(interval);
            }
        }
        EpisodeParams {
            seed,
            position,
            yaw,
            joint_offsets,
            friction: Friction {
                static_coefficient: mu_s,
                dynamic_coefficient: mu_s * ratio,
            },
            noise_scale,
            pushes,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sampling_is_a_function_of_the_seed() {
        let cfg = RandomizationConfig::default();
        assert_eq!(cfg.sample(5, 0.02, 1000), cfg.sample(5, 0.02, 1000));
        assert_ne!(cfg.sample(5, 0.02, 1000), cfg.sample(6, 0.02, 1000));
    }

    #[test]
    fn draws_stay_in_their_ranges() {
        let cfg = RandomizationConfig::default();
        for seed in 0..200 {
            let p = cfg.sample(seed, 0.02, 1000);
            assert!(p.position.iter().all(|x| x.abs() <= 0.1));
            assert!(p.yaw.abs() <= std::f32::consts::PI);
            assert!((0.6..=1.2).contains(&p.friction.static_coefficient));
            assert!(p.friction.dynamic_coefficient <= p.friction.static_coefficient);
            for push in &p.pushes {
                assert!(push.start_step >= 50 && push.start_step < 1000);
                let f = (push.force[0].powi(2) + push.force[1].powi(2)).sqrt();
                assert!((0.2..=0.6).contains(&f));
            }
        }
    }

    #[test]
    fn none_draws_nothing() {
        let p = RandomizationConfig::none().sample(9, 0.02, 1000);
        assert_eq!(p.position, [0.0, 0.0]);
        assert_eq!(p.yaw, 0.0);
        assert_eq!(p.joint_offsets, [0.0; 8]);
        assert!(p.pushes.is_empty());
    }

    #[test]
    fn reversed_ranges_are_rejected() {
        let cfg = RandomizationConfig {
            static_friction: [1.2, 0.6],
            ..Default::default()
        };
        assert!(cfg.validate().is_err());
    }
}
