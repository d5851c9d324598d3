//! The policies keep block 0's queries, keys and values of their window's tokens from one
//! step to the next and project only the new tokens. Their actions are bit for bit those of
//! a pass over the whole window, for every kernel, both precisions, any head count and
//! encoding, through the window's slide and a new episode.

mod common;

use common::*;
use dt_runtime::{
    BatchPolicy, Encoding, Granularity, Kernel, LayerShape, Model, OwnedPolicy, Plan, Policy,
    Scheme, Slot,
};

/// Runs an `OwnedPolicy` with `plan` for `steps` steps (a new episode at step `reset`) and
/// checks each action against a whole pass over the same window.
fn check_policy(model: Model<'_>, plan: Plan, steps: u32, reset: u32) {
    let c = *model.config();
    let mut policy = OwnedPolicy::with_plan(model, plan, 40.0).unwrap();
    let mut history = History::new(40.0);
    let mut rng = Rng::new(7);
    let mut reward = 0.0;
    for step in 0..steps {
        if step == reset {
            policy.reset(25.0).unwrap();
            history = History::new(25.0);
        }
        let obs: Vec<f32> = (0..c.state_dim).map(|_| rng.uniform()).collect();
        let mut action = vec![0.0; c.act_dim];
        policy.act(&obs, reward, &mut action).unwrap();
        let ctx = history.push(&model, &obs, reward);
        let want = alone(&model, &plan, &ctx);
        assert_eq!(
            bits(&action),
            bits(&want),
            "{} int8 {} step {step}",
            plan.kernel.name(),
            plan.int8
        );
        history.record(&action);
        reward = 1.0 + rng.uniform();
    }
}

#[test]
fn a_policy_carrying_block_zero_acts_as_a_whole_pass_over_its_window() {
    let config = tiny_config();
    let q4 = Encoding::quant(4, Scheme::Symmetric, Granularity::Group(8));
    // Two heads in every block, and one head in block 0 with two after it.
    let layers = [
        uniform_layers(&config, 2, 24),
        vec![
            LayerShape { n_head: 1, mlp: 24 },
            LayerShape { n_head: 2, mlp: 16 },
        ],
    ];
    for (i, layers) in layers.into_iter().enumerate() {
        let w = random_weights(config, layers, 40 + i as u64);
        let f32_blob = blob(&w, |_| Encoding::F32);
        let q4_blob = blob(&w, |s| match s {
            Slot::Layer(..) => q4,
            _ => Encoding::F16,
        });
        for bytes in [&f32_blob, &q4_blob] {
            let model = Model::parse(bytes).unwrap();
            // K is 4: the window slides from step 4 on; a new episode at step 9.
            for plan in plans() {
                check_policy(model, plan, 14, 9);
            }
        }
    }
}

#[test]
fn the_paper_model_at_int4_carries_bit_for_bit_too() {
    let bytes = paper_int4_blob(41);
    let model = Model::parse(&bytes).unwrap();
    for plan in plans() {
        check_policy(model, plan, 24, 23);
    }
}

#[test]
fn a_batch_policy_carries_each_slot_through_uneven_groups() {
    let tiny = Tiny::new(42);
    let (config, model) = (tiny.config, tiny.model());
    let (sd, ad) = (config.state_dim, config.act_dim);
    for plan in plans() {
        let mut batch = BatchPolicy::new(model, plan.with_batch(3), 40.0).unwrap();
        let mut histories: Vec<History> = (0..3).map(|_| History::new(40.0)).collect();
        let mut rng = Rng::new(8);
        let mut rewards = [0.0f32; 3];
        for step in 0..12 {
            // Slot 1 starts again at step 3 (its windows are shorter from then on, a group of
            // their own); slot 2 sits out steps 5 and 6 (its window does not move).
            if step == 3 {
                batch.reset(1, 25.0).unwrap();
                histories[1] = History::new(25.0);
            }
            let slots: Vec<usize> = if (5..7).contains(&step) {
                vec![1, 0]
            } else {
                vec![2, 0, 1]
            };
            let obs: Vec<Vec<f32>> = slots
                .iter()
                .map(|_| (0..sd).map(|_| rng.uniform()).collect())
                .collect();
            let views: Vec<&[f32]> = obs.iter().map(Vec::as_slice).collect();
            let r: Vec<f32> = slots.iter().map(|&s| rewards[s]).collect();
            let mut actions = vec![0.0; slots.len() * ad];
            batch.act(&slots, &views, &r, &mut actions).unwrap();
            for (k, &s) in slots.iter().enumerate() {
                let ctx = histories[s].push(&model, &obs[k], rewards[s]);
                let got = &actions[k * ad..(k + 1) * ad];
                let want = alone(&model, &plan, &ctx);
                assert_eq!(
                    bits(got),
                    bits(&want),
                    "{} step {step} slot {s}",
                    plan.kernel.name()
                );
                histories[s].record(got);
                rewards[s] = 1.0 + rng.uniform();
            }
        }
    }
}

#[test]
fn a_board_policy_given_the_memory_carries_bit_for_bit() {
    let tiny = Tiny::new(43);
    let (c, model) = (tiny.config, tiny.model());
    let (lean, carrying) = (
        Policy::memory_len(&model),
        Policy::carrying_memory_len(&model),
    );
    assert!(carrying > lean);
    for kernel in Kernel::available() {
        let plan = Plan::new(kernel);
        for len in [lean, carrying - 1, carrying, carrying + 100] {
            let mut memory = vec![f32::NAN; len];
            let mut timesteps = vec![0u32; c.context];
            let policy = Policy::new(model, &mut memory, &mut timesteps, 40.0).unwrap();
            let mut policy = policy.with_kernel(kernel);
            assert_eq!(policy.carries(), len >= carrying, "{len} values");
            let mut history = History::new(40.0);
            let mut rng = Rng::new(9);
            let mut reward = 0.0;
            for step in 0..13 {
                if step == 6 {
                    policy.reset(25.0).unwrap();
                    history = History::new(25.0);
                }
                let obs: Vec<f32> = (0..c.state_dim).map(|_| rng.uniform()).collect();
                let mut action = vec![0.0; c.act_dim];
                policy.act(&obs, reward, &mut action).unwrap();
                let want = alone(&model, &plan, &history.push(&model, &obs, reward));
                assert_eq!(bits(&action), bits(&want), "{} step {step}", kernel.name());
                history.record(&action);
                reward = 1.0 + rng.uniform();
            }
        }
    }
}
