//! The pipeline's report: `report.json`, `report.md` and `plots/*.svg`, built from the files
//! the stages wrote (so the numbers in the report are the numbers in the files).

use std::fmt::Write;
use std::path::Path;

use crate::error::Context;
use dt_expert::GaitKind;
use serde::{Deserialize, Serialize};

use crate::catalogue::NamedVariant;
use crate::catalogue::{BC, EXPERT, FP32, P, P_FT_Q4, P_Q4, Q4, Q4_P, QAT4, TINY};
use crate::plot::{bar_chart, box_plot, line_chart, paired_bars, stacked_bars, Series};
use crate::records::{
    write_json, EvalRecord, GaitsRecord, SizeRecord, StatsRecord, VariantId, VariantRecord,
};
use crate::records::{ConditioningRecord, Draw, StageTime};
use crate::run_config::PipelineConfig;

/// What the report is built from: the stages' records.
#[derive(Debug, Clone, Copy)]
pub struct Parts<'a> {
    /// The run's configuration.
    pub cfg: &'a PipelineConfig,
    /// The gaits stage's record.
    pub gaits: &'a GaitsRecord,
    /// The variants the run makes, in order.
    pub variants: &'a [NamedVariant],
    /// The compress stage's records.
    pub records: &'a [VariantRecord],
    /// The evaluate stage's records: the expert, BC, then the variants.
    pub evals: &'a [EvalRecord],
    /// The conditioning stage's record (a run from before that stage has none).
    pub conditioning: Option<&'a ConditioningRecord>,
    /// Where the state's velocity came from.
    pub imu: dt_sim::ImuVelocity,
    /// The reward the episodes earned.
    pub reward: dt_sim::RewardKind,
    /// Every training draw of a seed study, the run itself first (empty without one).
    pub draws: &'a [Draw],
}

/// The conditioning in `report.json`: the sweep of each policy and the targets.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConditioningReport {
    /// The demonstrations' 10th and 90th percentile and best returns.
    pub demos_p10: f64,
    /// See `demos_p10`.
    pub demos_p90: f64,
    /// See `demos_p10`.
    pub demos_best: f64,
    /// Filtered BC's mean return on the evaluation episodes.
    pub bc_mean: f64,
    /// fp32, then Q4.
    pub policies: Vec<dt_eval::Conditioning>,
    /// Targets: Spearman ≥ 0.9 and mean |achieved − target| ≤ 25% of the range (fp32).
    pub tracks_target: bool,
    /// fp32 at its best target ≥ filtered BC's mean return.
    pub beats_bc: bool,
    /// Q4's achieved returns within 10% of fp32's at every target.
    pub q4_keeps_conditioning: bool,
}

impl ConditioningReport {
    /// The report of `record` with BC's mean return `bc_mean`.
    pub fn of(record: &ConditioningRecord, bc_mean: f64) -> ConditioningReport {
        let find = |n: &str| record.policies.iter().find(|p| p.policy == n);
        let (fp32, q4) = (find(FP32), find(Q4));
        let q4_keeps =
            match (fp32, q4) {
                (Some(f), Some(q)) => f.points.iter().zip(&q.points).all(|(a, b)| {
                    (b.achieved - a.achieved).abs() <= 0.1 * a.achieved.abs().max(1e-9)
                }),
                _ => false,
            };
        ConditioningReport {
            demos_p10: record.demos.p10,
            demos_p90: record.demos.p90,
            demos_best: record.demos.best,
            bc_mean,
            tracks_target: fp32
                .is_some_and(|f| f.spearman.is_some_and(|r| r >= 0.9) && f.error_fraction <= 0.25),
            beats_bc: fp32.is_some_and(|f| f.best.0 >= bc_mean),
            q4_keeps_conditioning: q4_keeps,
            policies: record.policies.clone(),
        }
    }
}

/// `report.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Report {
    /// The preset.
    pub preset: String,
    /// The run seed.
    pub seed: u64,
    /// Every option of the run.
    pub config: PipelineConfig,
    /// Each stage's time.
    pub stages: Vec<StageTime>,
    /// Seconds of this invocation.
    pub total_seconds: f64,
    /// The gaits kept.
    pub gaits: Vec<GaitKind>,
    /// Bytes of the fp32 safetensors checkpoint.
    pub fp32_safetensors_bytes: Option<u64>,
    /// The expert's evaluation.
    pub expert: PolicyResult,
    /// The BC baseline's.
    pub bc: PolicyResult,
    /// Every variant's size, speed and evaluation.
    pub variants: Vec<VariantResult>,
    /// Whether the decision transformer obeys its target return (fp32 and Q4 swept).
    #[serde(default)]
    pub conditioning: Option<ConditioningReport>,
    /// The state's velocity: `estimated` (dt-runtime's on-board estimator) or `ideal` (the
    /// noisy truth).
    #[serde(default = "ideal", with = "imu_name")]
    pub imu: dt_sim::ImuVelocity,
    /// The reward the episodes earned: the paper's or the forward one (runs from before the
    /// choice had the paper's).
    #[serde(default)]
    pub reward: dt_sim::RewardKind,
    /// The seed study: every training draw's results and each policy's spread across them
    /// (runs of one draw have none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed_study: Option<SeedStudy>,
}

/// Several training draws on the same demonstrations, evaluated on the same episodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SeedStudy {
    /// Each draw's training seed, in draw order (the run's own first).
    pub seeds: Vec<u64>,
    /// Each policy every draw made.
    pub policies: Vec<PolicySpread>,
}

/// One policy across the draws.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicySpread {
    /// File stem (`fp32`, `q4`, `tiny`, `bc`).
    pub name: String,
    /// Display label.
    pub label: String,
    /// Mean episode return.
    pub reward: Spread,
    /// Mean forward speed (m/s).
    pub forward_speed: Spread,
    /// Mean lateral drift (m).
    pub lateral_drift: Spread,
    /// Fraction of episodes that fell.
    pub fall_rate: Spread,
    /// The sweep's mean |achieved − target| as a fraction of the 10th–90th percentile range
    /// (fp32 and Q4, which are swept).
    pub conditioning_error: Option<Spread>,
}

/// A quantity's value in each draw, their mean and its 95% interval (Student's t over the
/// draws).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Spread {
    /// Each draw's value, in draw order.
    pub values: Vec<f64>,
    /// Their mean.
    pub mean: f64,
    /// The 95% interval of the mean: `mean ± t · s / √n`.
    pub low: f64,
    /// See `low`.
    pub high: f64,
}

/// Student's t, 97.5th percentile, for 1 to 20 degrees of freedom.
const T_975: [f64; 20] = [
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
    2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086,
];

