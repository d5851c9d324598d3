//! A model packed once ([`PackedModel`]) gives bit for bit the actions of the same plan
//! decoding its weights per product, for every kernel, both precisions and every encoding a
//! blob can hold, sparse ones included, and on shapes whose products start off a panel.

mod common;

use common::*;
use dt_runtime::{
    Config, Encoding, Granularity, Kernel, LayerShape, Model, PackedModel, Plan, Scheme, Slot,
    Values,
};

/// Blocks of two shapes (heads of 16, MLP chunks of 96 = twice the widest attention):
/// 2 heads and an MLP of 160 (every product on panels, the MLP's second chunk from column
/// 96 of its projection), then 3 heads and an MLP of 80 (keys from output 48, off a panel;
/// a projection of 80 columns, no int8 blocks).
fn shapes() -> (Config, Vec<LayerShape>) {
    let config = Config {
        hidden: 64,
        head_dim: 16,
        n_layer: 2,
        context: 5,
        ..paper_config()
    };
    let layers = vec![
        LayerShape {
            n_head: 2,
            mlp: 160,
        },
        LayerShape { n_head: 3, mlp: 80 },
    ];
    (config, layers)
}

/// The actions of 3 contexts with `plan`, decoded per product and packed.
fn both(model: &Model<'_>, plan: Plan, ctxs: &[Ctx]) -> (Vec<f32>, Vec<f32>, usize) {
    let plan = plan.with_batch(ctxs.len());
    let views: Vec<_> = ctxs.iter().map(Ctx::view).collect();
    let ad = model.config().act_dim;
    let mut scratch = vec![f32::NAN; model.scratch_len_for(&plan)];
    let mut qscratch = vec![0i8; model.qscratch_len_for(&plan)];
    let mut decoded = vec![0.0; ad * ctxs.len()];
    model
        .infer_batch(&plan, &views, &mut scratch, &mut qscratch, &mut decoded)
        .unwrap();
    let packed = PackedModel::new(*model, plan).unwrap();
    scratch.fill(f32::NAN);
    let mut actions = vec![0.0; ad * ctxs.len()];
    packed
        .infer_batch(&views, &mut scratch, &mut qscratch, &mut actions)
        .unwrap();
    (decoded, actions, packed.packed_bytes())
}

fn check(bytes: &[u8], what: &str) {
    let model = Model::parse(bytes).unwrap();
    let c = *model.config();
    let ctxs: Vec<Ctx> = (0..3)
        .map(|e| random_context(&c, c.context - e % 2, 30 + e as u32, 5 + e as u64))
        .collect();
    // Contexts of one length per pass.
    let ctxs = [&ctxs[..1], &ctxs[1..2]];
    for kernel in Kernel::available() {
        for int8 in [false, true] {
            for group in ctxs {
                let plan = Plan::new(kernel).with_int8(int8);
                let (decoded, packed, packed_bytes) = both(&model, plan, group);
                assert_eq!(
                    bits(&packed),
                    bits(&decoded),
                    "{what}: {} int8 {int8}",
                    kernel.name()
                );
                assert!(packed.iter().all(|v| v.is_finite()));
                // The x86 kernels multiply from panels: their packs hold every weight.
                let panels = kernel.name().starts_with("avx");
                assert_eq!(packed_bytes > 0, panels, "{what}: {}", kernel.name());
            }
        }
    }
}

#[test]
fn packed_weights_give_the_actions_of_weights_decoded_per_product() {
    let (config, layers) = shapes();
    let w = random_weights(config, layers, 77);
    check(&blob(&w, |_| Encoding::F32), "f32");
    check(&blob(&w, |_| Encoding::F16), "f16");
    for encoding in Encoding::every_quantized(&[32, 64]) {
        let bytes = blob(&w, |s| match s {
            Slot::Layer(..) => encoding,
            _ => Encoding::F16,
        });
        check(&bytes, &format!("{encoding}"));
    }
}

#[test]
fn packed_sparse_weights_give_the_actions_of_sparse_decoding() {
    let (config, layers) = shapes();
    let mut w = random_weights(config, layers, 78);
    // Zero two of every five weights of the blocks, so their masks have holes.
    for (r, c, values) in w.tensors.iter_mut() {
        if *r > 1 && *c > 1 {
            for (i, v) in values.iter_mut().enumerate() {
                if i % 5 < 2 {
                    *v = 0.0;
                }
            }
        }
    }
    let sparse = |values| Encoding {
        values,
        sparse: true,
    };
    let q4 = Values::Quant {
        bits: 4,
        scheme: Scheme::Symmetric,
        granularity: Granularity::Group(32),
    };
    for values in [Values::F32, Values::F16, q4] {
        let bytes = blob(&w, |s| match s {
            Slot::Layer(..) => sparse(values),
            _ => Encoding::F32,
        });
        check(&bytes, &format!("sparse {}", sparse(values)));
    }
}
