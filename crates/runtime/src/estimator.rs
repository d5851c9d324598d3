//! The on-board velocity estimator: the body velocity a robot can compute from its own IMU and
//! the joint angles it commands, without anything from outside.
//!
//! No IMU measures velocity. This estimator makes one from what a quadruped's board has at
//! every control step:
//!
//! - **Tilt** from the gyro, integrated, and pulled slowly toward the accelerometer's gravity
//!   direction (a complementary filter). It also absorbs the accelerometer's bias: at a steady
//!   gait the mean specific force is gravity plus the bias, so the estimated "up" leans by the
//!   bias and the gravity-compensated acceleration stays unbiased.
//! - **Inertial prediction**: the gravity-compensated acceleration `f − g·up`, integrated in the
//!   body frame (`v̇ = a − ω × v`), with a leak toward zero.
//! - **Leg odometry**: the commanded joint angles put each toe somewhere in the body frame
//!   (planar two-link legs); a toe on the floor does not move in the world, so the body moves at
//!   `−ṗ − ω × p`. The toes in stance are the lowest along the estimated "up" (within
//!   [`EstimatorConfig::stance_margin`]); their mean velocity corrects the prediction.
//!
//! Everything is `f32` through `libm`, allocation-free, and deterministic, so the simulator's
//! IMU model (dt-sim) and firmware (through the C ABI) run the same numbers. Body frame: x
//! forward, y left, z up.

use crate::Error;

/// The largest angular rate an input may claim (rad/s): far past any IMU's range (an
/// MPU-6050's is ±2000°/s, 35 rad/s), so only a corrupted reading is refused.
pub const MAX_RATE: f32 = 1.0e3;
/// The largest specific force an input may claim (m/s²): 1000 g, past any accelerometer's range.
pub const MAX_SPECIFIC_FORCE: f32 = 1.0e4;
/// The largest joint angle an input may claim (rad).
pub const MAX_JOINT: f32 = 100.0;
/// The velocity estimate is held within ±this per axis (m/s): a bound no walking robot
/// reaches, so a burst of extreme (but in-range) readings cannot drive the state to infinity,
/// and the leak and the odometry bring it back once the readings are sane.
pub const MAX_SPEED: f32 = 50.0;

/// Whether one update's inputs are usable: finite and within [`MAX_RATE`],
/// [`MAX_SPECIFIC_FORCE`] and [`MAX_JOINT`].
pub fn check_inputs(
    gyro: &[f32; 3],
    specific_force: &[f32; 3],
    joints: &[f32; 8],
) -> Result<(), Error> {
    let within = |v: &[f32], bound: f32| v.iter().all(|x| x.abs() <= bound);
    let finite = |v: &[f32]| v.iter().all(|x| x.is_finite());
    if !(finite(gyro) && finite(specific_force) && finite(joints)) {
        return Err(Error::NonFiniteInput);
    }
    if !within(gyro, MAX_RATE) {
        return Err(Error::InputOutOfRange("an angular rate beyond 1000 rad/s"));
    }
    if !within(specific_force, MAX_SPECIFIC_FORCE) {
        return Err(Error::InputOutOfRange("a specific force beyond 10000 m/s²"));
    }
    if !within(joints, MAX_JOINT) {
        return Err(Error::InputOutOfRange("a joint angle beyond 100 rad"));
    }
    Ok(())
}

/// One leg's geometry in the body frame, the way Bittle's legs are built: a shoulder joint and
/// a knee joint both turning about the body's +y axis. A joint angle `q` turns a vector's
/// (x, z) polar angle by `−q`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LegGeometry {
    /// The shoulder joint's position in the body frame (x, y, z), m.
    pub shoulder: [f32; 3],
    /// The knee joint's position in the thigh frame at zero angle (x, z), m.
    pub knee: [f32; 2],
    /// The toe's centre in the shank frame at zero angle (x, z), m.
    pub toe: [f32; 2],
}

