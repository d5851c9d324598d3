//! Running episodes: one at a time with an observer, or many in parallel for evaluation.

use std::sync::Arc;

use rayon::prelude::*;

use crate::env::{Action, Env, EnvConfig, State, Step, StepInfo};
use crate::error::SimError;
use crate::policy::{History, Policy, PolicyError};
use crate::rng::episode_seed;
use crate::robot::RobotModel;
use crate::stats::Summary;

/// The outcome of one episode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeResult {
    /// Index of the episode in its run.
    pub index: usize,
    /// Its seed.
    pub seed: u64,
    /// Sum of rewards.
    pub episode_return: f64,
    /// Control steps taken.
    pub length: usize,
    /// Ended by a fall.
    pub fell: bool,
    /// Horizontal distance from start to end (m).
    pub distance: f64,
    /// Displacement along the initial heading divided by the episode's duration (m/s).
    pub forward_speed: f64,
}

/// Why an episode could not be run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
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
    /// The thread pool could not be built.
    #[error("cannot start {0} threads")]
    Threads(usize),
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

/// Runs one episode of `policy` on `env` from `seed`, calling `observe` after every step.
pub fn run_episode(
    env: &mut Env,
    policy: &mut dyn Policy,
    index: usize,
    seed: u64,
    observe: &mut dyn FnMut(&Env, Transition<'_>),
) -> Result<EpisodeResult, RolloutError> {
    let first = env.reset(seed);
    let start = env.info().base_position;
    let yaw = env.episode().yaw;
    let mut history = History {
        states: vec![first],
        actions: Vec::new(),
        rewards: Vec::new(),
        dt: env.config().control_dt(),
    };
    let mut episode_return = 0.0f64;
    loop {
        let action = policy
            .act(&history)
            .map_err(|source| RolloutError::Policy {
                index,
                seed,
                source,
            })?;
        let before = *env.info();
        let step = env.step(&action).map_err(|source| RolloutError::Sim {
            index,
            seed,
            source,
        })?;
        episode_return += step.reward as f64;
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
        if step.done {
            let end = step.info.base_position;
            let (dx, dy) = ((end[0] - start[0]) as f64, (end[1] - start[1]) as f64);
            let duration = history.actions.len() as f64 * history.dt as f64;
            let along = dx * (yaw as f64).cos() + dy * (yaw as f64).sin();
            return Ok(EpisodeResult {
                index,
                seed,
                episode_return,
                length: history.actions.len(),
                fell: step.info.fell,
                distance: (dx * dx + dy * dy).sqrt(),
                forward_speed: along / duration,
            });
        }
    }
}

/// How many episodes to run and where.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvalConfig {
    /// Number of episodes.
    pub episodes: usize,
    /// Run seed; episode `i` uses [`episode_seed`]`(seed, i)`.
    pub seed: u64,
    /// Worker threads; 0 uses every core. Results do not depend on it.
    pub threads: usize,
}

/// Runs `config.episodes` episodes in parallel, a fresh policy from `make_policy(index)` for
/// each, and returns their results in index order. `on_done` is called as each one finishes
/// (from worker threads), for progress bars.
pub fn evaluate<P, F>(
    model: &Arc<RobotModel>,
    env_config: &EnvConfig,
    config: EvalConfig,
    make_policy: F,
    on_done: &(dyn Fn(&EpisodeResult) + Sync),
) -> Result<Vec<EpisodeResult>, RolloutError>
where
    P: Policy,
    F: Fn(usize) -> P + Sync,
{
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(config.threads)
        .build()
        .map_err(|_| RolloutError::Threads(config.threads))?;
    pool.install(|| {
        (0..config.episodes)
            .into_par_iter()
            .map_init(
                || None::<Env>,
                |env, index| {
                    let seed = episode_seed(config.seed, index as u64);
                    if env.is_none() {
                        *env = Some(Env::new(model.clone(), env_config.clone()).map_err(
                            |source| RolloutError::Sim {
                                index,
                                seed,
                                source,
                            },
                        )?);
                    }
                    let env = env.as_mut().expect("just built");
                    let mut policy = make_policy(index);
                    let result = run_episode(env, &mut policy, index, seed, &mut |_, _| {})?;
                    on_done(&result);
                    Ok(result)
                },
            )
            .collect()
    })
}

/// Statistics of a set of episodes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvalSummary {
    /// Episode returns.
    pub reward: Summary,
    /// Episode lengths (control steps).
    pub length: Summary,
    /// Mean forward speeds (m/s).
    pub forward_speed: Summary,
    /// Fraction of episodes that ended in a fall.
    pub fall_rate: f64,
}

impl EvalSummary {
    /// Summarises `results`.
    pub fn of(results: &[EpisodeResult]) -> Self {
        let pick = |f: fn(&EpisodeResult) -> f64| results.iter().map(f).collect::<Vec<_>>();
        Self {
            reward: Summary::of(&pick(|r| r.episode_return)),
            length: Summary::of(&pick(|r| r.length as f64)),
            forward_speed: Summary::of(&pick(|r| r.forward_speed)),
            fall_rate: if results.is_empty() {
                0.0
            } else {
                results.iter().filter(|r| r.fell).count() as f64 / results.len() as f64
            },
        }
    }
}
