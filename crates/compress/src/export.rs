//! From a checkpoint to a `.tdt` blob and back: which tensors get which encoding, the
//! transposes between transformers' layout and the runtime's, and fake quantization (the
//! checkpoint whose weights are exactly what the runtime computes with).

use dt_model::{Checkpoint, DtConfig, Normalization, Param};
use dt_runtime::writer::{encode_tensor, write_blob, BlobSpec, EncodedTensor};
use dt_runtime::{tensor_count, Global, Part};
use dt_runtime::{Config, Encoding, Granularity, LayerShape, Model, Scheme, Slot};

use crate::error::{BadOption, CompressError, Result};
use crate::prune::name;

/// Which tensors are quantized when a bit width is given.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Targets {
    /// The weights of every linear layer (attention, MLP, the input embeddings, the head).
    pub linear: bool,
    /// The timestep embedding (128k of the paper model's 724k parameters).
    pub embedding: bool,
    /// Biases and LayerNorm parameters.
    pub vectors: bool,
}

impl Default for Targets {
    /// Linear layers and the timestep embedding; vectors stay float.
    fn default() -> Self {
        Targets {
            linear: true,
            embedding: true,
            vectors: false,
        }
    }
}

/// How to encode a model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExportOptions {
    /// Bits of the quantized tensors (1–8); `None` stores every tensor as f32.
    pub bits: Option<u8>,
    /// Symmetric (default) or asymmetric.
    pub scheme: Scheme,
    /// Which values share a scale. Default per group of 32.
    pub granularity: Granularity,
    /// Which tensors are quantized.
    pub targets: Targets,
    /// Tensors that are not quantized are stored as f16 (default when quantizing) or f32.
    pub float16: bool,
    /// Store tensors with exact zeros as a bitmask plus the non-zeros where that is smaller.
    pub sparse: bool,
}

impl Default for ExportOptions {
    fn default() -> Self {
        ExportOptions {
            bits: None,
            scheme: Scheme::Symmetric,
            granularity: Granularity::Group(32),
            targets: Targets::default(),
            float16: false,
            sparse: true,
        }
    }
}

impl ExportOptions {
    /// The f32 model as a blob.
    pub fn fp32() -> Self {
        ExportOptions::default()
    }

    /// Quantized at `bits` with `granularity`, other tensors f16.
    pub fn quantized(bits: u8, granularity: Granularity) -> Self {
        ExportOptions {
            bits: Some(bits),
            granularity,
            float16: true,
            ..ExportOptions::default()
        }
    }

    fn validate(&self) -> Result<()> {
        if let Some(b) = self.bits {
            if !(1..=8).contains(&b) {
                return Err(BadOption::Bits(b).into());
            }
        }
        if self.granularity == Granularity::Group(0) {
            return Err(BadOption::GroupSize.into());
        }
        Ok(())
    }

    /// The encoding of `slot`'s tensor (before choosing sparse or dense).
    pub fn encoding(&self, slot: Slot) -> Encoding {
        let float = if self.float16 {
            Encoding::F16
        } else {
            Encoding::F32
        };
        let Some(bits) = self.bits else {
            return float;
        };
        let quantize = if slot == Slot::Global(Global::TimestepEmbedding) {
            self.targets.embedding
        } else if slot.is_linear_weight() {
            self.targets.linear
        } else {
            self.targets.vectors
        };
        if quantize {
            Encoding::quant(bits, self.scheme, self.granularity)
        } else {
            float
        }
    }
}

/// The runtime's config for a checkpoint's shape and normalisation.
pub fn runtime_config(cfg: &DtConfig, norm: &Normalization) -> Result<Config> {
    if (cfg.ln_eps - 1e-5).abs() > 1e-12 {
        return Err(CompressError::Unsupported(format!(
            "layer_norm_epsilon {} (the runtime uses one epsilon for every LayerNorm, and \
             transformers' embed_ln is fixed at 1e-5)",
            cfg.ln_eps
        )));
    }
    Ok(Config {
        state_dim: cfg.state_dim,
        act_dim: cfg.act_dim,
        context: cfg.context,
        hidden: cfg.hidden,
        n_layer: cfg.n_layer,
        head_dim: cfg.head_dim(),
        max_ep_len: cfg.max_ep_len,
        activation: cfg.activation.into(),
        action_tanh: cfg.action_tanh,
        ln_eps: cfg.ln_eps,
        return_scale: norm.return_scale,
        return_horizon: norm.return_horizon,
    })
}

