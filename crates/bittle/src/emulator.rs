//! The firmware in front of the simulator ([`Emulator`]), served in real time on a link's
//! robot end ([`serve`]: a pseudo-terminal, [`crate::PtyLink`], or an in-process
//! [`crate::memory_link`]).

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use dt_sim::{Action, Env, ImuReading};

use crate::firmware::{Event, Firmware, FirmwareConfig};
use crate::link::Endpoint;
use crate::protocol::{token, ImuLine, Sensor};
use crate::BittleError;

/// One drive of the emulated robot: from the first joint frame to the next rest (`d`), or to
/// the end of the emulation.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct RunSummary {
    /// Simulated seconds.
    pub seconds: f64,
    /// Control periods (50 Hz) the return was summed over.
    pub control_steps: usize,
    /// The paper's reward summed over those periods, from the exact IMU (the same reward an
    /// in-process episode of a deterministic environment earns).
    pub episode_return: f64,
    /// Body displacement along the heading it started with (m).
    pub forward_displacement: f64,
    /// That over `seconds` (m/s).
    pub forward_speed: f64,
    /// The body fell (tilt or height past the environment's thresholds) at some point.
    pub fell: bool,
    /// Joint frames (`I`, `i`, `L`) the firmware acted on.
    pub frames: usize,
}

/// What happened in the emulated robot.
#[derive(Debug, Clone, PartialEq)]
pub enum EmulatorEvent {
    /// The firmware did something.
    Firmware(Event),
    /// A drive ended with a rest: what the robot did in it.
    DriveEnded(RunSummary),
}

#[derive(Debug, Clone)]
struct Run {
    start_ms: f64,
    start: [f32; 3],
    heading: f64,
    next_tick_ms: f64,
    previous: Action,
    summary: RunSummary,
}

/// The emulated robot: OpenCat's firmware ([`Firmware`]) moving the simulator's servos on the
/// firmware's own clock (1 ms loop passes; the physics at the environment's step).
pub struct Emulator {
    firmware: Firmware,
    env: Env,
    sensor: Sensor,
    now_ms: u64,
    sim_ms: f64,
    run: Option<Run>,
    finished: Vec<RunSummary>,
}

impl std::fmt::Debug for Emulator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Emulator")
            .field("now_ms", &self.now_ms)
            .field("commands", &self.firmware.commands())
            .finish_non_exhaustive()
    }
}

/// Yaw, pitch, roll (degrees, right-handed about body z, y, x) of an `[x, y, z, w]` quaternion.
pub fn yaw_pitch_roll(q: [f32; 4]) -> [f32; 3] {
    let (roll, pitch) = dt_sim::roll_pitch(q);
    let yaw = dt_sim::yaw(q);
    [yaw, pitch, roll].map(|a| a.to_degrees() as f32)
}

/// The line `sensor` prints for the ground truth `info`.
fn imu_line(sensor: Sensor, info: &dt_sim::StepInfo) -> ImuLine {
    ImuLine {
        sensor,
        acceleration: Some(info.imu_truth.acceleration),
        ypr: yaw_pitch_roll(info.base_orientation),
    }
}

impl Emulator {
    /// Boots `firmware` on a robot standing in `env` (reset with `seed`), in the rest posture
    /// as the firmware leaves it.
    pub fn new(mut env: Env, firmware: FirmwareConfig, seed: u64) -> Result<Emulator, BittleError> {
        env.reset(seed);
        let firmware = Firmware::boot(firmware);
        let mut e = Emulator {
            firmware,
            env,
            sensor: Sensor::Icm,
            now_ms: 0,
            sim_ms: 0.0,
            run: None,
            finished: Vec::new(),
        };
        // Settle into the rest posture the firmware booted in.
        let rest = e.firmware.leg_targets(0);
        for _ in 0..100 {
            e.env.drive_servos(&rest, 1)?;
        }
        Ok(e)
    }

    /// The simulated robot's ground truth.
    pub fn env(&self) -> &Env {
        &self.env
    }

    /// The firmware.
    pub fn firmware(&self) -> &Firmware {
        &self.firmware
    }

    /// Milliseconds emulated.
    pub fn now_ms(&self) -> u64 {
        self.now_ms
    }

    /// Bytes from the host.
    pub fn receive(&mut self, bytes: &[u8]) {
        self.firmware.receive(bytes);
    }

    /// Bytes for the host.
    pub fn take_output(&mut self) -> Vec<u8> {
        self.firmware.take_output()
    }

    /// Drives that ended with a rest.
    pub fn finished(&self) -> &[RunSummary] {
        &self.finished
    }

    /// The drive in progress, if any.
    pub fn current(&self) -> Option<RunSummary> {
        self.run.as_ref().map(|r| r.summary)
    }

    /// What the IMU prints now.
    pub fn imu_line(&self) -> ImuLine {
        imu_line(self.sensor, self.env.info())
    }

