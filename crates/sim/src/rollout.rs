//! Running episodes: one at a time with an observer, or many in parallel for evaluation.

use std::sync::Arc;

use crate::env::{Action, Env, EnvConfig, State, Step, StepInfo};
use crate::error::SimError;
use crate::metrics::{yaw, GaitMetrics, GaitTracker, RewardTerms};
use crate::parallel::{map_indexed, PoolError, Threads};
use crate::policy::{BatchPolicy, EachEpisode, History, Policy, PolicyError};
use crate::rng::episode_seed;
use crate::robot::RobotModel;
use crate::stats::Summary;

/// The outcome of one episode.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct EpisodeResult {
    /// Index of the episode in its run.
    pub index: usize,
    /// Its seed.
    pub seed: u64,
    /// Sum of rewards (`return` when serialized).
    #[cfg_attr(feature = "serde", serde(rename = "return"))]
    pub episode_return: f64,
    /// Control steps taken.
    pub length: usize,
    /// Ended by a fall.
    pub fell: bool,
    /// Horizontal distance from start to end (m).
    pub distance: f64,
    /// Displacement along the initial heading divided by the episode's duration (m/s).
    pub forward_speed: f64,
    /// Displacement across the initial heading, left positive (m).
    pub lateral_drift: f64,
    /// Final heading minus the initial one, in (−π, π] (rad).
    pub heading_change: f64,
    /// The return split by the reward's terms.
    pub terms: RewardTerms,
    /// How it walked.
    pub gait: GaitMetrics,
    /// Root mean square over the steps of the on-board velocity estimate's error against the
    /// true body-frame velocity, ‖v̂ − v‖ (m/s), whichever velocity the state carried.
    #[cfg_attr(feature = "serde", serde(default))]
    pub velocity_error: f64,
}

/// Why an episode could not be run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum RolloutError {
    /// The simulation failed.
    #[error("episode {index} (seed {seed}): {source}")]
    Sim {
        index: usize,
        seed: u64,
        source: SimError,
    },
    /// The policy failed.
    #[error("episode {index} (seed {seed}): {source}")]
    Policy {
        index: usize,
        seed: u64,
        source: PolicyError,
    },
    /// The worker pool could not be started.
    #[error(transparent)]
    Pool(#[from] PoolError),
}

/// One transition, as an observer sees it.
#[derive(Debug, Clone, Copy)]
pub struct Transition<'a> {
    /// The state the action was chosen in.
    pub state: &'a State,
    /// Ground truth when that state was observed (before the action).
    pub before: &'a StepInfo,
    /// The action.
    pub action: &'a Action,
    /// What the step returned.
    pub step: &'a Step,
}

/// An episode under way: its identity, where it started and what its policy has seen.
struct Episode {
    index: usize,
    seed: u64,
    start: [f32; 3],
    yaw: f32,
    history: History,
    episode_return: f64,
    terms: RewardTerms,
    gait: GaitTracker,
    start_heading: f64,
    /// Σ ‖v̂ − v‖² over the steps.
    velocity_error: f64,
}

impl Episode {
    /// Resets `env` to episode `index` of seed `seed`.
    fn begin(env: &mut Env, index: usize, seed: u64) -> Episode {
        let first = env.reset(seed);
        Episode {
            index,
            seed,
            start: env.info().base_position,
            yaw: env.episode().yaw,
            history: History {
                states: vec![first],
                actions: Vec::new(),
                rewards: Vec::new(),
                dt: env.config().control_dt(),
            },
            episode_return: 0.0,
            terms: RewardTerms::default(),
            gait: GaitTracker::new(env.model().clone(), env.config().control_dt()),
            start_heading: yaw(env.info().base_orientation),
            velocity_error: 0.0,
        }
    }

    fn policy_error(&self, source: PolicyError) -> RolloutError {
        RolloutError::Policy {
            index: self.index,
            seed: self.seed,
            source,
        }
    }

