//! The host's control loop on a robot ([`Driver`]): at 50 Hz, the state from the firmware's
//! IMU lines and the commanded joints, the policy's action ([`Pilot`]) clamped to the
//! firmware's limits and to a largest step, sent as one frame; missed periods hold the last
//! frame; at the end, on a stop or a fault, the robot is sent to rest.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use dt_runtime::{Action, ImuReading, State};

use crate::joints::{action_to_degrees, balance_pose, clamp_frame, to_radians, OPENCAT_INDEX};
use crate::observe::ImuObserver;
use crate::protocol::Command;
use crate::{BittleError, Robot};

/// The control period (s): 50 Hz, the simulator's.
pub const CONTROL_DT: f32 = 0.02;

/// How a drive runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriverConfig {
    /// Seconds to drive. Default 10.
    pub seconds: f64,
    /// Largest change of any joint per frame (degrees). Default 30: the firmware itself moves
    /// at most 2° per 8 ms toward a frame; 30 lets a trot through and stops a wild jump.
    pub max_step: u16,
    /// How long the balance posture settles, the IMU lines arriving, before the first
    /// frame. Default 500 ms.
    pub settle: Duration,
}

impl Default for DriverConfig {
    fn default() -> Self {
        DriverConfig {
            seconds: 10.0,
            max_step: 30,
            settle: Duration::from_millis(500),
        }
    }
}

/// What chooses the actions of a drive (a learned policy, a gait), and scores them.
pub trait Pilot {
    /// Its name in errors (the policy's file).
    fn name(&self) -> &str;
    /// A drive starts from `state` (the balance pose, standing still).
    fn start(&mut self, state: &State);
    /// The action (radians, our joint order) for the newest state, `state`: it replaces the
    /// state the last [`Pilot::record`] gave, now that the IMU has been read again.
    fn act(&mut self, state: &State) -> Result<Action, String>;
    /// The reward of commanding `action` after `previous`, the IMU reading `reading`, the
    /// yaw turned since the drive began `turned` (rad, wrapped to ±π).
    fn reward(&self, reading: &ImuReading, action: &Action, previous: &Action, turned: f32) -> f32;
    /// A period ended with `action` commanded (or held) and `reward` earned; the next one
    /// starts from `next`.
    fn record(&mut self, action: &Action, reward: f32, next: &State);
}

/// One period of a drive, as a log or a live view shows it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveStep {
    /// Control period from 0.
    pub step: usize,
    /// The state the action was chosen in.
    pub state: State,
    /// The joints commanded (radians, after clamping; a held period repeats the last).
    pub action: Action,
    /// The reward as estimated from what the firmware reports.
    pub reward: f32,
    /// The IMU's newest yaw, pitch and roll (degrees).
    pub ypr: [f32; 3],
}

/// What a drive did.
#[derive(Debug, Clone, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct DriveSummary {
    /// The robot's model and firmware version (as it answered [`Robot::connect`]).
    pub robot: String,
    /// Seconds driven.
    pub seconds: f64,
    /// Control periods in that time.
    pub periods: usize,
    /// Frames sent (`I` and `i` alternating).
    pub frames: usize,
    /// Frames whose echo came.
    pub answered: usize,
    /// Frames whose echo was lost in line noise (the firmware answered a later one first) or
    /// did not come in time.
    pub lost_echoes: usize,
    /// Echoes of frames already given up on (they acknowledged nothing).
    pub late_echoes: usize,
    /// Lines from the robot that did not decode (line noise), dropped and counted.
    pub bad_lines: usize,
    /// Lines dropped because the host fell behind reading them.
    pub dropped_lines: usize,
    /// Periods that held the previous frame because the last answer came late.
    pub held: usize,
    /// Frames clamped to the limits or to the largest step.
    pub clamped: usize,
    /// Median time to the firmware's echo (ms).
    pub answer_ms_median: f64,
    /// Largest time to an echo (ms).
    pub answer_ms_max: f64,
    /// IMU lines received.
    pub imu_lines: usize,
    /// The reward summed, as estimated from what the firmware reports (the velocity is the
    /// on-board estimator's, run on the host).
    pub estimated_return: f64,
    /// How it ended: `done`, `ctrl-c` (stopped), or the fault.
    pub ended: String,
}

