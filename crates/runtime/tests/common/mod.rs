//! Test models and an independent reference forward pass (f64, Hugging Face's full padded
//! sequence with the attention mask, every token through every block).
#![allow(dead_code)]

pub mod mixed;

use dt_runtime::writer::{encode_tensor, write_blob, BlobSpec, EncodedTensor};
use dt_runtime::{tensor_count, Global, Part};
use dt_runtime::{
    Activation, Config, Encoding, Granularity, Kernel, LayerShape, Model, Plan, Scheme, Slot,
};

/// Deterministic xorshift numbers in [-1, 1).
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    pub fn uniform(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0
    }
}

/// A model's weights, dense, in blob layout (`[out, in]`), in table order.
#[derive(Clone)]
pub struct Weights {
    pub spec: BlobSpec,
    pub tensors: Vec<(usize, usize, Vec<f32>)>,
}

/// A tiny random model (2 heads, MLP 24) stored as f32: its config, weights and blob.
pub struct Tiny {
    pub config: Config,
    pub weights: Weights,
    pub bytes: Vec<u8>,
}

impl Tiny {
    pub fn new(seed: u64) -> Tiny {
        let config = tiny_config();
        let weights = random_weights(config, uniform_layers(&config, 2, 24), seed);
        let bytes = blob(&weights, |_| Encoding::F32);
        Tiny {
            config,
            weights,
            bytes,
        }
    }

    pub fn model(&self) -> Model<'_> {
        Model::parse(&self.bytes).unwrap()
    }
}

pub fn tiny_config() -> Config {
    Config {
        state_dim: 5,
        act_dim: 3,
        context: 4,
        hidden: 16,
        n_layer: 2,
        head_dim: 8,
        max_ep_len: 50,
        activation: Activation::GeluNew,
        action_tanh: true,
        ln_eps: 1e-5,
        return_scale: 10.0,
        return_horizon: 0,
    }
}

pub fn paper_config() -> Config {
    Config {
        state_dim: 17,
        act_dim: 8,
        context: 20,
        hidden: 128,
        n_layer: 3,
        head_dim: 128,
        max_ep_len: 1000,
        activation: Activation::Relu,
        action_tanh: true,
        ln_eps: 1e-5,
        return_scale: 100.0,
        return_horizon: 0,
    }
}

/// Random weights of a model with `config` and per-block `layers`.
pub fn random_weights(config: Config, layers: Vec<LayerShape>, seed: u64) -> Weights {
    let mut rng = Rng::new(seed);
    let spec = BlobSpec {
        config,
        layers,
        state_mean: (0..config.state_dim).map(|_| rng.uniform()).collect(),
        state_std: (0..config.state_dim)
            .map(|_| 1.0 + rng.uniform().abs())
            .collect(),
        action_offset: (0..config.act_dim).map(|_| 0.2 * rng.uniform()).collect(),
        action_scale: (0..config.act_dim)
            .map(|_| 1.0 + rng.uniform().abs())
            .collect(),
    };
    let mut tensors = Vec::new();
    for i in 0..tensor_count(config.n_layer) {
        let slot = Slot::at(i, config.n_layer).unwrap();
        let [rows, cols] = dt_runtime::shape_of(&spec.config, slot, |l| spec.layers[l]);
        let is_ln_weight = matches!(
            slot,
            Slot::Global(Global::EmbedLnWeight | Global::FinalLnWeight)
                | Slot::Layer(_, Part::Ln1Weight | Part::Ln2Weight)
        );
        let fan_in = if slot.is_linear_weight() {
            cols as f32
        } else {
            1.0
        };
        let values = (0..rows * cols)
            .map(|_| {
                let u = rng.uniform();
                if is_ln_weight {
                    1.0 + 0.2 * u
                } else if slot.is_linear_weight() {
                    u * (3.0 / fan_in).sqrt()
                } else {
                    0.3 * u
                }
            })
            .collect();
        tensors.push((rows, cols, values));
    }
    Weights { spec, tensors }
}

