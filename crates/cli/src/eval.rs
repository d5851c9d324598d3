//! `tinydt eval`: a policy on N randomised episodes.

use clap::Args;
use dt_eval::shard::{EvalPart, PART_FORMAT};
use dt_eval::{batch_or_default, PolicyRun};
use dt_sim::{EvalConfig, EvalSummary};

use crate::progress::{progress, threads_for};

use crate::model_policy::PolicyArgs;
use crate::robot_args::RobotArgs;

/// Evaluate a policy.
#[derive(Debug, Args)]
pub struct EvalArgs {
    #[arg(long, value_name = "NAME|FILE", help = crate::model_policy::POLICY_HELP,
          required_unless_present = "merge")]
    pub policy: Option<String>,
    #[command(flatten)]
    pub what: PolicyArgs,
    /// Number of episodes (20 s each by default).
    #[arg(long, default_value_t = 20, value_parser = crate::at_least::<1>)]
    pub episodes: u64,
    /// Run seed: episode i uses a seed derived from it and i.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Worker threads (0: every core; at most 4 per core and one per episode). Results do
    /// not depend on it.
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Episodes each worker advances together, at most (lowered so that every worker gets as
    /// many groups), a `.tdt` blob serving them all with one forward pass per step (0: the
    /// fastest, 16; at most 4096). Results do not depend on it.
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u64).range(0..=4096))]
    pub batch: u64,
    /// Run a `.tdt` blob in the int8-activation mode (ggml Q8_0 style: activations quantized
    /// to int8 in blocks of 32 before the products with quantized weights; approximate).
    #[arg(long)]
    pub int8: bool,
    /// Check a decision transformer obeys its target: evaluate it at N targets evenly from
    /// the demonstrations' 10th to 90th percentile return, then at the best and 1.25 × the
    /// best, and print achieved against target (Spearman, mean |achieved − target|).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(2..=50))]
    pub target_sweep: Option<u64>,
    /// With --target-sweep: the demonstrations (their `dataset.json`) whose returns set the
    /// targets [default: `demos/` beside the model's folder, as `tinydt pipeline` lays out].
    #[arg(long, value_name = "DIR")]
    pub demos: Option<std::path::PathBuf>,
    /// With --target-sweep and a `.tdt` blob: probe the return token on windows of these
    /// episodes (held-out demonstrations): the action's sensitivity to it and the action
    /// loss with it shuffled [default: `heldout/` beside the model's folder, if there].
    #[arg(long, value_name = "DIR")]
    pub probe: Option<std::path::PathBuf>,
    #[command(flatten)]
    pub live: crate::live::LiveArgs,
    #[command(flatten)]
    pub shard: crate::shard::ShardArgs,
    /// With --shard: write this shard's episodes to PART.json (for `--merge`) instead of
    /// printing statistics.
    #[arg(long, value_name = "PART.json")]
    pub out: Option<std::path::PathBuf>,
    /// Merge the parts of a sharded evaluation and print what the unsharded `eval` prints.
    /// Parts of different runs (policy, seed, episode count, options, robot) or with missing
    /// or repeated episodes are refused.
    #[arg(long, value_name = "PART.json", num_args = 1..,
          conflicts_with_all = ["policy", "shard", "out", "target_sweep"])]
    pub merge: Vec<std::path::PathBuf>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub robot: RobotArgs,
}

/// What else a part's results depend on (compared by `--merge`).
fn run_identity(
    args: &EvalArgs,
    env_config: &dt_sim::EnvConfig,
) -> anyhow::Result<serde_json::Value> {
    Ok(serde_json::json!({
        "gait": args.what.gait,
        "velocity": args.what.velocity,
        "target_return": args.what.target_return,
        "int8": args.int8,
        "robot_crc32": format!("{:08x}", crc32fast::hash(args.robot.urdf_text()?.as_bytes())),
        "env": serde_json::to_value(env_config)?,
    }))
}

/// Prints `summary` as `eval` does.
fn print_summary(json: bool, policy: &str, summary: &EvalSummary) -> anyhow::Result<()> {
    if json {
        println!("{}", dt_study::records::to_json_line(summary)?);
    } else {
        print_table(policy, summary);
    }
    Ok(())
}

