//! The firmware side of the protocol: what OpenCatEsp32 does with each command and when, on a
//! clock in milliseconds, without any physics. [`crate::Emulator`] puts it in front of the
//! simulator.
//!
//! Modelled from the firmware's source (OpenCatEsp32, `src/reaction.h`, `src/motion.h`):
//! - One command at a time: while a move runs, new bytes wait in the UART buffer.
//! - `I`/`i`/`L` moves and postures go through `transform`: `steps = round(maxDiff / 2)`
//!   (`transformSpeed` 2), then `steps + 1` frames of cosine interpolation, 8 ms apart
//!   (`delay(DOF / 2)`); the token is echoed when the move is done. So a frame whose largest
//!   change is 2° is answered after ~16 ms, 6° after ~32 ms.
//! - Every angle is clamped to `angleLimit` (`calibratedPWM`); an `I` joint index outside
//!   0–15 is ignored; an odd `I` payload's last angle is the `~` that ends it (126, clamped).
//! - Postures (`kbalance`, `kup`, `krest`, `kcalib`, `kzero`) get the firmware's random
//!   "protective shift" of −3…+2° on every joint (not `calib`).
//! - `d`: balancing off (prints `g`), the rest posture, then the servos are shut off.
//! - After `d` (or `c`, `F`), the next command other than `c` turns gyro balancing back on and
//!   prints `G`: a driver must send `gb` after the robot has rested.
//! - `g`: `b`/`B` balancing off/on, `p`/`P` print the IMU once/stream, `F`/`f` fine/coarse
//!   (echo `G`/`g`); `g` alone toggles balancing and echoes `G` or `g`.
//! - `j`: `=`, the index line, the angle line, then `j`. `?`: model, version, `?`.
//! - A command longer than `BUFF_LEN` bytes overflows: the firmware prints the token, drops
//!   the command and runs the `up` posture. An unknown token prints `Undefined token!` and the
//!   argument.
//!
//! Not modelled: gyro balancing's own corrections to joint targets (the emulator records that
//! balancing is on and reports it), gaits stored on the board (`kwkF`: acknowledged, no
//! motion), and the servos going limp after `d` (the emulator's servos hold the rest posture).

use crate::joints::{BALANCE_DEG, FIRMWARE_LIMITS, OPENCAT_INDEX, REST_DEG};
use crate::protocol::{joint_table_lines, token, CommandReader, ImuLine, Received, DOF};

/// Milliseconds between interpolation frames of a move (`delay((DOF - offset) / 2)`).
pub const FRAME_MS: u64 = 8;
/// Degrees per interpolation frame (`transformSpeed`).
pub const DEGREES_PER_FRAME: f32 = 2.0;

/// What the emulated firmware says about itself.
#[derive(Debug, Clone, PartialEq)]
pub struct FirmwareConfig {
    /// `MODEL` (printed by `?`).
    pub model: String,
    /// `SoftwareVersion` (printed by `?`).
    pub version: String,
    /// Lines per second of a streamed IMU (`gP`).
    pub imu_rate_hz: f32,
    /// Seed of the postures' protective shift.
    pub seed: u64,
    /// For testing drivers: after this many commands the firmware stops answering (a cable
    /// pulled, a brown-out). `None`: never.
    pub silent_after: Option<usize>,
    /// For testing drivers: after this many commands, one line of line noise (bytes that are
    /// not text) before the next answer, like a loose connector. `None`: never.
    pub garble_after: Option<usize>,
}

impl Default for FirmwareConfig {
    fn default() -> Self {
        Self {
            model: "Bittle X".into(),
            version: "B01_tinydt_emulator".into(),
            imu_rate_hz: DEFAULT_IMU_RATE_HZ,
            seed: 0,
            silent_after: None,
            garble_after: None,
        }
    }
}

/// A streamed IMU's default rate: 5 Hz, the slowest a stock firmware streams at (the
/// project's notes from Petoi's firmware: `print6Axis` at most every 200 ms). The
/// OpenCatEsp32 snapshot read for this crate (commit 9cac32e) prints on every loop pass after
/// a fresh read (the IMU task reads every 6 ms) and a later one at most every 50 ms, so a real
/// robot may stream faster; `--imu-rate` sets it.
pub const DEFAULT_IMU_RATE_HZ: f32 = 5.0;

