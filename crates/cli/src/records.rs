//! The typed records a run's stages write and read back: `gaits.json`, `models/train.json`,
//! `models/variants.json`, `eval/NAME.json` (and `tinydt eval --json`). Each is a serde struct
//! written atomically and read back as that type; a wrong field, or a missing one the record
//! has always had, is an error naming the file. The fields added since a record's first
//! version have `#[serde(default)]` so that an older run's files still read: each is an
//! `Option` whose absence means "not measured" or "not made" (the snapshot choice, the board's
//! model and its cost, a blob's timing), except `Yardstick::expert_drift` and
//! `Selection::drift_met`, which read as 0 and false (their docs say so).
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

/// Writes `bytes` to `path` through a `.partial` file of its own, synced and renamed once
/// complete ([`dt_files::write_atomic`]).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    dt_files::write_atomic(path, bytes).with_context(|| format!("{}: cannot write", path.display()))
}

/// Writes `value` to `path` atomically as pretty JSON.
pub fn write_json(path: &Path, value: &impl Serialize) -> anyhow::Result<()> {
    write_atomic(path, &to_json_pretty(value)?)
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
    /// The expert's mean |lateral drift| there (m); 0 in runs from before the drift cap.
    #[serde(default)]
    pub expert_drift: f64,
    /// The floor: this fraction of the expert's speed.
    pub floor_fraction: f64,
    /// Whether the chosen one reached the floor.
    pub floor_met: bool,
    /// Whether it also kept within the drift cap (the expert's + [`Selection::DRIFT_MARGIN`]);
    /// false in runs from before the cap.
    #[serde(default)]
    pub drift_met: bool,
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
    /// The same snapshot quantized as the run's Q4 (where it makes one): scored too, so the
    /// choice is a model whose shipped variant also walks.
    #[serde(default)]
    pub q4: Option<Score>,
    /// The snapshot's checkpoint.
    pub file: std::path::PathBuf,
}

/// A snapshot variant's mean return, forward speed and lateral drift on the selection
/// episodes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Score {
    /// Mean return.
    pub selection_return: f64,
    /// Mean forward speed (m/s).
    pub forward_speed: f64,
    /// Mean lateral drift (m).
    pub lateral_drift: f64,
}

impl Score {
    /// The means of `summary`.
    pub fn of(summary: &dt_sim::EvalSummary) -> Score {
        Score {
            selection_return: summary.reward.mean,
            forward_speed: summary.forward_speed.mean,
            lateral_drift: summary.lateral_drift.mean,
        }
    }
}

impl Candidate {
    /// The worse of its scores (fp32's and Q4's, where there is one): return, speed and
    /// |drift|.
    fn worst(&self) -> (f64, f64, f64) {
        let mut w = (
            self.selection_return,
            self.forward_speed,
            self.lateral_drift.abs(),
        );
        if let Some(q) = self.q4 {
            w = (
                w.0.min(q.selection_return),
                w.1.min(q.forward_speed),
                w.2.max(q.lateral_drift.abs()),
            );
        }
        w
    }
}

/// What a selection compares a candidate with: the expert on the same episodes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Yardstick {
    /// Selection episodes.
    pub episodes: usize,
    /// The expert's mean forward speed (m/s).
    pub expert_speed: f64,
    /// The expert's mean |lateral drift| (m).
    pub expert_drift: f64,
    /// The floor: this fraction of the expert's speed.
    pub floor_fraction: f64,
}

impl Selection {
    /// How far a candidate's mean |drift| may exceed the expert's (m).
    pub const DRIFT_MARGIN: f64 = 0.3;

    /// The choice among `candidates`, each judged by its worse score (fp32's or Q4's): the
    /// best return among those at the floor or faster and within the drift cap; else among
    /// those at the floor; else the fastest.
    pub fn choose(candidates: Vec<Candidate>, by: Yardstick) -> Option<Selection> {
        let floor = by.floor_fraction * by.expert_speed;
        let cap = by.expert_drift + Self::DRIFT_MARGIN;
        type Worst = (f64, f64, f64);
        let best = |keep: &dyn Fn(Worst) -> bool, key: &dyn Fn(Worst) -> f64| {
            candidates
                .iter()
                .enumerate()
                .filter(|(_, c)| keep(c.worst()))
                .max_by(|a, b| key(a.1.worst()).total_cmp(&key(b.1.worst())))
                .map(|(i, _)| i)
        };
        let straight = best(&|(_, v, d)| v >= floor && d <= cap, &|(r, _, _)| r);
        let walking = straight.or_else(|| best(&|(_, v, _)| v >= floor, &|(r, _, _)| r));
        let chosen = walking.or_else(|| best(&|_| true, &|(_, v, _)| v))?;
        Some(Selection {
            chosen,
            episodes: by.episodes,
            expert_speed: by.expert_speed,
            expert_drift: by.expert_drift,
            floor_fraction: by.floor_fraction,
            floor_met: walking.is_some(),
            drift_met: straight.is_some(),
            candidates,
        })
    }

    /// The chosen candidate.
    pub fn winner(&self) -> &Candidate {
        &self.candidates[self.chosen]
    }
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

    fn cand(step: usize, ret: f64, speed: f64, drift: f64) -> Candidate {
        Candidate {
            student: 0,
            seed: 0,
            step,
            selection_return: ret,
            forward_speed: speed,
            lateral_drift: drift,
            q4: None,
            file: format!("s{step}").into(),
        }
    }

    const BY: Yardstick = Yardstick {
        episodes: 16,
        expert_speed: 0.1,
        expert_drift: 0.1,
        floor_fraction: 0.5,
    };

    #[test]
    fn selection_takes_the_best_straight_walker_else_a_walker_else_the_fastest() {
        // The highest return turns on the spot (0.02 m/s): the floor (half of 0.1) leaves it;
        // the next drifts 1 m sideways, past the cap (0.1 + 0.3 m).
        let c = vec![
            cand(1, 400.0, 0.02, 0.0),
            cand(2, 350.0, 0.09, -1.0),
            cand(3, 300.0, 0.08, 0.2),
            cand(4, 250.0, 0.09, 0.0),
        ];
        let s = Selection::choose(c, BY).unwrap();
        assert_eq!((s.winner().step, s.floor_met, s.drift_met), (3, true, true));
        // Every walker drifts: the best walker.
        let c = vec![cand(1, 400.0, 0.02, 0.0), cand(2, 350.0, 0.09, -1.0)];
        let s = Selection::choose(c, BY).unwrap();
        assert_eq!(
            (s.winner().step, s.floor_met, s.drift_met),
            (2, true, false)
        );
        // None walks: the fastest.
        let c = vec![cand(1, 400.0, 0.02, 0.0), cand(2, 300.0, 0.03, 0.0)];
        let s = Selection::choose(c, BY).unwrap();
        assert_eq!((s.winner().step, s.floor_met), (2, false));
        assert!(Selection::choose(Vec::new(), BY).is_none());
        // A snapshot whose Q4 stands still is judged by it.
        let mut standing_q4 = cand(5, 500.0, 0.1, 0.0);
        standing_q4.q4 = Some(Score {
            selection_return: 450.0,
            forward_speed: 0.01,
            lateral_drift: 0.0,
        });
        let c = vec![standing_q4, cand(6, 300.0, 0.08, 0.0)];
        assert_eq!(Selection::choose(c, BY).unwrap().winner().step, 6);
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
