//! A collection split into shards (`tinydt collect --shard I/N`): each shard writes its own
//! episode files into the shared folder and a record of them in `DIR/.shards/`; the shard that
//! completes the run writes `dataset.json`, exactly the unsharded run's.

use std::path::{Path, PathBuf};

use dt_expert::{CollectConfig, EpisodeMeta};
use serde::{Deserialize, Serialize};

use crate::error::{EvalError, Result};
use crate::shard::{Shard, MAX_SHARDS};

macro_rules! bail {
    ($($t:tt)*) => {
        return Err(EvalError::invalid(format!($($t)*)))
    };
}

/// Reads the record at `path` as a `T`.
fn read_record<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    let bytes = std::fs::read(path).map_err(|source| EvalError::Read {
        path: path.into(),
        source,
    })?;
    serde_json::from_slice(&bytes)
        .map_err(|e| EvalError::file(path, format!("not the expected record: {e}")))
}

/// Writes `value` to `path` atomically as pretty JSON, keys sorted (as every run record).
fn write_record(path: &Path, value: &impl Serialize) -> Result<()> {
    let json = serde_json::to_value(value)
        .and_then(|v| serde_json::to_vec_pretty(&v))
        .map_err(|e| EvalError::file(path, e))?;
    dt_files::write_atomic(path, &json)
        .map_err(|e| EvalError::file(path, format!("cannot write: {e}")))
}

/// What one shard collected, kept in `DIR/.shards/` until every episode is there.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CollectPart {
    /// The whole run's configuration.
    pub config: CollectConfig,
    /// The digest of the robot the episodes ran on (URDF, servos, IMU, randomisation; the
    /// CLI's `Digest::robot`): shards of another robot are not part of this run.
    pub robot: String,
    /// `[index, count]`.
    pub shard: [usize; 2],
    /// Its episodes, `[first, end)`.
    pub range: [usize; 2],
    /// Their facts, in index order.
    pub episodes: Vec<EpisodeMeta>,
}

impl CollectPart {
    /// Checks the record against itself: its range is its shard's share of the run and its
    /// episodes are exactly that range, in order (so a record claiming 10^15 episodes is
    /// refused by what it holds, before anything is sized by the claim).
    pub fn check(&self, path: &Path) -> Result<()> {
        let [index, count] = self.shard;
        let total = self.config.episodes;
        let bad = |what: &str| EvalError::file(path, what);
        if count == 0 || index >= count || count > MAX_SHARDS {
            return Err(bad("not a shard of a run (index or count out of range)"));
        }
        let want = Shard { index, count }.range(total);
        if self.range != [want.start, want.end] {
            return Err(bad(
                "its range is not its shard's share of the run's episodes",
            ));
        }
        let in_order = self.episodes.len() == want.len()
            && self.episodes.iter().zip(want).all(|(m, i)| m.index == i);
        if !in_order {
            return Err(bad("its episodes are not exactly its range, in order"));
        }
        Ok(())
    }
}

/// Where a folder's shard records are.
pub fn parts_dir(dir: &Path) -> PathBuf {
    dir.join(".shards")
}

/// What the shard records in a folder add up to.
#[derive(Debug)]
pub struct PartsStatus {
    /// Episodes of the run in no record yet.
    pub missing: usize,
    /// The run's configuration.
    pub config: CollectConfig,
    /// The robot it ran on.
    pub robot: String,
}

