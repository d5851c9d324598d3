//! Stage 4: every variant as a `.tdt` blob, its size and its cost on the board.

use crate::error::Context;
use dt_compress::Order;

use super::run::{note, *};
use crate::catalogue::{checkpoint_of, NamedVariant};
use crate::records::{write_json, PruneRecord, SizeRecord, VariantId, VariantRecord};

/// The blob `file` measured on the board with the `tinydt` binary `board`. A board run that
/// fails is reported once and not retried (`board` becomes None): the variants stay, without
/// their ESP32 time, rather than losing the stage's work.
fn on_the_board(
    r: &Run,
    board: &mut Option<std::path::PathBuf>,
    file: &std::path::Path,
) -> Option<crate::board::BoardRecord> {
    let tinydt = board.as_ref()?;
    match crate::board::measure(file, tinydt) {
        Ok(b) => Some(b),
        Err(e) => {
            let why = crate::error::error_line(&e);
            note!(r, "      the board's cost is not measured: {why}");
            *board = None;
            None
        }
    }
}

/// Stage 4: every variant as a `.tdt` blob (`models/variants.json`).
pub(super) fn compress_variants(
    r: &Run,
    all: &[NamedVariant],
) -> crate::Result<Vec<VariantRecord>> {
    let models = r.models();
    let checkpoints: std::collections::BTreeMap<&str, _> = all
        .iter()
        .map(|v| v.from)
        .collect::<std::collections::BTreeSet<_>>()
        .into_iter()
        .map(|from| {
            dt_eval::load::read_checkpoint(&checkpoint_of(&models, from))
                .map(|c| (from, c))
                .map_err(crate::StudyError::from)
        })
        .collect::<crate::Result<_>>()?;
    let fp32_bytes = std::fs::metadata(models.join("dt.safetensors"))?.len();
    let data = r.dataset()?;
    let mut board = match crate::board::unavailable() {
        None => r.tinydt.clone(),
        Some(why) => {
            note!(r, "      the board's cost is not measured: {why}");
            None
        }
    };
    let mut records = Vec::new();
    for NamedVariant {
        name,
        label,
        from,
        variant: v,
    } in all
    {
        let dt = &checkpoints[from];
        let bar = r
            .progress
            .counter(v.finetune_steps as u64, "fine-tuning steps");
        if v.finetune_steps == 0 {
            bar.finish();
        }
        let made = dt_compress::compress(dt, v, Some(data), |p| bar.set_position(p.step as u64));
        bar.finish();
        let made = made.with_context(|| format!("variant {name}"))?;
        let file = format!("{name}.tdt");
        crate::records::write_atomic(&models.join(&file), &made.blob)?;
        let m = dt_runtime::Model::parse(&made.blob)?;
        let stats = dt_compress::BlobStats::of(&m);
        let on_board = on_the_board(r, &mut board, &models.join(&file));
        let size = SizeRecord {
            file_bytes: made.blob.len() as u64,
            params: stats.params,
            sparsity: stats.sparsity(),
            size_reduction: 1.0 - made.blob.len() as f64 / fp32_bytes as f64,
        };
        records.push(VariantRecord {
            id: variant_id(name, label, v),
            file,
            size,
            fp32_safetensors_bytes: fp32_bytes,
            scratch_bytes: m.scratch_bytes(),
            board: on_board,
        });
        let on_board = on_board
            .map(|b| format!(", {:.1} ms per action on the ESP32", b.esp32_ms))
            .unwrap_or_default();
        note!(r, "      {label}: {} bytes{on_board}", made.blob.len());
    }
    write_json(&models.join("variants.json"), &records)?;
    Ok(records)
}

/// How the variant `name` (`label`) is made, as its record says.
pub(super) fn variant_id(name: &str, label: &str, v: &dt_compress::Variant) -> VariantId {
    VariantId {
        name: name.to_string(),
        label: label.to_string(),
        bits: v.export.bits,
        prune: PruneRecord {
            unstructured: v.prune.unstructured,
            structured: v.prune.structured,
            order: match v.order {
                Order::PruneThenQuantize => "pq",
                Order::QuantizeThenPrune => "qp",
            }
            .into(),
            finetune_steps: v.finetune_steps,
            qat: v.qat,
        },
    }
}
