//! A tiny model stored with a mix of every kind of encoding: the golden file and the fuzz seed.

use super::*;
use dt_runtime::{Global, Part};
use dt_runtime::{Granularity, Scheme, Values};

pub fn mixed_weights() -> Weights {
    let config = tiny_config();
    let mut w = random_weights(
        config,
        vec![
            LayerShape { n_head: 2, mlp: 24 },
            LayerShape { n_head: 1, mlp: 9 },
        ],
        42,
    );
    // Zero a third of the action embedding so its sparse encoding has something to skip.
    let i = Slot::Global(Global::ActionWeight).index(config.n_layer);
    for (j, v) in w.tensors[i].2.iter_mut().enumerate() {
        if j % 3 == 0 {
            *v = 0.0;
        }
    }
    w
}

pub fn mixed_encoding(slot: Slot) -> Encoding {
    match slot {
        Slot::Global(Global::TimestepEmbedding) => {
            Encoding::quant(4, Scheme::Symmetric, Granularity::Group(8))
        }
        Slot::Global(Global::StateWeight) => Encoding::F16,
        Slot::Global(Global::ActionWeight) => Encoding {
            values: Values::Quant {
                bits: 8,
                scheme: Scheme::Asymmetric,
                granularity: Granularity::Tensor,
            },
            sparse: true,
        },
        Slot::Layer(0, Part::AttnWeight | Part::FcWeight) => {
            Encoding::quant(4, Scheme::Symmetric, Granularity::Group(8))
        }
        Slot::Layer(0, Part::MlpProjWeight) => {
            Encoding::quant(2, Scheme::Symmetric, Granularity::Channel)
        }
        Slot::Layer(1, Part::AttnWeight | Part::AttnProjWeight) => {
            Encoding::quant(3, Scheme::Asymmetric, Granularity::Channel)
        }
        Slot::Layer(1, Part::FcWeight) => {
            Encoding::quant(1, Scheme::Symmetric, Granularity::Group(16))
        }
        Slot::Layer(1, Part::MlpProjWeight) => Encoding {
            values: Values::F16,
            sparse: true,
        },
        Slot::Layer(_, Part::FcBias) => Encoding::F16,
        _ => Encoding::F32,
    }
}

pub fn mixed_blob() -> Vec<u8> {
    blob(&mixed_weights(), mixed_encoding)
}
