//! OpenCat's serial protocol as pure functions: commands the host sends, the firmware's way of
//! reading them (`read_serial` in OpenCatEsp32's `src/moduleManager.h`), and the lines it prints
//! back (token echoes, `j`'s joint table, `print6Axis`'s IMU line in `src/imu.h`).
//!
//! Framing, from the firmware: the first byte is the command token. Tokens `'A'..='Z'` carry
//! binary signed bytes ended by `~` (126), so no value may be 126 (this crate keeps every angle
//! within ±[`FRAME_LIMIT`]); any other token carries ASCII ended by `\n`, or by
//! [`SERIAL_TIMEOUT_MS`] of silence. After acting on a command the firmware prints the token
//! back on a line of its own (`printToAllPorts(token)`; Arduino's `println` ends lines with
//! `\r\n`).

use std::fmt::Write as _;

/// USB serial speed of the BiBoard (OpenCatEsp32 `Serial.begin(115200)`).
pub const BAUD: u32 = 115_200;
/// Ends a binary (capital-token) command.
pub const TERMINATOR: u8 = b'~';
/// The largest magnitude of a binary angle this crate sends: `~` is 126, so 126 itself would
/// end the frame early (the firmware's own comment: "only use angles <= 125").
pub const FRAME_LIMIT: i8 = 125;
/// Silence that ends a command without its terminator (`SERIAL_TIMEOUT`, ms).
pub const SERIAL_TIMEOUT_MS: u64 = 10;
/// The same for `K` (skill data) and `b`/`B` (melodies) (`SERIAL_TIMEOUT_LONG`, ms).
pub const SERIAL_TIMEOUT_LONG_MS: u64 = 200;
/// The firmware's command buffer (`BUFF_LEN`); a longer command overflows.
pub const BUFF_LEN: usize = 2507;
/// Joints the firmware addresses (`DOF`): 0 head pan … 15 right... see [`crate::joints`].
pub const DOF: usize = 16;

/// Tokens this crate sends or the emulator answers (OpenCatEsp32 `src/OpenCat.h`, `T_*`).
pub mod token {
    /// `I`: move indexed joints together (binary index/angle pairs).
    pub const INDEXED_BIN: u8 = b'I';
    /// `i`: the same in ASCII.
    pub const INDEXED_ASC: u8 = b'i';
    /// `L`: all 16 angles (binary).
    pub const LISTED_BIN: u8 = b'L';
    /// `d`: rest posture, then the servos are shut off.
    pub const REST: u8 = b'd';
    /// `k`: a stored skill or posture by name (`kbalance`).
    pub const SKILL: u8 = b'k';
    /// `g`: gyro switches (`gb` balancing off, `gB` on, `gp` print once, `gP` stream).
    pub const GYRO: u8 = b'g';
    /// `j`: print the 16 commanded joint angles.
    pub const JOINTS: u8 = b'j';
    /// `?`: print the model and the firmware version.
    pub const QUERY: u8 = b'?';
    /// `p`: pause.
    pub const PAUSE: u8 = b'p';
}

/// A command for the firmware.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Command {
    /// `I`: these joints (index, degrees) move together.
    Indexed(Vec<(u8, i8)>),
    /// `i`: the same move in ASCII (`i 8 30 9 30`). The firmware runs both the same way and
    /// echoes each with its own token, so a driver alternating the two knows which frame an
    /// echo answers.
    IndexedAscii(Vec<(u8, i8)>),
    /// `L`: all 16 joints, index order.
    List([i8; DOF]),
    /// `d`: rest posture, servos off.
    Rest,
    /// `k` + name: a skill or posture (`balance`, `rest`, `up`, `wkF`, ...).
    Skill(String),
    /// `g` + switch characters (`b`, `B`, `p`, `P`, `F`, `f`); empty toggles balancing.
    Gyro(String),
    /// `j`: the joint table.
    Joints,
    /// `?`: model and version.
    Query,
}

