//! Choosing the experts: every candidate gait over randomised episodes, scored on stability,
//! reward, forward progress and similarity to Bittle's own gaits.

use std::sync::Arc;

use dt_sim::{episode_seed, roll_pitch, run_episode, Env, EnvConfig, RobotModel};
use serde::{Deserialize, Serialize};

use crate::error::ExpertError;
use crate::expert::{Command, Expert};
use crate::gait::{Gait, GaitKind};

/// One episode of one candidate (what a shard of gait selection keeps).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GaitOutcome {
    /// The candidate.
    pub gait: GaitKind,
    /// The episode's index in the run.
    pub index: usize,
    /// It fell.
    pub fell: bool,
    /// Variance of roll plus that of pitch (rad²).
    pub roll_pitch_variance: f64,
    /// Its return.
    pub episode_return: f64,
    /// Forward speed (m/s).
    pub forward_speed: f64,
    /// Stride the command maps to (m).
    pub stride: f32,
}

/// How a candidate did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GaitScore {
    /// The gait.
    pub gait: GaitKind,
    /// Episodes run.
    pub episodes: usize,
    /// Fraction that fell.
    pub fall_rate: f64,
    /// Mean over episodes of the variance of roll plus that of pitch (rad²).
    pub roll_pitch_variance: f64,
    /// Mean return.
    pub mean_return: f64,
    /// Mean forward speed (m/s).
    pub forward_speed: f64,
    /// Stride the command maps to (m).
    pub stride: f32,
    /// 0–1: closeness of stroke, lift and period to the nearest of Bittle's stock gaits, halved
    /// for gaits Bittle's firmware does not have (pace, pronk).
    pub similarity: f64,
    /// The combined score (see [`select`]).
    pub score: f64,
    /// Among the kept experts.
    pub selected: bool,
}

/// Gait selection's similarity: [`dt_sim::stock_gait_similarity`] of the commanded stride,
/// step height and period, halved for gaits Bittle's firmware does not have (pace, pronk).
fn similarity(gait: &Gait, stride: f32) -> f64 {
    let best = dt_sim::stock_gait_similarity(stride, gait.step_height, gait.period);
    if matches!(gait.kind, GaitKind::Pace | GaitKind::Pronk) {
        0.5 * best
    } else {
        best
    }
}

fn variance(v: &[f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let m = v.iter().sum::<f64>() / v.len() as f64;
    v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / v.len() as f64
}

/// A candidate's episodes summed up (its score is set later, against the others').
fn summarize(g: GaitKind, outcomes: &[GaitOutcome]) -> GaitScore {
    let mine: Vec<_> = outcomes.iter().filter(|o| o.gait == g).collect();
    let n = mine.len().max(1) as f64;
    let mean = |f: fn(&GaitOutcome) -> f64| mine.iter().map(|o| f(o)).sum::<f64>() / n;
    let stride = mine.first().map_or(0.0, |o| o.stride);
    GaitScore {
        gait: g,
        episodes: mine.len(),
        fall_rate: mine.iter().filter(|o| o.fell).count() as f64 / n,
        roll_pitch_variance: mean(|o| o.roll_pitch_variance),
        mean_return: mean(|o| o.episode_return),
        forward_speed: mean(|o| o.forward_speed),
        stride,
        similarity: similarity(&g.gait(), stride),
        score: 0.0,
        selected: false,
    }
}

/// How gait selection runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SelectConfig {
    /// Commanded forward speed (m/s). Default 0.2.
    pub velocity: f32,
    /// Randomised episodes per candidate. Default 10.
    pub episodes: usize,
    /// Run seed (episode `i` of every candidate uses the same derived seed). Default 0.
    pub seed: u64,
    /// Worker threads (0: every core). Results do not depend on it. Default 0.
    pub threads: usize,
    /// How many gaits to keep. Default 2.
    pub keep: usize,
}

impl Default for SelectConfig {
    fn default() -> Self {
        SelectConfig {
            velocity: 0.2,
            episodes: 10,
            seed: 0,
            threads: 0,
            keep: 2,
        }
    }
}

