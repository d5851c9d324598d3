//! Does the decision transformer obey its target return? The original DT paper's check
//! (the return achieved against the return asked for, across the demonstrations' range), and
//! two probes of the return token on held-out demonstration windows: how much the action
//! moves with the token, and how much the action loss rises when the tokens are shuffled
//! between windows (if it does not, the model never needed them).

use std::path::Path;

use dt_model::Dataset;
use dt_runtime::{Context, Model, Trajectory};
use dt_sim::{quantile, EvalConfig, EvalSummary, Rng};
use serde::{Deserialize, Serialize};

use crate::error::{EvalError, Result};
use crate::{evaluate, PolicyRun, Watch};

/// The demonstrations' returns a sweep spans.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DemoReturns {
    /// 10th percentile.
    pub p10: f64,
    /// 90th percentile.
    pub p90: f64,
    /// The best.
    pub best: f64,
    /// Every episode's return, in index order.
    pub returns: Vec<f64>,
}

impl DemoReturns {
    /// The returns of `returns` (at least one).
    pub fn of(returns: Vec<f64>) -> Result<DemoReturns> {
        let mut sorted = returns.clone();
        if sorted.is_empty() || sorted.iter().any(|r| !r.is_finite()) {
            return Err(EvalError::invalid(
                "no finite demonstration return to sweep over",
            ));
        }
        sorted.sort_by(f64::total_cmp);
        Ok(DemoReturns {
            p10: quantile(&sorted, 0.1),
            p90: quantile(&sorted, 0.9),
            best: sorted[sorted.len() - 1],
            returns,
        })
    }

    /// The returns in `dir/dataset.json` (written by `tinydt collect`).
    pub fn read(dir: &Path) -> Result<DemoReturns> {
        let index = dt_expert::DatasetIndex::read(dir)?;
        DemoReturns::of(index.episodes.iter().map(|e| e.episode_return).collect())
            .map_err(|e| EvalError::file(dir.join("dataset.json"), e))
    }

    /// `n` (at least 2) targets evenly from the 10th to the 90th percentile, then the best
    /// demonstration and 1.25 times it (past the data: a policy should not collapse there).
    pub fn targets(&self, n: usize) -> Vec<f64> {
        let n = n.max(2);
        let mut t: Vec<f64> = (0..n)
            .map(|i| self.p10 + (self.p90 - self.p10) * i as f64 / (n - 1) as f64)
            .collect();
        t.extend([self.best, 1.25 * self.best]);
        t
    }

    /// Whether `target` lies in the 10th–90th percentile range (a little slack for rounding).
    pub fn in_range(&self, target: f64) -> bool {
        let eps = 1e-9 * (1.0 + self.p90.abs());
        target >= self.p10 - eps && target <= self.p90 + eps
    }
}

/// One target of a sweep and what the policy achieved there.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepPoint {
    /// The target return asked for.
    pub target: f64,
    /// Mean return achieved.
    pub achieved: f64,
    /// Its standard deviation over the episodes.
    pub achieved_std: f64,
    /// Mean forward speed (m/s).
    pub forward_speed: f64,
    /// Fraction of episodes that fell.
    pub fall_rate: f64,
    /// Whether the target is within the demonstrations' 10th–90th percentile.
    pub in_range: bool,
}

/// The return token's probes on demonstration windows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TokenProbe {
    /// Windows probed.
    pub windows: usize,
    /// Mean |Δaction| (rad, over joints and windows) per unit of the normalised return token,
    /// from ±0.1 around each window's own tokens.
    pub sensitivity: f64,
    /// Mean squared action error (rad²) with each window's own tokens.
    pub loss: f64,
    /// The same with every window's tokens taken from another window.
    pub loss_shuffled: f64,
}

/// A policy's conditioning: the sweep and what it says.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Conditioning {
    /// The policy's name in the run (`fp32`, `q4`) or its file.
    pub policy: String,
    /// Episodes per target (the same seeds at every target).
    pub episodes: usize,
    /// Every target, in order.
    pub points: Vec<SweepPoint>,
    /// Spearman's rank correlation of achieved against target over the in-range targets
    /// (none when either side is constant or there are fewer than two).
    pub spearman: Option<f64>,
    /// Mean |achieved − target| over the in-range targets.
    pub mean_abs_error: f64,
    /// That as a fraction of the 10th–90th percentile range.
    pub error_fraction: f64,
    /// The best mean return over all targets, and the target that gave it.
    pub best: (f64, f64),
    /// The return token's probes (when windows were given).
    pub probe: Option<TokenProbe>,
}

