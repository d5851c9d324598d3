//! Pruning, with PyTorch's semantics (`torch.nn.utils.prune`): unstructured L1 magnitude
//! (`l1_unstructured`, per tensor or `global_unstructured`), structured L2 on MLP neurons
//! (`ln_structured(n=2)` over `c_fc`'s output channels) and on attention heads.
//!
//! Pruned weights are set to zero and a mask records them, so fine-tuning can hold them at
//! zero. A neuron or head whose weights are all zero is then physically removed by the
//! export to `.tdt` (see `export.rs`), which is exact: its output is zero either way.
//!
//! How many: `round(amount · n)` with Python's round-half-to-even, as PyTorch. Which: the
//! smallest by magnitude (or norm); ties go to the lower index first, deterministically
//! (PyTorch leaves ties to `topk`).

use std::collections::BTreeMap;

use dt_model::{Checkpoint, Param};
use dt_runtime::{Part, Slot};

use crate::error::{BadOption, CompressError, Result};

/// Keep masks (1 keep, 0 pruned) by tensor name, same length as the tensor.
pub type Masks = BTreeMap<String, Vec<f32>>;

/// How much to prune.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PruneSpec {
    /// Fraction of the connections (weights of the linear layers) to prune by L1 magnitude,
    /// counted among those structured pruning left. Default 0.
    pub unstructured: f32,
    /// Fraction of each block's MLP neurons to remove by the L2 norm of their incoming
    /// connections (at least one neuron stays). Default 0.
    pub structured: f32,
    /// Fraction of each block's attention heads to remove by the L2 norm of their q, k, v
    /// connections (at least one head stays). Default 0.
    pub heads: f32,
    /// Unstructured over all linear weights at once (`global_unstructured`) instead of each
    /// tensor on its own. Default false.
    pub global: bool,
}

impl PruneSpec {
    /// Checks every fraction is in [0, 1].
    pub fn validate(&self) -> Result<()> {
        for (value, which) in [
            (self.unstructured, "unstructured"),
            (self.structured, "structured"),
            (self.heads, "head"),
        ] {
            if !(0.0..=1.0).contains(&value) {
                return Err(BadOption::PruneFraction { which, value }.into());
            }
        }
        Ok(())
    }

    /// Whether anything is pruned.
    pub fn is_some(&self) -> bool {
        self.unstructured > 0.0 || self.structured > 0.0 || self.heads > 0.0
    }
}

/// Python's `round` (half to even) of `amount · n`, as PyTorch counts units to prune.
pub fn units_to_prune(amount: f32, n: usize) -> usize {
    let x = amount as f64 * n as f64;
    let r = x.round();
    let r = if (x - x.trunc()).abs() == 0.5 && r % 2.0 != 0.0 {
        r - 1.0
    } else {
        r
    };
    (r.max(0.0) as usize).min(n)
}

/// The indices of the `k` smallest `scores`, ties to the lower index.
fn smallest(scores: &[f64], k: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..scores.len()).collect();
    order.sort_by(|a, b| scores[*a].total_cmp(&scores[*b]).then(a.cmp(b)));
    order.truncate(k);
    order
}

/// `l1_unstructured`: the keep mask after pruning `round(amount · n)` entries of smallest |w|.
pub fn l1_unstructured(values: &[f32], amount: f32) -> Vec<bool> {
    let scores: Vec<f64> = values.iter().map(|v| v.abs() as f64).collect();
    let mut keep = vec![true; values.len()];
    for i in smallest(&scores, units_to_prune(amount, values.len())) {
        keep[i] = false;
    }
    keep
}

/// `ln_structured(n=2, dim)` on a row-major `[rows, cols]` tensor: the keep mask over the
/// channels of `dim` (0: rows, 1: columns) after pruning `round(amount · channels)` of
/// smallest L2 norm.
pub fn l2_structured(
    values: &[f32],
    rows: usize,
    cols: usize,
    dim: usize,
    amount: f32,
) -> Vec<bool> {
    let channels = if dim == 0 { rows } else { cols };
    let mut norms = vec![0.0f64; channels];
    for r in 0..rows {
        for c in 0..cols {
            let ch = if dim == 0 { r } else { c };
            norms[ch] += (values[r * cols + c] as f64).powi(2);
        }
    }
    let mut keep = vec![true; channels];
    for i in smallest(&norms, units_to_prune(amount, channels)) {
        keep[i] = false;
    }
    keep
}

