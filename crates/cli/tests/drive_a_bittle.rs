//! `tinydt drive` against `tinydt emulate`: a policy on a (emulated) Bittle over OpenCat's
//! serial protocol.

mod common;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::{drive_command, fails_with, workdir as scratch, Emulated};

/// The tests run drive and emulate in real time: one at a time, so none slows another's clock.
static REAL_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    REAL_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

fn drive(port: &str, extra: &[&str]) -> std::process::Output {
    drive_command(port)
        .args(extra)
        .output()
        .expect("tinydt drive runs")
}

/// The open-loop trot's return in the simulator itself, from balance, for `steps` periods.
fn in_process_trot(steps: usize) -> (f64, f64) {
    let mut env =
        dt_sim::Env::bittle(dt_sim::EnvConfig::deterministic().with_max_steps(steps)).unwrap();
    env.reset(0);
    let trot = dt_sim::Trot::default();
    let (mut total, mut x) = (0.0, 0.0);
    for k in 0..steps {
        let step = env.step(&trot.at(k as f32 * 0.02)).unwrap();
        total += step.reward as f64;
        x = step.info.base_position[0] as f64;
        if step.done {
            break;
        }
    }
    (total, x)
}

#[test]
fn drive_walks_the_trot_on_the_emulator_as_far_as_in_process() {
    let _clock = one_at_a_time();
    let dir = scratch("drive-trot");
    let robot = Emulated::start(&dir, &[]);
    let log = dir.join("run.mcap");
    let out = drive(
        robot.port(),
        &[
            "--policy",
            "trot",
            "--seconds",
            "10",
            "--json",
            "--out",
            log.to_str().unwrap(),
        ],
    );
    let summary = common::ok(&out);
    let (err, drives) = robot.finish();
    assert!(
        !err.contains("undefined") && !err.contains("overflow"),
        "{err}"
    );
    let run = &drives[0];
    let frames = summary["frames"].as_u64().unwrap();
    assert!(frames > 50, "{summary}");
    // Every frame drive sent was read as one frame by the firmware.
    assert_eq!(
        run["frames"].as_u64().unwrap(),
        frames,
        "{run} vs {summary}"
    );
    let steps = run["control_steps"].as_u64().unwrap() as usize;
    let emulated = run["episode_return"].as_f64().unwrap();
    let (reference, x) = in_process_trot(steps);
    eprintln!("emulated {run}; in-process return {reference:.1}, x {x:.3} over {steps} steps");
    assert!(run["forward_displacement"].as_f64().unwrap() > 0.2, "{run}");
    assert!(
        (emulated - reference).abs() <= 0.10 * reference,
        "return {emulated:.1} on the emulator vs {reference:.1} in-process"
    );
    // The log opens like a simulated episode.
    let info = common::ok(&common::tinydt(&[
        "inspect",
        log.to_str().unwrap(),
        "--json",
    ]));
    let text = info.to_string();
    for topic in [
        "/tf",
        "/dt/step",
        "/bittle/joints",
        "/bittle/imu",
        "/robot_description",
    ] {
        assert!(text.contains(topic), "{topic} missing: {text}");
    }
}

#[test]
fn a_robot_that_stops_answering_stops_drive_within_a_second() {
    let _clock = one_at_a_time();
    let dir = scratch("drive-silent");
    // ?, gb, kbalance, gP and three frames, then nothing.
    let robot = Emulated::start(&dir, &["--silent-after", "7"]);
    let t = Instant::now();
    let out = drive(robot.port(), &["--policy", "trot", "--seconds", "30"]);
    let took = t.elapsed();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("no answer to `I` within 1s") || err.contains("no answer to `i` within 1s"),
        "{err}"
    );
    assert!(err.contains("sent to rest"), "{err}");
    // Setup (balance ~0.4 s, settling 0.5 s) plus three frames plus the 1 s timeout.
    assert!(took < Duration::from_secs(4), "took {took:?}");
}

#[test]
fn ports_that_are_missing_or_not_a_bittle_are_refused_before_anything_is_sent() {
    let _clock = one_at_a_time();
    fails_with(
        &drive("/dev/does-not-exist", &["--policy", "stand"]),
        "no such serial port",
    );
    let dir = scratch("drive-mute");
    let robot = Emulated::start(&dir, &["--silent-after", "0"]);
    fails_with(
        &drive(robot.port(), &["--policy", "stand"]),
        "not a Bittle running OpenCat: no answer to `?`",
    );
    fails_with(
        &drive(robot.port(), &["--policy", "walk.bin"]),
        "expected stand, trot, expert",
    );
}