/// The checkpoint config a blob's model corresponds to, when candle can represent it (every
/// block the same size, heads covering the hidden width); the inverse of [`runtime_config`].
pub fn checkpoint_config(model: &Model<'_>) -> Option<DtConfig> {
    let c = model.config();
    let first = model.layer(0);
    let uniform = (0..c.n_layer).all(|l| model.layer(l) == first);
    if !uniform || first.n_head * c.head_dim != c.hidden {
        return None;
    }
    Some(DtConfig {
        state_dim: c.state_dim,
        act_dim: c.act_dim,
        context: c.context,
        hidden: c.hidden,
        n_layer: c.n_layer,
        n_head: first.n_head,
        mlp: first.mlp,
        dropout: 0.0,
        activation: c.activation.into(),
        max_ep_len: c.max_ep_len,
        action_tanh: c.action_tanh,
        ln_eps: c.ln_eps,
        positions: None,
    })
}

/// transformers' name of a slot and whether its weight is a GPT-2 `Conv1D` (`[in, out]`,
/// transposed in the blob).
fn hf_name(slot: Slot) -> (String, bool) {
    let conv = matches!(
        slot,
        Slot::Layer(
            _,
            Part::AttnWeight | Part::AttnProjWeight | Part::FcWeight | Part::MlpProjWeight
        )
    );
    (slot.to_string(), conv)
}

fn transpose(data: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    let mut out = vec![0.0; data.len()];
    for r in 0..rows {
        for c in 0..cols {
            out[c * rows + r] = data[r * cols + c];
        }
    }
    out
}

/// A tensor in the runtime's layout: `(rows, cols, values)` with linear weights `[out, in]`.
fn blob_layout(ck: &Checkpoint, slot: Slot) -> Result<(usize, usize, Vec<f32>)> {
    let (name, conv) = hf_name(slot);
    let p: &Param = ck
        .weights
        .get(&name)
        .ok_or_else(|| dt_model::ModelError::MissingTensor(name.clone()))?;
    Ok(match p.shape.as_slice() {
        [n] => (1, *n, p.data.clone()),
        [r, c] if conv => (*c, *r, transpose(&p.data, *r, *c)),
        [r, c] => (*r, *c, p.data.clone()),
        other => {
            return Err(CompressError::Unsupported(format!(
                "tensor `{name}` has {} dimensions",
                other.len()
            )))
        }
    })
}

/// Which heads and MLP neurons of each block are kept: all but those whose weights are all
/// zero (structurally pruned), at least one of each.
#[derive(Debug, Clone, PartialEq)]
pub struct Structure {
    /// Kept head indices per block.
    pub heads: Vec<Vec<usize>>,
    /// Kept MLP neuron indices per block.
    pub neurons: Vec<Vec<usize>>,
}

/// The structure of `ck`: a neuron whose `c_fc` column and bias are zero, or a head whose
/// q, k and v columns and biases are zero, contributes exactly zero and is left out.
pub fn structure(ck: &Checkpoint) -> Result<Structure> {
    let c = &ck.config;
    let (h, m, nh, hd) = (c.hidden, c.mlp, c.n_head, c.head_dim());
    let get = |name: String| -> Result<&Param> {
        ck.weights
            .get(&name)
            .ok_or_else(|| CompressError::Model(dt_model::ModelError::MissingTensor(name)))
    };
    let mut heads = Vec::new();
    let mut neurons = Vec::new();
    for l in 0..c.n_layer {
        let p = l as u16;
        let fc = get(name(p, Part::FcWeight))?;
        let fb = get(name(p, Part::FcBias))?;
        let mut keep: Vec<usize> = (0..m)
            .filter(|&j| fb.data[j] != 0.0 || (0..h).any(|r| fc.data[r * m + j] != 0.0))
            .collect();
        if keep.is_empty() {
            keep.push(0);
        }
        neurons.push(keep);
        let aw = get(name(p, Part::AttnWeight))?;
        let ab = get(name(p, Part::AttnBias))?;
        let live = |k: usize| {
            (0..3).any(|part| {
                (0..hd).any(|d| {
                    let col = part * h + k * hd + d;
                    ab.data[col] != 0.0 || (0..h).any(|r| aw.data[r * 3 * h + col] != 0.0)
                })
            })
        };
        let mut keep: Vec<usize> = (0..nh).filter(|&k| live(k)).collect();
        if keep.is_empty() {
            keep.push(0);
        }
        heads.push(keep);
    }
    Ok(Structure { heads, neurons })
}