impl Spread {
    /// The spread of `values` (at least one).
    pub fn of(values: Vec<f64>) -> Spread {
        let n = values.len().max(1) as f64;
        let mean = values.iter().sum::<f64>() / n;
        let half = if values.len() < 2 {
            0.0
        } else {
            let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
            let t = T_975[(values.len() - 2).min(T_975.len() - 1)];
            t * (var / n).sqrt()
        };
        Spread {
            values,
            mean,
            low: mean - half,
            high: mean + half,
        }
    }

    /// Largest minus smallest draw.
    pub fn range(&self) -> f64 {
        let (lo, hi) = self
            .values
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                (a.min(*v), b.max(*v))
            });
        hi - lo
    }
}

/// The seed study of `draws`: BC and every variant each draw made.
fn seed_study(draws: &[Draw], variants: &[NamedVariant]) -> Option<SeedStudy> {
    if draws.len() < 2 {
        return None;
    }
    let names: Vec<&str> = draws[0]
        .evals
        .iter()
        .map(|e| e.name.as_str())
        .filter(|n| *n != EXPERT)
        .filter(|n| draws.iter().all(|d| d.evals.iter().any(|e| e.name == *n)))
        .collect();
    let policies = names
        .iter()
        .map(|name| {
            let eval = |d: &Draw| {
                d.evals
                    .iter()
                    .find(|e| e.name == *name)
                    .map(|e| e.summary)
                    .expect("present in every draw")
            };
            let each = |f: &dyn Fn(&dt_sim::EvalSummary) -> f64| {
                Spread::of(draws.iter().map(|d| f(&eval(d))).collect())
            };
            let conditioning: Option<Vec<f64>> = draws
                .iter()
                .map(|d| {
                    d.conditioning
                        .policies
                        .iter()
                        .find(|c| c.policy == *name)
                        .map(|c| c.error_fraction)
                })
                .collect();
            PolicySpread {
                name: name.to_string(),
                label: match *name {
                    BC => "BC baseline".into(),
                    n => variants
                        .iter()
                        .find(|v| v.name == n)
                        .map_or_else(|| n.to_string(), |v| v.label.clone()),
                },
                reward: each(&|s| s.reward.mean),
                forward_speed: each(&|s| s.forward_speed.mean),
                lateral_drift: each(&|s| s.lateral_drift.mean),
                fall_rate: each(&|s| s.fall_rate),
                conditioning_error: conditioning.map(Spread::of),
            }
        })
        .collect();
    Some(SeedStudy {
        seeds: draws.iter().map(|d| d.seed).collect(),
        policies,
    })
}

/// Reports from before the estimator had the paper's velocity.
fn ideal() -> dt_sim::ImuVelocity {
    dt_sim::ImuVelocity::Ideal
}

/// [`dt_sim::ImuVelocity`] as its name (`estimated`, `ideal`), as `--imu` spells it.
mod imu_name {
    use dt_sim::ImuVelocity;

    pub fn serialize<S: serde::Serializer>(v: &ImuVelocity, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(v.name())
    }

    pub fn deserialize<'de, D: serde::Deserializer<'de>>(d: D) -> Result<ImuVelocity, D::Error> {
        let name = <String as serde::Deserialize>::deserialize(d)?;
        [ImuVelocity::Estimated, ImuVelocity::Ideal]
            .into_iter()
            .find(|v| v.name() == name)
            .ok_or_else(|| {
                serde::de::Error::custom(format!("imu {name:?}: expected estimated or ideal"))
            })
    }
}

/// A policy's evaluation in the report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyResult {
    /// Episode returns.
    pub reward: StatsRecord,
    /// Fraction of episodes that fell.
    pub fall_rate: f64,
    /// How it moved.
    #[serde(flatten)]
    pub motion: Motion,
}

/// How a policy moved on the evaluation episodes: where it went, what earned its return, how
/// it walked.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Motion {
    /// Forward speeds (m/s).
    pub forward_speed: StatsRecord,
    /// Lateral drifts (m, left positive).
    pub lateral_drift: StatsRecord,
    /// Heading changes (rad).
    pub heading_change: StatsRecord,
    /// Distances covered (m).
    pub distance: StatsRecord,
    /// The return split by the reward's terms, mean per episode.
    pub terms: dt_sim::RewardTerms,
    /// Gait metrics, mean per episode.
    pub gait: dt_sim::GaitMetrics,
    /// The on-board velocity estimator's RMS error per episode (m/s).
    #[serde(default)]
    pub velocity_error: StatsRecord,
}

impl From<&crate::records::SummaryRecord> for Motion {
    fn from(s: &crate::records::SummaryRecord) -> Self {
        Motion {
            forward_speed: s.forward_speed,
            lateral_drift: s.lateral_drift,
            heading_change: s.heading_change,
            distance: s.distance,
            terms: s.terms,
            gait: s.gait,
            velocity_error: s.velocity_error,
        }
    }
}

/// A variant in the report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VariantResult {
    /// Which variant.
    #[serde(flatten)]
    pub id: VariantId,
    /// The blob, relative to the run directory.
    pub file: String,
    /// Its size.
    #[serde(flatten)]
    pub size: SizeRecord,
    /// Median µs per action on a full context.
    pub us_per_action: Option<f64>,
    /// Blob plus scratch bytes.
    pub memory_bytes: u64,
    /// Milliseconds per action on Bittle's ESP32, from the Cortex-M4F instruction count
    /// (`None` where the board run was unavailable).
    pub esp32_ms: Option<f64>,
    /// Those instructions per action.
    pub instructions_per_action: Option<u64>,
    /// Scratch the board's kernel needs (bytes).
    #[serde(default)]
    pub board_scratch_bytes: Option<u64>,
    /// Milliseconds of one step on the ESP32 of a `Policy` given the memory to carry block 0's
    /// projections (its window full), and that memory (bytes).
    #[serde(default)]
    pub esp32_policy_ms: Option<f64>,
    #[serde(default)]
    pub policy_memory_bytes: Option<u64>,
    /// Episode returns.
    pub reward: StatsRecord,
    /// Fraction of episodes that fell.
    pub fall_rate: f64,
    /// How it moved.
    #[serde(flatten)]
    pub motion: Motion,
}

impl From<&EvalRecord> for PolicyResult {
    fn from(e: &EvalRecord) -> Self {
        PolicyResult {
            reward: e.summary.reward,
            fall_rate: e.summary.fall_rate,
            motion: (&e.summary).into(),
        }
    }
}

