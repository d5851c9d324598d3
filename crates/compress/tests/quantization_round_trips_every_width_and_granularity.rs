//! For every width 1–8, both schemes and every granularity, what a blob stores decodes to
//! exactly the per-group quantize→dequantize of `dt_runtime::quant` (packing round-trips),
//! and the error stays within the width's bound: for 2–8 bits half a quantization step (plus
//! the f16 rounding of the scale) symmetric, one step asymmetric (its zero point is a whole
//! code, so that 0 stays exact, which can move the ends of the range by half a step); for 1
//! bit, sign times the group's mean magnitude. (Plus the f16 scale's absolute resolution.) A tensor stored sparse keeps its zeros exact.

use dt_compress::{to_blob, ExportOptions, Targets};
use dt_model::{Checkpoint, DtConfig, Normalization};
use dt_runtime::quant::{choose_params, dequantize, quantize};
use dt_runtime::{Encoding, Granularity, Model, Scheme, Slot};

fn checkpoint() -> Checkpoint {
    let cfg = DtConfig {
        context: 2,
        hidden: 16,
        n_layer: 1,
        n_head: 2,
        mlp: 40,
        max_ep_len: 30,
        ..DtConfig::quick()
    };
    let mut ck = Checkpoint::init(&cfg, Normalization::identity(17, 8), 5).unwrap();
    for (i, p) in ck.weights.values_mut().enumerate() {
        for (j, v) in p.data.iter_mut().enumerate() {
            // Magnitudes spread over three decades, some exact zeros.
            let s = ((i * 7 + j * 13) % 17) as f32 / 4.0;
            *v = if j % 11 == 3 {
                0.0
            } else {
                *v * 10f32.powf(s - 2.0)
            };
        }
    }
    ck
}

/// Every tensor of a blob, decoded, in the runtime layout.
fn decoded(blob: &[u8]) -> Vec<(Slot, usize, usize, Vec<f32>)> {
    decoded_with_storage(blob)
        .into_iter()
        .map(|(s, r, c, v, _)| (s, r, c, v))
        .collect()
}

/// As [`decoded`], with whether each tensor is stored sparse.
fn decoded_with_storage(blob: &[u8]) -> Vec<(Slot, usize, usize, Vec<f32>, bool)> {
    let m = Model::parse(blob).unwrap();
    m.tensors()
        .map(|(slot, t)| {
            let mut v = vec![0.0; t.rows() * t.cols()];
            t.decode_into(&mut v).unwrap();
            (slot, t.rows(), t.cols(), v, t.encoding().sparse)
        })
        .collect()
}

fn groups(rows: usize, cols: usize, g: Granularity) -> Vec<Vec<usize>> {
    match g {
        Granularity::Tensor => vec![(0..rows * cols).collect()],
        Granularity::Channel => (0..rows)
            .map(|r| (r * cols..(r + 1) * cols).collect())
            .collect(),
        Granularity::Group(n) => {
            let n = n as usize;
            (0..rows)
                .flat_map(|r| {
                    (0..cols)
                        .step_by(n)
                        .map(move |c0| (r * cols + c0..r * cols + (c0 + n).min(cols)).collect())
                })
                .collect()
        }
    }
}

fn check_bound(w: &[f32], d: &[f32], bits: u8, scheme: Scheme, what: &str) {
    let p = choose_params(w, bits, scheme).unwrap();
    let s = dt_runtime::f16::f16_to_f32(p.scale);
    if bits == 1 && scheme == Scheme::Symmetric {
        for (&x, &y) in w.iter().zip(d) {
            assert_eq!(y.abs(), s, "{what}: 1 bit is ±scale");
            assert!(
                x == 0.0 || (x > 0.0) == (y > 0.0),
                "{what}: the sign is kept"
            );
        }
        let mean = w.iter().map(|x| x.abs() as f64).sum::<f64>() / w.len() as f64;
        assert!(
            (s as f64 - mean).abs() <= mean * 1e-3 + 1e-7,
            "{what}: scale {s} vs mean |w| {mean}"
        );
        return;
    }
    let steps = if scheme == Scheme::Symmetric {
        0.5
    } else {
        1.0
    };
    for (&x, &y) in w.iter().zip(d) {
        // The f16 scale also has an absolute resolution (2⁻²⁴ below 2⁻¹⁴), times the codes.
        let f16_floor = 2f32.powi(-24) * dt_runtime::quant::max_code(bits) as f32;
        let bound = steps * s + x.abs() * 1e-3 + f16_floor + 1e-7;
        assert!((x - y).abs() <= bound, "{what}: {x} → {y}, bound {bound}");
    }
}

#[test]
fn dense_tensors_decode_to_the_reference_quantization_and_stay_in_bounds() {
    let ck = checkpoint();
    let reference = decoded(&to_blob(&ck, &ExportOptions::fp32()).unwrap());
    let mut checked = 0;
    for encoding in Encoding::every_quantized(&[32, 5]) {
        let bits = encoding.bits();
        let (scheme, granularity) = encoding.quantization().expect("quantized");
        let opts = ExportOptions {
            bits: Some(bits),
            scheme,
            granularity,
            targets: Targets {
                linear: true,
                embedding: true,
                vectors: false,
            },
            float16: false,
            sparse: false,
        };
        let got = decoded(&to_blob(&ck, &opts).unwrap());
        for ((slot, rows, cols, w), (_, _, _, d)) in reference.iter().zip(&got) {
            if !matches!(
                opts.encoding(*slot).values,
                dt_runtime::Values::Quant { .. }
            ) {
                assert_eq!(w, d, "{slot}: float tensors are stored exactly");
                continue;
            }
            for idx in groups(*rows, *cols, granularity) {
                let wg: Vec<f32> = idx.iter().map(|&i| w[i]).collect();
                let dg: Vec<f32> = idx.iter().map(|&i| d[i]).collect();
                let p = choose_params(&wg, bits, scheme).unwrap();
                let want: Vec<f32> = wg
                    .iter()
                    .map(|&x| dequantize(quantize(x, p, bits, scheme), p, bits, scheme))
                    .collect();
                let what = format!("{slot} {bits} bits {scheme:?} {granularity:?}");
                assert_eq!(
                    dg.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                    want.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                    "{what}: decoded values are the reference's, bit for bit"
                );
                check_bound(&wg, &dg, bits, scheme, &what);
                checked += 1;
            }
        }
    }
    assert!(checked > 1000, "{checked} groups checked");
}

#[test]
fn sparse_tensors_keep_zeros_exact() {
    let ck = checkpoint();
    let reference = decoded(&to_blob(&ck, &ExportOptions::fp32()).unwrap());
    let mut sparse_seen = 0;
    for bits in 1..=8u8 {
        let opts = ExportOptions {
            sparse: true,
            ..ExportOptions::quantized(bits, Granularity::Group(32))
        };
        let got = decoded_with_storage(&to_blob(&ck, &opts).unwrap());
        for ((slot, _, _, w), (_, _, _, d, sparse)) in reference.iter().zip(&got) {
            if !sparse {
                continue;
            }
            sparse_seen += 1;
            for (x, y) in w.iter().zip(d) {
                if *x == 0.0 {
                    assert_eq!(*y, 0.0, "{slot} {bits} bits: a zero stays zero");
                }
            }
        }
    }
    assert!(sparse_seen > 0, "some tensors were stored sparse");
}