/// Why a drive stopped early.
#[derive(Debug, thiserror::Error)]
pub enum DriveError {
    /// The link failed (the robot stopped answering, line noise, a refused command).
    #[error(transparent)]
    Link(#[from] BittleError),
    /// The policy failed.
    #[error("{policy}: {message}")]
    Policy {
        /// [`Pilot::name`].
        policy: String,
        /// What it said.
        message: String,
    },
    /// The policy gave a non-finite joint target.
    #[error("{policy}: the policy's action {index} is {value}")]
    NonFinite {
        /// [`Pilot::name`].
        policy: String,
        /// The joint.
        index: usize,
        /// Its value.
        value: f32,
    },
    /// A step could not be written out (the caller's `on_step`: a log, a live view); its
    /// error as it is.
    #[error(transparent)]
    Output(StepError),
}

/// What a caller's `on_step` may fail with.
pub type StepError = Box<dyn std::error::Error + Send + Sync>;

/// How a drive ended: its summary, why it stopped early if it did, and whether the robot
/// acknowledged the rest.
#[derive(Debug)]
pub struct DriveOutcome {
    /// What the drive did.
    pub summary: DriveSummary,
    /// Why it stopped early (`Ok`: it ran its time or was stopped).
    pub result: Result<(), DriveError>,
    /// After a clean end, whether the robot acknowledged streaming off and rest (after a
    /// fault the rest is only sent: the robot may not answer).
    pub rest: Result<(), BittleError>,
    /// Whether `stop` ended it.
    pub stopped: bool,
}

/// How long a frame's echo may take before it counts as lost in line noise: the firmware
/// answers after interpolating the move, 8 ms per 2° of the largest change (at most
/// `max_step`), plus the link's round trip with room to spare; never past `timeout`.
pub fn lost_after(max_step: u16, timeout: Duration) -> Duration {
    let interpolation = crate::firmware::FRAME_MS * u64::from(max_step.div_ceil(2));
    Duration::from_millis(interpolation + 100).min(timeout)
}

/// The control loop: [`Driver::run`] drives a connected [`Robot`].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Driver {
    /// How it drives.
    pub config: DriverConfig,
}

/// A drive in progress: what was sent and seen.
struct Loop<'a> {
    robot: &'a mut Robot,
    pilot: &'a mut dyn Pilot,
    on_step: &'a mut dyn FnMut(&DriveStep) -> Result<(), StepError>,
    summary: DriveSummary,
    answers: Vec<f64>,
    observer: ImuObserver,
    /// Periods recorded, and the state the next one starts from.
    steps: usize,
    state: State,
    /// The frame last sent (degrees) and the same in radians.
    degrees: [i16; 8],
    held: Action,
    last_ypr: [f32; 3],
    /// The IMU's yaw when driving began (degrees).
    start_yaw: f32,
    start: Instant,
}

impl Driver {
    /// Drives `robot` (connected, [`Robot::connect`]) with `pilot` for the configured time or
    /// until `stop` is set, `on_step` seeing every period; then sends it to rest.
    pub fn run(
        &self,
        robot: &mut Robot,
        pilot: &mut dyn Pilot,
        stop: &AtomicBool,
        on_step: &mut dyn FnMut(&DriveStep) -> Result<(), StepError>,
    ) -> DriveOutcome {
        let summary = DriveSummary {
            robot: robot
                .identity()
                .map(|id| format!("{} {}", id.model, id.version))
                .unwrap_or_default(),
            ..DriveSummary::default()
        };
        let mut l = Loop {
            robot,
            pilot,
            on_step,
            summary,
            answers: Vec::new(),
            observer: ImuObserver::new(),
            steps: 0,
            state: [0.0; dt_runtime::STATE_DIM],
            degrees: action_to_degrees(&balance_pose()),
            held: balance_pose(),
            last_ypr: [0.0; 3],
            start_yaw: 0.0,
            start: Instant::now(),
        };
        let result = l.drive(&self.config, stop);
        l.finish();
        // Whatever happened: rest. After a fault the robot may not answer, so `d` is only
        // sent; otherwise streaming stops and the rest is acknowledged.
        let rest = match &result {
            Err(_) => l.robot.send(&Command::Rest),
            Ok(()) => l
                .robot
                .command(&Command::Gyro("p".into()))
                .and_then(|_| l.robot.command(&Command::Rest))
                .map(|_| ()),
        };
        let stopped = stop.load(Ordering::Relaxed);
        l.summary.ended = match (&result, stopped) {
            (Err(e), _) => format!("fault: {e}"),
            (Ok(()), true) => "ctrl-c".into(),
            (Ok(()), false) => "done".into(),
        };
        DriveOutcome {
            summary: l.summary,
            result,
            rest,
            stopped,
        }
    }
}