impl Parts<'_> {
    fn eval(&self, name: &str) -> crate::Result<&EvalRecord> {
        self.evals
            .iter()
            .find(|e| e.name == name)
            .with_context(|| format!("eval/{name}.json is missing from the run"))
    }

    /// `report.json`'s content.
    pub fn report(&self, stages: &[StageTime], total_seconds: f64) -> crate::Result<Report> {
        let mut variants = Vec::new();
        for v in self.variants {
            let rec = self
                .records
                .iter()
                .find(|r| r.id.name == v.name)
                .with_context(|| format!("models/variants.json has no `{}`", v.name))?;
            let e = self.eval(&v.name)?;
            variants.push(VariantResult {
                id: rec.id.clone(),
                file: format!("models/{}.tdt", v.name),
                size: rec.size,
                us_per_action: e.us_per_action,
                memory_bytes: rec.size.file_bytes + e.scratch_bytes.unwrap_or(0) as u64,
                esp32_ms: rec.board.map(|b| b.esp32_ms),
                instructions_per_action: rec.board.map(|b| b.instructions_per_action),
                board_scratch_bytes: rec.board.map(|b| b.scratch_bytes),
                esp32_policy_ms: rec.board.and_then(|b| b.policy_esp32_ms),
                policy_memory_bytes: rec.board.and_then(|b| b.policy_memory_bytes),
                reward: e.summary.reward,
                fall_rate: e.summary.fall_rate,
                motion: (&e.summary).into(),
            });
        }
        let bc = self.eval(BC)?;
        Ok(Report {
            preset: self.cfg.preset.clone(),
            seed: self.cfg.seed,
            config: self.cfg.clone(),
            stages: stages.to_vec(),
            total_seconds,
            gaits: self.gaits.selected.clone(),
            fp32_safetensors_bytes: self.records.first().map(|r| r.fp32_safetensors_bytes),
            expert: self.eval(EXPERT)?.into(),
            bc: bc.into(),
            variants,
            conditioning: self
                .conditioning
                .map(|c| ConditioningReport::of(c, bc.summary.reward.mean)),
            imu: self.imu,
            reward: self.reward,
            seed_study: seed_study(self.draws, self.variants),
        })
    }
}

/// The paper's numbers where it gives them (Isaac Gym, fp32 pickle sizes).
fn paper_reference(name: &str) -> (&'static str, &'static str) {
    match name {
        FP32 => ("196.5 (mean of 250)", "0%"),
        Q4 => ("≈ fp32 (median)", "≈ 30%"),
        P => ("lower median", "≈ 9%"),
        P_Q4 | Q4_P => ("Q4+P > P+Q4", "≈ 30%"),
        P_FT_Q4 => ("> P+Q4", "≈ 30%"),
        _ => ("", ""),
    }
}

fn loss_series(csv: &Path) -> Vec<(f64, f64)> {
    let Ok(text) = std::fs::read_to_string(csv) else {
        return Vec::new();
    };
    // A trailing mean over 50 steps: the batch loss is noisy.
    crate::plot::moving_mean(&dt_model::read_loss_csv(&text), 50)
}

/// The plots the report shows, drawn into `dir/plots` (they do not depend on the stage times,
/// so they are drawn once, before the report is timed and written).
#[derive(Debug, Clone, Copy)]
pub struct Drawn {
    filmstrip: bool,
}

/// Draws `plots/*.svg` into `dir`.
pub fn draw(dir: &Path, parts: &Parts<'_>) -> crate::Result<Drawn> {
    let report = parts.report(&[], 0.0)?;
    Ok(Drawn {
        filmstrip: plots(dir, parts, &report)?,
    })
}

/// Writes `report.json` and `report.md` into `dir` beside the plots `drawn`, and returns the
/// report.
pub fn write(
    dir: &Path,
    parts: &Parts<'_>,
    drawn: Drawn,
    stages: &[StageTime],
    total_seconds: f64,
) -> crate::Result<Report> {
    let report = parts.report(stages, total_seconds)?;
    let filmstrip = drawn.filmstrip;
    write_json(&dir.join("report.json"), &report)?;
    crate::records::write_atomic(
        &dir.join("report.md"),
        markdown(&report, filmstrip).as_bytes(),
    )?;
    Ok(report)
}

/// Both models' training loss.
fn loss_chart(models: &Path) -> String {
    line_chart(
        "Training loss (moving mean over 50 steps)",
        "step",
        "action MSE, normalised (log scale)",
        &[
            Series {
                label: "decision transformer",
                points: loss_series(&models.join("dt.loss.csv")),
                colour: "#08519c",
            },
            Series {
                label: "BC baseline",
                points: loss_series(&models.join("bc.loss.csv")),
                colour: "#e6550d",
            },
        ],
        true,
    )
}

/// The filmstrip's rows: the first evaluation episode of the expert, fp32 and Q4, where logged.
fn filmstrip_rows(eval: &Path) -> Vec<(String, std::path::PathBuf)> {
    [EXPERT, FP32, Q4]
        .iter()
        .map(|n| {
            let file = eval.join(format!("{n}-{}", dt_expert::episode_file_name(0)));
            (n.to_string(), file)
        })
        .filter(|(_, p)| p.exists())
        .collect()
}

/// Draws `plots/*.svg`; returns whether there is a filmstrip.
fn plots(dir: &Path, parts: &Parts<'_>, report: &Report) -> crate::Result<bool> {
    let eval = dir.join("eval");
    let plots = dir.join("plots");
    std::fs::create_dir_all(&plots)?;
    let group = |names: &[&str]| -> Vec<(String, Vec<f64>)> {
        names
            .iter()
            .filter_map(|n| {
                let label = parts.variants.iter().find(|v| v.name == *n)?.label.clone();
                Some((label, parts.eval(n).ok()?.returns()))
            })
            .collect()
    };
    let mut bit_names = vec![FP32.to_string()];
    bit_names.extend(
        parts
            .cfg
            .bits
            .iter()
            .map(|&b| crate::catalogue::quantized(b)),
    );
    let bit_refs: Vec<&str> = bit_names.iter().map(String::as_str).collect();
    let save =
        |name: &str, svg: String| crate::records::write_atomic(&plots.join(name), svg.as_bytes());
    save(
        "reward_per_bits.svg",
        box_plot(
            "Return per episode after uniform quantization (per group)",
            "episode return",
            &group(&bit_refs),
        ),
    )?;
    save(
        "reward_per_combination.svg",
        box_plot(
            "Return per episode: quantization, pruning and fine-tuning",
            "episode return",
            &group(&[FP32, Q4, P, P_Q4, Q4_P, P_FT_Q4, QAT4]),
        ),
    )?;
    let bars: Vec<(String, f64)> = report
        .variants
        .iter()
        .map(|v| (v.id.label.clone(), 100.0 * v.size.size_reduction))
        .collect();
    save(
        "size_reduction.svg",
        bar_chart(
            "File size reduction against the fp32 safetensors checkpoint",
            "reduction (%)",
            &bars,
        ),
    )?;
    save("training_loss.svg", loss_chart(&dir.join("models")))?;
    if let (Some(c), Some(record)) = (&report.conditioning, parts.conditioning) {
        save(
            "conditioning.svg",
            conditioning_chart(c, &record.demos.returns),
        )?;
    }
    if let Some(study) = &report.seed_study {
        seed_study_plots(study, &save)?;
    }
    let (paired, stacked) = movement_plots(report);
    save("return_and_speed.svg", paired)?;
    save("reward_terms.svg", stacked)?;
    let strips = filmstrip_rows(&eval);
    if !strips.is_empty() {
        save("filmstrip.svg", crate::filmstrip::filmstrip_of(&strips)?)?;
    }
    Ok(!strips.is_empty())
}

