//! The token embeddings of a context, and the action head.

use super::linear::{linear, Dest, Input, Weights};
use super::norm::ln_params;
use super::scratch::Scratch;
use crate::model::Model;
use crate::names::{Global, Slot};
use crate::Context;
use crate::Error;

impl Model<'_> {
    /// The embeddings of one context's tokens into rows `base ..` of `s.x`: returns, states
    /// and actions interleaved (stride 3 rows between timesteps), plus the timestep embedding.
    pub(super) fn embed(
        &self,
        ctx: &Context<'_>,
        base: usize,
        s: &mut Scratch<'_>,
    ) -> Result<(), Error> {
        let c = *self.config();
        let (h, sd, ad) = (c.hidden, c.state_dim, c.act_dim);
        let n = ctx.returns_to_go.len();
        let tokens = 3 * n - 1;
        let g = |g: Global| self.tensor(Slot::Global(g));
        for i in 0..n {
            for j in 0..sd {
                let (mean, std) = self.state_norm(j);
                s.xn[i * sd + j] = (ctx.states[i * sd + j] - mean) / std;
            }
        }
        // Token 3i is the return, 3i + 1 the state, 3i + 2 the action of step i.
        let project = |s: &mut Scratch<'_>, (w, b): (Global, Global), width, rows, token| {
            let input = Input {
                a: s.xn,
                lda: width,
                m: rows,
                quantized: false,
            };
            let dest = Dest::set(&mut s.x[(base + token) * h..], 3 * h);
            let weights = Weights::all(self, Slot::Global(w), Slot::Global(b))?;
            linear(&mut s.exec, input, weights, dest);
            Ok::<(), Error>(())
        };
        project(s, (Global::StateWeight, Global::StateBias), sd, n, 1)?;
        for i in 0..n {
            s.xn[i] = ctx.returns_to_go[i] / c.return_scale;
        }
        project(s, (Global::ReturnWeight, Global::ReturnBias), 1, n, 0)?;
        if n > 1 {
            for i in 0..n - 1 {
                for j in 0..ad {
                    let (offset, scale) = self.action_norm(j);
                    s.xn[i * ad + j] = (ctx.actions[i * ad + j] - offset) / scale;
                }
            }
            project(s, (Global::ActionWeight, Global::ActionBias), ad, n - 1, 2)?;
        }
        let mut temb = g(Global::TimestepEmbedding)?.decoder_with(s.exec.kernel);
        let x = &mut s.x[base * h..];
        for (i, &t) in ctx.timesteps.iter().enumerate() {
            let e = &mut s.q[..h];
            temb.decode(t as usize, 0, e);
            for r in 3 * i..(3 * i + 3).min(tokens) {
                for (x, e) in x[r * h..(r + 1) * h].iter_mut().zip(e.iter()) {
                    *x += e;
                }
            }
        }
        Ok(())
    }

    /// Final LayerNorm and the action head on each context's last state token.
    pub(super) fn head(
        &self,
        tokens: usize,
        b: usize,
        s: &mut Scratch<'_>,
        actions: &mut [f32],
    ) -> Result<(), Error> {
        let c = *self.config();
        let (h, ad) = (c.hidden, c.act_dim);
        let g = |g: Global| self.tensor(Slot::Global(g));
        let (w, bias) = (g(Global::FinalLnWeight)?, g(Global::FinalLnBias)?);
        let (wv, bv) = ln_params(s.exec.kernel, &w, &bias, s.exec.wbuf);
        for e in 0..b {
            let last = e * tokens + tokens - 1;
            let (src, dst) = (
                &s.x[last * h..(last + 1) * h],
                &mut s.xn[e * h..(e + 1) * h],
            );
            s.exec.kernel.layer_norm(src, wv, bv, c.ln_eps, dst);
        }
        let head = Weights::all(
            self,
            Slot::Global(Global::PredictActionWeight),
            Slot::Global(Global::PredictActionBias),
        )?;
        let input = Input {
            a: s.xn,
            lda: h,
            m: b,
            quantized: false,
        };
        linear(&mut s.exec, input, head, Dest::set(s.q, ad));
        for (i, out) in actions.iter_mut().enumerate() {
            let y = if c.action_tanh {
                libm::tanhf(s.q[i])
            } else {
                s.q[i]
            };
            let (offset, scale) = self.action_norm(i % ad);
            *out = offset + scale * y;
        }
        if actions.iter().any(|a| !a.is_finite()) {
            // Finite weights and inputs can still overflow f32 (a return token of 1e38, say):
            // never hand a NaN to a servo. Each action is its neutral value instead.
            for (i, out) in actions.iter_mut().enumerate() {
                *out = self.action_norm(i % ad).0;
            }
            return Err(Error::Overflow);
        }
        Ok(())
    }
}
