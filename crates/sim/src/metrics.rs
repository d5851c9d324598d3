//! What a return hides: the return split by the reward's terms, where the robot went, and how
//! it walked (stride frequency, duty factor, body sway, jerk, similarity to Bittle's gaits).

use std::sync::Arc;

use crate::env::{Action, Step, StepInfo};
use crate::legs::Legs;
use crate::reward::StepTerms;
use crate::robot::RobotModel;

/// Bittle's stock trot as measured on the robot: (stroke m, lift m, period s).
pub const BITTLE_TROT: [f32; 3] = [0.063, 0.008, 0.6];
/// Bittle's stock walk: (stroke m, lift m, period s).
pub const BITTLE_WALK: [f32; 3] = [0.075, 0.009, 1.45];

/// 0–1: how close (stroke, lift, period) are to the nearest of Bittle's stock trot and walk:
/// one minus the mean relative difference of the three, floored at 0 (gait selection's
/// measure).
pub fn stock_gait_similarity(stroke: f32, lift: f32, period: f32) -> f64 {
    let ours = [stroke, lift, period];
    let closeness = |r: [f32; 3]| {
        let d: f32 = (0..3).map(|i| ((ours[i] - r[i]) / r[i]).abs()).sum::<f32>() / 3.0;
        (1.0 - d).max(0.0) as f64
    };
    closeness(BITTLE_TROT).max(closeness(BITTLE_WALK))
}

/// Roll and pitch (rad) of an orientation quaternion `[x, y, z, w]`.
pub fn roll_pitch(q: [f32; 4]) -> (f64, f64) {
    let [x, y, z, w] = q.map(|v| v as f64);
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
    (roll, pitch)
}

/// Yaw (rad) of an orientation quaternion `[x, y, z, w]`.
pub fn yaw(q: [f32; 4]) -> f64 {
    let [x, y, z, w] = q.map(|v| v as f64);
    (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
}

/// An episode's return split by the reward's terms (sums over its steps). The terms add up
/// to the return: `clip` is what the clip at 0 gave back on steps whose sum was negative
/// (with, below 1e-7 of each step's reward, its f32 rounding).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct RewardTerms {
    /// `Σ 2·v_xy`: horizontal speed in any direction.
    pub speed: f64,
    /// `Σ −v_z`: vertical speed (a penalty).
    pub vertical: f64,
    /// `Σ −0.05·ω_xy`: roll and pitch rate (a penalty).
    pub tilt: f64,
    /// `Σ 0.5·ω_z`: yaw rate, signed.
    pub yaw: f64,
    /// `Σ −0.01·‖Δa‖`: action change (a penalty).
    pub smoothness: f64,
    /// `Σ −|v_l|`: speed across the starting heading (the forward reward's penalty; 0 with the
    /// paper's). Records from before it have none: read as 0.
    #[cfg_attr(feature = "serde", serde(default))]
    pub lateral: f64,
    /// What the clip at 0 added back.
    pub clip: f64,
}

impl RewardTerms {
    /// Adds one step whose reward was `reward`.
    pub fn add(&mut self, terms: &StepTerms, reward: f32) {
        let parts = [
            terms.speed,
            terms.vertical,
            terms.tilt,
            terms.yaw,
            terms.smoothness,
            terms.lateral,
        ]
        .map(f64::from);
        self.speed += parts[0];
        self.vertical += parts[1];
        self.tilt += parts[2];
        self.yaw += parts[3];
        self.smoothness += parts[4];
        self.lateral += parts[5];
        self.clip += reward as f64 - parts.iter().sum::<f64>();
    }

    /// The sum of the terms: the return.
    pub fn total(&self) -> f64 {
        self.speed
            + self.vertical
            + self.tilt
            + self.yaw
            + self.smoothness
            + self.lateral
            + self.clip
    }

    /// The mean of `terms`, term by term (zeros for none).
    pub fn mean(terms: &[RewardTerms]) -> RewardTerms {
        let n = terms.len().max(1) as f64;
        let sum = |f: fn(&RewardTerms) -> f64| terms.iter().map(f).sum::<f64>() / n;
        RewardTerms {
            speed: sum(|t| t.speed),
            vertical: sum(|t| t.vertical),
            tilt: sum(|t| t.tilt),
            yaw: sum(|t| t.yaw),
            smoothness: sum(|t| t.smoothness),
            lateral: sum(|t| t.lateral),
            clip: sum(|t| t.clip),
        }
    }
}