/// The seed study's two plots: each policy's mean return and forward speed across draws.
fn seed_study_plots(
    study: &SeedStudy,
    save: &dyn Fn(&str, String) -> crate::Result<()>,
) -> crate::Result<()> {
    let group = |f: &dyn Fn(&PolicySpread) -> &Spread| -> Vec<(String, Vec<f64>)> {
        study
            .policies
            .iter()
            .map(|p| (p.label.clone(), f(p).values.clone()))
            .collect()
    };
    let n = study.seeds.len();
    save(
        "seed_study_return.svg",
        box_plot(
            &format!("Mean return of each of {n} training draws"),
            "mean episode return",
            &group(&|p| &p.reward),
        ),
    )?;
    save(
        "seed_study_speed.svg",
        box_plot(
            &format!("Forward speed of each of {n} training draws"),
            "mean forward speed (m/s)",
            &group(&|p| &p.forward_speed),
        ),
    )?;
    Ok(())
}

/// `{:.1}` of a statistic.
fn one(x: f64) -> String {
    format!("{x:.1}")
}

/// The five return columns of a table row: mean, std, median, p25, p75.
fn return_columns(r: &StatsRecord) -> String {
    [r.mean, r.std, r.median, r.p25, r.p75].map(one).join(" | ")
}

fn or_null<T: std::fmt::Display>(v: Option<T>) -> String {
    v.map(|v| v.to_string()).unwrap_or_else(|| "null".into())
}

/// One policy's line in the movement tables.
struct Row<'a> {
    label: &'a str,
    reward: &'a StatsRecord,
    fall_rate: f64,
    motion: &'a Motion,
}

/// The expert, BC and every variant, in the report's order.
fn rows(r: &Report) -> Vec<Row<'_>> {
    let mut out = vec![
        Row {
            label: "expert (IK)",
            reward: &r.expert.reward,
            fall_rate: r.expert.fall_rate,
            motion: &r.expert.motion,
        },
        Row {
            label: "BC baseline",
            reward: &r.bc.reward,
            fall_rate: r.bc.fall_rate,
            motion: &r.bc.motion,
        },
    ];
    out.extend(r.variants.iter().map(|v| Row {
        label: &v.id.label,
        reward: &v.reward,
        fall_rate: v.fall_rate,
        motion: &v.motion,
    }));
    out
}

/// `a → b (±x%)`.
fn change(a: f64, b: f64, digits: usize) -> String {
    let pct = if a.abs() > 1e-12 {
        format!(" ({:+.0}%)", 100.0 * (b - a) / a.abs())
    } else {
        String::new()
    };
    format!("{a:.digits$} → {b:.digits$}{pct}")
}

/// The terms of `kind`'s reward as `(name, colour)`, in [`term_values`]' order: the paper's
/// six, or the forward reward's seven (its speed along the start, its turning penalty and its
/// lateral term).
fn terms_of(kind: dt_sim::RewardKind) -> &'static [(&'static str, &'static str)] {
    match kind {
        dt_sim::RewardKind::Paper => &TERMS,
        dt_sim::RewardKind::Forward => &FORWARD_TERMS,
    }
}

/// The terms as `(name, value)` in [`terms_of`]' order.
fn term_values(t: &dt_sim::RewardTerms, kind: dt_sim::RewardKind) -> Vec<(&'static str, f64)> {
    let v = match kind {
        dt_sim::RewardKind::Paper => vec![t.speed, t.vertical, t.tilt, t.yaw, t.smoothness, t.clip],
        dt_sim::RewardKind::Forward => {
            vec![
                t.speed,
                t.lateral,
                t.vertical,
                t.tilt,
                t.yaw,
                t.smoothness,
                t.clip,
            ]
        }
    };
    terms_of(kind)
        .iter()
        .zip(v)
        .map(|((name, _), x)| (*name, x))
        .collect()
}

/// How return and forward speed moved from `base` to `q4`, in words; when the return rose
/// while the robot went forward more slowly, which term gave the most of the extra.
fn together(
    base: (&StatsRecord, &Motion),
    q4: (&StatsRecord, &Motion),
    kind: dt_sim::RewardKind,
) -> String {
    let (more_return, more_speed) = (
        q4.0.mean >= base.0.mean,
        q4.1.forward_speed.mean >= base.1.forward_speed.mean,
    );
    match (more_return, more_speed) {
        (true, true) => "both higher".into(),
        (false, false) => "both lower".into(),
        (false, true) => "less return but more forward progress".into(),
        (true, false) => {
            let (b, q) = (
                term_values(&base.1.terms, kind),
                term_values(&q4.1.terms, kind),
            );
            let (name, gain) = b
                .iter()
                .zip(&q)
                .map(|(b, q)| (q.0, q.1 - b.1))
                .max_by(|x, y| x.1.total_cmp(&y.1))
                .expect("the terms");
            format!(
                "more return but less forward progress; the term that grew most is {name} ({gain:+.1} per episode)"
            )
        }
    }
}

/// The opening lines: Q4 against fp32 and against the expert, return and forward speed together.
fn headline(s: &mut String, r: &Report) {
    let find = |name: &str| r.variants.iter().find(|v| v.id.name == name);
    let (Some(q4), Some(fp32)) = (find(Q4), find(FP32)) else {
        return;
    };
    let q = (&q4.reward, &q4.motion);
    for (name, base) in [
        (FP32, (&fp32.reward, &fp32.motion)),
        ("the expert", (&r.expert.reward, &r.expert.motion)),
    ] {
        let _ = writeln!(
            s,
            "**Q4 against {name}**: return {}, forward speed {} m/s: {}.\n",
            change(base.0.mean, q.0.mean, 1),
            change(base.1.forward_speed.mean, q.1.forward_speed.mean, 3),
            together(base, q, r.reward)
        );
    }
    let _ = match r.reward {
        dt_sim::RewardKind::Paper => writeln!(
            s,
            "The reward (the paper's) pays horizontal speed in any direction and yaw rate, so return and forward progress can part ways; the movement tables and plots below show both.\n"
        ),
        dt_sim::RewardKind::Forward => writeln!(
            s,
            "The reward (`--reward forward`) pays speed along the starting heading and charges sideways speed and turning either way.\n"
        ),
    };
    walking_flags(s, r);
}

