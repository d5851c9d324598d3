//! Two-link leg kinematics in the leg's sagittal plane, from the robot's own geometry.
//!
//! Coordinates: `x` forward, `z` up, relative to the shoulder joint, in the body frame.
//! A joint angle `q` about the body's +y axis turns a vector's (x, z) polar angle by `−q`.

use dt_sim::RobotModel;

use crate::error::ExpertError;

/// One leg's geometry, read from the URDF.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Leg {
    /// Shoulder position in the body frame (x, y, z), m.
    pub shoulder: [f32; 3],
    /// Knee position in the thigh frame (x, z) at zero angle, m.
    pub knee: [f32; 2],
    /// Toe centre in the shank frame (x, z) at zero angle, m.
    pub toe: [f32; 2],
    /// Toe radius, m (the toe touches the floor this far below its centre).
    pub toe_radius: f32,
    /// Shoulder limits (rad).
    pub shoulder_limits: [f32; 2],
    /// Knee limits (rad).
    pub knee_limits: [f32; 2],
    /// Sign of the knee angle of the solution branch (the balance pose's).
    branch: f32,
}

/// A joint solution and whether it had to be clamped to the joint limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LegSolution {
    /// Shoulder and knee angles (rad), within the limits.
    pub angles: [f32; 2],
    /// The unclamped solution was past a shoulder or knee limit.
    pub clamped: [bool; 2],
}

fn rot(v: [f32; 2], q: f32) -> [f32; 2] {
    let (s, c) = q.sin_cos();
    [v[0] * c + v[1] * s, -v[0] * s + v[1] * c]
}

fn norm(v: [f32; 2]) -> f32 {
    v[0].hypot(v[1])
}

fn wrap(a: f32) -> f32 {
    let t = std::f32::consts::TAU;
    let a = a.rem_euclid(t);
    if a > std::f32::consts::PI {
        a - t
    } else {
        a
    }
}

impl Leg {
    /// The geometry of the leg whose shoulder joint is `shoulder_joint`, knee joint
    /// `knee_joint` and shank link `shank` (with a sphere collision named `toe`).
    pub fn from_model(
        model: &RobotModel,
        shoulder_joint: &str,
        knee_joint: &str,
        shank: &str,
    ) -> Result<Leg, ExpertError> {
        let bad = |m: String| ExpertError::Geometry(m);
        let joint = |name: &str| {
            model
                .joint_index(name)
                .map(|i| &model.joints[i])
                .ok_or_else(|| bad(format!("joint `{name}` is missing")))
        };
        let (js, jk) = (joint(shoulder_joint)?, joint(knee_joint)?);
        for j in [js, jk] {
            let a = j.axis;
            if (a.y.abs() - 1.0).abs() > 1e-4 || a.x.abs() > 1e-4 || a.z.abs() > 1e-4 {
                return Err(bad(format!(
                    "joint `{}` does not turn about y: the leg is not planar",
                    j.name
                )));
            }
            if a.y < 0.0 {
                return Err(bad(format!(
                    "joint `{}` turns about −y; expected +y",
                    j.name
                )));
            }
        }
        let limits = |j: &dt_sim::Joint| {
            j.limits
                .ok_or_else(|| bad(format!("joint `{}` has no limits", j.name)))
        };
        let body = model
            .body_of_link(shank)
            .ok_or_else(|| bad(format!("link `{shank}` is missing")))?;
        let toe = model.bodies[body]
            .shapes
            .iter()
            .find(|s| s.name.as_deref() == Some("toe"))
            .ok_or_else(|| bad(format!("link `{shank}` has no collision named `toe`")))?;
        let radius = match toe.shape {
            dt_sim::Shape::Ball { radius } => radius,
            _ => return Err(bad(format!("the toe of `{shank}` is not a sphere"))),
        };
        let t = toe.pose.translation;
        let k = jk.origin.translation;
        let s = js.origin.translation;
        let mut leg = Leg {
            shoulder: [s.x, s.y, s.z],
            knee: [k.x, k.z],
            toe: [t.x, t.z],
            toe_radius: radius,
            shoulder_limits: limits(js)?,
            knee_limits: limits(jk)?,
            branch: 1.0,
        };
        // The solution branch: the one the balance pose (30°, 30°) is on.
        let p = leg.forward([dt_sim::BALANCE_POSE[0], dt_sim::BALANCE_POSE[4]]);
        leg.branch = 1.0;
        let a = leg.inverse_unclamped(p)?;
        if (a[0] - dt_sim::BALANCE_POSE[0]).abs() > 1e-3 {
            leg.branch = -1.0;
        }
        Ok(leg)
    }

    /// Toe centre (x, z) relative to the shoulder for `[shoulder, knee]` angles.
    pub fn forward(&self, q: [f32; 2]) -> [f32; 2] {
        let knee = rot(self.knee, q[0]);
        let toe = rot(self.toe, q[0] + q[1]);
        [knee[0] + toe[0], knee[1] + toe[1]]
    }