impl Conditioning {
    /// The statistics of `points` against `demos`.
    pub fn of(
        policy: &str,
        episodes: usize,
        points: Vec<SweepPoint>,
        demos: &DemoReturns,
        probe: Option<TokenProbe>,
    ) -> Conditioning {
        let inside: Vec<&SweepPoint> = points.iter().filter(|p| p.in_range).collect();
        let x: Vec<f64> = inside.iter().map(|p| p.target).collect();
        let y: Vec<f64> = inside.iter().map(|p| p.achieved).collect();
        let mae = inside
            .iter()
            .map(|p| (p.achieved - p.target).abs())
            .sum::<f64>()
            / inside.len().max(1) as f64;
        let range = (demos.p90 - demos.p10).max(1e-9);
        let best = points.iter().map(|p| (p.achieved, p.target)).fold(
            (f64::NEG_INFINITY, f64::NAN),
            |a, b| if b.0 > a.0 { b } else { a },
        );
        Conditioning {
            policy: policy.to_string(),
            episodes,
            spearman: Some(spearman(&x, &y)).filter(|r| r.is_finite()),
            mean_abs_error: mae,
            error_fraction: mae / range,
            best,
            points,
            probe,
        }
    }
}

impl Conditioning {
    /// Spearman's correlation to two decimals, or `–` when undefined.
    pub fn spearman_label(&self) -> String {
        self.spearman.map_or("–".into(), |r| format!("{r:.2}"))
    }
}

/// Ranks of `v` from 1, ties sharing their mean rank.
fn ranks(v: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..v.len()).collect();
    order.sort_by(|a, b| v[*a].total_cmp(&v[*b]));
    let mut r = vec![0.0; v.len()];
    let mut i = 0;
    while i < order.len() {
        let mut j = i;
        while j + 1 < order.len() && v[order[j + 1]] == v[order[i]] {
            j += 1;
        }
        let mean = (i + j) as f64 / 2.0 + 1.0;
        for k in &order[i..=j] {
            r[*k] = mean;
        }
        i = j + 1;
    }
    r
}

/// Spearman's rank correlation (Pearson's of the ranks); NaN when either side is constant or
/// there are fewer than two points.
pub fn spearman(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len().min(y.len());
    if n < 2 {
        return f64::NAN;
    }
    let (rx, ry) = (ranks(&x[..n]), ranks(&y[..n]));
    let m = (n as f64 + 1.0) / 2.0;
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in rx.iter().zip(&ry) {
        sxy += (a - m) * (b - m);
        sxx += (a - m).powi(2);
        syy += (b - m).powi(2);
    }
    sxy / (sxx * syy).sqrt()
}

/// Evaluates `what` (a decision transformer) at every target of `targets` on the episodes of
/// `config` (the same seeds at each), calling `on_done` after each episode.
pub fn sweep(
    robot: &RobotEnv<'_>,
    config: EvalConfig,
    what: &PolicyRun,
    targets: &[f64],
    demos: &DemoReturns,
    on_done: &(dyn Fn() + Sync),
) -> Result<Vec<SweepPoint>> {
    targets
        .iter()
        .map(|&target| {
            let run = what.at(target as f32);
            let done = |_: &dt_sim::EpisodeResult| on_done();
            let results = evaluate(robot.model, robot.env, config, &run, Watch::done(&done))?;
            let s = EvalSummary::of(&results);
            Ok(SweepPoint {
                target,
                achieved: s.reward.mean,
                achieved_std: s.reward.std,
                forward_speed: s.forward_speed.mean,
                fall_rate: s.fall_rate,
                in_range: demos.in_range(target),
            })
        })
        .collect()
}

/// The robot a measurement runs on: its model and environment.
#[derive(Debug, Clone, Copy)]
pub struct RobotEnv<'a> {
    /// The robot.
    pub model: &'a std::sync::Arc<dt_sim::RobotModel>,
    /// Its environment (randomisation, servos, IMU).
    pub env: &'a dt_sim::EnvConfig,
}

/// What a conditioning measurement sweeps and probes.
#[derive(Debug, Clone)]
pub struct Measurement<'a> {
    /// The decision transformer.
    pub what: &'a PolicyRun,
    /// Its name in the run (`fp32`, `q4`) or its file.
    pub name: &'a str,
    /// The demonstrations' returns, which set the targets.
    pub demos: &'a DemoReturns,
    /// Targets evenly from the 10th to the 90th percentile (then the best and 1.25 × it).
    pub targets: usize,
    /// Held-out episodes to probe the return token on (a blob only), and the shuffle's seed.
    pub probe_on: Option<(Vec<Trajectory>, u64)>,
}

