//! Matrix products on the calling thread: candle's own matmul asks gemm for as many threads
//! as the machine has cores on every call (candle 0.11 has no setting for it but the
//! `RAYON_NUM_THREADS` environment variable), and gemm's split run inside a training shard's
//! one-thread pool is about twice as slow as its serial path. This op is candle's CPU matmul
//! (the same gemm call, the same strides) with `Parallelism::None`, with its own backward.
//!
//! The crate's only `unsafe`: gemm takes raw pointers and strides. Every offset it can reach is
//! checked against the slices' lengths before the call.
#![allow(unsafe_code)]

use candle_core::{CpuStorage, CustomOp2, CustomOp3, Layout, Shape, Tensor};

/// `a · b` over the last two dimensions (leading dimensions equal), f32, serial.
pub(crate) fn matmul(a: &Tensor, b: &Tensor) -> candle_core::Result<Tensor> {
    a.apply_op2(b, SerialMatmul)
}

/// `x · w + b` for `x` of shape (rows, k), `w` (k, n) and `b` (n), f32, serial: one gemm over
/// rows that start as `b`, with its own backward. It replaces `[x | 1] · [w; b]`, whose two
/// concatenations copied every input row and, in the backward pass, every gradient row.
pub(crate) fn affine(x: &Tensor, w: &Tensor, b: &Tensor) -> candle_core::Result<Tensor> {
    x.apply_op3(w, b, SerialAffine)
}

struct SerialAffine;

struct SerialMatmul;

/// Where each matrix of an operand starts, in elements from the layout's start offset, in
/// batch order (the leading dimensions row-major): each leading dimension steps by its own
/// stride, so an operand may be a strided view into a wider tensor (one head's queries
/// inside the fused q, k, v projection, say).
fn batch_offsets(l: &Layout) -> Vec<usize> {
    let (dims, stride) = (l.dims(), l.stride());
    let lead = dims.len().saturating_sub(2);
    let count: usize = dims[..lead].iter().product();
    (0..count)
        .map(|i| {
            let mut rest = i;
            let mut at = 0;
            for d in (0..lead).rev() {
                at += (rest % dims[d]) * stride[d];
                rest /= dims[d];
            }
            at
        })
        .collect()
}

/// One operand of [`gemm_rows`]: where its first element is, and its row and column strides.
#[derive(Clone, Copy)]
struct Operand {
    at: *const f32,
    rs: usize,
    cs: usize,
}

/// The product's shape: `m × k` times `k × n`.
#[derive(Clone, Copy)]
struct Dims {
    m: usize,
    n: usize,
    k: usize,
}

/// gemm's serial product into a row-major `m × n` block at `dst` (row stride n): `dst = lhs ·
/// rhs`, or `dst += lhs · rhs` with `read_dst`.
///
/// # Safety
/// `lhs` must be readable at every offset below `extent(m, k, rs, cs)` and `rhs` below
/// `extent(k, n, rs, cs)`; `dst` writable for `m · n` values, and initialised if `read_dst`.
/// Without `read_dst` gemm never reads `dst` (gemm-common sets alpha to zero and its kernels
/// then store without loading; with k = 0 it stores zeros).
unsafe fn gemm_rows(dst: *mut f32, read_dst: bool, dims: Dims, lhs: Operand, rhs: Operand) {
    let Dims { m, n, k } = dims;
    // SAFETY: the caller's contract above is gemm's.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst,
            1,
            n as isize,
            read_dst,
            lhs.at,
            lhs.cs as isize,
            lhs.rs as isize,
            rhs.at,
            rhs.cs as isize,
            rhs.rs as isize,
            if read_dst { 1.0 } else { 0.0 },
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        )
    }
}

/// The largest element offset a `rows × cols` matrix with strides `(rs, cs)` reaches, plus 1.
fn extent(rows: usize, cols: usize, rs: usize, cs: usize) -> usize {
    if rows == 0 || cols == 0 {
        0
    } else {
        (rows - 1) * rs + (cols - 1) * cs + 1
    }
}