/// Names of the weights unstructured pruning applies to: every linear layer.
pub fn linear_weights(ck: &Checkpoint) -> Vec<String> {
    let mut v = vec![
        "embed_return.weight".to_string(),
        "embed_state.weight".to_string(),
        "embed_action.weight".to_string(),
        "predict_action.0.weight".to_string(),
    ];
    for i in 0..ck.config.n_layer as u16 {
        for part in [
            Part::AttnWeight,
            Part::AttnProjWeight,
            Part::FcWeight,
            Part::MlpProjWeight,
        ] {
            v.push(name(i, part));
        }
    }
    v
}

fn param<'a>(ck: &'a Checkpoint, name: &str) -> Result<&'a Param> {
    ck.weights
        .get(name)
        .ok_or_else(|| CompressError::Model(dt_model::ModelError::MissingTensor(name.into())))
}

/// A pruned checkpoint and the masks that made it.
#[derive(Debug, Clone)]
pub struct Pruned {
    /// The checkpoint with every pruned weight set to zero.
    pub checkpoint: Checkpoint,
    /// 1 (kept) or 0 (pruned) for every value of every tensor pruning touched.
    pub masks: Masks,
}

/// The checkpoint (and blob) name of block `layer`'s `part`.
pub(crate) fn name(layer: u16, part: Part) -> String {
    Slot::Layer(layer, part).to_string()
}

/// The mask of `name` so far: its entry in `masks`, or all ones.
fn mask_of(masks: &Masks, ck: &Checkpoint, name: &str) -> Result<Vec<f32>> {
    Ok(match masks.get(name) {
        Some(m) => m.clone(),
        None => vec![1.0; param(ck, name)?.data.len()],
    })
}

/// Prunes `ck` as `spec` says: MLP neurons and attention heads block by block, then single
/// connections among those still present.
pub fn prune(ck: &Checkpoint, spec: &PruneSpec) -> Result<Pruned> {
    spec.validate()?;
    ck.validate()?;
    let mut masks = Masks::new();
    for i in 0..ck.config.n_layer {
        let p = i as u16;
        if spec.structured > 0.0 {
            prune_neurons(ck, p, spec.structured, &mut masks)?;
        }
        if spec.heads > 0.0 && ck.config.n_head > 1 {
            prune_heads(ck, p, spec.heads, &mut masks)?;
        }
    }
    let mut pruned = apply_masks(ck, &masks)?;
    if spec.unstructured > 0.0 {
        prune_connections(&pruned, spec, &mut masks)?;
        pruned = apply_masks(ck, &masks)?;
    }
    Ok(Pruned {
        checkpoint: pruned,
        masks,
    })
}

/// The `fraction` of block `p`'s MLP neurons with the smallest L2 norm (at least one kept):
/// neuron j is column j of c_fc [h, m], its bias, and row j of c_proj [m, h].
fn prune_neurons(ck: &Checkpoint, p: u16, fraction: f32, masks: &mut Masks) -> Result<()> {
    let (h, m) = (ck.config.hidden, ck.config.mlp);
    let fc = param(ck, &name(p, Part::FcWeight))?;
    let mut keep = l2_structured(&fc.data, h, m, 1, fraction);
    if !keep.contains(&true) {
        keep[0] = true;
    }
    let mut w = mask_of(masks, ck, &name(p, Part::FcWeight))?;
    let mut b = mask_of(masks, ck, &name(p, Part::FcBias))?;
    let mut proj = mask_of(masks, ck, &name(p, Part::MlpProjWeight))?;
    for (j, k) in keep.iter().enumerate() {
        if !k {
            (0..h).for_each(|r| w[r * m + j] = 0.0);
            b[j] = 0.0;
            (0..h).for_each(|c| proj[j * h + c] = 0.0);
        }
    }
    masks.insert(name(p, Part::FcWeight), w);
    masks.insert(name(p, Part::FcBias), b);
    masks.insert(name(p, Part::MlpProjWeight), proj);
    Ok(())
}

