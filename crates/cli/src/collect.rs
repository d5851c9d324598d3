//! `tinydt collect`: expert demonstrations as MCAP files.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context};
use clap::Args;
use dt_expert::{CollectConfig, EpisodeMeta, GaitKind};
use dt_sim::Summary;
use serde_json::json;

use crate::progress::progress;
use crate::robot_args::RobotArgs;

/// Run the experts in randomised environments and write one MCAP file per episode.
#[derive(Debug, Args)]
pub struct CollectArgs {
    /// Number of episodes.
    #[arg(long, default_value_t = 100, value_parser = crate::at_least::<1>)]
    pub episodes: u64,
    /// Output directory (created if missing): `episode-NNNNNN.mcap` and `dataset.json`.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Run seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Worker threads (0: every core). The files do not depend on it.
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Gaits, used in turn (walk, trot, pace, bound, pronk, gallop).
    #[arg(long, value_delimiter = ',', default_value = "trot,walk")]
    pub gaits: Vec<String>,
    /// How the stride changes within an episode: it holds each value (drawn uniformly from
    /// stepping in place to the gait's longest stride) for a time drawn uniformly from
    /// MIN..MAX seconds, so returns spread and history alone does not predict the next
    /// action. `none`: one commanded speed per episode, from --velocity.
    #[arg(long, default_value = "2..20", value_name = "MIN..MAX|none")]
    pub segments: String,
    /// Commanded forward speeds, drawn uniformly (m/s), with `--segments none`
    /// [default: 0.05..0.3].
    #[arg(long, value_name = "MIN..MAX")]
    pub velocity: Option<String>,
    /// Largest expert action noise (rad); each episode draws its own in [0, MAX].
    #[arg(long, default_value_t = 0.15)]
    pub noise: f32,
    #[command(flatten)]
    pub live: crate::live::LiveArgs,
    #[command(flatten)]
    pub shard: crate::shard::ShardArgs,
    /// Write `dataset.json` from the shards' records in DIR/.shards/ (when the last shard
    /// did not, or to check the run is complete) and collect nothing.
    #[arg(long, conflicts_with = "shard")]
    pub index: bool,
    /// Print one JSON object when done.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub robot: RobotArgs,
}

