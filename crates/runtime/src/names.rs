//! The tensors a blob holds, in the order its table lists them, named as Hugging Face
//! transformers' `DecisionTransformerModel` names them.

use core::fmt;

/// Tensors outside the transformer blocks, in table order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[allow(missing_docs)]
pub enum Global {
    TimestepEmbedding,
    ReturnWeight,
    ReturnBias,
    StateWeight,
    StateBias,
    ActionWeight,
    ActionBias,
    EmbedLnWeight,
    EmbedLnBias,
    FinalLnWeight,
    FinalLnBias,
    PredictActionWeight,
    PredictActionBias,
}

/// Tensors of one transformer block, in table order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[allow(missing_docs)]
pub enum Part {
    Ln1Weight,
    Ln1Bias,
    AttnWeight,
    AttnBias,
    AttnProjWeight,
    AttnProjBias,
    Ln2Weight,
    Ln2Bias,
    FcWeight,
    FcBias,
    MlpProjWeight,
    MlpProjBias,
}

/// One tensor of the model: a global one or a part of block `layer`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Slot {
    /// A tensor outside the blocks.
    Global(Global),
    /// A tensor of block `.0` (0-based).
    Layer(u16, Part),
}

/// Globals before the blocks.
pub(crate) const HEAD: [Global; 9] = [
    Global::TimestepEmbedding,
    Global::ReturnWeight,
    Global::ReturnBias,
    Global::StateWeight,
    Global::StateBias,
    Global::ActionWeight,
    Global::ActionBias,
    Global::EmbedLnWeight,
    Global::EmbedLnBias,
];
/// Globals after the blocks.
pub(crate) const TAIL: [Global; 4] = [
    Global::FinalLnWeight,
    Global::FinalLnBias,
    Global::PredictActionWeight,
    Global::PredictActionBias,
];
/// Parts of a block, in table order.
pub(crate) const PARTS: [Part; 12] = [
    Part::Ln1Weight,
    Part::Ln1Bias,
    Part::AttnWeight,
    Part::AttnBias,
    Part::AttnProjWeight,
    Part::AttnProjBias,
    Part::Ln2Weight,
    Part::Ln2Bias,
    Part::FcWeight,
    Part::FcBias,
    Part::MlpProjWeight,
    Part::MlpProjBias,
];

/// Number of table entries for `n_layer` blocks.
pub const fn tensor_count(n_layer: usize) -> usize {
    HEAD.len() + PARTS.len() * n_layer + TAIL.len()
}

impl Slot {
    /// The slot at table position `index` for a model of `n_layer` blocks.
    pub fn at(index: usize, n_layer: usize) -> Option<Slot> {
        let blocks = PARTS.len() * n_layer;
        if index < HEAD.len() {
            Some(Slot::Global(HEAD[index]))
        } else if index < HEAD.len() + blocks {
            let i = index - HEAD.len();
            Some(Slot::Layer(
                (i / PARTS.len()) as u16,
                PARTS[i % PARTS.len()],
            ))
        } else {
            TAIL.get(index - HEAD.len() - blocks)
                .map(|g| Slot::Global(*g))
        }
    }

    /// Table position of this slot for a model of `n_layer` blocks.
    pub fn index(self, n_layer: usize) -> usize {
        match self {
            Slot::Global(g) => match HEAD.iter().position(|h| *h == g) {
                Some(i) => i,
                None => {
                    let t = TAIL.iter().position(|h| *h == g).unwrap_or(0);
                    HEAD.len() + PARTS.len() * n_layer + t
                }
            },
            Slot::Layer(layer, part) => {
                let p = PARTS.iter().position(|q| *q == part).unwrap_or(0);
                HEAD.len() + PARTS.len() * layer as usize + p
            }
        }
    }

    /// True for the matrices of linear layers (stored `[out, in]`), false for vectors and the
    /// timestep embedding.
    pub fn is_linear_weight(self) -> bool {
        matches!(
            self,
            Slot::Global(
                Global::ReturnWeight
                    | Global::StateWeight
                    | Global::ActionWeight
                    | Global::PredictActionWeight
            ) | Slot::Layer(
                _,
                Part::AttnWeight | Part::AttnProjWeight | Part::FcWeight | Part::MlpProjWeight
            )
        )
    }

