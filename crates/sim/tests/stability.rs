//! No explosions and no NaN, whatever the policy does, at every servo preset.

use dt_sim::{Env, EnvConfig, Rng, ServoConfig, SimError, BALANCE_POSE};

fn flail(servo: ServoConfig, seed: u64) {
    let mut env = Env::bittle(EnvConfig {
        servo,
        max_steps: 300,
        ..EnvConfig::default()
    })
    .unwrap();
    env.reset(seed);
    let mut rng = Rng::new(seed, 99);
    for _ in 0..300 {
        // Random targets over the whole joint range, changed every step: the worst a policy
        // can ask of the servos.
        let action = [0; 8].map(|_| rng.uniform(-1.0, 2.2));
        let step = env.step(&action).expect("physics stays finite");
        assert!(step.observation.iter().all(|x| x.is_finite()));
        assert!(step.reward.is_finite() && step.reward >= 0.0);
        let v = step.info.base_linear_velocity;
        assert!(v.iter().all(|x| x.abs() < 5.0), "the robot exploded: {v:?}");
        if step.done {
            env.reset(seed + 1);
        }
    }
}

#[test]
fn random_actions_never_blow_up_the_paper_servos() {
    for seed in 0..3 {
        flail(ServoConfig::paper(), seed);
    }
}

#[test]
fn random_actions_never_blow_up_the_realistic_servos() {
    for seed in 0..3 {
        flail(ServoConfig::realistic(), seed);
    }
}

#[test]
fn a_nan_action_is_an_error_at_once() {
    let mut env = Env::bittle(EnvConfig::default()).unwrap();
    let mut action = BALANCE_POSE;
    action[3] = f32::NAN;
    assert!(matches!(
        env.step(&action),
        Err(SimError::NonFiniteAction { index: 3, .. })
    ));
}

#[test]
fn stepping_after_the_end_is_an_error() {
    let mut env = Env::bittle(EnvConfig::deterministic().with_max_steps(2)).unwrap();
    env.step(&BALANCE_POSE).unwrap();
    assert!(env.step(&BALANCE_POSE).unwrap().done);
    assert_eq!(env.step(&BALANCE_POSE), Err(SimError::EpisodeOver));
}

#[test]
fn a_robot_without_the_bittle_joints_is_refused() {
    let model = dt_sim::RobotModel::from_urdf_str(include_str!("fixtures/cartpole.urdf")).unwrap();
    let err = Env::new(std::sync::Arc::new(model), EnvConfig::default()).unwrap_err();
    assert_eq!(err, SimError::MissingJoint("lf_shoulder_joint".into()));
}
