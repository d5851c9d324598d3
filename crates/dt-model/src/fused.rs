//! Fused CPU ops with their own backward pass: LayerNorm, the attention's masked, scaled
//! softmax and ReLU.
//!
//! Built from basic candle ops (as they first were, candle 0.11's fused versions having no
//! backward), each was a dozen tensor passes forward and more backward, and the elementwise
//! work outweighed the matrix products in training. Here each is one pass forward and one
//! backward, over contiguous f32 rows.

use candle_core::{CpuStorage, CustomOp1, CustomOp2, CustomOp3, Layout, Shape, Tensor};

use crate::error::Result;

fn slice<'a>(s: &'a CpuStorage, l: &Layout, what: &str) -> candle_core::Result<&'a [f32]> {
    let CpuStorage::F32(v) = s else {
        candle_core::bail!("{what}: only f32 is supported");
    };
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&v[a..b]),
        None => candle_core::bail!("{what}: the input must be contiguous"),
    }
}

fn host(t: &Tensor) -> candle_core::Result<Vec<f32>> {
    t.flatten_all()?.to_vec1::<f32>()
}

/// `LayerNorm(x)·w + b` over the last dimension (biased variance).
struct LayerNormOp {
    eps: f32,
}

impl CustomOp3 for LayerNormOp {
    fn name(&self) -> &'static str {
        "tinydt-layer-norm"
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
        let x = slice(s1, l1, "layer norm")?;
        let w = slice(s2, l2, "layer norm weight")?;
        let b = slice(s3, l3, "layer norm bias")?;
        let h = w.len();
        let mut y = vec![0.0f32; x.len()];
        let stats = row_moments(x, h, self.eps);
        for ((xr, yr), &(mean, rstd)) in x.chunks_exact(h).zip(y.chunks_exact_mut(h)).zip(&stats) {
            for i in 0..h {
                yr[i] = (xr[i] - mean) * rstd * w[i] + b[i];
            }
        }
        Ok((CpuStorage::F32(y), l1.shape().clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _b: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (xv, wv, gv) = (host(x)?, host(w)?, host(grad)?);
        let h = wv.len();
        let mut dx = vec![0.0f32; xv.len()];
        let mut dw = vec![0.0f32; h];
        let mut db = vec![0.0f32; h];
        let mut gxhat = vec![0.0f32; h];
        let stats = row_moments(&xv, h, self.eps);
        for (((xr, gr), dxr), &(mean, rstd)) in xv
            .chunks_exact(h)
            .zip(gv.chunks_exact(h))
            .zip(dx.chunks_exact_mut(h))
            .zip(&stats)
        {
            let (mut m1, mut m2) = (0.0f32, 0.0f32);
            for i in 0..h {
                let xhat = (xr[i] - mean) * rstd;
                dw[i] += gr[i] * xhat;
                db[i] += gr[i];
                gxhat[i] = gr[i] * wv[i];
                m1 += gxhat[i];
                m2 += gxhat[i] * xhat;
            }
            let (m1, m2) = (m1 / h as f32, m2 / h as f32);
            for i in 0..h {
                let xhat = (xr[i] - mean) * rstd;
                dxr[i] = rstd * (gxhat[i] - m1 - xhat * m2);
            }
        }
        let dev = x.device();
        Ok((
            Some(Tensor::from_vec(dx, x.shape(), dev)?),
            Some(Tensor::from_vec(dw, h, dev)?),
            Some(Tensor::from_vec(db, h, dev)?),
        ))
    }
}

/// Mean and 1/√(var + eps) of each row of `x` (rows of `h` values), accumulated in f64.
///
/// Each row's two sums are sequential chains in index order; [`ROWS`] rows are summed side by
/// side, so that the chains overlap instead of waiting on each other's additions (the same
/// values as one row at a time, bit for bit).
fn row_moments(x: &[f32], h: usize, eps: f32) -> Vec<(f32, f32)> {
    let mut out = Vec::with_capacity(x.len() / h.max(1));
    if h == 0 {
        return out;
    }
    let mut groups = x.chunks_exact(ROWS * h);
    for group in &mut groups {
        out.extend(moments_of::<ROWS>(group, h, eps));
    }
    for row in groups.remainder().chunks_exact(h) {
        out.extend(moments_of::<1>(row, h, eps));
    }
    out
}

/// The moments of the `N` rows of `h` values in `rows`, their sums side by side.
// Index loops: the value index outside and the rows inside is the point of the function.
#[allow(clippy::needless_range_loop)]
fn moments_of<const N: usize>(rows: &[f32], h: usize, eps: f32) -> [(f32, f32); N] {
    let rows: [&[f32]; N] = core::array::from_fn(|r| &rows[r * h..(r + 1) * h]);
    let mut sum = [-0.0f64; N];
    for i in 0..h {
        for r in 0..N {
            sum[r] += rows[r][i] as f64;
        }
    }
    let mean = sum.map(|s| s / h as f64);
    let mut sq = [-0.0f64; N];
    for i in 0..h {
        for r in 0..N {
            let d = rows[r][i] as f64 - mean[r];
            sq[r] += d * d;
        }
    }
    core::array::from_fn(|r| {
        let var = sq[r] / h as f64;
        (mean[r] as f32, (1.0 / (var + eps as f64).sqrt()) as f32)
    })
}

/// Rows whose sums [`row_moments`] interleaves.
const ROWS: usize = 8;

/// LayerNorm over the last dimension of `x` with affine `w`, `b` (`[h]`).
pub fn layer_norm(x: &Tensor, w: &Tensor, b: &Tensor, eps: f64) -> Result<Tensor> {
    Ok(x.contiguous()?.apply_op3(
        &w.contiguous()?,
        &b.contiguous()?,
        LayerNormOp { eps: eps as f32 },
    )?)
}

/// `softmax(scale · scores)` over the last dimension where `allowed` (u8 `[b, 1, tq, tk]`,
/// shared by the heads) is 1; elsewhere the score is `f32::MIN`, finite, so a fully masked
/// row comes out uniform instead of NaN.
struct MaskedSoftmax {
    scale: f32,
}

fn mask_slice<'a>(s: &'a CpuStorage, l: &Layout) -> candle_core::Result<&'a [u8]> {
    let CpuStorage::U8(v) = s else {
        candle_core::bail!("attention mask: must be u8");
    };
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&v[a..b]),
        None => candle_core::bail!("attention mask: must be contiguous"),
    }
}

