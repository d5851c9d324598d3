//! `tinydt gaits`: score the six candidate gaits and show which two are kept.

use clap::Args;
use dt_expert::{select, SelectConfig};
use serde_json::json;

use crate::robot_args::RobotArgs;

/// Score every candidate gait on randomised episodes and keep the best two.
#[derive(Debug, Args)]
pub struct GaitsArgs {
    /// Episodes per gait.
    #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u64).range(1..))]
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
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub robot: RobotArgs,
}

/// Runs `tinydt gaits`.
pub fn run(args: &GaitsArgs) -> anyhow::Result<()> {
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
        threads: crate::eval::threads_for(args.threads, 6 * args.episodes as usize),
        keep: args.keep,
    };
    let scores = select(&model, &env_config, &cfg)?;
    if args.json {
        let selected: Vec<_> = scores
            .iter()
            .filter(|s| s.selected)
            .map(|s| s.gait)
            .collect();
        println!(
            "{}",
            json!({"velocity": args.velocity, "episodes": args.episodes, "selected": selected, "gaits": scores})
        );
        return Ok(());
    }
    println!(
        "{} episodes per gait at {} m/s commanded:",
        args.episodes, args.velocity
    );
    println!(
        "{:<8} {:>7} {:>10} {:>9} {:>9} {:>8} {:>10} {:>7}",
        "gait", "falls", "roll/pitch", "return", "speed", "stride", "similarity", "score"
    );
    for s in &scores {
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
