//! The IMU as the policy sees it: body-frame velocity, rate and specific force, with noise.
//!
//! The velocity is either the paper's (the true velocity plus noise, [`ImuVelocity::Ideal`])
//! or what the robot's own board can compute ([`ImuVelocity::Estimated`]: dt-runtime's
//! [`dt_runtime::VelocityEstimator`] on the noisy gyro, accelerometer and the commanded joints).

use rapier3d::math::{Rot3, Vec3};

use crate::rng::Rng;

/// Where the state's velocity comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub enum ImuVelocity {
    /// The true body velocity plus noise and bias (the paper's "IMU linear velocity"), which no
    /// IMU measures.
    Ideal,
    /// dt-runtime's on-board estimator: tilt from the gyro and accelerometer, integrated
    /// acceleration fused with leg odometry of the commanded joints. What firmware can run.
    #[default]
    Estimated,
}

impl ImuVelocity {
    /// `ideal` or `estimated`.
    pub fn name(self) -> &'static str {
        match self {
            ImuVelocity::Ideal => "ideal",
            ImuVelocity::Estimated => "estimated",
        }
    }
}

/// Noise and bias of the IMU. The MPU-6050 measures rates and specific force; the linear
/// velocity is what its fused output (the paper's "IMU linear velocity") estimates.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct ImuConfig {
    /// White noise on each velocity axis (m/s, standard deviation). Default 0.02.
    pub velocity_noise: f32,
    /// White noise on each gyro axis (rad/s). Default 0.02.
    pub gyro_noise: f32,
    /// White noise on each accelerometer axis (m/s²). Default 0.1.
    pub accel_noise: f32,
    /// Per-episode velocity bias, uniform in ± this (m/s). Default 0.01.
    pub velocity_bias: f32,
    /// Per-episode gyro bias, uniform in ± this (rad/s). Default 0.02 (a calibrated gyro; an
    /// uncalibrated MPU-6050 may be off by up to 0.35).
    pub gyro_bias: f32,
    /// Per-episode accelerometer bias, uniform in ± this (m/s²). Default 0.5 (about 50 mg).
    pub accel_bias: f32,
    /// The state's velocity: estimated on board (default) or the noisy truth. The reward does
    /// not depend on it (it reads the noisy true velocity), so returns stay comparable.
    pub velocity: ImuVelocity,
}

impl Default for ImuConfig {
    fn default() -> Self {
        Self {
            velocity_noise: 0.02,
            gyro_noise: 0.02,
            accel_noise: 0.1,
            velocity_bias: 0.01,
            gyro_bias: 0.02,
            accel_bias: 0.5,
            velocity: ImuVelocity::Estimated,
        }
    }
}

impl ImuConfig {
    /// A perfect IMU: no noise, no bias; the state's velocity the true one (for tests).
    pub fn ideal() -> Self {
        Self {
            velocity_noise: 0.0,
            gyro_noise: 0.0,
            accel_noise: 0.0,
            velocity_bias: 0.0,
            gyro_bias: 0.0,
            accel_bias: 0.0,
            velocity: ImuVelocity::Ideal,
        }
    }

    /// The same noise with the state's velocity from `velocity`.
    pub fn with_velocity(self, velocity: ImuVelocity) -> Self {
        Self { velocity, ..self }
    }
}

pub use dt_runtime::ImuReading;

/// The exact reading of a body with orientation `rotation`, world-frame velocity `v`,
/// angular velocity `w` and acceleration `a`, under gravity `g` (m/s², downward).
pub fn exact_reading(rotation: Rot3, v: Vec3, w: Vec3, a: Vec3, g: f32) -> ImuReading {
    let inv = rotation.inverse();
    ImuReading {
        linear_velocity: (inv * v).to_array(),
        angular_velocity: (inv * w).to_array(),
        acceleration: (inv * (a + Vec3::new(0.0, 0.0, g))).to_array(),
    }
}

/// An IMU with this episode's biases.
#[derive(Debug, Clone)]
pub struct Imu {
    config: ImuConfig,
    noise_scale: f32,
    bias: ImuReading,
}

impl Imu {
    /// Draws the per-episode biases; `noise_scale` multiplies the white noise.
    pub fn new(config: ImuConfig, noise_scale: f32, bias_scale: f32, rng: &mut Rng) -> Self {
        let mut draw = |half: f32| {
            let h = half * bias_scale;
            [rng.symmetric(h), rng.symmetric(h), rng.symmetric(h)]
        };
        let bias = ImuReading {
            linear_velocity: draw(config.velocity_bias),
            angular_velocity: draw(config.gyro_bias),
            acceleration: draw(config.accel_bias),
        };
        Self {
            config,
            noise_scale,
            bias,
        }
    }

    /// This episode's biases.
    pub fn bias(&self) -> &ImuReading {
        &self.bias
    }

    /// What the IMU reports for the exact reading `truth`.
    pub fn read(&self, truth: &ImuReading, rng: &mut Rng) -> ImuReading {
        let s = self.noise_scale;
        let mut noisy = |x: [f32; 3], b: [f32; 3], std: f32| {
            [0, 1, 2].map(|i| x[i] + b[i] + rng.normal(std * s))
        };
        ImuReading {
            linear_velocity: noisy(
                truth.linear_velocity,
                self.bias.linear_velocity,
                self.config.velocity_noise,
            ),
            angular_velocity: noisy(
                truth.angular_velocity,
                self.bias.angular_velocity,
                self.config.gyro_noise,
            ),
            acceleration: noisy(
                truth.acceleration,
                self.bias.acceleration,
                self.config.accel_noise,
            ),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn accelerometer_reads_plus_g_upward_at_rest() {
        let r = exact_reading(Rot3::IDENTITY, Vec3::ZERO, Vec3::ZERO, Vec3::ZERO, 9.81);
        assert_eq!(r.acceleration, [0.0, 0.0, 9.81]);
        // Rolled 90 degrees about +x: body +y now points up, so that is where +g reads.
        let rolled = Rot3::from_rotation_x(std::f32::consts::FRAC_PI_2);
        let r = exact_reading(rolled, Vec3::ZERO, Vec3::ZERO, Vec3::ZERO, 9.81);
        assert!(
            (r.acceleration[1] - 9.81).abs() < 1e-5,
            "{:?}",
            r.acceleration
        );
    }

    #[test]
    fn velocities_are_turned_into_the_body_frame() {
        let yawed = Rot3::from_rotation_z(std::f32::consts::FRAC_PI_2);
        let r = exact_reading(yawed, Vec3::Y, Vec3::Z, Vec3::ZERO, 0.0);
        assert!((Vec3::from(r.linear_velocity) - Vec3::X).length() < 1e-6);
        assert!((Vec3::from(r.angular_velocity) - Vec3::Z).length() < 1e-6);
    }

    #[test]
    fn an_ideal_imu_reads_the_truth() {
        let mut rng = Rng::new(3, 0);
        let imu = Imu::new(ImuConfig::ideal(), 1.0, 1.0, &mut rng);
        let truth = ImuReading {
            linear_velocity: [0.1, 0.2, 0.3],
            angular_velocity: [1.0, 2.0, 3.0],
            acceleration: [0.0, 0.0, 9.81],
        };
        assert_eq!(imu.read(&truth, &mut rng), truth);
    }
}
