//! Demonstrations: the experts in many randomised environments, in parallel, one MCAP file per
//! episode plus `dataset.json`.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use dt_sim::{episode_seed, run_episode, Env, EnvConfig, Rng, RobotModel};
use serde::{Deserialize, Serialize};
use serde_json::json;

use crate::episode_file::{EpisodeMeta, EpisodeWriter, StepRecord};
use crate::error::ExpertError;
use crate::expert::{Command, Expert, StrideChange};
use crate::gait::GaitKind;

/// What to collect.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CollectConfig {
    /// Number of episodes.
    pub episodes: usize,
    /// Run seed; episode `i` uses `episode_seed(seed, i)`.
    pub seed: u64,
    /// Worker threads (0: every core). The files do not depend on it (and do not record it).
    #[serde(skip)]
    pub threads: usize,
    /// Gaits, used in turn (episode `i` runs `gaits[i % len]`).
    pub gaits: Vec<GaitKind>,
    /// Commanded forward speeds are drawn uniformly from this range (m/s).
    pub velocity: [f32; 2],
    /// Expert action noise is drawn uniformly from `[0, max]` (rad), so some episodes
    /// stumble or fall.
    pub action_noise_max: f32,
    /// `Some([min, max])`: the stride changes during the episode, holding each value for a
    /// time drawn uniformly from `[min, max]` seconds, each value drawn uniformly from zero
    /// to the gait's reach (stepping in place to the longest stride), so returns spread over
    /// the whole range the robot can earn and history alone does not tell what comes next:
    /// what the decision transformer's return token must explain (ARCHITECTURE.md, "The
    /// return token"). `None`: one commanded speed per episode, from `velocity`.
    /// Default `Some([2, 20])`.
    #[serde(default)]
    pub segment_seconds: Option<[f32; 2]>,
}

impl Default for CollectConfig {
    fn default() -> Self {
        CollectConfig {
            episodes: 100,
            seed: 0,
            threads: 0,
            gaits: vec![GaitKind::Trot, GaitKind::Walk],
            velocity: [0.05, 0.3],
            action_noise_max: 0.15,
            segment_seconds: Some([2.0, 20.0]),
        }
    }
}

impl CollectConfig {
    /// Checks the ranges.
    pub fn validate(&self) -> Result<(), ExpertError> {
        let bad = |m: &str| Err(ExpertError::Command(m.to_string()));
        if self.gaits.is_empty() {
            return bad("at least one gait is needed");
        }
        let [lo, hi] = self.velocity;
        if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
            return bad("the velocity range must be MIN..MAX with MIN ≤ MAX");
        }
        if !(self.action_noise_max.is_finite() && self.action_noise_max >= 0.0) {
            return bad("the action noise must be a non-negative number");
        }
        if let Some([lo, hi]) = self.segment_seconds {
            if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && lo <= hi) {
                return bad("segment times must be MIN..MAX seconds with 0 < MIN ≤ MAX");
            }
        }
        Ok(())
    }

    /// The stride changes of episode `index` over its first `seconds` (empty without
    /// `segment_seconds`): one at 0, then one each time a segment ends.
    pub fn stride_changes(&self, index: usize, seconds: f32) -> Vec<StrideChange> {
        let Some([lo, hi]) = self.segment_seconds else {
            return Vec::new();
        };
        let seed = episode_seed(self.seed, index as u64);
        let mut rng = Rng::new(seed, 0x7374_7269_6465);
        let mut out = Vec::new();
        let mut at = 0.0f32;
        while at < seconds {
            out.push(StrideChange {
                at,
                fraction: rng.uniform(0.0, 1.0),
            });
            at += rng.uniform(lo, hi);
        }
        out
    }

    /// The command of episode `index`.
    pub fn command(&self, index: usize) -> Command {
        let seed = episode_seed(self.seed, index as u64);
        let mut rng = Rng::new(seed, 0x0063_6f6d_6d61_6e64);
        let [lo, hi] = self.velocity;
        Command {
            gait: self.gaits[index % self.gaits.len()].gait(),
            velocity: rng.uniform(lo, hi),
            action_noise: rng.uniform(0.0, self.action_noise_max),
            seed,
        }
    }
}

