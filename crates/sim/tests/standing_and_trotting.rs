//! The robot stands in the balance pose and trots forward with the open-loop gait.

use dt_sim::{
    evaluate, run_episode, Env, EnvConfig, EvalConfig, EvalSummary, RobotModel, ServoConfig, Stand,
    Trot,
};
use std::sync::Arc;

fn quiet(servo: ServoConfig) -> EnvConfig {
    EnvConfig {
        servo,
        max_steps: 500,
        ..EnvConfig::deterministic()
    }
}

fn stands_for_ten_seconds(servo: ServoConfig) {
    let mut env = Env::bittle(quiet(servo)).unwrap();
    let start = env.reset(0);
    assert_eq!(&start[..8], &dt_sim::BALANCE_POSE);
    let mut heights = Vec::new();
    let result = run_episode(&mut env, &mut Stand, 0, 0, &mut |_, t| {
        heights.push(t.step.info.base_position[2]);
        assert!(
            t.step.info.foot_contacts.iter().all(|&c| c),
            "a foot left the floor"
        );
    })
    .unwrap();
    assert_eq!(result.length, 500);
    assert!(!result.fell);
    let settled = &heights[50..];
    let (lo, hi) = settled
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &h| {
            (a.min(h), b.max(h))
        });
    // bittle-facts.md: 0.087 m rigid, 0.080 on hardware (servo sag).
    assert!((0.080..=0.088).contains(&lo), "hip height {lo}");
    assert!(hi - lo < 0.001, "height wanders by {} m", hi - lo);
    assert!(result.distance < 0.003, "drifted {} m", result.distance);
}

#[test]
fn stands_in_the_balance_pose_for_ten_seconds_with_the_paper_servos() {
    stands_for_ten_seconds(ServoConfig::paper());
}

#[test]
fn stands_in_the_balance_pose_for_ten_seconds_with_the_realistic_servos() {
    stands_for_ten_seconds(ServoConfig::realistic());
}

#[test]
fn the_open_loop_trot_moves_forward_without_falling() {
    for servo in [ServoConfig::paper(), ServoConfig::realistic()] {
        let mut env = Env::bittle(quiet(servo)).unwrap();
        let r = run_episode(&mut env, &mut Trot::default(), 0, 0, &mut |_, _| {}).unwrap();
        assert!(!r.fell, "{servo:?}");
        assert!(r.forward_speed > 0.04, "{servo:?}: {} m/s", r.forward_speed);
        assert!(r.episode_return > 50.0, "{servo:?}: {}", r.episode_return);
    }
}

#[test]
fn the_open_loop_trot_survives_default_randomisation() {
    let model = Arc::new(RobotModel::bittle());
    let config = EnvConfig::default().with_max_steps(250);
    let results = evaluate(
        &model,
        &config,
        EvalConfig {
            episodes: 8,
            first: 0,
            seed: 11,
            threads: 2,
            batch: 1,
        },
        |_| Trot::default(),
        dt_sim::Watch::NONE,
    )
    .unwrap();
    let s = EvalSummary::of(&results);
    assert_eq!(s.fall_rate, 0.0);
    assert!(s.forward_speed.min > 0.02, "{:?}", s.forward_speed);
}

#[test]
fn driving_the_servos_directly_is_the_control_step_without_its_bookkeeping() {
    // A controller on its own clock (the robot emulator's firmware) holds targets for single
    // physics steps; four of them with the same target are one control step of the same action.
    let config = quiet(ServoConfig::realistic());
    let (mut a, mut b) = (
        Env::bittle(config.clone()).unwrap(),
        Env::bittle(config).unwrap(),
    );
    a.reset(3);
    b.reset(3);
    let trot = Trot::default();
    for k in 0..50 {
        let action = trot.at(k as f32 * 0.02);
        let stepped = a.step(&action).unwrap().info;
        for _ in 0..4 {
            b.drive_servos(&action, 1).unwrap();
        }
        let driven = b.info();
        assert_eq!(stepped.base_position, driven.base_position, "step {k}");
        assert_eq!(stepped.joint_positions, driven.joint_positions, "step {k}");
        assert!((driven.time - stepped.time).abs() < 1e-5);
    }
    assert!(b.drive_servos(&[f32::NAN; 8], 1).is_err());
}
