//! The runtime's forward pass against an independent f64 reference that runs Hugging Face's
//! full padded sequence, for every encoding and context length.

mod common;

use common::*;
use dt_runtime::{
    Encoding, Granularity, Kernel, LayerShape, Model, OwnedPolicy, Plan, Scheme, Slot, Values,
};
use dt_runtime::{Global, Part};

fn run(model: &Model<'_>, kernel: Kernel, ctx: &Ctx) -> Vec<f32> {
    let mut scratch = vec![f32::NAN; model.scratch_len()];
    let mut action = vec![0.0; model.config().act_dim];
    model
        .infer_with(kernel, &ctx.view(), &mut scratch, &mut action)
        .unwrap();
    action
}

fn kernels() -> impl Iterator<Item = Kernel> {
    Kernel::available()
}

/// On aarch64 (a Raspberry Pi, or this suite under QEMU from an x86-64 host) the NEON kernel
/// is the one picked, and so among the kernels every test here runs.
#[cfg(target_arch = "aarch64")]
#[test]
fn neon_is_the_fastest_kernel_on_aarch64() {
    assert_eq!(Kernel::best().name(), "neon");
    assert!(kernels().any(|k| k.name() == "neon"));
}

#[test]
fn f32_blob_matches_reference_at_every_context_length() {
    let tiny = Tiny::new(1);
    let (config, model) = (tiny.config, tiny.model());
    let w = &tiny.weights;
    for n in 1..=config.context {
        for seed in 0..3 {
            let ctx = random_context(&config, n, 10 + n as u32, seed);
            let want = reference(w, &ctx);
            for kernel in kernels() {
                let got = run(&model, kernel, &ctx);
                let err = max_rel_err(&got, &want);
                assert!(
                    err < 1e-5,
                    "n {n} kernel {} err {err}: {got:?} vs {want:?}",
                    kernel.name()
                );
            }
        }
    }
}

#[test]
fn actions_given_for_the_current_step_are_ignored() {
    let tiny = Tiny::new(2);
    let (config, model) = (tiny.config, tiny.model());
    let mut ctx = random_context(&config, 3, 5, 9);
    let a = run(&model, Kernel::portable(), &ctx);
    let ad = config.act_dim;
    ctx.actions.truncate(2 * ad);
    assert_eq!(run(&model, Kernel::portable(), &ctx), a);
    ctx.actions.extend(vec![7.0; ad]);
    assert_eq!(run(&model, Kernel::portable(), &ctx), a);
}

#[test]
fn every_encoding_matches_the_reference_on_its_dequantized_weights() {
    let config = tiny_config();
    let w = random_weights(config, uniform_layers(&config, 2, 24), 3);
    let ctx = random_context(&config, 4, 30, 4);
    let encodings = std::iter::once(Encoding::F16).chain(Encoding::every_quantized(&[8, 5]));
    for enc in encodings {
        let bytes = blob(&w, |slot| {
            if slot.is_linear_weight() || slot == Slot::Global(Global::TimestepEmbedding) {
                enc
            } else {
                Encoding::F32
            }
        });
        let model = Model::parse(&bytes).unwrap();
        let want = reference(&decoded(&model, &w.spec), &ctx);
        for kernel in kernels() {
            let got = run(&model, kernel, &ctx);
            let err = max_rel_err(&got, &want);
            assert!(err < 1e-5, "{enc:?} kernel {} err {err}", kernel.name());
        }
    }
}

#[test]
fn quantized_vectors_and_norms_work_too() {
    let config = tiny_config();
    let w = random_weights(config, uniform_layers(&config, 2, 24), 5);
    let ctx = random_context(&config, 4, 30, 6);
    let enc = Encoding::quant(6, Scheme::Asymmetric, Granularity::Group(4));
    let bytes = blob(&w, |_| enc);
    let model = Model::parse(&bytes).unwrap();
    let want = reference(&decoded(&model, &w.spec), &ctx);
    assert!(max_rel_err(&run(&model, Kernel::best(), &ctx), &want) < 1e-5);
}

