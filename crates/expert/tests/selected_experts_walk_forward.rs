//! Each selected expert walks forward on default randomisation: a fall rate under 5% over
//! 100 episodes and a mean forward speed inside Bittle's range (0.05–0.35 m/s).

use std::sync::Arc;

use dt_expert::{Command, Expert, GaitKind};
use dt_sim::{evaluate, EnvConfig, EvalConfig, EvalSummary, RobotModel};

fn check(gait: GaitKind) {
    let model = Arc::new(RobotModel::bittle());
    let config = EvalConfig {
        episodes: 100,
        first: 0,
        seed: 42,
        threads: 0,
        batch: 1,
    };
    let make = |i: usize| {
        Expert::new(
            &model,
            Command {
                gait: gait.gait(),
                velocity: 0.2,
                action_noise: 0.0,
                seed: i as u64,
            },
        )
        .unwrap()
    };
    let results = evaluate(
        &model,
        &EnvConfig::default(),
        config,
        make,
        dt_sim::Watch::NONE,
    )
    .unwrap();
    let s = EvalSummary::of(&results);
    assert!(
        s.fall_rate < 0.05,
        "{}: fall rate {}",
        gait.name(),
        s.fall_rate
    );
    let v = s.forward_speed.mean;
    assert!(
        (0.05..=0.35).contains(&v),
        "{}: forward speed {v} m/s",
        gait.name()
    );
}

#[test]
fn the_trot_expert_walks_forward() {
    check(GaitKind::Trot);
}

#[test]
fn the_walk_expert_walks_forward() {
    check(GaitKind::Walk);
}

#[test]
fn selection_keeps_two_gaits_that_move_forward() {
    let model = Arc::new(RobotModel::bittle());
    let cfg = EnvConfig::default().with_max_steps(250);
    let scores = dt_expert::select(
        &model,
        &cfg,
        &dt_expert::SelectConfig {
            episodes: 3,
            seed: 1,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(scores.len(), 6);
    let kept: Vec<_> = scores.iter().filter(|s| s.selected).collect();
    assert_eq!(kept.len(), 2);
    assert!(kept.iter().all(|s| s.forward_speed > 0.03), "{kept:?}");
    assert!(scores.windows(2).all(|w| w[0].score >= w[1].score));
}