/// Writes `dir/dataset.json` if the shards' records in `dir/.shards/` cover the whole run
/// (and every file is there); says how many episodes are still missing.
pub fn index_from_parts(dir: &Path) -> Result<PartsStatus> {
    let pdir = parts_dir(dir);
    let mut first: Option<(PathBuf, CollectConfig, String)> = None;
    let mut metas: std::collections::BTreeMap<usize, EpisodeMeta> = Default::default();
    let entries = match std::fs::read_dir(&pdir) {
        Ok(e) => e,
        Err(_) => bail!(
            "{}: no shard records (run `tinydt collect --shard I/N --out {}` first)",
            pdir.display(),
            dir.display()
        ),
    };
    let mut paths: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().and_then(|x| x.to_str()) == Some("json"))
        .collect();
    paths.sort();
    for path in &paths {
        let part: CollectPart = read_record(path)?;
        part.check(path)?;
        match &first {
            Some((p0, c, robot)) if *c != part.config || *robot != part.robot => bail!(
                "{} and {}: shards of different runs (their collect options or robots differ)",
                p0.display(),
                path.display()
            ),
            Some(_) => {}
            None => first = Some((path.clone(), part.config.clone(), part.robot.clone())),
        }
        for m in part.episodes {
            match metas.get(&m.index) {
                Some(old) if *old != m => bail!(
                    "{}: episode {} differs from another shard's record of it",
                    path.display(),
                    m.index
                ),
                _ => {
                    metas.insert(m.index, m);
                }
            }
        }
    }
    let Some((_, config, robot)) = first else {
        bail!("{}: no shard records", pdir.display());
    };
    let missing = config.episodes - metas.len();
    let status = PartsStatus {
        missing,
        config,
        robot,
    };
    if missing > 0 {
        return Ok(status);
    }
    let metas: Vec<EpisodeMeta> = metas.into_values().collect();
    for m in &metas {
        let file = dir.join(dt_expert::episode_file_name(m.index));
        if !file.is_file() {
            bail!("{}: missing, though a shard recorded it", file.display());
        }
    }
    dt_expert::write_dataset_index(dir, &status.config, &metas)
        .map_err(|e| EvalError::file(dir, e))?;
    Ok(status)
}

pub use dt_expert::Robot;

/// One shard of a collection: the run's configuration, which share, the folder it shares with
/// the other shards, and the robot's digest its record carries.
#[derive(Debug, Clone, Copy)]
pub struct ShardJob<'a> {
    /// The whole run.
    pub config: &'a CollectConfig,
    /// Its share.
    pub shard: Shard,
    /// The run's folder.
    pub dir: &'a Path,
    /// The robot's digest ([`CollectPart::robot`]).
    pub robot_digest: &'a str,
}

/// Collects `job`'s episodes into its folder, records them in `DIR/.shards/collect-I-of-N.json`
/// and writes `DIR/dataset.json` if that completed the run.
pub fn collect_shard(
    robot: &Robot<'_>,
    job: &ShardJob<'_>,
    on_done: &(dyn Fn(&EpisodeMeta) + Sync),
    on_step: dt_sim::OnStep<'_>,
) -> Result<Vec<EpisodeMeta>> {
    let (cfg, shard, dir) = (job.config, job.shard, job.dir);
    let range = shard.range(cfg.episodes);
    let metas = dt_expert::collect_range(robot, cfg, range.clone(), dir, on_done, on_step)
        .map_err(|e| EvalError::invalid(format!("collecting into {}: {e}", dir.display())))?;
    let part = CollectPart {
        config: CollectConfig {
            threads: 0,
            ..cfg.clone()
        },
        robot: job.robot_digest.to_string(),
        shard: [shard.index, shard.count],
        range: [range.start, range.end],
        episodes: metas.clone(),
    };
    let pdir = parts_dir(dir);
    std::fs::create_dir_all(&pdir)
        .map_err(|e| EvalError::file(&pdir, format!("cannot create: {e}")))?;
    let path = pdir.join(format!("collect-{}-of-{}.json", shard.index, shard.count));
    write_record(&path, &part)?;
    index_from_parts(dir)?;
    Ok(metas)
}

/// Whether `dir` holds a whole run of `cfg` on `robot` (its digest, [`CollectPart::robot`])
/// collected by shards (their records agree with both and `dataset.json` is written).
pub fn sharded_run_complete(dir: &Path, cfg: &CollectConfig, robot: &str) -> Result<bool> {
    if !parts_dir(dir).is_dir() {
        return Ok(false);
    }
    let found = index_from_parts(dir)?;
    let want = CollectConfig {
        threads: 0,
        ..cfg.clone()
    };
    if found.config != want || found.robot != robot {
        return Ok(false);
    }
    if found.missing > 0 {
        bail!(
            "{}: {} of {} episodes are in no shard's record yet; run the missing shards (or --force to collect all here)",
            dir.display(),
            found.missing,
            found.config.episodes
        );
    }
    Ok(dir.join("dataset.json").is_file())
}