/// A command that cannot be encoded, or a line that does not decode.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProtocolError {
    /// A binary angle past ±[`FRAME_LIMIT`].
    #[error("angle {angle}° of joint {index} is outside ±{FRAME_LIMIT}° (126 is the frame terminator `~`)")]
    AngleOutOfFrame {
        /// Joint index.
        index: u8,
        /// The angle.
        angle: i16,
    },
    /// A joint index the firmware does not have.
    #[error("joint index {0} does not exist (0–15)")]
    BadIndex(u8),
    /// An ASCII argument with a terminator or control character in it.
    #[error("argument {0:?} has a newline, `~` or control character in it")]
    BadArgument(String),
    /// A command longer than the firmware's buffer.
    #[error("command of {0} bytes overflows the firmware's {BUFF_LEN}-byte buffer")]
    TooLong(usize),
    /// A line the host cannot read.
    #[error("malformed line {line:?}: {why}")]
    Malformed {
        /// The line (lossy UTF-8).
        line: String,
        /// What is wrong.
        why: String,
    },
}

impl Command {
    /// The token byte.
    pub fn token(&self) -> u8 {
        match self {
            Command::Indexed(_) => token::INDEXED_BIN,
            Command::IndexedAscii(_) => token::INDEXED_ASC,
            Command::List(_) => token::LISTED_BIN,
            Command::Rest => token::REST,
            Command::Skill(_) => token::SKILL,
            Command::Gyro(_) => token::GYRO,
            Command::Joints => token::JOINTS,
            Command::Query => token::QUERY,
        }
    }

    /// The bytes on the wire: binary commands as the token, `int8` values and `~` (as Petoi's
    /// `ardSerial.py` packs them with `struct.pack('b', ...)`); ASCII ones as the token, the
    /// argument and `\n`.
    pub fn encode(&self) -> Result<Vec<u8>, ProtocolError> {
        let mut out = vec![self.token()];
        let check = |index: u8, angle: i8| {
            if index as usize >= DOF {
                Err(ProtocolError::BadIndex(index))
            } else if angle.unsigned_abs() > FRAME_LIMIT as u8 {
                Err(ProtocolError::AngleOutOfFrame {
                    index,
                    angle: angle as i16,
                })
            } else {
                Ok(())
            }
        };
        match self {
            Command::Indexed(pairs) => {
                for &(index, angle) in pairs {
                    check(index, angle)?;
                    out.extend([index, angle as u8]);
                }
                out.push(TERMINATOR);
            }
            Command::IndexedAscii(pairs) => {
                for &(index, angle) in pairs {
                    check(index, angle)?;
                    let _ = write!(Bytes(&mut out), " {index} {angle}");
                }
                out.push(b'\n');
            }
            Command::List(angles) => {
                for (index, &angle) in angles.iter().enumerate() {
                    check(index as u8, angle)?;
                    out.push(angle as u8);
                }
                out.push(TERMINATOR);
            }
            Command::Skill(arg) | Command::Gyro(arg) => {
                if arg.bytes().any(|b| b == TERMINATOR || b.is_ascii_control()) {
                    return Err(ProtocolError::BadArgument(arg.clone()));
                }
                out.extend(arg.bytes());
                out.push(b'\n');
            }
            Command::Rest | Command::Joints | Command::Query => out.push(b'\n'),
        }
        if out.len() > BUFF_LEN {
            return Err(ProtocolError::TooLong(out.len()));
        }
        Ok(out)
    }
}

/// `write!` into a byte vector.
struct Bytes<'a>(&'a mut Vec<u8>);

impl std::fmt::Write for Bytes<'_> {
    fn write_str(&mut self, s: &str) -> std::fmt::Result {
        self.0.extend_from_slice(s.as_bytes());
        Ok(())
    }
}

/// Whether `token` carries binary data ended by `~` (capitals) rather than ASCII ended by `\n`.
pub fn is_binary(token: u8) -> bool {
    token.is_ascii_uppercase()
}

/// One command as the firmware's `read_serial` assembled it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Received {
    /// The token byte.
    pub token: u8,
    /// Its argument bytes, terminator removed; for ASCII commands also leading spaces and
    /// every `\r`/`\n` (as the firmware trims them).
    pub payload: Vec<u8>,
    /// The command overflowed the buffer: the firmware drops it, beeps, prints the token
    /// and runs the `up` posture instead.
    pub overflow: bool,
}

/// The firmware's command reader (`read_serial`), fed with bytes as they arrive on a clock in
/// milliseconds: a command ends at its terminator (checked after draining what has arrived, as
/// the firmware does) or after the timeout with nothing new.
#[derive(Debug, Clone, Default)]
pub struct CommandReader {
    reading: Option<(u8, Vec<u8>, u64)>,
    pending: std::collections::VecDeque<u8>,
}