impl LegGeometry {
    /// Bittle's four legs (LF, RF, RB, LB), as in `assets/bittle.urdf` (dt-sim checks the two
    /// agree).
    pub const BITTLE: [LegGeometry; 4] = {
        const fn leg(x: f32, y: f32) -> LegGeometry {
            LegGeometry {
                shoulder: [x, y, 0.0],
                knee: [0.0, -0.046],
                toe: [0.0484, 0.0],
            }
        }
        [
            leg(0.0525, 0.0485),
            leg(0.0525, -0.0485),
            leg(-0.0525, -0.0485),
            leg(-0.0525, 0.0485),
        ]
    };

    /// The toe centre in the body frame for `[shoulder, knee]` angles (rad).
    pub fn toe_position(&self, q: [f32; 2]) -> [f32; 3] {
        let k = turn(self.knee, q[0]);
        let t = turn(self.toe, q[0] + q[1]);
        [
            self.shoulder[0] + k[0] + t[0],
            self.shoulder[1],
            self.shoulder[2] + k[1] + t[1],
        ]
    }
}

fn turn(v: [f32; 2], q: f32) -> [f32; 2] {
    let (s, c) = (libm::sinf(q), libm::cosf(q));
    [v[0] * c + v[1] * s, -v[0] * s + v[1] * c]
}

/// The estimator's time constants and thresholds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatorConfig {
    /// Time between updates (s). Default 0.02 (50 Hz).
    pub dt: f32,
    /// Gravity (m/s²). Default 9.81.
    pub gravity: f32,
    /// Time constant of the tilt's pull toward the accelerometer (s). Default 0.3.
    pub tilt_time: f32,
    /// Time constant of the odometry's correction of the inertial prediction (s). Default 0.1:
    /// the odometry holds the low frequencies (integrated acceleration drifts), the
    /// accelerometer the fast changes between footfalls.
    pub odometry_time: f32,
    /// Time constant of the leak toward zero (s). Default 5.0.
    pub leak_time: f32,
    /// A toe counts as in stance when it is within this of the lowest toe along "up" (m).
    /// Default 0.003.
    pub stance_margin: f32,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        Self {
            dt: 0.02,
            gravity: 9.81,
            tilt_time: 0.3,
            odometry_time: 0.1,
            leak_time: 5.0,
            stance_margin: 0.003,
        }
    }
}

impl EstimatorConfig {
    /// Whether every setting is usable: finite, positive times and gravity, a margin ≥ 0.
    pub fn is_valid(&self) -> bool {
        let positive = |x: f32| x.is_finite() && x > 0.0;
        positive(self.dt)
            && positive(self.gravity)
            && positive(self.tilt_time)
            && positive(self.odometry_time)
            && positive(self.leak_time)
            && self.stance_margin.is_finite()
            && self.stance_margin >= 0.0
    }
}

/// The estimator's state: the "up" direction and the velocity, both in the body frame, and the
/// toes at the last update.
#[derive(Debug, Clone, PartialEq)]
pub struct VelocityEstimator {
    legs: [LegGeometry; 4],
    config: EstimatorConfig,
    up: [f32; 3],
    velocity: [f32; 3],
    toes: Option<[[f32; 3]; 4]>,
}

impl VelocityEstimator {
    /// An estimator for these legs (LF, RF, RB, LB) and settings, at rest and level until its
    /// first update. `None` when a setting is unusable ([`EstimatorConfig::is_valid`]).
    pub fn new(legs: [LegGeometry; 4], config: EstimatorConfig) -> Option<Self> {
        config.is_valid().then(|| Self::at_rest(legs, config))
    }

    /// Level, still, no toes seen yet (the settings unchecked).
    fn at_rest(legs: [LegGeometry; 4], config: EstimatorConfig) -> Self {
        Self {
            legs,
            config,
            up: [0.0, 0.0, 1.0],
            velocity: [0.0; 3],
            toes: None,
        }
    }