#[test]
fn a_learned_policy_drives_the_emulated_robot_through_the_runtime_and_candle() {
    let _clock = one_at_a_time();
    let dir = scratch("drive-learned");
    let (checkpoint, blob) = common::int4_blob(&dir);
    for policy in [&blob, &checkpoint] {
        let robot = Emulated::start(&dir, &["--imu-rate", "50"]);
        let out = drive(
            robot.port(),
            &[
                "--policy",
                policy.to_str().unwrap(),
                "--seconds",
                "1",
                "--json",
            ],
        );
        let summary = common::ok(&out);
        assert!(summary["frames"].as_u64().unwrap() > 5, "{summary}");
        // At 50 Hz streaming the policy saw IMU lines the whole second.
        assert!(summary["imu_lines"].as_u64().unwrap() > 30, "{summary}");
        assert_eq!(summary["ended"], "done");
        let (_, drives) = robot.finish();
        assert_eq!(drives[0]["frames"], summary["frames"]);
    }
}

#[test]
fn line_noise_does_not_stop_a_20_second_drive() {
    let _clock = one_at_a_time();
    let dir = scratch("drive-noise");
    // A burst of noise after 8 commands and a random byte before 1% of all the robot prints,
    // with the IMU streamed at 50 Hz (the old reader ended on the first unreadable line).
    let noise = [
        "--garble-after",
        "8",
        "--noise",
        "0.01",
        "--imu-rate",
        "50",
        "--seed",
        "3",
    ];
    let robot = Emulated::start(&dir, &noise);
    let out = drive(
        robot.port(),
        &["--policy", "trot", "--seconds", "20", "--json"],
    );
    let summary = common::ok(&out);
    assert_eq!(summary["ended"], "done", "{summary}");
    assert!(summary["seconds"].as_f64().unwrap() >= 19.9, "{summary}");
    // The noise was there, and was survived: unreadable lines dropped, lost echoes given up.
    assert!(summary["bad_lines"].as_u64().unwrap() > 20, "{summary}");
    assert!(summary["lost_echoes"].as_u64().unwrap() > 0, "{summary}");
    let frames = summary["frames"].as_u64().unwrap();
    assert!(frames > 150, "{summary}");
    assert!(summary["imu_lines"].as_u64().unwrap() > 500, "{summary}");
    let (_, drives) = robot.finish();
    // Every frame sent reached the firmware (the noise is on the robot's side of the line),
    // and the rest at the end did too.
    assert_eq!(drives[0]["frames"].as_u64().unwrap(), frames, "{drives}");
}

#[test]
fn the_emulator_answers_a_rest_sent_again_after_its_echo_was_lost() {
    // A host whose rest echo was lost in line noise sends `d` again; `emulate --once` must
    // still be there to answer it (it used to end 50 ms after the first rest, and the host's
    // resend met a closed port: the noisy drive above failed now and then).
    let _clock = one_at_a_time();
    let dir = scratch("drive-rest-again");
    let robot = Emulated::start(&dir, &[]);
    let out = drive(robot.port(), &["--policy", "stand", "--seconds", "1"]);
    common::ok_text(&out);
    // The host's resend comes half its timeout (at most 0.5 s) after the first rest.
    std::thread::sleep(Duration::from_millis(400));
    let mut port = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .open(robot.port())
        .expect("the emulator's terminal is still there");
    use std::io::{Read, Write};
    port.write_all(b"d\n").unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut b = [0u8; 256];
        while let Ok(n) = port.read(&mut b) {
            if n == 0 || tx.send(b[..n].to_vec()).is_err() {
                break;
            }
        }
    });
    let t = Instant::now();
    let mut heard = Vec::new();
    while !heard.windows(2).any(|w| w == b"d\n" || w == b"d\r") {
        let left = Duration::from_secs(2).saturating_sub(t.elapsed());
        match rx.recv_timeout(left) {
            Ok(bytes) => heard.extend(bytes),
            Err(_) => panic!("no echo of the second rest: {heard:?}"),
        }
    }
    let (_, drives) = robot.finish();
    assert!(!drives.as_array().unwrap().is_empty(), "{drives}");
}

#[test]
fn a_link_of_mostly_noise_is_refused_in_one_line_and_rests_the_robot() {
    let _clock = one_at_a_time();
    let dir = scratch("drive-garbage");
    let robot = Emulated::start(&dir, &["--noise", "0.5", "--imu-rate", "50"]);
    let t = Instant::now();
    let out = drive(robot.port(), &["--policy", "stand", "--seconds", "30"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("lines from the robot were unreadable") || err.contains("not a Bittle"),
        "{err}"
    );
    assert!(
        t.elapsed() < Duration::from_secs(10),
        "took {:?}",
        t.elapsed()
    );
    drop(robot);
}

#[test]
fn ctrl_c_rests_the_robot_and_exits_cleanly() {
    let _clock = one_at_a_time();
    let dir = scratch("drive-ctrl-c");
    let robot = Emulated::start(&dir, &[]);
    let child = drive_command(robot.port())
        .args(["--policy", "trot", "--seconds", "30"])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(3));
    let t = Instant::now();
    let kill = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let out = child.wait_with_output().unwrap();
    assert!(
        t.elapsed() < Duration::from_secs(2),
        "took {:?} to stop",
        t.elapsed()
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("stopped by Ctrl-C"), "{err}");
    let (_, drives) = robot.finish();
    let seconds = drives[0]["seconds"].as_f64().unwrap();
    assert!((1.0..5.0).contains(&seconds), "{drives}");
}