impl CommandReader {
    /// An idle reader.
    pub fn new() -> Self {
        Self::default()
    }

    /// Bytes that arrived (they wait in the UART buffer until [`CommandReader::poll`]).
    pub fn push(&mut self, bytes: &[u8]) {
        self.pending.extend(bytes);
    }

    /// Bytes waiting that no command has read yet.
    pub fn pending(&self) -> usize {
        self.pending.len()
    }

    /// One pass of the firmware's loop at time `now_ms`: reads what is waiting and returns a
    /// finished command, if any.
    pub fn poll(&mut self, now_ms: u64) -> Option<Received> {
        if self.reading.is_none() {
            let token = self.pending.pop_front()?;
            self.reading = Some((token, Vec::new(), now_ms));
        }
        let (token, mut buf, mut last) = self.reading.take()?;
        let terminator = if is_binary(token) { TERMINATOR } else { b'\n' };
        let timeout = if token == b'K' || token.eq_ignore_ascii_case(&b'b') {
            SERIAL_TIMEOUT_LONG_MS
        } else {
            SERIAL_TIMEOUT_MS
        };
        if !self.pending.is_empty() {
            buf.extend(self.pending.drain(..));
            last = now_ms;
        }
        let limit = BUFF_LEN;
        if buf.len() > limit {
            return Some(Received {
                token,
                payload: Vec::new(),
                overflow: true,
            });
        }
        let ended = buf.last() == Some(&terminator);
        if !ended && now_ms.saturating_sub(last) < timeout {
            self.reading = Some((token, buf, last));
            return None;
        }
        if ended {
            buf.pop();
        }
        if !is_binary(token) || matches!(token, b'X' | b'R' | b'W') {
            let start = buf.iter().position(|&b| b != b' ').unwrap_or(buf.len());
            buf.drain(..start);
            buf.retain(|&b| b != b'\r' && b != b'\n');
        }
        Some(Received {
            token,
            payload: buf,
            overflow: false,
        })
    }
}

/// Which IMU printed a line: `ICM:` (ICM-42670, BiBoard V1) or `MCU:` (MPU-6050).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sensor {
    /// ICM-42670: acceleration includes gravity (an accelerometer's specific force).
    Icm,
    /// MPU-6050: the DMP's gravity-free linear acceleration.
    Mpu,
}

/// One `print6Axis` line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuLine {
    /// Which IMU.
    pub sensor: Sensor,
    /// Acceleration x, y, z (m/s²), when the firmware prints it (`PRINT_ACCELERATION`).
    pub acceleration: Option<[f32; 3]>,
    /// Yaw, pitch, roll (degrees).
    pub ypr: [f32; 3],
}

impl ImuLine {
    /// The line as OpenCatEsp32 prints it (`sprintf("ICM:%6.2f%6.2f%6.2f%7.1f%7.1f%7.1f\t")`
    /// then `\r\n`; without acceleration `"ICM%7.1f%7.1f%7.1f\t"`).
    pub fn to_firmware_line(&self) -> String {
        let name = match self.sensor {
            Sensor::Icm => "ICM",
            Sensor::Mpu => "MCU",
        };
        let mut s = String::new();
        match self.acceleration {
            Some(a) => {
                let _ = write!(s, "{name}:{:6.2}{:6.2}{:6.2}", a[0], a[1], a[2]);
            }
            None => s.push_str(name),
        }
        let _ = write!(
            s,
            "{:7.1}{:7.1}{:7.1}",
            self.ypr[0], self.ypr[1], self.ypr[2]
        );
        if self.sensor == Sensor::Icm {
            s.push('\t');
        }
        s.push_str("\r\n");
        s
    }
}

/// A line the firmware printed, as the host reads it.
#[derive(Debug, Clone, PartialEq)]
pub enum Line {
    /// A single character: a token echo (`I`, `L`, `k`, `d`, `g`, `j`, `?`), or a state the
    /// firmware announces (`G` balancing on, `g` off, `p` unpaused, `=` before a value).
    Token(u8),
    /// An IMU reading.
    Imu(ImuLine),
    /// `j`'s header, `0\t1\t…15\t`.
    JointIndices,
    /// `j`'s angles, `a0,\ta1,\t…a15,\t` (degrees, commanded).
    JointAngles([i16; DOF]),
    /// Anything else the firmware prints (`Ready!`, the model, messages).
    Text(String),
}