impl Loop<'_> {
    /// Balance, stream the IMU, settle, then one frame a period until the time is up.
    fn drive(&mut self, config: &DriverConfig, stop: &AtomicBool) -> Result<(), DriveError> {
        self.robot.command(&Command::Gyro("b".into()))?;
        self.robot.command(&Command::Skill("balance".into()))?;
        self.robot.command(&Command::Gyro("P".into()))?;
        let settle = Instant::now();
        while settle.elapsed() < config.settle && !stop.load(Ordering::Relaxed) {
            self.robot.poll()?;
            std::thread::sleep(Duration::from_millis(10));
        }
        self.start = Instant::now();
        self.feed()?;
        self.observer.start(&balance_pose());
        self.start_yaw = self.last_ypr[0];
        self.state = self.observer.state(&balance_pose());
        self.pilot.start(&self.state);
        let lost = lost_after(config.max_step, self.robot.timeout());
        let dt = CONTROL_DT as f64;
        let periods = (config.seconds / dt).round() as usize;
        loop {
            let t = (self.start.elapsed().as_secs_f64() / dt) as usize;
            if stop.load(Ordering::Relaxed) || t >= periods {
                return Ok(());
            }
            self.robot.poll_frames(lost)?;
            self.take_answers();
            self.feed()?;
            // While the last frame's echo is out the firmware is still moving to it: hold.
            if !self.robot.frame_pending() {
                // Periods missed while the last frame was answered held that frame.
                while self.steps < t {
                    self.hold()?;
                }
                self.act(t, config.max_step)?;
            }
            self.summary.periods = self.steps;
            let next = self.start + Duration::from_secs_f64((t + 1) as f64 * dt);
            if let Some(wait) = next.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
        }
    }

    /// The summary's counts once the loop has ended.
    fn finish(&mut self) {
        self.take_answers();
        let faults = self.robot.faults();
        let s = &mut self.summary;
        s.seconds = self.start.elapsed().as_secs_f64();
        s.periods = self.steps;
        s.imu_lines = self.observer.lines();
        s.answered = self.answers.len();
        s.lost_echoes = faults.lost_echoes;
        s.late_echoes = faults.late_echoes;
        s.bad_lines = faults.bad_lines;
        s.dropped_lines = faults.dropped_lines;
        s.answer_ms_max = self.answers.iter().copied().fold(0.0, f64::max);
        s.answer_ms_median = median(&self.answers);
    }

    fn take_answers(&mut self) {
        let answers = self.robot.take_answers();
        self.answers
            .extend(answers.iter().map(|a| a.took.as_secs_f64() * 1e3));
    }

    /// Reads what arrived; IMU lines go to the observer, the newest angles to `last_ypr`.
    fn feed(&mut self) -> Result<(), BittleError> {
        self.robot.poll()?;
        for (at, line) in self.robot.take_imu() {
            let t = at.saturating_duration_since(self.start).as_secs_f64();
            self.observer.update(t, &line);
            self.last_ypr = line.ypr;
        }
        Ok(())
    }

    /// The step's reward as estimated from what the firmware reports, `previous` held before.
    fn reward(&self, action: &Action, previous: &Action) -> f32 {
        let turned = (self.last_ypr[0] - self.start_yaw).to_radians();
        let turned = turned.sin().atan2(turned.cos());
        self.pilot
            .reward(&self.observer.reading(), action, previous, turned)
    }

    /// A period passed holding the last frame (its echo had not come): recorded as such.
    fn hold(&mut self) -> Result<(), DriveError> {
        let (held, state) = (self.held, self.state);
        let r = self.reward(&held, &held);
        self.emit(self.steps, state, held, r)?;
        self.record(held, r);
        self.summary.held += 1;
        Ok(())
    }

    /// Period `t`: the pilot's action for the state now, clamped, sent as one frame.
    fn act(&mut self, t: usize, max_step: u16) -> Result<(), DriveError> {
        let state = self.observer.state(&self.held);
        self.state = state;
        let action = match self.pilot.act(&state) {
            Ok(a) => a,
            Err(message) => {
                return Err(DriveError::Policy {
                    policy: self.pilot.name().to_string(),
                    message,
                })
            }
        };
        if let Some(index) = action.iter().position(|a| !a.is_finite()) {
            return Err(DriveError::NonFinite {
                policy: self.pilot.name().to_string(),
                index,
                value: action[index],
            });
        }
        let (frame, clamped) =
            clamp_frame(&self.degrees, &action_to_degrees(&action), max_step as i16);
        self.summary.clamped += clamped as usize;
        self.robot
            .send_frame((0..8).map(|i| (OPENCAT_INDEX[i], frame[i])).collect())?;
        self.summary.frames += 1;
        self.degrees = frame.map(|x| x as i16);
        let commanded: Action = self.degrees.map(to_radians);
        let r = self.reward(&commanded, &self.held);
        self.emit(t, state, commanded, r)?;
        self.record(commanded, r);
        Ok(())
    }

    fn emit(
        &mut self,
        step: usize,
        state: State,
        action: Action,
        reward: f32,
    ) -> Result<(), DriveError> {
        self.summary.estimated_return += reward as f64;
        (self.on_step)(&DriveStep {
            step,
            state,
            action,
            reward,
            ypr: self.last_ypr,
        })
        .map_err(DriveError::Output)
    }

    fn record(&mut self, action: Action, reward: f32) {
        self.steps += 1;
        self.observer.advance(&action);
        self.state = self.observer.state(&action);
        self.pilot.record(&action, reward, &self.state);
        self.held = action;
    }
}

/// The median of `v` (0 for none).
fn median(v: &[f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    // dt-sim's `quantile(…, 0.5)`: linear between the two middle values.
    let pos = 0.5 * (s.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    s[lo] + (s[hi] - s[lo]) * (pos - lo as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn medians_of_odd_even_and_none() {
        assert_eq!(median(&[]), 0.0);
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), 2.5);
    }

    #[test]
    fn an_echo_is_lost_after_the_interpolation_and_a_round_trip() {
        assert_eq!(
            lost_after(30, Duration::from_secs(1)),
            Duration::from_millis(8 * 15 + 100)
        );
        assert_eq!(
            lost_after(90, Duration::from_millis(200)),
            Duration::from_millis(200)
        );
    }
}