/// Runs every candidate at `cfg.velocity` (m/s) for `cfg.episodes` randomised episodes each
/// (the same seeds for every candidate) and scores them: see [`score_gaits`].
pub fn select(
    model: &Arc<RobotModel>,
    env_config: &EnvConfig,
    cfg: &SelectConfig,
) -> Result<Vec<GaitScore>, ExpertError> {
    let outcomes = gait_outcomes(model, env_config, cfg, 0..cfg.episodes)?;
    Ok(score_gaits(cfg, &outcomes))
}

/// Every candidate's episodes `range` of the run `cfg` (one shard of [`select`]), in
/// candidate order, then index order.
pub fn gait_outcomes(
    model: &Arc<RobotModel>,
    env_config: &EnvConfig,
    cfg: &SelectConfig,
    range: std::ops::Range<usize>,
) -> Result<Vec<GaitOutcome>, ExpertError> {
    let SelectConfig {
        velocity,
        seed,
        threads,
        ..
    } = *cfg;
    let jobs: Vec<(GaitKind, usize)> = GaitKind::ALL
        .iter()
        .flat_map(|g| range.clone().map(move |i| (*g, i)))
        .collect();
    dt_sim::map_indexed(
        threads,
        jobs.len(),
        || Env::new(model.clone(), env_config.clone()),
        |env, job| {
            let (gait, i) = jobs[job];
            let env = env
                .as_mut()
                .map_err(|e| ExpertError::Command(e.to_string()))?;
            let seed = episode_seed(seed, i as u64);
            let command = Command {
                gait: gait.gait(),
                velocity,
                action_noise: 0.0,
                seed,
            };
            let mut expert = Expert::new(model, command)?.paced_for(env_config.servo.max_speed)?;
            let stride = expert.stride();
            let (mut rolls, mut pitches) = (Vec::new(), Vec::new());
            let r = run_episode(env, &mut expert, i, seed, &mut |_, t| {
                let (roll, pitch) = roll_pitch(t.step.info.base_orientation);
                rolls.push(roll);
                pitches.push(pitch);
            })?;
            Ok::<_, ExpertError>(GaitOutcome {
                gait,
                index: i,
                fell: r.fell,
                roll_pitch_variance: variance(&rolls) + variance(&pitches),
                episode_return: r.episode_return,
                forward_speed: r.forward_speed,
                stride,
            })
        },
    )
}

/// Scores the candidates from their `outcomes` (in candidate order, then index order, as
/// [`gait_outcomes`] gives them; shards' outcomes sorted so give the same scores):
/// `score = 0.4·stability + 0.3·reward + 0.3·similarity`, where stability is
/// `(1 − fall_rate) / (1 + var/0.01)`, reward the mean return over the best candidate's, and a
/// candidate slower than 0.03 m/s forward gets a fifth of its score (it does not walk). The
/// best `cfg.keep` are marked selected. Results are sorted best first.
pub fn score_gaits(cfg: &SelectConfig, outcomes: &[GaitOutcome]) -> Vec<GaitScore> {
    let mut scores: Vec<GaitScore> = GaitKind::ALL
        .iter()
        .map(|&g| summarize(g, outcomes))
        .collect();
    let best_return = scores.iter().map(|s| s.mean_return).fold(1e-9, f64::max);
    for s in scores.iter_mut() {
        let stability = (1.0 - s.fall_rate) / (1.0 + s.roll_pitch_variance / 0.01);
        let mut score = 0.4 * stability + 0.3 * (s.mean_return / best_return) + 0.3 * s.similarity;
        if s.forward_speed < 0.03 {
            score *= 0.2;
        }
        s.score = score;
    }
    scores.sort_by(|a, b| b.score.total_cmp(&a.score).then(a.gait.cmp(&b.gait)));
    for s in scores.iter_mut().take(cfg.keep) {
        s.selected = true;
    }
    scores
}