    /// Emulates up to `t_ms`; returns what the firmware did meanwhile, and the drives that
    /// ended.
    pub fn advance_to(&mut self, t_ms: u64) -> Result<Vec<EmulatorEvent>, BittleError> {
        let dt_ms = self.env.config().physics.dt as f64 * 1000.0;
        let control_ms = self.env.config().control_dt() as f64 * 1000.0;
        let mut events = Vec::new();
        while self.now_ms < t_ms {
            self.now_ms += 1;
            let now = self.now_ms;
            let (firmware, sensor, info) = (&mut self.firmware, self.sensor, self.env.info());
            firmware.tick(now, || imu_line(sensor, info));
            for e in self.firmware.take_events() {
                let ended = self.note(&e, now);
                events.push(EmulatorEvent::Firmware(e));
                events.extend(ended.map(EmulatorEvent::DriveEnded));
            }
            while self.sim_ms + dt_ms <= now as f64 + 1e-9 {
                let targets = self.firmware.leg_targets(self.sim_ms as u64);
                self.env.drive_servos(&targets, 1)?;
                self.sim_ms += dt_ms;
                self.account(control_ms);
            }
        }
        Ok(events)
    }

    /// Starts or ends a drive on `e`; returns the drive it ended.
    fn note(&mut self, e: &Event, now: u64) -> Option<RunSummary> {
        let Event::Command { token: t, .. } = *e else {
            return None;
        };
        let frame = matches!(
            t,
            token::INDEXED_BIN | token::INDEXED_ASC | token::LISTED_BIN
        );
        if frame && self.run.is_none() {
            let info = self.env.info();
            self.run = Some(Run {
                start_ms: now as f64,
                start: info.base_position,
                heading: dt_sim::yaw(info.base_orientation),
                next_tick_ms: now as f64,
                previous: self.firmware.leg_targets(now),
                summary: RunSummary::default(),
            });
        }
        if let Some(run) = &mut self.run {
            if frame {
                run.summary.frames += 1;
            }
        }
        if t == token::REST {
            if let Some(run) = self.run.take() {
                self.finished.push(run.summary);
                return Some(run.summary);
            }
        }
        None
    }

    /// Sums the reward over each control period of a drive.
    fn account(&mut self, control_ms: f64) {
        let Some(run) = &mut self.run else { return };
        let info = self.env.info();
        run.summary.fell |= info.fell;
        if self.sim_ms + 1e-9 < run.next_tick_ms + control_ms {
            return;
        }
        run.next_tick_ms += control_ms;
        let action = self.firmware.leg_targets(self.sim_ms as u64);
        let reading: ImuReading = info.imu_truth;
        // The yaw turned since the drive began, wrapped to ±π (the forward reward's heading).
        let turned = dt_sim::yaw(info.base_orientation) - run.heading;
        let turned = turned.sin().atan2(turned.cos()) as f32;
        let r = self
            .env
            .config()
            .reward
            .reward(&reading, &action, &run.previous, turned);
        run.previous = action;
        let s = &mut run.summary;
        s.control_steps += 1;
        s.episode_return += r as f64;
        s.seconds = (self.sim_ms - run.start_ms) / 1000.0;
        let p = info.base_position;
        let (dx, dy) = ((p[0] - run.start[0]) as f64, (p[1] - run.start[1]) as f64);
        s.forward_displacement = dx * run.heading.cos() + dy * run.heading.sin();
        s.forward_speed = if s.seconds > 0.0 {
            s.forward_displacement / s.seconds
        } else {
            0.0
        };
    }
}

/// How [`serve`] ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ServeUntil {
    /// Until `stop` is set.
    Stopped,
    /// Until the first drive ends with a rest and the host has then sent nothing for
    /// [`REST_LINGER`] (or `stop`): a host whose rest echo was lost in line noise sends the
    /// rest again, and is answered.
    FirstRest,
}

/// How long [`ServeUntil::FirstRest`] goes on serving a silent host after the rest: two of
/// `Robot::command`'s resend intervals at the longest timeout `drive` takes (1 s).
pub const REST_LINGER: Duration = Duration::from_millis(1000);

/// For testing drivers: random bytes put on the line from the robot, as a noisy cable or a
/// loose connector does. Seeded, so a test sees the same noise every run.
#[derive(Debug, Clone)]
pub struct LineNoise {
    /// Probability of a random byte before each byte the firmware prints (0: none).
    pub rate: f32,
    state: u64,
}

impl LineNoise {
    /// No noise.
    pub fn none() -> LineNoise {
        LineNoise::new(0.0, 0)
    }

    /// A random byte before each printed byte with probability `rate`, from `seed`.
    pub fn new(rate: f32, seed: u64) -> LineNoise {
        LineNoise {
            rate,
            state: seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1,
        }
    }

    fn next(&mut self) -> u64 {
        // xorshift64*
        self.state ^= self.state >> 12;
        self.state ^= self.state << 25;
        self.state ^= self.state >> 27;
        self.state.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }

    /// `bytes` as they arrive at the host.
    pub fn apply(&mut self, bytes: &[u8]) -> Vec<u8> {
        if self.rate <= 0.0 {
            return bytes.to_vec();
        }
        let threshold = (self.rate.min(1.0) as f64 * u32::MAX as f64) as u64;
        let mut out = Vec::with_capacity(bytes.len() + bytes.len() / 16 + 1);
        for &b in bytes {
            let r = self.next();
            if (r >> 32) < threshold {
                out.push(r as u8);
            }
            out.push(b);
        }
        out
    }
}

