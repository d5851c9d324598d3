//! `--imu estimated` and `--imu ideal`: the state's velocity comes from dt-runtime's on-board
//! estimator or from the (noisy) truth, and nothing else changes: the same actions earn the same
//! rewards in the same worlds, so returns compare across the two.

use dt_sim::{Env, EnvConfig, History, ImuConfig, ImuVelocity, Policy, ServoConfig, Trot};

/// Runs the open-loop trot for `steps` from `seed`; returns (states, rewards, estimates, truths).
type Run = (Vec<[f32; 17]>, Vec<f32>, Vec<[f32; 3]>, Vec<[f32; 3]>);

fn trot(config: EnvConfig, seed: u64, steps: usize) -> Run {
    let mut env = Env::bittle(config).unwrap();
    let first = env.reset(seed);
    let mut history = History {
        states: vec![first],
        dt: env.config().control_dt(),
        ..History::default()
    };
    let mut policy = Trot::default();
    let (mut rewards, mut estimates, mut truths) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..steps {
        let a = policy.act(&history).unwrap();
        let step = env.step(&a).unwrap();
        rewards.push(step.reward);
        estimates.push(env.estimated_velocity());
        truths.push(step.info.imu_truth.linear_velocity);
        history.actions.push(a);
        history.rewards.push(step.reward);
        history.states.push(step.observation);
        if step.done {
            break;
        }
    }
    (history.states, rewards, estimates, truths)
}

fn with(velocity: ImuVelocity, imu: ImuConfig) -> EnvConfig {
    EnvConfig {
        imu: imu.with_velocity(velocity),
        ..EnvConfig::default()
    }
}

#[test]
fn the_estimated_state_carries_the_estimators_velocity_and_the_same_rewards() {
    let noisy = ImuConfig::default();
    let (est_states, est_rewards, estimates, truths) =
        trot(with(ImuVelocity::Estimated, noisy), 7, 300);
    let (ideal_states, ideal_rewards, ideal_estimates, _) =
        trot(with(ImuVelocity::Ideal, noisy), 7, 300);
    // Same world, same actions, same rewards; the estimator runs in both modes.
    assert_eq!(est_rewards, ideal_rewards);
    assert_eq!(estimates, ideal_estimates);
    for (t, s) in est_states[1..].iter().enumerate() {
        assert_eq!(&s[8..11], &estimates[t], "step {t}");
        // Everything but the velocity is the same state.
        assert_eq!(&s[..8], &ideal_states[t + 1][..8]);
        assert_eq!(&s[11..], &ideal_states[t + 1][11..]);
    }
    // The ideal state's velocity is the noisy truth, not the estimate.
    let differs = ideal_states[1..]
        .iter()
        .zip(&estimates)
        .filter(|(s, e)| s[8..11] != e[..])
        .count();
    assert!(differs > 250, "{differs}");
    // And the estimate tracks the truth: RMS error well under the trot's own speed, forward
    // on average when the body goes forward.
    let n = truths.len() as f32;
    let rms = (estimates
        .iter()
        .zip(&truths)
        .map(|(e, v)| (0..3).map(|i| (e[i] - v[i]).powi(2)).sum::<f32>())
        .sum::<f32>()
        / n)
        .sqrt();
    let mean = |v: &[[f32; 3]]| v.iter().map(|x| x[0]).sum::<f32>() / n;
    let (true_forward, est_forward) = (mean(&truths), mean(&estimates));
    eprintln!("trot: true forward {true_forward}, estimated {est_forward}, RMS error {rms}");
    assert!(true_forward > 0.03, "the trot should walk: {true_forward}");
    assert!(rms < 0.12, "RMS error {rms} m/s");
    assert!(
        est_forward > 0.5 * true_forward && est_forward < 1.6 * true_forward,
        "estimated {est_forward} vs true {true_forward} m/s"
    );
}

#[test]
fn a_perfect_imu_in_ideal_mode_reads_the_true_velocity() {
    let config = EnvConfig {
        servo: ServoConfig::realistic(),
        ..with(ImuVelocity::Ideal, ImuConfig::ideal())
    };
    let (states, _, _, truths) = trot(config, 3, 50);
    for (t, s) in states[1..].iter().enumerate() {
        assert_eq!(&s[8..11], &truths[t], "step {t}");
    }
}
