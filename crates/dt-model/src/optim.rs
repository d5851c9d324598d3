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

/// The optimizer and its state: the step count and each parameter's two moments.
#[derive(Debug)]
pub struct AdamW {
    params: AdamWParams,
    step: u64,
    moments: BTreeMap<String, (Tensor, Tensor)>,
}

/// The learning rate at `step` (from 0): linear warm-up to `lr` over `warmup` steps, then
/// constant (the reference implementation's schedule).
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
        for (name, var) in vars {
            let Some(g) = grads.get(var.as_tensor()) else {
                continue;
            };
            let g = (g * scale)?;
            let (m, v) = match self.moments.get(name) {
                Some((m, v)) => (
                    ((m * p.beta1)? + (&g * (1.0 - p.beta1))?)?,
                    ((v * p.beta2)? + (g.sqr()? * (1.0 - p.beta2))?)?,
                ),
                None => ((&g * (1.0 - p.beta1))?, (g.sqr()? * (1.0 - p.beta2))?),
            };
            let step = ((&m / bc1)? / ((&v / bc2)?.sqrt()? + p.eps)?)?;
            let decayed = (var.as_tensor() * (1.0 - lr * p.weight_decay))?;
            var.set(&(decayed - (step * lr)?)?)?;
            self.moments.insert(name.clone(), (m, v));
        }
        Ok(())
    }

    /// The moments as named tensors (`m.NAME`, `v.NAME`), to save with a run.
    pub fn state(&self) -> Result<Weights> {
        let mut out = Weights::new();
        for (name, (m, v)) in &self.moments {
            for (prefix, t) in [("m.", m), ("v.", v)] {
                out.insert(
                    format!("{prefix}{name}"),
                    Param {
                        shape: t.dims().to_vec(),
                        data: t.flatten_all()?.to_vec1()?,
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
                if p.shape != shape {
                    return Err(ModelError::BadShape {
                        name: format!("{which}.{name}"),
                        expected: shape.to_vec(),
                        found: p.shape.clone(),
                    });
                }
            }
            let dev = var.as_tensor().device();
            moments.insert(
                name.clone(),
                (
                    Tensor::from_slice(&m.data, shape, dev)?,
                    Tensor::from_slice(&v.data, shape, dev)?,
                ),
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
    }

    #[test]
    fn clipping_only_shrinks() {
        assert_eq!(clip_factor(0.1, 1.0), 1.0);
        assert!((clip_factor(2.0, 1.0) - 0.5).abs() < 1e-6);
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