    /// Bittle's legs with the default settings.
    pub fn bittle() -> Self {
        Self::at_rest(LegGeometry::BITTLE, EstimatorConfig::default())
    }

    /// The settings.
    pub fn config(&self) -> &EstimatorConfig {
        &self.config
    }

    /// Starts over from rest, taking "up" from one accelerometer reading (the robot is assumed
    /// still) and the toes from the commanded joints (action order: shoulders LF, RF, RB, LB,
    /// then knees). Inputs [`check_inputs`] refuses leave the estimator as it was.
    pub fn reset(&mut self, specific_force: [f32; 3], joints: &[f32; 8]) -> Result<(), Error> {
        check_inputs(&[0.0; 3], &specific_force, joints)?;
        self.up = normalized(specific_force).unwrap_or([0.0, 0.0, 1.0]);
        self.velocity = [0.0; 3];
        self.toes = Some(self.toe_positions(joints));
        Ok(())
    }

    /// The current estimate (m/s, body frame).
    pub fn velocity(&self) -> [f32; 3] {
        self.velocity
    }

    /// The current "up" direction in the body frame (unit vector).
    pub fn up(&self) -> [f32; 3] {
        self.up
    }

    /// One step: the gyro's rates (rad/s) and the accelerometer's specific force (m/s², +g up
    /// at rest), both **averaged over the step** (integrate the IMU at its own rate, or set its
    /// low-pass filter below half the update rate: a single sample of a walking robot's gyro
    /// aliases the footfalls' vibration and the tilt drifts), and the joint angles commanded
    /// over the step just ended (rad, action order). Returns the new velocity estimate.
    /// Inputs [`check_inputs`] refuses (NaN, infinity, a corrupted reading's 3e38) leave the
    /// state as it was; [`VelocityEstimator::try_update`] says why.
    pub fn update(
        &mut self,
        gyro: [f32; 3],
        specific_force: [f32; 3],
        joints: &[f32; 8],
    ) -> [f32; 3] {
        self.try_update(gyro, specific_force, joints)
            .unwrap_or(self.velocity)
    }

    /// [`VelocityEstimator::update`], with the reason an input was refused.
    pub fn try_update(
        &mut self,
        gyro: [f32; 3],
        specific_force: [f32; 3],
        joints: &[f32; 8],
    ) -> Result<[f32; 3], Error> {
        check_inputs(&gyro, &specific_force, joints)?;
        let c = self.config;
        let dt = c.dt;
        // Tilt: the world's up seen from a turning body turns the other way.
        let spin = cross(gyro, self.up);
        let mut up = [0, 1, 2].map(|i| self.up[i] - dt * spin[i]);
        // The pull is toward f / g, not f / |f|: the mean of f over a gait is g·up plus the
        // (small) mean body acceleration, and normalising would bias it.
        let f_norm = norm(specific_force);
        if f_norm > 0.5 * c.gravity && f_norm < 1.5 * c.gravity {
            let k = (dt / c.tilt_time).min(1.0);
            up = [0, 1, 2].map(|i| up[i] + k * (specific_force[i] / c.gravity - up[i]));
        }
        self.up = normalized(up).unwrap_or(self.up);

        // Inertial prediction.
        let coriolis = cross(gyro, self.velocity);
        let keep = 1.0 - (dt / c.leak_time).min(1.0);
        let mut v = [0, 1, 2].map(|i| {
            let a = specific_force[i] - c.gravity * self.up[i];
            (self.velocity[i] + dt * (a - coriolis[i])) * keep
        });

        // Leg odometry from the toes in stance.
        let toes = self.toe_positions(joints);
        if let Some(before) = self.toes {
            let depth = toes.map(|p| -dot(p, self.up));
            let deepest = depth.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            let mut sum = [0.0f32; 3];
            let mut n = 0.0f32;
            for (leg, p) in toes.iter().enumerate() {
                if depth[leg] < deepest - c.stance_margin {
                    continue;
                }
                let turning = cross(gyro, *p);
                for i in 0..3 {
                    let moved = (p[i] - before[leg][i]) / dt;
                    sum[i] += -moved - turning[i];
                }
                n += 1.0;
            }
            if n > 0.0 {
                let k = (dt / c.odometry_time).min(1.0);
                v = [0, 1, 2].map(|i| v[i] + k * (sum[i] / n - v[i]));
            }
        }
        self.toes = Some(toes);
        // Non-finite only from overflow inside a step (v finite, inputs in range): start the
        // velocity over rather than keep an infinity forever.
        self.velocity = v.map(|x| {
            if x.is_finite() {
                x.clamp(-MAX_SPEED, MAX_SPEED)
            } else {
                0.0
            }
        });
        Ok(self.velocity)
    }

