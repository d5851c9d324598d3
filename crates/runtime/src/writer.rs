//! Writing blobs (feature `alloc`): encode tensors, assemble, checksum, re-parse.

use alloc::vec;
use alloc::vec::Vec;

use crate::config::{Config, LayerShape};
use crate::crc32::crc32;
use crate::encoding::{layout, Encoding, Granularity, Values};
use crate::f16::f32_to_f16;
use crate::format::{version_for, Entry, CONFIG_BYTES, ENTRY_BYTES, HEADER_BYTES, MAGIC};
use crate::model::Model;
use crate::names::{tensor_count, NameBuf, Slot};
use crate::quant::{choose_params, pack, packed_len, quantize};
use crate::Error;
use crate::Scheme;

/// One tensor, encoded: what goes into the data section.
#[derive(Debug, Clone, PartialEq)]
pub struct EncodedTensor {
    /// Rows (`[out, in]` for linear weights; 1 for vectors).
    pub rows: usize,
    /// Columns.
    pub cols: usize,
    /// How the values are stored.
    pub encoding: Encoding,
    /// Stored values (all when dense, the non-zeros when sparse).
    pub stored: usize,
    /// The bytes: mask, scales, zero points, values.
    pub bytes: Vec<u8>,
}

/// Encodes `values` (row-major `rows × cols`) with `encoding`.
///
/// Sparse encodings store the positions of the values that are not exactly zero.
pub fn encode_tensor(
    values: &[f32],
    rows: usize,
    cols: usize,
    encoding: Encoding,
) -> Result<EncodedTensor, Error> {
    if values.len() != rows * cols {
        return Err(Error::Unencodable("values do not fill rows × cols"));
    }
    if values.iter().any(|v| !v.is_finite()) {
        return Err(Error::Unencodable("a value is NaN or infinite"));
    }
    let mut bytes = Vec::new();
    let (v_rows, v_cols, stored): (usize, usize, Vec<f32>) = if encoding.sparse {
        if let Values::Quant {
            granularity: Granularity::Channel,
            ..
        } = encoding.values
        {
            return Err(Error::Unencodable(
                "a sparse tensor cannot have per-channel scales",
            ));
        }
        let mut mask = vec![0u8; (rows * cols).div_ceil(8)];
        let mut nz = Vec::new();
        for (i, &v) in values.iter().enumerate() {
            if v != 0.0 {
                mask[i / 8] |= 1 << (i % 8);
                nz.push(v);
            }
        }
        bytes.extend_from_slice(&mask);
        (1, nz.len(), nz)
    } else {
        (rows, cols, values.to_vec())
    };
    match encoding.values {
        Values::F32 => stored
            .iter()
            .for_each(|v| bytes.extend_from_slice(&v.to_le_bytes())),
        Values::F16 => {
            for v in &stored {
                let h = f32_to_f16(*v);
                if h & 0x7c00 == 0x7c00 {
                    return Err(Error::Unencodable("a value exceeds the f16 range"));
                }
                bytes.extend_from_slice(&h.to_le_bytes());
            }
        }
        Values::Quant {
            bits,
            scheme,
            granularity,
        } => {
            let quant = Quant {
                bits,
                scheme,
                granularity,
            };
            encode_quant(&stored, [v_rows, v_cols], quant, &mut bytes)?
        }
    }
    let count = v_rows * v_cols;
    debug_assert_eq!(bytes.len(), layout(rows, cols, encoding, count).total());
    Ok(EncodedTensor {
        rows,
        cols,
        encoding,
        stored: count,
        bytes,
    })
}

/// A quantized encoding's parameters (what [`Values::Quant`] holds).
struct Quant {
    bits: u8,
    scheme: Scheme,
    granularity: Granularity,
}

/// `values` (`[rows, cols]`) as `quant`'s codes and scales, appended to `out`.
fn encode_quant(
    values: &[f32],
    [rows, cols]: [usize; 2],
    quant: Quant,
    out: &mut Vec<u8>,
) -> Result<(), Error> {
    let Quant {
        bits,
        scheme,
        granularity,
    } = quant;
    if granularity == Granularity::Group(0) {
        return Err(Error::Unencodable("group size is 0"));
    }
    // Groups as (row, first column, length), in storage order.
    let mut groups: Vec<(usize, usize, usize)> = Vec::new();
    match granularity {
        Granularity::Tensor => groups.push((0, 0, rows * cols)),
        Granularity::Channel => groups.extend((0..rows).map(|r| (r, 0, cols))),
        Granularity::Group(g) => {
            let g = g as usize;
            for r in 0..rows {
                for c0 in (0..cols).step_by(g) {
                    groups.push((r, c0, g.min(cols - c0)));
                }
            }
        }
    }
    let slice = |&(r, c0, len): &(usize, usize, usize)| &values[r * cols + c0..r * cols + c0 + len];
    let params = groups
        .iter()
        .map(|g| choose_params(slice(g), bits, scheme))
        .collect::<Result<Vec<_>, _>>()?;
    for p in &params {
        out.extend_from_slice(&p.scale.to_le_bytes());
    }
    if scheme == Scheme::Asymmetric {
        out.extend(params.iter().map(|p| p.zero));
    }
    let mut codes = vec![0u8; rows * cols];
    for (g, p) in groups.iter().zip(&params) {
        let (r, c0, len) = *g;
        for i in r * cols + c0..r * cols + c0 + len {
            codes[i] = quantize(values[i], *p, bits, scheme);
        }
    }
    let row_bytes = packed_len(cols, bits);
    let mut packed = vec![0u8; row_bytes];
    for r in 0..rows {
        pack(&codes[r * cols..(r + 1) * cols], bits, &mut packed);
        out.extend_from_slice(&packed);
    }
    Ok(())
}

