//! Support for the workspace-level tests: checkpoints with random, non-trivial weights.

/// README.md's Rust snippets, compiled as doctests so they cannot drift from the API.
#[cfg(doctest)]
#[doc = include_str!("../../README.md")]
pub struct ReadmeSnippets;

/// docs/runtime.md's Rust snippets, compiled the same way.
#[cfg(doctest)]
#[doc = include_str!("../../docs/runtime.md")]
pub struct RuntimeSnippets;

/// docs/robot.md's Rust snippets, compiled the same way.
#[cfg(doctest)]
#[doc = include_str!("../../docs/robot.md")]
pub struct RobotSnippets;

use dt_model::{Checkpoint, DtConfig, Normalization};
use dt_runtime::OwnedContext;

/// A small decision transformer for the workspace tests: Bittle's 17 observations and 8
/// actions, K 4, hidden 32, 2 blocks of 2 heads, MLP 64.
pub fn small_config() -> DtConfig {
    DtConfig {
        context: 4,
        hidden: 32,
        n_layer: 2,
        n_head: 2,
        mlp: 64,
        ..DtConfig::quick()
    }
}

/// A checkpoint of `cfg` whose weights are uniform with fan-in scaling (so activations are
/// of order one, unlike GPT-2's 0.02 init), LayerNorm weights near 1, and a normalisation that
/// is not the identity.
pub fn random_checkpoint(cfg: &DtConfig, seed: u64) -> Checkpoint {
    let mut rng = dt_sim::Rng::new(seed, 0);
    let norm = Normalization {
        state_mean: (0..cfg.state_dim)
            .map(|_| 0.5 * rng.symmetric(1.0))
            .collect(),
        state_std: (0..cfg.state_dim)
            .map(|_| 1.0 + rng.symmetric(1.0).abs())
            .collect(),
        action_offset: (0..cfg.act_dim).map(|_| 0.3 * rng.symmetric(1.0)).collect(),
        action_scale: (0..cfg.act_dim)
            .map(|_| 1.0 + rng.symmetric(1.0).abs())
            .collect(),
        return_scale: 50.0,
        return_horizon: 0,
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
            let u = rng.symmetric(1.0);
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
pub fn random_context(cfg: &DtConfig, n: usize, t_last: u32, seed: u64) -> OwnedContext {
    let mut rng = dt_sim::Rng::new(seed, 0);
    OwnedContext {
        states: (0..n * cfg.state_dim)
            .map(|_| 2.0 * rng.symmetric(1.0))
            .collect(),
        actions: (0..n * cfg.act_dim).map(|_| rng.symmetric(1.0)).collect(),
        returns_to_go: (0..n).map(|i| 200.0 - 2.5 * i as f32).collect(),
        timesteps: (0..n as u32).map(|i| t_last + 1 + i - n as u32).collect(),
    }
}
