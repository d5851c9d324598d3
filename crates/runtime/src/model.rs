//! Parsing a blob into a [`Model`]: every field checked, nothing copied or allocated.

use crate::bytes::{f32_at, Reader};
use crate::config::{limits, Activation, Config, LayerShape};
use crate::crc32::crc32;
use crate::format::{
    version_for, Entry, CONFIG_BYTES, ENTRY_BYTES, HEADER_BYTES, LAYER_BYTES, MAGIC, VERSION,
};
use crate::names::{tensor_count, Global, Part, Slot};
use crate::tensor::Tensor;
use crate::Error;

/// A parsed blob: the config, the normalisation and the tensors, all borrowed from the bytes.
#[derive(Debug, Clone, Copy)]
pub struct Model<'a> {
    config: Config,
    blob_bytes: usize,
    layers: &'a [u8],
    norm: &'a [u8],
    table: &'a [u8],
    data: &'a [u8],
}

fn check(ok: bool, what: &'static str) -> Result<(), Error> {
    if ok {
        Ok(())
    } else {
        Err(Error::BadConfig(what))
    }
}

impl<'a> Model<'a> {
    /// Parses and validates a blob. Any malformed input is an `Err`; nothing panics.
    pub fn parse(blob: &'a [u8]) -> Result<Model<'a>, Error> {
        let mut header = Reader::new(blob, 0);
        let magic: [u8; 6] = header.array()?;
        if magic != MAGIC {
            return Err(Error::BadMagic);
        }
        let version = header.u16()?;
        if version == 0 || version > VERSION {
            return Err(Error::UnsupportedVersion(version));
        }
        let payload_len = header.u32()? as usize;
        let stored_crc = header.u32()?;
        let payload = &blob[HEADER_BYTES..];
        if payload.len() != payload_len {
            return Err(Error::LengthMismatch {
                header: payload_len,
                actual: payload.len(),
            });
        }
        let computed = crc32(payload);
        if computed != stored_crc {
            return Err(Error::CrcMismatch {
                stored: stored_crc,
                computed,
            });
        }
        let model = Self::parse_payload(payload, blob.len())?;
        if version_for(model.config().return_horizon) != version {
            return Err(Error::BadConfig(
                "the return horizon does not match the format version (0 in version 1, above 0 in 2)",
            ));
        }
        Ok(model)
    }

    fn parse_payload(payload: &'a [u8], blob_bytes: usize) -> Result<Model<'a>, Error> {
        let mut r = Reader::new(payload, HEADER_BYTES);
        let config = read_config(&mut r)?;
        let n_tensors = r.u32()? as usize;
        debug_assert_eq!(r.pos(), CONFIG_BYTES);
        let expected = tensor_count(config.n_layer);
        if n_tensors != expected {
            return Err(Error::TensorCount {
                expected,
                found: n_tensors,
            });
        }
        let layers = r.take(config.n_layer * LAYER_BYTES)?;
        check_layers(layers, &config)?;
        let norm = r.take(4 * (2 * config.state_dim + 2 * config.act_dim))?;
        check_normalisation(norm, &config)?;
        let table = r.take(n_tensors * ENTRY_BYTES)?;
        let data = &payload[r.pos()..];
        let model = Model {
            config,
            blob_bytes,
            layers,
            norm,
            table,
            data,
        };
        for i in 0..n_tensors {
            let slot = Slot::at(i, config.n_layer).ok_or(Error::TensorCount {
                expected,
                found: n_tensors,
            })?;
            model.load(slot, true)?;
        }
        Ok(model)
    }

    /// The shape `[rows, cols]` the config implies for `slot`.
    pub fn expected_shape(&self, slot: Slot) -> [u32; 2] {
        let [r, c] = shape_of(&self.config, slot, |l| self.layer(l));
        [r as u32, c as u32]
    }

    fn load(&self, slot: Slot, full_check: bool) -> Result<Tensor<'a>, Error> {
        let index = slot.index(self.config.n_layer);
        let bytes = self
            .table
            .get(index * ENTRY_BYTES..(index + 1) * ENTRY_BYTES)
            .ok_or(Error::TensorName(slot))?;
        let entry = Entry::decode(bytes, slot)?;
        if full_check && !slot.matches(entry.name()) {
            return Err(Error::TensorName(slot));
        }
        let expected = self.expected_shape(slot);
        if [entry.rows, entry.cols] != expected {
            return Err(Error::BadShape {
                tensor: slot,
                expected,
                found: [entry.rows, entry.cols],
            });
        }
        let start = entry.offset as usize;
        let data = start
            .checked_add(entry.length as usize)
            .and_then(|end| self.data.get(start..end))
            .ok_or(Error::DataOutOfBounds(slot))?;
        let shape = crate::tensor::Shape {
            rows: entry.rows as usize,
            cols: entry.cols as usize,
            encoding: entry.encoding,
            stored: entry.stored as usize,
        };
        Tensor::new(slot, shape, data, full_check)
    }

    /// The tensor in `slot` (already validated by `parse`, so this only slices).
    pub fn tensor(&self, slot: Slot) -> Result<Tensor<'a>, Error> {
        self.load(slot, false)
    }

