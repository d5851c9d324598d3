//! The one catalogue of the policies a run evaluates: the names the pipeline writes them
//! under (`models/NAME.tdt`, `eval/NAME.json`) and the report, plots and seed study read
//! them by. Each name is written here once; nothing else spells one.

use std::path::{Path, PathBuf};

use dt_compress::{ExportOptions, Order, PruneSpec, Variant};
use dt_model::TrainConfig;
use dt_runtime::Granularity;

use crate::run_config::PipelineConfig;

/// The inverse-kinematics expert (the demonstrations' teacher).
pub const EXPERT: &str = "expert";
/// The filtered behaviour-cloning baseline.
pub const BC: &str = "bc";
/// The decision transformer as trained, exported in f32.
pub const FP32: &str = "fp32";
/// It quantized to 4 bits.
pub const Q4: &str = "q4";
/// Pruned.
pub const P: &str = "p";
/// Pruned, then quantized to 4 bits.
pub const P_Q4: &str = "p_q4";
/// Quantized to 4 bits, then pruned.
pub const Q4_P: &str = "q4_p";
/// Pruned, fine-tuned, then quantized to 4 bits.
pub const P_FT_Q4: &str = "p_ft_q4";
/// Trained aware of 4-bit quantization.
pub const QAT4: &str = "qat4";
/// The board's small decision transformer.
pub const TINY: &str = "tiny";
/// It in 8 bits.
pub const TINY_Q8: &str = "tiny_q8";
/// The checkpoint every decision-transformer variant but the board's is made from.
pub const DT: &str = "dt";

/// The name of the plain `bits`-bit quantized decision transformer (`q4`).
pub fn quantized(bits: u8) -> String {
    format!("q{bits}")
}

/// A variant the pipeline makes.
#[derive(Debug, Clone)]
pub struct NamedVariant {
    /// File stem (`q4`).
    pub name: String,
    /// Display label (`Q4`).
    pub label: String,
    /// The checkpoint it is made from ([`checkpoint_of`]): `dt`, or `tiny` for the board's
    /// model.
    pub from: &'static str,
    /// How it is made.
    pub variant: Variant,
}

/// Where the train stage writes the checkpoint `from` (a [`NamedVariant::from`]):
/// `models/dt.safetensors`, or the board's `models/board/tiny.safetensors` (in its own folder,
/// as each decision transformer has its own `config.json` beside it).
pub fn checkpoint_of(models: &Path, from: &str) -> PathBuf {
    match from {
        TINY => models.join("board").join("tiny.safetensors"),
        other => models.join(format!("{other}.safetensors")),
    }
}

/// The variants the pipeline makes.
pub fn variants(cfg: &PipelineConfig) -> Vec<NamedVariant> {
    let g = Granularity::Group(cfg.group_size);
    let train = TrainConfig {
        lr: 3e-4,
        warmup_steps: cfg.finetune_steps() / 10,
        seed: cfg.seed,
        ..TrainConfig::default()
    };
    let plain = |export: ExportOptions| Variant {
        export,
        prune: PruneSpec::default(),
        order: Order::PruneThenQuantize,
        finetune_steps: 0,
        qat: false,
        train: train.clone(),
    };
    let p = PruneSpec {
        unstructured: cfg.prune_unstructured,
        structured: cfg.prune_structured,
        heads: 0.0,
        global: false,
    };
    let q4 = ExportOptions::quantized(4, g);
    let named = |name: &str, label: &str, variant: Variant| NamedVariant {
        name: name.into(),
        label: label.into(),
        from: DT,
        variant,
    };
    let mut v = vec![named(FP32, FP32, plain(ExportOptions::fp32()))];
    for &b in &cfg.bits {
        v.push(named(
            &quantized(b),
            &format!("Q{b}"),
            plain(ExportOptions::quantized(b, g)),
        ));
    }
    let pruned = |v: Variant| Variant { prune: p, ..v };
    let ft = cfg.finetune_steps();
    v.extend([
        named(P, "P", pruned(plain(ExportOptions::fp32()))),
        named(P_Q4, "P+Q4", pruned(plain(q4))),
        named(
            Q4_P,
            "Q4+P",
            Variant {
                order: Order::QuantizeThenPrune,
                ..pruned(plain(q4))
            },
        ),
        named(
            P_FT_Q4,
            "P+FT+Q4",
            Variant {
                finetune_steps: ft,
                ..pruned(plain(q4))
            },
        ),
        named(
            QAT4,
            "QAT-4",
            Variant {
                finetune_steps: ft,
                qat: true,
                ..plain(q4)
            },
        ),
    ]);
    // The board's model, as trained and in 8 bits.
    for (name, label, export) in [
        (TINY, "tiny", ExportOptions::fp32()),
        (TINY_Q8, "tiny-Q8", ExportOptions::quantized(8, g)),
    ] {
        v.push(NamedVariant {
            from: TINY,
            ..named(name, label, plain(export))
        });
    }
    v
}

/// The variants every further training draw makes.
pub const DRAWN: [&str; 3] = [FP32, Q4, TINY];

/// The variants the conditioning stage sweeps: fp32, and Q4 when the run makes it.
pub fn swept(cfg: &PipelineConfig) -> Vec<&'static str> {
    let mut v = vec![FP32];
    if cfg.bits.contains(&4) {
        v.push(Q4);
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The report and plots read variants by these names: each must be one the pipeline
    /// makes, or it would silently drop out of them.
    #[test]
    fn every_name_the_report_reads_is_made() {
        for preset in ["quick", "paper"] {
            let cfg = PipelineConfig::preset(preset).unwrap();
            let made: Vec<String> = variants(&cfg).into_iter().map(|v| v.name).collect();
            for name in [FP32, Q4, P, P_Q4, Q4_P, P_FT_Q4, QAT4, TINY, TINY_Q8]
                .into_iter()
                .chain(DRAWN)
                .chain(swept(&cfg))
            {
                assert!(
                    made.iter().any(|m| m == name),
                    "{preset}: {name} is not made"
                );
            }
            let mut unique = made.clone();
            unique.sort();
            unique.dedup();
            assert_eq!(unique.len(), made.len(), "{preset}: a name made twice");
            assert!(!made.iter().any(|m| m == EXPERT || m == BC || m == DT));
        }
    }
}
