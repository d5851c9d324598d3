//! Checks shared by the x86 kernels' tests: each kernel against the scalar meaning of its
//! products, bit for bit, on random cases of every row count, every tail width and both
//! accumulate modes, and the quantizers against the portable one.

extern crate std;

use std::vec::Vec;

use super::{panel_model, panel_q8_model, q8_panel_index, PanelProduct, PanelQ8};

/// A xorshift32 stream.
pub(crate) fn xorshift(seed: u32) -> impl FnMut() -> u32 {
    let mut s = seed | 1;
    move || {
        s ^= s << 13;
        s ^= s >> 17;
        s ^= s << 5;
        s
    }
}

/// Values in −1..1 from a xorshift32 stream.
fn uniform(seed: u32) -> impl FnMut() -> f32 {
    let mut next = xorshift(seed);
    move || (next() as f32 / u32::MAX as f32) * 2.0 - 1.0
}

/// Output widths a `width`-lane panel must handle: one lane, a few, either side of a vector
/// boundary, one short and all.
fn tails(width: usize) -> [usize; 6] {
    [1, 7, width / 2, width / 2 + 1, width - 1, width]
}

/// `kernel` gives [`panel_model`]'s outputs for f32 panels of `width` lanes, and for pairs of
/// them (`nr` past `width`, the second panel a stride on) when `pairs`.
pub(crate) fn check_panels(
    width: usize,
    pairs: bool,
    what: &str,
    mut kernel: impl FnMut(&PanelProduct<'_>, &mut [f32], usize, bool),
) {
    let mut next = uniform(12345);
    let (m, lda, k_len) = (13, 50, 45);
    // The second panel starts a little past the end of the first, as a packed tensor's
    // next panel does when a product takes only some of its columns.
    let stride = k_len * width + 3 * width;
    let a: Vec<f32> = (0..m * lda).map(|_| next()).collect();
    let panel: Vec<f32> = (0..stride + k_len * width).map(|_| next()).collect();
    let bias: Vec<f32> = (0..2 * width).map(|_| next()).collect();
    let widths = tails(width).into_iter().chain(
        tails(width)
            .into_iter()
            .map(|t| t + width)
            .filter(|_| pairs),
    );
    for nr in widths {
        for rows in 1..=m {
            for accumulate in [false, true] {
                let (panel, bias) = if nr > width {
                    (&panel[..], &bias[..])
                } else {
                    (&panel[..k_len * width], &bias[..width])
                };
                let p = PanelProduct {
                    a: &a,
                    lda,
                    m: rows,
                    k_len,
                    panel,
                    bias,
                    nr,
                    stride,
                };
                let ldc = 2 * width + 8;
                let mut want = std::vec![0.5f32; rows * ldc];
                let mut got = want.clone();
                panel_model(&p, width, &mut want, ldc, accumulate);
                kernel(&p, &mut got, ldc, accumulate);
                assert_eq!(
                    got, want,
                    "{what}: nr {nr} rows {rows} accumulate {accumulate}"
                );
            }
        }
    }
}

/// `kernel` gives [`panel_q8_model`]'s outputs for int8 panels of `width` lanes whose codes
/// span −`max_code` ..= `max_code` (i8 where that is 128), with activations anywhere in
/// 0..=255.
pub(crate) fn check_int8_panels(
    width: usize,
    max_code: u32,
    what: &str,
    mut kernel: impl FnMut(&PanelQ8<'_>, &mut [f32], usize, bool),
) {
    let mut next = xorshift(777 + max_code);
    // Rows: every remainder of an 8-row tile after a full one, and two full ones.
    let (m, k_len) = (17, 96);
    let nb = k_len / 32;
    let span = 2 * max_code.min(127) + 1;
    let qa: Vec<i8> = (0..m * k_len).map(|_| next() as u8 as i8).collect();
    let da: Vec<f32> = (0..m * nb).map(|_| (next() % 1000) as f32 * 1e-4).collect();
    let panel: Vec<i8> = (0..k_len * width)
        .map(|_| ((next() % span) as i32 - max_code.min(127) as i32) as i8)
        .collect();
    let dw: Vec<f32> = (0..nb * width)
        .map(|_| (next() % 1000) as f32 * 1e-3)
        .collect();
    let wsum128: Vec<f32> = (0..nb * width)
        .map(|i| {
            let (b, j) = (i / width, i % width);
            let sum: i32 = (0..32)
                .map(|t| panel[q8_panel_index(width, b * 32 + t, j)] as i32)
                .sum();
            f32::from_bits((-128 * sum) as u32)
        })
        .collect();
    let bias: Vec<f32> = (0..width).map(|j| j as f32 * 0.01).collect();
    for nr in tails(width) {
        for rows in 1..=m {
            for accumulate in [false, true] {
                let p = PanelQ8 {
                    qa: &qa,
                    da: &da,
                    m: rows,
                    k_len,
                    panel: &panel,
                    dw: &dw,
                    wsum128: &wsum128,
                    bias: &bias,
                    nr,
                    max_code,
                };
                let ldc = width + 1;
                let mut want = std::vec![0.25f32; rows * ldc];
                let mut got = want.clone();
                panel_q8_model(&p, width, &mut want, ldc, accumulate);
                kernel(&p, &mut got, ldc, accumulate);
                assert_eq!(got, want, "{what}: max {max_code} nr {nr} rows {rows}");
            }
        }
    }
}

/// `quantize` gives [`super::portable::quantize_q8_biased`]'s codes and scales on random
/// blocks, a block of zeros, ties at half steps, a lone extreme value and a block too small
/// for its inverse, in runs of 1 to 9 blocks.
pub(crate) fn check_quantizer(what: &str, quantize: impl Fn(&[f32], &mut [i8], &mut [f32])) {
    // Lengths of 1 to 9 blocks: none, one or two runs of four blocks and their remainders.
    for blocks in 1..=9 {
        let mut next = uniform(99 + blocks as u32);
        let mut x: Vec<f32> = (0..32 * blocks).map(|_| next() * 3.0).collect();
        if blocks > 2 {
            x[32..64].fill(0.0);
            for (i, v) in x[64..96].iter_mut().enumerate() {
                *v = (i as f32 - 16.0) * 0.5;
            }
        }
        if blocks > 3 {
            x[100] = -1e6;
        }
        if blocks > 4 {
            // So small that 127 / its largest value overflows to infinity.
            for (i, v) in x[128..160].iter_mut().enumerate() {
                *v = (i as f32 - 16.0) * 6e-40;
            }
        }
        let (mut want, mut wd) = (std::vec![0i8; x.len()], std::vec![0.0f32; blocks]);
        super::portable::quantize_q8_biased(&x, &mut want, &mut wd);
        let (mut got, mut gd) = (std::vec![0i8; x.len()], std::vec![0.0f32; blocks]);
        quantize(&x, &mut got, &mut gd);
        assert_eq!((&got, &gd), (&want, &wd), "{what}: {blocks} blocks");
    }
}
