//! A block's MLP, and the block (attention, then MLP).

use super::attention::BlockAt;
use super::linear::{linear, Dest, Input, Weights};
use super::norm::{ln_params, RowSet};
use super::scratch::Scratch;
use crate::model::Model;
use crate::names::{Part, Slot};
use crate::Error;

impl Model<'_> {
    /// One GPT-2 block over `at.stack`'s contexts: keys and values for every row, the rest
    /// for the rows of `at.rows` (all of them, or each context's last row in the final block).
    pub(super) fn block(&self, at: BlockAt<'_, '_>, s: &mut Scratch<'_>) -> Result<(), Error> {
        let (layer, rows) = (at.layer, at.rows);
        self.attention(at, s)?;
        self.mlp(layer, rows, s)
    }

    /// `x += act(ln_2(x) · Wfc) · Wproj` for `rows`, a chunk of neurons at a time.
    pub(super) fn mlp(&self, layer: u16, rows: RowSet, s: &mut Scratch<'_>) -> Result<(), Error> {
        let c = self.config();
        let h = c.hidden;
        let t = |p: Part| self.tensor(Slot::Layer(layer, p));
        let (first, lda) = (rows.first * h, rows.step * h);
        let (ln_w, ln_b) = (t(Part::Ln2Weight)?, t(Part::Ln2Bias)?);
        let ln = ln_params(s.exec.kernel, &ln_w, &ln_b, s.exec.wbuf);
        s.exec
            .kernel
            .layer_norm_rows(s.x, Some(s.xn), rows, ln, c.ln_eps);
        let slot = |p: Part| Slot::Layer(layer, p);
        let fc_all = Weights::all(self, slot(Part::FcWeight), slot(Part::FcBias))?;
        let proj_all = Weights::all(self, slot(Part::MlpProjWeight), slot(Part::MlpProjBias))?;
        let mlp = self.layer(layer as usize).mlp;
        let chunk = self.max_mlp().min(2 * self.max_attention()).min(mlp);
        let mut n0 = 0;
        while n0 < mlp {
            let n1 = (n0 + chunk).min(mlp);
            let width = n1 - n0;
            let input = Input {
                a: &s.xn[first..],
                lda,
                m: rows.count,
                quantized: false,
            };
            let fc = Weights {
                outputs: (n0, n1),
                ..fc_all
            };
            linear(&mut s.exec, input, fc, Dest::set(s.kv, width));
            for v in s.kv[..rows.count * width].iter_mut() {
                *v = c.activation.apply(*v);
            }
            let proj = Weights {
                k0: n0,
                k_len: width,
                bias: proj_all.bias.filter(|_| n0 == 0),
                ..proj_all
            };
            let input = Input {
                a: s.kv,
                lda: width,
                m: rows.count,
                quantized: false,
            };
            linear(&mut s.exec, input, proj, Dest::add(&mut s.x[first..], lda));
            n0 = n1;
        }
        Ok(())
    }
}
