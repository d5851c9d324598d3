//! dt-runtime: run a compressed decision transformer on a robot's own computer.
//!
//! `#![no_std]`, no allocation on the inference path, no dependency but `libm` (so a host and
//! a microcontroller compute the same transcendental functions), no `unsafe` outside the
//! SIMD kernels (AVX-512 and VNNI, AVX2, NEON). A `.tdt` blob is parsed in place from `&[u8]` (an `include_bytes!`
//! static works: nothing assumes alignment), and inference writes into caller-provided
//! scratch:
//!
//! ```
//! # fn demo(blob: &[u8]) -> Result<(), dt_runtime::Error> {
//! use dt_runtime::{Model, Policy};
//! let model = Model::parse(blob)?;
//! let mut memory = vec![0.0f32; Policy::memory_len(&model)]; // or a static array
//! let mut timesteps = vec![0u32; model.config().context];
//! let mut policy = Policy::new(model, &mut memory, &mut timesteps, 200.0)?;
//! let (observation, mut action) = ([0.0f32; 17], [0.0f32; 8]);
//! policy.act(&observation, 0.0, &mut action)?; // then act(next_obs, reward, ...) each step
//! # Ok(()) }
//! ```
//!
//! # What a target needs
//! - 32-bit or 64-bit, with `f32` arithmetic (a hardware FPU such as the ESP32's or a
//!   Cortex-M4F's makes it fast; soft-float works, slowly).
//! - RAM for the scratch: [`Model::scratch_bytes`] (126 KiB for the paper's model: K 20,
//!   hidden 128, 3 blocks, MLP 512, with the portable kernel a microcontroller runs; host
//!   SIMD kernels take more) plus the window, [`Policy::memory_len`] f32s in all; the blob
//!   itself can stay in flash. With [`Policy::carrying_memory_len`] (a window of block 0's
//!   queries, keys and values more: 11 KiB for the board's tiny model, 89 KiB for the
//!   paper's) a policy projects only each step's new tokens, the same actions with 10–18%
//!   fewer multiply-adds.
//! - Features: `alloc` adds the writer (module `writer`), `OwnedPolicy`, `BatchPolicy` and
//!   [`Trajectory`] (one episode as plain arrays, shared by the episode reader and training);
//!   `std` adds run-time detection of AVX2, AVX-512F and AVX-512 VNNI (without it, a kernel is
//!   used when compiled with its target features, e.g. `-C target-feature=+avx2,+fma,+f16c`).
//! - A velocity for the policy's state: [`VelocityEstimator`] computes it on the board from the
//!   gyro, the accelerometer and the commanded joint angles (the simulator's `--imu estimated`
//!   runs the same code).
//! - Many episodes at once (a host evaluating): [`Model::infer_batch`] with a [`Plan`], or
//!   `BatchPolicy` (feature `alloc`); each context's action is bit for bit what it gets alone.
//!
//! # The `.tdt` format, versions 1 and 2
//! Little-endian, byte-oriented, no padding or alignment anywhere.
//!
//! **Header** (16 bytes)
//!
//! | offset | type | field |
//! |---|---|---|
//! | 0 | `[u8; 6]` | magic `TINYDT` |
//! | 6 | u16 | format version: 1, or 2 when the return horizon is not 0 |
//! | 8 | u32 | payload length in bytes (the blob is exactly 16 + this) |
//! | 12 | u32 | CRC-32 (IEEE, as zlib) of the payload |
//!
//! **Payload**: config block, layer records, normalisation, tensor table, data section.
//!
//! Config block (32 bytes, offsets from the payload's start):
//!
//! | offset | type | field | rule |
//! |---|---|---|---|
//! | 0 | u16 | `state_dim` | 1–1024 |
//! | 2 | u16 | `act_dim` | 1–256 |
//! | 4 | u16 | `context` K (timesteps) | 1–1024 |
//! | 6 | u16 | `hidden` | 1–4096 |
//! | 8 | u16 | `n_layer` | 1–64 |
//! | 10 | u16 | `head_dim` | 1–hidden |
//! | 12 | u32 | `max_ep_len` (rows of the timestep embedding) | 1–2²⁰ |
//! | 16 | u8 | activation: 0 ReLU, 1 GELU (tanh, `gelu_new`), 2 GELU (erf) | |
//! | 17 | u8 | flags: bit 0 = tanh on the action head; other bits 0 | |
//! | 18 | u16 | return horizon H ([`Config::return_horizon`]; 0 in version 1) | ≤ `max_ep_len` |
//! | 20 | f32 | LayerNorm epsilon | > 0 |
//! | 24 | f32 | return scale (return tokens are divided by it) | ≥ 1e-6 |
//! | 28 | u32 | tensor count | 9 + 12·n_layer + 4 |
//!
//! Then `n_layer` layer records of 4 bytes: u16 heads (heads · head_dim ≤ hidden), u16 MLP
//! width (1–16·hidden): structurally pruned blocks are simply smaller. Then f32 arrays:
//! state mean (`state_dim`), state std (`state_dim`, > 0), action offset (`act_dim`), action
//! scale (`act_dim`, > 0). The model sees `(s − mean)/std` and `(a − offset)/scale`, and its
//! action is `offset + scale · y` for the head's output `y`.
//!
//! Tensor table: one 76-byte entry per tensor, in the fixed order of [`Slot::at`]
//! (globals `embed_timestep`, `embed_return`, `embed_state`, `embed_action`, `embed_ln`,
//! then each block's `ln_1`, `attn.c_attn`, `attn.c_proj`, `ln_2`, `mlp.c_fc`, `mlp.c_proj`,
//! then `encoder.ln_f` and `predict_action.0`; weight before bias), named as Hugging Face's
//! `DecisionTransformerModel` names them:
//!
//! | offset | type | field |
//! |---|---|---|
//! | 0 | `[u8; 48]` | name, ASCII, zero-padded |
//! | 48 | u8 | encoding: 0 f32, 1 f16, 2 quantized; bit 7 set = sparse |
//! | 49 | u8 | bits, 1–8 (quantized; else 0) |
//! | 50 | u8 | scheme: 0 symmetric, 1 asymmetric (quantized; else 0) |
//! | 51 | u8 | scales: 0 per tensor, 1 per row (channel), 2 per group (quantized; else 0) |
//! | 52 | u16 | group size (per group; else 0) |
//! | 54 | u16 | reserved, 0 |
//! | 56 | u32 | rows |
//! | 60 | u32 | columns |
//! | 64 | u32 | stored values (rows · columns dense; the non-zeros when sparse) |
//! | 68 | u32 | data offset, from the start of the data section |
//! | 72 | u32 | data length in bytes |
//!
//! Shapes are `[rows, cols]`: linear weights `[out, in]` (PyTorch's `nn.Linear` layout; GPT-2's
//! `Conv1D` weights are transposed to it), vectors `[1, n]`, the timestep embedding
//! `[max_ep_len, hidden]`. Every shape must be the one the config implies.
//!
//! **Tensor data**, in this order:
//! 1. sparse only: a bitmask, one bit per element (row-major, least significant bit first),
//!    ⌈rows·cols/8⌉ bytes, unused high bits 0. The stored values are then the non-zeros in
//!    order, treated as one row of `stored` values.
//! 2. quantized only: scales, one f16 per group; then, asymmetric only, zero points, one u8 per
//!    group. Groups: 1 (per tensor), one per row, or ⌈cols/G⌉ per row (the last may be
//!    shorter), row by row.
//! 3. values: f32 or f16, or codes packed at `bits` each, least significant bit first, each
//!    row starting on a fresh byte (⌈cols·bits/8⌉ bytes a row).
//!
//! Quantization rules (rounding, scales, zero points) are in [`quant`]. Every f32 and f16
//! value and scale must be finite; any other byte pattern is refused with a precise
//! [`Error`].
#![no_std]
#![cfg_attr(docsrs, feature(doc_cfg))]

