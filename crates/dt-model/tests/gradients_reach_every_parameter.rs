//! Backpropagation reaches every parameter of the action path (candle 0.11's fused LayerNorm
//! and `softmax_last_dim` have no backward pass, so the model avoids them), with padding in the
//! batch, and every gradient is finite.

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use dt_model::{Batch, DecisionTransformer, Dropout, DtConfig};

#[test]
fn every_parameter_of_the_action_path_gets_a_gradient() {
    let cfg = DtConfig {
        context: 3,
        hidden: 16,
        n_layer: 2,
        n_head: 2,
        mlp: 32,
        max_ep_len: 20,
        dropout: 0.0,
        ..DtConfig::quick()
    };
    let dev = Device::Cpu;
    let varmap = VarMap::new();
    let model =
        DecisionTransformer::new(&cfg, VarBuilder::from_varmap(&varmap, DType::F32, &dev)).unwrap();
    let (b, n) = (2, 3);
    let values = |len: usize, k: f32| -> Vec<f32> {
        (0..len).map(|i| ((i as f32 + k) * 0.37).sin()).collect()
    };
    let batch = Batch {
        states: Tensor::from_vec(values(b * n * 17, 1.0), (b, n, 17), &dev).unwrap(),
        actions: Tensor::from_vec(values(b * n * 8, 2.0), (b, n, 8), &dev).unwrap(),
        returns_to_go: Tensor::from_vec(values(b * n, 3.0), (b, n, 1), &dev).unwrap(),
        timesteps: Tensor::from_vec(vec![0u32, 1, 2, 0, 0, 1], (b, n), &dev).unwrap(),
        // The second window starts with one padding step.
        mask: Tensor::from_vec(vec![1f32, 1., 1., 0., 1., 1.], (b, n), &dev).unwrap(),
    };
    let target = Tensor::from_vec(values(b * n * 8, 4.0), (b, n, 8), &dev).unwrap();
    let pred = model.forward(&batch, &mut Dropout::off()).unwrap();
    let mask = batch.mask.unsqueeze(2).unwrap();
    let loss = (pred - target)
        .unwrap()
        .sqr()
        .unwrap()
        .broadcast_mul(&mask)
        .unwrap()
        .mean_all()
        .unwrap();
    let grads = loss.backward().unwrap();
    let unused = [
        "predict_state.",
        "predict_return.",
        "encoder.wte.",
        "encoder.wpe.",
    ];
    let data = varmap.data().lock().unwrap();
    let mut checked = 0;
    for (name, var) in data.iter() {
        let g = grads.get(var.as_tensor());
        if unused.iter().any(|u| name.starts_with(u)) {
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
        9 + 12 * cfg.n_layer + 4,
        "every tensor of the action path"
    );
}