#[test]
fn sparse_tensors_equal_dense_ones_with_the_same_zeros() {
    let config = tiny_config();
    let mut w = random_weights(config, uniform_layers(&config, 2, 24), 7);
    let mut rng = Rng::new(8);
    for (i, (_, _, v)) in w.tensors.iter_mut().enumerate() {
        if Slot::at(i, config.n_layer).unwrap().is_linear_weight() {
            v.iter_mut().for_each(|x| {
                if rng.uniform() < 0.2 {
                    *x = 0.0
                }
            });
        }
    }
    let ctx = random_context(&config, 4, 12, 9);
    for values in [
        Values::F32,
        Values::F16,
        Values::Quant {
            bits: 4,
            scheme: Scheme::Asymmetric,
            granularity: Granularity::Group(8),
        },
    ] {
        let dense = Encoding {
            values,
            sparse: false,
        };
        let sparse = Encoding {
            values,
            sparse: true,
        };
        let pick = |enc: Encoding| {
            move |slot: Slot| {
                if slot.is_linear_weight() {
                    enc
                } else {
                    Encoding::F32
                }
            }
        };
        let (db, sb) = (blob(&w, pick(dense)), blob(&w, pick(sparse)));
        let (dm, sm) = (Model::parse(&db).unwrap(), Model::parse(&sb).unwrap());
        if matches!(values, Values::F32 | Values::F16) {
            assert_eq!(
                run(&dm, Kernel::portable(), &ctx),
                run(&sm, Kernel::portable(), &ctx)
            );
        }
        let want = reference(&decoded(&sm, &w.spec), &ctx);
        assert!(
            max_rel_err(&run(&sm, Kernel::best(), &ctx), &want) < 1e-5,
            "{values:?}"
        );
        if values == Values::F16 {
            assert!(sb.len() < db.len(), "80% dense f16 is smaller as a bitmask");
        }
    }
}

#[test]
fn structurally_pruned_blocks_have_their_own_sizes() {
    let mut config = tiny_config();
    config.n_layer = 3;
    let layers = vec![
        LayerShape { n_head: 2, mlp: 24 },
        LayerShape { n_head: 1, mlp: 7 },
        LayerShape { n_head: 2, mlp: 40 },
    ];
    let w = random_weights(config, layers, 10);
    let bytes = blob(&w, |_| Encoding::F32);
    let model = Model::parse(&bytes).unwrap();
    assert_eq!(model.layer(1), LayerShape { n_head: 1, mlp: 7 });
    assert_eq!(
        model
            .tensor(Slot::Layer(1, Part::AttnWeight))
            .unwrap()
            .rows(),
        24
    );
    for n in [1, 4] {
        let ctx = random_context(&config, n, 20, 11);
        let want = reference(&w, &ctx);
        for kernel in kernels() {
            assert!(max_rel_err(&run(&model, kernel, &ctx), &want) < 1e-5);
        }
    }
}

#[test]
fn paper_sized_model_matches_reference_on_both_kernels() {
    let config = paper_config();
    let w = random_weights(config, uniform_layers(&config, 1, 512), 12);
    let enc = Encoding::quant(4, Scheme::Symmetric, Granularity::Group(32));
    let bytes = blob(&w, |slot| {
        if slot.is_linear_weight() && slot != Slot::Global(Global::ReturnWeight) {
            enc
        } else {
            Encoding::F16
        }
    });
    let model = Model::parse(&bytes).unwrap();
    // What a microcontroller (the portable kernel) needs; host SIMD kernels may take more.
    let device = 4 * model.scratch_len_for(&Plan::new(Kernel::portable()));
    assert!(device <= 128 * 1024, "scratch {device}");
    // README's control loop gives the policy 33 Ki f32: scratch plus the context window.
    let window = config.context * (config.state_dim + config.act_dim + 1);
    let memory = device / 4 + window;
    assert!(memory <= 33 * 1024, "policy memory {memory} f32");
    let ctx = random_context(&config, 20, 700, 13);
    let want = reference(&decoded(&model, &w.spec), &ctx);
    for kernel in kernels() {
        let err = max_rel_err(&run(&model, kernel, &ctx), &want);
        assert!(err < 1e-5, "kernel {} err {err}", kernel.name());
    }
}

#[test]
fn policy_runs_the_sliding_window() {
    let tiny = Tiny::new(14);
    let (config, model) = (tiny.config, tiny.model());
    let target = 40.0f32;
    let mut policy = OwnedPolicy::new(model, target).unwrap();
    let mut rng = Rng::new(15);
    let mut history = History::new(target);
    let mut reward = 0.0;
    for step in 0..10u32 {
        let obs: Vec<f32> = (0..config.state_dim).map(|_| rng.uniform()).collect();
        let mut action = vec![0.0; config.act_dim];
        policy.act(&obs, reward, &mut action).unwrap();
        let ctx = history.push(&model, &obs, reward);
        let want = run(&model, Kernel::best(), &ctx);
        assert_eq!(action, want, "step {step}");
        history.record(&action);
        reward = 1.0 + rng.uniform();
    }
}