/// Runs `tinydt eval`.
pub fn run(args: &EvalArgs) -> anyhow::Result<()> {
    if !args.merge.is_empty() {
        let (policy, results) = dt_study::shards::merge_eval(&args.merge)?;
        return print_summary(args.json, &policy, &EvalSummary::of(&results));
    }
    let policy = args
        .policy
        .clone()
        .ok_or_else(|| anyhow::anyhow!("--policy is required (or --merge PART.json...)"))?;
    let shard = args.shard.resolve()?;
    if shard.is_some() != args.out.is_some() {
        anyhow::bail!(
            "--shard and --out PART.json go together: a shard writes its part for --merge"
        );
    }
    let (model, env_config) = args.robot.load()?;
    let total = args.episodes as usize;
    let range = shard.map_or(0..total, |s| s.range(total));
    let live = crate::live::Live::start(
        &args.live,
        model.clone(),
        &args.robot.urdf_text()?,
        env_config.control_dt(),
    )?;
    let config = eval_config(args, &range);
    let what = args.what.run(&policy, args.int8)?;
    if let Some(n) = args.target_sweep {
        if shard.is_some() {
            anyhow::bail!("--target-sweep runs whole; drop --shard");
        }
        return run_sweep(args, n as usize, &model, &env_config, config, &what);
    }
    let label = shard.unwrap_or(crate::shard::Shard::ALL).label(total);
    let (identity, digest) = match shard {
        Some(_) => (
            run_identity(args, &env_config)?,
            dt_eval::policy_digest(&what.spec)?,
        ),
        None => (serde_json::Value::Null, String::new()),
    };
    let robot = dt_eval::RobotEnv {
        model: &model,
        env: &env_config,
    };
    let results = evaluate_shown(&robot, config, &what, live.as_ref(), &label)?;
    match (shard, &args.out) {
        (Some(s), Some(out)) => {
            let part = EvalPart {
                format: PART_FORMAT.into(),
                policy,
                policy_digest: digest,
                run: identity,
                seed: args.seed,
                episodes: total,
                shard: [s.index, s.count],
                range: [range.start, range.end],
                results,
            };
            dt_study::records::write_json(out, &part)?;
            eprintln!("{label}: written to {}", out.display());
            Ok(())
        }
        _ => print_summary(args.json, &policy, &EvalSummary::of(&results)),
    }
}

/// The evaluation of `args` for the run's episodes `range`.
fn eval_config(args: &EvalArgs, range: &std::ops::Range<usize>) -> EvalConfig {
    EvalConfig {
        threads: threads_for(args.live.workers(args.threads), range.len().max(1)),
        batch: if args.live.realtime {
            1
        } else {
            batch_or_default(args.batch as usize)
        },
        first: range.start,
        ..EvalConfig::new(range.len(), args.seed)
    }
}

/// Evaluates `what` on `config`'s episodes with a progress bar labelled `label`, every step
/// shown by the live view when there is one.
fn evaluate_shown(
    robot: &dt_eval::RobotEnv<'_>,
    config: EvalConfig,
    what: &PolicyRun,
    live: Option<&crate::live::Live>,
    label: &str,
) -> anyhow::Result<Vec<dt_sim::EpisodeResult>> {
    if config.episodes == 0 {
        return Ok(Vec::new());
    }
    let bar = progress(config.episodes as u64, label);
    let on_step = |index: usize, t: &dt_sim::Transition<'_>| {
        if let Some(live) = live {
            live.step(index, t);
        }
    };
    let on_done = |_: &dt_sim::EpisodeResult| bar.inc(1);
    let watch = dt_eval::Watch {
        on_done: &on_done,
        on_step: &on_step,
    };
    let results = dt_eval::evaluate(robot.model, robot.env, config, what, watch);
    bar.finish_and_clear();
    Ok(results?)
}

