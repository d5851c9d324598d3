//! Structure-aware hostile `.tdt` blobs, shared by the Rust and the C ABI fuzz runs.
#![allow(dead_code)] // each test binary uses its own subset

use dt_fuzz::{mutate_bytes, Rng};
use dt_runtime::writer::{encode_tensor, write_blob, BlobSpec};
use dt_runtime::{Activation, Config, Encoding, Granularity, LayerShape, Scheme, Slot, Values};

fn random_encoding(rng: &mut Rng) -> Encoding {
    let values = match rng.below(4) {
        0 => Values::F32,
        1 => Values::F16,
        _ => Values::Quant {
            bits: 1 + rng.below(8) as u8,
            scheme: *rng.pick(&[Scheme::Symmetric, Scheme::Asymmetric]),
            granularity: {
                let group = *rng.pick(&[1, 2, 3, 8, 32]);
                *rng.pick(&[
                    Granularity::Tensor,
                    Granularity::Channel,
                    Granularity::Group(group),
                ])
            },
        },
    };
    let sparse = rng.chance(0.2)
        && !matches!(
            values,
            Values::Quant {
                granularity: Granularity::Channel,
                ..
            }
        );
    Encoding { values, sparse }
}

/// A valid blob of a random small model, every tensor in a random encoding.
pub fn valid_blob(rng: &mut Rng) -> Vec<u8> {
    let hidden = *rng.pick(&[4, 8, 16]);
    let head_dim = *rng.pick(&[2, 4]);
    let max_ep_len = 1 + rng.below(40);
    let config = Config {
        state_dim: 1 + rng.below(6),
        act_dim: 1 + rng.below(4),
        context: 1 + rng.below(4),
        hidden,
        n_layer: 1 + rng.below(2),
        head_dim,
        max_ep_len,
        activation: *rng.pick(&[Activation::Relu, Activation::GeluNew, Activation::Gelu]),
        action_tanh: rng.chance(0.5),
        ln_eps: 1e-5,
        return_scale: 10.0,
        return_horizon: if rng.chance(0.5) {
            0
        } else {
            1 + rng.below(max_ep_len)
        },
    };
    let layers: Vec<LayerShape> = (0..config.n_layer)
        .map(|_| LayerShape {
            n_head: 1 + rng.below(hidden / head_dim),
            mlp: 1 + rng.below(2 * hidden),
        })
        .collect();
    let spec = BlobSpec {
        config,
        state_mean: (0..config.state_dim).map(|i| i as f32 * 0.1).collect(),
        state_std: vec![1.5; config.state_dim],
        action_offset: vec![0.1; config.act_dim],
        action_scale: vec![0.7; config.act_dim],
        layers,
    };
    let tensors: Vec<_> = (0..dt_runtime::tensor_count(config.n_layer))
        .map(|i| {
            let slot = Slot::at(i, config.n_layer).expect("a slot per index");
            let [rows, cols] = dt_runtime::shape_of(&spec.config, slot, |l| spec.layers[l]);
            let values: Vec<f32> = (0..rows * cols)
                .map(|_| {
                    if rng.chance(0.3) {
                        0.0
                    } else {
                        (rng.u64() >> 40) as f32 / 8e6 - 1.0
                    }
                })
                .collect();
            let e = random_encoding(rng);
            encode_tensor(&values, rows, cols, e)
                .or_else(|_| encode_tensor(&values, rows, cols, Encoding::F32))
                .expect("f32 always encodes")
        })
        .collect();
    write_blob(&spec, &tensors).expect("a valid spec writes")
}

pub fn fix_header(blob: &mut [u8]) {
    if blob.len() < 16 {
        return;
    }
    let len = (blob.len() - 16) as u32;
    blob[8..12].copy_from_slice(&len.to_le_bytes());
    let crc = dt_runtime::crc32::crc32(&blob[16..]);
    blob[12..16].copy_from_slice(&crc.to_le_bytes());
}

/// Where the table starts in a blob whose config and layers are intact.
fn table_at(blob: &[u8]) -> Option<(usize, usize)> {
    let u16_at =
        |at: usize| Some(u16::from_le_bytes([*blob.get(16 + at)?, *blob.get(17 + at)?]) as usize);
    let (s, a, n) = (u16_at(0)?, u16_at(2)?, u16_at(8)?);
    let start = 16 + 32 + 4 * n + 4 * (2 * s + 2 * a);
    Some((start, dt_runtime::tensor_count(n)))
}

/// A blob case: a valid blob with hostile fields (its CRC fixed, most of the time, so the
/// parser's checks past it are reached), or byte mutations.
pub fn blob_case(rng: &mut Rng) -> Vec<u8> {
    let mut b = valid_blob(rng);
    for _ in 0..rng.below(4) {
        match rng.below(5) {
            0 => {
                // A config field: u16 dims, u32 max_ep_len, flags, epsilon, scale, count.
                let (at, width) = *rng.pick(&[
                    (0, 2),
                    (2, 2),
                    (4, 2),
                    (6, 2),
                    (8, 2),
                    (10, 2),
                    (12, 4),
                    (16, 1),
                    (17, 1),
                    (18, 2),
                    (20, 4),
                    (24, 4),
                    (28, 4),
                ]);
                let v = rng.hostile_u32().to_le_bytes();
                if 16 + at + width <= b.len() {
                    b[16 + at..16 + at + width].copy_from_slice(&v[..width]);
                }
            }
            1 | 2 => {
                // A table entry's encoding byte, bits, scheme, granularity, group size, rows,
                // cols, stored count, offset or length.
                if let Some((start, n)) = table_at(&b) {
                    let entry = start + 76 * rng.below(n);
                    let (field, width) = *rng.pick(&[
                        (48, 1),
                        (49, 1),
                        (50, 1),
                        (51, 1),
                        (52, 2),
                        (56, 4),
                        (60, 4),
                        (64, 4),
                        (68, 4),
                        (72, 4),
                    ]);
                    let v = rng.hostile_u32().to_le_bytes();
                    if entry + field + width <= b.len() {
                        b[entry + field..entry + field + width].copy_from_slice(&v[..width]);
                    }
                }
            }
            3 => {
                // A layer record's heads or MLP width.
                if b.len() > 16 + 36 {
                    let at = 16 + 32 + 2 * rng.below(4);
                    if at + 2 <= b.len() {
                        b[at..at + 2].copy_from_slice(&(rng.hostile_u32() as u16).to_le_bytes());
                    }
                }
            }
            _ => mutate_bytes(rng, &mut b),
        }
    }
    if rng.chance(0.9) {
        fix_header(&mut b);
    }
    b
}