impl CustomOp2 for SerialMatmul {
    fn name(&self) -> &'static str {
        "serial-matmul"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (CpuStorage::F32(a), CpuStorage::F32(b)) = (s1, s2) else {
            candle_core::bail!("serial matmul: f32 only");
        };
        let (da, db) = (l1.dims(), l2.dims());
        let rank = da.len();
        if rank < 2 || db.len() != rank || da[..rank - 2] != db[..rank - 2] {
            candle_core::bail!("serial matmul: shapes {da:?} and {db:?} do not multiply");
        }
        let (m, k, n) = (da[rank - 2], da[rank - 1], db[rank - 1]);
        if db[rank - 2] != k {
            candle_core::bail!("serial matmul: shapes {da:?} and {db:?} do not multiply");
        }
        let batch: usize = da[..rank - 2].iter().product();
        let (sa, sb) = (l1.stride(), l2.stride());
        let (a_rs, a_cs) = (sa[rank - 2], sa[rank - 1]);
        let (b_rs, b_cs) = (sb[rank - 2], sb[rank - 1]);
        let (a_at, b_at) = (batch_offsets(l1), batch_offsets(l2));
        let a = &a[l1.start_offset()..];
        let b = &b[l2.start_offset()..];
        // Not zeroed: gemm writes every element (below). Zeroing it first was 2% of a step.
        let total = batch * m * n;
        let mut dst: Vec<f32> = Vec::with_capacity(total);
        let last = |at: &[usize]| at.iter().copied().max().unwrap_or(0);
        let need_a = last(&a_at) + extent(m, k, a_rs, a_cs);
        let need_b = last(&b_at) + extent(k, n, b_rs, b_cs);
        if need_a > a.len() || need_b > b.len() {
            candle_core::bail!("serial matmul: a layout reaches past its storage");
        }
        for i in 0..batch {
            let (lhs, rhs) = (&a[a_at[i]..], &b[b_at[i]..]);
            // SAFETY: gemm reads `lhs` at offsets below extent(m, k, a_rs, a_cs) and `rhs`
            // below extent(k, n, b_rs, b_cs) (both checked above for every batch offset) and
            // writes the m·n elements of batch i with row stride n, column stride 1, all
            // inside `dst`'s capacity of batch·m·n, never reading them (no `read_dst`).
            unsafe {
                gemm_rows(
                    dst.as_mut_ptr().add(i * m * n),
                    false,
                    Dims { m, n, k },
                    Operand {
                        at: lhs.as_ptr(),
                        rs: a_rs,
                        cs: a_cs,
                    },
                    Operand {
                        at: rhs.as_ptr(),
                        rs: b_rs,
                        cs: b_cs,
                    },
                )
            }
        }
        // SAFETY: the loop above wrote all `total` elements.
        unsafe { dst.set_len(total) };
        let mut shape = da[..rank - 2].to_vec();
        shape.extend([m, n]);
        Ok((CpuStorage::F32(dst), Shape::from(shape)))
    }

    fn bwd(
        &self,
        a: &Tensor,
        b: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let ga = matmul(grad, &b.t()?)?;
        let gb = matmul(&a.t()?, grad)?;
        Ok((Some(ga), Some(gb)))
    }
}

