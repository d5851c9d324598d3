//! Same seed, same trajectory, bit for bit, whatever the thread count.

use std::sync::Arc;

use dt_sim::{evaluate, run_episode, Env, EnvConfig, EvalConfig, RobotModel, StepInfo, Trot};

fn trajectory(seed: u64) -> Vec<(Vec<u32>, StepInfo)> {
    let mut env = Env::bittle(EnvConfig::default().with_max_steps(150)).unwrap();
    let mut out = Vec::new();
    run_episode(&mut env, &mut Trot::default(), 0, seed, &mut |_, t| {
        let bits = t
            .step
            .observation
            .iter()
            .chain([&t.step.reward])
            .map(|x| x.to_bits())
            .collect();
        out.push((bits, t.step.info));
    })
    .unwrap();
    out
}

#[test]
fn the_same_seed_gives_the_same_trajectory_bit_for_bit() {
    let a = trajectory(42);
    let b = trajectory(42);
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x.0, y.0);
        assert_eq!(x.1, y.1);
    }
    let c = trajectory(43);
    assert_ne!(a[100].0, c[100].0, "different seeds should differ");
}

#[test]
fn an_env_reused_across_episodes_gives_what_a_fresh_one_gives() {
    let mut env = Env::bittle(EnvConfig::default().with_max_steps(100)).unwrap();
    let first = run_episode(&mut env, &mut Trot::default(), 0, 7, &mut |_, _| {}).unwrap();
    run_episode(&mut env, &mut Trot::default(), 1, 8, &mut |_, _| {}).unwrap();
    let again = run_episode(&mut env, &mut Trot::default(), 0, 7, &mut |_, _| {}).unwrap();
    assert_eq!(first, again);
}

#[test]
fn results_do_not_depend_on_the_thread_count_or_batch() {
    let model = Arc::new(RobotModel::bittle());
    let config = EnvConfig::default().with_max_steps(100);
    let run = |threads, batch| {
        evaluate(
            &model,
            &config,
            EvalConfig {
                episodes: 6,
                first: 0,
                seed: 3,
                threads,
                batch,
            },
            |_| Trot::default(),
            dt_sim::Watch::NONE,
        )
        .unwrap()
    };
    assert_eq!(run(1, 1), run(2, 1));
    assert_eq!(run(1, 1), run(3, 1));
    assert_eq!(run(1, 1), run(2, 4));
    assert_eq!(run(1, 1), run(1, 6));
}

#[test]
fn a_shard_of_a_run_gives_that_runs_results_for_its_episodes() {
    let model = Arc::new(RobotModel::bittle());
    let config = EnvConfig::default().with_max_steps(100);
    let run = |first, episodes, batch| {
        evaluate(
            &model,
            &config,
            EvalConfig {
                first,
                batch,
                ..EvalConfig::new(episodes, 3)
            },
            |i| Trot {
                period: 0.4 + 0.02 * i as f32,
                ..Trot::default()
            },
            dt_sim::Watch::NONE,
        )
        .unwrap()
    };
    let whole = run(0, 7, 1);
    let mut parts = run(0, 3, 2);
    parts.extend(run(3, 4, 3));
    assert_eq!(whole, parts);
    assert_eq!(parts[5].index, 5);
}
