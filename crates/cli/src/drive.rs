//! `tinydt drive`: a policy on a real Bittle (or `tinydt emulate`) over OpenCat's serial
//! protocol, logged as MCAP with the simulator's topics.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use clap::Args;
use dt_bittle::{DriveStep, DriveSummary, Driver, DriverConfig, Robot};
use dt_expert::{EpisodeMeta, EpisodeWriter, StepRecord};
use dt_sim::{Policy, RewardConfig, StepInfo};
use serde::Serialize;

use crate::model_policy::PolicyArgs;
use crate::robot_args::RobotArgs;

/// `tinydt drive`.
#[derive(Debug, Args)]
#[command(after_help = "\
Sequence: open the port (nothing is sent until the robot answers `?` as a Bittle), `gb` \
(gyro balancing off: with it on the firmware adds its own corrections to every target), \
`kbalance`, `gP` (stream the IMU), then one binary `I` frame of the 8 leg joints per control \
period (50 Hz), each clamped to the firmware's angle limits and to --max-step degrees from \
the last, alternating `I` and its ASCII twin `i` so each echo is matched to its own frame, \
the next sent once the last is answered. A line that does not decode (line noise, a boot \
glitch) is dropped and counted, and a frame whose echo was lost is given up on after its \
interpolation time; drive gives up only when 48 of the last 64 lines are unreadable. At the \
end, on Ctrl-C, or when the robot answers nothing for --timeout-ms, it sends `d` (rest) and \
exits; faults exit non-zero.

What a learned policy receives from a stock firmware: the IMU as OpenCat prints it, \
acceleration and yaw/pitch/roll, at a few lines per second (5 Hz on the slowest builds), no \
angular rates and no velocity. So its state has rates differenced from successive angles \
and the velocity of dt-runtime's on-board estimator (--imu estimated in the simulator) run \
here on those and the commanded joints, mostly leg odometry: stale next to the 50 Hz IMU the \
simulator trained it on. To do better it would need a firmware that streams the IMU with rates at the control rate, or the \
policy running on the board itself (dt-runtime's C ABI). The built-in gaits (stand, trot, \
expert) are open loop and do not care.

The firmware interpolates each frame in 8 ms steps of 2°, so a frame changing a joint by 6° \
is answered after ~32 ms: a fast gait gets fewer than 50 frames a second. Missed periods hold \
the last frame; time-based gaits keep their phase by the clock.")]
pub struct DriveArgs {
    /// Serial port of the robot (`/dev/ttyUSB0`, `/dev/rfcomm0`, or `tinydt emulate`'s --link).
    #[arg(long, value_name = "DEV")]
    pub port: String,
    #[arg(long, value_name = "NAME|FILE", help = crate::model_policy::POLICY_HELP)]
    pub policy: String,
    #[command(flatten)]
    pub what: PolicyArgs,
    /// Seconds to drive.
    #[arg(long, default_value_t = 10.0, value_parser = parse_seconds)]
    pub seconds: f64,
    /// Log the run as MCAP (the topics of a simulated episode).
    #[arg(long, value_name = "RUN.mcap")]
    pub out: Option<PathBuf>,
    /// Largest change of any joint per frame (degrees). The firmware itself moves at most 2°
    /// per 8 ms toward a frame; 30 lets a trot through (its knees need ~14° per ~50 ms frame)
    /// and stops a wild jump.
    #[arg(long, default_value_t = 30, value_parser = clap::value_parser!(u16).range(1..=90))]
    pub max_step: u16,
    /// How long the robot may take to answer a command before `drive` gives up (ms).
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(50..=1000))]
    pub timeout_ms: u64,
    /// How long to wait for the boot banner after opening the port (s): opening the BiBoard's
    /// USB port resets it.
    #[arg(long, default_value_t = 2.5, value_parser = parse_boot_wait)]
    pub boot_wait: f64,
    /// Serve the run live to Foxglove at ADDR (as `eval --live`) [default address:
    /// 127.0.0.1:8765].
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = crate::live::DEFAULT_ADDR)]
    pub live: Option<String>,
    /// Allow a --live address other than loopback (as `eval --live-public`).
    #[arg(long)]
    pub live_public: bool,
    /// A web page allowed to connect to --live from a browser (as `eval --live-origin`).
    #[arg(long, value_name = "ORIGIN")]
    pub live_origin: Vec<String>,
    /// Print the run's summary as one JSON line on stdout.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub robot: RobotArgs,
}