/// The rows (`by_rows`) or columns of a `[rows, cols]` tensor at `keep`.
fn select(values: &[f32], rows: usize, cols: usize, keep: &[usize], by_rows: bool) -> Vec<f32> {
    if by_rows {
        keep.iter()
            .flat_map(|&r| values[r * cols..(r + 1) * cols].iter().copied())
            .collect()
    } else {
        (0..rows)
            .flat_map(|r| keep.iter().map(move |&c| values[r * cols + c]))
            .collect()
    }
}

/// The attention output positions (in q, k or v of width h) of the kept heads, for each of
/// `parts` parts.
fn head_positions(keep: &[usize], hd: usize, h: usize, parts: usize) -> Vec<usize> {
    (0..parts)
        .flat_map(|part| {
            keep.iter()
                .flat_map(move |&k| (0..hd).map(move |d| part * h + k * hd + d))
        })
        .collect()
}

/// A tensor in the runtime's layout with the pruned heads and neurons left out.
fn blob_tensor(ck: &Checkpoint, st: &Structure, slot: Slot) -> Result<(usize, usize, Vec<f32>)> {
    let (rows, cols, values) = blob_layout(ck, slot)?;
    let Slot::Layer(l, part) = slot else {
        return Ok((rows, cols, values));
    };
    let (l, c) = (l as usize, &ck.config);
    let (h, hd) = (c.hidden, c.head_dim());
    let qkv = head_positions(&st.heads[l], hd, h, 3);
    let att = head_positions(&st.heads[l], hd, h, 1);
    let neurons = &st.neurons[l];
    Ok(match part {
        Part::AttnWeight => (qkv.len(), cols, select(&values, rows, cols, &qkv, true)),
        Part::AttnBias => (1, qkv.len(), select(&values, rows, cols, &qkv, false)),
        Part::AttnProjWeight => (rows, att.len(), select(&values, rows, cols, &att, false)),
        Part::FcWeight => (
            neurons.len(),
            cols,
            select(&values, rows, cols, neurons, true),
        ),
        Part::FcBias => (
            1,
            neurons.len(),
            select(&values, rows, cols, neurons, false),
        ),
        Part::MlpProjWeight => (
            rows,
            neurons.len(),
            select(&values, rows, cols, neurons, false),
        ),
        _ => (rows, cols, values),
    })
}

/// Encodes `values` densely or, when `sparse` is allowed and it is smaller, sparsely.
fn encode_best(
    values: &[f32],
    rows: usize,
    cols: usize,
    encoding: Encoding,
    allow_sparse: bool,
) -> Result<EncodedTensor> {
    let dense = encode_tensor(values, rows, cols, encoding)?;
    let has_zeros = values.contains(&0.0);
    let channel = matches!(
        encoding.values,
        dt_runtime::Values::Quant {
            granularity: Granularity::Channel,
            ..
        }
    );
    if allow_sparse && has_zeros && !channel {
        let sparse = encode_tensor(
            values,
            rows,
            cols,
            Encoding {
                sparse: true,
                ..encoding
            },
        )?;
        if sparse.bytes.len() < dense.bytes.len() {
            return Ok(sparse);
        }
    }
    Ok(dense)
}

/// Writes `ck` as a `.tdt` blob with `opts`.
pub fn to_blob(ck: &Checkpoint, opts: &ExportOptions) -> Result<Vec<u8>> {
    opts.validate()?;
    ck.validate()?;
    let cfg = &ck.config;
    let n = &ck.normalization;
    let st = structure(ck)?;
    let spec = BlobSpec {
        config: runtime_config(cfg, n)?,
        layers: (0..cfg.n_layer)
            .map(|l| LayerShape {
                n_head: st.heads[l].len(),
                mlp: st.neurons[l].len(),
            })
            .collect(),
        state_mean: n.state_mean.clone(),
        state_std: n.state_std.clone(),
        action_offset: n.action_offset.clone(),
        action_scale: n.action_scale.clone(),
    };
    let mut tensors = Vec::with_capacity(tensor_count(cfg.n_layer));
    for i in 0..tensor_count(cfg.n_layer) {
        let slot = Slot::at(i, cfg.n_layer)
            .ok_or_else(|| CompressError::Unsupported("tensor table out of range".into()))?;
        let (rows, cols, values) = blob_tensor(ck, &st, slot)?;
        tensors.push(encode_best(
            &values,
            rows,
            cols,
            opts.encoding(slot),
            opts.sparse,
        )?);
    }
    Ok(write_blob(&spec, &tensors)?)
}