pub fn uniform_layers(config: &Config, n_head: usize, mlp: usize) -> Vec<LayerShape> {
    vec![LayerShape { n_head, mlp }; config.n_layer]
}

/// Encodes `weights` into a blob, each tensor with `encoding(slot)`.
pub fn blob(weights: &Weights, encoding: impl Fn(Slot) -> Encoding) -> Vec<u8> {
    let n_layer = weights.spec.config.n_layer;
    let tensors: Vec<EncodedTensor> = weights
        .tensors
        .iter()
        .enumerate()
        .map(|(i, (r, c, v))| {
            let slot = Slot::at(i, n_layer).unwrap();
            encode_tensor(v, *r, *c, encoding(slot)).unwrap()
        })
        .collect();
    write_blob(&weights.spec, &tensors).unwrap()
}

/// The weights a parsed model computes with (dequantized), as dense `Weights`.
pub fn decoded(model: &Model<'_>, spec: &BlobSpec) -> Weights {
    let tensors = model
        .tensors()
        .map(|(_, t)| {
            let mut v = vec![0.0; t.rows() * t.cols()];
            t.decode_into(&mut v).unwrap();
            (t.rows(), t.cols(), v)
        })
        .collect();
    Weights {
        spec: spec.clone(),
        tensors,
    }
}

/// A random context of `n` timesteps ending at timestep `t_last`.
pub type Ctx = dt_runtime::OwnedContext;

pub fn random_context(config: &Config, n: usize, t_last: u32, seed: u64) -> Ctx {
    let mut rng = Rng::new(seed);
    Ctx {
        states: (0..n * config.state_dim)
            .map(|_| 2.0 * rng.uniform())
            .collect(),
        actions: (0..n * config.act_dim).map(|_| rng.uniform()).collect(),
        returns_to_go: (0..n).map(|i| 50.0 - 3.0 * i as f32).collect(),
        timesteps: (0..n as u32).map(|i| t_last + 1 + i - n as u32).collect(),
    }
}

fn layer_norm(x: &[f64], w: &[f32], b: &[f32], eps: f32) -> Vec<f64> {
    let n = x.len() as f64;
    let mean = x.iter().sum::<f64>() / n;
    let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    x.iter()
        .enumerate()
        .map(|(i, v)| (v - mean) / (var + eps as f64).sqrt() * w[i] as f64 + b[i] as f64)
        .collect()
}

/// `W·x + b` with `W` `[out, in]`.
fn linear(w: &(usize, usize, Vec<f32>), b: &[f32], x: &[f64]) -> Vec<f64> {
    let (rows, cols, v) = w;
    (0..*rows)
        .map(|r| {
            b[r] as f64
                + (0..*cols)
                    .map(|c| v[r * cols + c] as f64 * x[c])
                    .sum::<f64>()
        })
        .collect()
}

fn act(a: Activation, x: f64) -> f64 {
    match a {
        Activation::Relu => x.max(0.0),
        Activation::GeluNew => {
            0.5 * x
                * (1.0 + ((2.0 / std::f64::consts::PI).sqrt() * (x + 0.044715 * x.powi(3))).tanh())
        }
        Activation::Gelu => 0.5 * x * (1.0 + libm::erf(x / std::f64::consts::SQRT_2)),
    }
}

