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

use dt_eval::collect_parts::{index_from_parts, PartsStatus};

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

/// `tinydt collect --index`: `dataset.json` from every shard's record, once all are in.
fn index_only(args: &CollectArgs) -> anyhow::Result<()> {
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
    Ok(())
}

/// The collection the flags describe, checked.
fn collect_config(args: &CollectArgs) -> anyhow::Result<CollectConfig> {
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
    Ok(cfg)
}

/// The bytes of the episode files in `dir`.
fn episode_bytes(dir: &std::path::Path) -> u64 {
    std::fs::read_dir(dir)
        .map(|d| {
            d.filter_map(|e| e.ok())
                .filter(|e| e.path().extension().and_then(|x| x.to_str()) == Some("mcap"))
                .filter_map(|e| e.metadata().ok().map(|m| m.len()))
                .sum()
        })
        .unwrap_or(0)
}

/// Runs `tinydt collect`.
pub fn run(args: &CollectArgs) -> anyhow::Result<()> {
    if args.index {
        return index_only(args);
    }
    let shard = args.shard.resolve()?;
    let (model, env_config) = args.robot.load()?;
    let cfg = collect_config(args)?;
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
    let robot = dt_expert::Robot {
        model: &model,
        env: &env_config,
        urdf: &urdf,
    };
    let collected = match shard {
        None => {
            dt_expert::collect_range(&robot, &cfg, 0..total, &args.out, &|_| bar.inc(1), &on_step)
                .and_then(|metas| {
                    dt_expert::write_dataset_index(&args.out, &cfg, &metas).map(|_| metas)
                })
                .with_context(|| format!("collecting into {}", args.out.display()))
        }
        Some(s) => dt_study::pipeline::collect_shard_into(
            &robot,
            &cfg,
            s,
            &args.out,
            &|_| bar.inc(1),
            &on_step,
        )
        .map_err(anyhow::Error::from),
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
    print_summary(args, &metas, seconds, episode_bytes(&args.out));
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
