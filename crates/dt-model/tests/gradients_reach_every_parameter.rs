//! Backpropagation reaches every parameter of the action path (candle 0.11's fused LayerNorm
//! and `softmax_last_dim` have no backward pass, so the model avoids them), with padding in the
//! batch, every gradient is finite, and every gradient is the loss's derivative: it matches
//! central finite differences. The last one also checks the vendored candle-core's patch
//! (`vendor/candle-core-grad-accumulate.patch`: a gradient reached for the first time is stored
//! as it is, not added to zeros).

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use dt_model::{Activation, Batch, DecisionTransformer, Dropout, DtConfig};

/// The parameters the action's loss does not depend on.
const UNUSED: [&str; 4] = [
    "predict_state.",
    "predict_return.",
    "encoder.wte.",
    "encoder.wpe.",
];

/// A small model, a batch of two windows (the second starting with one padding step), its
/// targets and a function that computes the masked action loss.
struct Setup {
    cfg: DtConfig,
    varmap: VarMap,
    model: DecisionTransformer,
    batch: Batch,
    target: Tensor,
}

impl Setup {
    fn new(activation: Activation, n_head: usize) -> Setup {
        let cfg = DtConfig {
            context: 3,
            hidden: 16,
            n_layer: 2,
            n_head,
            mlp: 32,
            max_ep_len: 20,
            dropout: 0.0,
            activation,
            ..DtConfig::quick()
        };
        let dev = Device::Cpu;
        let varmap = VarMap::new();
        let model =
            DecisionTransformer::new(&cfg, VarBuilder::from_varmap(&varmap, DType::F32, &dev))
                .unwrap();
        let (b, n) = (2, 3);
        let values = |len: usize, k: f32| -> Vec<f32> {
            (0..len).map(|i| ((i as f32 + k) * 0.37).sin()).collect()
        };
        let batch = Batch {
            states: Tensor::from_vec(values(b * n * 17, 1.0), (b, n, 17), &dev).unwrap(),
            actions: Tensor::from_vec(values(b * n * 8, 2.0), (b, n, 8), &dev).unwrap(),
            returns_to_go: Tensor::from_vec(values(b * n, 3.0), (b, n, 1), &dev).unwrap(),
            timesteps: Tensor::from_vec(vec![0u32, 1, 2, 0, 0, 1], (b, n), &dev).unwrap(),
            mask: Tensor::from_vec(vec![1f32, 1., 1., 0., 1., 1.], (b, n), &dev).unwrap(),
        };
        let target = Tensor::from_vec(values(b * n * 8, 4.0), (b, n, 8), &dev).unwrap();
        Setup {
            cfg,
            varmap,
            model,
            batch,
            target,
        }
    }

    fn loss(&self) -> Tensor {
        let pred = self
            .model
            .forward(&self.batch, &mut Dropout::off())
            .unwrap();
        let mask = self.batch.mask.unsqueeze(2).unwrap();
        (pred - &self.target)
            .unwrap()
            .sqr()
            .unwrap()
            .broadcast_mul(&mask)
            .unwrap()
            .mean_all()
            .unwrap()
    }
}

/// Head counts the tests run with: one head (the paper's and the board's models, whose
/// attention reads q, k and v in place) and two.
const HEADS: [usize; 2] = [1, 2];

#[test]
fn every_parameter_of_the_action_path_gets_a_gradient() {
    for n_head in HEADS {
        every_parameter_gets_a_gradient(n_head);
    }
}

fn every_parameter_gets_a_gradient(n_head: usize) {
    let s = Setup::new(Activation::Relu, n_head);
    let grads = s.loss().backward().unwrap();
    let data = s.varmap.data().lock().unwrap();
    let mut checked = 0;
    for (name, var) in data.iter() {
        let g = grads.get(var.as_tensor());
        if UNUSED.iter().any(|u| name.starts_with(u)) {
            continue;
        }
        let g = g.unwrap_or_else(|| panic!("no gradient reaches `{name}`"));
        let v: Vec<f32> = g.flatten_all().unwrap().to_vec1().unwrap();
        assert!(
            v.iter().all(|x| x.is_finite()),
            "`{name}` has a non-finite gradient"
        );
        assert!(
            v.iter().any(|x| *x != 0.0),
            "`{name}` has an all-zero gradient"
        );
        checked += 1;
    }
    assert_eq!(
        checked,
        9 + 12 * s.cfg.n_layer + 4,
        "every tensor of the action path"
    );
}

#[test]
fn every_gradient_matches_central_finite_differences() {
    for n_head in HEADS {
        gradients_match_finite_differences(n_head);
    }
}

fn gradients_match_finite_differences(n_head: usize) {
    // A smooth activation (ReLU's kink would break the differences) and fixed weights of a
    // size that gives every tensor gradients well above the differences' rounding.
    let s = Setup::new(Activation::GeluNew, n_head);
    let data = s.varmap.data().lock().unwrap();
    let mut names: Vec<_> = data.keys().cloned().collect();
    names.sort();
    for (k, name) in names.iter().enumerate() {
        let t = data[name].as_tensor();
        let n = t.elem_count();
        let v: Vec<f32> = (0..n)
            .map(|i| 0.3 * ((i as f32 * 0.71 + k as f32 * 1.3) * 0.37).sin())
            .collect();
        data[name]
            .set(&Tensor::from_vec(v, t.shape(), t.device()).unwrap())
            .unwrap();
    }
    let grads = s.loss().backward().unwrap();
    let loss_at = || s.loss().to_scalar::<f32>().unwrap() as f64;
    let h = 3e-3f32;
    let mut checked = 0;
    for name in names
        .iter()
        .filter(|n| !UNUSED.iter().any(|u| n.starts_with(u)))
    {
        let var = &data[name];
        let g: Vec<f32> = grads
            .get(var.as_tensor())
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        let original = var.as_tensor().copy().unwrap();
        let w: Vec<f32> = original.flatten_all().unwrap().to_vec1().unwrap();
        // The element with the largest gradient (well above the differences' rounding) and
        // the first one, whatever its size.
        let largest = (0..g.len())
            .max_by(|&a, &b| g[a].abs().total_cmp(&g[b].abs()))
            .unwrap();
        for i in [largest, 0] {
            let at = |x: f32| {
                let mut p = w.clone();
                p[i] = x;
                var.set(&Tensor::from_vec(p, original.shape(), original.device()).unwrap())
                    .unwrap();
                loss_at()
            };
            let fd = (at(w[i] + h) - at(w[i] - h)) / (2.0 * h as f64);
            var.set(&original).unwrap();
            let diff = (fd - g[i] as f64).abs();
            assert!(
                diff <= 2e-4 + 2e-2 * fd.abs(),
                "{n_head} heads, `{name}`[{i}]: backward {} against finite differences {fd}",
                g[i]
            );
        }
        checked += 1;
    }
    assert_eq!(checked, 9 + 12 * s.cfg.n_layer + 4);
}