#[test]
fn bad_inputs_are_errors() {
    let tiny = Tiny::new(16);
    let (config, model) = (tiny.config, tiny.model());
    let mut scratch = vec![0.0; model.scratch_len()];
    let mut action = vec![0.0; 3];
    let ctx = random_context(&config, 2, 3, 1);
    let mut bad = ctx.view();
    bad.states = &ctx.states[1..];
    assert!(model.infer(&bad, &mut scratch, &mut action).is_err());
    let mut nan = random_context(&config, 2, 3, 1);
    nan.states[0] = f32::NAN;
    assert_eq!(
        model.infer(&nan.view(), &mut scratch, &mut action),
        Err(dt_runtime::Error::NonFiniteInput)
    );
    let late = random_context(&config, 2, 50, 1);
    assert!(matches!(
        model.infer(&late.view(), &mut scratch, &mut action),
        Err(dt_runtime::Error::TimestepOutOfRange { .. })
    ));
    let long = random_context(&config, 5, 10, 1);
    assert!(model
        .infer(&long.view(), &mut scratch, &mut action)
        .is_err());
    let mut small = vec![0.0; model.scratch_len() - 1];
    assert!(matches!(
        model.infer(&ctx.view(), &mut small, &mut action),
        Err(dt_runtime::Error::ScratchTooSmall { .. })
    ));
}

fn run_q8(model: &Model<'_>, kernel: Kernel, ctx: &Ctx) -> Vec<f32> {
    let mut scratch = vec![f32::NAN; model.scratch_len_q8()];
    let mut qscratch = vec![0i8; model.qscratch_len()];
    let mut action = vec![0.0; model.config().act_dim];
    model
        .infer_q8(
            kernel,
            &ctx.view(),
            &mut scratch,
            &mut qscratch,
            &mut action,
        )
        .unwrap();
    action
}

/// The int8 mode is approximate: each kernel's int8 actions stay near its exact ones. (The
/// two kernels' int8 actions are not compared with each other: their f32 parts differ by
/// rounding, and a rounding-level difference can move an activation across a quantization
/// step; the int8 kernels themselves agree on equal inputs, see the kernels' unit tests.)
#[test]
fn int8_activations_stay_close_to_f32() {
    let config = paper_config();
    let w = random_weights(config, uniform_layers(&config, 1, 512), 21);
    let mut worst = 0.0f64;
    for (bits, scheme) in [
        (4, Scheme::Symmetric),
        (4, Scheme::Asymmetric),
        (8, Scheme::Symmetric),
        (2, Scheme::Symmetric),
        (1, Scheme::Symmetric),
    ] {
        let enc = Encoding::quant(bits, scheme, Granularity::Group(32));
        let bytes = blob(&w, |slot| {
            if slot.is_linear_weight() {
                enc
            } else {
                Encoding::F32
            }
        });
        let model = Model::parse(&bytes).unwrap();
        for seed in 0..3 {
            let ctx = random_context(&config, 20, 300, 30 + seed);
            for kernel in kernels() {
                let exact: Vec<f64> = run(&model, kernel, &ctx)
                    .iter()
                    .map(|v| *v as f64)
                    .collect();
                let err = max_rel_err(&run_q8(&model, kernel, &ctx), &exact);
                assert!(
                    err < 0.05,
                    "bits {bits} {scheme:?} seed {seed} kernel {}: {err}",
                    kernel.name()
                );
                worst = worst.max(err);
            }
        }
    }
    assert!(worst > 0.0, "the int8 mode must actually quantize");
}

#[test]
fn int8_mode_leaves_float_weights_in_f32() {
    let tiny = Tiny::new(22);
    let (config, model) = (tiny.config, tiny.model());
    let ctx = random_context(&config, 4, 9, 1);
    assert_eq!(
        run_q8(&model, Kernel::portable(), &ctx),
        run(&model, Kernel::portable(), &ctx)
    );
    let portable = Plan::new(Kernel::portable()).with_int8(true);
    let mut small = vec![0i8; model.qscratch_len_for(&portable) - 1];
    let mut scratch = vec![0.0; model.scratch_len_q8()];
    let mut a = vec![0.0; 3];
    assert!(model
        .infer_q8(
            Kernel::portable(),
            &ctx.view(),
            &mut scratch,
            &mut small,
            &mut a
        )
        .is_err());
}