impl CustomOp3 for SerialAffine {
    fn name(&self) -> &'static str {
        "serial-affine"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (CpuStorage::F32(x), CpuStorage::F32(w), CpuStorage::F32(b)) = (s1, s2, s3) else {
            candle_core::bail!("serial affine: f32 only");
        };
        let (dx, dw, db) = (l1.dims(), l2.dims(), l3.dims());
        let [m, k] = *dx else {
            candle_core::bail!("serial affine: the input must be 2-D, not {dx:?}");
        };
        let (&[wk, n], &[bn]) = (dw, db) else {
            candle_core::bail!(
                "serial affine: weights {dw:?} and bias {db:?} are not (k, n) and (n)"
            );
        };
        if wk != k || bn != n {
            candle_core::bail!("serial affine: {dx:?} · {dw:?} + {db:?} do not fit");
        }
        let (x_rs, x_cs) = (l1.stride()[0], l1.stride()[1]);
        let (w_rs, w_cs) = (l2.stride()[0], l2.stride()[1]);
        let b_s = l3.stride()[0];
        let x = &x[l1.start_offset()..];
        let w = &w[l2.start_offset()..];
        let b = &b[l3.start_offset()..];
        if extent(m, k, x_rs, x_cs) > x.len()
            || extent(k, n, w_rs, w_cs) > w.len()
            || extent(1, n, 0, b_s) > b.len()
        {
            candle_core::bail!("serial affine: a layout reaches past its storage");
        }
        let bias: Vec<f32> = (0..n).map(|j| b[j * b_s]).collect();
        let mut dst = Vec::with_capacity(m * n);
        for _ in 0..m {
            dst.extend_from_slice(&bias);
        }
        // SAFETY: gemm reads `x` below extent(m, k, x_rs, x_cs) and `w` below
        // extent(k, n, w_rs, w_cs) (both checked above), and reads and writes `dst`'s m·n
        // elements (initialised above) with row stride n, column stride 1.
        unsafe {
            gemm_rows(
                dst.as_mut_ptr(),
                true,
                Dims { m, n, k },
                Operand {
                    at: x.as_ptr(),
                    rs: x_rs,
                    cs: x_cs,
                },
                Operand {
                    at: w.as_ptr(),
                    rs: w_rs,
                    cs: w_cs,
                },
            )
        }
        Ok((CpuStorage::F32(dst), Shape::from((m, n))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _b: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let gx = matmul(grad, &w.t()?)?;
        let gw = matmul(&x.t()?, grad)?;
        // The bias gradient is the column sums, as one product with a row of ones: candle's
        // sum over the first dimension walks the gradient with strides.
        let rows = grad.dim(0)?;
        let ones = Tensor::ones((1, rows), grad.dtype(), grad.device())?;
        let gb = matmul(&ones, grad)?.squeeze(0)?;
        Ok((Some(gx), Some(gw), Some(gb)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    fn t(data: &[f32], shape: &[usize]) -> Tensor {
        Tensor::from_slice(data, shape, &Device::Cpu).unwrap()
    }

    /// The largest absolute difference of two tensors of one shape.
    fn diff(x: &Tensor, y: &Tensor) -> f32 {
        (x - y)
            .unwrap()
            .abs()
            .unwrap()
            .flatten_all()
            .unwrap()
            .max(0)
            .unwrap()
            .to_scalar::<f32>()
            .unwrap()
    }

    #[test]
    fn products_and_gradients_are_candles() {
        let a: Vec<f32> = (0..2 * 3 * 5 * 4)
            .map(|i| ((i * 37) % 11) as f32 / 7.0 - 0.6)
            .collect();
        let b: Vec<f32> = (0..2 * 3 * 4 * 6)
            .map(|i| ((i * 13) % 17) as f32 / 9.0 - 0.8)
            .collect();
        let (va, vb) = (
            Var::from_tensor(&t(&a, &[2, 3, 5, 4])).unwrap(),
            Var::from_tensor(&t(&b, &[2, 3, 4, 6])).unwrap(),
        );
        let ours = matmul(va.as_tensor(), vb.as_tensor()).unwrap();
        let theirs = va.as_tensor().matmul(vb.as_tensor()).unwrap();
        assert!(diff(&ours, &theirs) < 1e-6);
        // Transposed (strided) operands, as attention passes kᵀ.
        let bt = vb
            .as_tensor()
            .transpose(2, 3)
            .unwrap()
            .contiguous()
            .unwrap();
        let ours_t = matmul(va.as_tensor(), &bt.t().unwrap()).unwrap();
        assert!(diff(&ours_t, &theirs) < 1e-6);
        let w = t(
            &(0..2 * 3 * 5 * 6)
                .map(|i| (i % 7) as f32)
                .collect::<Vec<_>>(),
            &[2, 3, 5, 6],
        );
        let g1 = (ours * &w).unwrap().sum_all().unwrap().backward().unwrap();
        let g2 = (theirs * &w)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        for v in [&va, &vb] {
            assert!(diff(g1.get(v).unwrap(), g2.get(v).unwrap()) < 1e-5);
        }
        // Operands that are strided views with their own batch strides, as attention's heads
        // inside the fused projection: `[2, 3, 5, 4]` and `[2, 3, 4, 6]` cut from wider
        // tensors (two parts interleaved on a middle axis, heads on the next), against the
        // product of dense copies, and candle's.
        let wide_a: Vec<f32> = (0..2 * 5 * 2 * 3 * 4)
            .map(|i| (i % 13) as f32 / 5.0 - 1.0)
            .collect();
        let wide_b: Vec<f32> = (0..2 * 6 * 2 * 3 * 4)
            .map(|i| (i % 11) as f32 / 4.0 - 1.2)
            .collect();
        // Part `part` of `[b, rows, 2, heads, cols]`, heads before rows: `[b, heads, rows, cols]`.
        let heads_of = |wide: &[f32], dims: &[usize], part: usize| {
            t(wide, dims)
                .narrow(2, part, 1)
                .and_then(|v| v.squeeze(2))
                .and_then(|v| v.transpose(1, 2))
                .unwrap()
        };
        let view_a = heads_of(&wide_a, &[2, 5, 2, 3, 4], 1);
        let view_b = heads_of(&wide_b, &[2, 6, 2, 3, 4], 0).t().unwrap();
        assert!(!view_a.is_contiguous() && !view_b.is_contiguous());
        // The copies keep the views' orientation (`b` as the transpose of a row-major
        // matrix, as attention's kᵀ): gemm picks its path by which stride is 1.
        let ca = view_a.contiguous().unwrap();
        let cb = view_b.t().unwrap().contiguous().unwrap().t().unwrap();
        let got = matmul(&view_a, &view_b).unwrap();
        assert_eq!(got.dims(), &[2, 3, 5, 6]);
        assert_eq!(
            got.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
            matmul(&ca, &cb)
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap(),
            "a strided view multiplies as its contiguous copy, bit for bit"
        );
        assert!(diff(&got, &ca.matmul(&cb).unwrap()) < 1e-6);
        // A 2-D product too.
        let x = t(&a[..12], &[3, 4]);
        let y = t(&b[..8], &[4, 2]);
        assert!(diff(&matmul(&x, &y).unwrap(), &x.matmul(&y).unwrap()) < 1e-6);
    }

    /// `affine` is `x · w + b`, values and gradients, for plain and transposed weights.
    #[test]
    fn affine_products_and_gradients_are_candles() {
        let (m, k, n) = (7, 5, 6);
        let xs: Vec<f32> = (0..m * k)
            .map(|i| ((i * 37) % 11) as f32 / 7.0 - 0.6)
            .collect();
        let ws: Vec<f32> = (0..k * n)
            .map(|i| ((i * 13) % 17) as f32 / 9.0 - 0.8)
            .collect();
        let bs: Vec<f32> = (0..n).map(|i| i as f32 * 0.3 - 0.7).collect();
        let x = Var::from_tensor(&t(&xs, &[m, k])).unwrap();
        let w = Var::from_tensor(&t(&ws, &[k, n])).unwrap();
        let wt = Var::from_tensor(&t(&ws, &[n, k])).unwrap();
        let b = Var::from_tensor(&t(&bs, &[n])).unwrap();
        let weights = t(
            &(0..m * n).map(|i| (i % 5) as f32 - 2.0).collect::<Vec<_>>(),
            &[m, n],
        );
        for transposed in [false, true] {
            let wv = if transposed {
                wt.as_tensor().t().unwrap()
            } else {
                w.as_tensor().clone()
            };
            let ours = affine(x.as_tensor(), &wv, b.as_tensor()).unwrap();
            let theirs = x
                .as_tensor()
                .matmul(&wv)
                .unwrap()
                .broadcast_add(b.as_tensor())
                .unwrap();
            assert!(diff(&ours, &theirs) < 1e-6, "transposed {transposed}");
            let g1 = (ours * &weights)
                .unwrap()
                .sum_all()
                .unwrap()
                .backward()
                .unwrap();
            let g2 = (theirs * &weights)
                .unwrap()
                .sum_all()
                .unwrap()
                .backward()
                .unwrap();
            let wvar = if transposed { &wt } else { &w };
            for v in [&x, wvar, &b] {
                assert!(diff(g1.get(v).unwrap(), g2.get(v).unwrap()) < 1e-5);
            }
        }
        // Shapes that do not fit are an error, not a panic.
        let bad = t(&bs[..4], &[4]);
        assert!(affine(x.as_tensor(), w.as_tensor(), &bad).is_err());
    }

    /// The output is not zeroed before gemm runs: with an empty inner dimension every element
    /// must still come out 0, however often the allocator hands back the same (dirty) memory.
    #[test]
    fn an_empty_inner_dimension_gives_zeros() {
        for _ in 0..8 {
            let dirty = t(&[f32::NAN; 64], &[8, 8]);
            drop(dirty);
            let x = Tensor::zeros((4, 0), candle_core::DType::F32, &Device::Cpu).unwrap();
            let y = Tensor::zeros((0, 16), candle_core::DType::F32, &Device::Cpu).unwrap();
            let got: Vec<f32> = matmul(&x, &y)
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1()
                .unwrap();
            assert_eq!(got, vec![0.0; 64]);
        }
    }
}
