//! Exact-parity mode: with f32 activations, dt-runtime's actions equal the candle model's on
//! the fake-quantized checkpoint (the weights the runtime dequantizes, bit for bit) within
//! 1e-5 relative (`|a − b| ≤ 1e-5 · max(1, |b|)`), for every bit width and granularity, both
//! kernels, every context length.

use dt_compress::{fake_quantize, to_blob, ExportOptions};
use dt_model::DtConfig;
use dt_runtime::{Granularity, Kernel, Model, Scheme};
use tinydt_tests::{random_checkpoint, random_context, small_config};

const TOLERANCE: f32 = 1e-5;

fn kernels() -> impl Iterator<Item = Kernel> {
    Kernel::available()
}

fn check(cfg: &DtConfig, opts: &ExportOptions, seed: u64, lengths: &[usize]) {
    let ck = random_checkpoint(cfg, seed);
    let blob = to_blob(&ck, opts).unwrap();
    let model = Model::parse(&blob).unwrap();
    let candle = fake_quantize(&ck, opts).unwrap().model().unwrap();
    let mut scratch = vec![0.0; model.scratch_len()];
    for &n in lengths {
        let owned = random_context(cfg, n, 40 + n as u32, seed + n as u64);
        let ctx = owned.view();
        let want = candle.act(&ck.normalization, &ctx).unwrap();
        for kernel in kernels() {
            let mut got = vec![0.0; cfg.act_dim];
            model
                .infer_with(kernel, &ctx, &mut scratch, &mut got)
                .unwrap();
            for (g, w) in got.iter().zip(&want) {
                assert!(
                    (g - w).abs() <= TOLERANCE * w.abs().max(1.0),
                    "{opts:?} n {n} kernel {}: runtime {got:?} candle {want:?}",
                    kernel.name()
                );
            }
        }
    }
}

#[test]
fn fp32_blob_matches_candle_at_every_context_length() {
    let cfg = DtConfig::quick();
    let lengths: Vec<usize> = (1..=cfg.context).collect();
    check(&cfg, &ExportOptions::fp32(), 1, &lengths);
}

#[test]
fn every_bit_width_and_granularity_matches_candle() {
    let cfg = small_config();
    for bits in 1..=8 {
        for granularity in [
            Granularity::Tensor,
            Granularity::Channel,
            Granularity::Group(32),
            Granularity::Group(8),
        ] {
            for scheme in [Scheme::Symmetric, Scheme::Asymmetric] {
                let opts = ExportOptions {
                    scheme,
                    ..ExportOptions::quantized(bits, granularity)
                };
                check(&cfg, &opts, 2 + bits as u64, &[1, 4]);
            }
        }
    }
}

#[test]
fn paper_model_at_int4_matches_candle() {
    let cfg = DtConfig::paper();
    check(
        &cfg,
        &ExportOptions::quantized(4, Granularity::Group(32)),
        3,
        &[1, 20],
    );
}

#[test]
fn gelu_models_match_candle() {
    for activation in [dt_model::Activation::GeluNew, dt_model::Activation::Gelu] {
        let cfg = DtConfig {
            activation,
            context: 3,
            ..DtConfig::quick()
        };
        check(
            &cfg,
            &ExportOptions::quantized(6, Granularity::Group(16)),
            4,
            &[3],
        );
    }
}
