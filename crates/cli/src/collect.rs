//! `tinydt collect`: expert demonstrations as MCAP files.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context};
use clap::Args;
use dt_expert::{collect, CollectConfig, EpisodeMeta, GaitKind};
use dt_sim::Summary;
use serde_json::json;

use crate::eval::progress;
use crate::robot_args::RobotArgs;

/// Run the experts in randomised environments and write one MCAP file per episode.
#[derive(Debug, Args)]
pub struct CollectArgs {
    /// Number of episodes.
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u64).range(1..))]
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
    /// Print one JSON object when done.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub robot: RobotArgs,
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

/// Runs `tinydt collect`.
pub fn run(args: &CollectArgs) -> anyhow::Result<()> {
    let (model, env_config) = args.robot.load()?;
    let gaits = args
        .gaits
        .iter()
        .map(|g| GaitKind::parse(g))
        .collect::<Result<Vec<_>, _>>()?;
    let cfg = CollectConfig {
        episodes: args.episodes as usize,
        seed: args.seed,
        threads: crate::eval::threads_for(args.threads, args.episodes as usize),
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
    let bar = progress(args.episodes, "episodes");
    let start = Instant::now();
    let metas = collect(&model, &env_config, &urdf, &cfg, &args.out, &|_| bar.inc(1))
        .with_context(|| format!("collecting into {}", args.out.display()))?;
    bar.finish_and_clear();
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
        println!("index: {}", args.out.join("dataset.json").display());
    }
}
