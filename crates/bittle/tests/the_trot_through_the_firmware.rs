//! The open-loop trot sent through the emulated firmware the way `tinydt drive` sends it (one
//! `I` frame, then wait for the echo, then the frame of the current period), on the
//! firmware's own clock: no wall clock, so the numbers are exact and repeatable.

use dt_bittle::joints::{
    action_to_degrees, clamp_frame, degrees_to_action, OPENCAT_INDEX, REST_DEG,
};
use dt_bittle::{Command, Emulator, FirmwareConfig};
use dt_sim::{Env, EnvConfig, ServoConfig, Trot};

const SECONDS: u64 = 6;

fn config(servo: ServoConfig) -> EnvConfig {
    EnvConfig {
        servo,
        ..EnvConfig::deterministic()
    }
}

/// Return and forward displacement of the trot in the simulator itself.
fn in_process(servo: ServoConfig) -> (f64, f64) {
    let mut env = Env::bittle(config(servo)).unwrap();
    env.reset(0);
    let trot = Trot::default();
    let mut total = 0.0;
    for k in 0..(SECONDS * 50) {
        total += env.step(&trot.at(k as f32 * 0.02)).unwrap().reward as f64;
    }
    (total, env.info().base_position[0] as f64)
}

/// The same through the firmware, frames paced by its echoes, each clamped to `max_step`.
fn through_firmware(servo: ServoConfig, max_step: i16) -> (f64, f64, usize) {
    let env = Env::bittle(EnvConfig {
        initial_pose: degrees_to_action(&REST_DEG),
        ..config(servo)
    })
    .unwrap();
    let mut e = Emulator::new(env, FirmwareConfig::default(), 0).unwrap();
    let mut t = 0;
    let answered = |e: &mut Emulator, cmd: &Command, t: &mut u64| {
        e.receive(&cmd.encode().unwrap());
        let echo = dt_bittle::echo_of(cmd) as char;
        loop {
            *t += 1;
            e.advance_to(*t).unwrap();
            if String::from_utf8_lossy(&e.take_output()).contains(echo) {
                return;
            }
        }
    };
    answered(&mut e, &Command::Gyro("b".into()), &mut t);
    answered(&mut e, &Command::Skill("balance".into()), &mut t);
    t += 1000;
    e.advance_to(t).unwrap();
    let start = t;
    let trot = Trot::default();
    let mut previous = [30i16; 8];
    while t < start + SECONDS * 1000 {
        let period = (t - start) / 20;
        let target = action_to_degrees(&trot.at(period as f32 * 0.02));
        let (frame, _) = clamp_frame(&previous, &target, max_step);
        previous = frame.map(|d| d as i16);
        let pairs = (0..8).map(|i| (OPENCAT_INDEX[i], frame[i])).collect();
        answered(&mut e, &Command::Indexed(pairs), &mut t);
        // As drive: if the answer came within the frame's period, sleep to the next one;
        // otherwise the next frame goes at once, for the period it is now.
        t = t.max(start + (period + 1) * 20);
        e.advance_to(t).unwrap();
    }
    let run = e.current().unwrap();
    (run.episode_return, run.forward_displacement, run.frames)
}

#[test]
fn paced_by_the_firmware_the_trot_keeps_its_return_with_the_paper_servos() {
    let (reference, x) = in_process(ServoConfig::paper());
    let (ret, dx, frames) = through_firmware(ServoConfig::paper(), 30);
    eprintln!("paper: in-process {reference:.1} ({x:.3} m); firmware {ret:.1} ({dx:.3} m, {frames} frames)");
    assert!(
        (ret - reference).abs() <= 0.10 * reference,
        "{ret} vs {reference}"
    );
    assert!(dx > 0.8 * x, "{dx} vs {x}");
    // Fewer frames than periods: the firmware answers a 6° frame after ~32 ms.
    assert!(frames < (SECONDS * 50) as usize * 3 / 4, "{frames}");
    // A 10° cap cuts the gait's fast knee swings.
    let (capped, _, _) = through_firmware(ServoConfig::paper(), 10);
    assert!(capped < ret, "{capped} vs {ret}");
}

#[test]
fn with_the_realistic_servos_the_trot_keeps_most_of_its_return_and_distance() {
    let (reference, x) = in_process(ServoConfig::realistic());
    let (ret, dx, frames) = through_firmware(ServoConfig::realistic(), 30);
    eprintln!("realistic: in-process {reference:.1} ({x:.3} m); firmware {ret:.1} ({dx:.3} m, {frames} frames)");
    // The slower servos lag the firmware's late, coarse frames more: about a tenth is lost.
    assert!(dx > 0.8 * x && dx < 1.1 * x, "{dx} vs {x}");
    assert!(
        ret > 0.8 * reference && ret < 1.05 * reference,
        "{ret} vs {reference}"
    );
}