#[cfg(feature = "alloc")]
extern crate alloc;
#[cfg(feature = "std")]
extern crate std;

mod bytes;
pub mod codes;
mod config;
pub mod crc32;
mod encoding;
mod error;
mod estimator;
pub mod f16;
pub mod format;
mod forward;
mod kernels;
mod model;
mod names;
mod observation;
mod packed;
#[cfg(feature = "alloc")]
mod packed_model;
mod plan;
mod policy;
pub mod quant;
mod tensor;
#[cfg(feature = "alloc")]
mod trajectory;
mod version;
#[cfg(feature = "alloc")]
pub mod writer;

pub use config::{default_target, return_token, Activation, Config, LayerShape};
pub use encoding::{Encoding, Granularity, Scheme, Values};
pub use error::Error;
pub use estimator::{check_inputs, EstimatorConfig, LegGeometry, VelocityEstimator};
pub use estimator::{MAX_JOINT, MAX_RATE, MAX_SPECIFIC_FORCE, MAX_SPEED};
pub use forward::Context;
pub use kernels::Kernel;
pub use model::{shape_of, Model};
pub use names::{tensor_count, Global, Part, Slot};
pub use observation::{make_state, Action, ImuReading, State, ACTION_DIM, STATE_DIM};
#[cfg(feature = "alloc")]
pub use packed_model::PackedModel;
pub use plan::Plan;
#[cfg(feature = "alloc")]
pub use policy::{BatchPolicy, OwnedPolicy};
pub use policy::{Policy, Window, WindowShape};
pub use tensor::{RowDecoder, Tensor};
#[cfg(feature = "alloc")]
pub use trajectory::{OwnedContext, Trajectory};