/// `tinydt eval --target-sweep N`.
fn run_sweep(
    args: &EvalArgs,
    n: usize,
    model: &std::sync::Arc<dt_sim::RobotModel>,
    env: &dt_sim::EnvConfig,
    config: EvalConfig,
    what: &PolicyRun,
) -> anyhow::Result<()> {
    use dt_eval::conditioning::{measure, DemoReturns, Measurement, RobotEnv};
    let name = &what.spec.name();
    let policy = std::path::Path::new(name);
    if !(name.ends_with(".tdt") || name.ends_with(".safetensors")) {
        anyhow::bail!(
            "--target-sweep: {name} is not a decision transformer (a .tdt blob or .safetensors checkpoint)"
        );
    }
    if args.what.target_return.is_some() {
        anyhow::bail!("--target-sweep picks its own targets; drop --target-return");
    }
    let beside = |name: &str| {
        policy
            .parent()
            .and_then(|d| d.parent())
            .map(|run| run.join(name))
    };
    let demos_dir = match args.demos.clone().or_else(|| beside("demos")) {
        Some(d) if d.join("dataset.json").is_file() => d,
        Some(d) => anyhow::bail!(
            "{}: no dataset.json; pass --demos DIR (a `tinydt collect` output) for the sweep's range",
            d.display()
        ),
        None => anyhow::bail!("--target-sweep needs --demos DIR for its range"),
    };
    let demos = DemoReturns::read(&demos_dir)?;
    let blob = name.ends_with(".tdt");
    if args.probe.is_some() && !blob {
        anyhow::bail!("--probe runs on a .tdt blob (the deployable path), not a checkpoint");
    }
    let probe_dir = match &args.probe {
        Some(d) => Some(d.clone()),
        None if blob => beside("heldout").filter(|d| d.is_dir()),
        None => None,
    };
    // Read before the sweep, so a bad directory fails at once.
    let probe_episodes = match &probe_dir {
        Some(dir) => Some(dt_eval::load::load_trajectories(dir)?),
        None => None,
    };
    let bar = progress(
        (demos.targets(n).len() * config.episodes) as u64,
        "episodes (all targets)",
    );
    let measurement = Measurement {
        what,
        name,
        demos: &demos,
        targets: n,
        probe_on: probe_episodes.map(|e| (e, args.seed)),
    };
    let c = measure(&RobotEnv { model, env }, config, measurement, &|| {
        bar.inc(1)
    });
    bar.finish_and_clear();
    let c = c?;
    if args.json {
        println!("{}", dt_study::records::to_json_line(&c)?);
    } else {
        print!("{}", crate::conditioning::table(&c, &demos));
    }
    Ok(())
}

fn print_table(name: &str, s: &EvalSummary) {
    println!(
        "policy {name}: {} episodes, fall rate {:.1}%",
        s.reward.n,
        100.0 * s.fall_rate
    );
    println!(
        "{:<18} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}",
        "", "mean", "std", "median", "p25", "p75", "min", "max"
    );
    for (label, x) in [
        ("return", &s.reward),
        ("length (steps)", &s.length),
        ("forward (m/s)", &s.forward_speed),
        ("lateral drift (m)", &s.lateral_drift),
        ("heading change", &s.heading_change),
        ("distance (m)", &s.distance),
    ] {
        println!(
            "{:<18} {:>9.3} {:>9.3} {:>9.3} {:>9.3} {:>9.3} {:>9.3} {:>9.3}",
            label, x.mean, x.std, x.median, x.p25, x.p75, x.min, x.max
        );
    }
    let t = &s.terms;
    println!(
        "return by term (mean per episode): 2·v_xy {:.1}, −v_z {:.1}, −0.05·ω_xy {:.1}, +0.5·ω_z {:+.1}, −0.01·δa {:.1}, clip {:.1}",
        t.speed, t.vertical, t.tilt, t.yaw, t.smoothness, t.clip
    );
    let g = &s.gait;
    println!(
        "gait: {:.2} strides/s, duty factor {:.2?}, roll/pitch variance {:.4} rad², jerk {:.0} rad/s³, similarity to Bittle's gaits {:.2}",
        g.stride_frequency, g.duty_factor, g.roll_pitch_variance, g.jerk, g.similarity
    );
}