/// Something the firmware did that a log should show.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// A command was read.
    Command {
        /// Its token.
        token: u8,
        /// Its payload length.
        len: usize,
    },
    /// A command was dropped for overflowing the buffer.
    Overflow(u8),
    /// A token the firmware does not know.
    Undefined(u8),
    /// A known command the emulator does not model (acknowledged only).
    NotEmulated(String),
    /// Joint angles were clamped to the firmware's limits.
    Clamped,
    /// The firmware went silent (`silent_after`).
    WentSilent,
}

#[derive(Debug, Clone)]
struct Move {
    start_ms: u64,
    from: [f32; DOF],
    to: [f32; DOF],
    steps: u32,
    /// Printed when the move ends.
    then: Vec<u8>,
    servos_off_after: bool,
}

impl Move {
    fn end_ms(&self) -> u64 {
        self.start_ms + (self.steps as u64 + 1) * FRAME_MS
    }

    /// The servo targets at `now_ms`: frame `s` of `transform`'s cosine interpolation.
    fn at(&self, now_ms: u64) -> [f32; DOF] {
        let s = ((now_ms.saturating_sub(self.start_ms)) / FRAME_MS).min(self.steps as u64) as f32;
        let n = self.steps as f32;
        std::array::from_fn(|i| {
            if self.steps == 0 {
                self.to[i]
            } else {
                let w = (1.0 + (std::f32::consts::PI * s / n).cos()) / 2.0;
                self.to[i] + w * (self.from[i] - self.to[i])
            }
        })
    }
}

/// The emulated firmware.
#[derive(Debug, Clone)]
pub struct Firmware {
    config: FirmwareConfig,
    reader: CommandReader,
    /// `currentAng`: the last commanded angles (integers, as the firmware stores them).
    current: [f32; DOF],
    moving: Option<Move>,
    gyro_balance: bool,
    stream_imu: bool,
    print_imu_once: bool,
    servos_on: bool,
    last_token: u8,
    commands: usize,
    silent: bool,
    next_imu_ms: u64,
    rng: u64,
    output: Vec<u8>,
    events: Vec<Event>,
}

impl Firmware {
    /// The firmware just booted: it printed its banner, rested (the boot task queue's `d`) and
    /// waits for commands. Servos hold the rest posture.
    pub fn boot(config: FirmwareConfig) -> Firmware {
        let mut f = Firmware {
            rng: config.seed ^ 0x9e37_79b9_7f4a_7c15,
            config,
            reader: CommandReader::new(),
            current: REST_DEG.map(|d| d as f32),
            moving: None,
            gyro_balance: false,
            stream_imu: false,
            print_imu_once: false,
            servos_on: true,
            last_token: token::REST,
            commands: 0,
            silent: false,
            next_imu_ms: 0,
            output: Vec::new(),
            events: Vec::new(),
        };
        let banner = format!(
            "\r\n* Start *\r\n{}\r\n{}\r\nReady!\r\ng\r\nd\r\n",
            f.config.model, f.config.version
        );
        f.print(&banner);
        f
    }

    fn print(&mut self, s: &str) {
        if !self.silent {
            self.output.extend_from_slice(s.as_bytes());
        }
    }

    fn println(&mut self, s: &str) {
        self.print(s);
        self.print("\r\n");
    }

    /// Bytes that arrived on the serial port.
    pub fn receive(&mut self, bytes: &[u8]) {
        self.reader.push(bytes);
    }

    /// What the firmware printed since the last call.
    pub fn take_output(&mut self) -> Vec<u8> {
        std::mem::take(&mut self.output)
    }

    /// What happened since the last call.
    pub fn take_events(&mut self) -> Vec<Event> {
        std::mem::take(&mut self.events)
    }

    /// The commanded angles of all 16 joints now (degrees): mid-move, the interpolation frame.
    pub fn servo_targets(&self, now_ms: u64) -> [f32; DOF] {
        match &self.moving {
            Some(m) => m.at(now_ms),
            None => self.current,
        }
    }

    /// The leg joints' targets now, in our order and radians.
    pub fn leg_targets(&self, now_ms: u64) -> crate::joints::Action {
        let all = self.servo_targets(now_ms);
        OPENCAT_INDEX.map(|i| all[i as usize].to_radians())
    }

    /// Gyro balancing is on (the real firmware would then add its own corrections).
    pub fn gyro_balance(&self) -> bool {
        self.gyro_balance
    }

