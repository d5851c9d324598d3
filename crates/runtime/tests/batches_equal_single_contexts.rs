//! A batch of contexts gives each context bit for bit the action it gets alone, for every
//! kernel, encoding, context length, batch size and both precisions; the batched policy
//! gives each episode the actions of a policy of its own.

mod common;

use common::*;
use dt_runtime::{
    BatchPolicy, Encoding, Error, Granularity, Kernel, Model, OwnedPolicy, Plan, Scheme, Slot,
};

fn together(model: &Model<'_>, plan: &Plan, ctxs: &[Ctx]) -> Vec<f32> {
    let mut scratch = vec![f32::NAN; model.scratch_len_for(plan)];
    let mut qscratch = vec![0i8; model.qscratch_len_for(plan)];
    let mut actions = vec![0.0; model.config().act_dim * ctxs.len()];
    let views: Vec<_> = ctxs.iter().map(Ctx::view).collect();
    model
        .infer_batch(plan, &views, &mut scratch, &mut qscratch, &mut actions)
        .unwrap();
    actions
}

fn check_model(bytes: &[u8]) {
    let model = Model::parse(bytes).unwrap();
    let c = *model.config();
    for plan in plans() {
        for n in 1..=c.context {
            for b in [1usize, 2, 3, 5] {
                let ctxs: Vec<Ctx> = (0..b)
                    .map(|e| random_context(&c, n, n as u32 + 3 * e as u32, 100 + e as u64))
                    .collect();
                let got = together(&model, &plan.with_batch(b + 1), &ctxs);
                for (e, ctx) in ctxs.iter().enumerate() {
                    let want = alone(&model, &plan, ctx);
                    let slot = &got[e * c.act_dim..(e + 1) * c.act_dim];
                    assert_eq!(
                        bits(slot),
                        bits(&want),
                        "{} int8 {} n {n} batch {b} context {e}",
                        plan.kernel.name(),
                        plan.int8
                    );
                }
            }
        }
    }
}

#[test]
fn batched_actions_are_bit_identical_to_single_ones() {
    let config = tiny_config();
    let w = random_weights(config, uniform_layers(&config, 2, 24), 31);
    check_model(&blob(&w, |_| Encoding::F32));
    let q4 = Encoding::quant(4, Scheme::Symmetric, Granularity::Group(8));
    check_model(&blob(&w, |s| match s {
        Slot::Layer(..) => q4,
        _ => Encoding::F16,
    }));
}

#[test]
fn batched_paper_model_at_int4_is_bit_identical_too() {
    let bytes = paper_int4_blob(32);
    let model = Model::parse(&bytes).unwrap();
    let config = *model.config();
    for plan in plans() {
        let ctxs: Vec<Ctx> = (0..4)
            .map(|e| random_context(&config, 20, 40 + e, 7 + e as u64))
            .collect();
        let got = together(&model, &plan.with_batch(4), &ctxs);
        for (e, ctx) in ctxs.iter().enumerate() {
            assert_eq!(
                bits(&got[e * 8..(e + 1) * 8]),
                bits(&alone(&model, &plan, ctx))
            );
        }
    }
}

#[test]
fn a_batch_policy_acts_as_one_policy_per_episode() {
    let tiny = Tiny::new(33);
    let (config, model) = (tiny.config, tiny.model());
    let plan = Plan::new(Kernel::best()).with_batch(3);
    let mut batch = BatchPolicy::new(model, plan, 40.0).unwrap();
    let mut singles: Vec<OwnedPolicy<'_>> = (0..3)
        .map(|_| OwnedPolicy::with_plan(model, plan, 40.0).unwrap())
        .collect();
    let mut rng = Rng::new(5);
    let (sd, ad) = (config.state_dim, config.act_dim);
    let mut rewards = [0.0f32; 3];
    // Slot 1 ends after 4 steps and starts again with another target; the others go on.
    for step in 0..9 {
        if step == 4 {
            batch.reset(1, 25.0).unwrap();
            singles[1].reset(25.0).unwrap();
        }
        let obs: Vec<Vec<f32>> = (0..3)
            .map(|_| (0..sd).map(|_| rng.uniform()).collect())
            .collect();
        let slots: Vec<usize> = if (4..8).contains(&step) {
            vec![0, 2]
        } else {
            vec![0, 1, 2]
        };
        let views: Vec<&[f32]> = slots.iter().map(|&s| obs[s].as_slice()).collect();
        let r: Vec<f32> = slots.iter().map(|&s| rewards[s]).collect();
        let mut actions = vec![0.0; slots.len() * ad];
        batch.act(&slots, &views, &r, &mut actions).unwrap();
        for (k, &s) in slots.iter().enumerate() {
            let mut want = vec![0.0; ad];
            singles[s].act(&obs[s], rewards[s], &mut want).unwrap();
            assert_eq!(
                bits(&actions[k * ad..(k + 1) * ad]),
                bits(&want),
                "step {step} slot {s}"
            );
            rewards[s] = 1.0 + rng.uniform();
        }
    }
}

#[test]
fn bad_batches_are_errors() {
    let tiny = Tiny::new(34);
    let (config, model) = (tiny.config, tiny.model());
    let plan = Plan::new(Kernel::portable()).with_batch(2);
    let mut scratch = vec![0.0; model.scratch_len_for(&plan)];
    let mut actions = vec![0.0; 3 * config.act_dim];
    let a = random_context(&config, 2, 3, 1);
    let b = random_context(&config, 3, 3, 2);
    // Contexts of different lengths.
    let mut two = vec![0.0; 2 * config.act_dim];
    assert!(matches!(
        model.infer_batch(
            &plan,
            &[a.view(), b.view()],
            &mut scratch,
            &mut [],
            &mut two
        ),
        Err(Error::BadInput(_))
    ));
    // More contexts than the plan's batch.
    let three = [a.view(), a.view(), a.view()];
    assert!(matches!(
        model.infer_batch(&plan, &three, &mut scratch, &mut [], &mut actions),
        Err(Error::BadInput(_))
    ));
    // A batch larger than the scratch allows: the error names what it needs.
    let big = plan.with_batch(3);
    let needed = model.scratch_len_for(&big);
    assert!(needed > scratch.len());
    assert_eq!(
        model.infer_batch(&big, &three, &mut scratch, &mut [], &mut actions),
        Err(Error::ScratchTooSmall {
            needed,
            got: scratch.len()
        })
    );
}
