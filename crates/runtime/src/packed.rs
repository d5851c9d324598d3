//! Weight panels: the layout the x86 kernels multiply from, filled per product from the
//! blob's bytes (a microcontroller's way, and any host's without `alloc`), or once for the
//! whole model ([`PackedModel`], with `alloc`), so that a host decodes no weight per action.
//!
//! Both ways fill a panel with the same function, so a packed model's actions are bit for bit
//! those of the same plan decoding per product.

#[cfg(target_arch = "x86_64")]
use crate::kernels::q8_panel_index;
#[cfg(target_arch = "x86_64")]
use crate::kernels::Kernel;
#[cfg(target_arch = "x86_64")]
use crate::tensor::{RowDecoder, Tensor};

/// The part of a weight tensor a panel holds: rows `n .. n + nr`, columns `k0 .. k0 + k_len`.
#[cfg(target_arch = "x86_64")]
#[derive(Debug, Clone, Copy)]
pub(crate) struct Block {
    pub n: usize,
    pub nr: usize,
    pub k0: usize,
    pub k_len: usize,
}

/// Fills `panel` (`k_len · width` values, `[k][width]`) with `block` of `wd`'s tensor, zeros
/// past `nr`; `rows` holds 8 decoded rows.
#[cfg(target_arch = "x86_64")]
pub(crate) fn fill_f32_panel(
    wd: &mut RowDecoder<'_>,
    width: usize,
    block: Block,
    rows: &mut [f32],
    panel: &mut [f32],
) {
    let Block { n, nr, k0, k_len } = block;
    // Rows are decoded GROUP at a time into `rows`, then written into the panel k by k: GROUP
    // consecutive values per store instead of one.
    const GROUP: usize = 8;
    let rows = &mut rows[..GROUP * k_len];
    let panel = &mut panel[..width * k_len];
    let mut j0 = 0;
    while j0 < nr {
        let g = GROUP.min(nr - j0);
        for (j, row) in rows.chunks_exact_mut(k_len).take(g).enumerate() {
            wd.decode(n + j0 + j, k0, row);
        }
        if g == GROUP {
            let rs: [&[f32]; GROUP] = core::array::from_fn(|j| &rows[j * k_len..][..k_len]);
            for (k, dst) in panel.chunks_exact_mut(width).enumerate() {
                let d: &mut [f32; GROUP] =
                    (&mut dst[j0..j0 + GROUP]).try_into().expect("GROUP values");
                *d = core::array::from_fn(|j| rs[j][k]);
            }
        } else {
            for (k, dst) in panel.chunks_exact_mut(width).enumerate() {
                for (j, d) in dst[j0..j0 + g].iter_mut().enumerate() {
                    *d = rows[j * k_len + k];
                }
            }
        }
        j0 += g;
    }
    if nr < width {
        for dst in panel.chunks_exact_mut(width) {
            dst[nr..].fill(0.0);
        }
    }
}

/// Where an int8 panel goes: codes laid out by [`q8_panel_index`] in `panel`, the per-32
/// scales in `dw` and `−128 ·` the per-32 sums of codes in `wsum128` (both
/// `[k_len / 32][width]`; the sums as i32 bits in f32 slots); `row` and `row_scales` are one
/// row's buffers while it is filled.
#[cfg(target_arch = "x86_64")]
#[derive(Debug)]
pub(crate) struct Q8Panel<'p> {
    pub panel: &'p mut [i8],
    pub dw: &'p mut [f32],
    pub wsum128: &'p mut [f32],
    pub row: &'p mut [i8],
    pub row_scales: &'p mut [f32],
}