    /// Takes `action` in `env`, tells `observe`, and returns the result if the episode ended.
    fn advance(
        &mut self,
        env: &mut Env,
        action: Action,
        observe: &mut dyn FnMut(&Env, Transition<'_>),
    ) -> Result<Option<EpisodeResult>, RolloutError> {
        let before = *env.info();
        let step = env.step(&action).map_err(|source| RolloutError::Sim {
            index: self.index,
            seed: self.seed,
            source,
        })?;
        self.episode_return += step.reward as f64;
        self.terms.add(&step.terms, step.reward);
        self.gait.add(&action, &step);
        let (estimate, truth) = (
            env.estimated_velocity(),
            step.info.imu_truth.linear_velocity,
        );
        self.velocity_error += (0..3)
            .map(|i| ((estimate[i] - truth[i]) as f64).powi(2))
            .sum::<f64>();
        let history = &mut self.history;
        let state = *history.states.last().expect("history starts with a state");
        observe(
            env,
            Transition {
                state: &state,
                before: &before,
                action: &action,
                step: &step,
            },
        );
        history.actions.push(action);
        history.rewards.push(step.reward);
        history.states.push(step.observation);
        if !step.done {
            return Ok(None);
        }
        let end = step.info.base_position;
        let (dx, dy) = (
            (end[0] - self.start[0]) as f64,
            (end[1] - self.start[1]) as f64,
        );
        let duration = history.actions.len() as f64 * history.dt as f64;
        let (sin, cos) = (self.yaw as f64).sin_cos();
        let along = dx * cos + dy * sin;
        let turned = yaw(step.info.base_orientation) - self.start_heading;
        let pi = std::f64::consts::PI;
        Ok(Some(EpisodeResult {
            index: self.index,
            seed: self.seed,
            episode_return: self.episode_return,
            length: history.actions.len(),
            fell: step.info.fell,
            distance: (dx * dx + dy * dy).sqrt(),
            forward_speed: along / duration,
            lateral_drift: dy * cos - dx * sin,
            heading_change: pi - (pi - turned).rem_euclid(2.0 * pi),
            terms: self.terms,
            gait: self.gait.finish(),
            velocity_error: (self.velocity_error / history.actions.len() as f64).sqrt(),
        }))
    }
}

/// Runs one episode of `policy` on `env` from `seed`, calling `observe` after every step.
pub fn run_episode(
    env: &mut Env,
    policy: &mut dyn Policy,
    index: usize,
    seed: u64,
    observe: &mut dyn FnMut(&Env, Transition<'_>),
) -> Result<EpisodeResult, RolloutError> {
    let mut episode = Episode::begin(env, index, seed);
    loop {
        let action = policy
            .act(&episode.history)
            .map_err(|e| episode.policy_error(e))?;
        if let Some(result) = episode.advance(env, action, observe)? {
            return Ok(result);
        }
    }
}

/// How many episodes to run and where.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvalConfig {
    /// Number of episodes.
    pub episodes: usize,
    /// Index of the first: the run is episodes `first .. first + episodes` of `seed`'s
    /// sequence (a shard of a larger run gives exactly that run's results for its indices).
    pub first: usize,
    /// Run seed; episode `i` uses [`episode_seed`]`(seed, i)`.
    pub seed: u64,
    /// Worker threads; 0 uses every core (see [`Threads::resolve`]). Results do not depend
    /// on it.
    pub threads: usize,
    /// Episodes each worker advances together, in lockstep, serving them with one call of
    /// the policy per step (at least 1; lowered so every worker has episodes). Results do not
    /// depend on it.
    pub batch: usize,
}

impl EvalConfig {
    /// `episodes` episodes from `seed` on every core, one at a time per worker.
    pub fn new(episodes: usize, seed: u64) -> EvalConfig {
        EvalConfig {
            episodes,
            first: 0,
            seed,
            threads: 0,
            batch: 1,
        }
    }