/// The expert of episode `index` on `env`: its command, its stride changes over the
/// episode's time limit, paced for the servos.
pub fn episode_expert(
    model: &RobotModel,
    env: &EnvConfig,
    cfg: &CollectConfig,
    index: usize,
) -> Result<Expert, ExpertError> {
    let seconds = env.max_steps as f32 * env.control_dt();
    Expert::new(model, cfg.command(index))?
        .with_stride_changes(&cfg.stride_changes(index, seconds))?
        .paced_for(env.servo.max_speed)
}

/// The file name of episode `index`.
pub fn episode_file_name(index: usize) -> String {
    format!("episode-{index:06}.mcap")
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> ExpertError + '_ {
    move |source| ExpertError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// Runs episode `index` on `env` and writes it to `dir`, through a `.partial` file renamed
/// once complete; `on_step` sees every step as it is recorded.
pub fn collect_episode(
    env: &mut Env,
    urdf: &str,
    cfg: &CollectConfig,
    index: usize,
    dir: &Path,
    on_step: dt_sim::OnStep<'_>,
) -> Result<EpisodeMeta, ExpertError> {
    let mut expert = episode_expert(env.model(), env.config(), cfg, index)?;
    let command = *expert.command();
    let changes = expert.stride_changes().to_vec();
    let velocity = if changes.is_empty() {
        command.velocity
    } else {
        expert.mean_commanded_speed(env.config().max_steps as f32 * env.config().control_dt())
    };
    let config = json!({"collect": cfg, "episode_index": index, "command": {
        "gait": command.gait, "velocity": velocity, "action_noise": command.action_noise,
        "stride_changes": changes, "reach": expert.reach()}});
    let actor = Actor {
        name: command.gait.kind.name().to_string(),
        velocity,
        action_noise: command.action_noise,
    };
    let path = dir.join(episode_file_name(index));
    let what = Recording {
        urdf,
        config: &config,
        actor: &actor,
        index,
        seed: command.seed,
        on_step,
    };
    record_episode(env, &mut expert, &what, &path)
}

/// Who acted in a recorded episode, as its metadata says.
#[derive(Debug, Clone, PartialEq)]
pub struct Actor {
    /// The gait, or the policy's name (`dt-fp32`, `q4`, ...).
    pub name: String,
    /// Commanded forward speed (m/s; 0 for a policy without a command).
    pub velocity: f32,
    /// Action noise (rad).
    pub action_noise: f32,
}

/// What goes into a recorded episode besides its steps.
#[derive(Clone, Copy)]
pub struct Recording<'a> {
    /// The robot's URDF text (on `/robot_description`).
    pub urdf: &'a str,
    /// The run's configuration, attached to the file.
    pub config: &'a serde_json::Value,
    /// Who acts.
    pub actor: &'a Actor,
    /// The episode's index in its run.
    pub index: usize,
    /// Its seed.
    pub seed: u64,
    /// Sees every step as it is recorded (a live view, say).
    pub on_step: dt_sim::OnStep<'a>,
}

impl std::fmt::Debug for Recording<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recording")
            .field("actor", self.actor)
            .field("index", &self.index)
            .field("seed", &self.seed)
            .finish_non_exhaustive()
    }
}

/// The physics, servo and reset settings of `env` as JSON (`physics`, `servo`,
/// `initial_pose`, `drop_height`): what another engine needs to replay an episode on the same
/// terms (`tests/mujoco/crosscheck.py`), and what `tinydt bench sim --mujoco` hands MuJoCo.
pub fn sim_settings(env: &EnvConfig) -> serde_json::Value {
    let p = &env.physics;
    let s = &env.servo;
    json!({
        "physics": {
            "dt": p.dt,
            "substeps": env.substeps,
            "solver_iterations": p.solver_iterations,
            "pgs_iterations": p.pgs_iterations,
            "length_unit": p.length_unit,
            "gravity": p.gravity,
            "slip_speed": p.slip_speed,
        },
        "servo": {
            "stiffness": s.stiffness,
            "damping": s.damping,
            "max_torque": s.max_torque,
            "max_speed": s.max_speed,
            "joint_damping": s.joint_damping,
            "armature": s.armature,
        },
        "initial_pose": env.initial_pose,
        "drop_height": env.drop_height,
        "imu_velocity": env.imu.velocity.name(),
        "reward": env.reward.kind.name(),
    })
}