/// A policy's conditioning: `m.what` swept over `m.demos.targets(m.targets)` on the episodes
/// of `config`, and, with `m.probe_on`, the return token's probe of its blob. `on_done` is
/// called after each sweep episode.
pub fn measure(
    robot: &RobotEnv<'_>,
    config: EvalConfig,
    m: Measurement<'_>,
    on_done: &(dyn Fn() + Sync),
) -> Result<Conditioning> {
    let points = sweep(
        robot,
        config,
        m.what,
        &m.demos.targets(m.targets),
        m.demos,
        on_done,
    )?;
    let token =
        match (m.probe_on, &m.what.spec) {
            (Some((episodes, seed)), crate::PolicySpec::Blob { path, .. }) => {
                let bytes = crate::load::read_blob(path)?;
                let blob = crate::load::parse_blob(path, &bytes)?;
                Some(probe(&blob, episodes, PROBE_WINDOWS, seed)?)
            }
            (Some(_), _) => return Err(EvalError::invalid(
                "the return token is probed on a .tdt blob (the deployable path), not a checkpoint",
            )),
            (None, _) => None,
        };
    Ok(Conditioning::of(
        m.name,
        config.episodes,
        points,
        m.demos,
        token,
    ))
}

/// Windows the return-token probe reads (evenly spaced through the held-out episodes).
pub const PROBE_WINDOWS: usize = 400;

/// One probe window: trajectory `traj`, ending at step `end` (a full context of K steps).
#[derive(Debug, Clone, Copy)]
struct WindowAt {
    traj: usize,
    end: usize,
}

/// The raw context of a window, with the return tokens `tokens` (K values).
struct Raw {
    states: Vec<f32>,
    actions: Vec<f32>,
    tokens: Vec<f32>,
    timesteps: Vec<u32>,
    target: Vec<f32>,
}

fn raw_window(model: &Model<'_>, data: &Dataset, w: WindowAt) -> Raw {
    let c = model.config();
    let (k, sd, ad) = (c.context, c.state_dim, c.act_dim);
    let t = &data.trajectories()[w.traj];
    let first = w.end + 1 - k;
    Raw {
        states: t.states[first * sd..(w.end + 1) * sd].to_vec(),
        actions: t.actions[first * ad..w.end * ad].to_vec(),
        tokens: (first..=w.end)
            .map(|s| data.return_token(w.traj, s, c.return_horizon, c.max_ep_len))
            .collect(),
        timesteps: (first..=w.end)
            .map(|s| s.min(c.max_ep_len - 1) as u32)
            .collect(),
        target: t.actions[w.end * ad..(w.end + 1) * ad].to_vec(),
    }
}

/// Window i takes the tokens of window `partners(n, seed)[i]`: a seeded shuffle, never itself
/// (when there are two windows or more).
fn partners(n: usize, seed: u64) -> Vec<usize> {
    let mut partner: Vec<usize> = (0..n).collect();
    let mut rng = Rng::new(seed, 0x0070_726f_6265);
    for i in (1..n).rev() {
        let j = ((rng.uniform(0.0, 1.0) * (i + 1) as f32) as usize).min(i);
        partner.swap(i, j);
    }
    for (i, p) in partner.iter_mut().enumerate() {
        if *p == i {
            *p = (i + 1) % n;
        }
    }
    partner
}