/// The int8 panel (`width` lanes) of `block` of `w` (`k_len` a multiple of 32,
/// [`Tensor::q8_eligible`]) into `out`; rows past `nr` zero.
#[cfg(target_arch = "x86_64")]
pub(crate) fn fill_q8_panel(
    (kernel, width): (Kernel, usize),
    w: &Tensor<'_>,
    block: Block,
    out: Q8Panel<'_>,
) {
    let Block { n, nr, k0, k_len } = block;
    let Q8Panel {
        panel,
        dw,
        wsum128,
        row,
        row_scales,
    } = out;
    let nb = k_len / 32;
    let (row, row_scales) = (&mut row[..k_len], &mut row_scales[..nb]);
    for j in 0..width {
        if j < nr {
            w.decode_i8(kernel, n + j, k0, row, row_scales);
        } else {
            row.fill(0);
            row_scales.fill(0.0);
        }
        for (k, v) in row.iter().enumerate() {
            panel[q8_panel_index(width, k, j)] = *v;
        }
        for b in 0..nb {
            let sum: i32 = row[32 * b..32 * b + 32].iter().map(|&v| v as i32).sum();
            wsum128[b * width + j] = f32::from_bits((-128 * sum) as u32);
            dw[b * width + j] = row_scales[b];
        }
    }
}

#[cfg(feature = "alloc")]
pub(crate) use owned::Pack;
#[cfg(feature = "alloc")]
#[cfg(all(feature = "alloc", target_arch = "x86_64"))]
pub(crate) use owned::{PackedTensor, Q8Panels};

#[cfg(feature = "alloc")]
mod owned {
    // Only x86-64's kernels multiply from panels; elsewhere a pack stays empty.
    #![cfg_attr(not(target_arch = "x86_64"), allow(dead_code, unused_mut))]
    #[cfg(target_arch = "x86_64")]
    use alloc::vec;
    use alloc::vec::Vec;

    use crate::model::Model;
    use crate::names::{tensor_count, Global, Part, Slot};
    use crate::plan::Plan;
    use crate::Error;

    /// `len` zeroed values whose first one starts a 64-byte cache line, so that a kernel's
    /// vector loads of a panel row (64 or 128 bytes at multiples of 64) never straddle two
    /// lines: an over-allocated vector and the offset of its first aligned value.
    #[derive(Debug)]
    pub(crate) struct Lines<T> {
        buf: Vec<T>,
        start: usize,
        len: usize,
    }

    impl<T: Copy + Default> Lines<T> {
        pub(crate) fn zeroed(len: usize) -> Lines<T> {
            let size = core::mem::size_of::<T>();
            let per_line = 64 / size;
            let buf = alloc::vec![T::default(); len + per_line];
            // The address is a multiple of the value's size (its alignment), so the distance
            // to the next line is a whole number of values.
            let start = (64 - buf.as_ptr() as usize % 64) % 64 / size;
            Lines { buf, start, len }
        }
    }

    impl<T> core::ops::Deref for Lines<T> {
        type Target = [T];
        fn deref(&self) -> &[T] {
            &self.buf[self.start..self.start + self.len]
        }
    }

    impl<T> core::ops::DerefMut for Lines<T> {
        fn deref_mut(&mut self) -> &mut [T] {
            &mut self.buf[self.start..self.start + self.len]
        }
    }

    /// One weight tensor laid out for its kernel: panel `p` holds output rows
    /// `p · width .. (p + 1) · width` over every column (rows past the tensor's end zero),
    /// `width` the kernel's panel width.
    #[derive(Debug)]
    pub(crate) enum PackedTensor {
        /// f32 panels, `[cols][width]` each.
        F32 { cols: usize, panels: Lines<f32> },
        /// int8 panels (`[cols / 32][8][width][4]` codes each) with their per-32 scales and
        /// code sums (`[cols / 32][width]` each).
        Q8 {
            cols: usize,
            panels: Lines<i8>,
            dw: Lines<f32>,
            wsum128: Lines<f32>,
        },
        /// A vector's values, decoded (a linear layer's bias).
        Values(Vec<f32>),
    }