    /// Writes the Hugging Face name into `f`.
    fn write_name(self, f: &mut dyn fmt::Write) -> fmt::Result {
        match self {
            Slot::Global(g) => f.write_str(match g {
                Global::TimestepEmbedding => "embed_timestep.weight",
                Global::ReturnWeight => "embed_return.weight",
                Global::ReturnBias => "embed_return.bias",
                Global::StateWeight => "embed_state.weight",
                Global::StateBias => "embed_state.bias",
                Global::ActionWeight => "embed_action.weight",
                Global::ActionBias => "embed_action.bias",
                Global::EmbedLnWeight => "embed_ln.weight",
                Global::EmbedLnBias => "embed_ln.bias",
                Global::FinalLnWeight => "encoder.ln_f.weight",
                Global::FinalLnBias => "encoder.ln_f.bias",
                Global::PredictActionWeight => "predict_action.0.weight",
                Global::PredictActionBias => "predict_action.0.bias",
            }),
            Slot::Layer(layer, part) => {
                let suffix = match part {
                    Part::Ln1Weight => "ln_1.weight",
                    Part::Ln1Bias => "ln_1.bias",
                    Part::AttnWeight => "attn.c_attn.weight",
                    Part::AttnBias => "attn.c_attn.bias",
                    Part::AttnProjWeight => "attn.c_proj.weight",
                    Part::AttnProjBias => "attn.c_proj.bias",
                    Part::Ln2Weight => "ln_2.weight",
                    Part::Ln2Bias => "ln_2.bias",
                    Part::FcWeight => "mlp.c_fc.weight",
                    Part::FcBias => "mlp.c_fc.bias",
                    Part::MlpProjWeight => "mlp.c_proj.weight",
                    Part::MlpProjBias => "mlp.c_proj.bias",
                };
                write!(f, "encoder.h.{layer}.{suffix}")
            }
        }
    }

    /// Whether `name` (as stored in a table entry) is this slot's name.
    pub fn matches(self, name: &[u8]) -> bool {
        let mut buf = NameBuf::default();
        self.write_name(&mut buf).is_ok() && buf.as_bytes() == name
    }
}

impl fmt::Display for Slot {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.write_name(f)
    }
}

/// Longest name a table entry holds, in bytes.
pub const NAME_BYTES: usize = 48;

/// A fixed buffer a name is formatted into without allocating.
#[derive(Debug)]
pub(crate) struct NameBuf {
    bytes: [u8; NAME_BYTES],
    len: usize,
}

impl Default for NameBuf {
    fn default() -> Self {
        NameBuf {
            bytes: [0; NAME_BYTES],
            len: 0,
        }
    }
}

impl NameBuf {
    pub(crate) fn as_bytes(&self) -> &[u8] {
        &self.bytes[..self.len]
    }

    /// The name of `slot`, zero-padded to [`NAME_BYTES`].
    #[cfg(feature = "alloc")]
    pub(crate) fn padded(slot: Slot) -> [u8; NAME_BYTES] {
        let mut buf = NameBuf::default();
        // Names are at most 37 bytes for 16-bit layer indices, so formatting cannot overflow.
        let _ = slot.write_name(&mut buf);
        buf.bytes
    }
}

impl fmt::Write for NameBuf {
    fn write_str(&mut self, s: &str) -> fmt::Result {
        let end = self.len + s.len();
        if end > NAME_BYTES {
            return Err(fmt::Error);
        }
        self.bytes[self.len..end].copy_from_slice(s.as_bytes());
        self.len = end;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn index_and_at_are_inverse() {
        for n_layer in 1..4 {
            for i in 0..tensor_count(n_layer) {
                let slot = Slot::at(i, n_layer).unwrap();
                assert_eq!(slot.index(n_layer), i);
            }
            assert_eq!(Slot::at(tensor_count(n_layer), n_layer), None);
        }
    }

    #[test]
    fn names_are_hugging_face_names() {
        let slot = Slot::Layer(2, Part::FcWeight);
        assert!(slot.matches(b"encoder.h.2.mlp.c_fc.weight"));
        assert!(!slot.matches(b"encoder.h.2.mlp.c_fc.bias"));
        assert!(Slot::Global(Global::PredictActionBias).matches(b"predict_action.0.bias"));
    }
}