    /// The batch each worker runs: at most `batch`, and as even a split of the episodes into
    /// groups as that allows, a whole number of rounds of groups for the workers. The groups
    /// of a lockstep run take about the same time each, so 50 episodes on 2 workers in
    /// batches of 16 (groups of 16, 16, 16 and 2) would keep one worker idle for most of a
    /// group; batches of 13 (13, 13, 13, 11) do not.
    pub fn effective_batch(&self) -> usize {
        let workers = Threads::resolve(self.threads, self.episodes).count.max(1);
        let episodes = self.episodes.max(1);
        let rounds = episodes.div_ceil(workers * self.batch.max(1));
        episodes.div_ceil(workers * rounds).max(1)
    }
}

/// Sees every step of an evaluation: the episode's index and the transition (from worker
/// threads, episodes interleaved).
pub type OnStep<'a> = &'a (dyn Fn(usize, &Transition<'_>) + Sync);

/// What sees an evaluation as it runs, from worker threads: each episode as it ends (a
/// progress bar, say) and each step (a live view), episodes interleaved.
#[derive(Clone, Copy)]
pub struct Watch<'a> {
    /// Called with each episode's result as it ends.
    pub on_done: &'a (dyn Fn(&EpisodeResult) + Sync),
    /// Called with every step.
    pub on_step: OnStep<'a>,
}

impl<'a> Watch<'a> {
    /// Nothing watches.
    pub const NONE: Watch<'static> = Watch {
        on_done: &|_| {},
        on_step: &|_, _| {},
    };

    /// Only the episodes' ends are watched.
    pub fn done(on_done: &'a (dyn Fn(&EpisodeResult) + Sync)) -> Watch<'a> {
        Watch {
            on_done,
            on_step: &|_, _| {},
        }
    }
}

impl std::fmt::Debug for Watch<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Watch")
    }
}

/// Runs `config.episodes` episodes in parallel, a fresh policy from `make_policy(index)` for
/// each, and returns their results in index order; `watch` sees them as they run.
pub fn evaluate<P, F>(
    model: &Arc<RobotModel>,
    env_config: &EnvConfig,
    config: EvalConfig,
    make_policy: F,
    watch: Watch<'_>,
) -> Result<Vec<EpisodeResult>, RolloutError>
where
    P: Policy,
    F: Fn(usize) -> P + Sync,
{
    let make_batch = |_| EachEpisode::new(&make_policy);
    evaluate_batched(model, env_config, config, make_batch, watch)
}

/// [`evaluate`] with a policy that serves a batch of episodes at a time: each worker makes
/// one with `make_batch(batch)` and runs its episodes in groups of `batch` (consecutive
/// indices), advancing a group in lockstep, all its unfinished episodes served by one
/// [`BatchPolicy::act`] per step. Results are in index order and do not depend on the batch
/// size or the thread count as long as the policy gives each episode the actions it would
/// give it alone.
pub fn evaluate_batched<B, F>(
    model: &Arc<RobotModel>,
    env_config: &EnvConfig,
    config: EvalConfig,
    make_batch: F,
    watch: Watch<'_>,
) -> Result<Vec<EpisodeResult>, RolloutError>
where
    B: BatchPolicy,
    F: Fn(usize) -> B + Sync,
{
    let batch = config.effective_batch();
    let groups = config.episodes.div_ceil(batch);
    let results = map_indexed(
        config.threads,
        groups,
        || None::<Worker<B>>,
        |worker, group| {
            let indices = config.first + group * batch
                ..config.first + ((group + 1) * batch).min(config.episodes);
            if worker.is_none() {
                let envs = (0..batch)
                    .map(|_| Env::new(model.clone(), env_config.clone()))
                    .collect::<Result<Vec<_>, _>>()
                    .map_err(|source| RolloutError::Sim {
                        index: indices.start,
                        seed: episode_seed(config.seed, indices.start as u64),
                        source,
                    })?;
                *worker = Some(Worker {
                    envs,
                    policy: make_batch(batch),
                });
            }
            let worker = worker.as_mut().expect("just made");
            run_lockstep(worker, config.seed, indices, watch)
        },
    )?;
    Ok(results.into_iter().flatten().collect())
}

/// A worker's environments (one per slot) and batch policy.
struct Worker<B> {
    envs: Vec<Env>,
    policy: B,
}