/// The probes of `model` on up to `max_windows` full windows of `episodes` (held-out
/// demonstrations), evenly spaced through each episode; the shuffle is seeded by `seed`.
pub fn probe(
    model: &Model<'_>,
    episodes: Vec<Trajectory>,
    max_windows: usize,
    seed: u64,
) -> Result<TokenProbe> {
    let c = *model.config();
    let data = Dataset::new(episodes, c.state_dim, c.act_dim)?;
    let k = c.context;
    let all: Vec<WindowAt> = data
        .trajectories()
        .iter()
        .enumerate()
        .flat_map(|(traj, t)| (k - 1..t.len()).map(move |end| WindowAt { traj, end }))
        .collect();
    if all.is_empty() {
        return Err(EvalError::invalid(format!(
            "no episode is long enough for a window of {k} steps"
        )));
    }
    let stride = all.len().div_ceil(max_windows.max(1));
    let windows: Vec<Raw> = all
        .iter()
        .step_by(stride)
        .map(|w| raw_window(model, &data, *w))
        .collect();
    let n = windows.len();
    let partner = partners(n, seed);
    let mut scratch = vec![0.0; model.scratch_len()];
    let mut act = |w: &Raw, tokens: &[f32]| -> Result<Vec<f32>> {
        let ctx = Context {
            states: &w.states,
            actions: &w.actions,
            returns_to_go: tokens,
            timesteps: &w.timesteps,
        };
        let mut a = vec![0.0; c.act_dim];
        model.infer(&ctx, &mut scratch, &mut a)?;
        Ok(a)
    };
    let sq = |a: &[f32], b: &[f32]| -> f64 {
        a.iter()
            .zip(b)
            .map(|(x, y)| ((x - y) as f64).powi(2))
            .sum::<f64>()
            / a.len() as f64
    };
    let delta = 0.1 * c.return_scale;
    let (mut sens, mut loss, mut shuffled) = (0.0, 0.0, 0.0);
    for (i, w) in windows.iter().enumerate() {
        let own = act(w, &w.tokens)?;
        let up: Vec<f32> = w.tokens.iter().map(|r| r + delta).collect();
        let down: Vec<f32> = w.tokens.iter().map(|r| r - delta).collect();
        let (hi, lo) = (act(w, &up)?, act(w, &down)?);
        sens += hi
            .iter()
            .zip(&lo)
            .map(|(a, b)| (a - b).abs() as f64)
            .sum::<f64>()
            / c.act_dim as f64
            / 0.2;
        loss += sq(&own, &w.target);
        shuffled += sq(&act(w, &windows[partner[i]].tokens)?, &w.target);
    }
    let n = n as f64;
    Ok(TokenProbe {
        windows: windows.len(),
        sensitivity: sens / n,
        loss: loss / n,
        loss_shuffled: shuffled / n,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_window_takes_another_windows_tokens() {
        for n in [2, 3, 10, 401] {
            let p = partners(n, 7);
            assert!(p.iter().enumerate().all(|(i, j)| i != *j && *j < n), "{n}");
            assert_eq!(p, partners(n, 7), "seeded");
        }
        assert_eq!(partners(1, 7), vec![0]);
    }

    #[test]
    fn spearman_ranks_with_ties() {
        assert_eq!(spearman(&[1.0, 2.0, 3.0], &[10.0, 20.0, 30.0]), 1.0);
        assert_eq!(spearman(&[1.0, 2.0, 3.0], &[3.0, 2.0, 1.0]), -1.0);
        // scipy.stats.spearmanr([1,2,3,4],[1,3,2,2]) = 1/sqrt(10) = 0.316228 (ties at 2.5).
        let r = spearman(&[1.0, 2.0, 3.0, 4.0], &[1.0, 3.0, 2.0, 2.0]);
        assert!((r - 0.1f64.sqrt()).abs() < 1e-12, "{r}");
        assert!(spearman(&[1.0, 2.0], &[5.0, 5.0]).is_nan());
        assert!(spearman(&[1.0], &[1.0]).is_nan());
    }

    #[test]
    fn targets_span_the_demonstrations_and_pass_the_best() {
        let d = DemoReturns::of((0..=100).map(|i| i as f64).collect()).unwrap();
        assert_eq!((d.p10, d.p90, d.best), (10.0, 90.0, 100.0));
        let t = d.targets(5);
        assert_eq!(t, vec![10.0, 30.0, 50.0, 70.0, 90.0, 100.0, 125.0]);
        assert!(d.in_range(10.0) && d.in_range(90.0) && !d.in_range(100.0));
        assert!(DemoReturns::of(vec![]).is_err());
        assert!(DemoReturns::of(vec![f64::NAN]).is_err());
    }

    #[test]
    fn statistics_use_the_in_range_targets_only() {
        let d = DemoReturns::of((0..=100).map(|i| i as f64).collect()).unwrap();
        let point = |target: f64, achieved: f64| SweepPoint {
            target,
            achieved,
            achieved_std: 0.0,
            forward_speed: 0.0,
            fall_rate: 0.0,
            in_range: d.in_range(target),
        };
        let points = vec![
            point(10.0, 20.0),
            point(50.0, 40.0),
            point(90.0, 90.0),
            point(125.0, 0.0),
        ];
        let c = Conditioning::of("x", 3, points, &d, None);
        assert_eq!(c.spearman, Some(1.0));
        assert!((c.mean_abs_error - 20.0 / 3.0).abs() < 1e-9);
        assert!((c.error_fraction - 20.0 / 3.0 / 80.0).abs() < 1e-9);
        assert_eq!(c.best, (90.0, 90.0));
    }
}
