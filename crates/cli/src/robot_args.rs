//! Options shared by every subcommand that builds the robot.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::Context;
use clap::{Args, ValueEnum};
use dt_sim::{EnvConfig, ImuVelocity, RewardConfig, RewardKind, RobotModel, ServoConfig};

/// Servo presets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ServoPreset {
    /// The paper's stiffness 5.25, damping 0.25, effort 5.
    Paper,
    /// The real P1S servo: 0.29 N·m, 4.2 rad/s, Kp 1.2, Kd 0.03.
    Realistic,
}

/// Where the state's velocity comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ImuMode {
    /// What the robot's board can compute: dt-runtime's velocity estimator on the gyro, the
    /// accelerometer and the commanded joints (tilt filter, integrated acceleration, leg
    /// odometry).
    Estimated,
    /// The paper's: the true body velocity plus noise, which no IMU measures.
    Ideal,
}

impl From<ImuMode> for ImuVelocity {
    fn from(m: ImuMode) -> Self {
        match m {
            ImuMode::Estimated => ImuVelocity::Estimated,
            ImuMode::Ideal => ImuVelocity::Ideal,
        }
    }
}

/// Which reward the episodes earn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum RewardMode {
    /// The paper's equation 1: any horizontal speed and the yaw rate pay.
    Paper,
    /// Speed along the starting heading; lateral speed and turning either way cost (the
    /// paper's vertical, tilt and smoothness terms kept).
    Forward,
}

impl From<RewardMode> for RewardKind {
    fn from(m: RewardMode) -> Self {
        match m {
            RewardMode::Paper => RewardKind::Paper,
            RewardMode::Forward => RewardKind::Forward,
        }
    }
}

/// The robot and its servos.
#[derive(Debug, Clone, Args)]
pub struct RobotArgs {
    /// URDF of the robot [default: the bundled assets/bittle.urdf]. It must have the 8 Bittle
    /// leg joints and shank links by name.
    #[arg(long, value_name = "FILE")]
    pub urdf: Option<PathBuf>,
    /// Servo preset.
    #[arg(long, value_enum, default_value_t = ServoPreset::Paper)]
    pub servo: ServoPreset,
    /// Turn off randomisation and sensor noise (every episode the same).
    #[arg(long)]
    pub no_randomization: bool,
    /// The state's velocity: `estimated` on board from the IMU and the commanded joints (what
    /// a real robot can run), or `ideal`, the paper's true velocity plus noise. The reward does
    /// not depend on it. A policy must be run with the velocity it was trained on.
    #[arg(long, value_enum, default_value_t = ImuMode::Estimated)]
    pub imu: ImuMode,
    /// The reward: `paper` (equation 1: any horizontal speed pays, and turning left) or
    /// `forward` (speed along the starting heading; sideways speed and turning cost). Returns,
    /// the return token, BC's filter and the choice of snapshots all follow it; a policy is
    /// best run with the reward it was trained on.
    #[arg(long, value_enum, default_value_t = RewardMode::Paper)]
    pub reward: RewardMode,
    /// Rapier solver iterations per physics step [default: 1]. Rapier's own default is 4.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=64))]
    pub solver_iterations: Option<u64>,
}

impl RobotArgs {
    /// Loads the robot model.
    pub fn model(&self) -> anyhow::Result<Arc<RobotModel>> {
        let model = match &self.urdf {
            Some(path) => {
                RobotModel::from_urdf_file(path).with_context(|| format!("{}", path.display()))?
            }
            None => RobotModel::bittle(),
        };
        Ok(Arc::new(model))
    }

    /// The environment configuration these options describe.
    pub fn env_config(&self) -> EnvConfig {
        let mut config = if self.no_randomization {
            EnvConfig::deterministic()
        } else {
            EnvConfig::default()
        };
        config.servo = match self.servo {
            ServoPreset::Paper => ServoConfig::paper(),
            ServoPreset::Realistic => ServoConfig::realistic(),
        };
        if let Some(n) = self.solver_iterations {
            config.physics.solver_iterations = n as usize;
        }
        config.imu.velocity = self.imu.into();
        config.reward = RewardConfig::of_kind(self.reward.into());
        config
    }

    /// The URDF text of the robot (the file given, or the bundled Bittle).
    pub fn urdf_text(&self) -> anyhow::Result<String> {
        match &self.urdf {
            Some(path) => std::fs::read_to_string(path)
                .with_context(|| format!("{}: cannot read", path.display())),
            None => Ok(dt_sim::BITTLE_URDF.to_string()),
        }
    }

    /// Loads the model and checks an environment can be built on it.
    pub fn load(&self) -> anyhow::Result<(Arc<RobotModel>, EnvConfig)> {
        let model = self.model()?;
        let config = self.env_config();
        dt_sim::Env::new(model.clone(), config.clone()).with_context(|| match &self.urdf {
            Some(p) => format!("{}", p.display()),
            None => "bundled Bittle".to_string(),
        })?;
        Ok((model, config))
    }
}