/// What one shard collected, kept in `DIR/.shards/` until every episode is there.
#[derive(Debug, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CollectPart {
    /// The whole run's configuration.
    pub config: CollectConfig,
    /// The robot the episodes ran on ([`crate::stamp::Digest::robot`]: URDF, servos, IMU,
    /// randomisation): shards of another robot are not part of this run.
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
    pub(crate) fn check(&self, path: &std::path::Path) -> anyhow::Result<()> {
        let [index, count] = self.shard;
        let total = self.config.episodes;
        let bad = |what: &str| anyhow::anyhow!("{}: {what}", path.display());
        if count == 0 || index >= count || count > crate::shard::MAX_SHARDS {
            return Err(bad("not a shard of a run (index or count out of range)"));
        }
        let want = crate::shard::Shard { index, count }.range(total);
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

fn parts_dir(dir: &std::path::Path) -> PathBuf {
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
pub fn index_from_parts(dir: &std::path::Path) -> anyhow::Result<PartsStatus> {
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
        let part: CollectPart = crate::records::read_json(path)?;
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
        .with_context(|| format!("{}", dir.display()))?;
    Ok(status)
}

/// Parses `MIN..MAX` (or a single value) given to `--flag`.
pub fn parse_range(flag: &str, s: &str) -> anyhow::Result<[f32; 2]> {
    let parse = |x: &str| -> anyhow::Result<f32> {
        let v: f32 = x
            .trim()
            .parse()
            .with_context(|| format!("--{flag} {s}: `{x}` is not a number"))?;
        if !v.is_finite() {
            bail!("--{flag} {s}: values must be finite");
        }
        Ok(v)
    };
    let r = match s.split_once("..") {
        Some((a, b)) => [parse(a)?, parse(b)?],
        None => [parse(s)?; 2],
    };
    if r[0] > r[1] {
        bail!("--{flag} {s}: MIN must not exceed MAX");
    }
    Ok(r)
}

/// Parses `--segments`: `none`, or `MIN..MAX` seconds above zero.
fn parse_segments(s: &str) -> anyhow::Result<Option<[f32; 2]>> {
    if s.trim() == "none" {
        return Ok(None);
    }
    let r = parse_range("segments", s)?;
    if r[0] <= 0.0 {
        bail!("--segments {s}: segments must last more than 0 s (or say `none`)");
    }
    Ok(Some(r))
}

/// Collects `shard`'s episodes of the run `cfg` into `dir`, records them in
/// `dir/.shards/collect-I-of-N.json` and writes `dir/dataset.json` if that completed the run.
pub fn collect_shard(
    (model, env_config, urdf): (
        &std::sync::Arc<dt_sim::RobotModel>,
        &dt_sim::EnvConfig,
        &str,
    ),
    cfg: &CollectConfig,
    shard: crate::shard::Shard,
    dir: &std::path::Path,
    on_done: &(dyn Fn(&EpisodeMeta) + Sync),
    on_step: dt_sim::OnStep<'_>,
) -> anyhow::Result<Vec<EpisodeMeta>> {
    let range = shard.range(cfg.episodes);
    let metas = dt_expert::collect_range(
        model,
        env_config,
        urdf,
        cfg,
        range.clone(),
        dir,
        on_done,
        on_step,
    )
    .with_context(|| format!("collecting into {}", dir.display()))?;
    let part = CollectPart {
        config: CollectConfig {
            threads: 0,
            ..cfg.clone()
        },
        robot: crate::stamp::Digest::default()
            .robot(urdf, env_config)
            .hex(),
        shard: [shard.index, shard.count],
        range: [range.start, range.end],
        episodes: metas.clone(),
    };
    let pdir = parts_dir(dir);
    std::fs::create_dir_all(&pdir).with_context(|| format!("{}: cannot create", pdir.display()))?;
    crate::records::write_json(
        &pdir.join(format!("collect-{}-of-{}.json", shard.index, shard.count)),
        &part,
    )?;
    index_from_parts(dir)?;
    Ok(metas)
}

/// Whether `dir` holds a whole run of `cfg` on `robot` ([`crate::stamp::Digest::robot`])
/// collected by shards (their records agree with both and `dataset.json` is written).
pub fn sharded_run_complete(
    dir: &std::path::Path,
    cfg: &CollectConfig,
    robot: &str,
) -> anyhow::Result<bool> {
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

/// Runs `tinydt collect`.
pub fn run(args: &CollectArgs) -> anyhow::Result<()> {
    if args.index {
        let PartsStatus {
            missing, config, ..
        } = index_from_parts(&args.out)?;
        let total = config.episodes;
        if missing > 0 {
            bail!(
                "{}: {missing} of {total} episodes are in no shard's record yet; run the missing shards",
                args.out.display()
            );
        }
        println!(
            "index: {} ({total} episodes)",
            args.out.join("dataset.json").display()
        );
        return Ok(());
    }
    let shard = args.shard.resolve()?;
    let (model, env_config) = args.robot.load()?;
    let gaits = args
        .gaits
        .iter()
        .map(|g| GaitKind::parse(g))
        .collect::<Result<Vec<_>, _>>()?;
    let cfg = CollectConfig {
        episodes: args.episodes as usize,
        seed: args.seed,
        threads: crate::progress::threads_for(
            args.live.workers(args.threads),
            args.episodes as usize,
        ),
        gaits,
        velocity: match &args.velocity {
            Some(v) => parse_range("velocity", v)?,
            None => CollectConfig::default().velocity,
        },
        action_noise_max: args.noise,
        segment_seconds: parse_segments(&args.segments)?,
    };
    if cfg.segment_seconds.is_some() && args.velocity.is_some() {
        bail!(
            "--velocity sets one commanded speed per episode: add --segments none (by default the stride changes within each episode)"
        );
    }
    let urdf = args.robot.urdf_text()?;
    let total = cfg.episodes;
    let range = shard.map_or(0..total, |s| s.range(total));
    let label = shard.unwrap_or(crate::shard::Shard::ALL).label(total);
    let bar = progress(range.len() as u64, &label);
    let start = Instant::now();
    let live = crate::live::Live::start(&args.live, model.clone(), &urdf, env_config.control_dt())?;
    let on_step = |index: usize, t: &dt_sim::Transition<'_>| {
        if let Some(live) = &live {
            live.step(index, t);
        }
    };
    let collected = match shard {
        None => dt_expert::collect_range(
            &model,
            &env_config,
            &urdf,
            &cfg,
            0..total,
            &args.out,
            &|_| bar.inc(1),
            &on_step,
        )
        .and_then(|metas| dt_expert::write_dataset_index(&args.out, &cfg, &metas).map(|_| metas))
        .with_context(|| format!("collecting into {}", args.out.display())),
        Some(s) => collect_shard(
            (&model, &env_config, &urdf),
            &cfg,
            s,
            &args.out,
            &|_| bar.inc(1),
            &on_step,
        ),
    };
    bar.finish_and_clear();
    let metas = collected?;
    if let Some(s) = shard {
        let missing = index_from_parts(&args.out)?.missing;
        let label = s.label(total);
        if missing == 0 {
            eprintln!("{label}: done; every shard is in, dataset.json written");
        } else {
            eprintln!("{label}: done; {missing} episodes of other shards still missing");
        }
    }
    let seconds = start.elapsed().as_secs_f64();
    let bytes: u64 = std::fs::read_dir(&args.out)
        .map(|d| {
            d.filter_map(|e| e.ok())
                .filter(|e| e.path().extension().and_then(|x| x.to_str()) == Some("mcap"))
                .filter_map(|e| e.metadata().ok().map(|m| m.len()))
                .sum()
        })
        .unwrap_or(0);
    print_summary(args, &metas, seconds, bytes);
    Ok(())
}

fn print_summary(args: &CollectArgs, metas: &[EpisodeMeta], seconds: f64, bytes: u64) {
    let returns: Vec<f64> = metas.iter().map(|m| m.episode_return).collect();
    let speeds: Vec<f64> = metas.iter().map(|m| m.forward_speed).collect();
    let (r, v) = (Summary::of(&returns), Summary::of(&speeds));
    let falls = metas.iter().filter(|m| m.fell).count();
    let mb_per_episode = bytes as f64 / 1e6 / metas.len().max(1) as f64;
    if args.json {
        println!(
            "{}",
            json!({
                "out": args.out.display().to_string(), "episodes": metas.len(), "falls": falls,
                "return": r, "forward_speed": v, "seconds": seconds,
                "episodes_per_sec": metas.len() as f64 / seconds, "mb_per_episode": mb_per_episode,
            })
        );
    } else if metas.is_empty() {
        println!(
            "wrote no episodes to {} (this shard has none)",
            args.out.display()
        );
    } else {
        println!(
            "wrote {} episodes to {} in {seconds:.1} s ({:.1} episodes/s, {mb_per_episode:.2} MB each)",
            metas.len(),
            args.out.display(),
            metas.len() as f64 / seconds
        );
        println!(
            "return: mean {:.1}, min {:.1}, max {:.1}; forward speed mean {:.3} m/s; {falls} fell ({:.1}%)",
            r.mean,
            r.min,
            r.max,
            v.mean,
            100.0 * falls as f64 / metas.len().max(1) as f64
        );
        if args.out.join("dataset.json").is_file() {
            println!("index: {}", args.out.join("dataset.json").display());
        }
    }
}
