//! A structurally pruned model, stored physically smaller in its blob, gives the actions of the
//! masked (zeroed, full-size) model in candle; counts follow PyTorch's rounding; importing the
//! blob back gives the masked weights at their own positions.

use dt_compress::{import_blob, prune, to_blob, ExportOptions, PruneSpec};
use dt_compress::{sparsity, units_to_prune};
use dt_model::{Checkpoint, DtConfig, Normalization};

fn model() -> Checkpoint {
    let cfg = DtConfig {
        context: 4,
        hidden: 32,
        n_layer: 2,
        n_head: 4,
        mlp: 48,
        max_ep_len: 100,
        ..DtConfig::quick()
    };
    let mut ck = Checkpoint::init(&cfg, Normalization::identity(17, 8), 11).unwrap();
    // Trained-looking magnitudes and biases, so pruning changes the output.
    for (i, p) in ck.weights.values_mut().enumerate() {
        for (j, v) in p.data.iter_mut().enumerate() {
            *v = *v * 8.0 + 0.05 * ((i * 13 + j) as f32 * 0.7).sin();
        }
    }
    ck
}

fn context() -> dt_runtime::OwnedContext {
    let n = 4;
    dt_runtime::OwnedContext {
        states: (0..n * 17).map(|i| (i as f32 * 0.37).sin()).collect(),
        actions: (0..(n - 1) * 8)
            .map(|i| (i as f32 * 0.21).cos() * 0.5)
            .collect(),
        returns_to_go: (0..n).map(|i| 2.0 - 0.1 * i as f32).collect(),
        timesteps: (10..10 + n as u32).collect(),
    }
}

#[test]
fn the_smaller_blob_acts_like_the_masked_model() {
    let ck = model();
    let spec = PruneSpec {
        unstructured: 0.3,
        structured: 0.5,
        heads: 0.5,
        global: false,
    };
    let dt_compress::Pruned {
        checkpoint: pruned,
        masks,
    } = prune(&ck, &spec).unwrap();
    assert!(masks.contains_key("encoder.h.0.mlp.c_fc.weight"));
    let blob = to_blob(&pruned, &ExportOptions::fp32()).unwrap();
    let rt = dt_runtime::Model::parse(&blob).unwrap();
    for l in 0..2 {
        let shape = rt.layer(l);
        assert_eq!(
            shape.mlp,
            48 - units_to_prune(0.5, 48),
            "neurons kept in block {l}"
        );
        assert_eq!(shape.n_head, 2, "heads kept in block {l}");
    }
    let full = to_blob(&ck, &ExportOptions::fp32()).unwrap();
    assert!(
        blob.len() < full.len() * 3 / 4,
        "{} vs {}",
        blob.len(),
        full.len()
    );

    let owned = context();
    let ctx = owned.view();
    let act = |ck: &dt_model::Checkpoint| ck.model().unwrap().act(&ck.normalization, &ctx).unwrap();
    let (candle, unpruned) = (act(&pruned), act(&ck));
    let mut scratch = vec![0.0; rt.scratch_len()];
    let mut out = [0.0f32; 8];
    rt.infer(&ctx, &mut scratch, &mut out).unwrap();
    for j in 0..8 {
        assert!(
            (out[j] - candle[j]).abs() <= 1e-5 * candle[j].abs().max(1.0),
            "joint {j}: runtime {} vs masked candle {}",
            out[j],
            candle[j]
        );
    }
    let moved = (0..8)
        .map(|j| (candle[j] - unpruned[j]).abs())
        .fold(0.0, f32::max);
    assert!(moved > 1e-3, "pruning changed the action ({moved})");

    let back = import_blob(&blob, &pruned).unwrap();
    assert_eq!(
        back.weights, pruned.weights,
        "import puts kept units back in place"
    );
}

#[test]
fn pruning_counts_and_keeps_what_is_asked() {
    let ck = model();
    let p = prune(
        &ck,
        &PruneSpec {
            unstructured: 0.5,
            ..PruneSpec::default()
        },
    )
    .unwrap()
    .checkpoint;
    let w = &p.weights["encoder.h.1.mlp.c_proj.weight"].data;
    assert_eq!(
        w.iter().filter(|v| **v == 0.0).count(),
        units_to_prune(0.5, w.len())
    );
    assert!((sparsity(&p) - 0.5).abs() < 0.01, "{}", sparsity(&p));
    // Biases, LayerNorms and the timestep embedding are never pruned.
    assert_eq!(
        p.weights["encoder.h.0.ln_1.weight"],
        ck.weights["encoder.h.0.ln_1.weight"]
    );
    assert_eq!(
        p.weights["embed_timestep.weight"],
        ck.weights["embed_timestep.weight"]
    );

    // Global: one threshold for all, so tensors end up unequally sparse.
    let g = prune(
        &ck,
        &PruneSpec {
            unstructured: 0.5,
            global: true,
            ..PruneSpec::default()
        },
    )
    .unwrap()
    .checkpoint;
    assert!((sparsity(&g) - 0.5).abs() < 0.01);
    let share = |name: &str| {
        let d = &g.weights[name].data;
        d.iter().filter(|v| **v == 0.0).count() as f64 / d.len() as f64
    };
    assert!((share("embed_state.weight") - share("encoder.h.0.mlp.c_fc.weight")).abs() > 0.01);

    // Nonsense fractions are refused.
    assert!(prune(
        &ck,
        &PruneSpec {
            structured: 1.5,
            ..PruneSpec::default()
        }
    )
    .is_err());
    // Never the last neuron or head.
    let all = prune(
        &ck,
        &PruneSpec {
            structured: 1.0,
            heads: 1.0,
            ..PruneSpec::default()
        },
    )
    .unwrap()
    .checkpoint;
    let rt_blob = to_blob(&all, &ExportOptions::fp32()).unwrap();
    let rt = dt_runtime::Model::parse(&rt_blob).unwrap();
    assert_eq!((rt.layer(0).mlp, rt.layer(0).n_head), (1, 1));
}
