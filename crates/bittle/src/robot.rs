//! The host's end of the link: a serial port to a robot running OpenCat ([`Robot`]).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::protocol::{parse_line, Command, ImuLine, Line, BAUD};
use crate::BittleError;

/// Longest line the host accepts (the firmware's longest, a joint table, is under 100 bytes).
const MAX_LINE: usize = 512;

/// What the robot said about itself (`?`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Identity {
    /// `MODEL`, e.g. `Bittle X`.
    pub model: String,
    /// `SoftwareVersion`, e.g. `B01_250623`.
    pub version: String,
}

/// A robot on a serial port. Opening sends nothing; [`Robot::connect`] is the first write.
pub struct Robot {
    port: Box<dyn serialport::SerialPort>,
    lines: Receiver<Result<(Instant, Line), BittleError>>,
    stop: Arc<AtomicBool>,
    path: String,
    timeout: Duration,
    imu: Vec<(Instant, ImuLine)>,
    text: Vec<String>,
}

impl std::fmt::Debug for Robot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Robot")
            .field("path", &self.path)
            .finish_non_exhaustive()
    }
}

impl Drop for Robot {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// The token the firmware prints back for `cmd`.
pub fn echo_of(cmd: &Command) -> u8 {
    match cmd {
        Command::Gyro(s) if s.contains('F') => b'G',
        Command::Gyro(s) if s.contains('f') => b'g',
        c => c.token(),
    }
}

impl Robot {
    /// Opens `path` at 115200 baud; `timeout` is how long any answer may take.
    pub fn open(path: &str, timeout: Duration) -> Result<Robot, BittleError> {
        let port = serialport::new(path, BAUD)
            .timeout(Duration::from_millis(20))
            .open()
            .map_err(|e| open_error(path, e))?;
        let mut reader = port.try_clone().map_err(|e| open_error(path, e))?;
        let (tx, rx) = mpsc::channel();
        let stop = Arc::new(AtomicBool::new(false));
        let stop_reader = stop.clone();
        let name = path.to_string();
        std::thread::Builder::new()
            .name("bittle-serial".into())
            .spawn(move || {
                let mut buf = [0u8; 512];
                let mut line = Vec::new();
                while !stop_reader.load(Ordering::Relaxed) {
                    match reader.read(&mut buf) {
                        Ok(0) => std::thread::sleep(Duration::from_millis(2)),
                        Ok(n) => {
                            for &b in &buf[..n] {
                                if b == b'\n' {
                                    let parsed = parse_line(&line).map_err(BittleError::Protocol);
                                    line.clear();
                                    if tx.send(parsed.map(|l| (Instant::now(), l))).is_err() {
                                        return;
                                    }
                                } else {
                                    line.push(b);
                                    if line.len() > MAX_LINE {
                                        let _ = tx.send(Err(BittleError::Protocol(
                                            crate::protocol::ProtocolError::Malformed {
                                                line: String::from_utf8_lossy(&line[..40]).into(),
                                                why: format!("no line end in {MAX_LINE} bytes"),
                                            },
                                        )));
                                        return;
                                    }
                                }
                            }
                        }
                        Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
                        Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                        Err(e) => {
                            let _ = tx.send(Err(BittleError::Serial {
                                path: name.clone(),
                                what: format!("read failed: {e}"),
                            }));
                            return;
                        }
                    }
                }
            })
            .map_err(|e| BittleError::Serial {
                path: path.into(),
                what: format!("cannot start the reader thread: {e}"),
            })?;
        Ok(Robot {
            port,
            lines: rx,
            stop,
            path: path.to_string(),
            timeout,
            imu: Vec::new(),
            text: Vec::new(),
        })
    }

    /// The port's path.
    pub fn path(&self) -> &str {
        &self.path
    }

