//! Pruning chooses what PyTorch's `torch.nn.utils.prune` chooses on the same tensors:
//! `l1_unstructured`, `ln_structured(n=2)` along either dimension and `global_unstructured`
//! (fixtures written by `fixtures/make_torch_prune.py` with torch 2.15).

use dt_compress::{l1_unstructured, l2_structured};

fn fixture() -> serde_json::Value {
    serde_json::from_str(include_str!("fixtures/torch_prune.json")).unwrap()
}

fn floats(v: &serde_json::Value) -> Vec<f32> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap() as f32)
        .collect()
}

fn as_mask(keep: &[bool]) -> Vec<f32> {
    keep.iter().map(|k| *k as u8 as f32).collect()
}

#[test]
fn unstructured_l1_masks_equal_pytorchs() {
    let f = fixture();
    let cases = f["cases"].as_array().unwrap();
    assert!(cases.len() >= 12);
    for c in cases {
        let values = floats(&c["values"]);
        let amount = c["amount"].as_f64().unwrap() as f32;
        assert_eq!(
            as_mask(&l1_unstructured(&values, amount)),
            floats(&c["l1_unstructured"]),
            "{}x{} amount {amount}",
            c["rows"],
            c["cols"]
        );
    }
}

#[test]
fn structured_l2_masks_equal_pytorchs_along_both_dimensions() {
    let f = fixture();
    for c in f["cases"].as_array().unwrap() {
        let values = floats(&c["values"]);
        let (rows, cols) = (
            c["rows"].as_u64().unwrap() as usize,
            c["cols"].as_u64().unwrap() as usize,
        );
        let amount = c["amount"].as_f64().unwrap() as f32;
        for dim in [0usize, 1] {
            let keep = l2_structured(&values, rows, cols, dim, amount);
            // Spread the channel mask over the tensor, as PyTorch's weight_mask is.
            let full: Vec<f32> = (0..rows * cols)
                .map(|i| {
                    let ch = if dim == 0 { i / cols } else { i % cols };
                    keep[ch] as u8 as f32
                })
                .collect();
            assert_eq!(
                full,
                floats(&c[format!("ln_structured_dim{dim}").as_str()]),
                "{rows}x{cols} amount {amount} dim {dim}"
            );
        }
    }
}

#[test]
fn global_unstructured_pools_the_tensors_like_pytorch() {
    let f = fixture();
    let g = &f["global"];
    let (a, b) = (floats(&g["a"]), floats(&g["b"]));
    let amount = g["amount"].as_f64().unwrap() as f32;
    let pooled: Vec<f32> = a.iter().chain(&b).copied().collect();
    let keep = as_mask(&l1_unstructured(&pooled, amount));
    assert_eq!(keep[..a.len()].to_vec(), floats(&g["mask_a"]));
    assert_eq!(keep[a.len()..].to_vec(), floats(&g["mask_b"]));
}