/// A number `s` within `lo..=hi` (`unit` names it in the error).
pub fn parse_within(s: &str, lo: f64, hi: f64, unit: &str) -> Result<f64, String> {
    let v: f64 = s.parse().map_err(|_| format!("{s:?} is not a number"))?;
    if v.is_finite() && (lo..=hi).contains(&v) {
        Ok(v)
    } else {
        Err(format!("{v}: give {lo} to {hi} {unit}"))
    }
}

fn parse_seconds(s: &str) -> Result<f64, String> {
    parse_within(s, 0.02, 3600.0, "seconds")
}

fn parse_boot_wait(s: &str) -> Result<f64, String> {
    parse_within(s, 0.0, 30.0, "seconds")
}

/// What `drive --json` prints: the driver's summary and the policy.
#[derive(Debug, Serialize)]
struct Printed<'a> {
    /// The policy.
    policy: &'a str,
    #[serde(flatten)]
    summary: &'a DriveSummary,
}

/// `[x, y, z, w]` of yaw, pitch, roll (degrees; z, then y, then x).
fn quaternion(ypr: [f32; 3]) -> [f32; 4] {
    let [y, p, r] = ypr.map(|a| a.to_radians() / 2.0);
    let (sy, cy) = y.sin_cos();
    let (sp, cp) = p.sin_cos();
    let (sr, cr) = r.sin_cos();
    [
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    ]
}

/// What the log and the live view show of the robot at a step: the commanded joints (the
/// stock firmware measures none) and the body tilted by the IMU's angles at the standing
/// height.
fn robot_info(record: &StepRecord, ypr: [f32; 3]) -> StepInfo {
    StepInfo {
        time: record.step as f32 * 0.02,
        step: record.step,
        base_position: [0.0, 0.0, STANDING_HEIGHT],
        base_orientation: quaternion(ypr),
        joint_positions: record.action,
        applied_action: record.action,
        ..StepInfo::default()
    }
}

/// Hip height in the balance pose (m, `bittle-facts.md`).
const STANDING_HEIGHT: f32 = 0.087;

/// Where each step goes: the log and the live view.
struct Outputs<'a> {
    log: Option<&'a mut DriveLog>,
    live: Option<&'a crate::live::Live>,
}

impl Outputs<'_> {
    fn step(&mut self, step: &DriveStep) -> anyhow::Result<()> {
        let record = &StepRecord {
            step: step.step,
            state: step.state,
            action: step.action,
            reward: step.reward,
        };
        let info = robot_info(record, step.ypr);
        if let Some(live) = self.live {
            live.show(0, record, &info, false);
        }
        if let Some(log) = self.log.as_deref_mut() {
            log.step(record, &info)?;
        }
        Ok(())
    }
}

/// The MCAP log of a drive: the simulator's episode writer, with what the robot reported.
struct DriveLog {
    writer: Option<EpisodeWriter<dt_files::AtomicFile>>,
    path: PathBuf,
}

impl DriveLog {
    fn create(
        path: &Path,
        robot: &RobotArgs,
        model: &std::sync::Arc<dt_sim::RobotModel>,
        policy: &str,
    ) -> anyhow::Result<DriveLog> {
        let file = dt_files::AtomicFile::create(path)
            .with_context(|| format!("{}: cannot create", path.display()))?;
        let config = serde_json::json!({
            "source": "robot",
            "policy": policy,
            "servo": format!("{:?}", robot.servo).to_lowercase(),
            "note": "joint positions are the commanded angles (the stock firmware measures none); \
                     the body pose is the IMU's yaw/pitch/roll at the standing height",
        });
        let writer = EpisodeWriter::new(file, model.clone(), &robot.urdf_text()?, &config, 0.02)
            .with_context(|| format!("{}", path.display()))?;
        Ok(DriveLog {
            writer: Some(writer),
            path: path.to_path_buf(),
        })
    }

    fn step(&mut self, record: &StepRecord, info: &StepInfo) -> anyhow::Result<()> {
        if let Some(w) = &mut self.writer {
            w.write_step(record, info)
                .with_context(|| format!("{}", self.path.display()))?;
        }
        Ok(())
    }

    fn finish(mut self, meta: &EpisodeMeta) -> anyhow::Result<()> {
        if let Some(w) = self.writer.take() {
            w.finish(meta)
                .with_context(|| format!("{}", self.path.display()))?
                .commit()
                .with_context(|| format!("{}: cannot write", self.path.display()))?;
        }
        Ok(())
    }
}

