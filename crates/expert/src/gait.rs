//! Gaits: a foot trajectory per leg from a period, a duty factor, a step height and the legs'
//! phase offsets; and the map from a commanded body velocity to a stride.

use serde::{Deserialize, Serialize};

use crate::error::ExpertError;

/// The six candidate gaits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, PartialOrd, Ord)]
#[serde(rename_all = "snake_case")]
pub enum GaitKind {
    /// Four-beat walk, one foot in the air at a time (lateral sequence LB, LF, RB, RF).
    Walk,
    /// Diagonal pairs (LF+RB, RF+LB) half a period apart.
    Trot,
    /// Lateral pairs (LF+LB, RF+RB) half a period apart.
    Pace,
    /// Front pair, then rear pair.
    Bound,
    /// All four feet together.
    Pronk,
    /// Rotary gallop: the front feet a tenth of a period apart, then the rear feet.
    Gallop,
}

impl GaitKind {
    /// Every candidate, in a fixed order.
    pub const ALL: [GaitKind; 6] = [
        GaitKind::Walk,
        GaitKind::Trot,
        GaitKind::Pace,
        GaitKind::Bound,
        GaitKind::Pronk,
        GaitKind::Gallop,
    ];

    /// The lowercase name.
    pub fn name(self) -> &'static str {
        match self {
            GaitKind::Walk => "walk",
            GaitKind::Trot => "trot",
            GaitKind::Pace => "pace",
            GaitKind::Bound => "bound",
            GaitKind::Pronk => "pronk",
            GaitKind::Gallop => "gallop",
        }
    }

    /// The gait a name stands for.
    pub fn parse(name: &str) -> Result<GaitKind, ExpertError> {
        GaitKind::ALL
            .into_iter()
            .find(|g| g.name() == name)
            .ok_or_else(|| ExpertError::UnknownGait(name.to_string()))
    }

    /// The gait's default timing and foot lift. Trot at 0.6 s is Bittle's own period. The
    /// walk is a lateral-sequence walk (left hind, left fore, right hind, right fore, a quarter
    /// period apart, as quadrupeds walk) at 0.7 s with Bittle's own 9 mm lift and three feet
    /// down at all times (duty 0.75); the diagonal sequence it used before turned on the spot.
    /// Servos with a speed limit slow a gait down ([`crate::Expert::paced_for`]: the P1S walks
    /// at 1.2 s). The grid behind the choice is in BENCHMARKS.md.
    pub fn gait(self) -> Gait {
        let (period, duty, step_height, phase) = match self {
            GaitKind::Walk => (0.7, 0.75, 0.009, [0.0, 0.5, 0.75, 0.25]),
            GaitKind::Trot => (0.6, 0.5, 0.012, [0.0, 0.5, 0.0, 0.5]),
            GaitKind::Pace => (0.6, 0.5, 0.012, [0.0, 0.5, 0.5, 0.0]),
            GaitKind::Bound => (0.5, 0.5, 0.012, [0.0, 0.0, 0.5, 0.5]),
            GaitKind::Pronk => (0.5, 0.6, 0.012, [0.0; 4]),
            GaitKind::Gallop => (0.5, 0.4, 0.012, [0.0, 0.1, 0.6, 0.5]),
        };
        Gait {
            kind: self,
            period,
            duty,
            step_height,
            phase,
        }
    }
}

/// A gait's timing and foot lift.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Gait {
    /// Which gait.
    pub kind: GaitKind,
    /// Cycle time (s).
    pub period: f32,
    /// Fraction of the cycle a foot is on the ground.
    pub duty: f32,
    /// Foot lift at mid-swing (m).
    pub step_height: f32,
    /// Phase offset of each leg in the cycle, LF, RF, RB, LB.
    pub phase: [f32; 4],
}

/// Longest stride the legs make (m): well inside their reach around the balance stance.
pub const MAX_STRIDE: f32 = 0.08;

impl Gait {
    /// The stride for a commanded forward speed `v` (m/s): in stance a foot moves back at the
    /// body's speed for `duty · period` seconds, so `stride = v · duty · period`, capped at
    /// [`MAX_STRIDE`]. Returns the stride and the speed it actually commands.
    pub fn stride_for(&self, v: f32) -> (f32, f32) {
        let stance = self.duty * self.period;
        let stride = (v * stance).clamp(-MAX_STRIDE, MAX_STRIDE);
        (stride, stride / stance)
    }

    /// Offset `(dx, dz)` of leg `leg`'s foot from its neutral point at time `t` (s) for
    /// `stride` (m). Stance: the foot moves from `+stride/2` back to `−stride/2` at constant
    /// speed on the ground. Swing: it returns along a smooth (cosine) profile, lifted by
    /// `step_height · sin(π s)`.
    pub fn foot_offset(&self, leg: usize, t: f32, stride: f32) -> [f32; 2] {
        let phase = (t / self.period + self.phase[leg]).rem_euclid(1.0);
        if phase < self.duty {
            let s = phase / self.duty;
            [stride * (0.5 - s), 0.0]
        } else {
            let s = (phase - self.duty) / (1.0 - self.duty);
            let pi = std::f32::consts::PI;
            let back_to_front = 0.5 * (1.0 - (pi * s).cos());
            [
                stride * (back_to_front - 0.5),
                self.step_height * (pi * s).sin(),
            ]
        }
    }

    /// Whether leg `leg` is in stance at time `t`.
    pub fn in_stance(&self, leg: usize, t: f32) -> bool {
        (t / self.period + self.phase[leg]).rem_euclid(1.0) < self.duty
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stride_follows_the_commanded_speed() {
        let g = GaitKind::Trot.gait();
        let (stride, v) = g.stride_for(0.2);
        assert!((stride - 0.06).abs() < 1e-6 && (v - 0.2).abs() < 1e-6);
        let (stride, v) = g.stride_for(5.0);
        assert_eq!(stride, MAX_STRIDE);
        assert!(v < 5.0);
    }

    #[test]
    fn stance_moves_back_at_body_speed_and_swing_lifts() {
        let g = GaitKind::Walk.gait();
        let stride = 0.05;
        let dt = 0.001;
        // Leg 0 starts its stance at t = 0.
        let a = g.foot_offset(0, 0.1, stride);
        let b = g.foot_offset(0, 0.1 + dt, stride);
        let speed = (a[0] - b[0]) / dt;
        assert!(
            (speed - stride / (g.duty * g.period)).abs() < 1e-3,
            "{speed}"
        );
        assert_eq!(a[1], 0.0);
        let mid_swing = g.period * (g.duty + (1.0 - g.duty) / 2.0);
        let m = g.foot_offset(0, mid_swing, stride);
        assert!((m[1] - g.step_height).abs() < 1e-6 && m[0].abs() < 1e-6);
        // The trajectory is continuous around the cycle.
        let end = g.foot_offset(0, g.period - 1e-5, stride);
        let start = g.foot_offset(0, 0.0, stride);
        assert!((end[0] - start[0]).abs() < 1e-3 && end[1].abs() < 1e-3);
    }

    #[test]
    fn names_round_trip() {
        for g in GaitKind::ALL {
            assert_eq!(GaitKind::parse(g.name()).unwrap(), g);
        }
        assert!(GaitKind::parse("moonwalk").is_err());
    }
}
