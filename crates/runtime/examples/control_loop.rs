//! A firmware-shaped control loop: the blob is compiled into the binary with
//! `include_bytes!` (no alignment needed), memory is fixed-size arrays, nothing allocates.
//!
//! Run it with `cargo run -p dt-runtime --example control_loop`. On a robot, put your own
//! `model.tdt` (from `tinydt compress`) in the `include_bytes!`, size `MEMORY` from
//! `Policy::memory_len` (printed by `tinydt inspect model.tdt`), read the IMU where this reads
//! a fake sensor, and send the action to the servos.

use dt_runtime::{Model, Policy};

/// The model: here the tiny golden test blob (5 observations, 3 actions, K 4).
static BLOB: &[u8] = include_bytes!("../tests/golden/tiny.tdt");

/// f32 values of working memory (scratch plus the context window); 33 Ki values = 132 KiB
/// covers the paper's model with the portable kernel a microcontroller runs (32,835 f32; a
/// test pins it). A firmware would put this in a `static`.
const MEMORY: usize = 33 * 1024;
/// Longest context this firmware supports.
const MAX_K: usize = 64;

fn main() -> Result<(), dt_runtime::Error> {
    let model = Model::parse(BLOB)?;
    let c = *model.config();
    println!(
        "model: {} observations, {} actions, K {}, {} blocks; needs {} f32 of memory",
        c.state_dim,
        c.act_dim,
        c.context,
        c.n_layer,
        Policy::memory_len(&model)
    );
    let mut memory = [0.0f32; MEMORY];
    let mut timesteps = [0u32; MAX_K];
    let target_return = 40.0;
    let mut policy = Policy::new(model, &mut memory, &mut timesteps, target_return)?;

    let mut observation = [0.0f32; 5];
    let mut action = [0.0f32; 3];
    let mut reward = 0.0;
    for step in 0..10 {
        // A fake sensor: a slow oscillation the policy reacts to.
        for (i, o) in observation.iter_mut().enumerate() {
            *o = libm::sinf(0.3 * step as f32 + i as f32);
        }
        policy.act(
            &observation[..c.state_dim],
            reward,
            &mut action[..c.act_dim],
        )?;
        // A fake reward: forward progress stands in for the IMU-based one.
        reward = 1.0 + 0.1 * action[0];
        println!(
            "step {step:2}: return-to-go {:6.2}, action {:?}",
            policy.return_to_go(),
            &action[..c.act_dim]
        );
    }
    Ok(())
}