/// Runs `emulator` in real time behind `link` until `until`; `on_event` sees every firmware
/// event with the emulated time; what it prints passes through `noise`. Output that the
/// terminal cannot take is kept (up to 64 KiB, then dropped as a UART would).
pub fn serve(
    emulator: &mut Emulator,
    link: &mut dyn Endpoint,
    until: ServeUntil,
    noise: &mut LineNoise,
    stop: &AtomicBool,
    on_event: &mut dyn FnMut(u64, &EmulatorEvent),
) -> Result<(), BittleError> {
    let start = Instant::now();
    let base = emulator.now_ms();
    let mut pending_out: Vec<u8> = Vec::new();
    let mut buf = [0u8; 4096];
    let path = std::path::PathBuf::from(link.name());
    let io = |e: std::io::Error| BittleError::Link {
        path: path.clone(),
        what: e.to_string(),
    };
    let mut heard = Instant::now();
    while !stop.load(Ordering::Relaxed) {
        loop {
            let n = link.read_available(&mut buf).map_err(io)?;
            if n == 0 {
                break;
            }
            heard = Instant::now();
            emulator.receive(&buf[..n]);
        }
        let now = base + start.elapsed().as_millis() as u64;
        for e in emulator.advance_to(now)? {
            on_event(emulator.now_ms(), &e);
        }
        pending_out.extend(noise.apply(&emulator.take_output()));
        if !pending_out.is_empty() {
            let n = link.write_some(&pending_out).map_err(io)?;
            pending_out.drain(..n);
            if pending_out.len() > 64 << 10 {
                let excess = pending_out.len() - (64 << 10);
                pending_out.drain(..excess);
            }
        }
        if until == ServeUntil::FirstRest
            && !emulator.finished().is_empty()
            && !emulator.firmware().busy()
            && pending_out.is_empty()
            && heard.elapsed() >= REST_LINGER
        {
            break;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::Command;
    use dt_sim::{EnvConfig, ServoConfig, Trot};

    fn emulator() -> Emulator {
        let config = EnvConfig {
            servo: ServoConfig::realistic(),
            ..EnvConfig::deterministic()
        };
        Emulator::new(Env::bittle(config).unwrap(), FirmwareConfig::default(), 0).unwrap()
    }

    /// [`emulator`] with gyro balancing off and the robot in the balance posture at 1 s.
    fn balanced() -> Emulator {
        let mut e = emulator();
        // One command at a time: the firmware reads everything waiting into one command.
        e.receive(b"gb\n");
        e.advance_to(20).unwrap();
        e.receive(b"kbalance\n");
        e.advance_to(1000).unwrap();
        e
    }

    #[test]
    fn line_noise_inserts_bytes_at_its_rate_and_keeps_every_original() {
        let text = vec![b'a'; 100_000];
        let noisy = LineNoise::new(0.01, 7).apply(&text);
        let extra = noisy.len() - text.len();
        assert!((800..1200).contains(&extra), "{extra}");
        assert!(noisy.iter().filter(|&&b| b == b'a').count() >= text.len());
        assert_eq!(noisy, LineNoise::new(0.01, 7).apply(&text));
        assert_eq!(LineNoise::none().apply(b"ok"), b"ok");
    }

    #[test]
    fn balance_then_rest_is_one_drive_standing_still() {
        let mut e = balanced();
        let z = e.env().info().base_position[2];
        assert!((0.075..0.09).contains(&z), "standing at {z}");
        e.receive(&Command::Indexed(vec![(8, 30)]).encode().unwrap());
        e.advance_to(2000).unwrap();
        e.receive(b"d\n");
        e.advance_to(2500).unwrap();
        let runs = e.finished();
        assert_eq!(runs.len(), 1);
        assert!(runs[0].forward_displacement.abs() < 0.02, "{:?}", runs[0]);
        assert!(!runs[0].fell);
        assert_eq!(runs[0].frames, 1);
    }

    #[test]
    fn trot_frames_walk_the_robot_forward() {
        let mut e = balanced();
        let trot = Trot::default();
        let mut t = 1000;
        // Frames as a driver sends them: the next one when the echo is back.
        let mut k = 0;
        while t < 5000 {
            let a = crate::joints::action_to_degrees(&trot.at(k as f32 * 0.02));
            let pairs = (0..8).map(|i| (8 + i as u8, a[i] as i8)).collect();
            e.receive(&Command::Indexed(pairs).encode().unwrap());
            let mut got = false;
            while !got {
                t += 1;
                e.advance_to(t).unwrap();
                got = String::from_utf8_lossy(&e.take_output()).contains('I');
            }
            k = (t - 1000) / 20;
        }
        let run = e.current().unwrap();
        assert!(run.forward_displacement > 0.1, "{run:?}");
        assert!(run.episode_return > 0.0);
    }
}
