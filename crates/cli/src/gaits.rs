//! `tinydt gaits`: score the six candidate gaits and show which two are kept.

use anyhow::{bail, Context};
use clap::Args;
use dt_expert::{gait_outcomes, score_gaits, GaitScore, SelectConfig};
use serde_json::json;

use crate::robot_args::RobotArgs;

/// Score every candidate gait on randomised episodes and keep the best two.
#[derive(Debug, Args)]
pub struct GaitsArgs {
    /// Episodes per gait.
    #[arg(long, default_value_t = 20, value_parser = crate::at_least::<1>)]
    pub episodes: u64,
    /// Commanded forward speed (m/s).
    #[arg(long, default_value_t = 0.2)]
    pub velocity: f32,
    /// Run seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Worker threads (0: every core).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Gaits to keep.
    #[arg(long, default_value_t = 2)]
    pub keep: usize,
    #[command(flatten)]
    pub shard: crate::shard::ShardArgs,
    /// With --shard: write this shard's episodes to PART.json (for `--merge`).
    #[arg(long, value_name = "PART.json")]
    pub out: Option<std::path::PathBuf>,
    /// Merge the parts of a sharded run and print what the unsharded `gaits` prints.
    #[arg(long, value_name = "PART.json", num_args = 1.., conflicts_with_all = ["shard", "out"])]
    pub merge: Vec<std::path::PathBuf>,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub robot: RobotArgs,
}

/// Runs `tinydt gaits`.
pub fn run(args: &GaitsArgs) -> anyhow::Result<()> {
    if !args.merge.is_empty() {
        let (cfg, outcomes) = dt_study::shards::merge_gaits(&args.merge)?;
        return print(args.json, &cfg, &score_gaits(&cfg, &outcomes));
    }
    if !(args.velocity.is_finite() && args.velocity >= 0.0) {
        anyhow::bail!(
            "--velocity {}: must be a non-negative number",
            args.velocity
        );
    }
    let (model, env_config) = args.robot.load()?;
    let cfg = SelectConfig {
        velocity: args.velocity,
        episodes: args.episodes as usize,
        seed: args.seed,
        threads: crate::progress::threads_for(args.threads, 6 * args.episodes as usize),
        keep: args.keep,
    };
    let shard = args.shard.resolve()?;
    if shard.is_some() != args.out.is_some() {
        bail!("--shard and --out PART.json go together: a shard writes its part for --merge");
    }
    let range = shard.map_or(0..cfg.episodes, |s| s.range(cfg.episodes));
    let label = shard
        .unwrap_or(crate::shard::Shard::ALL)
        .label(cfg.episodes);
    let outcomes = gait_outcomes(&model, &env_config, &cfg, range.clone())?;
    if let (Some(_), Some(out)) = (shard, &args.out) {
        let part = dt_study::shards::GaitsPart {
            run: json!({
                "robot_crc32": format!("{:08x}", crc32fast::hash(args.robot.urdf_text()?.as_bytes())),
                "env": serde_json::to_value(&env_config)?,
            }),
            velocity: cfg.velocity,
            episodes: cfg.episodes,
            seed: cfg.seed,
            keep: cfg.keep,
            range: [range.start, range.end],
            outcomes,
        };
        dt_study::records::write_json(out, &part).with_context(|| format!("{}", out.display()))?;
        eprintln!("{label}: written to {}", out.display());
        return Ok(());
    }
    print(args.json, &cfg, &score_gaits(&cfg, &outcomes))
}

/// Prints the scores as `gaits` does.
fn print(json_out: bool, cfg: &SelectConfig, scores: &[GaitScore]) -> anyhow::Result<()> {
    if json_out {
        let selected: Vec<_> = scores
            .iter()
            .filter(|s| s.selected)
            .map(|s| s.gait)
            .collect();
        println!(
            "{}",
            json!({"velocity": cfg.velocity, "episodes": cfg.episodes, "selected": selected, "gaits": scores})
        );
        return Ok(());
    }
    println!(
        "{} episodes per gait at {} m/s commanded:",
        cfg.episodes, cfg.velocity
    );
    println!(
        "{:<8} {:>7} {:>10} {:>9} {:>9} {:>8} {:>10} {:>7}",
        "gait", "falls", "roll/pitch", "return", "speed", "stride", "similarity", "score"
    );
    for s in scores {
        println!(
            "{:<8} {:>6.0}% {:>10.5} {:>9.1} {:>9.3} {:>8.3} {:>10.2} {:>7.3}{}",
            s.gait.name(),
            100.0 * s.fall_rate,
            s.roll_pitch_variance,
            s.mean_return,
            s.forward_speed,
            s.stride,
            s.similarity,
            s.score,
            if s.selected { "  kept" } else { "" }
        );
    }
    Ok(())
}
