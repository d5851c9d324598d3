//! AdamW (decoupled weight decay, as `torch.optim.AdamW`), global gradient-norm clipping
//! (as `torch.nn.utils.clip_grad_norm_`) and linear warm-up.
//!
//! Written here rather than taken from candle-nn so that its moments can be saved and a
//! run resumed exactly.

use std::collections::BTreeMap;

use candle_core::backprop::GradStore;
use candle_core::{Tensor, Var};

use crate::checkpoint::{Param, Weights};
use crate::error::{ModelError, Result};

/// AdamW's hyper-parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdamWParams {
    /// β₁. Default 0.9.
    pub beta1: f64,
    /// β₂. Default 0.999.
    pub beta2: f64,
    /// ε. Default 1e-8.
    pub eps: f64,
    /// Decoupled weight decay. Default 1e-4 (the reference decision transformer's).
    pub weight_decay: f64,
}

impl Default for AdamWParams {
    fn default() -> Self {
        AdamWParams {
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 1e-4,
        }
    }
}

/// The optimizer and its state: the step count and each parameter's two moments (flat, in the
/// parameter's row-major order).
#[derive(Debug)]
pub struct AdamW {
    params: AdamWParams,
    step: u64,
    moments: BTreeMap<String, Moments>,
}

/// One parameter's moments, flat, and the parameter's shape.
#[derive(Debug, Default)]
struct Moments {
    shape: Vec<usize>,
    m: Vec<f32>,
    v: Vec<f32>,
}

/// `v · c + 0`, candle's `affine(c, 0)` (what `tensor * c` and `tensor / (1 / c)` compute), in
/// f32 as candle does: the optimizer's loop below is the same arithmetic as the tensor
/// expressions it replaced, bit for bit.
fn scaled(v: f32, c: f32) -> f32 {
    v * c + 0.0
}

/// One AdamW update of a parameter `w` with gradient `g` (already flat), moments `m`, `v` (empty
/// on the first step), in place. `c` holds the step's constants, as f32.
fn update(w: &mut [f32], g: &[f32], m: &mut Vec<f32>, v: &mut Vec<f32>, c: &StepConstants) {
    let first = m.is_empty();
    if first {
        m.resize(w.len(), 0.0);
        v.resize(w.len(), 0.0);
    }
    for i in 0..w.len() {
        let g = scaled(g[i], c.scale);
        let g_term = scaled(g, c.one_minus_beta1);
        let g2_term = scaled(g * g, c.one_minus_beta2);
        let (mi, vi) = if first {
            (g_term, g2_term)
        } else {
            (
                scaled(m[i], c.beta1) + g_term,
                scaled(v[i], c.beta2) + g2_term,
            )
        };
        let denom = scaled(vi, c.inv_bc2).sqrt() + c.eps;
        let step = scaled(mi, c.inv_bc1) / denom;
        w[i] = scaled(w[i], c.decay) - scaled(step, c.lr);
        m[i] = mi;
        v[i] = vi;
    }
}

/// A step's constants in f32, as candle converts the f64 scalars of tensor arithmetic.
#[derive(Debug)]
struct StepConstants {
    scale: f32,
    beta1: f32,
    beta2: f32,
    one_minus_beta1: f32,
    one_minus_beta2: f32,
    inv_bc1: f32,
    inv_bc2: f32,
    eps: f32,
    decay: f32,
    lr: f32,
}

/// A learning-rate schedule: linear warm-up to `lr` over `warmup_steps`, then a cosine to
/// `lr · final_lr_fraction` at the last of `steps` (constant when the fraction is 1, the
/// reference implementation's schedule).
#[derive(Debug, Clone, Copy)]
pub struct LrSchedule {
    pub lr: f64,
    pub warmup_steps: usize,
    pub steps: usize,
    pub final_lr_fraction: f64,
}