/// Runs `tinydt drive`.
pub fn run(args: &DriveArgs) -> anyhow::Result<()> {
    let (model, env_config) = args.robot.load()?;
    // Everything that can fail on the host is checked before the port is opened.
    let what = args.what.run(&args.policy, false)?;
    let loaded = dt_eval::LoadedPolicy::load(&what, &model, &env_config)?;
    let mut policy = loaded.policy()?;
    drive(args, &model, policy.as_mut())
}

fn drive(
    args: &DriveArgs,
    model: &std::sync::Arc<dt_sim::RobotModel>,
    policy: &mut dyn Policy,
) -> anyhow::Result<()> {
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    ctrlc::set_handler(move || s.store(true, Ordering::Relaxed))
        .context("cannot install the Ctrl-C handler")?;
    // The log's file first: a path that cannot be written fails before the robot is touched.
    let mut log = match &args.out {
        Some(path) => Some(DriveLog::create(path, &args.robot, model, &args.policy)?),
        None => None,
    };
    let live_args = crate::live::LiveArgs {
        live: args.live.clone(),
        realtime: false,
        live_public: args.live_public,
        live_origin: args.live_origin.clone(),
    };
    let live = crate::live::Live::start(
        &live_args,
        args.robot.model()?,
        &args.robot.urdf_text()?,
        0.02,
    )?;
    let timeout = Duration::from_millis(args.timeout_ms);
    let mut robot = Robot::open(&args.port, timeout)?;
    let id = robot.connect(Duration::from_secs_f64(args.boot_wait))?;
    eprintln!(
        "connected: {} (firmware {}) on {}",
        id.model, id.version, args.port
    );
    let driver = Driver {
        config: DriverConfig {
            seconds: args.seconds,
            max_step: args.max_step,
            ..DriverConfig::default()
        },
    };
    let reward = RewardConfig::of_kind(args.robot.reward.into());
    let mut pilot = dt_eval::SimPilot::new(&args.policy, policy, reward);
    let mut out = Outputs {
        log: log.as_mut(),
        live: live.as_ref(),
    };
    let mut on_step = |step: &DriveStep| out.step(step).map_err(Into::into);
    let outcome = driver.run(&mut robot, &mut pilot, &stop, &mut on_step);
    let summary = outcome.summary;
    if let Some(log) = log {
        let meta = EpisodeMeta {
            index: 0,
            seed: 0,
            gait: args.policy.clone(),
            velocity: args.what.velocity,
            action_noise: 0.0,
            static_friction: 0.0,
            dynamic_friction: 0.0,
            episode_return: summary.estimated_return,
            length: summary.periods,
            fell: false,
            forward_speed: 0.0,
            dt: 0.02,
        };
        log.finish(&meta)?;
    }
    print_summary(args, &summary)?;
    match outcome.result {
        Err(e) => Err(anyhow::Error::from(e).context("drive stopped; the robot was sent to rest")),
        Ok(()) if outcome.stopped => {
            eprintln!("stopped by Ctrl-C; the robot rests");
            Ok(())
        }
        Ok(()) => outcome
            .rest
            .map_err(|e| anyhow::anyhow!("{e}").context("the robot did not acknowledge rest")),
    }
}

/// The summary as one JSON line (`--json`) or a few lines on stderr.
fn print_summary(args: &DriveArgs, summary: &DriveSummary) -> anyhow::Result<()> {
    if args.json {
        let printed = Printed {
            policy: &args.policy,
            summary,
        };
        println!("{}", dt_study::records::to_json_line(&printed)?);
        return Ok(());
    }
    eprintln!(
        "{:.1} s, {} frames in {} periods ({} held), answers median {:.1} ms / max {:.1} ms, \
         {} IMU lines, {} clamped; ended: {}",
        summary.seconds,
        summary.frames,
        summary.periods,
        summary.held,
        summary.answer_ms_median,
        summary.answer_ms_max,
        summary.imu_lines,
        summary.clamped,
        summary.ended
    );
    if summary.bad_lines + summary.lost_echoes + summary.dropped_lines > 0 {
        eprintln!(
            "line noise: {} unreadable lines dropped, {} echoes lost, {} late, {} lines \
             dropped unread",
            summary.bad_lines, summary.lost_echoes, summary.late_echoes, summary.dropped_lines
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quaternion_matches_the_emulators_angles() {
        for ypr in [[0.0, 0.0, 0.0], [30.0, -10.0, 5.0], [-120.0, 20.0, -40.0]] {
            let back = dt_bittle::yaw_pitch_roll(quaternion(ypr));
            for i in 0..3 {
                assert!((back[i] - ypr[i]).abs() < 1e-3, "{ypr:?} → {back:?}");
            }
        }
    }
}
