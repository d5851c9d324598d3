//! Matrix products on the calling thread: candle's own matmul asks gemm for as many threads
//! as the machine has cores on every call (candle 0.11 has no setting for it but the
//! `RAYON_NUM_THREADS` environment variable), and gemm's split run inside a training shard's
//! one-thread pool is about twice as slow as its serial path. This op is candle's CPU matmul
//! (the same gemm call, the same strides) with `Parallelism::None`, with its own backward.
//!
//! The crate's only `unsafe`: gemm takes raw pointers and strides. Every offset it can reach is
//! checked against the slices' lengths before the call.
#![allow(unsafe_code)]

use candle_core::{CpuStorage, CustomOp2, Layout, Shape, Tensor};

/// `a · b` over the last two dimensions (leading dimensions equal), f32, serial.
pub(crate) fn matmul(a: &Tensor, b: &Tensor) -> candle_core::Result<Tensor> {
    a.apply_op2(b, SerialMatmul)
}

struct SerialMatmul;

/// The batch step of an operand's layout (elements between consecutive matrices), as
/// candle's matmul reads it.
fn batch_step(l: &Layout, rows: usize, cols: usize) -> candle_core::Result<usize> {
    let stride = l.stride();
    let dims = l.dims();
    let rank = stride.len();
    Ok(match stride[..rank - 2] {
        [s1, s] if s1 == s * dims[1] => s,
        [_, s] if dims[0] == 1 => s,
        [s, _] if dims[1] == 1 => s,
        [s] => s,
        [] => rows * cols,
        _ => candle_core::bail!("serial matmul: a batch layout it does not read"),
    })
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
        let (a_step, b_step) = (batch_step(l1, m, k)?, batch_step(l2, k, n)?);
        let a = &a[l1.start_offset()..];
        let b = &b[l2.start_offset()..];
        let mut dst = vec![0.0f32; batch * m * n];
        let need_a = batch.saturating_sub(1) * a_step + extent(m, k, a_rs, a_cs);
        let need_b = batch.saturating_sub(1) * b_step + extent(k, n, b_rs, b_cs);
        if need_a > a.len() || need_b > b.len() {
            candle_core::bail!("serial matmul: a layout reaches past its storage");
        }
        for i in 0..batch {
            let (lhs, rhs) = (&a[i * a_step..], &b[i * b_step..]);
            let out = &mut dst[i * m * n..(i + 1) * m * n];
            // SAFETY: gemm reads `lhs` at offsets below extent(m, k, a_rs, a_cs) and `rhs`
            // below extent(k, n, b_rs, b_cs) (both checked above for every batch step) and
            // writes `out`'s m·n elements with row stride n, column stride 1.
            unsafe {
                gemm::gemm(
                    m,
                    n,
                    k,
                    out.as_mut_ptr(),
                    1,
                    n as isize,
                    false,
                    lhs.as_ptr(),
                    a_cs as isize,
                    a_rs as isize,
                    rhs.as_ptr(),
                    b_cs as isize,
                    b_rs as isize,
                    0.0,
                    1.0,
                    false,
                    false,
                    false,
                    gemm::Parallelism::None,
                )
            }
        }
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

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    fn t(data: &[f32], shape: &[usize]) -> Tensor {
        Tensor::from_slice(data, shape, &Device::Cpu).unwrap()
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
        let diff = |x: &Tensor, y: &Tensor| {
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
        };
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
        // A 2-D product too.
        let x = t(&a[..12], &[3, 4]);
        let y = t(&b[..8], &[4, 2]);
        assert!(diff(&matmul(&x, &y).unwrap(), &x.matmul(&y).unwrap()) < 1e-6);
    }
}
