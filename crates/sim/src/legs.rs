//! Forward kinematics of Bittle's legs through the URDF: where each shoulder, knee and toe is
//! for a base pose and joint angles (for drawing an episode, or checking a gait's feet).

use rapier3d::math::{Pose, Rot3, Vec3};

use crate::env::{BITTLE_FEET, BITTLE_JOINTS};
use crate::error::SimError;
use crate::robot::{RobotModel, Shape};

/// One leg's points in the world (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LegPoints {
    /// The shoulder joint's origin.
    pub shoulder: [f32; 3],
    /// The knee joint's origin.
    pub knee: [f32; 3],
    /// The centre of the toe (the shank's ball collision shape).
    pub toe: [f32; 3],
}

/// Bittle's legs on a robot model: which joints and bodies make each leg.
#[derive(Debug, Clone)]
pub struct Legs {
    /// Model joint index of each action (OpenCat order).
    joints: [usize; 8],
    /// Shank body and toe offset in its frame, per leg (LF, RF, RB, LB).
    toes: [(usize, Vec3); 4],
}

impl Legs {
    /// Finds the eight leg joints and the four toes by name.
    pub fn of(model: &RobotModel) -> Result<Legs, SimError> {
        let mut joints = [0; 8];
        for (i, name) in BITTLE_JOINTS.iter().enumerate() {
            joints[i] = model
                .joint_index(name)
                .ok_or_else(|| SimError::MissingJoint(name.to_string()))?;
        }
        let mut toes = [(0, Vec3::ZERO); 4];
        for (i, foot) in BITTLE_FEET.iter().enumerate() {
            let body = model
                .body_of_link(foot)
                .ok_or_else(|| SimError::MissingFootLink(foot.to_string()))?;
            let offset = model.bodies[body]
                .shapes
                .iter()
                .find_map(|c| matches!(c.shape, Shape::Ball { .. }).then_some(c.pose.translation))
                .ok_or_else(|| SimError::NoToe(foot.to_string()))?;
            toes[i] = (body, offset);
        }
        Ok(Legs { joints, toes })
    }

    /// Every leg's points (LF, RF, RB, LB) for the base at `position` with orientation
    /// `orientation` (quaternion x, y, z, w) and `angles` in action order (rad).
    pub fn points(
        &self,
        model: &RobotModel,
        position: [f32; 3],
        orientation: [f32; 4],
        angles: &[f32; 8],
    ) -> [LegPoints; 4] {
        let mut q = vec![0.0; model.joints.len()];
        for (a, &j) in angles.iter().zip(&self.joints) {
            q[j] = *a;
        }
        let [x, y, z, w] = orientation;
        let root = Pose::from_parts(
            Vec3::from_array(position),
            Rot3::from_xyzw(x, y, z, w).normalize(),
        );
        let poses = model.body_poses(root, &q);
        let origin = |joint: usize| poses[model.joints[self.joints[joint]].child].translation;
        std::array::from_fn(|leg| {
            let (shank, toe) = self.toes[leg];
            LegPoints {
                shoulder: origin(leg).to_array(),
                knee: origin(leg + 4).to_array(),
                toe: (poses[shank] * toe).to_array(),
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_legs_hang_below_the_shoulders_in_the_balance_pose() {
        let model = RobotModel::bittle();
        let legs = Legs::of(&model).unwrap();
        let balance = crate::BALANCE_POSE;
        let p = legs.points(&model, [0.0; 3], [0.0, 0.0, 0.0, 1.0], &balance);
        for (i, leg) in p.iter().enumerate() {
            assert!(
                leg.toe[2] < leg.knee[2] && leg.knee[2] < leg.shoulder[2] + 1e-6,
                "{i}: {leg:?}"
            );
        }
        // Front shoulders ahead of the back ones, left ones on +y.
        assert!(p[0].shoulder[0] > 0.0 && p[2].shoulder[0] < 0.0);
        assert!(p[0].shoulder[1] > 0.0 && p[1].shoulder[1] < 0.0);
        // Lifting the base lifts every point by as much.
        let up = legs.points(&model, [0.0, 0.0, 0.1], [0.0, 0.0, 0.0, 1.0], &balance);
        assert!((up[3].toe[2] - p[3].toe[2] - 0.1).abs() < 1e-6);
    }
}