/// The learning rate of step `step` (from 0) of `cfg`.
pub fn scheduled_lr(cfg: &LrSchedule, step: usize) -> f64 {
    let warm = warmup_lr(cfg.lr, cfg.warmup_steps, step);
    if cfg.final_lr_fraction >= 1.0 || step < cfg.warmup_steps {
        return warm;
    }
    let span = cfg.steps.saturating_sub(cfg.warmup_steps + 1).max(1) as f64;
    let t = ((step - cfg.warmup_steps) as f64 / span).min(1.0);
    let f = cfg.final_lr_fraction;
    cfg.lr * (f + (1.0 - f) * 0.5 * (1.0 + (std::f64::consts::PI * t).cos()))
}

/// Linear warm-up of `lr` over `warmup` steps.
pub fn warmup_lr(lr: f64, warmup: usize, step: usize) -> f64 {
    if warmup == 0 {
        lr
    } else {
        lr * ((step + 1) as f64 / warmup as f64).min(1.0)
    }
}

/// The global L2 norm of the gradients of `vars` (those without one count as zero), summed
/// in the order given.
pub fn grad_norm(vars: &[(String, Var)], grads: &GradStore) -> Result<f64> {
    let mut sq = 0.0f64;
    for (_, v) in vars {
        if let Some(g) = grads.get(v.as_tensor()) {
            sq += g.sqr()?.sum_all()?.to_scalar::<f32>()? as f64;
        }
    }
    Ok(sq.sqrt())
}

/// The factor `clip_grad_norm_` multiplies gradients by: `max / (norm + 1e-6)`, at most 1.
pub fn clip_factor(norm: f64, max: f64) -> f64 {
    (max / (norm + 1e-6)).min(1.0)
}

