//! The typed records a run's stages write and read back: `gaits.json`, `models/train.json`,
//! `models/variants.json`, `eval/NAME.json` (and `tinydt eval --json`). Each is a serde struct
//! written atomically and read back as that type; a missing or wrong field is an error naming
//! the file, never a silent default.
//!
//! Files are pretty JSON with keys in alphabetical order (written through
//! [`serde_json::Value`]), the layout every run directory has had.

use std::path::Path;

use anyhow::Context;
use dt_expert::{GaitKind, GaitScore};
use dt_sim::{EpisodeResult, EvalSummary, Summary};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

/// `value` as pretty JSON, keys sorted.
pub fn to_json_pretty(value: &impl Serialize) -> anyhow::Result<Vec<u8>> {
    Ok(serde_json::to_vec_pretty(&serde_json::to_value(value)?)?)
}

/// `value` as one line of JSON, keys sorted (what `--json` prints).
pub fn to_json_line(value: &impl Serialize) -> anyhow::Result<String> {
    Ok(serde_json::to_value(value)?.to_string())
}

/// Writes `value` to `path` atomically as pretty JSON.
pub fn write_json(path: &Path, value: &impl Serialize) -> anyhow::Result<()> {
    crate::blob_cmds::write_atomic(path, &to_json_pretty(value)?)
}

/// Reads `path` as a `T`.
pub fn read_json<T: DeserializeOwned>(path: &Path) -> anyhow::Result<T> {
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

/// How a model's snapshot was chosen: every candidate run on selection episodes (seeds apart
/// from the evaluation's), those that go forward at the floor or faster kept, the best return
/// among them chosen (the fastest, when none reaches the floor).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Selection {
    /// Index of the chosen one in `candidates`.
    pub chosen: usize,
    /// Episodes each candidate ran.
    pub episodes: usize,
    /// The expert's mean forward speed on the same episodes (m/s).
    pub expert_speed: f64,
    /// The floor: this fraction of the expert's speed.
    pub floor_fraction: f64,
    /// Whether the chosen one reached the floor.
    pub floor_met: bool,
    /// Every snapshot considered.
    pub candidates: Vec<Candidate>,
}

/// One snapshot a selection considered.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Candidate {
    /// Which student (0 for the decision transformer itself).
    pub student: usize,
    /// Its training seed.
    pub seed: u64,
    /// The optimizer step of the snapshot.
    pub step: usize,
    /// Its mean return on the selection episodes.
    pub selection_return: f64,
    /// Its mean forward speed there (m/s).
    pub forward_speed: f64,
    /// Its mean lateral drift there (m).
    pub lateral_drift: f64,
    /// The snapshot's checkpoint.
    pub file: std::path::PathBuf,
}

impl Selection {
    /// The choice among `candidates`: the best return among those at `floor_fraction` ×
    /// `expert_speed` or faster, else the fastest.
    pub fn choose(
        candidates: Vec<Candidate>,
        episodes: usize,
        expert_speed: f64,
        floor_fraction: f64,
    ) -> Option<Selection> {
        let floor = floor_fraction * expert_speed;
        let best = |keep: &dyn Fn(&Candidate) -> bool, key: &dyn Fn(&Candidate) -> f64| {
            candidates
                .iter()
                .enumerate()
                .filter(|(_, c)| keep(c))
                .max_by(|a, b| key(a.1).total_cmp(&key(b.1)))
                .map(|(i, _)| i)
        };
        let walking = best(&|c| c.forward_speed >= floor, &|c| c.selection_return);
        let chosen = walking.or_else(|| best(&|_| true, &|c| c.forward_speed))?;
        Some(Selection {
            chosen,
            episodes,
            expert_speed,
            floor_fraction,
            floor_met: walking.is_some(),
            candidates,
        })
    }

    /// The chosen candidate.
    pub fn winner(&self) -> &Candidate {
        &self.candidates[self.chosen]
    }
}

/// How the board's model was made: students distilled from the decision transformer, their
/// snapshots run on selection episodes, the best kept.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TinyRecord {
    /// The chosen student's training.
    pub outcome: dt_model::TrainOutcome,
    /// Index of the chosen one in `candidates`.
    pub chosen: usize,
    /// Episodes each candidate ran.
    pub selection_episodes: usize,
    /// Every snapshot considered.
    pub candidates: Vec<Candidate>,
    /// The expert's mean forward speed on the selection episodes, and the floor's fraction of
    /// it (runs from before the floor chose on return alone).
    #[serde(default)]
    pub floor: Option<(f64, f64)>,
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_record_missing_a_field_is_refused_by_name() {
        let dir = std::env::temp_dir().join(format!("tinydt-records-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("gaits.json");
        std::fs::write(&path, br#"{"selected": ["trot"]}"#).unwrap();
        let err = read_json::<GaitsRecord>(&path).unwrap_err();
        assert!(format!("{err:#}").contains("gaits.json"), "{err:#}");
        assert!(
            format!("{err:#}").contains("missing field `gaits`"),
            "{err:#}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    fn cand(step: usize, ret: f64, speed: f64) -> Candidate {
        Candidate {
            student: 0,
            seed: 0,
            step,
            selection_return: ret,
            forward_speed: speed,
            lateral_drift: 0.0,
            file: format!("s{step}").into(),
        }
    }

    #[test]
    fn selection_takes_the_best_return_among_walkers_else_the_fastest() {
        // The highest return turns on the spot (0.02 m/s): the floor (half of 0.1) leaves it.
        let c = vec![
            cand(1, 400.0, 0.02),
            cand(2, 300.0, 0.08),
            cand(3, 250.0, 0.09),
        ];
        let s = Selection::choose(c, 16, 0.1, 0.5).unwrap();
        assert_eq!((s.winner().step, s.floor_met), (2, true));
        // None walks: the fastest.
        let c = vec![cand(1, 400.0, 0.02), cand(2, 300.0, 0.03)];
        let s = Selection::choose(c, 16, 0.1, 0.5).unwrap();
        assert_eq!((s.winner().step, s.floor_met), (2, false));
        assert!(Selection::choose(Vec::new(), 16, 0.1, 0.5).is_none());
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