/// Every policy whose forward speed is under half the expert's, whatever its return.
fn walking_flags(s: &mut String, r: &Report) {
    let floor = 0.5 * r.expert.motion.forward_speed.mean;
    let slow: Vec<String> = rows(r)
        .iter()
        .skip(1)
        .filter(|row| row.motion.forward_speed.mean < floor)
        .map(|row| {
            format!(
                "{} ({:.3} m/s, return {:.1})",
                row.label, row.motion.forward_speed.mean, row.reward.mean
            )
        })
        .collect();
    if slow.is_empty() {
        let _ = writeln!(
            s,
            "**Walking**: every policy goes forward at half the expert's speed ({floor:.3} m/s) or more.\n"
        );
    } else {
        let _ = writeln!(
            s,
            "**Not walking forward** (under half the expert's {:.3} m/s, whatever the return): {}.\n",
            r.expert.motion.forward_speed.mean,
            slow.join(", ")
        );
    }
    // A failing Q4 and what fine-tuning at 4 bits made of it.
    let speed = |name: &str| {
        r.variants
            .iter()
            .find(|v| v.id.name == name)
            .map(|v| (v.id.label.as_str(), v.motion.forward_speed.mean))
    };
    if let Some((_, q4)) = speed(Q4).filter(|(_, v)| *v < floor) {
        let rescued: Vec<String> = [QAT4, P_FT_Q4]
            .iter()
            .filter_map(|n| speed(n))
            .filter(|(_, v)| *v >= floor)
            .map(|(label, v)| format!("{label} ({v:.3} m/s)"))
            .collect();
        let _ = writeln!(
            s,
            "Q4 ({q4:.3} m/s) fails the floor; {}.\n",
            if rescued.is_empty() {
                "neither QAT-4 nor P+FT+Q4 rescues it".to_string()
            } else {
                format!("fine-tuning at 4 bits rescues it: {}", rescued.join(", "))
            }
        );
    }
}

fn yes(b: bool) -> &'static str {
    if b {
        "met"
    } else {
        "**not met**"
    }
}

/// Whether the decision transformer obeys its target: the sweep table and the targets.
fn conditioning_section(s: &mut String, c: &ConditioningReport) {
    let _ = writeln!(
        s,
        "\n## Does the decision transformer obey its target return?\n"
    );
    let _ = writeln!(s, "Each policy ran at every target on the same episodes; targets span the demonstrations' 10th to 90th percentile return ({:.1}–{:.1}), then the best demonstration ({:.1}) and 1.25 × it. Filtered BC's mean return: {:.1}.\n", c.demos_p10, c.demos_p90, c.demos_best, c.bc_mean);
    let names: Vec<&str> = c.policies.iter().map(|p| p.policy.as_str()).collect();
    let _ = writeln!(
        s,
        "| target | {} |\n|---|{}",
        names
            .iter()
            .map(|n| format!("{n}: achieved | forward (m/s)"))
            .collect::<Vec<_>>()
            .join(" | "),
        "---|---|".repeat(names.len())
    );
    let rows = c.policies.first().map_or(0, |p| p.points.len());
    for i in 0..rows {
        let target = c.policies[0].points[i].target;
        let cells: Vec<String> = c
            .policies
            .iter()
            .filter_map(|p| p.points.get(i))
            .map(|p| format!("{:.1} | {:.3}", p.achieved, p.forward_speed))
            .collect();
        let _ = writeln!(s, "| {target:.1} | {} |", cells.join(" | "));
    }
    let _ = writeln!(s, "\n| policy | Spearman (p10–p90) | mean \\|achieved − target\\| | of the range | best (at target) | token sensitivity (rad per unit) | action loss, own → shuffled tokens |\n|---|---|---|---|---|---|---|");
    for p in &c.policies {
        let probe = p.probe.as_ref().map_or(("".into(), "".into()), |t| {
            (
                format!("{:.4}", t.sensitivity),
                format!(
                    "{:.5} → {:.5} (×{:.2})",
                    t.loss,
                    t.loss_shuffled,
                    t.loss_shuffled / t.loss.max(1e-12)
                ),
            )
        });
        let _ = writeln!(
            s,
            "| {} | {} | {:.1} | {:.2} | {:.1} ({:.0}) | {} | {} |",
            p.policy,
            p.spearman_label(),
            p.mean_abs_error,
            p.error_fraction,
            p.best.0,
            p.best.1,
            probe.0,
            probe.1
        );
    }
    let _ = writeln!(s, "\nTargets: fp32 tracks its target (Spearman ≥ 0.9, error ≤ 25% of the range): {}; fp32 at its best target ≥ filtered BC: {}; Q4 within 10% of fp32 at every target: {}.\n", yes(c.tracks_target), yes(c.beats_bc), yes(c.q4_keeps_conditioning));
}

/// Achieved against target for each swept policy, the y = x line, BC's mean, and the
/// demonstrations' returns as a histogram.
fn conditioning_chart(c: &ConditioningReport, demos: &[f64]) -> String {
    const COLOURS: [&str; 3] = ["#08519c", "#e6550d", "#31a354"];
    let lo = c
        .policies
        .iter()
        .flat_map(|p| p.points.iter().map(|q| q.target))
        .fold(f64::MAX, f64::min)
        .min(0.0);
    let hi = c
        .policies
        .iter()
        .flat_map(|p| p.points.iter().map(|q| q.target))
        .fold(f64::MIN, f64::max);
    let labels: Vec<String> = c
        .policies
        .iter()
        .map(|p| format!("{} achieved", p.policy))
        .collect();
    let mut series: Vec<Series<'_>> = c
        .policies
        .iter()
        .zip(&labels)
        .zip(COLOURS.iter().cycle())
        .map(|((p, label), colour)| Series {
            label,
            points: p.points.iter().map(|q| (q.target, q.achieved)).collect(),
            colour,
        })
        .collect();
    series.push(Series {
        label: "achieved = target",
        points: vec![(lo, lo), (hi, hi)],
        colour: "#969696",
    });
    series.push(Series {
        label: "filtered BC (mean)",
        points: vec![(lo, c.bc_mean), (hi, c.bc_mean)],
        colour: "#756bb1",
    });
    crate::plot::line_chart_with_histogram(
        "Achieved against target return",
        "target return",
        "mean return achieved",
        &series,
        demos,
    )
}

