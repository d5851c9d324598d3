//! PD position servos: the joint actuators.

use crate::error::SimError;

/// Gains and limits of the position servos that drive every actuated joint.
///
/// The servo is a PD controller `τ = Kp (q* − q) − Kd q̇`, clamped to `max_torque`, solved
/// implicitly by rapier's force-based joint motor (the default acceleration-based model
/// would rescale the gains by each link's inertia, which is not what a servo does).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct ServoConfig {
    /// Proportional gain Kp (N·m/rad). Default: the paper's 5.25.
    pub stiffness: f32,
    /// Derivative gain Kd (N·m·s/rad). Default: the paper's 0.25.
    pub damping: f32,
    /// Torque limit (N·m). Default: the paper's effort of 5.
    pub max_torque: f32,
    /// Fastest the servo's set point may move (rad/s); `None` for no limit. Default: none.
    pub max_speed: Option<f32>,
    /// Passive viscous friction of the gear train (N·m·s/rad), set on every joint DoF in place
    /// of rapier's default of 0.1. Default: 0.001.
    pub joint_damping: f32,
    /// Reflected rotor inertia added to each joint DoF (kg·m²). Default: 2e-6, a few times the
    /// shank's own inertia about the knee, which also keeps the tiny links well conditioned.
    pub armature: f32,
}

impl Default for ServoConfig {
    fn default() -> Self {
        Self::paper()
    }
}

impl ServoConfig {
    /// The paper's values (stiffness 5.25, damping 0.25, effort 5), most likely set on a public
    /// URDF that is 10x too large: on the true-scale robot they make very stiff servos.
    pub fn paper() -> Self {
        Self {
            stiffness: 5.25,
            damping: 0.25,
            max_torque: 5.0,
            max_speed: None,
            joint_damping: 0.001,
            armature: 2e-6,
        }
    }

    /// The Petoi P1S as measured: 0.29 N·m stall torque, ≈ 4.2 rad/s trackable speed, and the
    /// middle of the PD gains published Bittle simulations use at true mass (Kp 0.85–1.5,
    /// Kd 0.01–0.04).
    pub fn realistic() -> Self {
        Self {
            stiffness: 1.2,
            damping: 0.03,
            max_torque: 0.29,
            max_speed: Some(4.2),
            joint_damping: 0.001,
            armature: 2e-6,
        }
    }

    /// A preset by name: `paper` or `realistic`.
    pub fn preset(name: &str) -> Result<Self, SimError> {
        match name {
            "paper" => Ok(Self::paper()),
            "realistic" => Ok(Self::realistic()),
            other => Err(SimError::Config(format!(
                "unknown servo preset '{other}' (expected paper or realistic)"
            ))),
        }
    }

    /// Checks every field is finite and in range.
    pub fn validate(&self) -> Result<(), SimError> {
        let fields = [
            ("stiffness", self.stiffness),
            ("damping", self.damping),
            ("max_torque", self.max_torque),
            ("joint_damping", self.joint_damping),
            ("armature", self.armature),
            ("max_speed", self.max_speed.unwrap_or(1.0)),
        ];
        for (name, v) in fields {
            if !v.is_finite() || v < 0.0 {
                return Err(SimError::Config(format!(
                    "servo {name} must be finite and non-negative, got {v}"
                )));
            }
        }
        if self.stiffness == 0.0 && self.damping == 0.0 {
            return Err(SimError::Config(
                "servo stiffness and damping cannot both be 0".into(),
            ));
        }
        Ok(())
    }

    /// Moves the servo's set point from `current` toward `commanded` by at most one physics
    /// step's worth of `max_speed`.
    pub fn slew(&self, current: f32, commanded: f32, dt: f32) -> f32 {
        match self.max_speed {
            Some(v) => {
                let step = v * dt;
                current + (commanded - current).clamp(-step, step)
            }
            None => commanded,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slew_limits_the_set_point_speed() {
        let s = ServoConfig::realistic();
        let next = s.slew(0.0, 1.0, 0.005);
        assert!((next - 4.2 * 0.005).abs() < 1e-7);
        assert_eq!(s.slew(0.0, 0.01, 0.005), 0.01);
        assert_eq!(ServoConfig::paper().slew(0.0, 1.0, 0.005), 1.0);
    }

    #[test]
    fn presets_validate_and_unknown_names_fail() {
        ServoConfig::paper().validate().unwrap();
        ServoConfig::realistic().validate().unwrap();
        assert!(ServoConfig::preset("soft").is_err());
        let bad = ServoConfig {
            stiffness: f32::NAN,
            ..ServoConfig::paper()
        };
        assert!(bad.validate().is_err());
    }
}
