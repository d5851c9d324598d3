//! The typed records a run's stages write and read back: `gaits.json`, `models/train.json`,
//! `models/variants.json`, `eval/NAME.json` (and `tinydt eval --json`). Each is a serde struct
//! written atomically and read back as that type; a wrong field, or a missing one the record
//! has always had, is an error naming the file. The fields added since a record's first
//! version have `#[serde(default)]` so that an older run's files still read: each is an
//! `Option` whose absence means "not measured" or "not made" (the snapshot choice, the board's
//! model and its cost, a blob's timing), except the selection's drift and gait fields
//! (`Selection::{expert_drift, drift_met, expert_stride, gait_met}`, a candidate's and a
//! score's `stride_frequency` and `rear_duty`), which read as 0 and false (their docs say so).
//!
//! Files are pretty JSON with keys in alphabetical order (written through
//! [`serde_json::Value`]), the layout every run directory has had.

use std::path::Path;

use crate::error::Context;
use dt_expert::{GaitKind, GaitScore};
use dt_sim::{EpisodeResult, EvalSummary, Summary};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

pub use dt_eval::selection::{Candidate, Score, Selection, Yardstick};

/// `value` as pretty JSON, keys sorted.
pub fn to_json_pretty(value: &impl Serialize) -> crate::Result<Vec<u8>> {
    Ok(serde_json::to_vec_pretty(&serde_json::to_value(value)?)?)
}

/// `value` as one line of JSON, keys sorted (what `--json` prints).
pub fn to_json_line(value: &impl Serialize) -> crate::Result<String> {
    Ok(serde_json::to_value(value)?.to_string())
}

/// Writes `bytes` to `path` through a `.partial` file of its own, synced and renamed once
/// complete ([`dt_files::write_atomic`]).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> crate::Result<()> {
    dt_files::write_atomic(path, bytes).with_context(|| format!("{}: cannot write", path.display()))
}

/// Writes `value` to `path` atomically as pretty JSON.
pub fn write_json(path: &Path, value: &impl Serialize) -> crate::Result<()> {
    write_atomic(path, &to_json_pretty(value)?)
}

/// Reads `path` as a `T`.
pub fn read_json<T: DeserializeOwned>(path: &Path) -> crate::Result<T> {
    let bytes = std::fs::read(path).with_context(|| format!("{}: cannot read", path.display()))?;
    serde_json::from_slice(&bytes)
        .with_context(|| format!("{}: not the expected record", path.display()))
}

/// `gaits.json`: every candidate gait's score and the ones kept.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GaitsRecord {
    /// The kept gaits, best first.
    pub selected: Vec<GaitKind>,
    /// Every candidate's score.
    pub gaits: Vec<GaitScore>,
}

/// `models/train.json`: what the train stage trained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainRecord {
    /// The decision transformer.
    pub dt: dt_model::TrainOutcome,
    /// How its snapshot was chosen (runs from before the choice kept the last step).
    #[serde(default)]
    pub dt_selection: Option<Selection>,
    /// The BC baseline.
    pub bc: dt_model::TrainOutcome,
    /// The decision transformer for the robot's board ([`dt_model::DtConfig::tiny`]).
    #[serde(default)]
    pub tiny: Option<TinyRecord>,
}

/// How the board's model was made: students distilled from the decision transformer, their
/// snapshots run on selection episodes, the best by [`Selection::choose`] kept.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TinyRecord {
    /// The chosen student's training.
    pub outcome: dt_model::TrainOutcome,
    /// Every snapshot considered and the choice.
    pub selection: Selection,
}

/// How a variant was pruned and fine-tuned.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PruneRecord {
    /// Unstructured (L1) fraction.
    pub unstructured: f32,
    /// Structured (MLP neurons) fraction.
    pub structured: f32,
    /// `pq` (prune, then quantize) or `qp`.
    pub order: String,
    /// Fine-tuning steps after pruning (or of QAT).
    pub finetune_steps: usize,
    /// Quantization-aware fine-tuning.
    pub qat: bool,
}

/// Which variant: its names, bit width and pruning.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VariantId {
    /// File stem (`q4`, `p_ft_q4`).
    pub name: String,
    /// Display label (`Q4`, `P+FT+Q4`).
    pub label: String,
    /// Bit width of the quantized tensors; `None` for float.
    pub bits: Option<u8>,
    /// Pruning and fine-tuning.
    pub prune: PruneRecord,
}