    fn toe_positions(&self, joints: &[f32; 8]) -> [[f32; 3]; 4] {
        core::array::from_fn(|leg| self.legs[leg].toe_position([joints[leg], joints[leg + 4]]))
    }
}

fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn norm(a: [f32; 3]) -> f32 {
    libm::sqrtf(dot(a, a))
}

fn normalized(a: [f32; 3]) -> Option<[f32; 3]> {
    let n = norm(a);
    (n.is_finite() && n > 1e-6).then(|| a.map(|x| x / n))
}

#[cfg(test)]
mod tests {
    use super::*;

    const BALANCE: [f32; 8] = [core::f32::consts::FRAC_PI_6; 8];

    /// Bittle's estimator with `config`.
    fn bittle_with(config: EstimatorConfig) -> VelocityEstimator {
        VelocityEstimator::new(LegGeometry::BITTLE, config).unwrap()
    }

    #[test]
    fn a_still_robot_estimates_zero() {
        let mut e = VelocityEstimator::bittle();
        e.reset([0.0, 0.0, 9.81], &BALANCE).unwrap();
        for _ in 0..500 {
            e.update([0.0; 3], [0.0, 0.0, 9.81], &BALANCE);
        }
        assert_eq!(e.velocity(), [0.0; 3]);
        assert_eq!(e.up(), [0.0, 0.0, 1.0]);
    }

    #[test]
    fn the_balance_pose_puts_the_toes_below_and_ahead_of_the_shoulders() {
        // Shoulder and knee at 30°: the toe ends well below its shoulder, in the leg's plane.
        for leg in LegGeometry::BITTLE {
            let p = leg.toe_position([BALANCE[0], BALANCE[4]]);
            assert!(p[2] < -0.04, "{p:?}");
            assert_eq!(p[1], leg.shoulder[1]);
        }
    }

    #[test]
    fn a_stance_toe_sweeping_backward_means_the_body_moves_forward() {
        // All four shoulders swing together so every toe moves back by the same amount per
        // step: the body must be moving forward at that speed.
        let mut e = bittle_with(EstimatorConfig {
            odometry_time: 0.02,
            ..Default::default()
        });
        let mut q = BALANCE;
        e.reset([0.0, 0.0, 9.81], &q).unwrap();
        let leg = LegGeometry::BITTLE[0];
        let mut expected = 0.0;
        for _ in 0..10 {
            let before = leg.toe_position([q[0], q[4]]);
            for s in &mut q[..4] {
                *s += 0.01;
            }
            let after = leg.toe_position([q[0], q[4]]);
            expected = -(after[0] - before[0]) / 0.02;
            e.update([0.0; 3], [0.0, 0.0, 9.81], &q);
        }
        assert!(expected > 0.02, "{expected}");
        let v = e.velocity();
        assert!(
            (v[0] - expected).abs() < 1e-3 * expected.abs() + 1e-4,
            "{v:?} vs {expected}"
        );
    }