/// Reads one line the firmware printed (without its line ending). Lines that are not printable
/// text, and IMU or joint lines whose numbers do not parse, are errors.
pub fn parse_line(raw: &[u8]) -> Result<Line, ProtocolError> {
    let malformed = |why: &str| ProtocolError::Malformed {
        line: String::from_utf8_lossy(raw).into_owned(),
        why: why.into(),
    };
    let text = std::str::from_utf8(raw).map_err(|_| malformed("not UTF-8 text"))?;
    let text = text.trim_end_matches(['\r', '\n']);
    if text.chars().any(|c| c.is_control() && c != '\t') {
        return Err(malformed("control characters in a text line"));
    }
    if text.len() == 1 {
        return Ok(Line::Token(text.as_bytes()[0]));
    }
    for (prefix, sensor) in [("ICM", Sensor::Icm), ("MCU", Sensor::Mpu)] {
        if let Some(rest) = text.strip_prefix(prefix) {
            let (colon, rest) = match rest.strip_prefix(':') {
                Some(r) => (true, r),
                None => (false, rest),
            };
            let numbers =
                split_numbers(rest).ok_or_else(|| malformed("IMU values do not parse"))?;
            let imu = match (colon, numbers.as_slice()) {
                (true, [ax, ay, az, y, p, r]) => ImuLine {
                    sensor,
                    acceleration: Some([*ax, *ay, *az]),
                    ypr: [*y, *p, *r],
                },
                (false, [y, p, r]) => ImuLine {
                    sensor,
                    acceleration: None,
                    ypr: [*y, *p, *r],
                },
                _ => {
                    return Err(malformed(
                        "an IMU line has 6 values after `ICM:` or 3 after `ICM`",
                    ))
                }
            };
            return check_imu(&imu, text)
                .map(|()| Line::Imu(imu))
                .map_err(malformed);
        }
    }
    let fields: Vec<&str> = text.split('\t').filter(|f| !f.is_empty()).collect();
    if fields.len() == DOF && fields.iter().enumerate().all(|(i, f)| *f == i.to_string()) {
        return Ok(Line::JointIndices);
    }
    if fields.len() == DOF && fields.iter().all(|f| f.ends_with(',')) {
        let mut angles = [0i16; DOF];
        for (a, f) in angles.iter_mut().zip(&fields) {
            *a = f
                .trim_end_matches(',')
                .parse()
                .map_err(|_| malformed("a joint angle does not parse"))?;
        }
        return Ok(Line::JointAngles(angles));
    }
    Ok(Line::Text(text.to_string()))
}

/// The largest acceleration a `print6Axis` line may report (m/s²): 16 g, an IMU's widest range.
pub const MAX_IMU_ACCELERATION: f32 = 160.0;

/// Whether a parsed IMU line is one the firmware printed: its values within what an IMU
/// reports (angles within ±360°, acceleration within ±[`MAX_IMU_ACCELERATION`]) and `text`
/// exactly the firmware's fixed-width rendering of them. Line noise inserted into a
/// fixed-width line changes its width, so a corrupted reading is refused rather than taken for
/// a real one (a `3e38` is refused by its range).
fn check_imu(imu: &ImuLine, text: &str) -> Result<(), &'static str> {
    let accel = imu.acceleration.unwrap_or_default();
    if accel.iter().any(|a| a.abs() > MAX_IMU_ACCELERATION)
        || imu.ypr.iter().any(|a| a.abs() > 360.0)
    {
        return Err("an IMU value is outside what an IMU reports: line noise");
    }
    let canonical = imu.to_firmware_line();
    // Trailing whitespace (the firmware's tab) carries no value.
    if canonical.trim_end() != text.trim_end() {
        return Err("an IMU line that is not the firmware's fixed-width format: line noise");
    }
    Ok(())
}

/// The numbers of a `%6.2f%6.2f…` run: fixed-width fields abut when a value fills its width
/// (`"  0.12-10.00"`), so a `-` after a digit starts a new number.
fn split_numbers(s: &str) -> Option<Vec<f32>> {
    let mut spaced = String::with_capacity(s.len() + 8);
    let mut prev = ' ';
    for c in s.chars() {
        if c == '-' && (prev.is_ascii_digit() || prev == '.') {
            spaced.push(' ');
        }
        spaced.push(c);
        prev = c;
    }
    spaced
        .split_whitespace()
        .map(|t| t.parse::<f32>().ok().filter(|v| v.is_finite()))
        .collect()
}