/// Where each policy went, what earned its return, and how it walked.
fn movement_tables(s: &mut String, r: &Report) {
    let rows = rows(r);
    let _ = writeln!(s, "## How each policy moves\n");
    let _ = writeln!(s, "Means over the evaluation episodes; forward speed is the displacement along the start heading over the episode's duration, lateral drift the displacement across it (left positive).\n");
    let _ = writeln!(s, "| policy | mean return | forward speed (m/s) | p25 | p75 | distance (m) | lateral drift (m) | heading change (rad) | fall rate |");
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|");
    for row in &rows {
        let m = row.motion;
        let _ = writeln!(
            s,
            "| {} | {:.1} | {:.3} | {:.3} | {:.3} | {:.2} | {:+.2} | {:+.2} | {:.1}% |",
            row.label,
            row.reward.mean,
            m.forward_speed.mean,
            m.forward_speed.p25,
            m.forward_speed.p75,
            m.distance.mean,
            m.lateral_drift.mean,
            m.heading_change.mean,
            100.0 * row.fall_rate
        );
    }
    let _ = writeln!(s, "\n## Return by reward term\n");
    let _ = writeln!(s, "Each term's sum per episode, mean over episodes; they add up to the return (`clip` is what the clip at 0 gave back).\n");
    let names = terms_of(r.reward);
    let header: Vec<&str> = names.iter().map(|(n, _)| *n).collect();
    let _ = writeln!(s, "| policy | {} | return |", header.join(" | "));
    let _ = writeln!(s, "|---|{}---|", "---|".repeat(names.len()));
    for row in &rows {
        let t = &row.motion.terms;
        let cells: Vec<String> = term_values(t, r.reward)
            .iter()
            .map(|(name, v)| {
                if name.contains("ω_z") {
                    format!("{v:+.1}")
                } else {
                    format!("{v:.1}")
                }
            })
            .collect();
        let _ = writeln!(
            s,
            "| {} | {} | {:.1} |",
            row.label,
            cells.join(" | "),
            t.total()
        );
    }
    let _ = writeln!(s, "\n## How each policy walks\n");
    let _ = writeln!(s, "Stride frequency: toe touch-downs per second per leg; duty factor: the fraction of time each toe (LF, RF, RB, LB) is on the floor; jerk: RMS third derivative of the joint targets; stroke and lift: the toes' travel in the body frame; similarity: gait selection's closeness of stroke, lift and period to Bittle's stock trot or walk (0–1).\n");
    let _ = writeln!(s, "| policy | stride (Hz) | duty LF | RF | RB | LB | roll/pitch variance (rad²) | jerk (rad/s³) | stroke (m) | lift (m) | similarity |");
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|");
    for row in &rows {
        let g = &row.motion.gait;
        let [lf, rf, rb, lb] = g.duty_factor;
        let _ = writeln!(
            s,
            "| {} | {:.2} | {lf:.2} | {rf:.2} | {rb:.2} | {lb:.2} | {:.4} | {:.0} | {:.3} | {:.3} | {:.2} |",
            row.label, g.stride_frequency, g.roll_pitch_variance, g.jerk, g.stroke, g.lift, g.similarity
        );
    }
    let _ = writeln!(s);
}

/// The terms' colours and names, in [`dt_sim::RewardTerms`]' order.
const TERMS: [(&str, &str); 6] = [
    ("2·v_xy", "#3182bd"),
    ("−v_z", "#e6550d"),
    ("−0.05·ω_xy", "#fd8d3c"),
    ("+0.5·ω_z", "#31a354"),
    ("−0.01·δa", "#756bb1"),
    ("clip", "#969696"),
];

/// The forward reward's terms' colours and names, in [`term_values`]' order.
const FORWARD_TERMS: [(&str, &str); 7] = [
    ("2·v_fwd", "#3182bd"),
    ("−|v_lat|", "#6baed6"),
    ("−v_z", "#e6550d"),
    ("−0.05·ω_xy", "#fd8d3c"),
    ("−0.5·|ω_z|", "#31a354"),
    ("−0.01·δa", "#756bb1"),
    ("clip", "#969696"),
];

/// Return and forward speed per policy, and the return split by term per policy.
fn movement_plots(report: &Report) -> (String, String) {
    let rows = rows(report);
    let returns: Vec<(String, f64)> = rows
        .iter()
        .map(|r| (r.label.to_string(), r.reward.mean))
        .collect();
    let speeds: Vec<(String, f64)> = rows
        .iter()
        .map(|r| (r.label.to_string(), r.motion.forward_speed.mean))
        .collect();
    let paired = paired_bars(
        "Mean return (top) and forward speed (bottom) per policy",
        ("mean return", &returns),
        ("forward speed (m/s)", &speeds),
    );
    let terms: Vec<(String, Vec<f64>)> = rows
        .iter()
        .map(|r| {
            let values = term_values(&r.motion.terms, report.reward);
            (
                r.label.to_string(),
                values.into_iter().map(|(_, v)| v).collect(),
            )
        })
        .collect();
    let stacked = stacked_bars(
        "Return by reward term, mean per episode",
        "reward",
        terms_of(report.reward),
        &terms,
    );
    (paired, stacked)
}

/// The results table: the expert, BC and every variant.
fn results_table(s: &mut String, r: &Report) {
    headline(s, r);
    let _ = writeln!(s, "## Results\n");
    let _ = writeln!(
        s,
        "| policy | bits | file bytes | params | size reduction | µs/action | ESP32 ms/action | memory bytes | mean return | std | median | p25 | p75 | fall rate | paper: reward | paper: size reduction |"
    );
    let _ = writeln!(
        s,
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    );
    for (label, v) in [("expert (IK)", &r.expert), ("BC baseline", &r.bc)] {
        let _ = writeln!(
            s,
            "| {label} | | | | | | | | {} | {:.1}% | | |",
            return_columns(&v.reward),
            100.0 * v.fall_rate
        );
    }
    for v in &r.variants {
        let (pr, ps) = paper_reference(&v.id.name);
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {:.1}% | {:.0} | {} | {} | {} | {:.1}% | {pr} | {ps} |",
            v.id.label,
            v.id.bits
                .map(|b| b.to_string())
                .unwrap_or_else(|| "32".into()),
            v.size.file_bytes,
            v.size.params,
            100.0 * v.size.size_reduction,
            v.us_per_action.unwrap_or(f64::NAN),
            v.esp32_ms
                .map(|ms| format!("{ms:.1}"))
                .unwrap_or_else(|| "not measured".into()),
            v.memory_bytes,
            return_columns(&v.reward),
            100.0 * v.fall_rate
        );
    }
}

/// `mean [low, high]` with `digits` decimals.
fn interval(x: &Spread, digits: usize) -> String {
    format!(
        "{:.digits$} [{:.digits$}, {:.digits$}]",
        x.mean, x.low, x.high
    )
}