/// How an episode walked.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct GaitMetrics {
    /// Touch-downs per second of each toe, averaged over the legs (Hz).
    pub stride_frequency: f64,
    /// Fraction of steps each toe was on the floor (LF, RF, RB, LB).
    pub duty_factor: [f64; 4],
    /// Variance of roll plus variance of pitch (rad²).
    pub roll_pitch_variance: f64,
    /// Root mean square of the joint targets' third difference over dt³ (rad/s³).
    pub jerk: f64,
    /// Fore-aft travel of each toe in the body frame while on the floor, mean over legs (m).
    pub stroke: f64,
    /// Height range of each toe in the body frame, mean over legs (m).
    pub lift: f64,
    /// 0–1: [`stock_gait_similarity`] of this stroke, lift and period (1 / stride frequency).
    pub similarity: f64,
}

impl GaitMetrics {
    /// The fraction of the time the rear toes (RB, LB) are on the floor, their mean: 0.95 in
    /// the shuffle the paper's reward pays, about 0.86 in the expert's walk.
    pub fn rear_duty(&self) -> f64 {
        (self.duty_factor[2] + self.duty_factor[3]) / 2.0
    }

    /// The mean of `gaits`, field by field (zeros for none).
    pub fn mean(gaits: &[GaitMetrics]) -> GaitMetrics {
        let n = gaits.len().max(1) as f64;
        let sum = |f: &dyn Fn(&GaitMetrics) -> f64| gaits.iter().map(f).sum::<f64>() / n;
        GaitMetrics {
            stride_frequency: sum(&|g| g.stride_frequency),
            duty_factor: std::array::from_fn(|leg| sum(&|g| g.duty_factor[leg])),
            roll_pitch_variance: sum(&|g| g.roll_pitch_variance),
            jerk: sum(&|g| g.jerk),
            stroke: sum(&|g| g.stroke),
            lift: sum(&|g| g.lift),
            similarity: sum(&|g| g.similarity),
        }
    }
}

/// Running sums for [`GaitMetrics`], fed one control step at a time.
#[derive(Debug, Clone)]
pub(crate) struct GaitTracker {
    model: Arc<RobotModel>,
    legs: Option<Legs>,
    dt: f64,
    steps: usize,
    on_floor: [usize; 4],
    touchdowns: [usize; 4],
    was_down: [bool; 4],
    /// (sum, sum of squares) of roll and of pitch.
    sway: [(f64, f64); 2],
    /// The last three actions, newest last, once three were seen.
    recent: [Action; 3],
    jerk_squares: f64,
    jerk_count: usize,
    /// Per leg: toe x range on the floor, toe z range (min, max).
    toe_x: [(f32, f32); 4],
    toe_z: [(f32, f32); 4],
}

impl GaitTracker {
    /// A tracker for episodes of `model` stepped every `dt` seconds. A robot without Bittle's
    /// legs gets no stroke or lift (they stay 0).
    pub(crate) fn new(model: Arc<RobotModel>, dt: f32) -> GaitTracker {
        GaitTracker {
            legs: Legs::of(&model).ok(),
            model,
            dt: dt as f64,
            steps: 0,
            on_floor: [0; 4],
            touchdowns: [0; 4],
            was_down: [false; 4],
            sway: [(0.0, 0.0); 2],
            recent: [[0.0; crate::env::ACTION_DIM]; 3],
            jerk_squares: 0.0,
            jerk_count: 0,
            toe_x: [(f32::INFINITY, f32::NEG_INFINITY); 4],
            toe_z: [(f32::INFINITY, f32::NEG_INFINITY); 4],
        }
    }