    /// A tensor's int8 panels, as [`PackedTensor::q8_panels`] gives them.
    #[derive(Debug, Clone, Copy)]
    pub(crate) struct Q8Panels<'p> {
        /// Columns of the tensor.
        pub(crate) cols: usize,
        /// `[cols / 32][8][width][4]` codes per panel.
        pub(crate) panels: &'p [i8],
        /// Per-32 scales, `[cols / 32][width]` per panel.
        pub(crate) dw: &'p [f32],
        /// Per-32 code sums × 128, laid out as `dw`.
        pub(crate) wsum128: &'p [f32],
    }

    impl PackedTensor {
        /// Its f32 panels (`[cols][width]` each) and the tensor's columns, if it is packed so.
        pub(crate) fn f32_panels(&self) -> Option<(usize, &[f32])> {
            match self {
                PackedTensor::F32 { cols, panels } => Some((*cols, panels)),
                _ => None,
            }
        }

        /// Its int8 panels with their scales and sums, if it is packed so.
        pub(crate) fn q8_panels(&self) -> Option<Q8Panels<'_>> {
            match self {
                PackedTensor::Q8 {
                    cols,
                    panels,
                    dw,
                    wsum128,
                } => Some(Q8Panels {
                    cols: *cols,
                    panels,
                    dw,
                    wsum128,
                }),
                _ => None,
            }
        }

        /// A vector's decoded values, if it is one.
        pub(crate) fn values(&self) -> Option<&[f32]> {
            match self {
                PackedTensor::Values(v) => Some(v),
                _ => None,
            }
        }

        /// Bytes it holds.
        fn bytes(&self) -> usize {
            match self {
                PackedTensor::F32 { panels, .. } => 4 * panels.len(),
                PackedTensor::Q8 {
                    panels,
                    dw,
                    wsum128,
                    ..
                } => panels.len() + 4 * (dw.len() + wsum128.len()),
                PackedTensor::Values(v) => 4 * v.len(),
            }
        }
    }

    /// Every linear weight of a model packed for one plan, by table position.
    #[derive(Debug)]
    pub(crate) struct Pack {
        n_layer: usize,
        tensors: Vec<Option<PackedTensor>>,
    }

    /// The weights the forward pass multiplies (`[out, in]` matrices; the timestep
    /// embedding is a lookup and the LayerNorms are decoded per pass), each with its bias.
    fn linear_slots(n_layer: usize) -> impl Iterator<Item = (Slot, Slot)> {
        let globals = [
            (Global::ReturnWeight, Global::ReturnBias),
            (Global::StateWeight, Global::StateBias),
            (Global::ActionWeight, Global::ActionBias),
            (Global::PredictActionWeight, Global::PredictActionBias),
        ]
        .map(|(w, b)| (Slot::Global(w), Slot::Global(b)));
        let parts = [
            (Part::AttnWeight, Part::AttnBias),
            (Part::AttnProjWeight, Part::AttnProjBias),
            (Part::FcWeight, Part::FcBias),
            (Part::MlpProjWeight, Part::MlpProjBias),
        ];
        globals
            .into_iter()
            .chain((0..n_layer as u16).flat_map(move |l| {
                parts
                    .into_iter()
                    .map(move |(w, b)| (Slot::Layer(l, w), Slot::Layer(l, b)))
            }))
    }

    impl Pack {
        /// Packs `model`'s weights for `plan` (nothing on a kernel without panels).
        pub(crate) fn new(model: &Model<'_>, plan: &Plan) -> Result<Pack, Error> {
            let n_layer = model.config().n_layer;
            let mut tensors: Vec<Option<PackedTensor>> =
                (0..tensor_count(n_layer)).map(|_| None).collect();
            #[cfg(target_arch = "x86_64")]
            if plan.kernel.panel_width().is_some() {
                for (slot, b) in linear_slots(n_layer) {
                    let w = model.tensor(slot)?;
                    tensors[slot.index(n_layer)] = Some(pack_tensor(plan, &w));
                    let bias = model.tensor(b)?;
                    let mut values = vec![0.0f32; bias.cols()];
                    bias.decoder_with(plan.kernel).decode(0, 0, &mut values);
                    tensors[b.index(n_layer)] = Some(PackedTensor::Values(values));
                }
            }
            #[cfg(not(target_arch = "x86_64"))]
            let _ = (plan, linear_slots);
            Ok(Pack { n_layer, tensors })
        }

        /// The packed form of the tensor in `slot`, if it has one.
        pub(crate) fn get(&self, slot: Slot) -> Option<&PackedTensor> {
            self.tensors.get(slot.index(self.n_layer))?.as_ref()
        }

        pub(crate) fn bytes(&self) -> usize {
            self.tensors.iter().flatten().map(PackedTensor::bytes).sum()
        }
    }

    /// `w` in panels for `plan`: int8 panels in the int8 mode when its codes allow them,
    /// f32 panels otherwise.
    #[cfg(target_arch = "x86_64")]
    fn pack_tensor(plan: &Plan, w: &crate::tensor::Tensor<'_>) -> PackedTensor {
        use super::{fill_f32_panel, fill_q8_panel, Block, Q8Panel};
        let (rows, cols) = (w.rows(), w.cols());
        let kernel = plan.kernel;
        let width = kernel.panel_width().unwrap_or(1);
        let count = rows.div_ceil(width);
        if plan.int8 && w.int8_panels_with(kernel, 0, cols) {
            let nb = cols / 32;
            let mut panels = Lines::zeroed(count * cols * width);
            let mut dw = Lines::zeroed(count * nb * width);
            let mut wsum128 = Lines::zeroed(count * nb * width);
            let (mut row, mut row_scales) = (vec![0i8; cols], vec![0.0f32; nb]);
            for p in 0..count {
                let n = p * width;
                let sums = &mut wsum128[p * nb * width..][..nb * width];
                let block = Block {
                    n,
                    nr: width.min(rows - n),
                    k0: 0,
                    k_len: cols,
                };
                let out = Q8Panel {
                    panel: &mut panels[p * cols * width..][..cols * width],
                    dw: &mut dw[p * nb * width..][..nb * width],
                    wsum128: sums,
                    row: &mut row,
                    row_scales: &mut row_scales,
                };
                fill_q8_panel((kernel, width), w, block, out);
            }
            return PackedTensor::Q8 {
                cols,
                panels,
                dw,
                wsum128,
            };
        }
        let mut panels = Lines::zeroed(count * cols * width);
        let mut rows_buf = vec![0.0f32; 8 * cols];
        let mut wd = w.decoder_with(kernel);
        for (p, panel) in panels.chunks_exact_mut(cols * width).enumerate() {
            let n = p * width;
            let block = Block {
                n,
                nr: width.min(rows - n),
                k0: 0,
                k_len: cols,
            };
            fill_f32_panel(&mut wd, width, block, &mut rows_buf, panel);
        }
        PackedTensor::F32 { cols, panels }
    }
}

#[cfg(all(test, feature = "alloc"))]
mod tests {
    use super::owned::Lines;

    #[test]
    fn lines_start_on_a_cache_line_and_hold_their_length_of_zeros() {
        for len in [0usize, 1, 15, 16, 17, 1000, 4096] {
            let f: Lines<f32> = Lines::zeroed(len);
            assert_eq!(f.len(), len);
            assert!(f.iter().all(|v| *v == 0.0));
            assert_eq!(f.as_ptr() as usize % 64, 0, "f32, {len}");
            let mut b: Lines<i8> = Lines::zeroed(len + 3);
            assert_eq!(b.len(), len + 3);
            assert_eq!(b.as_ptr() as usize % 64, 0, "i8, {len}");
            b.fill(5);
            assert!(b.iter().all(|v| *v == 5));
        }
    }
}
