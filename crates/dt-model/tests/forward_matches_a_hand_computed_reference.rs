//! The candle forward pass equals a plain f64 loop implementation of the decision
//! transformer (embeddings + shared timestep embedding, embed_ln, one GPT-2 block, ln_f,
//! tanh head on the state tokens) on a 1-layer toy config, padding included, within 1e-5.

use candle_core::{Device, Tensor};
use dt_model::{Batch, Checkpoint, Dropout, DtConfig, Normalization, Weights};

fn toy(n_head: usize) -> DtConfig {
    DtConfig {
        state_dim: 2,
        act_dim: 2,
        context: 3,
        hidden: 4,
        n_layer: 1,
        n_head,
        mlp: 8,
        max_ep_len: 10,
        dropout: 0.0,
        ..DtConfig::quick()
    }
}

fn w<'a>(ws: &'a Weights, name: &str) -> &'a [f32] {
    &ws[name].data
}

fn layer_norm(x: &[f64], g: &[f32], b: &[f32], eps: f64) -> Vec<f64> {
    let n = x.len() as f64;
    let mean = x.iter().sum::<f64>() / n;
    let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    x.iter()
        .enumerate()
        .map(|(i, v)| (v - mean) / (var + eps).sqrt() * g[i] as f64 + b[i] as f64)
        .collect()
}

/// `y_o = b_o + Σ_i x_i · weight(i, o)`.
fn affine(x: &[f64], b: &[f32], weight: impl Fn(usize, usize) -> f32) -> Vec<f64> {
    (0..b.len())
        .map(|o| {
            b[o] as f64
                + x.iter()
                    .enumerate()
                    .map(|(i, v)| v * weight(i, o) as f64)
                    .sum::<f64>()
        })
        .collect()
}

/// `y = x·W + b` with `W` stored `[in, out]` (Conv1D).
fn conv1d(x: &[f64], wt: &[f32], b: &[f32]) -> Vec<f64> {
    let out = b.len();
    affine(x, b, |i, o| wt[i * out + o])
}

/// `y = W·x + b` with `W` stored `[out, in]` (nn.Linear).
fn linear(x: &[f64], wt: &[f32], b: &[f32]) -> Vec<f64> {
    let inp = x.len();
    affine(x, b, |i, o| wt[o * inp + i])
}

/// One sequence: rows of states and actions, returns-to-go, timesteps and the mask.
struct Sequence<'a> {
    s: Vec<Vec<f64>>,
    a: Vec<Vec<f64>>,
    r: Vec<f64>,
    ts: Vec<usize>,
    mask: &'a [bool],
}

/// The tanh action of every state token of `seq`.
fn reference(ws: &Weights, cfg: &DtConfig, seq: &Sequence<'_>) -> Vec<Vec<f64>> {
    let Sequence { s, a, r, ts, mask } = seq;
    let h = cfg.hidden;
    let n = s.len();
    let time = |t: usize| -> Vec<f64> {
        w(ws, "embed_timestep.weight")[t * h..(t + 1) * h]
            .iter()
            .map(|v| *v as f64)
            .collect()
    };
    let add =
        |x: Vec<f64>, y: &[f64]| -> Vec<f64> { x.iter().zip(y).map(|(p, q)| p + q).collect() };
    let mut tokens = Vec::new();
    for t in 0..n {
        let te = time(ts[t]);
        tokens.push(add(
            linear(
                &[r[t]],
                w(ws, "embed_return.weight"),
                w(ws, "embed_return.bias"),
            ),
            &te,
        ));
        tokens.push(add(
            linear(
                &s[t],
                w(ws, "embed_state.weight"),
                w(ws, "embed_state.bias"),
            ),
            &te,
        ));
        tokens.push(add(
            linear(
                &a[t],
                w(ws, "embed_action.weight"),
                w(ws, "embed_action.bias"),
            ),
            &te,
        ));
    }
    let mut x: Vec<Vec<f64>> = tokens
        .iter()
        .map(|t| layer_norm(t, w(ws, "embed_ln.weight"), w(ws, "embed_ln.bias"), 1e-5))
        .collect();
    let p = "encoder.h.0.";
    let g = |name: &str| w(ws, &format!("{p}{name}"));
    let eps = cfg.ln_eps as f64;
    let tn = 3 * n;
    // Attention.
    let qkv: Vec<Vec<f64>> = x
        .iter()
        .map(|t| {
            conv1d(
                &layer_norm(t, g("ln_1.weight"), g("ln_1.bias"), eps),
                g("attn.c_attn.weight"),
                g("attn.c_attn.bias"),
            )
        })
        .collect();
    let (nh, hd) = (cfg.n_head, h / cfg.n_head);
    let mut attn = vec![vec![0.0; h]; tn];
    for head in 0..nh {
        for i in 0..tn {
            let q = &qkv[i][head * hd..(head + 1) * hd];
            let scores: Vec<f64> = (0..tn)
                .map(|j| {
                    if j <= i && mask[j / 3] {
                        let k = &qkv[j][h + head * hd..h + (head + 1) * hd];
                        q.iter().zip(k).map(|(a, b)| a * b).sum::<f64>() / (hd as f64).sqrt()
                    } else {
                        f32::MIN as f64
                    }
                })
                .collect();
            let m = scores.iter().cloned().fold(f64::MIN, f64::max);
            let e: Vec<f64> = scores.iter().map(|v| (v - m).exp()).collect();
            let z: f64 = e.iter().sum();
            for j in 0..tn {
                let v = &qkv[j][2 * h + head * hd..2 * h + (head + 1) * hd];
                for d in 0..hd {
                    attn[i][head * hd + d] += e[j] / z * v[d];
                }
            }
        }
    }
    for i in 0..tn {
        let y = conv1d(&attn[i], g("attn.c_proj.weight"), g("attn.c_proj.bias"));
        x[i] = add(y, &x[i]);
        let hid: Vec<f64> = conv1d(
            &layer_norm(&x[i], g("ln_2.weight"), g("ln_2.bias"), eps),
            g("mlp.c_fc.weight"),
            g("mlp.c_fc.bias"),
        )
        .into_iter()
        .map(|v| v.max(0.0))
        .collect();
        let y = conv1d(&hid, g("mlp.c_proj.weight"), g("mlp.c_proj.bias"));
        x[i] = add(y, &x[i]);
    }
    (0..n)
        .map(|t| {
            let f = layer_norm(
                &x[3 * t + 1],
                w(ws, "encoder.ln_f.weight"),
                w(ws, "encoder.ln_f.bias"),
                eps,
            );
            linear(
                &f,
                w(ws, "predict_action.0.weight"),
                w(ws, "predict_action.0.bias"),
            )
            .into_iter()
            .map(f64::tanh)
            .collect()
        })
        .collect()
}