    /// Distance range from the shoulder the toe centre can reach.
    pub fn reach(&self) -> [f32; 2] {
        let (a, b) = (norm(self.knee), norm(self.toe));
        [(a - b).abs(), a + b]
    }

    fn inverse_unclamped(&self, p: [f32; 2]) -> Result<[f32; 2], ExpertError> {
        let (a, b) = (norm(self.knee), norm(self.toe));
        let d = norm(p);
        let [lo, hi] = self.reach();
        if !(d.is_finite() && d >= lo - 1e-7 && d <= hi + 1e-7) {
            return Err(ExpertError::Unreachable {
                distance: d,
                min: lo,
                max: hi,
            });
        }
        let cos_delta = ((d * d - a * a - b * b) / (2.0 * a * b)).clamp(-1.0, 1.0);
        let delta = self.branch * cos_delta.acos();
        let theta1 = p[1].atan2(p[0]) - (b * delta.sin()).atan2(a + b * delta.cos());
        // Polar angles of the links at zero angle.
        let beta_k = self.knee[1].atan2(self.knee[0]);
        let beta_t = self.toe[1].atan2(self.toe[0]);
        let q1 = wrap(beta_k - theta1);
        let q2 = wrap(beta_t - beta_k - delta);
        Ok([q1, q2])
    }

    /// Joint angles that put the toe centre at `p`; an error when `p` is out of reach.
    /// Angles past a limit are clamped to it and reported in [`LegSolution::clamped`].
    pub fn inverse(&self, p: [f32; 2]) -> Result<LegSolution, ExpertError> {
        let q = self.inverse_unclamped(p)?;
        let clamp = |v: f32, l: [f32; 2]| (v.clamp(l[0], l[1]), v < l[0] || v > l[1]);
        let (q1, c1) = clamp(q[0], self.shoulder_limits);
        let (q2, c2) = clamp(q[1], self.knee_limits);
        Ok(LegSolution {
            angles: [q1, q2],
            clamped: [c1, c2],
        })
    }
}

/// Bittle's four legs, LF, RF, RB, LB.
pub fn bittle_legs(model: &RobotModel) -> Result<[Leg; 4], ExpertError> {
    let names = ["lf", "rf", "rb", "lb"];
    let mut legs = Vec::with_capacity(4);
    for n in names {
        legs.push(Leg::from_model(
            model,
            &format!("{n}_shoulder_joint"),
            &format!("{n}_knee_joint"),
            &format!("{n}_shank"),
        )?);
    }
    legs.try_into()
        .map_err(|_| ExpertError::Geometry("four legs expected".into()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn legs() -> [Leg; 4] {
        bittle_legs(&RobotModel::bittle()).unwrap()
    }

    #[test]
    fn geometry_comes_from_the_urdf() {
        let l = legs()[0];
        assert!((l.knee[1] + 0.046).abs() < 1e-6, "{l:?}");
        assert!((l.toe[0] - 0.0484).abs() < 1e-6, "{l:?}");
        assert!((l.toe_radius - 0.005).abs() < 1e-7);
        assert!(l.shoulder[0] > 0.0 && legs()[2].shoulder[0] < 0.0);
    }

    #[test]
    fn ik_then_fk_returns_the_target_over_the_workspace() {
        for leg in legs() {
            let [lo, hi] = leg.reach();
            let mut worst = 0.0f32;
            let mut n = 0;
            for i in 0..=40 {
                for j in 0..=60 {
                    let d = lo + 1e-4 + (hi - lo - 2e-4) * i as f32 / 40.0;
                    let angle = -std::f32::consts::PI + std::f32::consts::TAU * j as f32 / 60.0;
                    let p = [d * angle.cos(), d * angle.sin()];
                    let s = leg.inverse(p).unwrap();
                    if s.clamped != [false, false] {
                        continue;
                    }
                    let f = leg.forward(s.angles);
                    worst = worst.max(norm([f[0] - p[0], f[1] - p[1]]));
                    n += 1;
                }
            }
            assert!(n > 200, "only {n} reachable targets inside the limits");
            assert!(worst < 1e-5, "IK∘FK error {worst} m");
        }
    }

    #[test]
    fn balance_pose_round_trips() {
        for leg in legs() {
            let q = [dt_sim::BALANCE_POSE[0], dt_sim::BALANCE_POSE[4]];
            let s = leg.inverse(leg.forward(q)).unwrap();
            assert!(
                (s.angles[0] - q[0]).abs() < 1e-4 && (s.angles[1] - q[1]).abs() < 1e-4,
                "{s:?}"
            );
        }
    }

    #[test]
    fn unreachable_and_clamped_targets_are_reported() {
        let leg = legs()[0];
        assert!(matches!(
            leg.inverse([0.2, 0.0]),
            Err(ExpertError::Unreachable { .. })
        ));
        assert!(matches!(
            leg.inverse([f32::NAN, 0.0]),
            Err(ExpertError::Unreachable { .. })
        ));
        // Straight up above the shoulder is reachable but far past the shoulder's limits.
        let s = leg.inverse([0.0, 0.08]).unwrap();
        assert!(s.clamped[0] || s.clamped[1]);
    }
}
