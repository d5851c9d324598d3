//! Physics steps per second (`tinydt bench sim`): one robot trotting per thread, summed over
//! the threads, and (with a Python) MuJoCo on the same URDF and servos in the same run.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use dt_sim::{Env, EnvConfig, History, Policy, RobotModel, Trot};
use serde::Serialize;

use crate::error::{bail, Context};
use crate::StudyError;

/// What [`measure`] times.
#[derive(Debug, Clone)]
pub struct SimOptions {
    /// Threads, one robot each.
    pub threads: u64,
    /// Seconds to measure, after a warm-up of 200 control steps.
    pub seconds: f64,
    /// The Python interpreter to time MuJoCo with (`benches/sim_mujoco.py`).
    pub mujoco: Option<PathBuf>,
    /// MuJoCo's time step (s), in (0, 0.01].
    pub mujoco_dt: f64,
    /// The URDF MuJoCo loads (None: the workspace's `assets/bittle.urdf`).
    pub urdf: Option<PathBuf>,
}

/// What `tinydt bench sim --json` prints.
#[derive(Debug, Clone, Serialize)]
pub struct SimBench {
    /// Physics steps per second, summed over the threads.
    pub physics_steps_per_sec: f64,
    /// Control steps per second, summed over the threads.
    pub control_steps_per_sec: f64,
    /// Threads, one robot each.
    pub threads: u64,
    /// The solver's iterations per physics step.
    pub solver_iterations: usize,
    /// The physics time step (s).
    pub dt: f32,
    /// Simulated seconds per wall second, summed over the threads.
    pub real_time_factor: f64,
    /// MuJoCo on one thread, where it was timed.
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    pub mujoco: Option<MujocoVersus>,
}

/// MuJoCo's speed on the same robot, and ours per thread against it.
#[derive(Debug, Clone, Serialize)]
pub struct MujocoVersus {
    /// MuJoCo's physics steps per second (one thread).
    pub mujoco_physics_steps_per_sec: f64,
    /// MuJoCo's time step (s).
    pub mujoco_dt: f64,
    /// MuJoCo's simulated seconds per wall second.
    pub mujoco_real_time_factor: f64,
    /// Our physics steps/s per thread over MuJoCo's.
    pub steps_per_sec_vs_mujoco: f64,
    /// Our simulated time per thread over MuJoCo's.
    pub real_time_vs_mujoco: f64,
    /// MuJoCo's version.
    pub mujoco: String,
}

/// Times the open-loop trot on `options.threads` robots of `model` in `config`.
pub fn measure(
    model: &Arc<RobotModel>,
    config: &EnvConfig,
    options: &SimOptions,
) -> crate::Result<SimBench> {
    if !(options.seconds.is_finite() && options.seconds > 0.0) {
        bail!(
            "--seconds must be a positive number, got {}",
            options.seconds
        );
    }
    let dt_ok = options.mujoco_dt.is_finite() && options.mujoco_dt > 0.0;
    if !(dt_ok && options.mujoco_dt <= 0.01) {
        bail!(
            "--mujoco-dt must be in (0, 0.01] s, got {}",
            options.mujoco_dt
        );
    }
    // First, so that a wrong `--mujoco` fails before the timing.
    let mujoco = match &options.mujoco {
        Some(python) => Some(mujoco_steps(python, options, config)?),
        None => None,
    };
    let duration = Duration::from_secs_f64(options.seconds);
    let counts: Vec<crate::Result<(u64, f64)>> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..options.threads)
            .map(|t| {
                let (model, config) = (model.clone(), config.clone());
                scope.spawn(move || trot_for(Env::new(model, config)?, t, duration))
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join()
                    .unwrap_or_else(|_| Err(StudyError::invalid("a benchmark thread panicked")))
            })
            .collect()
    });
    let mut control_per_sec = 0.0;
    for c in counts {
        let (n, secs) = c.context("benchmark failed")?;
        control_per_sec += n as f64 / secs;
    }
    let physics_per_sec = control_per_sec * config.substeps as f64;
    let real_time = control_per_sec * config.control_dt() as f64;
    // MuJoCo runs on one thread: compare it with ours per thread, per step and per simulated
    // second.
    let threads = options.threads as f64;
    Ok(SimBench {
        physics_steps_per_sec: physics_per_sec,
        control_steps_per_sec: control_per_sec,
        threads: options.threads,
        solver_iterations: config.physics.solver_iterations,
        dt: config.physics.dt,
        real_time_factor: real_time,
        mujoco: mujoco.map(|m| MujocoVersus {
            mujoco_physics_steps_per_sec: m.steps_per_sec,
            mujoco_dt: m.dt,
            mujoco_real_time_factor: m.steps_per_sec * m.dt,
            steps_per_sec_vs_mujoco: physics_per_sec / threads / m.steps_per_sec,
            real_time_vs_mujoco: real_time / threads / (m.steps_per_sec * m.dt),
            mujoco: m.version,
        }),
    })
}

/// Control steps of the open-loop trot in `env` for `duration` after 200 to warm up (episodes
/// that end start again from seeds `first_seed` + 1000 k), and the seconds they took.
fn trot_for(mut env: Env, first_seed: u64, duration: Duration) -> crate::Result<(u64, f64)> {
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
                return Ok::<u64, StudyError>(n);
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

/// The gait [`trot_for`] times, as `benches/sim_mujoco.py` takes it, so that MuJoCo walks the
/// same one.
#[derive(Serialize)]
struct TrotShape {
    period: f32,
    shoulder_amplitude: f32,
    knee_lift: f32,
}

fn mujoco_steps(
    python: &std::path::Path,
    options: &SimOptions,
    env: &EnvConfig,
) -> crate::Result<MujocoSpeed> {
    let urdf = match &options.urdf {
        Some(path) => path.display().to_string(),
        None => format!("{}/../../assets/bittle.urdf", env!("CARGO_MANIFEST_DIR")),
    };
    let servo = dt_expert::sim_settings(env)["servo"].to_string();
    let trot = Trot::default();
    let trot = serde_json::to_string(&TrotShape {
        period: trot.period,
        shoulder_amplitude: trot.shoulder_amplitude,
        knee_lift: trot.knee_lift,
    })?;
    let (seconds, dt) = (options.seconds.to_string(), options.mujoco_dt.to_string());
    let out = super::python_bench(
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
        dt: options.mujoco_dt,
        version: out["mujoco"].as_str().unwrap_or("?").to_string(),
    })
}