    /// The servos are powered (off after `d` finishes).
    pub fn servos_on(&self) -> bool {
        self.servos_on
    }

    /// The firmware has stopped answering (`silent_after`).
    pub fn silent(&self) -> bool {
        self.silent
    }

    /// A move is running or a command is waiting to be read.
    pub fn busy(&self) -> bool {
        self.moving.is_some() || self.reader.pending() > 0
    }

    /// Commands read so far.
    pub fn commands(&self) -> usize {
        self.commands
    }

    /// One pass of the firmware's loop at `now_ms`, with `imu` the IMU's current reading for a
    /// print: finishes a move that is done, else reads and runs the next command, and prints
    /// the IMU (read only then, from `imu`) when streaming is due.
    pub fn tick(&mut self, now_ms: u64, imu: impl FnOnce() -> ImuLine) {
        if let Some(m) = &self.moving {
            if now_ms >= m.end_ms() {
                let m = self.moving.take().expect("checked above");
                self.current = m.to;
                if m.servos_off_after {
                    self.servos_on = false;
                }
                let then = String::from_utf8_lossy(&m.then).into_owned();
                self.print(&then);
            }
        }
        if self.moving.is_none() {
            if let Some(cmd) = self.reader.poll(now_ms) {
                self.run(cmd, now_ms);
            }
        }
        let due = self.stream_imu && now_ms >= self.next_imu_ms;
        if self.print_imu_once || due {
            self.print_imu_once = false;
            if due {
                let period = (1000.0 / self.config.imu_rate_hz.max(0.1)) as u64;
                self.next_imu_ms = now_ms + period.max(1);
            }
            self.print(&imu().to_firmware_line());
        }
    }

    fn random(&mut self) -> u32 {
        // xorshift64*: the protective shift only needs to look like `esp_random()`.
        self.rng ^= self.rng >> 12;
        self.rng ^= self.rng << 25;
        self.rng ^= self.rng >> 27;
        (self.rng.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 32) as u32
    }

    fn clamp(&mut self, target: &mut [f32; DOF]) {
        let mut clamped = false;
        for (i, t) in target.iter_mut().enumerate() {
            let [lo, hi] = FIRMWARE_LIMITS[i];
            let c = t.clamp(lo as f32, hi as f32);
            clamped |= c != *t;
            *t = c;
        }
        if clamped {
            self.events.push(Event::Clamped);
        }
    }

    /// `transform(target, 1, transformSpeed)`: a move from the current angles.
    fn start_move(&mut self, mut target: [f32; DOF], now_ms: u64, then: &str, servos_off: bool) {
        self.clamp(&mut target);
        // calibratedPWM stores `currentAng[i] = angle` into an int: the end frame truncates.
        let to = target.map(|t| t.trunc());
        let max_diff = self
            .current
            .iter()
            .zip(&to)
            .map(|(c, t)| (c - t).abs())
            .fold(0.0f32, f32::max);
        let steps = (max_diff / DEGREES_PER_FRAME).round() as u32;
        self.moving = Some(Move {
            start_ms: now_ms,
            from: self.current,
            to,
            steps,
            then: then.as_bytes().to_vec(),
            servos_off_after: servos_off,
        });
        self.servos_on = true;
    }

    fn posture(&mut self, name: &str) -> Option<[f32; DOF]> {
        let base = match name {
            "balance" | "up" => BALANCE_DEG,
            "rest" => REST_DEG,
            "calib" | "zero" => [0; DOF],
            _ => return None,
        };
        let mut p = base.map(|d| d as f32);
        if name != "calib" {
            // `esp_random() % 60 / 10.0 - 3` stored in an int8: −3 … +2.
            let shift = ((self.random() % 60) as f32 / 10.0 - 3.0).trunc();
            for v in &mut p {
                *v += shift;
            }
        }
        Some(p)
    }