/// The seed study: each policy's mean and 95% interval across training draws, and the draws.
fn seed_study_section(s: &mut String, study: &SeedStudy, r: &Report) {
    let n = study.seeds.len();
    let _ = writeln!(
        s,
        "## Training draws
"
    );
    let _ = writeln!(
        s,
        "{n} draws: the decision transformer, BC and the board's model trained with seeds {:?} on the same demonstrations, each draw's fp32, Q4 and tiny evaluated on the same {} episodes. Mean across draws and its 95% interval (Student's t).\n",
        study.seeds,
        r.expert.reward.n
    );
    let _ = writeln!(s, "| policy | return | forward speed (m/s) | lateral drift (m) | fall rate | conditioning error / range |");
    let _ = writeln!(s, "|---|---|---|---|---|---|");
    for p in &study.policies {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} |",
            p.label,
            interval(&p.reward, 1),
            interval(&p.forward_speed, 3),
            interval(&p.lateral_drift, 2),
            interval(&p.fall_rate, 3),
            p.conditioning_error
                .as_ref()
                .map_or_else(|| "—".into(), |c| interval(c, 2))
        );
    }
    let _ = writeln!(s, "\nEach draw:\n");
    let _ = writeln!(
        s,
        "| policy | {} |",
        (0..n)
            .map(|d| format!("draw {} (seed {})", d + 1, study.seeds[d]))
            .collect::<Vec<_>>()
            .join(" | ")
    );
    let _ = writeln!(s, "|---|{}", "---|".repeat(n));
    for p in &study.policies {
        let cells: Vec<String> = (0..n)
            .map(|d| {
                format!(
                    "{:.1}, {:.3} m/s",
                    p.reward.values[d], p.forward_speed.values[d]
                )
            })
            .collect();
        let _ = writeln!(s, "| {} | {} |", p.label, cells.join(" | "));
    }
    if let Some(fp32) = study.policies.iter().find(|p| p.name == FP32) {
        let spread = fp32.reward.range();
        let _ = writeln!(
            s,
            "\nfp32's return across draws: {:.1} to {:.1}, a spread of {:.1} = {:.0}% of the mean.\n",
            fp32.reward.values.iter().copied().fold(f64::INFINITY, f64::min),
            fp32.reward.values.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            spread,
            100.0 * spread / fp32.reward.mean.abs().max(1e-9)
        );
    }
    let _ = writeln!(s, "![return across draws](plots/seed_study_return.svg)\n\n![forward speed across draws](plots/seed_study_speed.svg)\n");
}

/// Bittle's ESP32 static RAM a firmware can give the policy (of its 520 KB).
const ESP32_RAM_BUDGET: u64 = 160 * 1024;

/// What runs on the robot's own board: the observation it can make, and the models' cost there.
fn board_section(s: &mut String, r: &Report) {
    let _ = writeln!(s, "\n## On the robot's board\n");
    let velocity = match r.imu {
        dt_sim::ImuVelocity::Estimated => "estimated on board by dt-runtime's velocity estimator (IMU tilt filter, integrated acceleration, leg odometry of the commanded joints), what the robot's own firmware can compute",
        dt_sim::ImuVelocity::Ideal => "the paper's: the true body velocity plus noise, which no IMU measures (`--imu ideal`)",
    };
    let _ = writeln!(s, "The state's velocity was {velocity}.");
    let fp32 = r.variants.iter().find(|v| v.id.name == FP32);
    if r.expert.motion.velocity_error.n > 0 {
        let _ = writeln!(
            s,
            "The estimator's error against the true velocity (RMS per episode, mean): expert {:.3} m/s{}.",
            r.expert.motion.velocity_error.mean,
            fp32.map(|v| format!(", fp32 DT {:.3} m/s", v.motion.velocity_error.mean))
                .unwrap_or_default()
        );
    } else {
        let _ = writeln!(
            s,
            "The estimator's error was not recorded (a run from before it)."
        );
    }
    let _ = writeln!(s);
    let _ = writeln!(
        s,
        "ESP32 ms per action: the forward pass on a full context run on a Cortex-M4F in QEMU \
         (`crates/runtime/mcu/run-qemu.sh`), its instructions counted, at {} LX6 cycle per \
         instruction and 240 MHz. The task's 50 Hz leaves {:.0} ms.\n",
        crate::board::LX6_CYCLES_PER_INSTRUCTION,
        crate::board::CONTROL_MS
    );
    let board: Vec<&VariantResult> = r
        .variants
        .iter()
        .filter(|v| v.id.name.starts_with(TINY))
        .collect();
    if board.is_empty() {
        return;
    }
    let _ = writeln!(
        s,
        "| board model | ESP32 ms/action | Hz | blob + board scratch (bytes) | in 160 KB of RAM | a carrying policy's step: ms (its memory, bytes) | mean return | of fp32's |\n|---|---|---|---|---|---|---|---|"
    );
    for v in board {
        let of_fp32 = fp32
            .map(|f| format!("{:.1}%", 100.0 * v.reward.mean / f.reward.mean))
            .unwrap_or_default();
        let (ms, hz, memory, fits) = match (v.esp32_ms, v.board_scratch_bytes) {
            (Some(ms), Some(scratch)) => {
                let memory = v.size.file_bytes + scratch;
                (
                    format!("{ms:.1}"),
                    format!("{:.0}", 1e3 / ms),
                    memory.to_string(),
                    if memory <= ESP32_RAM_BUDGET {
                        "yes".to_string()
                    } else {
                        "no: the blob stays in flash".to_string()
                    },
                )
            }
            _ => (
                "not measured".into(),
                String::new(),
                String::new(),
                String::new(),
            ),
        };
        let carrying = match (v.esp32_policy_ms, v.policy_memory_bytes) {
            (Some(ms), Some(bytes)) => format!("{ms:.1} ({bytes})"),
            _ => "not measured".into(),
        };
        let _ = writeln!(
            s,
            "| {} | {ms} | {hz} | {memory} | {fits} | {carrying} | {:.1} | {of_fp32} |",
            v.id.label, v.reward.mean
        );
    }
}