impl AdamW {
    /// A fresh optimizer.
    pub fn new(params: AdamWParams) -> AdamW {
        AdamW {
            params,
            step: 0,
            moments: BTreeMap::new(),
        }
    }

    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.step
    }

    /// One update of every variable that has a gradient, the gradient multiplied by `scale`
    /// first (clipping). Variables without a gradient are left alone, as PyTorch does.
    pub fn step(
        &mut self,
        vars: &[(String, Var)],
        grads: &GradStore,
        lr: f64,
        scale: f64,
    ) -> Result<()> {
        let p = self.params;
        self.step += 1;
        let t = self.step as i32;
        let bc1 = 1.0 - p.beta1.powi(t);
        let bc2 = 1.0 - p.beta2.powi(t);
        let c = StepConstants {
            scale: scale as f32,
            beta1: p.beta1 as f32,
            beta2: p.beta2 as f32,
            one_minus_beta1: (1.0 - p.beta1) as f32,
            one_minus_beta2: (1.0 - p.beta2) as f32,
            inv_bc1: (1.0 / bc1) as f32,
            inv_bc2: (1.0 / bc2) as f32,
            eps: p.eps as f32,
            decay: (1.0 - lr * p.weight_decay) as f32,
            lr: lr as f32,
        };
        for (name, var) in vars {
            let Some(g) = grads.get(var.as_tensor()) else {
                continue;
            };
            let t = var.as_tensor();
            let g: Vec<f32> = g.flatten_all()?.to_vec1()?;
            let mut w: Vec<f32> = t.flatten_all()?.to_vec1()?;
            if g.len() != w.len() {
                return Err(ModelError::Config(format!(
                    "the gradient of {name} has {} values for {} weights",
                    g.len(),
                    w.len()
                )));
            }
            let mo = self.moments.entry(name.clone()).or_default();
            if !mo.m.is_empty() && (mo.m.len() != w.len() || mo.v.len() != w.len()) {
                return Err(ModelError::Config(format!(
                    "the optimizer holds {} moments for the {} weights of {name}",
                    mo.m.len(),
                    w.len()
                )));
            }
            if mo.m.is_empty() {
                mo.shape = t.dims().to_vec();
            }
            update(&mut w, &g, &mut mo.m, &mut mo.v, &c);
            var.set(&Tensor::from_vec(w, t.dims(), t.device())?)?;
        }
        Ok(())
    }

    /// The moments as named tensors (`m.NAME`, `v.NAME`), to save with a run.
    pub fn state(&self) -> Result<Weights> {
        let mut out = Weights::new();
        for (name, mo) in &self.moments {
            for (prefix, t) in [("m.", &mo.m), ("v.", &mo.v)] {
                out.insert(
                    format!("{prefix}{name}"),
                    Param {
                        shape: mo.shape.clone(),
                        data: t.clone(),
                    },
                );
            }
        }
        Ok(out)
    }

    /// An optimizer restored from [`AdamW::state`] after `step` steps; every moment must
    /// belong to one of `vars` and have its shape.
    pub fn restore(
        params: AdamWParams,
        step: u64,
        state: &Weights,
        vars: &[(String, Var)],
    ) -> Result<AdamW> {
        let mut moments = BTreeMap::new();
        for (name, var) in vars {
            let (m, v) = (
                state.get(&format!("m.{name}")),
                state.get(&format!("v.{name}")),
            );
            let (m, v) = match (m, v) {
                (Some(m), Some(v)) => (m, v),
                (None, None) => continue,
                _ => return Err(ModelError::MissingTensor(format!("m./v.{name}"))),
            };
            let shape = var.as_tensor().dims();
            for (which, p) in [("m", m), ("v", v)] {
                if p.shape != shape || p.data.len() != shape.iter().product::<usize>() {
                    return Err(ModelError::BadShape {
                        name: format!("{which}.{name}"),
                        expected: shape.to_vec(),
                        found: p.shape.clone(),
                    });
                }
            }
            moments.insert(
                name.clone(),
                Moments {
                    shape: shape.to_vec(),
                    m: m.data.clone(),
                    v: v.data.clone(),
                },
            );
        }
        if moments.len() * 2 != state.len() {
            return Err(ModelError::BadInput(
                "the optimizer state holds moments of parameters the model does not have".into(),
            ));
        }
        Ok(AdamW {
            params,
            step,
            moments,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn the_schedule_warms_up_linearly() {
        assert_eq!(warmup_lr(1.0, 4, 0), 0.25);
        assert_eq!(warmup_lr(1.0, 4, 3), 1.0);
        assert_eq!(warmup_lr(1.0, 4, 100), 1.0);
        assert_eq!(warmup_lr(0.5, 0, 0), 0.5);
        let cfg = LrSchedule {
            steps: 110,
            warmup_steps: 10,
            lr: 1.0,
            final_lr_fraction: 0.1,
        };
        assert_eq!(scheduled_lr(&cfg, 9), 1.0);
        assert_eq!(scheduled_lr(&cfg, 10), 1.0);
        assert!((scheduled_lr(&cfg, 60) - 0.55).abs() < 0.01);
        assert!((scheduled_lr(&cfg, 109) - 0.1).abs() < 1e-12);
        let constant = LrSchedule {
            final_lr_fraction: 1.0,
            ..cfg
        };
        assert_eq!(scheduled_lr(&constant, 109), 1.0);
    }

    #[test]
    fn clipping_only_shrinks() {
        assert_eq!(clip_factor(0.1, 1.0), 1.0);
        assert!((clip_factor(2.0, 1.0) - 0.5).abs() < 1e-6);
    }

    /// The optimizer's loop computes what the tensor expressions it replaced computed, bit
    /// for bit, over several steps with clipping, decay and warm-up.
    #[test]
    fn the_loop_is_the_tensor_arithmetic_bit_for_bit() {
        let dev = Device::Cpu;
        let p = AdamWParams::default();
        let n = 257;
        let w0: Vec<f32> = (0..n)
            .map(|i| ((i * 37 % 101) as f32 - 50.0) / 31.0)
            .collect();
        let w = Var::from_slice(&w0, (n,), &dev).unwrap();
        let vars = vec![("w".to_string(), w.clone())];
        let mut opt = AdamW::new(p);
        // The reference: the tensor arithmetic of the earlier optimizer.
        let mut rw = Tensor::from_slice(&w0, (n,), &dev).unwrap();
        let mut moments: Option<(Tensor, Tensor)> = None;
        for step in 1..=5 {
            let g: Vec<f32> = (0..n)
                .map(|i| (((i * 13 + step * 7) % 29) as f32 - 14.0) * 1e-3 * step as f32)
                .collect();
            let gt = Tensor::from_slice(&g, (n,), &dev).unwrap();
            // The real gradient store: of Σ w·g, whose gradient is g.
            let loss = (w.as_tensor() * &gt).unwrap().sum_all().unwrap();
            let grads = loss.backward().unwrap();
            let (lr, scale) = (1e-3 * step as f64, 0.7 + 0.05 * step as f64);
            opt.step(&vars, &grads, lr, scale).unwrap();

            let bc1 = 1.0 - p.beta1.powi(step as i32);
            let bc2 = 1.0 - p.beta2.powi(step as i32);
            let g = (&gt * scale).unwrap();
            let (m, v) = match &moments {
                Some((m, v)) => (
                    ((m * p.beta1).unwrap() + (&g * (1.0 - p.beta1)).unwrap()).unwrap(),
                    ((v * p.beta2).unwrap() + (g.sqr().unwrap() * (1.0 - p.beta2)).unwrap())
                        .unwrap(),
                ),
                None => (
                    (&g * (1.0 - p.beta1)).unwrap(),
                    (g.sqr().unwrap() * (1.0 - p.beta2)).unwrap(),
                ),
            };
            let st = ((&m / bc1).unwrap() / ((&v / bc2).unwrap().sqrt().unwrap() + p.eps).unwrap())
                .unwrap();
            let decayed = (&rw * (1.0 - lr * p.weight_decay)).unwrap();
            rw = (decayed - (st * lr).unwrap()).unwrap();
            moments = Some((m, v));
            let ours: Vec<f32> = w.as_tensor().to_vec1().unwrap();
            let theirs: Vec<f32> = rw.to_vec1().unwrap();
            let bits = |x: &[f32]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&ours), bits(&theirs), "step {step}");
            let state = opt.state().unwrap();
            let (m, v) = moments.as_ref().unwrap();
            assert_eq!(state["m.w"].data, m.to_vec1::<f32>().unwrap());
            assert_eq!(state["v.w"].data, v.to_vec1::<f32>().unwrap());
        }
    }

    /// The first AdamW step moves each weight by lr·sign(g) (bias-corrected m̂/√v̂ = ±1),
    /// after the decoupled decay; matches torch.optim.AdamW.
    #[test]
    fn one_step_matches_pytorch() {
        let dev = Device::Cpu;
        let w = Var::from_slice(&[1.0f32, -2.0], 2, &dev).unwrap();
        let loss = (w.as_tensor().sqr().unwrap().sum_all().unwrap() * 0.5).unwrap();
        let grads = loss.backward().unwrap();
        let vars = vec![("w".to_string(), w.clone())];
        let mut opt = AdamW::new(AdamWParams {
            weight_decay: 0.1,
            ..AdamWParams::default()
        });
        opt.step(&vars, &grads, 0.01, 1.0).unwrap();
        let got: Vec<f32> = w.as_tensor().to_vec1().unwrap();
        // torch: p *= 1 − lr·wd; p −= lr · m̂/(√v̂ + ε)
        let want = [1.0 * (1.0 - 0.001) - 0.01, -2.0 * (1.0 - 0.001) + 0.01];
        for (g, w) in got.iter().zip(want) {
            assert!((*g as f64 - w).abs() < 1e-6, "{got:?} vs {want:?}");
        }
        let state = opt.state().unwrap();
        let back = AdamW::restore(opt.params, 1, &state, &vars).unwrap();
        assert_eq!(back.state().unwrap(), state);
    }
}