    fn run(&mut self, cmd: Received, now_ms: u64) {
        if self.silent {
            return;
        }
        if let Some(n) = self.config.silent_after {
            if self.commands >= n {
                self.silent = true;
                self.events.push(Event::WentSilent);
                return;
            }
        }
        self.commands += 1;
        if self.config.garble_after == Some(self.commands - 1) {
            self.output.extend_from_slice(b"\xff\x00\xfeICM:\x01\r\n");
        }
        let t = cmd.token;
        self.events.push(Event::Command {
            token: t,
            len: cmd.payload.len(),
        });
        if cmd.overflow {
            self.events.push(Event::Overflow(t));
            self.println(&(t as char).to_string());
            if let Some(up) = self.posture("up") {
                self.start_move(up, now_ms, "k\r\n", false);
            }
            self.last_token = token::SKILL;
            return;
        }
        if matches!(self.last_token, b'c' | token::REST | b'F') && t != b'c' {
            self.gyro_balance = true;
            self.println("G");
        }
        self.dispatch(t, &cmd.payload, now_ms);
        self.last_token = t;
    }

    /// What the firmware does for token `t` with payload `p` (`reaction()`).
    fn dispatch(&mut self, t: u8, p: &[u8], now_ms: u64) {
        let echo = format!("{}\r\n", t as char);
        match t {
            token::INDEXED_BIN | token::INDEXED_ASC => {
                let pairs = indexed_pairs(t, p);
                if pairs.is_empty() {
                    self.print(&echo);
                } else {
                    let mut target = self.current;
                    for (index, angle) in pairs {
                        if (0..DOF as i32).contains(&index) {
                            target[index as usize] = angle;
                        }
                    }
                    self.start_move(target, now_ms, &echo, false);
                }
            }
            token::LISTED_BIN => self.start_move(listed_target(p), now_ms, &echo, false),
            token::REST => self.rest(p, now_ms, &echo),
            token::SKILL => {
                let name = String::from_utf8_lossy(p).into_owned();
                match self.posture(&name) {
                    Some(target) => self.start_move(target, now_ms, &echo, false),
                    None => {
                        self.events
                            .push(Event::NotEmulated(format!("k{name} (a stored skill)")));
                        self.print(&echo);
                    }
                }
            }
            token::GYRO => self.gyro(p, now_ms),
            token::JOINTS => self.joints(p, &echo),
            token::QUERY => {
                let (m, v) = (self.config.model.clone(), self.config.version.clone());
                self.println(&m);
                self.println(&v);
                self.print(&echo);
            }
            _ if KNOWN_TOKENS.contains(&t) => {
                self.events
                    .push(Event::NotEmulated(format!("token {}", t as char)));
                self.print(&echo);
            }
            _ => {
                self.events.push(Event::Undefined(t));
                self.println("Undefined token!");
                let arg = String::from_utf8_lossy(p).into_owned();
                self.println(&arg);
                self.print(&echo);
            }
        }
    }

    /// `d`: balancing off, streaming off, and the rest posture (`d <joint>` is not emulated).
    fn rest(&mut self, p: &[u8], now_ms: u64, echo: &str) {
        self.gyro_balance = false;
        self.println("g");
        if p.is_empty() {
            let rest = REST_DEG.map(|d| d as f32);
            self.stream_imu = false;
            self.start_move(rest, now_ms, echo, true);
        } else {
            self.events
                .push(Event::NotEmulated("d <joint> (one servo off)".into()));
            self.print(echo);
        }
    }

    /// `g…`: the gyro switches (balancing, IMU streaming or one print, fine adjustment).
    fn gyro(&mut self, p: &[u8], now_ms: u64) {
        let mut reply = token::GYRO;
        if p.is_empty() {
            self.gyro_balance = !self.gyro_balance;
            reply = if self.gyro_balance { b'G' } else { b'g' };
        }
        for &c in p {
            match c {
                b'B' | b'b' => self.gyro_balance = c == b'B',
                b'P' | b'p' => {
                    self.stream_imu = c == b'P';
                    self.next_imu_ms = now_ms;
                    self.print_imu_once = c == b'p';
                }
                b'F' | b'f' => reply = if c == b'F' { b'G' } else { b'g' },
                _ => {}
            }
        }
        self.println(&(reply as char).to_string());
    }

    /// `j`: every joint's angle as a table, or one joint's.
    fn joints(&mut self, p: &[u8], echo: &str) {
        self.println("=");
        let angles = self.current.map(|a| a as i16);
        if p.is_empty() {
            self.print(&joint_table_lines(&angles));
        } else {
            let i: usize = String::from_utf8_lossy(p).trim().parse().unwrap_or(0);
            self.println(&angles.get(i).copied().unwrap_or(0).to_string());
        }
        self.print(echo);
    }
}

