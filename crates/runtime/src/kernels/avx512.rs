//! AVX-512F kernels for x86-64: output channels along the vector lanes. The caller decodes
//! [`PANEL`] weight rows and lays them out as a panel `[k][PANEL]`; each input value is
//! broadcast and multiplied with a whole panel row, so no horizontal sums are needed and
//! every output is one fused multiply-add chain along the reduction, in order.
//!
//! `unsafe` here: calling `#[target_feature]` functions (sound because [`super::Kernel`]
//! hands out this kernel only after [`available`] said yes) and unaligned vector loads and
//! stores at offsets checked against the slices' lengths.
#![allow(unsafe_code)]

use core::arch::x86_64::{
    _mm512_add_ps, _mm512_fmadd_ps, _mm512_loadu_ps, _mm512_mask_storeu_ps, _mm512_maskz_loadu_ps,
    _mm512_set1_ps, _mm512_setzero_ps, _mm512_storeu_ps,
};

/// Output channels of a panel: two 16-lane vectors.
pub(crate) const PANEL: usize = 32;

/// Whether this CPU runs AVX-512F (and the AVX2 kernel's F16C and FMA, for the decoders).
pub(crate) fn available() -> bool {
    #[cfg(feature = "std")]
    {
        std::is_x86_feature_detected!("avx512f") && super::x86::available()
    }
    #[cfg(not(feature = "std"))]
    {
        cfg!(target_feature = "avx512f") && super::x86::available()
    }
}

/// One panel product: `c[i·ldc + j] (+)= bias[j] + Σₖ a[i·lda + k] · panel[k·PANEL + j]`
/// for `i < m`, `j < nr`, `k < k_len`.
#[derive(Debug)]
pub(crate) struct PanelProduct<'a> {
    pub a: &'a [f32],
    pub lda: usize,
    pub m: usize,
    pub k_len: usize,
    /// `k_len · PANEL` values, columns past `nr` zero.
    pub panel: &'a [f32],
    pub bias: &'a [f32; PANEL],
    pub nr: usize,
}

/// Runs `p` into `c` (row stride `ldc`), adding to it when `accumulate`.
pub(crate) fn panel(p: &PanelProduct<'_>, c: &mut [f32], ldc: usize, accumulate: bool) {
    assert!(p.panel.len() >= p.k_len * PANEL && p.nr <= PANEL);
    assert!(p.m == 0 || (p.m - 1) * p.lda + p.k_len <= p.a.len());
    assert!(p.m == 0 || (p.m - 1) * ldc + p.nr <= c.len());
    // SAFETY: AVX-512F was detected before this kernel was handed out; the ranges every
    // load and store touches were checked just above.
    unsafe { panel_avx512(p, c, ldc, accumulate) }
}

#[target_feature(enable = "avx512f")]
fn panel_avx512(p: &PanelProduct<'_>, c: &mut [f32], ldc: usize, accumulate: bool) {
    const MR: usize = 6;
    let mut i = 0;
    while i + MR <= p.m {
        micro::<MR>(p, i, c, ldc, accumulate);
        i += MR;
    }
    match p.m - i {
        5 => micro::<5>(p, i, c, ldc, accumulate),
        4 => micro::<4>(p, i, c, ldc, accumulate),
        3 => micro::<3>(p, i, c, ldc, accumulate),
        2 => micro::<2>(p, i, c, ldc, accumulate),
        1 => micro::<1>(p, i, c, ldc, accumulate),
        _ => {}
    }
}

