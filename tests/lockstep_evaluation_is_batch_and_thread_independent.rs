//! Evaluating a `.tdt` blob through dt-sim's runtime adapters: lockstep batches served by one
//! forward pass give every episode exactly what one policy per episode gives it, whatever the
//! batch size and the thread count.

use std::sync::Arc;

use dt_compress::{to_blob, ExportOptions};
use dt_model::DtConfig;
use dt_runtime::{Kernel, Model, Plan};
use dt_sim::{
    evaluate, evaluate_batched, EnvConfig, EpisodeResult, EvalConfig, RobotModel, RuntimeBatch,
    RuntimePolicy,
};
use tinydt_tests::{random_checkpoint, small_config};

fn blob() -> Vec<u8> {
    let cfg = DtConfig {
        context: 5,
        ..small_config()
    };
    let mut ck = random_checkpoint(&cfg, 21);
    // Small weights, so the robot is not thrown over at once and episodes last a while.
    for p in ck.weights.values_mut() {
        for v in p.data.iter_mut() {
            *v *= 0.3;
        }
    }
    let opts = ExportOptions {
        bits: Some(4),
        ..ExportOptions::default()
    };
    to_blob(&ck, &opts).unwrap()
}

fn env() -> (Arc<RobotModel>, EnvConfig) {
    let env = EnvConfig::default().with_max_steps(60);
    (Arc::new(RobotModel::bittle()), env)
}

fn batched(model: &Model<'_>, batch: usize, threads: usize) -> Vec<EpisodeResult> {
    let (robot, env) = env();
    let config = EvalConfig {
        threads,
        batch,
        ..EvalConfig::new(7, 3)
    };
    let plan = |b| Plan::new(Kernel::best()).with_batch(b);
    evaluate_batched(
        &robot,
        &env,
        config,
        |b| RuntimeBatch::new(*model, plan(b), 30.0).unwrap(),
        dt_sim::Watch::NONE,
    )
    .unwrap()
}

#[test]
fn batches_and_threads_give_the_one_at_a_time_results() {
    let bytes = blob();
    let model = Model::parse(&bytes).unwrap();
    let (robot, env) = env();
    let plan = Plan::new(Kernel::best());
    let single = evaluate(
        &robot,
        &env,
        EvalConfig {
            threads: 1,
            ..EvalConfig::new(7, 3)
        },
        |_| RuntimePolicy::new(model, plan, 30.0).unwrap(),
        dt_sim::Watch::NONE,
    )
    .unwrap();
    assert!(
        single.iter().any(|r| r.length != single[0].length) || single[0].length == 60,
        "episodes should end at different times or run their course"
    );
    for (batch, threads) in [(1, 1), (4, 2), (3, 2), (7, 1)] {
        assert_eq!(
            batched(&model, batch, threads),
            single,
            "batch {batch} threads {threads}"
        );
    }
}
