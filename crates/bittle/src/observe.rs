//! What a policy on the host can observe of a robot running the stock firmware: the 17-value
//! state built from `print6Axis` lines.
//!
//! The firmware prints acceleration and yaw/pitch/roll, at most a few times a second, and no
//! angular rates and no velocity. So: the angular velocity is the finite difference of
//! successive lines' angles (roll, pitch and yaw rates, exact only for small tilts, and as stale
//! as the IMU rate), the acceleration is the line's (an MPU-6050's gravity-free value gets
//! gravity added back from pitch and roll, so both sensors give specific force as the
//! simulator's accelerometer does), and the linear velocity is dt-runtime's on-board estimator
//! (the simulator's `--imu estimated`) run on the host every control period on those and the
//! joints the host commanded: mostly leg odometry, as the IMU lines are stale. A policy trained
//! in simulation sees the IMU at 50 Hz; on a stock robot it gets this. What it would need is a
//! firmware that streams the IMU at the control rate with rates, or the policy and the
//! estimator running on the board (dt-runtime's C ABI).

use dt_runtime::{make_state, Action, ImuReading, State, VelocityEstimator};

use crate::protocol::{ImuLine, Sensor};

/// Standard gravity (m/s²).
const G: f32 = 9.81;

/// Turns IMU lines into the IMU part of the state.
#[derive(Debug, Clone)]
pub struct ImuObserver {
    last: Option<(f64, [f32; 3])>,
    reading: ImuReading,
    lines: usize,
    estimator: VelocityEstimator,
}

impl Default for ImuObserver {
    fn default() -> Self {
        Self::new()
    }
}

/// `a − b` in degrees, wrapped to (−180, 180].
fn angle_diff(a: f32, b: f32) -> f32 {
    let mut d = (a - b) % 360.0;
    if d > 180.0 {
        d -= 360.0;
    } else if d <= -180.0 {
        d += 360.0;
    }
    d
}

impl ImuObserver {
    /// Nothing seen yet: a level, still robot.
    pub fn new() -> Self {
        ImuObserver {
            last: None,
            reading: ImuReading {
                acceleration: [0.0, 0.0, G],
                ..ImuReading::default()
            },
            lines: 0,
            estimator: VelocityEstimator::bittle(),
        }
    }

    /// Starts the velocity estimate from rest, the joints at `joints` (call once the robot
    /// stands still).
    pub fn start(&mut self, joints: &Action) {
        // The IMU parser refuses out-of-range lines, so the reading is usable; were it not,
        // the estimator would keep its initial state (at rest) rather than take it in.
        let _ = self.estimator.reset(self.reading.acceleration, joints);
        self.reading.linear_velocity = [0.0; 3];
    }

    /// One control period (20 ms) has passed with `commanded` held: the velocity estimate
    /// advances on the IMU as last seen and those joints.
    pub fn advance(&mut self, commanded: &Action) {
        self.reading.linear_velocity = self.estimator.update(
            self.reading.angular_velocity,
            self.reading.acceleration,
            commanded,
        );
    }

    /// A line that arrived at `t` (s, any clock).
    pub fn update(&mut self, t: f64, line: &ImuLine) {
        let [yaw, pitch, roll] = line.ypr;
        if let Some((t0, [y0, p0, r0])) = self.last {
            let dt = (t - t0) as f32;
            if dt > 1e-4 {
                self.reading.angular_velocity = [
                    angle_diff(roll, r0).to_radians() / dt,
                    angle_diff(pitch, p0).to_radians() / dt,
                    angle_diff(yaw, y0).to_radians() / dt,
                ];
            }
        }
        self.last = Some((t, line.ypr));
        if let Some(a) = line.acceleration {
            self.reading.acceleration = match line.sensor {
                Sensor::Icm => a,
                Sensor::Mpu => {
                    // Gravity's specific force (+g up) in the body frame, from pitch and roll.
                    let (p, r) = (pitch.to_radians(), roll.to_radians());
                    let up = [-p.sin(), p.cos() * r.sin(), p.cos() * r.cos()];
                    [0, 1, 2].map(|i| a[i] + G * up[i])
                }
            };
        }
        self.lines += 1;
    }

    /// Lines seen.
    pub fn lines(&self) -> usize {
        self.lines
    }

    /// The IMU part of the state now.
    pub fn reading(&self) -> ImuReading {
        self.reading
    }

    /// The state after `previous_action`.
    pub fn state(&self, previous_action: &Action) -> State {
        make_state(previous_action, &self.reading)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(ypr: [f32; 3], sensor: Sensor, a: [f32; 3]) -> ImuLine {
        ImuLine {
            sensor,
            acceleration: Some(a),
            ypr,
        }
    }

    #[test]
    fn rates_are_differences_of_angles_and_velocity_starts_at_rest() {
        let mut o = ImuObserver::new();
        assert_eq!(o.reading().acceleration, [0.0, 0.0, G]);
        o.update(0.0, &line([179.0, 1.0, -2.0], Sensor::Icm, [0.1, 0.0, 9.8]));
        o.update(
            0.2,
            &line([-179.0, 2.0, -2.0], Sensor::Icm, [0.2, 0.0, 9.7]),
        );
        let r = o.reading();
        // Yaw wraps: 179 → −179 is +2°, not −358°.
        assert!((r.angular_velocity[2] - 2f32.to_radians() / 0.2).abs() < 1e-5);
        assert!((r.angular_velocity[1] - 1f32.to_radians() / 0.2).abs() < 1e-5);
        assert_eq!(r.angular_velocity[0], 0.0);
        assert_eq!(r.linear_velocity, [0.0; 3]);
        assert_eq!(r.acceleration, [0.2, 0.0, 9.7]);
        let s = o.state(&dt_sim::BALANCE_POSE);
        assert_eq!(&s[..8], &dt_sim::BALANCE_POSE);
        assert_eq!(&s[14..], &[0.2, 0.0, 9.7]);
    }

    #[test]
    fn mpu_acceleration_gets_gravity_back() {
        let mut o = ImuObserver::new();
        o.update(0.0, &line([0.0, 0.0, 0.0], Sensor::Mpu, [0.5, 0.0, 0.0]));
        let a = o.reading().acceleration;
        assert!(
            (a[0] - 0.5).abs() < 1e-6 && (a[2] - G).abs() < 1e-6,
            "{a:?}"
        );
        // Nose down 90° (pitch +90 about +y): gravity's reaction points along −x... of the body.
        o.update(1.0, &line([0.0, 90.0, 0.0], Sensor::Mpu, [0.0; 3]));
        let a = o.reading().acceleration;
        assert!((a[0] + G).abs() < 1e-4 && a[2].abs() < 1e-4, "{a:?}");
    }
}

#[cfg(test)]
mod estimate {
    use super::*;

    #[test]
    fn stance_legs_sweeping_back_read_as_walking_forward() {
        let mut o = ImuObserver::new();
        let mut q = dt_sim::BALANCE_POSE;
        o.start(&q);
        for _ in 0..25 {
            for s in &mut q[..4] {
                *s += 0.01;
            }
            o.advance(&q);
        }
        let v = o.reading().linear_velocity;
        assert!(v[0] > 0.02, "{v:?}");
        assert_eq!(o.state(&q)[8], v[0]);
    }
}