/// The (index, angle) pairs of an `I` (binary) or `i` (ASCII) frame's payload.
fn indexed_pairs(t: u8, p: &[u8]) -> Vec<(i32, f32)> {
    if t == token::INDEXED_BIN {
        // newCmd[cmdLen] is `~` (126): an odd payload's last angle reads it.
        return (0..p.len())
            .step_by(2)
            .map(|i| {
                let angle = p.get(i + 1).map_or(126, |&b| b as i8 as i32);
                (p[i] as i8 as i32, angle as f32)
            })
            .collect();
    }
    let numbers: Vec<i32> = String::from_utf8_lossy(p)
        .split([' ', ',', '\t'])
        .filter_map(|s| s.parse().ok())
        .collect();
    numbers
        .chunks(2)
        .filter(|c| c.len() == 2)
        .map(|c| (c[0], c[1] as f32))
        .collect()
}

/// The 16 angles of an `L` frame: transform() reads 16 values from newCmd whatever its
/// length, and past the payload come `~` (126) and the string's end (0).
fn listed_target(p: &[u8]) -> [f32; DOF] {
    std::array::from_fn(|i| match p.get(i) {
        Some(&b) => b as i8 as f32,
        None if i == p.len() => 126.0,
        None => 0.0,
    })
}

/// Tokens OpenCatEsp32 defines (`T_*` in `src/OpenCat.h`) besides the ones modelled.
const KNOWN_TOKENS: &[u8] = b"abBcCfFhJKmMnoQPpqrRstTuwWxXz!.,";

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::{Command, Sensor};

    const IMU: ImuLine = ImuLine {
        sensor: Sensor::Icm,
        acceleration: Some([0.0, 0.0, 9.81]),
        ypr: [0.0, 0.0, 0.0],
    };

    fn run_until_quiet(f: &mut Firmware, from: u64, to: u64) -> String {
        let mut out = Vec::new();
        for t in from..to {
            f.tick(t, || IMU);
            out.extend(f.take_output());
        }
        String::from_utf8(out).unwrap()
    }

    fn booted() -> Firmware {
        booted_with(FirmwareConfig::default())
    }

    /// A firmware booted with `config`, its banner checked and taken.
    fn booted_with(config: FirmwareConfig) -> Firmware {
        let mut f = Firmware::boot(config);
        let banner = String::from_utf8(f.take_output()).unwrap();
        assert!(
            banner.contains("Ready!") && banner.ends_with("d\r\n"),
            "{banner}"
        );
        f
    }

    #[test]
    fn a_move_is_answered_after_its_interpolation() {
        let mut f = booted();
        f.receive(&Command::Gyro("b".into()).encode().unwrap());
        // After the boot rest, any command turns balancing back on first (prints G).
        assert_eq!(run_until_quiet(&mut f, 0, 2), "G\r\ng\r\n");
        assert!(!f.gyro_balance());
        // From rest (shoulders 75) to 69: 6° → 3 steps → 4 frames of 8 ms.
        f.receive(&Command::Indexed(vec![(8, 69)]).encode().unwrap());
        assert_eq!(run_until_quiet(&mut f, 10, 41), "");
        assert_eq!(run_until_quiet(&mut f, 41, 43), "I\r\n");
        assert_eq!(f.servo_targets(50)[8], 69.0);
        // Mid-move the target is the cosine interpolation, starting at the old angle.
        f.receive(&Command::Indexed(vec![(8, 79)]).encode().unwrap());
        f.tick(100, || IMU);
        assert_eq!(f.servo_targets(100)[8], 69.0);
        let mid = f.servo_targets(100 + 2 * FRAME_MS)[8];
        let want = 79.0 - 10.0 * (1.0 + (0.4 * std::f32::consts::PI).cos()) / 2.0;
        assert!((mid - want).abs() < 1e-4, "{mid} vs {want}");
        assert_eq!(f.servo_targets(100 + 5 * FRAME_MS)[8], 79.0);
    }

    #[test]
    fn angles_are_clamped_to_the_firmware_limits() {
        let mut f = booted();
        // Joint 20 does not exist: ignored.
        f.receive(b"I\x08\x78\x0c\x9c\x14\x05~");
        run_until_quiet(&mut f, 0, 200);
        let t = f.servo_targets(200);
        assert_eq!((t[8], t[12]), (80.0, -80.0));
        assert!(f.take_events().contains(&Event::Clamped));
    }

    #[test]
    fn an_odd_indexed_payload_reads_the_terminator_as_its_last_angle() {
        let mut f = booted();
        f.receive(b"I\x09~");
        run_until_quiet(&mut f, 0, 400);
        // Joint 9 gets 126, clamped to its +80.
        assert_eq!(f.servo_targets(400)[9], 80.0);
    }

    #[test]
    fn joints_query_and_unknown_tokens_answer_like_the_firmware() {
        let mut f = booted();
        f.receive(b"j\n");
        let out = run_until_quiet(&mut f, 0, 20);
        assert!(out.starts_with("G\r\n=\r\n0\t1\t"), "{out}");
        assert!(out.contains("75,\t75,\t75,\t75,\t-55,"), "{out}");
        assert!(out.ends_with("j\r\n"));
        f.receive(b"?\n");
        assert_eq!(
            run_until_quiet(&mut f, 20, 40),
            "Bittle X\r\nB01_tinydt_emulator\r\n?\r\n"
        );
        f.receive(b"Y\x01~");
        let out = run_until_quiet(&mut f, 40, 60);
        assert!(out.starts_with("Undefined token!\r\n"), "{out}");
        assert!(out.ends_with("Y\r\n"));
    }

    #[test]
    fn rest_turns_balancing_off_and_the_next_command_back_on() {
        let mut f = booted();
        f.receive(b"gB\n");
        run_until_quiet(&mut f, 0, 5);
        assert!(f.gyro_balance());
        f.receive(b"d\n");
        let out = run_until_quiet(&mut f, 5, 300);
        assert_eq!(out, "g\r\nd\r\n");
        assert!(!f.gyro_balance() && !f.servos_on());
        f.receive(b"kbalance\n");
        // Rest to balance: the knees move 85°, 43 interpolation frames.
        let out = run_until_quiet(&mut f, 300, 700);
        assert_eq!(out, "G\r\nk\r\n");
        assert!(f.gyro_balance() && f.servos_on());
        // Balance with the protective shift: 30 − 3 … 30 + 2 on every joint.
        let t = f.servo_targets(700);
        assert!((27.0..=32.0).contains(&t[8]) && t[8..].iter().all(|&a| a == t[8]));
    }

    #[test]
    fn streaming_prints_at_the_configured_rate() {
        let mut f = booted_with(FirmwareConfig {
            imu_rate_hz: 20.0,
            ..FirmwareConfig::default()
        });
        f.receive(b"gP\n");
        let out = run_until_quiet(&mut f, 0, 1000);
        assert_eq!(out.matches("ICM:").count(), 20, "{out}");
        f.receive(b"gp\n");
        let out = run_until_quiet(&mut f, 1000, 2000);
        assert_eq!(out.matches("ICM:").count(), 1, "{out}");
    }

    #[test]
    fn an_overflowing_command_is_dropped() {
        let mut f = booted();
        let mut big = vec![b'L'];
        big.extend(std::iter::repeat_n(5u8, crate::protocol::BUFF_LEN + 1));
        f.receive(&big);
        let out = run_until_quiet(&mut f, 0, 400);
        assert!(out.starts_with("L\r\n"), "{out}");
        assert!(f
            .take_events()
            .iter()
            .any(|e| matches!(e, Event::Overflow(b'L'))));
    }

    #[test]
    fn a_garbled_line_comes_before_the_answer() {
        let mut f = booted_with(FirmwareConfig {
            garble_after: Some(1),
            ..FirmwareConfig::default()
        });
        f.receive(b"?\n");
        run_until_quiet(&mut f, 0, 20);
        f.receive(b"?\n");
        let mut out = Vec::new();
        for t in 20..40 {
            f.tick(t, || IMU);
            out.extend(f.take_output());
        }
        let first = out.split(|&b| b == b'\n').next().unwrap();
        assert!(crate::protocol::parse_line(first).is_err());
    }

    #[test]
    fn a_silent_firmware_answers_nothing() {
        let mut f = booted_with(FirmwareConfig {
            silent_after: Some(1),
            ..FirmwareConfig::default()
        });
        f.receive(b"?\n");
        assert!(run_until_quiet(&mut f, 0, 20).ends_with("?\r\n"));
        f.receive(b"?\n");
        assert_eq!(run_until_quiet(&mut f, 20, 100), "");
        assert!(f.silent());
    }
}
