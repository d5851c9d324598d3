//! dt-bittle: the link to a real Petoi Bittle running Petoi's OpenCat firmware (OpenCatEsp32
//! on the BiBoard), and an emulator of that firmware over the simulator for trying it all
//! without a robot.
//!
//! - [`protocol`]: commands, the firmware's framing and the lines it prints, as pure
//!   functions ([`Command::encode`], [`CommandReader`], [`parse_line`]).
//! - [`joints`]: our 8 joints in radians ↔ the firmware's indices 8–15 in degrees, its angle
//!   limits and postures.
//! - [`Link`]: the bytes to a robot, a serial port ([`SerialLink`]) or an in-process pipe
//!   ([`memory_link`]) to an emulator.
//! - [`Robot`]: OpenCat over a link; opening sends nothing, [`Robot::connect`] asks `?` and
//!   checks a Bittle answers.
//! - [`observe`]: the state a host-side policy can build from the stock firmware's IMU lines.
//! - [`Driver`]: the 50 Hz control loop over a [`Robot`], with a [`Pilot`] choosing actions:
//!   clamps, timeouts, holds, rest on exit.
//! - [`Firmware`]: the firmware's behaviour on a millisecond clock, without any physics.
//! - With the `emulator` feature: `Emulator` (the firmware in front of dt-sim's `Env`),
//!   served in real time by `serve` on a pseudo-terminal (`PtyLink`, Unix) or the robot's
//!   end of a [`memory_link`].
//!
//! Without `emulator` the crate needs serialport and dt-runtime (no_std, libm) only: no
//! simulator, no rapier, no Unix-only code.
//!
//! Read from OpenCatEsp32 at commit 9cac32e (`src/moduleManager.h` `read_serial`,
//! `src/reaction.h`, `src/motion.h` `transform`/`calibratedPWM`, `src/imu.h` `print6Axis`,
//! `src/OpenCat.h` tokens and `angleLimit`, `src/InstinctBittleESP.h` postures).

mod driver;
#[cfg(feature = "emulator")]
pub mod emulator;
pub mod firmware;
pub mod joints;
mod link;
pub mod observe;
pub mod protocol;
#[cfg(all(unix, feature = "emulator"))]
mod pty;
mod robot;

pub use driver::{
    lost_after, DriveError, DriveOutcome, DriveStep, DriveSummary, Driver, DriverConfig, Pilot,
    StepError, CONTROL_DT,
};
#[cfg(feature = "emulator")]
pub use emulator::{
    serve, yaw_pitch_roll, Emulator, EmulatorEvent, LineNoise, RunSummary, ServeUntil,
};
pub use firmware::{Event, Firmware, FirmwareConfig, DEFAULT_IMU_RATE_HZ};
pub use link::{memory_link, Endpoint, Link, MemoryEndpoint, MemoryLink, SerialLink, READ_WAIT};
pub use observe::ImuObserver;
pub use protocol::{
    parse_line, Command, CommandReader, ImuLine, Line, LineReader, ProtocolError, Sensor,
};
#[cfg(all(unix, feature = "emulator"))]
pub use pty::PtyLink;
pub use robot::{echo_of, Answer, Echoes, Identity, LinkFaults, NoiseBudget, Robot};

use std::path::PathBuf;
use std::time::Duration;

/// What can go wrong on the link.
#[derive(Debug, thiserror::Error)]
pub enum BittleError {
    /// The serial port cannot be opened, read or written.
    #[error("{path}: {what}")]
    Serial {
        /// The port.
        path: String,
        /// What failed.
        what: String,
    },
    /// The robot did not acknowledge a command in time.
    #[error("{path}: no answer to `{token}` within {waited:?}: the robot stopped answering (cable, battery, or it reset)")]
    NoAnswer {
        /// The port.
        path: String,
        /// The echo waited for.
        token: char,
        /// For how long.
        waited: Duration,
    },
    /// Whatever is on the port is not a Bittle running OpenCat.
    #[error("{path}: not a Bittle running OpenCat: {why}")]
    NotABittle {
        /// The port.
        path: String,
        /// What it did instead.
        why: String,
    },
    /// The firmware refused a command.
    #[error("{path}: the firmware refused a command: {what}")]
    Refused {
        /// The port.
        path: String,
        /// Its message.
        what: String,
    },
    /// A command that cannot be encoded, or a line that does not decode.
    #[error(transparent)]
    Protocol(#[from] ProtocolError),
    /// Most recent lines from the robot were unreadable: not a glitch but a bad link.
    #[error("{path}: {bad} of the last {of} lines from the robot were unreadable (the wrong baud rate, a failing cable or connector); the last: {last}")]
    Noise {
        /// The port.
        path: String,
        /// Unreadable lines in the window.
        bad: usize,
        /// The window, in lines.
        of: usize,
        /// The last unreadable line's fault.
        last: String,
    },
    /// The emulator's pseudo-terminal.
    #[error("{}: {what}", path.display())]
    Link {
        /// The symlink or terminal.
        path: PathBuf,
        /// What failed.
        what: String,
    },
    /// The simulator behind the emulator.
    #[cfg(feature = "emulator")]
    #[error("simulator: {0}")]
    Sim(#[from] dt_sim::SimError),
}
