//! The host's end of the link: a serial port to a robot running OpenCat ([`Robot`]).
//!
//! Built to survive a noisy line: the reader thread resynchronises on every line end
//! ([`LineReader`]), a line that does not decode is counted and dropped ([`NoiseBudget`] gives
//! up only when most recent lines are unreadable), the line channel and the IMU buffer are
//! bounded, and a frame's echo is matched to the frame it answers ([`Echoes`]).

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, TrySendError};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::link::{Link, SerialLink};
use crate::protocol::{Command, ImuLine, Line, LineReader, ProtocolError};
use crate::BittleError;

/// Lines the reader thread may queue for the host before it drops the newest (and counts it).
const LINE_QUEUE: usize = 1024;
/// IMU lines kept between two [`Robot::take_imu`] calls (the oldest go first).
const IMU_KEPT: usize = 1024;

/// What the robot said about itself (`?`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Identity {
    /// `MODEL`, e.g. `Bittle X`.
    pub model: String,
    /// `SoftwareVersion`, e.g. `B01_250623`.
    pub version: String,
}

/// Unreadable lines among the most recent ones: a few (a boot glitch, a loose connector) are
/// dropped and counted; a line where most are unreadable (the wrong baud rate, a cable that
/// is failing) is a fault.
#[derive(Debug, Clone)]
pub struct NoiseBudget {
    recent: VecDeque<bool>,
    window: usize,
    limit: usize,
    bad: usize,
    /// Every unreadable line since the start.
    pub total_bad: usize,
}

impl Default for NoiseBudget {
    /// Fault when 48 of the last 64 lines are unreadable (at 1% random bytes on the line, a
    /// third of 45-byte IMU lines and 3% of echoes are).
    fn default() -> Self {
        NoiseBudget::new(64, 48)
    }
}

impl NoiseBudget {
    /// Fault when `limit` of the last `window` lines are unreadable.
    pub fn new(window: usize, limit: usize) -> NoiseBudget {
        NoiseBudget {
            recent: VecDeque::with_capacity(window),
            window: window.max(1),
            limit: limit.max(1),
            bad: 0,
            total_bad: 0,
        }
    }

    /// Counts one line; `false` once the window holds `limit` unreadable ones.
    pub fn line(&mut self, readable: bool) -> bool {
        if self.recent.len() == self.window && self.recent.pop_front() == Some(false) {
            self.bad -= 1;
        }
        self.recent.push_back(readable);
        if !readable {
            self.bad += 1;
            self.total_bad += 1;
        }
        self.bad < self.limit
    }
}

/// A frame sent and not yet answered.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Pending {
    seq: u64,
    token: u8,
    sent: Instant,
}

/// An echo matched to the frame it answers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Answer {
    /// The frame's number (from 0, in sending order).
    pub seq: u64,
    /// From sending it to its echo.
    pub took: Duration,
}

/// Frames sent and their echoes. The firmware answers commands in the order it reads them, so
/// an echo answers the oldest pending frame with its token, and every older pending frame (of
/// the other token) was answered before it: its echo was lost in line noise. Sent with
/// alternating tokens (`I`, `i`) and one at a time, a late echo of a frame already given up on
/// has no frame of its token pending, and acknowledges nothing.
#[derive(Debug, Clone, Default)]
pub struct Echoes {
    pending: VecDeque<Pending>,
    next: u64,
    /// Frames whose echo never came (lost in noise, or given up on).
    pub lost: usize,
    /// Echoes that matched no pending frame (late ones of frames given up on).
    pub unmatched: usize,
}

impl Echoes {
    /// Records a frame with `token` sent at `at`; returns its number.
    pub fn sent(&mut self, token: u8, at: Instant) -> u64 {
        let seq = self.next;
        self.next += 1;
        self.pending.push_back(Pending {
            seq,
            token,
            sent: at,
        });
        seq
    }

    /// An echo of `token` arrived at `at`: the frame it answers, if any is pending.
    pub fn received(&mut self, token: u8, at: Instant) -> Option<Answer> {
        let Some(i) = self.pending.iter().position(|p| p.token == token) else {
            self.unmatched += 1;
            return None;
        };
        self.lost += i;
        self.pending.drain(..i);
        let p = self.pending.pop_front()?;
        Some(Answer {
            seq: p.seq,
            took: at.saturating_duration_since(p.sent),
        })
    }