/// `config` with a `sim` object added ([`sim_settings`]). The floor friction of each episode
/// is in its metadata.
fn with_sim_settings(config: &serde_json::Value, env: &EnvConfig) -> serde_json::Value {
    let sim = sim_settings(env);
    let mut config = config.clone();
    match &mut config {
        serde_json::Value::Object(o) => {
            o.insert("sim".into(), sim);
            config
        }
        other => json!({ "run": other, "sim": sim }),
    }
}

/// Runs episode `what.index` (seed `what.seed`) of any policy on `env` and writes it to `path`
/// as MCAP (through a `.partial` file renamed once complete).
pub fn record_episode(
    env: &mut Env,
    policy: &mut dyn dt_sim::Policy,
    what: &Recording<'_>,
    path: &Path,
) -> Result<EpisodeMeta, ExpertError> {
    let Recording {
        urdf,
        config,
        actor,
        index,
        seed,
        on_step,
    } = *what;
    let file = dt_files::AtomicFile::create(path).map_err(io(path))?;
    let dt = env.config().control_dt();
    let config = with_sim_settings(config, env.config());
    let mut writer = EpisodeWriter::new(file, env.model().clone(), urdf, &config, dt)?;
    let mut failure = None;
    let mut step = 0usize;
    let result = run_episode(env, policy, index, seed, &mut |_, t| {
        on_step(index, &t);
        let record = StepRecord {
            step,
            state: *t.state,
            action: *t.action,
            reward: t.step.reward,
        };
        if failure.is_none() {
            if let Err(e) = writer.write_step(&record, t.before) {
                failure = Some(e);
            }
        }
        step += 1;
    });
    let outcome = (|| {
        let result = result?;
        if let Some(e) = failure {
            return Err(e);
        }
        let friction = env.episode().friction;
        let meta = EpisodeMeta {
            index,
            seed,
            gait: actor.name.clone(),
            velocity: actor.velocity,
            action_noise: actor.action_noise,
            static_friction: friction.static_coefficient,
            dynamic_friction: friction.dynamic_coefficient,
            episode_return: result.episode_return,
            length: result.length,
            fell: result.fell,
            forward_speed: result.forward_speed,
            dt,
        };
        writer.finish(&meta)?.commit().map_err(io(path))?;
        Ok(meta)
    })();
    // On an error the writer (and its `.partial`) is dropped: nothing is left behind.
    outcome
}

/// Collects `cfg.episodes` episodes into `dir` in parallel (results in index order), then
/// writes `dir/dataset.json`. `on_done` is called as each episode finishes.
pub fn collect(
    model: &Arc<RobotModel>,
    env_config: &EnvConfig,
    urdf: &str,
    cfg: &CollectConfig,
    dir: &Path,
    on_done: &(dyn Fn(&EpisodeMeta) + Sync),
) -> Result<Vec<EpisodeMeta>, ExpertError> {
    let robot = Robot {
        model,
        env: env_config,
        urdf,
    };
    let metas = collect_range(&robot, cfg, 0..cfg.episodes, dir, on_done, &|_, _| {})?;
    write_dataset_index(dir, cfg, &metas)?;
    Ok(metas)
}

/// The robot a collection runs on: its model, environment and URDF text (written into each
/// episode file).
#[derive(Debug, Clone, Copy)]
pub struct Robot<'a> {
    /// The robot.
    pub model: &'a Arc<RobotModel>,
    /// Its environment.
    pub env: &'a EnvConfig,
    /// Its URDF.
    pub urdf: &'a str,
}

