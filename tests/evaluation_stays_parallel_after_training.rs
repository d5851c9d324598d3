//! Training in a process leaves nothing behind that makes later parallel work serial: after
//! a few training steps, dt-sim's worker pool still runs its items on two threads at once
//! (the round in which `RAYON_NUM_THREADS=1` leaked from training into evaluation is what
//! this guards against).

use dt_model::{Checkpoint, Dataset, TrainConfig, Trainer, Trajectory};

fn train_a_little() {
    let cfg = tinydt_tests::small_config();
    let traj = Trajectory {
        states: (0..12 * 17).map(|i| (i as f32 * 0.1).sin()).collect(),
        actions: (0..12 * 8).map(|i| (i as f32 * 0.2).cos()).collect(),
        rewards: vec![1.0; 12],
    };
    let data = Dataset::new(vec![traj], 17, 8).unwrap();
    let norm = data.normalization(dt_model::DEFAULT_RETURN_HORIZON, cfg.max_ep_len);
    let init = Checkpoint::init(&cfg, norm.clone(), 1).unwrap();
    let schedule = TrainConfig {
        steps: 3,
        batch_size: 8,
        ..TrainConfig::default()
    };
    let mut t = Trainer::new(init, norm, schedule).unwrap();
    while !t.is_done() {
        t.step(&data).unwrap();
    }
}

#[test]
fn evaluation_workers_run_in_parallel_after_training() {
    train_a_little();
    assert!(
        std::env::var_os("RAYON_NUM_THREADS").is_none(),
        "training set RAYON_NUM_THREADS"
    );
    if dt_sim::available_cores() < 2 {
        eprintln!("skipped: this machine has one core, nothing can run in parallel");
        return;
    }
    // Each item waits (10 s at most) for the other to start: both see it only if they run
    // at the same time.
    let both = dt_sim::tests_support::both_items_run_at_once();
    assert!(
        both,
        "two items on two workers did not run at the same time"
    );
}
