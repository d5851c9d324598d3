//! Forward kinematics of Bittle's legs through the URDF: where each shoulder, knee and toe is
//! for a base pose and joint angles (for drawing an episode, or checking a gait's feet).

use rapier3d::math::{Pose, Rot3, Vec3};

use crate::error::SimError;
use crate::robot::{RobotModel, Shape};
use dt_runtime::{LegGeometry, ACTION_DIM};

/// The Bittle joints the environment drives, in OpenCat order (indices 8–15): shoulders LF, RF,
/// RB, LB, then knees LF, RF, RB, LB.
pub const BITTLE_JOINTS: [&str; ACTION_DIM] = [
    "lf_shoulder_joint",
    "rf_shoulder_joint",
    "rb_shoulder_joint",
    "lb_shoulder_joint",
    "lf_knee_joint",
    "rf_knee_joint",
    "rb_knee_joint",
    "lb_knee_joint",
];

/// The links carrying the toe spheres, in leg order LF, RF, RB, LB.
pub const BITTLE_FEET: [&str; 4] = ["lf_shank", "rf_shank", "rb_shank", "lb_shank"];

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

    /// The legs' geometry for dt-runtime's velocity estimator: each shoulder joint's origin in
    /// the body frame, each knee joint's in its thigh's, each toe in its shank's (x, z). The
    /// estimator's legs are planar and turn about +y, as Bittle's do; a robot whose shoulders
    /// hang off something other than the body, or turn about another axis, is refused.
    pub fn geometry(&self, model: &RobotModel) -> Result<[LegGeometry; 4], SimError> {
        let mut out = [LegGeometry::BITTLE[0]; 4];
        for (leg, g) in out.iter_mut().enumerate() {
            let shoulder = &model.joints[self.joints[leg]];
            let knee = &model.joints[self.joints[leg + 4]];
            for j in [shoulder, knee] {
                let a = j.axis;
                let planar = (a.y - 1.0).abs() < 1e-4 && a.x.abs() < 1e-4 && a.z.abs() < 1e-4;
                if !planar || j.origin.rotation.w.abs() < 1.0 - 1e-8 {
                    return Err(SimError::Config(format!(
                        "joint `{}` does not turn about the body's +y axis: the velocity \
                         estimator's legs are planar (use --imu ideal)",
                        j.name
                    )));
                }
            }
            if shoulder.parent != 0 {
                return Err(SimError::Config(format!(
                    "joint `{}` does not hang off the body: the velocity estimator needs \
                     shoulders on the body (use --imu ideal)",
                    shoulder.name
                )));
            }
            let (s, k, t) = (
                shoulder.origin.translation,
                knee.origin.translation,
                self.toes[leg].1,
            );
            *g = LegGeometry {
                shoulder: [s.x, s.y, s.z],
                knee: [k.x, k.z],
                toe: [t.x, t.z],
            };
        }
        Ok(out)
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

    #[test]
    fn the_estimators_bittle_is_the_urdfs() {
        let model = RobotModel::bittle();
        let legs = Legs::of(&model).unwrap();
        assert_eq!(legs.geometry(&model).unwrap(), LegGeometry::BITTLE);
        // And its toes are where the URDF's are, in the body frame.
        let q = [0.3, -0.2, 0.5, 0.1, 0.9, 0.4, -0.3, 1.1];
        let p = legs.points(&model, [0.0; 3], [0.0, 0.0, 0.0, 1.0], &q);
        for leg in 0..4 {
            let e = LegGeometry::BITTLE[leg].toe_position([q[leg], q[leg + 4]]);
            for i in 0..3 {
                assert!(
                    (e[i] - p[leg].toe[i]).abs() < 1e-6,
                    "{leg}: {e:?} {:?}",
                    p[leg].toe
                );
            }
        }
    }
}