impl CustomOp2 for MaskedSoftmax {
    fn name(&self) -> &'static str {
        "tinydt-masked-softmax"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let x = slice(s1, l1, "attention scores")?;
        let allowed = mask_slice(s2, l2)?;
        let (b, nh, tq, t) = l1.shape().dims4()?;
        if l2.shape().dims4()? != (b, 1, tq, t) {
            candle_core::bail!("attention mask shape does not match the scores");
        }
        let mut y = vec![0.0f32; x.len()];
        let mut row = vec![0.0f32; t];
        for (r, (xr, yr)) in x.chunks_exact(t).zip(y.chunks_exact_mut(t)).enumerate() {
            let (bi, i) = (r / (nh * tq), r % tq);
            let m = &allowed[(bi * tq + i) * t..(bi * tq + i + 1) * t];
            let mut max = f32::MIN;
            for j in 0..t {
                row[j] = if m[j] != 0 {
                    xr[j] * self.scale
                } else {
                    f32::MIN
                };
                max = max.max(row[j]);
            }
            let mut sum = 0.0f32;
            for j in 0..t {
                yr[j] = (row[j] - max).exp();
                sum += yr[j];
            }
            for v in yr.iter_mut() {
                *v /= sum;
            }
        }
        Ok((CpuStorage::F32(y), l1.shape().clone()))
    }

    fn bwd(
        &self,
        scores: &Tensor,
        allowed: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let (_, nh, tq, t) = scores.dims4()?;
        let (yv, gv) = (host(res)?, host(grad)?);
        let mv: Vec<u8> = allowed.flatten_all()?.to_vec1()?;
        let mut dx = vec![0.0f32; yv.len()];
        for (r, ((yr, gr), dr)) in yv
            .chunks_exact(t)
            .zip(gv.chunks_exact(t))
            .zip(dx.chunks_exact_mut(t))
            .enumerate()
        {
            let (bi, i) = (r / (nh * tq), r % tq);
            let m = &mv[(bi * tq + i) * t..(bi * tq + i + 1) * t];
            let dot: f32 = yr.iter().zip(gr).map(|(y, g)| y * g).sum();
            for j in 0..t {
                // A masked score is a constant: no gradient reaches it.
                dr[j] = if m[j] != 0 {
                    self.scale * yr[j] * (gr[j] - dot)
                } else {
                    0.0
                };
            }
        }
        Ok((
            Some(Tensor::from_vec(dx, scores.shape(), scores.device())?),
            None,
        ))
    }
}