/// How big a variant's blob is.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SizeRecord {
    /// The blob's bytes.
    pub file_bytes: u64,
    /// Parameters stored (after structured pruning).
    pub params: usize,
    /// Fraction of those that are exactly zero.
    pub sparsity: f64,
    /// 1 − blob bytes / fp32 safetensors bytes.
    pub size_reduction: f64,
}

/// One entry of `models/variants.json`: a compressed variant and its size. (Flattened
/// records cannot refuse unknown fields; a missing one is still an error.)
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VariantRecord {
    /// Which variant.
    #[serde(flatten)]
    pub id: VariantId,
    /// The blob's file name in `models/`.
    pub file: String,
    /// Its size.
    #[serde(flatten)]
    pub size: SizeRecord,
    /// Bytes of the fp32 checkpoint it came from.
    pub fp32_safetensors_bytes: u64,
    /// Scratch the runtime needs for it (fastest kernel).
    pub scratch_bytes: usize,
    /// Its cost on the robot's board, measured on an emulated Cortex-M4F (`None` where QEMU or
    /// the target is missing).
    #[serde(default)]
    pub board: Option<crate::board::BoardRecord>,
}

/// Summary statistics as every record stores them (dt-sim's, serialized field by field).
pub type StatsRecord = Summary;

/// An evaluation's statistics (`tinydt eval --json` prints this): dt-sim's, serialized field
/// by field.
pub type SummaryRecord = EvalSummary;

/// One evaluation episode: dt-sim's result, serialized field by field (the return as
/// `return`).
pub type EpisodeRecord = EpisodeResult;

/// `eval/NAME.json`: one policy on the run's evaluation episodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvalRecord {
    /// The policy's name in the run (`expert`, `bc`, a variant).
    pub name: String,
    /// What `--policy` it was (`expert` or a file).
    pub policy: String,
    /// Every episode, in index order.
    pub episodes: Vec<EpisodeRecord>,
    /// Their statistics.
    pub summary: SummaryRecord,
    /// Blobs only: median µs per action on a full context (fastest kernel).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub us_per_action: Option<f64>,
    /// Blobs only: the runtime's scratch bytes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scratch_bytes: Option<usize>,
}

impl EvalRecord {
    /// The episodes' returns.
    pub fn returns(&self) -> Vec<f64> {
        self.episodes.iter().map(|e| e.episode_return).collect()
    }
}

/// One stage's timing for the report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StageTime {
    /// Stage name.
    pub name: String,
    /// Seconds it took when it ran.
    pub seconds: f64,
    /// Whether this run skipped it (up to date).
    pub skipped: bool,
}

/// One training draw's evaluations, for the report's seed study.
#[derive(Debug, Clone)]
pub struct Draw {
    /// Its training seed.
    pub seed: u64,
    /// The expert, BC, then its variants.
    pub evals: Vec<EvalRecord>,
    /// Its fp32 and Q4 swept over target returns.
    pub conditioning: ConditioningRecord,
}

/// `eval/conditioning.json`: the demonstrations' returns and each swept policy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConditioningRecord {
    /// The returns the sweep spans.
    pub demos: dt_eval::DemoReturns,
    /// fp32, then Q4.
    pub policies: Vec<dt_eval::Conditioning>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_record_missing_a_field_is_refused_by_name() {
        let dir = std::env::temp_dir().join(format!("tinydt-records-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("gaits.json");
        std::fs::write(&path, br#"{"selected": ["trot"]}"#).unwrap();
        let err = crate::error_line(&read_json::<GaitsRecord>(&path).unwrap_err());
        assert!(err.contains("gaits.json"), "{err}");
        assert!(err.contains("missing field `gaits`"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn keys_are_written_in_alphabetical_order() {
        let e = StatsRecord {
            n: 1,
            mean: 2.5,
            ..StatsRecord::default()
        };
        assert_eq!(
            to_json_line(&e).unwrap(),
            r#"{"max":0.0,"mean":2.5,"median":0.0,"min":0.0,"n":1,"p25":0.0,"p75":0.0,"std":0.0}"#
        );
    }
}