    #[test]
    fn only_the_lowest_toes_count() {
        // Lift the right front and left back feet (knees straighter): moving them does not move
        // the body.
        let mut e = VelocityEstimator::bittle();
        let mut q = BALANCE;
        q[5] -= 0.5;
        q[7] -= 0.5;
        e.reset([0.0, 0.0, 9.81], &q).unwrap();
        for _ in 0..50 {
            q[1] -= 0.01;
            q[3] -= 0.01;
            e.update([0.0; 3], [0.0, 0.0, 9.81], &q);
        }
        assert!(norm(e.velocity()) < 1e-6, "{:?}", e.velocity());
    }

    #[test]
    fn a_constant_accelerometer_bias_does_not_run_away() {
        // Standing still with a 0.5 m/s² bias on x: the tilt absorbs it and the odometry holds
        // the velocity near zero.
        let mut e = VelocityEstimator::bittle();
        e.reset([0.0, 0.0, 9.81], &BALANCE).unwrap();
        for _ in 0..2000 {
            e.update([0.0; 3], [0.5, 0.0, 9.81], &BALANCE);
        }
        assert!(norm(e.velocity()) < 1e-3, "{:?}", e.velocity());
    }

    #[test]
    fn turning_turns_up() {
        // Rolling at 1 rad/s about +x for 0.2 s without the accelerometer's pull: "up" leans
        // toward +y by 0.2 rad.
        let mut e = bittle_with(EstimatorConfig {
            tilt_time: 1e9,
            ..Default::default()
        });
        e.reset([0.0, 0.0, 9.81], &BALANCE).unwrap();
        for _ in 0..10 {
            e.update([1.0, 0.0, 0.0], [0.0, 0.0, 0.0], &BALANCE);
        }
        let up = e.up();
        assert!((libm::atan2f(up[1], up[2]) - 0.2).abs() < 1e-3, "{up:?}");
    }

    #[test]
    fn bad_settings_and_inputs_are_refused() {
        let bad = EstimatorConfig {
            dt: f32::NAN,
            ..Default::default()
        };
        assert!(VelocityEstimator::new(LegGeometry::BITTLE, bad).is_none());
        let mut e = VelocityEstimator::bittle();
        e.reset([0.0, 0.0, 9.81], &BALANCE).unwrap();
        let before = e.clone();
        e.update([f32::NAN, 0.0, 0.0], [0.0, 0.0, 9.81], &BALANCE);
        assert_eq!(e, before);
        // A corrupted reading's 3e38 is refused like a NaN, by update and by reset.
        let huge = [3e38f32; 3];
        assert_eq!(
            e.try_update(huge, huge, &BALANCE),
            Err(Error::InputOutOfRange("an angular rate beyond 1000 rad/s"))
        );
        assert_eq!(e, before);
        assert!(e.reset(huge, &BALANCE).is_err());
        assert!(e.reset([f32::NAN; 3], &BALANCE).is_err());
        assert!(e.reset([0.0, 0.0, 9.81], &[f32::INFINITY; 8]).is_err());
        assert_eq!(e, before);
    }

    #[test]
    fn extreme_in_range_readings_cannot_drive_the_estimate_to_infinity() {
        // Before the speed bound, a second of 900 rad/s and 9000 m/s² (in range) made the
        // explicit Euler step's ω × v term grow without bound: infinity, then NaN forever.
        let mut e = VelocityEstimator::bittle();
        e.reset([0.0, 0.0, 9.81], &BALANCE).unwrap();
        for _ in 0..50 {
            let v = e.update([900.0, -900.0, 900.0], [9000.0, -9000.0, 9000.0], &BALANCE);
            assert!(
                v.iter().all(|x| x.is_finite() && x.abs() <= MAX_SPEED),
                "{v:?}"
            );
        }
        // Sane readings again: the leak and the odometry bring it back to rest.
        let mut v = e.velocity();
        for _ in 0..2000 {
            v = e.update([0.0; 3], [0.0, 0.0, 9.81], &BALANCE);
        }
        assert!(v.iter().all(|x| x.abs() < 0.01), "{v:?}");
    }
}
