//! `tinydt emulate`: the simulator behind a pseudo-terminal, answering OpenCat's serial
//! protocol as the firmware does, so `tinydt drive` (or Petoi's own tools) can be tried
//! without a robot.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use anyhow::Context;
use clap::Args;
use dt_bittle::{Emulator, EmulatorEvent, Event, FirmwareConfig, PtyLink, RunSummary, ServeUntil};

use crate::robot_args::RobotArgs;

/// `tinydt emulate`.
#[derive(Debug, Args)]
#[command(after_help = "\
A user without a robot runs, in one terminal:
    tinydt emulate --link /tmp/bittle
and in another:
    tinydt drive --port /tmp/bittle --policy trot --seconds 10 --out run.mcap

What is emulated (read from OpenCatEsp32's source): read_serial's framing, the token echo \
after each command, `I`/`i`/`L` moves with the firmware's interpolation (8 ms per frame, 2° \
per frame, so a 6° change is answered after ~32 ms), angleLimit clamping, the balance/up/rest/\
calib/zero postures with their random ±3° protective shift, `d` (rest; balancing off, and back \
on at the next command), `g` switches with IMU printing in print6Axis's format, `j`, `?`, \
buffer overflow and `Undefined token!`. Not emulated: gyro balancing's corrections, stored \
gaits (`kwkF` is acknowledged, nothing moves), servos going limp after `d`.")]
pub struct EmulateArgs {
    /// Path of the symlink to the emulated serial port (a pseudo-terminal); give it to `drive
    /// --port`. Replaced if it is a stale symlink.
    #[arg(long, value_name = "PATH")]
    pub link: PathBuf,
    /// Lines per second of the streamed IMU (`gP`). 5 is the slowest stock firmware; newer
    /// OpenCatEsp32 builds stream faster.
    #[arg(long, value_name = "HZ", default_value_t = dt_bittle::DEFAULT_IMU_RATE_HZ,
          value_parser = parse_rate)]
    pub imu_rate: f32,
    /// Seed of the episode (randomisation, unless --no-randomization) and of the postures'
    /// protective shift.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Exit after the first drive ends with a rest (`d`) and the host has then sent nothing
    /// for a second (a rest sent again, its echo lost in line noise, is answered).
    #[arg(long)]
    pub once: bool,
    /// Write every drive's summary (return, displacement, speed, frames) to this JSON file
    /// at exit.
    #[arg(long, value_name = "FILE")]
    pub summary: Option<PathBuf>,
    /// For testing drivers: stop answering after this many commands, like a robot whose
    /// cable was pulled.
    #[arg(long, value_name = "N")]
    pub silent_after: Option<usize>,
    /// For testing drivers: after this many commands, print one line of line noise.
    #[arg(long, value_name = "N")]
    pub garble_after: Option<usize>,
    /// For testing drivers: a random byte before each byte the robot prints with this
    /// probability (0.01: 1%), like a noisy cable; seeded by --seed.
    #[arg(long, value_name = "P", default_value_t = 0.0, value_parser = parse_noise)]
    pub noise: f32,
    /// Print each drive's summary as a JSON line on stdout.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub robot: RobotArgs,
}

fn parse_noise(s: &str) -> Result<f32, String> {
    crate::drive::parse_within(s, 0.0, 0.5, "(a probability)").map(|v| v as f32)
}

fn parse_rate(s: &str) -> Result<f32, String> {
    crate::drive::parse_within(s, 0.1, 1000.0, "Hz").map(|v| v as f32)
}

/// Runs `tinydt emulate`.
pub fn run(args: &EmulateArgs) -> anyhow::Result<()> {
    let (model, mut config) = args.robot.load()?;
    // The firmware boots into rest.
    config.initial_pose = dt_bittle::joints::degrees_to_action(&dt_bittle::joints::REST_DEG);
    let env = dt_sim::Env::new(model, config).context("emulated robot")?;
    let firmware = FirmwareConfig {
        imu_rate_hz: args.imu_rate,
        seed: args.seed,
        silent_after: args.silent_after,
        garble_after: args.garble_after,
        ..FirmwareConfig::default()
    };
    let mut emulator = Emulator::new(env, firmware, args.seed)?;
    let mut link = PtyLink::create(&args.link)?;
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    ctrlc::set_handler(move || s.store(true, std::sync::atomic::Ordering::Relaxed))
        .context("cannot install the Ctrl-C handler")?;
    eprintln!(
        "emulating a Bittle ({} servos) on {} → {}; Ctrl-C stops",
        format!("{:?}", args.robot.servo).to_lowercase(),
        link.link().display(),
        link.slave_path().display()
    );
    let until = if args.once {
        ServeUntil::FirstRest
    } else {
        ServeUntil::Stopped
    };
    let mut clamped = 0usize;
    let json = args.json;
    let mut on_event = |t: u64, e: &EmulatorEvent| {
        if let EmulatorEvent::Firmware(Event::Clamped) = e {
            clamped += 1;
        } else {
            report_event(t, e, json);
        }
    };
    let mut noise = dt_bittle::LineNoise::new(args.noise, args.seed);
    let served = dt_bittle::serve(
        &mut emulator,
        &mut link,
        until,
        &mut noise,
        &stop,
        &mut on_event,
    );
    drop(link);
    if clamped > 0 {
        eprintln!("{clamped} moves had angles clamped to the firmware's limits");
    }
    served?;
    if let Some(path) = &args.summary {
        let mut runs: Vec<RunSummary> = emulator.finished().to_vec();
        if let Some(current) = emulator.current() {
            runs.push(current);
        }
        dt_study::records::write_json(path, &runs)?;
    }
    Ok(())
}

/// What the emulator prints of `e`, which happened at `t` (ms).
fn report_event(t: u64, e: &EmulatorEvent, json: bool) {
    let s = t as f64 / 1e3;
    match e {
        EmulatorEvent::Firmware(Event::Clamped | Event::Command { .. }) => {}
        EmulatorEvent::Firmware(Event::NotEmulated(what)) => {
            eprintln!("{s:>8.3} s: {what}: acknowledged, not emulated")
        }
        EmulatorEvent::Firmware(Event::Undefined(tok)) => {
            eprintln!("{s:>8.3} s: undefined token {:?}", *tok as char)
        }
        EmulatorEvent::Firmware(Event::Overflow(tok)) => eprintln!(
            "{s:>8.3} s: `{}` command overflowed the firmware's buffer: dropped",
            *tok as char
        ),
        EmulatorEvent::Firmware(Event::WentSilent) => {
            eprintln!("{s:>8.3} s: stopped answering (--silent-after)")
        }
        EmulatorEvent::DriveEnded(run) => {
            if let Err(e) = print_drive(run, json) {
                eprintln!("{e:#}");
            }
        }
    }
}

fn print_drive(run: &RunSummary, json: bool) -> anyhow::Result<()> {
    if json {
        println!("{}", dt_study::records::to_json_line(run)?);
    } else {
        eprintln!(
            "drive: {:.2} s, {} frames, return {:.1}, forward {:+.3} m ({:.3} m/s){}",
            run.seconds,
            run.frames,
            run.episode_return,
            run.forward_displacement,
            run.forward_speed,
            if run.fell { ", fell" } else { "" }
        );
    }
    Ok(())
}