    /// Every tensor, in table order.
    pub fn tensors(&self) -> impl Iterator<Item = (Slot, Tensor<'a>)> + '_ {
        (0..tensor_count(self.config.n_layer)).filter_map(move |i| {
            let slot = Slot::at(i, self.config.n_layer)?;
            self.tensor(slot).ok().map(|t| (slot, t))
        })
    }

    /// The model's configuration.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// Heads and MLP width of block `layer` (`layer < n_layer`).
    pub fn layer(&self, layer: usize) -> LayerShape {
        let l = &self.layers[layer * LAYER_BYTES..(layer + 1) * LAYER_BYTES];
        LayerShape {
            n_head: u16::from_le_bytes([l[0], l[1]]) as usize,
            mlp: u16::from_le_bytes([l[2], l[3]]) as usize,
        }
    }

    /// Mean and standard deviation of observation component `i` (`i < state_dim`).
    pub fn state_norm(&self, i: usize) -> (f32, f32) {
        let s = self.config.state_dim;
        (f32_at(self.norm, i), f32_at(self.norm, s + i))
    }

    /// Offset and scale of action component `i` (`i < act_dim`): the model works on
    /// `(a − offset) / scale`, and its tanh output `y` means `offset + scale · y`.
    pub fn action_norm(&self, i: usize) -> (f32, f32) {
        let s = self.config.state_dim;
        let a = self.config.act_dim;
        (
            f32_at(self.norm, 2 * s + i),
            f32_at(self.norm, 2 * s + a + i),
        )
    }

    /// Size of the whole blob in bytes.
    pub fn blob_bytes(&self) -> usize {
        self.blob_bytes
    }

    /// Number of parameters (elements of every tensor, zeros of sparse tensors included).
    pub fn params(&self) -> usize {
        self.tensors().map(|(_, t)| t.rows() * t.cols()).sum()
    }

    /// The largest attention width (heads × head_dim) of any block.
    pub(crate) fn max_attention(&self) -> usize {
        (0..self.config.n_layer)
            .map(|l| self.layer(l).n_head * self.config.head_dim)
            .max()
            .unwrap_or(1)
    }

    /// The largest MLP width of any block.
    pub(crate) fn max_mlp(&self) -> usize {
        (0..self.config.n_layer)
            .map(|l| self.layer(l).mlp)
            .max()
            .unwrap_or(1)
    }
}

/// The shape `[rows, cols]` of `slot`'s tensor for `config`, with `layer(l)` giving block
/// `l`'s heads and MLP width: what the parser requires and the writer must produce.
pub fn shape_of(config: &Config, slot: Slot, layer: impl Fn(usize) -> LayerShape) -> [usize; 2] {
    let c = config;
    let (h, s, a) = (c.hidden, c.state_dim, c.act_dim);
    match slot {
        Slot::Global(g) => match g {
            Global::TimestepEmbedding => [c.max_ep_len, h],
            Global::ReturnWeight => [h, 1],
            Global::StateWeight => [h, s],
            Global::ActionWeight => [h, a],
            Global::PredictActionWeight => [a, h],
            Global::PredictActionBias => [1, a],
            Global::ReturnBias
            | Global::StateBias
            | Global::ActionBias
            | Global::EmbedLnWeight
            | Global::EmbedLnBias
            | Global::FinalLnWeight
            | Global::FinalLnBias => [1, h],
        },
        Slot::Layer(l, part) => {
            let shape = layer(l as usize);
            let att = shape.n_head * c.head_dim;
            match part {
                Part::AttnWeight => [3 * att, h],
                Part::AttnBias => [1, 3 * att],
                Part::AttnProjWeight => [h, att],
                Part::FcWeight => [shape.mlp, h],
                Part::FcBias => [1, shape.mlp],
                Part::MlpProjWeight => [h, shape.mlp],
                Part::Ln1Weight
                | Part::Ln1Bias
                | Part::AttnProjBias
                | Part::Ln2Weight
                | Part::Ln2Bias
                | Part::MlpProjBias => [1, h],
            }
        }
    }
}

/// The config block (all but the tensor count), every field checked against its rule.
fn read_config(r: &mut Reader<'_>) -> Result<Config, Error> {
    let state_dim = r.u16()? as usize;
    let act_dim = r.u16()? as usize;
    let context = r.u16()? as usize;
    let hidden = r.u16()? as usize;
    let n_layer = r.u16()? as usize;
    let head_dim = r.u16()? as usize;
    let max_ep_len = r.u32()? as usize;
    let activation = r.u8()?;
    let flags = r.u8()?;
    let return_horizon = r.u16()? as usize;
    let ln_eps = r.f32()?;
    let return_scale = r.f32()?;
    let within = |v: usize, max: usize, what| check((1..=max).contains(&v), what);
    within(state_dim, limits::STATE_DIM, "state_dim must be 1 to 1024")?;
    within(act_dim, limits::ACT_DIM, "act_dim must be 1 to 256")?;
    within(context, limits::CONTEXT, "context must be 1 to 1024")?;
    within(hidden, limits::HIDDEN, "hidden must be 1 to 4096")?;
    within(n_layer, limits::LAYERS, "n_layer must be 1 to 64")?;
    within(head_dim, hidden, "head_dim must be 1 to hidden")?;
    within(
        max_ep_len,
        limits::MAX_EP_LEN,
        "max_ep_len must be 1 to 2^20",
    )?;
    let activation =
        Activation::from_code(activation).ok_or(Error::BadConfig("unknown activation code"))?;
    check(flags & !1 == 0, "unknown flag bits")?;
    check(
        return_horizon <= max_ep_len,
        "the return horizon is longer than max_ep_len",
    )?;
    if !(ln_eps.is_finite() && ln_eps > 0.0) {
        return Err(Error::BadNumber("ln_eps must be positive and finite"));
    }
    // A scale below 1e-6 turns any return into a token past f32's range.
    if !(return_scale.is_finite() && return_scale >= 1e-6) {
        return Err(Error::BadNumber(
            "return_scale must be finite and at least 1e-6",
        ));
    }
    Ok(Config {
        state_dim,
        act_dim,
        context,
        hidden,
        n_layer,
        head_dim,
        max_ep_len,
        activation,
        action_tanh: flags & 1 == 1,
        ln_eps,
        return_scale,
        return_horizon,
    })
}

/// Each block's record: heads and MLP width within the config's bounds.
fn check_layers(layers: &[u8], c: &Config) -> Result<(), Error> {
    for l in layers.chunks_exact(LAYER_BYTES) {
        let n_head = u16::from_le_bytes([l[0], l[1]]) as usize;
        let mlp = u16::from_le_bytes([l[2], l[3]]) as usize;
        check(
            n_head >= 1 && n_head * c.head_dim <= c.hidden,
            "a block's heads times head_dim must be 1 to hidden",
        )?;
        check(
            (1..=limits::MLP_RATIO * c.hidden).contains(&mlp),
            "a block's MLP width must be 1 to 16 times hidden",
        )?;
    }
    Ok(())
}

/// The normalisation arrays: finite, with positive standard deviations and scales.
fn check_normalisation(norm: &[u8], c: &Config) -> Result<(), Error> {
    let (sd, ad) = (c.state_dim, c.act_dim);
    for i in 0..2 * (sd + ad) {
        let v = f32_at(norm, i);
        if !v.is_finite() {
            return Err(Error::BadNumber("a normalisation value is NaN or infinite"));
        }
        let is_std = (sd..2 * sd).contains(&i);
        let is_scale = i >= 2 * sd + ad;
        if (is_std || is_scale) && v <= 0.0 {
            return Err(Error::BadNumber(
                "state_std and action_scale must be positive",
            ));
        }
    }
    Ok(())
}