fn markdown(r: &Report, filmstrip: bool) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# tinydt run: preset `{}`, seed {}\n", r.preset, r.seed);
    let _ = writeln!(
        s,
        "Gaits kept: {}. Every policy below ran on the same {} randomised evaluation episodes. \
         Variants run through dt-runtime (the deployable path). Sizes are the bytes of each `.tdt` \
         file against the fp32 safetensors checkpoint ({} bytes); the paper's sizes were fp32 \
         pickles, so its reductions are not comparable byte for byte.\n",
        serde_json::to_string(&r.gaits).unwrap_or_default(),
        r.expert.reward.n,
        or_null(r.fp32_safetensors_bytes)
    );
    let _ = writeln!(
        s,
        "Reward: {} (`--reward {}`).\n",
        match r.reward {
            dt_sim::RewardKind::Paper => "the paper's equation 1",
            dt_sim::RewardKind::Forward => "forward: speed along the starting heading, sideways speed and turning charged, the paper's vertical, tilt and smoothness terms kept",
        },
        r.reward.name()
    );
    results_table(&mut s, r);
    if let Some(c) = &r.conditioning {
        conditioning_section(&mut s, c);
    }
    movement_tables(&mut s, r);
    if let Some(study) = &r.seed_study {
        seed_study_section(&mut s, study, r);
    }
    board_section(&mut s, r);
    let _ = writeln!(s, "\n## Plots\n");
    let _ = writeln!(s, "Return per bit width (the paper's Fig. 2):\n\n![reward per bit width](plots/reward_per_bits.svg)\n");
    let _ = writeln!(s, "Quantization and pruning combined (Fig. 3):\n\n![reward per combination](plots/reward_per_combination.svg)\n");
    let _ = writeln!(
        s,
        "Size reduction (Fig. 4):\n\n![size reduction](plots/size_reduction.svg)\n"
    );
    let _ = writeln!(
        s,
        "Return and forward speed per policy, and the return split by the reward's terms:\n\n![return and forward speed](plots/return_and_speed.svg)\n\n![reward terms](plots/reward_terms.svg)\n"
    );
    let _ = writeln!(
        s,
        "Training loss:\n\n![training loss](plots/training_loss.svg)\n"
    );
    if r.conditioning.is_some() {
        let _ = writeln!(s, "Achieved against target return (the DT paper's figure), with the demonstrations' returns below:\n\n![conditioning](plots/conditioning.svg)\n");
    }
    if filmstrip {
        let _ = writeln!(s, "One evaluation episode from the side, expert beside fp32 beside Q4 (Fig. 1):\n\n![filmstrip](plots/filmstrip.svg)\n");
    }
    let _ = writeln!(
        s,
        "## Time per stage\n\n| stage | seconds | |\n|---|---|---|"
    );
    for st in &r.stages {
        let _ = writeln!(
            s,
            "| {} | {:.1} | {} |",
            st.name,
            st.seconds,
            if st.skipped {
                "up to date, skipped this run"
            } else {
                ""
            }
        );
    }
    let _ = writeln!(s, "\nTotal this run: {:.1} s.\n", r.total_seconds);
    let _ = writeln!(
        s,
        "## Files\n\n- `config.toml`: the resolved configuration of this run\n- `demos/`: the demonstrations (MCAP, open in Foxglove with `assets/foxglove-layout.json`)\n- `models/`: `dt.safetensors` (+ `config.json`, loads in transformers), `bc.safetensors`, one `.tdt` per variant, `variants.json`, `train.json`\n- `eval/`: per-policy results (`NAME.json`, every episode) and evaluation episodes of the expert, fp32 and Q4 as MCAP"
    );
    s
}

/// A few lines for the terminal.
pub fn summary(r: &Report) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<10} {:>10} {:>9} {:>10} {:>9}",
        "policy", "bytes", "reduction", "return", "falls"
    );
    for (name, v) in [(EXPERT, &r.expert), (BC, &r.bc)] {
        let _ = writeln!(
            s,
            "{:<10} {:>10} {:>9} {:>10} {:>8.1}%",
            name,
            "",
            "",
            one(v.reward.mean),
            100.0 * v.fall_rate
        );
    }
    for v in &r.variants {
        let _ = writeln!(
            s,
            "{:<10} {:>10} {:>8.1}% {:>10} {:>8.1}%",
            v.id.label,
            v.size.file_bytes,
            100.0 * v.size.size_reduction,
            one(v.reward.mean),
            100.0 * v.fall_rate
        );
    }
    let times: Vec<String> = r
        .stages
        .iter()
        .map(|t| format!("{} {:.1} s", t.name, t.seconds))
        .collect();
    let _ = write!(
        s,
        "stages: {}; total {:.1} s",
        times.join(", "),
        r.total_seconds
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::records::read_json;

    /// Fixed records (a quick run's, four episodes kept per policy) and fixed times in,
    /// `report.json` and `report.md` out, byte for byte as the golden files say: the report's
    /// layout and numbers cannot drift unnoticed. A change that means to alter the report
    /// updates the golden files (the failing run writes `*.actual` beside them).
    #[test]
    fn a_spread_is_the_mean_and_students_interval() {
        let s = Spread::of(vec![10.0, 12.0, 14.0]);
        assert_eq!(s.mean, 12.0);
        // s = 2, n = 3, t(2) = 4.303: ± 4.303 · 2 / √3.
        let half = 4.303 * 2.0 / 3f64.sqrt();
        assert!((s.high - 12.0 - half).abs() < 1e-9 && (12.0 - s.low - half).abs() < 1e-9);
        assert_eq!(s.range(), 4.0);
        let one = Spread::of(vec![5.0]);
        assert_eq!((one.low, one.mean, one.high), (5.0, 5.0, 5.0));
    }

    #[test]
    fn the_report_matches_its_golden_files() {
        let golden = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/report");
        let cfg = PipelineConfig::preset("quick").unwrap();
        let all = crate::catalogue::variants(&cfg);
        let gaits: GaitsRecord = read_json(&golden.join("gaits.json")).unwrap();
        let records: Vec<VariantRecord> = read_json(&golden.join("variants.json")).unwrap();
        let names = ["expert", "bc"]
            .into_iter()
            .map(String::from)
            .chain(all.iter().map(|v| v.name.clone()));
        let evals: Vec<EvalRecord> = names
            .map(|n| read_json(&golden.join("eval").join(format!("{n}.json"))).unwrap())
            .collect();
        let conditioning: ConditioningRecord =
            read_json(&golden.join("eval/conditioning.json")).unwrap();
        let parts = Parts {
            cfg: &cfg,
            gaits: &gaits,
            variants: &all,
            records: &records,
            evals: &evals,
            conditioning: Some(&conditioning),
            imu: dt_sim::ImuVelocity::Estimated,
            reward: dt_sim::RewardKind::Paper,
            draws: &[],
        };
        let stages: Vec<StageTime> = crate::stage::Stage::ALL
            .iter()
            .enumerate()
            .map(|(i, stage)| StageTime {
                name: stage.name().to_string(),
                seconds: 1.5 * i as f64,
                skipped: i == 1,
            })
            .collect();
        let dir = std::env::temp_dir().join(format!("tinydt-report-golden-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let drawn = draw(&dir, &parts).unwrap();
        write(&dir, &parts, drawn, &stages, 42.0).unwrap();
        let mut differ = Vec::new();
        for name in ["report.json", "report.md"] {
            let got = std::fs::read(dir.join(name)).unwrap();
            let want = std::fs::read(golden.join(name)).unwrap_or_default();
            if got != want {
                std::fs::write(golden.join(format!("{name}.actual")), &got).unwrap();
                differ.push(name);
            }
        }
        std::fs::remove_dir_all(&dir).unwrap();
        assert!(
            differ.is_empty(),
            "{differ:?} differ from tests/golden/report (see *.actual)"
        );
    }
}