/// Everything a blob holds besides the tensors.
#[derive(Debug, Clone, PartialEq)]
pub struct BlobSpec {
    /// The model configuration.
    pub config: Config,
    /// Heads and MLP width of each block.
    pub layers: Vec<LayerShape>,
    /// Observation mean (`state_dim`).
    pub state_mean: Vec<f32>,
    /// Observation standard deviation (`state_dim`, positive).
    pub state_std: Vec<f32>,
    /// Action offset (`act_dim`).
    pub action_offset: Vec<f32>,
    /// Action scale (`act_dim`, positive).
    pub action_scale: Vec<f32>,
}

fn narrow(v: usize, what: &'static str) -> Result<u16, Error> {
    u16::try_from(v).map_err(|_| Error::Unencodable(what))
}

/// The config block (see the format) for `c` and `n_tensors` tensors.
fn config_block(c: &Config, n_tensors: usize) -> Result<Vec<u8>, Error> {
    let mut p = Vec::with_capacity(CONFIG_BYTES);
    for (v, what) in [
        (c.state_dim, "state_dim"),
        (c.act_dim, "act_dim"),
        (c.context, "context"),
        (c.hidden, "hidden"),
        (c.n_layer, "n_layer"),
        (c.head_dim, "head_dim"),
    ] {
        p.extend_from_slice(&narrow(v, what)?.to_le_bytes());
    }
    let max_ep = u32::try_from(c.max_ep_len).map_err(|_| Error::Unencodable("max_ep_len"))?;
    p.extend_from_slice(&max_ep.to_le_bytes());
    p.push(c.activation.code());
    p.push(c.action_tanh as u8);
    p.extend_from_slice(&narrow(c.return_horizon, "return_horizon")?.to_le_bytes());
    p.extend_from_slice(&c.ln_eps.to_le_bytes());
    p.extend_from_slice(&c.return_scale.to_le_bytes());
    p.extend_from_slice(&(n_tensors as u32).to_le_bytes());
    debug_assert_eq!(p.len(), CONFIG_BYTES);
    Ok(p)
}

/// Assembles a blob from its spec and its tensors in table order (see [`Slot::at`]), and
/// parses it back before returning it, so a written blob always loads.
pub fn write_blob(spec: &BlobSpec, tensors: &[EncodedTensor]) -> Result<Vec<u8>, Error> {
    let c = &spec.config;
    if spec.layers.len() != c.n_layer {
        return Err(Error::Unencodable("one layer shape per block is needed"));
    }
    if spec.state_mean.len() != c.state_dim
        || spec.state_std.len() != c.state_dim
        || spec.action_offset.len() != c.act_dim
        || spec.action_scale.len() != c.act_dim
    {
        return Err(Error::Unencodable(
            "normalisation vectors have the wrong length",
        ));
    }
    if tensors.len() != tensor_count(c.n_layer) {
        return Err(Error::Unencodable("one tensor per table slot is needed"));
    }
    let mut p = config_block(c, tensors.len())?;
    for l in &spec.layers {
        p.extend_from_slice(&narrow(l.n_head, "n_head")?.to_le_bytes());
        p.extend_from_slice(&narrow(l.mlp, "mlp width")?.to_le_bytes());
    }
    for v in spec
        .state_mean
        .iter()
        .chain(&spec.state_std)
        .chain(&spec.action_offset)
        .chain(&spec.action_scale)
    {
        p.extend_from_slice(&v.to_le_bytes());
    }
    let table_at = p.len();
    p.resize(table_at + tensors.len() * ENTRY_BYTES, 0);
    let mut offset = 0usize;
    for (i, t) in tensors.iter().enumerate() {
        let slot = Slot::at(i, c.n_layer).ok_or(Error::Unencodable("too many tensors"))?;
        let to_u32 =
            |v: usize| u32::try_from(v).map_err(|_| Error::Unencodable("tensor too large"));
        let entry = Entry {
            name: NameBuf::padded(slot),
            encoding: t.encoding,
            rows: to_u32(t.rows)?,
            cols: to_u32(t.cols)?,
            stored: to_u32(t.stored)?,
            offset: to_u32(offset)?,
            length: to_u32(t.bytes.len())?,
        };
        entry.encode(&mut p[table_at + i * ENTRY_BYTES..table_at + (i + 1) * ENTRY_BYTES]);
        offset += t.bytes.len();
    }
    for t in tensors {
        p.extend_from_slice(&t.bytes);
    }
    let payload_len =
        u32::try_from(p.len()).map_err(|_| Error::Unencodable("blob exceeds 4 GiB"))?;
    let mut blob = Vec::with_capacity(HEADER_BYTES + p.len());
    blob.extend_from_slice(&MAGIC);
    blob.extend_from_slice(&version_for(c.return_horizon).to_le_bytes());
    blob.extend_from_slice(&payload_len.to_le_bytes());
    blob.extend_from_slice(&crc32(&p).to_le_bytes());
    blob.extend_from_slice(&p);
    Model::parse(&blob)?;
    Ok(blob)
}
