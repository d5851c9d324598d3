//! `tinydt bench`: speed measurements, printed for BENCHMARKS.md.

use std::time::{Duration, Instant};

use anyhow::Context;
use clap::{Args, Subcommand};
use dt_sim::{Env, History, Policy, Trot};
use serde_json::json;

use crate::robot_args::RobotArgs;

/// What to measure.
#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Physics steps per second: one robot trotting per thread, summed over the threads.
    Sim(SimBenchArgs),
    /// Runtime inference: microseconds per action on one core (fast and portable kernels),
    /// blob and scratch bytes, and candle's f32 forward of the same model in the same run.
    Runtime(crate::bench_runtime::RuntimeBenchArgs),
    /// Training steps/s and tokens/s of the decision transformer, candle inference actions/s,
    /// and optionally PyTorch on the same model and batch.
    Train(crate::bench_train::TrainBenchArgs),
}

/// Options of `tinydt bench sim`.
#[derive(Debug, Args)]
pub struct SimBenchArgs {
    /// Threads, one robot each.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=256))]
    pub threads: u64,
    /// Seconds to measure, after a warm-up of 200 control steps.
    #[arg(long, default_value_t = 3.0)]
    pub seconds: f64,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub robot: RobotArgs,
}

/// Runs `python benches/SCRIPT ARGS` (a PyTorch baseline) and parses the JSON object it
/// prints last; any failure is one error naming the script and its last line of stderr.
pub fn python_bench(
    python: &std::path::Path,
    script: &str,
    args: &[&str],
) -> anyhow::Result<serde_json::Value> {
    let path = format!("{}/../../benches/{script}", env!("CARGO_MANIFEST_DIR"));
    let output = std::process::Command::new(python)
        .arg(&path)
        .args(args)
        .output()
        .with_context(|| format!("--pytorch {}: cannot run", python.display()))?;
    if !output.status.success() {
        let err = String::from_utf8_lossy(&output.stderr);
        anyhow::bail!(
            "--pytorch: {path} failed: {}",
            err.lines().last().unwrap_or("no output")
        );
    }
    let text = String::from_utf8_lossy(&output.stdout);
    let line = text.lines().last().unwrap_or("");
    serde_json::from_str(line).with_context(|| format!("--pytorch: not JSON: {line}"))
}

/// Runs a bench subcommand.
pub fn run(cmd: &BenchCommand) -> anyhow::Result<()> {
    match cmd {
        BenchCommand::Sim(args) => sim(args),
        BenchCommand::Runtime(args) => crate::bench_runtime::run(args),
        BenchCommand::Train(args) => crate::bench_train::run(args),
    }
}

fn sim(args: &SimBenchArgs) -> anyhow::Result<()> {
    if !(args.seconds.is_finite() && args.seconds > 0.0) {
        anyhow::bail!("--seconds must be a positive number, got {}", args.seconds);
    }
    let (model, config) = args.robot.load()?;
    let substeps = config.substeps as f64;
    let duration = Duration::from_secs_f64(args.seconds);
    let counts: Vec<anyhow::Result<(u64, f64)>> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..args.threads)
            .map(|t| {
                let (model, config) = (model.clone(), config.clone());
                scope.spawn(move || -> anyhow::Result<(u64, f64)> {
                    let mut env = Env::new(model, config)?;
                    let mut trot = Trot::default();
                    let mut history = History {
                        dt: env.config().control_dt(),
                        ..History::default()
                    };
                    let mut seed = t;
                    let mut run = |env: &mut Env, steps: Option<u64>, until: Option<Instant>| {
                        let mut n = 0u64;
                        loop {
                            if steps.is_some_and(|s| n >= s)
                                || until.is_some_and(|u| Instant::now() >= u)
                            {
                                return Ok::<u64, anyhow::Error>(n);
                            }
                            let action = trot.act(&history)?;
                            let step = env.step(&action)?;
                            history.actions.push(action);
                            n += 1;
                            if step.done {
                                seed += 1000;
                                env.reset(seed);
                                history.actions.clear();
                            }
                        }
                    };
                    run(&mut env, Some(200), None)?;
                    let start = Instant::now();
                    let n = run(&mut env, None, Some(start + duration))?;
                    Ok((n, start.elapsed().as_secs_f64()))
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().expect("benchmark thread panicked"))
            .collect()
    });
    let mut control_per_sec = 0.0;
    for c in counts {
        let (n, secs) = c.context("benchmark failed")?;
        control_per_sec += n as f64 / secs;
    }
    let physics_per_sec = control_per_sec * substeps;
    if args.json {
        println!(
            "{}",
            json!({
                "physics_steps_per_sec": physics_per_sec,
                "control_steps_per_sec": control_per_sec,
                "threads": args.threads,
                "solver_iterations": config.physics.solver_iterations,
                "real_time_factor": control_per_sec * config.control_dt() as f64,
            })
        );
    } else {
        println!(
            "{} thread(s): {:.0} physics steps/s, {:.0} control steps/s ({:.0}x real time)",
            args.threads,
            physics_per_sec,
            control_per_sec,
            control_per_sec * config.control_dt() as f64
        );
    }
    Ok(())
}