/// Runs the episodes `indices` together, one slot each, until all have ended.
fn run_lockstep<B: BatchPolicy>(
    worker: &mut Worker<B>,
    seed: u64,
    indices: std::ops::Range<usize>,
    watch: Watch<'_>,
) -> Result<Vec<EpisodeResult>, RolloutError> {
    let Watch { on_done, on_step } = watch;
    let mut episodes = Vec::with_capacity(indices.len());
    for (slot, index) in indices.clone().enumerate() {
        let episode = Episode::begin(
            &mut worker.envs[slot],
            index,
            episode_seed(seed, index as u64),
        );
        worker
            .policy
            .start(slot, index)
            .map_err(|e| episode.policy_error(e))?;
        episodes.push(episode);
    }
    let mut results: Vec<Option<EpisodeResult>> = vec![None; indices.len()];
    let mut live: Vec<usize> = (0..indices.len()).collect();
    let mut actions = Vec::new();
    while !live.is_empty() {
        actions.clear();
        actions.resize(live.len(), [0.0; crate::env::ACTION_DIM]);
        let histories: Vec<&History> = live.iter().map(|&s| &episodes[s].history).collect();
        worker
            .policy
            .act(&live, &histories, &mut actions)
            .map_err(|e| episodes[live[0]].policy_error(e))?;
        let mut still = Vec::with_capacity(live.len());
        for (&slot, action) in live.iter().zip(&actions) {
            let env = &mut worker.envs[slot];
            let index = episodes[slot].index;
            match episodes[slot].advance(env, *action, &mut |_, t| on_step(index, &t))? {
                Some(result) => {
                    on_done(&result);
                    results[slot] = Some(result);
                }
                None => still.push(slot),
            }
        }
        live = still;
    }
    Ok(results
        .into_iter()
        .map(|r| r.expect("every episode ended"))
        .collect())
}

/// Statistics of a set of episodes.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct EvalSummary {
    /// Episode returns.
    pub reward: Summary,
    /// Episode lengths (control steps).
    pub length: Summary,
    /// Mean forward speeds (m/s).
    pub forward_speed: Summary,
    /// Lateral drifts (m, left positive).
    pub lateral_drift: Summary,
    /// Heading changes (rad).
    pub heading_change: Summary,
    /// Distances from start to end (m).
    pub distance: Summary,
    /// Fraction of episodes that ended in a fall.
    pub fall_rate: f64,
    /// The return split by the reward's terms, mean per episode.
    pub terms: RewardTerms,
    /// How they walked, mean per episode.
    pub gait: GaitMetrics,
    /// The on-board velocity estimator's RMS error per episode (m/s).
    #[cfg_attr(feature = "serde", serde(default))]
    pub velocity_error: Summary,
}

impl EvalSummary {
    /// Summarises `results`.
    pub fn of(results: &[EpisodeResult]) -> Self {
        let pick = |f: fn(&EpisodeResult) -> f64| results.iter().map(f).collect::<Vec<_>>();
        Self {
            reward: Summary::of(&pick(|r| r.episode_return)),
            length: Summary::of(&pick(|r| r.length as f64)),
            forward_speed: Summary::of(&pick(|r| r.forward_speed)),
            lateral_drift: Summary::of(&pick(|r| r.lateral_drift)),
            heading_change: Summary::of(&pick(|r| r.heading_change)),
            distance: Summary::of(&pick(|r| r.distance)),
            fall_rate: if results.is_empty() {
                0.0
            } else {
                results.iter().filter(|r| r.fell).count() as f64 / results.len() as f64
            },
            terms: RewardTerms::mean(&results.iter().map(|r| r.terms).collect::<Vec<_>>()),
            gait: GaitMetrics::mean(&results.iter().map(|r| r.gait).collect::<Vec<_>>()),
            velocity_error: Summary::of(&pick(|r| r.velocity_error)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::EvalConfig;

    fn batch(episodes: usize, threads: usize, batch: usize) -> usize {
        EvalConfig {
            threads,
            batch,
            ..EvalConfig::new(episodes, 0)
        }
        .effective_batch()
    }

    #[test]
    fn batches_split_the_episodes_into_even_rounds() {
        // (episodes, workers, asked) → the batch: never larger than asked, every worker busy
        // for the same number of groups, and no more groups than the asked batch needs.
        for (episodes, threads, asked, want) in [
            (50, 2, 16, 13),
            (250, 2, 16, 16),
            (100, 2, 16, 13),
            (16, 2, 16, 8),
            (20, 2, 16, 10),
            (32, 2, 16, 16),
            (1, 2, 16, 1),
            (7, 1, 16, 7),
            (10, 2, 1, 1),
            (10, 2, 0, 1),
        ] {
            assert_eq!(
                batch(episodes, threads, asked),
                want,
                "{episodes} {threads} {asked}"
            );
        }
        for episodes in 1..200 {
            for threads in 1..5 {
                for asked in 1..20 {
                    let b = batch(episodes, threads, asked);
                    let rounds = |b: usize| episodes.div_ceil(b).div_ceil(threads);
                    assert!(b >= 1 && b <= asked);
                    assert!(rounds(b) <= rounds(asked), "{episodes} {threads} {asked}");
                }
            }
        }
    }
}
