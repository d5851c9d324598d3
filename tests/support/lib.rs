//! Support for the workspace-level tests: checkpoints with random, non-trivial weights.

/// README.md's Rust snippets, compiled as doctests so they cannot drift from the API.
#[cfg(doctest)]
#[doc = include_str!("../../README.md")]
pub struct ReadmeSnippets;

use dt_model::{Checkpoint, DtConfig, Normalization};

/// Deterministic xorshift numbers in [-1, 1).
#[derive(Debug)]
pub struct Rng(u64);

impl Rng {
    /// A generator from `seed`.
    pub fn new(seed: u64) -> Rng {
        Rng(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1)
    }

    /// The next number in [-1, 1).
    pub fn uniform(&mut self) -> f32 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0
    }
}

/// A checkpoint of `cfg` whose weights are uniform with fan-in scaling (so activations are
/// of order one, unlike GPT-2's 0.02 init), LayerNorm weights near 1, and a normalisation that
/// is not the identity.
pub fn random_checkpoint(cfg: &DtConfig, seed: u64) -> Checkpoint {
    let mut rng = Rng::new(seed);
    let norm = Normalization {
        state_mean: (0..cfg.state_dim).map(|_| 0.5 * rng.uniform()).collect(),
        state_std: (0..cfg.state_dim)
            .map(|_| 1.0 + rng.uniform().abs())
            .collect(),
        action_offset: (0..cfg.act_dim).map(|_| 0.3 * rng.uniform()).collect(),
        action_scale: (0..cfg.act_dim)
            .map(|_| 1.0 + rng.uniform().abs())
            .collect(),
        return_scale: 50.0,
    };
    let mut ck = Checkpoint::init(cfg, norm, seed).expect("init");
    for (name, p) in ck.weights.iter_mut() {
        let ln_weight = name.contains("ln") && name.ends_with(".weight");
        let fan_in = match p.shape.as_slice() {
            [_] => 1.0,
            [r, c] if name.contains(".c_") => *r as f32,
            [_, c] => *c as f32,
            _ => 1.0,
        };
        for v in p.data.iter_mut() {
            let u = rng.uniform();
            *v = if name == "encoder.wpe.weight" {
                0.0
            } else if ln_weight {
                1.0 + 0.2 * u
            } else if name.ends_with(".bias") {
                0.2 * u
            } else {
                u * (3.0 / fan_in).sqrt()
            };
        }
    }
    ck
}

/// A context of `n` steps ending at timestep `t_last`: (states, actions, returns, timesteps).
pub fn random_context(
    cfg: &DtConfig,
    n: usize,
    t_last: u32,
    seed: u64,
) -> (Vec<f32>, Vec<f32>, Vec<f32>, Vec<u32>) {
    let mut rng = Rng::new(seed);
    let states = (0..n * cfg.state_dim)
        .map(|_| 2.0 * rng.uniform())
        .collect();
    let actions = (0..n * cfg.act_dim).map(|_| rng.uniform()).collect();
    let rtg = (0..n).map(|i| 200.0 - 2.5 * i as f32).collect();
    let ts = (0..n as u32).map(|i| t_last + 1 + i - n as u32).collect();
    (states, actions, rtg, ts)
}