/// The reference forward pass: left-pad the context to K, build all 3K tokens (the last
/// action token zero), run every token through every block with the padding masked by a
/// large finite negative number, read the action from the last state token.
pub fn reference(w: &Weights, ctx: &Ctx) -> Vec<f64> {
    let c = &w.spec.config;
    let (sd, ad, k, h) = (c.state_dim, c.act_dim, c.context, c.hidden);
    let n = ctx.returns_to_go.len();
    let pad = k - n;
    let t = |slot: Slot| &w.tensors[slot.index(c.n_layer)];
    let g = |gl: Global| t(Slot::Global(gl));
    let mut x: Vec<Vec<f64>> = Vec::new();
    let mut valid = Vec::new();
    for i in 0..k {
        let real = i >= pad;
        let j = i.wrapping_sub(pad);
        let (state, action, rtg, ts): (Vec<f64>, Vec<f64>, f64, usize) = if real {
            let s = (0..sd)
                .map(|d| {
                    ((ctx.states[j * sd + d] - w.spec.state_mean[d]) / w.spec.state_std[d]) as f64
                })
                .collect();
            let a = (0..ad)
                .map(|d| {
                    if j + 1 < n {
                        ((ctx.actions[j * ad + d] - w.spec.action_offset[d])
                            / w.spec.action_scale[d]) as f64
                    } else {
                        0.0
                    }
                })
                .collect();
            (
                s,
                a,
                (ctx.returns_to_go[j] / c.return_scale) as f64,
                ctx.timesteps[j] as usize,
            )
        } else {
            (vec![0.0; sd], vec![0.0; ad], 0.0, 0)
        };
        let temb = &g(Global::TimestepEmbedding).2[ts * h..(ts + 1) * h];
        let add =
            |v: Vec<f64>| -> Vec<f64> { v.iter().zip(temb).map(|(a, b)| a + *b as f64).collect() };
        x.push(add(linear(
            g(Global::ReturnWeight),
            &g(Global::ReturnBias).2,
            &[rtg],
        )));
        x.push(add(linear(
            g(Global::StateWeight),
            &g(Global::StateBias).2,
            &state,
        )));
        x.push(add(linear(
            g(Global::ActionWeight),
            &g(Global::ActionBias).2,
            &action,
        )));
        valid.extend([real; 3]);
    }
    let lw = &g(Global::EmbedLnWeight).2;
    let lb = &g(Global::EmbedLnBias).2;
    let mut x: Vec<Vec<f64>> = x.iter().map(|v| layer_norm(v, lw, lb, c.ln_eps)).collect();
    let tokens = 3 * k;
    for l in 0..c.n_layer as u16 {
        let p = |part: Part| t(Slot::Layer(l, part));
        let shape = w.spec.layers[l as usize];
        let hd = c.head_dim;
        let att = shape.n_head * hd;
        let xn: Vec<Vec<f64>> = x
            .iter()
            .map(|v| layer_norm(v, &p(Part::Ln1Weight).2, &p(Part::Ln1Bias).2, c.ln_eps))
            .collect();
        let qkv: Vec<Vec<f64>> = xn
            .iter()
            .map(|v| linear(p(Part::AttnWeight), &p(Part::AttnBias).2, v))
            .collect();
        let mut out = vec![vec![0.0f64; att]; tokens];
        for (r, o) in out.iter_mut().enumerate() {
            for head in 0..shape.n_head {
                let q = &qkv[r][head * hd..(head + 1) * hd];
                let scores: Vec<f64> = (0..tokens)
                    .map(|key| {
                        if key > r || !valid[key] {
                            f32::MIN as f64
                        } else {
                            let kk = &qkv[key][att + head * hd..att + (head + 1) * hd];
                            q.iter().zip(kk).map(|(a, b)| a * b).sum::<f64>() / (hd as f64).sqrt()
                        }
                    })
                    .collect();
                let max = scores.iter().cloned().fold(f64::MIN, f64::max);
                let e: Vec<f64> = scores.iter().map(|s| (s - max).exp()).collect();
                let sum: f64 = e.iter().sum();
                for (key, ek) in e.iter().enumerate() {
                    let v = &qkv[key][2 * att + head * hd..2 * att + (head + 1) * hd];
                    for d in 0..hd {
                        o[head * hd + d] += ek / sum * v[d];
                    }
                }
            }
        }
        for r in 0..tokens {
            let a = linear(p(Part::AttnProjWeight), &p(Part::AttnProjBias).2, &out[r]);
            for d in 0..h {
                x[r][d] += a[d];
            }
            let xn = layer_norm(&x[r], &p(Part::Ln2Weight).2, &p(Part::Ln2Bias).2, c.ln_eps);
            let hidden: Vec<f64> = linear(p(Part::FcWeight), &p(Part::FcBias).2, &xn)
                .into_iter()
                .map(|v| act(c.activation, v))
                .collect();
            let m = linear(p(Part::MlpProjWeight), &p(Part::MlpProjBias).2, &hidden);
            for d in 0..h {
                x[r][d] += m[d];
            }
        }
    }
    let last_state = 3 * (k - 1) + 1;
    let xf = layer_norm(
        &x[last_state],
        &g(Global::FinalLnWeight).2,
        &g(Global::FinalLnBias).2,
        c.ln_eps,
    );
    let y = linear(
        g(Global::PredictActionWeight),
        &g(Global::PredictActionBias).2,
        &xf,
    );
    y.iter()
        .enumerate()
        .map(|(j, v)| {
            let v = if c.action_tanh { v.tanh() } else { *v };
            w.spec.action_offset[j] as f64 + w.spec.action_scale[j] as f64 * v
        })
        .collect()
}