/// Rows `i .. i + R` of `a` times the panel into `c`.
#[target_feature(enable = "avx512f")]
#[inline]
fn micro<const R: usize>(
    p: &PanelProduct<'_>,
    i: usize,
    c: &mut [f32],
    ldc: usize,
    accumulate: bool,
) {
    let mut acc = [[_mm512_setzero_ps(); 2]; R];
    let a = p.a.as_ptr();
    let w = p.panel.as_ptr();
    for k in 0..p.k_len {
        // SAFETY: k < k_len and the panel holds k_len · PANEL values (checked by `panel`).
        let (w0, w1) = unsafe {
            (
                _mm512_loadu_ps(w.add(k * PANEL)),
                _mm512_loadu_ps(w.add(k * PANEL + 16)),
            )
        };
        for (r, acc) in acc.iter_mut().enumerate() {
            // SAFETY: (i + r) · lda + k < (m − 1) · lda + k_len <= a.len() (checked).
            let x = _mm512_set1_ps(unsafe { *a.add((i + r) * p.lda + k) });
            acc[0] = _mm512_fmadd_ps(x, w0, acc[0]);
            acc[1] = _mm512_fmadd_ps(x, w1, acc[1]);
        }
    }
    let bias = [
        // SAFETY: `bias` holds PANEL = 32 values.
        unsafe { _mm512_loadu_ps(p.bias.as_ptr()) },
        unsafe { _mm512_loadu_ps(p.bias.as_ptr().add(16)) },
    ];
    for (r, acc) in acc.iter().enumerate() {
        let row = (i + r) * ldc;
        for half in 0..2 {
            let lanes = p.nr.saturating_sub(16 * half).min(16);
            if lanes == 0 {
                continue;
            }
            let mask: u16 = if lanes == 16 {
                u16::MAX
            } else {
                (1u16 << lanes) - 1
            };
            let at = row + 16 * half;
            let mut v = _mm512_add_ps(acc[half], bias[half]);
            // SAFETY: the lanes stored (masked to `lanes`) lie within row + nr <= c.len().
            unsafe {
                let dst = c.as_mut_ptr().add(at);
                if accumulate {
                    v = _mm512_add_ps(_mm512_maskz_loadu_ps(mask, dst), v);
                }
                if lanes == 16 {
                    _mm512_storeu_ps(dst, v);
                } else {
                    _mm512_mask_storeu_ps(dst, mask, v);
                }
            }
        }
    }
}

/// A throughput probe: `rounds` rounds of 24 independent 16-lane fused multiply-adds.
pub(crate) fn peak_probe(rounds: u64) -> f32 {
    // SAFETY: as for `panel`.
    unsafe { peak_probe_avx512(rounds) }
}

#[target_feature(enable = "avx512f")]
fn peak_probe_avx512(rounds: u64) -> f32 {
    let mut acc = [_mm512_set1_ps(1.0); 24];
    let (b, c) = (_mm512_set1_ps(0.999_999), _mm512_set1_ps(1e-7));
    for _ in 0..rounds {
        for a in acc.iter_mut() {
            *a = _mm512_fmadd_ps(*a, b, c);
        }
    }
    let mut s = _mm512_setzero_ps();
    for a in acc {
        s = _mm512_add_ps(s, a);
    }
    let mut lanes = [0.0f32; 16];
    // SAFETY: `lanes` holds 16 values.
    unsafe { _mm512_storeu_ps(lanes.as_mut_ptr(), s) };
    lanes.iter().sum()
}

/// The scalar meaning of [`panel`], for tests: each output one multiply-add chain in order
/// along the reduction (fused, as the kernel's), then the bias.
#[cfg(test)]
pub(crate) fn panel_model(p: &PanelProduct<'_>, c: &mut [f32], ldc: usize, accumulate: bool) {
    for i in 0..p.m {
        for j in 0..p.nr {
            let mut acc = 0.0f32;
            for k in 0..p.k_len {
                acc = libm::fmaf(p.a[i * p.lda + k], p.panel[k * PANEL + j], acc);
            }
            let v = acc + p.bias[j];
            let o = &mut c[i * ldc + j];
            *o = if accumulate { *o + v } else { v };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn panels_are_fused_chains_in_order() {
        let Some(_) = super::super::Kernel::avx512() else {
            std::eprintln!("skipped: this CPU has no AVX-512F");
            return;
        };
        let mut s = 12345u32;
        let mut next = || {
            s ^= s << 13;
            s ^= s >> 17;
            s ^= s << 5;
            (s as f32 / u32::MAX as f32) * 2.0 - 1.0
        };
        let (m, lda, k_len) = (13, 50, 45);
        let a: std::vec::Vec<f32> = (0..m * lda).map(|_| next()).collect();
        let panel: std::vec::Vec<f32> = (0..k_len * PANEL).map(|_| next()).collect();
        let bias: [f32; PANEL] = core::array::from_fn(|_| next());
        for nr in [1, 7, 16, 17, 31, 32] {
            for rows in 1..=m {
                for accumulate in [false, true] {
                    let p = PanelProduct {
                        a: &a,
                        lda,
                        m: rows,
                        k_len,
                        panel: &panel,
                        bias: &bias,
                        nr,
                    };
                    let ldc = 40;
                    let mut want = std::vec![0.5f32; rows * ldc];
                    let mut got = want.clone();
                    panel_model(&p, &mut want, ldc, accumulate);
                    super::panel(&p, &mut got, ldc, accumulate);
                    assert_eq!(got, want, "nr {nr} rows {rows}");
                }
            }
        }
    }
}