/// Attention weights from raw scores `q·kᵀ` `[b, heads, tq, tk]`, scaled by `scale`, masked
/// by `allowed` (u8 `[b, 1, tq, tk]`).
pub fn masked_softmax(scores: &Tensor, allowed: &Tensor, scale: f64) -> Result<Tensor> {
    Ok(scores.contiguous()?.apply_op2(
        &allowed.contiguous()?,
        MaskedSoftmax {
            scale: scale as f32,
        },
    )?)
}

/// `max(x, 0)`, candle's `relu` (the same expression), whose backward is one pass: candle's
/// builds a zero tensor, compares, converts the mask to f32 and multiplies.
struct Relu;

impl CustomOp1 for Relu {
    fn name(&self) -> &'static str {
        "tinydt-relu"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let x = slice(s, l, "relu")?;
        let y = x.iter().map(|v| v.max(0f32)).collect();
        Ok((CpuStorage::F32(y), l.shape().clone()))
    }

    fn bwd(&self, x: &Tensor, _res: &Tensor, grad: &Tensor) -> candle_core::Result<Option<Tensor>> {
        Ok(Some(x.apply_op2_no_bwd(&grad.contiguous()?, &ReluGrad)?))
    }
}

/// ReLU's gradient: `grad · [x ≥ 0]`, candle's rule and arithmetic (a product with 1 or 0),
/// bit for bit.
struct ReluGrad;

impl CustomOp2 for ReluGrad {
    fn name(&self) -> &'static str {
        "tinydt-relu-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (x, g) = (slice(s1, l1, "relu")?, slice(s2, l2, "relu gradient")?);
        if x.len() != g.len() {
            candle_core::bail!("relu gradient: {} values for {} inputs", g.len(), x.len());
        }
        let dx = x
            .iter()
            .zip(g)
            .map(|(x, g)| g * if *x >= 0.0 { 1.0 } else { 0.0 })
            .collect();
        Ok((CpuStorage::F32(dx), l1.shape().clone()))
    }
}

