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
    /// Also time MuJoCo on the same URDF and servos, in this run: the Python interpreter to run
    /// `benches/sim_mujoco.py` with (it needs `pip install mujoco`). Adds MuJoCo's steps/s,
    /// its real-time factor and the ratio of ours to it.
    #[arg(long, value_name = "PYTHON")]
    pub mujoco: Option<std::path::PathBuf>,
    /// MuJoCo's time step for `--mujoco` (s). Default 0.001.
    #[arg(long, default_value_t = 0.001, requires = "mujoco")]
    pub mujoco_dt: f64,
    #[command(flatten)]
    pub robot: RobotArgs,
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
    if !(args.mujoco_dt.is_finite() && args.mujoco_dt > 0.0 && args.mujoco_dt <= 0.01) {
        anyhow::bail!("--mujoco-dt must be in (0, 0.01] s, got {}", args.mujoco_dt);
    }
    // First, so that a wrong `--mujoco` fails before the timing.
    let mujoco = match &args.mujoco {
        Some(python) => Some(mujoco_steps(python, args, &config)?),
        None => None,
    };
    let substeps = config.substeps as f64;
    let duration = Duration::from_secs_f64(args.seconds);
    let counts: Vec<anyhow::Result<(u64, f64)>> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..args.threads)
            .map(|t| {
                let (model, config) = (model.clone(), config.clone());
                scope.spawn(move || trot_for(Env::new(model, config)?, t, duration))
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
    let real_time = control_per_sec * config.control_dt() as f64;
    // MuJoCo runs on one thread: compare it with ours per thread, per step and per simulated
    // second.
    let threads = args.threads as f64;
    let versus = mujoco.as_ref().map(|m| {
        (
            physics_per_sec / threads / m.steps_per_sec,
            real_time / threads / m.real_time_factor(),
        )
    });
    if args.json {
        let mut out = json!({
            "physics_steps_per_sec": physics_per_sec,
            "control_steps_per_sec": control_per_sec,
            "threads": args.threads,
            "solver_iterations": config.physics.solver_iterations,
            "dt": config.physics.dt,
            "real_time_factor": real_time,
        });
        if let (Some(m), Some((steps, time))) = (&mujoco, versus) {
            out["mujoco_physics_steps_per_sec"] = json!(m.steps_per_sec);
            out["mujoco_dt"] = json!(m.dt);
            out["mujoco_real_time_factor"] = json!(m.real_time_factor());
            out["steps_per_sec_vs_mujoco"] = json!(steps);
            out["real_time_vs_mujoco"] = json!(time);
            out["mujoco"] = json!(m.version);
        }
        println!("{out}");
    } else {
        println!(
            "{} thread(s): {:.0} physics steps/s, {:.0} control steps/s ({:.0}x real time)",
            args.threads, physics_per_sec, control_per_sec, real_time
        );
        if let (Some(m), Some((steps, time))) = (&mujoco, versus) {
            println!(
                "MuJoCo {} (1 thread, {} s steps): {:.0} physics steps/s ({:.0}x real time); \
                 ours per thread: {steps:.2}x its steps/s, {time:.2}x its simulated time",
                m.version,
                m.dt,
                m.steps_per_sec,
                m.real_time_factor(),
            );
        }
    }
    Ok(())
}

/// Control steps of the open-loop trot in `env` for `duration` after 200 to warm up (episodes
/// that end start again from seeds `first_seed` + 1000 k), and the seconds they took.
fn trot_for(mut env: Env, first_seed: u64, duration: Duration) -> anyhow::Result<(u64, f64)> {
    let mut trot = Trot::default();
    let mut history = History {
        dt: env.config().control_dt(),
        ..History::default()
    };
    let mut seed = first_seed;
    let mut run = |env: &mut Env, steps: Option<u64>, until: Option<Instant>| {
        let mut n = 0u64;
        loop {
            if steps.is_some_and(|s| n >= s) || until.is_some_and(|u| Instant::now() >= u) {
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
}

/// MuJoCo's speed on the same robot, from `benches/sim_mujoco.py`.
struct MujocoSpeed {
    steps_per_sec: f64,
    dt: f64,
    version: String,
}

impl MujocoSpeed {
    /// Simulated seconds per wall second.
    fn real_time_factor(&self) -> f64 {
        self.steps_per_sec * self.dt
    }
}

fn mujoco_steps(
    python: &std::path::Path,
    args: &SimBenchArgs,
    env: &dt_sim::EnvConfig,
) -> anyhow::Result<MujocoSpeed> {
    let urdf = match &args.robot.urdf {
        Some(path) => path.display().to_string(),
        None => format!("{}/../../assets/bittle.urdf", env!("CARGO_MANIFEST_DIR")),
    };
    let servo = dt_expert::sim_settings(env)["servo"].to_string();
    // The gait we time, so that MuJoCo walks the same one.
    let trot = Trot::default();
    let trot = json!({
        "period": trot.period,
        "shoulder_amplitude": trot.shoulder_amplitude,
        "knee_lift": trot.knee_lift,
    })
    .to_string();
    let (seconds, dt) = (args.seconds.to_string(), args.mujoco_dt.to_string());
    let out = crate::python_bench::python_bench(
        "--mujoco",
        python,
        "sim_mujoco.py",
        &[
            "--urdf",
            &urdf,
            "--servo",
            &servo,
            "--trot",
            &trot,
            "--seconds",
            &seconds,
            "--dt",
            &dt,
        ],
    )?;
    let steps_per_sec = out["physics_steps_per_sec"]
        .as_f64()
        .context("--mujoco: benches/sim_mujoco.py printed no physics_steps_per_sec")?;
    Ok(MujocoSpeed {
        steps_per_sec,
        dt: args.mujoco_dt,
        version: out["mujoco"].as_str().unwrap_or("?").to_string(),
    })
}
