//! A program (not the `tinydt` binary) drives the emulated Bittle with the library's own
//! parts: dt-bittle's Driver over an in-process link, a dt-eval pilot around a dt-sim policy,
//! the emulator serving the link's other end in a thread. No pseudo-terminal, so this runs on
//! any OS.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use dt_bittle::{
    memory_link, Driver, DriverConfig, Emulator, EmulatorEvent, FirmwareConfig, LineNoise, Robot,
    RunSummary, ServeUntil,
};
use dt_sim::{EnvConfig, RewardConfig, Trot};

fn emulator() -> Emulator {
    // The firmware boots into rest.
    let config = EnvConfig {
        servo: dt_sim::ServoConfig::realistic(),
        initial_pose: dt_bittle::joints::degrees_to_action(&dt_bittle::joints::REST_DEG),
        ..EnvConfig::deterministic()
    };
    let env = dt_sim::Env::bittle(config).unwrap();
    Emulator::new(env, FirmwareConfig::default(), 0).unwrap()
}

#[test]
fn the_driver_walks_the_trot_over_a_memory_link_and_rests_the_robot() {
    let (host, mut end) = memory_link("emulated");
    let stop = Arc::new(AtomicBool::new(false));
    let drives: Arc<Mutex<Vec<RunSummary>>> = Arc::default();
    let server = {
        let (stop, drives) = (stop.clone(), drives.clone());
        std::thread::spawn(move || {
            let mut emulator = emulator();
            let mut on_event = |_: u64, e: &EmulatorEvent| {
                if let EmulatorEvent::DriveEnded(run) = e {
                    drives.lock().unwrap().push(*run);
                }
            };
            let until = ServeUntil::FirstRest;
            dt_bittle::serve(
                &mut emulator,
                &mut end,
                until,
                &mut LineNoise::none(),
                &stop,
                &mut on_event,
            )
        })
    };
    let mut robot = Robot::over(Box::new(host), Duration::from_secs(1)).unwrap();
    let id = robot.connect(Duration::from_secs(3)).unwrap();
    assert!(id.model.starts_with("Bittle"), "{id:?}");
    let driver = Driver {
        config: DriverConfig {
            seconds: 3.0,
            ..DriverConfig::default()
        },
    };
    let mut trot = Trot::default();
    let mut pilot = dt_eval::SimPilot::new("trot", &mut trot, RewardConfig::default());
    let mut steps = 0;
    let mut on_step = |_: &dt_bittle::DriveStep| -> Result<(), dt_bittle::StepError> {
        steps += 1;
        Ok(())
    };
    let never = AtomicBool::new(false);
    let outcome = driver.run(&mut robot, &mut pilot, &never, &mut on_step);
    outcome.result.unwrap();
    outcome.rest.unwrap();
    let s = &outcome.summary;
    assert_eq!(s.ended, "done");
    assert!((140..=150).contains(&s.periods), "{s:?}");
    assert_eq!(steps, s.periods);
    assert_eq!(pilot.history().actions.len(), s.periods);
    assert_eq!(pilot.history().states.len(), s.periods + 1);
    // The firmware answers a trot's frames after interpolating them (~70 ms): periods between
    // hold the last frame.
    assert!(s.frames > 25 && s.answered + 1 >= s.frames, "{s:?}");
    assert_eq!(s.frames + s.held, s.periods, "{s:?}");
    assert!(s.robot.starts_with("Bittle"), "{s:?}");
    drop(robot);
    server.join().unwrap().unwrap();
    stop.store(true, Ordering::Relaxed);
    let drives = drives.lock().unwrap();
    assert_eq!(drives.len(), 1, "one drive, ended by the rest");
    assert!(
        drives[0].forward_speed > 0.02,
        "the trot walks: {:?}",
        drives[0]
    );
    assert!(!drives[0].fell);
}