/// The longest line the host keeps (the firmware's longest, a joint table, is under 100 bytes).
pub const MAX_LINE: usize = 512;

/// The host's side of the framing: bytes in, lines out, resynchronising on noise. A run of more
/// than [`MAX_LINE`] bytes without a line end is dropped up to the next `\n` (one bad line),
/// and every line that does not decode is returned as its error, so the caller can count it
/// and go on; the reader itself never stops and never holds more than [`MAX_LINE`] bytes.
#[derive(Debug, Clone, Default)]
pub struct LineReader {
    line: Vec<u8>,
    /// Bytes of an over-long run dropped since its start.
    dropped: usize,
}

impl LineReader {
    /// An empty reader.
    pub fn new() -> Self {
        Self::default()
    }

    /// Takes one byte; returns a line (or why it is not one) when `byte` ends it.
    pub fn push(&mut self, byte: u8) -> Option<Result<Line, ProtocolError>> {
        if byte != b'\n' {
            if self.line.len() < MAX_LINE {
                self.line.push(byte);
            } else {
                self.dropped += 1;
            }
            return None;
        }
        let result = if self.dropped > 0 {
            Err(ProtocolError::Malformed {
                line: String::from_utf8_lossy(&self.line[..40]).into_owned(),
                why: format!(
                    "no line end in {} bytes (line noise or the wrong baud rate)",
                    MAX_LINE + self.dropped
                ),
            })
        } else {
            parse_line(&self.line)
        };
        self.line.clear();
        self.dropped = 0;
        Some(result)
    }
}