    /// Waits up to `boot_wait` for the boot banner (opening the BiBoard's USB port resets it;
    /// a robot that was already running prints nothing), then asks `?` and checks the answer
    /// is a Bittle's. Nothing else is sent before this answers.
    pub fn connect(&mut self, boot_wait: Duration) -> Result<Identity, BittleError> {
        let deadline = Instant::now() + boot_wait;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                break;
            }
            match self.next_line(left)? {
                Some(Line::Text(t)) if t.starts_with("Ready") => break,
                _ => {}
            }
        }
        self.text.clear();
        self.send(&Command::Query)?;
        self.wait_echo(b'?').map_err(|e| match e {
            BittleError::NoAnswer { waited, .. } => BittleError::NotABittle {
                path: self.path.clone(),
                why: format!("no answer to `?` within {waited:?}"),
            },
            e => e,
        })?;
        let text = std::mem::take(&mut self.text);
        let model = text.iter().rev().nth(1).cloned().unwrap_or_default();
        let version = text.last().cloned().unwrap_or_default();
        if !model.contains("Bittle") {
            return Err(BittleError::NotABittle {
                path: self.path.clone(),
                why: format!("it answered `?` with {text:?}, not a Bittle model"),
            });
        }
        Ok(Identity { model, version })
    }

    /// Writes `cmd` (nothing else).
    pub fn send(&mut self, cmd: &Command) -> Result<(), BittleError> {
        let bytes = cmd.encode()?;
        self.port
            .write_all(&bytes)
            .and_then(|_| self.port.flush())
            .map_err(|e| BittleError::Serial {
                path: self.path.clone(),
                what: format!("write failed: {e}"),
            })
    }

    /// Sends `cmd` and waits for its echo; returns how long the answer took.
    pub fn command(&mut self, cmd: &Command) -> Result<Duration, BittleError> {
        let sent = Instant::now();
        self.send(cmd)?;
        self.wait_echo(echo_of(cmd))?;
        Ok(sent.elapsed())
    }

    fn next_line(&mut self, wait: Duration) -> Result<Option<Line>, BittleError> {
        match self.lines.recv_timeout(wait) {
            Ok(Ok((at, line))) => {
                match &line {
                    Line::Imu(imu) => self.imu.push((at, *imu)),
                    Line::Text(t) if t.starts_with("Undefined token") => {
                        return Err(BittleError::Refused {
                            path: self.path.clone(),
                            what: t.clone(),
                        })
                    }
                    Line::Text(t) => {
                        self.text.push(t.clone());
                        if self.text.len() > 32 {
                            self.text.remove(0);
                        }
                    }
                    _ => {}
                }
                Ok(Some(line))
            }
            Ok(Err(e)) => Err(e),
            Err(RecvTimeoutError::Timeout) => Ok(None),
            Err(RecvTimeoutError::Disconnected) => Err(BittleError::Serial {
                path: self.path.clone(),
                what: "the reader stopped".into(),
            }),
        }
    }

    /// Waits for the line `token` alone (the firmware's acknowledgement), keeping IMU lines
    /// that arrive meanwhile.
    pub fn wait_echo(&mut self, token: u8) -> Result<(), BittleError> {
        let deadline = Instant::now() + self.timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(BittleError::NoAnswer {
                    path: self.path.clone(),
                    token: token as char,
                    waited: self.timeout,
                });
            }
            if let Some(Line::Token(t)) = self.next_line(left)? {
                if t == token {
                    return Ok(());
                }
            }
        }
    }

    /// Reads what has already arrived, without waiting.
    pub fn poll(&mut self) -> Result<(), BittleError> {
        while self.next_line(Duration::ZERO)?.is_some() {}
        Ok(())
    }

    /// IMU lines received since the last call, with their arrival times.
    pub fn take_imu(&mut self) -> Vec<(Instant, ImuLine)> {
        std::mem::take(&mut self.imu)
    }
}

fn open_error(path: &str, e: serialport::Error) -> BittleError {
    let what = match e.kind() {
        serialport::ErrorKind::NoDevice => format!("no such serial port, or it is busy ({e})"),
        serialport::ErrorKind::Io(std::io::ErrorKind::NotFound) => "no such serial port".into(),
        serialport::ErrorKind::Io(std::io::ErrorKind::PermissionDenied) => {
            "permission denied (add yourself to the `dialout` group)".into()
        }
        _ if e.to_string().contains("busy") => {
            "busy: another program has it open (a serial monitor, Petoi's app?)".into()
        }
        _ => e.to_string(),
    };
    BittleError::Serial {
        path: path.into(),
        what,
    }
}