/// The `fraction` of block `p`'s attention heads with the smallest L2 norm (at least one
/// kept): head k is its q, k and v columns of c_attn [h, 3h], their biases, and its rows of
/// c_proj [h, h].
fn prune_heads(ck: &Checkpoint, p: u16, fraction: f32, masks: &mut Masks) -> Result<()> {
    let (h, nh, hd) = (ck.config.hidden, ck.config.n_head, ck.config.head_dim());
    let attn = param(ck, &name(p, Part::AttnWeight))?;
    let mut norms = vec![0.0f64; nh];
    for r in 0..h {
        for part in 0..3 {
            for (k, n) in norms.iter_mut().enumerate() {
                for d in 0..hd {
                    *n += (attn.data[r * 3 * h + part * h + k * hd + d] as f64).powi(2);
                }
            }
        }
    }
    let gone = smallest(&norms, units_to_prune(fraction, nh).min(nh - 1));
    let mut w = mask_of(masks, ck, &name(p, Part::AttnWeight))?;
    let mut b = mask_of(masks, ck, &name(p, Part::AttnBias))?;
    let mut proj = mask_of(masks, ck, &name(p, Part::AttnProjWeight))?;
    for k in gone {
        for part in 0..3 {
            for d in 0..hd {
                let col = part * h + k * hd + d;
                (0..h).for_each(|r| w[r * 3 * h + col] = 0.0);
                b[col] = 0.0;
            }
        }
        for d in 0..hd {
            (0..h).for_each(|c| proj[(k * hd + d) * h + c] = 0.0);
        }
    }
    masks.insert(name(p, Part::AttnWeight), w);
    masks.insert(name(p, Part::AttnBias), b);
    masks.insert(name(p, Part::AttnProjWeight), proj);
    Ok(())
}

/// The `spec.unstructured` fraction of the linear weights with the smallest magnitude, per
/// tensor or (`spec.global`) over all of them; only connections still present compete
/// (PyTorch's iterative pruning).
fn prune_connections(pruned: &Checkpoint, spec: &PruneSpec, masks: &mut Masks) -> Result<()> {
    let names = linear_weights(pruned);
    let mut current: Vec<(String, Vec<f32>)> = Vec::new();
    for n in &names {
        current.push((n.clone(), mask_of(masks, pruned, n)?));
    }
    let groups: Vec<Vec<usize>> = if spec.global {
        vec![(0..names.len()).collect()]
    } else {
        (0..names.len()).map(|i| vec![i]).collect()
    };
    for g in groups {
        let mut scores = Vec::new();
        let mut at = Vec::new();
        for &t in &g {
            let data = &param(pruned, &names[t])?.data;
            for (j, (v, keep)) in data.iter().zip(&current[t].1).enumerate() {
                if *keep != 0.0 {
                    scores.push(v.abs() as f64);
                    at.push((t, j));
                }
            }
        }
        for i in smallest(&scores, units_to_prune(spec.unstructured, scores.len())) {
            let (t, j) = at[i];
            current[t].1[j] = 0.0;
        }
    }
    for (n, m) in current {
        masks.insert(n, m);
    }
    Ok(())
}

/// `ck` with every masked weight set to zero.
pub fn apply_masks(ck: &Checkpoint, masks: &Masks) -> Result<Checkpoint> {
    let mut out = ck.clone();
    for (name, mask) in masks {
        let p = out.weights.get_mut(name).ok_or_else(|| {
            CompressError::Model(dt_model::ModelError::MissingTensor(name.clone()))
        })?;
        if p.data.len() != mask.len() {
            return Err(CompressError::MaskSize {
                name: name.clone(),
                mask: mask.len(),
                tensor: p.data.len(),
            });
        }
        for (v, k) in p.data.iter_mut().zip(mask) {
            if *k == 0.0 {
                *v = 0.0;
            }
        }
    }
    Ok(out)
}

/// Fraction of exact zeros among the linear weights.
pub fn sparsity(ck: &Checkpoint) -> f64 {
    let (mut zeros, mut n) = (0usize, 0usize);
    for name in linear_weights(ck) {
        if let Some(p) = ck.weights.get(&name) {
            zeros += p.data.iter().filter(|v| **v == 0.0).count();
            n += p.data.len();
        }
    }
    if n == 0 {
        0.0
    } else {
        zeros as f64 / n as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_round_half_to_even_like_python() {
        assert_eq!(units_to_prune(0.5, 5), 2); // round(2.5) = 2
        assert_eq!(units_to_prune(0.5, 7), 4); // round(3.5) = 4
        assert_eq!(units_to_prune(0.3, 10), 3);
        assert_eq!(units_to_prune(1.0, 4), 4);
        assert_eq!(units_to_prune(0.0, 4), 0);
    }

    #[test]
    fn ties_go_to_the_lower_index() {
        let keep = l1_unstructured(&[1.0, -1.0, 1.0, 2.0], 0.5);
        assert_eq!(keep, vec![false, false, true, true]);
    }
}