/// Largest `|a − b| / max(1, |b|)`.
pub fn max_rel_err(a: &[f32], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (*x as f64 - y).abs() / y.abs().max(1.0))
        .fold(0.0, f64::max)
}

/// A vector's bit patterns, to compare actions bit for bit.
pub fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// Every kernel this CPU runs, in f32 and in the int8 mode.
pub fn plans() -> Vec<Plan> {
    Kernel::available()
        .flat_map(|k| [Plan::new(k), Plan::new(k).with_int8(true)])
        .collect()
}

/// The action of `ctx` alone with `plan`, a whole pass (nothing carried).
pub fn alone(model: &Model<'_>, plan: &Plan, ctx: &Ctx) -> Vec<f32> {
    let plan = plan.with_batch(1);
    let mut scratch = vec![f32::NAN; model.scratch_len_for(&plan)];
    let mut qscratch = vec![0i8; model.qscratch_len_for(&plan)];
    let mut action = vec![0.0; model.config().act_dim];
    let views = [ctx.view()];
    model
        .infer_batch(&plan, &views, &mut scratch, &mut qscratch, &mut action)
        .unwrap();
    action
}

/// The paper-size model (one head, MLP 512) with random weights (`seed`), every tensor int4
/// in groups of 32.
pub fn paper_int4_blob(seed: u64) -> Vec<u8> {
    let config = paper_config();
    let w = random_weights(config, uniform_layers(&config, 1, 512), seed);
    let q4 = Encoding::quant(4, Scheme::Symmetric, Granularity::Group(32));
    blob(&w, |_| q4)
}

/// An episode's history as a policy's window holds it: push each observation with the
/// previous action's reward, record the action the policy chose.
pub struct History {
    all: Ctx,
    rtg: f32,
    steps: u32,
}

impl History {
    /// A new episode conditioned on `target`.
    pub fn new(target: f32) -> History {
        let all = Ctx {
            states: vec![],
            actions: vec![],
            returns_to_go: vec![],
            timesteps: vec![],
        };
        History {
            all,
            rtg: target,
            steps: 0,
        }
    }

    /// The window (the last K timesteps) after pushing `obs` with the previous action's
    /// `reward` (ignored on the first step).
    pub fn push(&mut self, model: &Model<'_>, obs: &[f32], reward: f32) -> Ctx {
        let c = model.config();
        let (sd, ad) = (c.state_dim, c.act_dim);
        if self.steps > 0 {
            self.rtg -= reward;
        }
        self.all.states.extend(obs);
        self.all.actions.extend(vec![0.0; ad]);
        self.all.returns_to_go.push(self.rtg);
        self.all.timesteps.push(self.steps);
        self.steps += 1;
        let len = self.all.returns_to_go.len();
        let from = len - len.min(c.context);
        Ctx {
            states: self.all.states[from * sd..].to_vec(),
            actions: self.all.actions[from * ad..].to_vec(),
            returns_to_go: self.all.returns_to_go[from..].to_vec(),
            timesteps: self.all.timesteps[from..].to_vec(),
        }
    }

    /// Keeps the newest step's `action`.
    pub fn record(&mut self, action: &[f32]) {
        let len = self.all.actions.len();
        self.all.actions[len - action.len()..].copy_from_slice(action);
    }
}