/// Collects episodes `range` of the run `cfg` into `dir` (the same files, byte for byte,
/// that [`collect`] writes for those indices), without `dataset.json`: one shard of a run.
/// `on_step` sees every step as it is recorded (a live view, say).
pub fn collect_range(
    robot: &Robot<'_>,
    cfg: &CollectConfig,
    range: std::ops::Range<usize>,
    dir: &Path,
    on_done: &(dyn Fn(&EpisodeMeta) + Sync),
    on_step: dt_sim::OnStep<'_>,
) -> Result<Vec<EpisodeMeta>, ExpertError> {
    cfg.validate()?;
    if range.end > cfg.episodes {
        return Err(ExpertError::Command(format!(
            "episodes {}..{} are past the run's {}",
            range.start, range.end, cfg.episodes
        )));
    }
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    dt_sim::map_indexed(
        cfg.threads,
        range.len(),
        || Env::new(robot.model.clone(), robot.env.clone()),
        |env, k| {
            let env = env
                .as_mut()
                .map_err(|e| ExpertError::Command(e.to_string()))?;
            let meta = collect_episode(env, robot.urdf, cfg, range.start + k, dir, on_step)?;
            on_done(&meta);
            Ok(meta)
        },
    )
}

/// One episode's line in `dataset.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IndexEntry {
    /// Its file name in the directory.
    pub file: String,
    /// Its index in the run.
    pub index: usize,
    /// Its seed.
    pub seed: u64,
    /// The gait (or policy) that acted.
    pub gait: String,
    /// Commanded forward speed (m/s).
    pub velocity: f32,
    /// Action noise (rad).
    pub action_noise: f32,
    /// Its return.
    #[serde(rename = "return")]
    pub episode_return: f64,
    /// Control steps.
    pub length: usize,
    /// Ended by a fall.
    pub fell: bool,
    /// Forward speed (m/s).
    pub forward_speed: f64,
}

/// `dataset.json`: the run's config and every episode's facts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetIndex {
    /// Episodes in the directory.
    pub count: usize,
    /// How they were collected.
    pub config: CollectConfig,
    /// How many fell.
    pub falls: usize,
    /// The best return.
    pub best_return: f64,
    /// Every episode, in index order.
    pub episodes: Vec<IndexEntry>,
}

impl DatasetIndex {
    /// The index of `metas`, collected with `cfg`.
    pub fn of(cfg: &CollectConfig, metas: &[EpisodeMeta]) -> DatasetIndex {
        DatasetIndex {
            count: metas.len(),
            config: cfg.clone(),
            falls: metas.iter().filter(|m| m.fell).count(),
            best_return: metas
                .iter()
                .map(|m| m.episode_return)
                .fold(f64::NEG_INFINITY, f64::max),
            episodes: metas
                .iter()
                .map(|m| IndexEntry {
                    file: episode_file_name(m.index),
                    index: m.index,
                    seed: m.seed,
                    gait: m.gait.clone(),
                    velocity: m.velocity,
                    action_noise: m.action_noise,
                    episode_return: m.episode_return,
                    length: m.length,
                    fell: m.fell,
                    forward_speed: m.forward_speed,
                })
                .collect(),
        }
    }

    /// Reads `dir/dataset.json`.
    pub fn read(dir: &Path) -> Result<DatasetIndex, ExpertError> {
        let path = dir.join("dataset.json");
        let bytes = std::fs::read(&path).map_err(io(&path))?;
        serde_json::from_slice(&bytes).map_err(|e| ExpertError::BadFile {
            path: path.display().to_string(),
            what: format!("not a dataset index: {e}"),
        })
    }
}

