//! `tinydt bench`: speed measurements ([`dt_study::bench`]), printed for BENCHMARKS.md.

use clap::{Args, Subcommand};
use dt_study::bench::sim::{measure, SimOptions};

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
    let (model, config) = args.robot.load()?;
    let options = SimOptions {
        threads: args.threads,
        seconds: args.seconds,
        mujoco: args.mujoco.clone(),
        mujoco_dt: args.mujoco_dt,
        urdf: args.robot.urdf.clone(),
    };
    let out = measure(&model, &config, &options)?;
    if args.json {
        println!("{}", dt_study::records::to_json_line(&out)?);
        return Ok(());
    }
    println!(
        "{} thread(s): {:.0} physics steps/s, {:.0} control steps/s ({:.0}x real time)",
        out.threads, out.physics_steps_per_sec, out.control_steps_per_sec, out.real_time_factor
    );
    if let Some(m) = &out.mujoco {
        println!(
            "MuJoCo {} (1 thread, {} s steps): {:.0} physics steps/s ({:.0}x real time); \
             ours per thread: {:.2}x its steps/s, {:.2}x its simulated time",
            m.mujoco,
            m.mujoco_dt,
            m.mujoco_physics_steps_per_sec,
            m.mujoco_real_time_factor,
            m.steps_per_sec_vs_mujoco,
            m.real_time_vs_mujoco,
        );
    }
    Ok(())
}