    /// Gives up on frames pending since before `now − after` (their echo was lost); returns
    /// how many.
    pub fn expire(&mut self, now: Instant, after: Duration) -> usize {
        let before = self.pending.len();
        self.pending
            .retain(|p| now.saturating_duration_since(p.sent) < after);
        let gone = before - self.pending.len();
        self.lost += gone;
        gone
    }

    /// Whether a frame is waiting for its echo.
    pub fn waiting(&self) -> bool {
        !self.pending.is_empty()
    }

    /// Whether `token` is the echo of a frame (`I` or `i`).
    pub fn is_frame_token(token: u8) -> bool {
        matches!(token, b'I' | b'i')
    }
}

/// What the reader thread passes on: a line, or why one was unreadable, or the port's end.
type Read = Result<(Instant, Result<Line, ProtocolError>), BittleError>;

/// A robot over a [`Link`] (a serial port, or an emulator in process). Opening sends
/// nothing; [`Robot::connect`] is the first write.
pub struct Robot {
    port: Box<dyn Link>,
    lines: Receiver<Read>,
    stop: Arc<AtomicBool>,
    dropped: Arc<AtomicUsize>,
    path: String,
    timeout: Duration,
    imu: VecDeque<(Instant, ImuLine)>,
    text: Vec<String>,
    noise: NoiseBudget,
    echoes: Echoes,
    answers: Vec<Answer>,
    last_answer: Instant,
    frames_sent: u64,
    last_frame_token: u8,
    identity: Option<Identity>,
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

/// The reader thread: bytes from `reader` to lines on `tx`, until `stop` or the port fails.
fn read_lines(
    mut reader: Box<dyn std::io::Read + Send>,
    tx: mpsc::SyncSender<Read>,
    stop: Arc<AtomicBool>,
    dropped: Arc<AtomicUsize>,
    name: String,
) {
    let mut buf = [0u8; 512];
    let mut lines = LineReader::new();
    while !stop.load(Ordering::Relaxed) {
        match reader.read(&mut buf) {
            Ok(0) => std::thread::sleep(Duration::from_millis(2)),
            Ok(n) => {
                for &b in &buf[..n] {
                    let Some(line) = lines.push(b) else { continue };
                    match tx.try_send(Ok((Instant::now(), line))) {
                        Ok(()) => {}
                        Err(TrySendError::Full(_)) => {
                            dropped.fetch_add(1, Ordering::Relaxed);
                        }
                        Err(TrySendError::Disconnected(_)) => return,
                    }
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => {
                let _ = tx.send(Err(BittleError::Serial {
                    path: name,
                    what: format!("read failed: {e}"),
                }));
                return;
            }
        }
    }
}

impl Robot {
    /// Opens `path` at 115200 baud; `timeout` is how long the robot may go without answering
    /// anything sent before it counts as gone.
    pub fn open(path: &str, timeout: Duration) -> Result<Robot, BittleError> {
        Robot::over(Box::new(SerialLink::open(path)?), timeout)
    }

    /// A robot reached through `link`; `timeout` as for [`Robot::open`].
    pub fn over(mut link: Box<dyn Link>, timeout: Duration) -> Result<Robot, BittleError> {
        let path = link.name().to_string();
        let reader = link.reader().map_err(|e| BittleError::Serial {
            path: path.clone(),
            what: e.to_string(),
        })?;
        let (tx, rx) = mpsc::sync_channel(LINE_QUEUE);
        let stop = Arc::new(AtomicBool::new(false));
        let dropped = Arc::new(AtomicUsize::new(0));
        let (stop_reader, dropped_reader, name) = (stop.clone(), dropped.clone(), path.clone());
        std::thread::Builder::new()
            .name("bittle-serial".into())
            .spawn(move || read_lines(reader, tx, stop_reader, dropped_reader, name))
            .map_err(|e| BittleError::Serial {
                path: path.clone(),
                what: format!("cannot start the reader thread: {e}"),
            })?;
        Ok(Robot {
            port: link,
            lines: rx,
            stop,
            dropped,
            path,
            timeout,
            imu: VecDeque::new(),
            text: Vec::new(),
            noise: NoiseBudget::default(),
            echoes: Echoes::default(),
            answers: Vec::new(),
            last_answer: Instant::now(),
            frames_sent: 0,
            last_frame_token: b'I',
            identity: None,
        })
    }

    /// The port's path.
    pub fn path(&self) -> &str {
        &self.path
    }

    /// How long the robot may go without answering before it counts as gone.
    pub fn timeout(&self) -> Duration {
        self.timeout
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
        self.command(&Command::Query).map_err(|e| match e {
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
        let id = Identity { model, version };
        self.identity = Some(id.clone());
        Ok(id)
    }

    /// What the robot said it is, once [`Robot::connect`] has succeeded.
    pub fn identity(&self) -> Option<&Identity> {
        self.identity.as_ref()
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

    /// Sends a setup command (`?`, `g…`, `k…`, `d`: each means the same sent twice) and waits
    /// for its echo, sending it again while none comes (an echo lost in line noise), for up to
    /// the timeout in all; returns how long the answer took.
    pub fn command(&mut self, cmd: &Command) -> Result<Duration, BittleError> {
        let token = echo_of(cmd);
        let start = Instant::now();
        // Long enough for the slowest setup move (balance from rest, about 0.4 s).
        let attempt = (self.timeout / 2).max(Duration::from_millis(50));
        loop {
            let sent = Instant::now();
            self.send(cmd)?;
            let deadline = (sent + attempt).min(start + self.timeout);
            while let Some(left) = deadline.checked_duration_since(Instant::now()) {
                if let Some(Line::Token(t)) = self.next_line(left)? {
                    if t == token {
                        self.last_answer = Instant::now();
                        return Ok(sent.elapsed());
                    }
                }
            }
            if start.elapsed() >= self.timeout {
                return Err(BittleError::NoAnswer {
                    path: self.path.clone(),
                    token: token as char,
                    waited: self.timeout,
                });
            }
        }
    }

    /// Sends one frame of joint targets without waiting, its token alternating `I` and `i`
    /// so its echo is told apart from a late one of the frame before; returns its number.
    pub fn send_frame(&mut self, pairs: Vec<(u8, i8)>) -> Result<u64, BittleError> {
        let cmd = if self.frames_sent.is_multiple_of(2) {
            Command::Indexed(pairs)
        } else {
            Command::IndexedAscii(pairs)
        };
        let token = cmd.token();
        self.send(&cmd)?;
        self.frames_sent += 1;
        self.last_frame_token = token;
        Ok(self.echoes.sent(token, Instant::now()))
    }

    /// Whether the last frame still waits for its echo.
    pub fn frame_pending(&self) -> bool {
        self.echoes.waiting()
    }

    /// Reads what has arrived (echoes matched, IMU kept), gives up on frames unanswered for
    /// `lost_after`, and fails once nothing sent has been answered for the timeout.
    pub fn poll_frames(&mut self, lost_after: Duration) -> Result<(), BittleError> {
        self.poll()?;
        self.echoes.expire(Instant::now(), lost_after);
        if self.frames_sent > 0 && self.last_answer.elapsed() > self.timeout {
            return Err(BittleError::NoAnswer {
                path: self.path.clone(),
                token: self.last_frame_token as char,
                waited: self.timeout,
            });
        }
        Ok(())
    }

    /// Frames answered since the last call (number and time to the echo).
    pub fn take_answers(&mut self) -> Vec<Answer> {
        std::mem::take(&mut self.answers)
    }

    /// What the link has seen go wrong: unreadable lines, lines dropped for a full queue,
    /// frames whose echo never came, echoes of frames already given up on.
    pub fn faults(&self) -> LinkFaults {
        LinkFaults {
            bad_lines: self.noise.total_bad,
            dropped_lines: self.dropped.load(Ordering::Relaxed),
            lost_echoes: self.echoes.lost,
            late_echoes: self.echoes.unmatched,
        }
    }

    fn reader_stopped(&self) -> BittleError {
        BittleError::Serial {
            path: self.path.clone(),
            what: "the reader stopped".into(),
        }
    }

    /// The next line within `wait` (`None`: none came, or it was unreadable and counted).
    fn next_line(&mut self, wait: Duration) -> Result<Option<Line>, BittleError> {
        match self.lines.recv_timeout(wait) {
            Ok(read) => self.take(read),
            Err(RecvTimeoutError::Timeout) => Ok(None),
            Err(RecvTimeoutError::Disconnected) => Err(self.reader_stopped()),
        }
    }

    /// Takes one thing the reader passed on: an unreadable line is counted against the noise
    /// budget, an echo matched, an IMU line kept.
    fn take(&mut self, read: Read) -> Result<Option<Line>, BittleError> {
        let (at, line) = read?;
        let line = match line {
            Ok(line) => line,
            Err(e) => {
                if !self.noise.line(false) {
                    return Err(BittleError::Noise {
                        path: self.path.clone(),
                        bad: self.noise.limit,
                        of: self.noise.window,
                        last: e.to_string(),
                    });
                }
                return Ok(None);
            }
        };
        self.noise.line(true);
        match &line {
            Line::Imu(imu) => {
                if self.imu.len() == IMU_KEPT {
                    self.imu.pop_front();
                }
                self.imu.push_back((at, *imu));
            }
            Line::Token(t) if Echoes::is_frame_token(*t) => {
                if let Some(answer) = self.echoes.received(*t, at) {
                    self.last_answer = at;
                    self.answers.push(answer);
                }
            }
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

    /// Reads what has already arrived, without waiting.
    pub fn poll(&mut self) -> Result<(), BittleError> {
        loop {
            match self.lines.try_recv() {
                Ok(read) => {
                    self.take(read)?;
                }
                Err(mpsc::TryRecvError::Empty) => return Ok(()),
                Err(mpsc::TryRecvError::Disconnected) => return Err(self.reader_stopped()),
            }
        }
    }

    /// IMU lines received since the last call, with their arrival times.
    pub fn take_imu(&mut self) -> Vec<(Instant, ImuLine)> {
        self.imu.drain(..).collect()
    }
}

/// What went wrong on the link without ending it (see [`Robot::faults`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkFaults {
    /// Lines that did not decode (dropped).
    pub bad_lines: usize,
    /// Lines dropped because the host did not read them in time.
    pub dropped_lines: usize,
    /// Frames whose echo never came.
    pub lost_echoes: usize,
    /// Echoes that answered no pending frame.
    pub late_echoes: usize,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_few_bad_lines_pass_and_a_bad_link_is_a_fault() {
        let mut b = NoiseBudget::new(8, 6);
        // One in three unreadable, for ever: never a fault.
        for i in 0..300 {
            assert!(b.line(i % 3 != 0), "line {i}");
        }
        // Six unreadable in a row: a fault at the sixth.
        let mut b = NoiseBudget::new(8, 6);
        for _ in 0..5 {
            assert!(b.line(false));
        }
        assert!(!b.line(false));
        assert_eq!(b.total_bad, 6);
    }

    #[test]
    fn an_echo_answers_its_own_frame_and_a_lost_one_is_counted() {
        let t0 = Instant::now();
        let ms = |n| t0 + Duration::from_millis(n);
        let mut e = Echoes::default();
        let a = e.sent(b'I', ms(0));
        assert_eq!(e.received(b'I', ms(30)).map(|x| x.seq), Some(a));
        // Frame 1 (`i`): its echo is lost; frame 2 (`I`) is answered. Frame 1 was answered
        // before it (the firmware answers in order), so it is counted lost.
        e.sent(b'i', ms(40));
        let c = e.sent(b'I', ms(60));
        let answer = e.received(b'I', ms(90)).unwrap();
        assert_eq!((answer.seq, answer.took), (c, Duration::from_millis(30)));
        assert_eq!(e.lost, 1);
        assert!(!e.waiting());
        // A late echo of a frame given up on acknowledges nothing, not the next frame.
        e.sent(b'i', ms(100));
        assert_eq!(e.expire(ms(400), Duration::from_millis(250)), 1);
        let d = e.sent(b'I', ms(410));
        assert_eq!(e.received(b'i', ms(420)), None);
        assert_eq!(e.unmatched, 1);
        assert_eq!(e.received(b'I', ms(440)).map(|x| x.seq), Some(d));
        assert_eq!(e.lost, 2);
    }
}