/// Writes `dir/dataset.json` (through a `.partial` file of its own, synced and renamed once
/// complete), keys in alphabetical order.
pub fn write_dataset_index(
    dir: &Path,
    cfg: &CollectConfig,
    metas: &[EpisodeMeta],
) -> Result<PathBuf, ExpertError> {
    let path = dir.join("dataset.json");
    let text = serde_json::to_value(DatasetIndex::of(cfg, metas))
        .and_then(|v| serde_json::to_vec_pretty(&v))
        .map_err(|e| ExpertError::Command(e.to_string()))?;
    // Shards finishing together each write the same index through a file of their own.
    dt_files::write_atomic(&path, &text).map_err(io(&path))?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use dt_sim::ServoConfig;

    #[test]
    fn stride_changes_cover_the_episode_from_their_seed() {
        let cfg = CollectConfig::default();
        let a = cfg.stride_changes(3, 20.0);
        assert_eq!(a, cfg.stride_changes(3, 20.0));
        assert_ne!(a, cfg.stride_changes(4, 20.0));
        assert_eq!(a[0].at, 0.0);
        assert!(a.last().unwrap().at < 20.0);
        for w in a.windows(2) {
            let gap = w[1].at - w[0].at;
            assert!((2.0..=20.0).contains(&gap), "{gap}");
        }
        assert!(a.iter().all(|c| (0.0..=1.0).contains(&c.fraction)));
        // The speed and noise draws are the same with or without changes.
        let constant = CollectConfig {
            segment_seconds: None,
            ..CollectConfig::default()
        };
        assert!(constant.stride_changes(3, 20.0).is_empty());
        assert_eq!(constant.command(3), cfg.command(3));
        assert!(CollectConfig {
            segment_seconds: Some([0.0, 1.0]),
            ..CollectConfig::default()
        }
        .validate()
        .is_err());
    }

    #[test]
    fn the_attached_config_carries_the_simulator_settings() {
        let env = EnvConfig {
            servo: ServoConfig::realistic(),
            ..EnvConfig::default()
        };
        let c = with_sim_settings(&json!({"episode_index": 3}), &env);
        assert_eq!(c["episode_index"], 3);
        let sim = &c["sim"];
        assert_eq!(sim["physics"]["substeps"], 4);
        assert_eq!(sim["servo"]["stiffness"].as_f64(), Some(1.2f32 as f64));
        assert_eq!(sim["servo"]["max_speed"].as_f64(), Some(4.2f32 as f64));
        assert_eq!(sim["initial_pose"].as_array().map(Vec::len), Some(8));
        assert_eq!(sim["imu_velocity"], "estimated");
        assert_eq!(sim["reward"], "paper");
        // Paper servos have no speed limit: null, not a number.
        let paper = with_sim_settings(&json!({}), &EnvConfig::default());
        assert!(paper["sim"]["servo"]["max_speed"].is_null());
        // A config that is not an object is kept under `run`.
        let wrapped = with_sim_settings(&json!([1, 2]), &env);
        assert_eq!(wrapped["run"], json!([1, 2]));
        assert!(wrapped["sim"].is_object());
    }

    #[test]
    fn shards_writing_the_index_at_once_each_leave_it_whole() {
        // Two shards finishing together both write dataset.json; with one fixed `.partial`
        // name (before dt-files) a rename found its file renamed away by the other, or put a
        // half-written one in place.
        let dir = std::env::temp_dir().join(format!("dt-expert-index-race-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let cfg = CollectConfig::default();
        let metas: Vec<EpisodeMeta> = (0..2000)
            .map(|index| EpisodeMeta {
                index,
                seed: index as u64,
                gait: "trot".into(),
                velocity: 0.1,
                action_noise: 0.0,
                static_friction: 0.9,
                dynamic_friction: 0.8,
                episode_return: 1.5,
                length: 10,
                fell: false,
                forward_speed: 0.1,
                dt: 0.02,
            })
            .collect();
        std::thread::scope(|s| {
            for _ in 0..6 {
                s.spawn(|| {
                    for _ in 0..15 {
                        write_dataset_index(&dir, &cfg, &metas).unwrap();
                    }
                });
            }
        });
        let back = DatasetIndex::read(&dir).unwrap();
        assert_eq!(back.episodes.len(), 2000);
        let names: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, ["dataset.json"]);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
