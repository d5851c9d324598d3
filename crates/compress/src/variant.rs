//! A compression variant end to end: pruning and quantization in either order, fine-tuning
//! after pruning (masks held) and quantization-aware fine-tuning, then the blob.

use dt_model::WeightTransform;
use dt_model::{Checkpoint, Dataset, LossPoint, ModelError, TrainConfig, Trainer};

use crate::error::{BadOption, Result};
use crate::export::{fake_quantize, to_blob, ExportOptions};
use crate::prune::{apply_masks, prune, Masks, PruneSpec, Pruned};

/// Whether pruning or quantization comes first.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Order {
    /// Prune, (fine-tune,) then quantize: the paper's P+Q and P+FT+Q.
    #[default]
    PruneThenQuantize,
    /// Quantize (the fake-quantized weights), then prune those, then quantize again on
    /// export: the paper's Q+P.
    QuantizeThenPrune,
}

/// Everything that defines a variant.
#[derive(Debug, Clone, PartialEq)]
pub struct Variant {
    /// How the blob is encoded (`bits: None` for f32).
    pub export: ExportOptions,
    /// What to prune.
    pub prune: PruneSpec,
    /// Which comes first.
    pub order: Order,
    /// Fine-tuning steps after pruning (0: none). The paper's P+FT+Q uses 20% of the
    /// original training.
    pub finetune_steps: usize,
    /// Fine-tune through the export's fake quantization (straight-through estimator).
    pub qat: bool,
    /// The schedule of the fine-tuning (its `steps` is replaced by `finetune_steps`).
    pub train: TrainConfig,
}

impl Variant {
    /// Checks the options fit together.
    pub fn validate(&self) -> Result<()> {
        self.prune.validate()?;
        if self.qat && self.export.bits.is_none() {
            return Err(BadOption::QatNeedsBits.into());
        }
        if self.qat && self.finetune_steps == 0 {
            return Err(BadOption::QatNeedsSteps.into());
        }
        if self.order == Order::QuantizeThenPrune && self.export.bits.is_none() {
            return Err(BadOption::OrderNeedsBits.into());
        }
        Ok(())
    }
}

/// What [`compress`] made.
#[derive(Debug, Clone)]
pub struct Compressed {
    /// The blob.
    pub blob: Vec<u8>,
    /// The float weights the blob was encoded from (pruned and fine-tuned).
    pub weights: Checkpoint,
    /// The masks pruning made (empty without pruning).
    pub masks: Masks,
    /// The fine-tuning loss log.
    pub log: Vec<LossPoint>,
}

/// Makes `variant` from `ck`; fine-tuning reads `data` (needed when `finetune_steps > 0`)
/// and reports each step to `on_step`.
pub fn compress(
    ck: &Checkpoint,
    variant: &Variant,
    data: Option<&Dataset>,
    mut on_step: impl FnMut(&LossPoint),
) -> Result<Compressed> {
    variant.validate()?;
    let mut work = match variant.order {
        Order::QuantizeThenPrune => fake_quantize(ck, &variant.export)?,
        Order::PruneThenQuantize => ck.clone(),
    };
    let mut masks = Masks::new();
    if variant.prune.is_some() {
        let Pruned {
            checkpoint: p,
            masks: m,
        } = prune(&work, &variant.prune)?;
        work = p;
        masks = m;
    }
    let mut log = Vec::new();
    if variant.finetune_steps > 0 {
        let data = data.ok_or(BadOption::FinetuneNeedsData)?;
        let cfg = TrainConfig {
            steps: variant.finetune_steps,
            ..variant.train.clone()
        };
        let mut t = Trainer::new(work.clone(), work.normalization.clone(), cfg)?;
        t.hold_masks(&masks)?;
        if variant.qat {
            let base = work.clone();
            let opts = variant.export;
            let f: WeightTransform = Box::new(move |w| {
                let ck = Checkpoint {
                    weights: w.clone(),
                    ..base.clone()
                };
                fake_quantize(&ck, &opts)
                    .map(|q| q.weights)
                    .map_err(|e| ModelError::Config(format!("fake quantization: {e}")))
            });
            t.train_through(f);
        }
        while !t.is_done() {
            on_step(&t.step(data)?);
        }
        work.weights = t.weights()?;
        // Masks were held after each step; make the zeros exact once more for the export.
        work = apply_masks(&work, &masks)?;
        log = t.log().to_vec();
    }
    let blob = to_blob(&work, &variant.export)?;
    Ok(Compressed {
        blob,
        weights: work,
        masks,
        log,
    })
}
