//! The primitive layers, each with a backward pass (candle 0.11's fused LayerNorm has none:
//! ours is in `fused.rs`).

use candle_core::{DType, Module, Tensor};
use candle_nn::{Init, VarBuilder};

use crate::error::Result;

/// GPT-2's initialisation: normal with standard deviation 0.02.
pub(crate) const INIT_STD: f64 = 0.02;

fn normal(std: f64) -> Init {
    Init::Randn {
        mean: 0.0,
        stdev: std,
    }
}

/// LayerNorm over the last dimension (`weight`, `bias`; biased variance).
#[derive(Debug, Clone)]
pub struct LayerNorm {
    weight: Tensor,
    bias: Tensor,
    eps: f64,
}

impl LayerNorm {
    /// Loads or creates `{weight, bias}` of size `n` under `vb` (ones and zeros when new).
    pub fn new(n: usize, eps: f64, vb: VarBuilder<'_>) -> Result<Self> {
        let weight = vb.get_with_hints(n, "weight", Init::Const(1.0))?;
        let bias = vb.get_with_hints(n, "bias", Init::Const(0.0))?;
        Ok(LayerNorm { weight, bias, eps })
    }
}

impl Module for LayerNorm {
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        crate::fused::layer_norm(x, &self.weight, &self.bias, self.eps)
            .map_err(|e| candle_core::Error::Msg(e.to_string()))
    }
}

/// `torch.nn.Linear`: weight `[out, in]`, `y = x·Wᵀ + b`.
#[derive(Debug, Clone)]
pub struct Linear {
    weight: Tensor,
    bias: Tensor,
}

impl Linear {
    /// Loads or creates `{weight, bias}` under `vb`.
    pub fn new(in_dim: usize, out_dim: usize, vb: VarBuilder<'_>) -> Result<Self> {
        let weight = vb.get_with_hints((out_dim, in_dim), "weight", normal(INIT_STD))?;
        let bias = vb.get_with_hints(out_dim, "bias", Init::Const(0.0))?;
        Ok(Linear { weight, bias })
    }
}

impl Module for Linear {
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        affine_rows(x, &self.weight.t()?, &self.bias)
    }
}

/// `x·W + b` over the last dimension of `x` (any leading shape), as one 2-D product
/// ([`crate::matmul::affine`]). candle would compute the gradients of a broadcast matmul and
/// bias as a batched product and strided sums over the batch, which dominated training time;
/// this way each gradient is one plain matrix product.
fn affine_rows(x: &Tensor, w: &Tensor, b: &Tensor) -> candle_core::Result<Tensor> {
    let dims = x.dims();
    let (k, n) = w.dims2()?;
    let rows = x.elem_count() / k;
    let x2 = x.reshape((rows, k))?;
    let mut out = dims[..dims.len() - 1].to_vec();
    out.push(n);
    crate::matmul::affine(&x2, w, b)?.reshape(out)
}

/// GPT-2's `Conv1D`: weight `[in, out]`, `y = x·W + b`.
#[derive(Debug, Clone)]
pub struct Conv1D {
    weight: Tensor,
    bias: Tensor,
}

impl Conv1D {
    /// Loads or creates `{weight, bias}` under `vb`, initialised with standard deviation `std`.
    pub fn new(in_dim: usize, out_dim: usize, std: f64, vb: VarBuilder<'_>) -> Result<Self> {
        let weight = vb.get_with_hints((in_dim, out_dim), "weight", normal(std))?;
        let bias = vb.get_with_hints(out_dim, "bias", Init::Const(0.0))?;
        Ok(Conv1D { weight, bias })
    }
}

impl Module for Conv1D {
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        affine_rows(x, &self.weight, &self.bias)
    }
}

/// `torch.nn.Embedding`: a lookup of rows of `weight` `[n, dim]`.
#[derive(Debug, Clone)]
pub struct Embedding {
    weight: Tensor,
}

impl Embedding {
    /// Loads or creates `weight` under `vb`.
    pub fn new(n: usize, dim: usize, vb: VarBuilder<'_>) -> Result<Self> {
        let weight = vb.get_with_hints((n, dim), "weight", normal(INIT_STD))?;
        Ok(Embedding { weight })
    }

    /// Rows for `ids` (u32, any shape): shape `ids.shape() + [dim]`.
    pub fn forward(&self, ids: &Tensor) -> Result<Tensor> {
        let ids = ids.to_dtype(DType::U32)?;
        let mut dims = ids.dims().to_vec();
        let flat = ids.flatten_all()?;
        let rows = self.weight.index_select(&flat, 0)?;
        dims.push(self.weight.dim(1)?);
        Ok(rows.reshape(dims)?)
    }
}