#[test]
fn candle_forward_equals_the_loop_reference_on_a_one_layer_toy() {
    // One head (q, k and v read in place from the fused projection) and two.
    for n_head in [1, 2] {
        forward_equals_the_reference(n_head);
    }
}

fn forward_equals_the_reference(n_head: usize) {
    let cfg = toy(n_head);
    let mut ck = Checkpoint::init(&cfg, Normalization::identity(2, 2), 3).unwrap();
    // Make biases and LayerNorm affine non-trivial, and weights large enough to matter.
    for (i, (name, p)) in ck.weights.iter_mut().enumerate() {
        for (j, v) in p.data.iter_mut().enumerate() {
            let wobble = ((i * 31 + j * 7) as f32 * 0.37).sin();
            *v = if name.ends_with(".bias") || name.contains("ln") {
                *v + 0.3 * wobble
            } else {
                *v * 20.0
            };
        }
    }
    let model = ck.model().unwrap();
    let (b, n) = (2, 3);
    let val = |k: usize| ((k as f64) * 0.61).sin();
    let dev = Device::Cpu;
    let mut st = Vec::new();
    let mut ac = Vec::new();
    let mut rt = Vec::new();
    for k in 0..b * n * 2 {
        st.push(val(k) as f32);
        ac.push(val(k + 100) as f32);
    }
    for k in 0..b * n {
        rt.push(val(k + 200) as f32);
    }
    let ts: Vec<u32> = vec![4, 5, 6, 0, 0, 1];
    let mask = [true, true, true, false, true, true];
    let batch = Batch {
        states: Tensor::from_vec(st.clone(), (b, n, 2), &dev).unwrap(),
        actions: Tensor::from_vec(ac.clone(), (b, n, 2), &dev).unwrap(),
        returns_to_go: Tensor::from_vec(rt.clone(), (b, n, 1), &dev).unwrap(),
        timesteps: Tensor::from_vec(ts.clone(), (b, n), &dev).unwrap(),
        mask: Tensor::from_vec(
            mask.iter().map(|m| *m as u8 as f32).collect::<Vec<_>>(),
            (b, n),
            &dev,
        )
        .unwrap(),
    };
    let got: Vec<Vec<Vec<f32>>> = model
        .forward(&batch, &mut Dropout::off())
        .unwrap()
        .to_vec3()
        .unwrap();
    let mut worst = 0.0f64;
    for bi in 0..b {
        let rows = |v: &[f32], d: usize| -> Vec<Vec<f64>> {
            (0..n)
                .map(|t| (0..d).map(|j| v[(bi * n + t) * d + j] as f64).collect())
                .collect()
        };
        let seq = Sequence {
            s: rows(&st, 2),
            a: rows(&ac, 2),
            r: (0..n).map(|t| rt[bi * n + t] as f64).collect(),
            ts: (0..n).map(|t| ts[bi * n + t] as usize).collect(),
            mask: &mask[bi * n..(bi + 1) * n],
        };
        let want = reference(&ck.weights, &cfg, &seq);
        for t in 0..n {
            if !mask[bi * n + t] {
                continue;
            }
            for j in 0..2 {
                worst = worst.max((got[bi][t][j] as f64 - want[t][j]).abs());
            }
        }
    }
    assert!(worst < 1e-5, "largest difference {worst}");
    // The toy is not degenerate: actions differ across steps.
    assert!((got[0][0][0] - got[0][2][0]).abs() > 1e-3);
}