/// The checkpoint whose weights are exactly the blob's, dequantized (fake quantization): the
/// tensors the blob holds are replaced by what the runtime decodes; the others (`wpe`,
/// `predict_state`, ...) are kept. A block the blob stores with fewer heads or neurons comes
/// back at `base`'s size with the kept ones first and zeros after: the same function.
pub fn import_blob(blob: &[u8], base: &Checkpoint) -> Result<Checkpoint> {
    let model = Model::parse(blob)?;
    let mut ck = base.clone();
    // Where the kept heads and neurons go: where `base` has them when the counts agree (a
    // blob exported from `base`), else first.
    let st = structure(base)?;
    for (slot, t) in model.tensors() {
        let mut values = vec![0.0; t.rows() * t.cols()];
        t.decode_into(&mut values)?;
        let (name, conv) = hf_name(slot);
        let p = ck
            .weights
            .get_mut(&name)
            .ok_or_else(|| dt_model::ModelError::MissingTensor(name.clone()))?;
        let (rows, cols, values) = expand(&ck.config, &st, slot, t.rows(), t.cols(), values)?;
        let values = if conv {
            transpose(&values, rows, cols)
        } else {
            values
        };
        if values.len() != p.data.len() {
            return Err(CompressError::Unsupported(format!(
                "tensor `{name}` has another size in the blob than in the checkpoint"
            )));
        }
        p.data = values;
    }
    Ok(ck)
}

/// A structurally smaller tensor (runtime layout) put back at the config's size, the kept
/// heads or neurons first.
fn expand(
    cfg: &DtConfig,
    st: &Structure,
    slot: Slot,
    rows: usize,
    cols: usize,
    values: Vec<f32>,
) -> Result<(usize, usize, Vec<f32>)> {
    let Slot::Layer(l, part) = slot else {
        return Ok((rows, cols, values));
    };
    let (h, hd, m) = (cfg.hidden, cfg.head_dim(), cfg.mlp);
    let l = l as usize;
    let place = |full_rows: usize, full_cols: usize, pos: &[usize], by_rows: bool| {
        let mut out = vec![0.0f32; full_rows * full_cols];
        for (i, &p) in pos.iter().enumerate() {
            if by_rows {
                out[p * full_cols..(p + 1) * full_cols]
                    .copy_from_slice(&values[i * cols..(i + 1) * cols]);
            } else {
                for r in 0..full_rows {
                    out[r * full_cols + p] = values[r * cols + i];
                }
            }
        }
        (full_rows, full_cols, out)
    };
    // The kept heads (neurons) when `n` of them are stored.
    let heads = |n: usize| -> Vec<usize> {
        match st.heads.get(l) {
            Some(k) if k.len() == n => k.clone(),
            _ => (0..n).collect(),
        }
    };
    let neurons = |n: usize| -> Vec<usize> {
        match st.neurons.get(l) {
            Some(k) if k.len() == n => k.clone(),
            _ => (0..n).collect(),
        }
    };
    Ok(match part {
        Part::AttnWeight if rows < 3 * h => place(
            3 * h,
            cols,
            &head_positions(&heads(rows / 3 / hd), hd, h, 3),
            true,
        ),
        Part::AttnBias if cols < 3 * h => place(
            1,
            3 * h,
            &head_positions(&heads(cols / 3 / hd), hd, h, 3),
            false,
        ),
        Part::AttnProjWeight if cols < h => {
            place(rows, h, &head_positions(&heads(cols / hd), hd, h, 1), false)
        }
        Part::FcWeight if rows < m => place(m, cols, &neurons(rows), true),
        Part::FcBias if cols < m => place(1, m, &neurons(cols), false),
        Part::MlpProjWeight if cols < m => place(rows, m, &neurons(cols), false),
        _ => (rows, cols, values),
    })
}

/// [`import_blob`] of [`to_blob`]: the checkpoint candle evaluates for a compressed variant.
pub fn fake_quantize(ck: &Checkpoint, opts: &ExportOptions) -> Result<Checkpoint> {
    import_blob(&to_blob(ck, opts)?, ck)
}