/// `max(x, 0)` elementwise, with a one-pass backward.
pub fn relu(x: &Tensor) -> Result<Tensor> {
    Ok(x.contiguous()?.apply_op1(Relu)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var, D};

    fn values(n: usize, k: f32) -> Vec<f32> {
        (0..n)
            .map(|i| ((i as f32 + k) * 0.731).sin() * 2.0)
            .collect()
    }

    /// The one-row moments this op had before [`row_moments`] interleaved rows.
    fn moments_one_row(row: &[f32], eps: f32) -> (f32, f32) {
        let n = row.len() as f64;
        let mean = row.iter().map(|v| *v as f64).sum::<f64>() / n;
        let var = row.iter().map(|v| (*v as f64 - mean).powi(2)).sum::<f64>() / n;
        (mean as f32, (1.0 / (var + eps as f64).sqrt()) as f32)
    }

    #[test]
    fn interleaved_row_moments_are_each_rows_own_bit_for_bit() {
        for (rows, h) in [
            (1, 128),
            (7, 128),
            (8, 128),
            (9, 5),
            (19, 64),
            (33, 3),
            (3, 1),
        ] {
            let mut x = values(rows * h, rows as f32);
            // Rows of wildly different scales, and one of negative zeros.
            for (i, v) in x.iter_mut().enumerate() {
                *v *= 10f32.powi((i / h % 7) as i32 - 3);
            }
            if rows > 2 {
                x[2 * h..3 * h].fill(-0.0);
            }
            let got = row_moments(&x, h, 1e-5);
            assert_eq!(got.len(), rows);
            for (r, (mean, rstd)) in got.into_iter().enumerate() {
                let (m, s) = moments_one_row(&x[r * h..(r + 1) * h], 1e-5);
                assert_eq!(
                    (mean.to_bits(), rstd.to_bits()),
                    (m.to_bits(), s.to_bits()),
                    "row {r} of {rows} × {h}"
                );
            }
        }
        assert!(row_moments(&[], 0, 1e-5).is_empty());
    }

    /// The same function from basic candle ops (what the model used before).
    fn ln_reference(x: &Tensor, w: &Tensor, b: &Tensor, eps: f64) -> Tensor {
        let mean = x.mean_keepdim(D::Minus1).unwrap();
        let c = x.broadcast_sub(&mean).unwrap();
        let var = c.sqr().unwrap().mean_keepdim(D::Minus1).unwrap();
        c.broadcast_div(&(var + eps).unwrap().sqrt().unwrap())
            .unwrap()
            .broadcast_mul(w)
            .unwrap()
            .broadcast_add(b)
            .unwrap()
    }

    fn close(a: &Tensor, b: &Tensor, tol: f32) {
        let a: Vec<f32> = a.flatten_all().unwrap().to_vec1().unwrap();
        let b: Vec<f32> = b.flatten_all().unwrap().to_vec1().unwrap();
        let worst = a
            .iter()
            .zip(&b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max);
        assert!(worst < tol, "largest difference {worst}");
    }

    #[test]
    fn layer_norm_and_its_gradients_match_the_basic_ops() {
        let dev = Device::Cpu;
        let x = Var::from_vec(values(3 * 5 * 8, 0.0), (3, 5, 8), &dev).unwrap();
        let w = Var::from_vec(values(8, 1.0), 8, &dev).unwrap();
        let b = Var::from_vec(values(8, 2.0), 8, &dev).unwrap();
        let g = Tensor::from_vec(values(3 * 5 * 8, 3.0), (3, 5, 8), &dev).unwrap();
        let fused = layer_norm(&x, &w, &b, 1e-5).unwrap();
        let plain = ln_reference(&x, &w, &b, 1e-5);
        close(&fused, &plain, 1e-5);
        let gf = (fused * &g).unwrap().sum_all().unwrap().backward().unwrap();
        let gp = (plain * &g).unwrap().sum_all().unwrap().backward().unwrap();
        for v in [&x, &w, &b] {
            close(gf.get(v).unwrap(), gp.get(v).unwrap(), 1e-4);
        }
    }

    #[test]
    fn masked_softmax_and_its_gradient_match_the_basic_ops() {
        let dev = Device::Cpu;
        let (b, nh, t) = (2, 2, 4);
        let x = Var::from_vec(values(b * nh * t * t, 0.0), (b, nh, t, t), &dev).unwrap();
        // Causal, and the second sequence's first token is padding (its row fully masked).
        let allowed: Vec<u8> = (0..b * t * t)
            .map(|k| {
                let (bi, i, j) = (k / (t * t), (k / t) % t, k % t);
                (j <= i && !(bi == 1 && j == 0)) as u8
            })
            .collect();
        let allowed = Tensor::from_vec(allowed, (b, 1, t, t), &dev).unwrap();
        let g = Tensor::from_vec(values(b * nh * t * t, 5.0), (b, nh, t, t), &dev).unwrap();
        let scale = 0.5;
        let fused = masked_softmax(&x, &allowed, scale).unwrap();
        let scaled = (x.as_tensor() * scale).unwrap();
        let floor = Tensor::new(f32::MIN, &dev)
            .unwrap()
            .broadcast_as(scaled.shape())
            .unwrap();
        let masked = allowed
            .broadcast_as(scaled.shape())
            .unwrap()
            .where_cond(&scaled, &floor)
            .unwrap();
        let plain = candle_nn::ops::softmax(&masked, D::Minus1).unwrap();
        close(&fused, &plain, 1e-6);
        let gf = (fused * &g).unwrap().sum_all().unwrap().backward().unwrap();
        let gp = (plain * &g).unwrap().sum_all().unwrap().backward().unwrap();
        close(gf.get(&x).unwrap(), gp.get(&x).unwrap(), 1e-5);
    }

    #[test]
    fn relu_and_its_gradient_are_candles_bit_for_bit() {
        let dev = Device::Cpu;
        // Both zeros, a NaN and both signs of gradient among ordinary values.
        let mut xs = values(4 * 6, 0.0);
        xs[..3].copy_from_slice(&[0.0, -0.0, f32::NAN]);
        let x = Var::from_vec(xs, (4, 6), &dev).unwrap();
        let g = Tensor::from_vec(values(4 * 6, 7.0), (4, 6), &dev).unwrap();
        let bits = |t: &Tensor| -> Vec<u32> {
            let v: Vec<f32> = t.flatten_all().unwrap().to_vec1().unwrap();
            v.into_iter().map(f32::to_bits).collect()
        };
        let ours = relu(&x).unwrap();
        let theirs = x.relu().unwrap();
        assert_eq!(bits(&ours), bits(&theirs));
        let go = (ours * &g).unwrap().sum_all().unwrap().backward().unwrap();
        let gt = (theirs * &g)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        assert_eq!(bits(go.get(&x).unwrap()), bits(gt.get(&x).unwrap()));
    }
}