    /// Adds the step that took `action` and ended in `step`.
    pub(crate) fn add(&mut self, action: &Action, step: &Step) {
        let info: &StepInfo = &step.info;
        self.steps += 1;
        for leg in 0..4 {
            let down = info.foot_contacts[leg];
            self.on_floor[leg] += down as usize;
            self.touchdowns[leg] += (down && !self.was_down[leg]) as usize;
            self.was_down[leg] = down;
        }
        let (roll, pitch) = roll_pitch(info.base_orientation);
        for (acc, v) in self.sway.iter_mut().zip([roll, pitch]) {
            acc.0 += v;
            acc.1 += v * v;
        }
        // The step count includes this one: three actions came before it from the fourth on.
        if self.steps > 3 {
            let [a, b, c] = self.recent;
            for j in 0..action.len() {
                let d3 = action[j] as f64 - 3.0 * c[j] as f64 + 3.0 * b[j] as f64 - a[j] as f64;
                self.jerk_squares += (d3 / self.dt.powi(3)).powi(2);
                self.jerk_count += 1;
            }
        }
        self.recent = [self.recent[1], self.recent[2], *action];
        if let Some(legs) = &self.legs {
            let identity = [0.0, 0.0, 0.0, 1.0];
            let points = legs.points(&self.model, [0.0; 3], identity, &info.joint_positions);
            for (leg, p) in points.iter().enumerate() {
                let widen = |r: &mut (f32, f32), v: f32| *r = (r.0.min(v), r.1.max(v));
                widen(&mut self.toe_z[leg], p.toe[2]);
                if info.foot_contacts[leg] {
                    widen(&mut self.toe_x[leg], p.toe[0]);
                }
            }
        }
    }

    /// The metrics of the steps added.
    pub(crate) fn finish(&self) -> GaitMetrics {
        let n = self.steps.max(1) as f64;
        let duration = n * self.dt;
        let stride_frequency = self.touchdowns.iter().sum::<usize>() as f64 / 4.0 / duration;
        let variance = |(s, sq): (f64, f64)| (sq / n - (s / n).powi(2)).max(0.0);
        let range = |r: &[(f32, f32); 4]| {
            r.iter()
                .map(|(lo, hi)| if hi >= lo { (hi - lo) as f64 } else { 0.0 })
                .sum::<f64>()
                / 4.0
        };
        let (stroke, lift) = (range(&self.toe_x), range(&self.toe_z));
        let similarity = if stride_frequency > 0.0 {
            stock_gait_similarity(stroke as f32, lift as f32, (1.0 / stride_frequency) as f32)
        } else {
            0.0
        };
        GaitMetrics {
            stride_frequency,
            duty_factor: self.on_floor.map(|c| c as f64 / n),
            roll_pitch_variance: variance(self.sway[0]) + variance(self.sway[1]),
            jerk: if self.jerk_count == 0 {
                0.0
            } else {
                (self.jerk_squares / self.jerk_count as f64).sqrt()
            },
            stroke,
            lift,
            similarity,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rear_duty_is_the_mean_of_the_rear_toes() {
        let g = GaitMetrics {
            duty_factor: [0.1, 0.2, 0.9, 0.8],
            ..GaitMetrics::mean(&[])
        };
        assert!((g.rear_duty() - 0.85).abs() < 1e-12);
    }

    #[test]
    fn the_terms_add_up_to_the_rewards_clip_included() {
        let mut t = RewardTerms::default();
        let positive = StepTerms {
            speed: 0.4,
            vertical: -0.05,
            tilt: -0.01,
            yaw: 0.02,
            smoothness: -0.003,
            lateral: -0.01,
        };
        let negative = StepTerms {
            speed: 0.01,
            vertical: -0.3,
            ..positive
        };
        let cfg = crate::RewardConfig::default();
        let mut ret = 0.0f64;
        for s in [positive, negative, positive] {
            let r = cfg.total(&s);
            ret += r as f64;
            t.add(&s, r);
        }
        assert!((t.total() - ret).abs() < 1e-12, "{} vs {ret}", t.total());
        assert!(t.clip > 0.28, "the negative step was clipped: {t:?}");
    }

    #[test]
    fn the_stock_trot_is_itself_and_a_quaternion_reads_back() {
        let [s, l, p] = BITTLE_TROT;
        assert_eq!(stock_gait_similarity(s, l, p), 1.0);
        assert!(stock_gait_similarity(0.0, 0.0, 10.0) == 0.0);
        let half = std::f32::consts::FRAC_PI_4;
        let q = [0.0, 0.0, half.sin(), half.cos()];
        assert!((yaw(q) - std::f64::consts::FRAC_PI_2).abs() < 1e-6);
        assert_eq!(roll_pitch([0.0, 0.0, 0.0, 1.0]), (0.0, 0.0));
    }
}