/// `j`'s three printed lines after `=`: the index header and the angles (`list2String`).
pub fn joint_table_lines(angles: &[i16; DOF]) -> String {
    let mut s = String::new();
    for i in 0..DOF {
        let _ = write!(s, "{i}\t");
    }
    s.push_str("\r\n");
    for a in angles {
        let _ = write!(s, "{a},\t");
    }
    s.push_str("\r\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ascii_frames_are_what_the_firmware_parses() {
        let c = Command::IndexedAscii(vec![(8, 30), (12, -55)]);
        assert_eq!(c.encode().unwrap(), b"i 8 30 12 -55\n");
        let mut r = CommandReader::new();
        r.push(&c.encode().unwrap());
        let got = r.poll(0).unwrap();
        assert_eq!(
            (got.token, got.payload.as_slice()),
            (b'i', &b"8 30 12 -55"[..])
        );
    }

    #[test]
    fn line_noise_in_an_imu_line_is_refused_not_read() {
        let golden = ICM_GOLDEN.trim_end_matches(['\r', '\n']);
        let Ok(Line::Imu(truth)) = parse_line(golden.as_bytes()) else {
            panic!("the golden line does not read");
        };
        // One byte inserted anywhere after the prefix: the fixed widths no longer hold, so the
        // line is refused, or (in the trailing whitespace) read with the same values.
        for at in 4..golden.len() {
            for b in [b'7', b' ', b'-', b'.', b'e'] {
                let mut noisy = golden.as_bytes().to_vec();
                noisy.insert(at, b);
                if let Ok(Line::Imu(imu)) = parse_line(&noisy) {
                    let text = String::from_utf8_lossy(&noisy);
                    assert_eq!(imu, truth, "{text:?} read as other values");
                }
            }
        }
        // A reading no IMU gives, even in the firmware's format.
        let huge = ImuLine {
            sensor: Sensor::Icm,
            acceleration: Some([3e38, 0.0, 9.8]),
            ypr: [0.0; 3],
        };
        assert!(parse_line(huge.to_firmware_line().trim_end().as_bytes()).is_err());
    }

    #[test]
    fn the_line_reader_resynchronises_after_noise_and_long_runs() {
        let mut r = LineReader::new();
        let mut lines = Vec::new();
        let mut feed = |bytes: &[u8], r: &mut LineReader| {
            for &b in bytes {
                if let Some(l) = r.push(b) {
                    lines.push(l);
                }
            }
        };
        feed(b"\xff\x00junk\r\n", &mut r);
        feed(&[b'x'; 2000], &mut r);
        feed(b"\nI\r\n", &mut r);
        feed(ICM_GOLDEN.as_bytes(), &mut r);
        assert_eq!(lines.len(), 4);
        assert!(lines[0].is_err());
        assert!(
            matches!(&lines[1], Err(ProtocolError::Malformed { why, .. }) if why.contains("no line end in 2000 bytes"))
        );
        assert_eq!(lines[2], Ok(Line::Token(b'I')));
        assert!(matches!(lines[3], Ok(Line::Imu(_))));
    }

    #[test]
    fn binary_frames_match_ardserial_packing() {
        // ardSerial.py: struct.pack('b'*n, *values) + b'~'
        let c = Command::Indexed(vec![(8, 30), (12, -55)]);
        assert_eq!(c.encode().unwrap(), b"I\x08\x1e\x0c\xc9~");
        let mut list = [0i8; DOF];
        list[8] = 75;
        list[15] = -55;
        let bytes = Command::List(list).encode().unwrap();
        assert_eq!(bytes.len(), 1 + DOF + 1);
        assert_eq!(bytes[0], b'L');
        assert_eq!(bytes[1 + 8], 75);
        assert_eq!(bytes[1 + 15] as i8, -55);
        assert_eq!(*bytes.last().unwrap(), b'~');
    }

    #[test]
    fn ascii_commands_end_with_newline() {
        assert_eq!(Command::Gyro("b".into()).encode().unwrap(), b"gb\n");
        assert_eq!(
            Command::Skill("balance".into()).encode().unwrap(),
            b"kbalance\n"
        );
        assert_eq!(Command::Rest.encode().unwrap(), b"d\n");
        assert_eq!(Command::Query.encode().unwrap(), b"?\n");
    }

    #[test]
    fn angles_that_would_end_a_frame_are_refused() {
        for angle in [126i8, 127, -126, -128] {
            let e = Command::Indexed(vec![(8, angle)]).encode().unwrap_err();
            assert!(
                matches!(e, ProtocolError::AngleOutOfFrame { .. }),
                "{angle}"
            );
        }
        assert!(Command::Indexed(vec![(8, 125), (9, -125)]).encode().is_ok());
        assert_eq!(
            Command::Indexed(vec![(16, 0)]).encode(),
            Err(ProtocolError::BadIndex(16))
        );
        assert!(Command::Skill("bal\nance".into()).encode().is_err());
        let long = Command::Skill("x".repeat(BUFF_LEN)).encode();
        assert!(matches!(long, Err(ProtocolError::TooLong(_))));
    }

    #[test]
    fn reader_ends_binary_frames_at_the_terminator() {
        let mut r = CommandReader::new();
        let frame = Command::Indexed(vec![(8, 30), (9, -30)]).encode().unwrap();
        r.push(&frame[..3]);
        assert_eq!(r.poll(0), None, "half a frame waits");
        r.push(&frame[3..]);
        let got = r.poll(1).unwrap();
        assert_eq!(got.token, b'I');
        assert_eq!(got.payload, vec![8, 30, 9, (-30i8) as u8]);
        // A 10 (newline) inside a binary frame is data, not an end.
        r.push(&Command::Indexed(vec![(10, 10)]).encode().unwrap());
        assert_eq!(r.poll(2).unwrap().payload, vec![10, 10]);
    }

    #[test]
    fn reader_ends_ascii_at_newline_or_silence_and_trims() {
        let mut r = CommandReader::new();
        r.push(b"k balance\r\n");
        let got = r.poll(0).unwrap();
        assert_eq!((got.token, got.payload), (b'k', b"balance".to_vec()));
        // No line ending: the command ends after 10 ms with nothing new.
        r.push(b"d");
        assert_eq!(r.poll(100), None);
        assert_eq!(r.poll(109), None);
        let got = r.poll(110).unwrap();
        assert_eq!((got.token, got.payload), (b'd', vec![]));
        // A binary frame without `~` also ends on silence (the firmware then acts on it).
        r.push(b"I\x08\x1e");
        assert_eq!(r.poll(200), None);
        assert_eq!(r.poll(210).unwrap().payload, vec![8, 30]);
    }

    #[test]
    fn reader_flags_overflow() {
        let mut r = CommandReader::new();
        let mut big = vec![b'L'];
        big.extend(std::iter::repeat_n(1u8, BUFF_LEN + 5));
        r.push(&big);
        assert!(r.poll(0).unwrap().overflow);
    }

    // Golden lines: the strings C's printf gives for these formats and values (checked with
    // Python's `%` operator, which is C's printf: "ICM:%6.2f%6.2f%6.2f%7.1f%7.1f%7.1f\t").
    const ICM_GOLDEN: &str = "ICM:  0.12 -0.50  9.81   12.3   -4.6    0.0\t\r\n";
    const ICM_ABUTTING: &str = "ICM:-10.25 99.99-12.00 -180.0  -45.5   90.0\t\r\n";
    const MPU_GOLDEN: &str = "MCU:  0.01  0.02  0.03   -1.0    2.0   -3.0\r\n";

    #[test]
    fn imu_lines_match_the_firmware_format() {
        let icm = ImuLine {
            sensor: Sensor::Icm,
            acceleration: Some([0.12, -0.5, 9.81]),
            ypr: [12.3, -4.6, 0.0],
        };
        assert_eq!(icm.to_firmware_line(), ICM_GOLDEN);
        let abut = ImuLine {
            sensor: Sensor::Icm,
            acceleration: Some([-10.25, 99.99, -12.0]),
            ypr: [-180.0, -45.5, 90.0],
        };
        assert_eq!(abut.to_firmware_line(), ICM_ABUTTING);
        let mpu = ImuLine {
            sensor: Sensor::Mpu,
            acceleration: Some([0.01, 0.02, 0.03]),
            ypr: [-1.0, 2.0, -3.0],
        };
        assert_eq!(mpu.to_firmware_line(), MPU_GOLDEN);
        for (line, want) in [(ICM_GOLDEN, icm), (ICM_ABUTTING, abut), (MPU_GOLDEN, mpu)] {
            match parse_line(line.as_bytes()).unwrap() {
                Line::Imu(got) => {
                    assert_eq!(got.sensor, want.sensor);
                    let (a, b) = (got.acceleration.unwrap(), want.acceleration.unwrap());
                    for i in 0..3 {
                        assert!((a[i] - b[i]).abs() < 1e-4, "{line}");
                        assert!((got.ypr[i] - want.ypr[i]).abs() < 1e-4, "{line}");
                    }
                }
                other => panic!("{line}: {other:?}"),
            }
        }
        // The ypr-only form ("ICM%7.1f%7.1f%7.1f\t").
        assert_eq!(
            parse_line(b"ICM   10.0   -2.5    0.1\t"),
            Ok(Line::Imu(ImuLine {
                sensor: Sensor::Icm,
                acceleration: None,
                ypr: [10.0, -2.5, 0.1]
            }))
        );
    }

    #[test]
    fn malformed_imu_lines_are_errors() {
        for bad in [
            &b"ICM:  0.12  nan  9.81   12.3   -4.6    0.0"[..],
            b"ICM:  0.12  9.81   12.3",
            b"MCU: x",
            b"ICM:\xff\xfe",
            b"Rea\x01dy",
        ] {
            assert!(parse_line(bad).is_err(), "{}", String::from_utf8_lossy(bad));
        }
    }

    #[test]
    fn joint_table_round_trips() {
        let mut angles = [0i16; DOF];
        angles[8..12].copy_from_slice(&[75, 75, 75, 75]);
        angles[12..].copy_from_slice(&[-55, -55, -55, -55]);
        let text = joint_table_lines(&angles);
        let mut lines = text.split("\r\n");
        assert_eq!(
            lines.next().unwrap(),
            "0\t1\t2\t3\t4\t5\t6\t7\t8\t9\t10\t11\t12\t13\t14\t15\t"
        );
        let second = lines.next().unwrap();
        assert_eq!(
            second,
            "0,\t0,\t0,\t0,\t0,\t0,\t0,\t0,\t75,\t75,\t75,\t75,\t-55,\t-55,\t-55,\t-55,\t"
        );
        assert_eq!(
            parse_line(b"0\t1\t2\t3\t4\t5\t6\t7\t8\t9\t10\t11\t12\t13\t14\t15\t"),
            Ok(Line::JointIndices)
        );
        assert_eq!(parse_line(second.as_bytes()), Ok(Line::JointAngles(angles)));
        assert_eq!(parse_line(b"I\r"), Ok(Line::Token(b'I')));
        assert_eq!(parse_line(b"Ready!"), Ok(Line::Text("Ready!".into())));
    }
}
