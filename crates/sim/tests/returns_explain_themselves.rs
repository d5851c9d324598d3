//! An episode's numbers explain its return: the reward's terms add up to it (the clip
//! included) within 1e-6, and the movement and gait metrics describe what the robot did.

use std::sync::Arc;

use dt_sim::{evaluate, EnvConfig, EvalConfig, EvalSummary, RobotModel, Stand, Trot};

#[test]
fn the_terms_add_up_to_every_return_and_the_trot_walks_like_a_gait() {
    let model = Arc::new(RobotModel::bittle());
    let (noisy, still) = (
        EnvConfig::default().with_max_steps(300),
        EnvConfig::deterministic().with_max_steps(300),
    );
    let trot = evaluate(
        &model,
        &noisy,
        EvalConfig::new(4, 3),
        |_| Trot::default(),
        dt_sim::Watch::NONE,
    );
    let trot = trot.unwrap();
    for r in &trot {
        let total = r.terms.total();
        assert!(
            (total - r.episode_return).abs() <= 1e-6,
            "episode {}: terms {total} vs return {}",
            r.index,
            r.episode_return
        );
        assert!(r.terms.speed > 0.0 && r.terms.vertical <= 0.0 && r.terms.clip >= 0.0);
        let g = &r.gait;
        assert!(g.stride_frequency > 0.5, "a trot steps: {g:?}");
        assert!(
            g.duty_factor.iter().all(|d| (0.05..1.0).contains(d)),
            "{g:?}"
        );
        assert!(g.stroke > 0.0 && g.lift > 0.0 && g.jerk > 0.0, "{g:?}");
        assert!((0.0..=1.0).contains(&g.similarity));
        assert!(r.heading_change.abs() <= std::f64::consts::PI);
    }
    // Standing still, nothing random: the toes stay down, no strides, barely any motion.
    let stand = evaluate(
        &model,
        &still,
        EvalConfig::new(2, 3),
        |_| Stand,
        dt_sim::Watch::NONE,
    )
    .unwrap();
    let s = EvalSummary::of(&stand);
    assert!(
        s.gait.duty_factor.iter().all(|d| *d >= 0.95),
        "{:?}",
        s.gait
    );
    assert!(
        s.gait.stride_frequency < 0.2 && s.gait.jerk == 0.0,
        "{:?}",
        s.gait
    );
    assert!(s.distance.mean < 0.05 && s.forward_speed.mean.abs() < 0.01);
    let trotting = EvalSummary::of(&trot);
    assert!(trotting.distance.mean > s.distance.mean);
}
