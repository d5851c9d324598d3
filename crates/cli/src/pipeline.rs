//! `tinydt pipeline`: the paper's whole study in one command, each stage skipped when its
//! output already exists for the same configuration.
//!
//! Stages: select gaits → collect demonstrations → train the decision transformer and the BC
//! baseline → compress into the variants → evaluate the expert, BC and every variant on the
//! same seeds → report. A stage writes `.stamps/STAGE.json` (the configuration it depends on
//! and its time) only when it finished, so a run stopped at any point resumes at the first
//! stage whose stamp is missing or stale.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context};
use clap::Args;
use dt_compress::{ExportOptions, Order, PruneSpec, Variant};
use dt_expert::{collect, select, Actor, CollectConfig, GaitKind};
use dt_model::{Dataset, TrainConfig};
use dt_runtime::Granularity;
use dt_sim::{episode_seed, EvalConfig, EvalSummary, ACTION_DIM, STATE_DIM};
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};

use crate::eval::{evaluate_policy, progress, PolicyRun};
use crate::train::{load_trajectories, ModelKind, TrainArgs};

/// Run the whole study: demonstrations, training, compression, evaluation, report.
#[derive(Debug, Args)]
pub struct PipelineArgs {
    /// `quick` (a few minutes on 2 cores) or `paper` (the paper's scale).
    #[arg(long)]
    pub preset: Option<String>,
    /// Run directory [default: runs/PRESET].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Run seed (demonstrations, training, evaluation seeds derive from it).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Worker threads for simulation (0: every core). Results do not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
    /// A TOML file setting any option of the run (see `config.toml` in a run directory for
    /// every key); flags win over it.
    #[arg(long, value_name = "FILE.toml")]
    pub config: Option<PathBuf>,
    /// Redo every stage, even those whose outputs are up to date.
    #[arg(long)]
    pub force: bool,
    /// Print the report's JSON at the end instead of the summary.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub robot: crate::robot_args::RobotArgs,
}

/// Every option of a run. A preset fills them; `--config` and flags override.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PipelineConfig {
    /// The model and training preset (`quick`, `paper`).
    pub preset: String,
    /// Run seed.
    pub seed: u64,
    /// Simulation threads (0: every core).
    pub threads: usize,
    /// Episodes per candidate gait when selecting gaits.
    pub gait_episodes: usize,
    /// Demonstrations to collect.
    pub demos: usize,
    /// Training steps of the decision transformer and of the BC baseline.
    pub train_steps: usize,
    /// BC trains on this best fraction of the demonstrations.
    pub bc_top: f32,
    /// Evaluation episodes per policy (the same seeds for every one).
    pub eval_episodes: usize,
    /// Bit widths of the quantized variants (Q8 … Q1).
    pub bits: Vec<u8>,
    /// Values per quantization scale.
    pub group_size: u16,
    /// Unstructured (L1) pruning fraction of the P variants.
    pub prune_unstructured: f32,
    /// Structured (L2, MLP neurons) pruning fraction of the P variants.
    pub prune_structured: f32,
    /// Fine-tuning after pruning (P+FT+Q4) and QAT, as a fraction of `train_steps`.
    pub finetune_fraction: f32,
    /// Evaluation episodes of the expert, fp32 and Q4 also written as MCAP.
    pub mcap_episodes: usize,
}

impl PipelineConfig {
    /// A preset's configuration.
    pub fn preset(name: &str) -> anyhow::Result<PipelineConfig> {
        let quick = PipelineConfig {
            preset: "quick".into(),
            seed: 0,
            threads: 0,
            gait_episodes: 10,
            demos: 100,
            train_steps: 1500,
            bc_top: 0.5,
            eval_episodes: 20,
            bits: vec![8, 7, 6, 5, 4, 3, 2, 1],
            group_size: 32,
            prune_unstructured: 0.3,
            prune_structured: 0.25,
            finetune_fraction: 0.2,
            mcap_episodes: 1,
        };
        match name {
            "quick" => Ok(quick),
            "paper" => Ok(PipelineConfig {
                preset: "paper".into(),
                gait_episodes: 20,
                demos: 1500,
                train_steps: 4000,
                eval_episodes: 250,
                ..quick
            }),
            other => bail!("--preset {other}: expected quick or paper"),
        }
    }

    /// Checks the numbers.
    pub fn validate(&self) -> anyhow::Result<()> {
        if self.demos == 0 || self.eval_episodes == 0 || self.train_steps == 0 {
            bail!("config: demos, eval_episodes and train_steps must be at least 1");
        }
        if self.gait_episodes == 0 {
            bail!("config: gait_episodes must be at least 1");
        }
        if let Some(b) = self.bits.iter().find(|b| !(1..=8).contains(*b)) {
            bail!("config: bits {b} is not 1 to 8");
        }
        if self.group_size == 0 {
            bail!("config: group_size must be at least 1");
        }
        for (v, name) in [
            (self.bc_top, "bc_top"),
            (self.prune_unstructured, "prune_unstructured"),
            (self.prune_structured, "prune_structured"),
            (self.finetune_fraction, "finetune_fraction"),
        ] {
            if !(0.0..=1.0).contains(&v) {
                bail!("config: {name} {v} must be a fraction in [0, 1]");
            }
        }
        if self.bc_top == 0.0 {
            bail!("config: bc_top must be above 0");
        }
        Ok(())
    }

    fn finetune_steps(&self) -> usize {
        ((self.train_steps as f64 * self.finetune_fraction as f64).round() as usize).max(1)
    }
}

/// The configuration `args` describe: the preset, then the file, then the flags.
pub fn resolve(args: &PipelineArgs) -> anyhow::Result<PipelineConfig> {
    let file: Option<toml::Table> = match &args.config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("{}: cannot read", path.display()))?;
            Some(
                text.parse::<toml::Table>()
                    .map_err(|e| anyhow::anyhow!("{}: not TOML: {e}", path.display()))?,
            )
        }
        None => None,
    };
    let preset = args
        .preset
        .clone()
        .or_else(|| {
            file.as_ref()
                .and_then(|t| t.get("preset"))
                .and_then(|v| v.as_str().map(String::from))
        })
        .unwrap_or_else(|| "quick".into());
    let mut cfg = PipelineConfig::preset(&preset)?;
    if let (Some(table), Some(path)) = (file, &args.config) {
        let mut base = toml::Table::try_from(&cfg)?;
        for (k, v) in table {
            base.insert(k, v);
        }
        cfg = base
            .try_into()
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        cfg.preset = preset;
    }
    if let Some(s) = args.seed {
        cfg.seed = s;
    }
    if let Some(t) = args.threads {
        cfg.threads = t;
    }
    cfg.validate()?;
    Ok(cfg)
}

/// What a stage depends on, stored in its stamp.
fn stage_inputs(cfg: &PipelineConfig, robot: &str, stage: &str) -> Value {
    let gaits = json!({"seed": cfg.seed, "gait_episodes": cfg.gait_episodes, "robot": robot});
    let collect = json!({"gaits": gaits, "demos": cfg.demos});
    let train = json!({"collect": collect, "preset": cfg.preset, "train_steps": cfg.train_steps, "bc_top": cfg.bc_top});
    let compress = json!({"train": train, "bits": cfg.bits, "group_size": cfg.group_size,
        "prune_unstructured": cfg.prune_unstructured, "prune_structured": cfg.prune_structured,
        "finetune_fraction": cfg.finetune_fraction});
    let evaluate = json!({"compress": compress, "eval_episodes": cfg.eval_episodes, "mcap_episodes": cfg.mcap_episodes});
    match stage {
        "gaits" => gaits,
        "collect" => collect,
        "train" => train,
        "compress" => compress,
        "evaluate" => evaluate,
        _ => json!({"evaluate": evaluate}),
    }
}

/// One stage's timing for the report.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StageTime {
    /// Stage name.
    pub name: String,
    /// Seconds it took when it ran.
    pub seconds: f64,
    /// Whether this run skipped it (up to date).
    pub skipped: bool,
}

struct Run {
    dir: PathBuf,
    robot: String,
    cfg: PipelineConfig,
    force: bool,
    times: Vec<StageTime>,
}

const STAGES: [&str; 6] = [
    "gaits", "collect", "train", "compress", "evaluate", "report",
];

impl Run {
    fn stamp_path(&self, stage: &str) -> PathBuf {
        self.dir.join(".stamps").join(format!("{stage}.json"))
    }

    /// Runs `f` unless the stage's stamp matches; prints one line either way.
    fn stage(
        &mut self,
        stage: &str,
        what: &str,
        f: impl FnOnce(&Run) -> anyhow::Result<()>,
    ) -> anyhow::Result<()> {
        let n = STAGES.iter().position(|s| *s == stage).unwrap_or(0) + 1;
        let inputs = stage_inputs(&self.cfg, &self.robot, stage);
        let path = self.stamp_path(stage);
        let old: Option<Value> = std::fs::read(&path)
            .ok()
            .and_then(|b| serde_json::from_slice(&b).ok());
        let fresh = old.as_ref().map(|o| o["inputs"] == inputs).unwrap_or(false);
        // A stage is only up to date if every stage before it is.
        let upstream_ran = self.times.iter().any(|t| !t.skipped);
        if fresh && !self.force && !upstream_ran && stage != "report" {
            let seconds = old
                .as_ref()
                .and_then(|o| o["seconds"].as_f64())
                .unwrap_or(0.0);
            eprintln!("[{n}/6] {stage}: up to date, skipped ({what})");
            self.times.push(StageTime {
                name: stage.into(),
                seconds,
                skipped: true,
            });
            return Ok(());
        }
        eprintln!("[{n}/6] {stage}: {what}");
        let start = Instant::now();
        let _ = std::fs::remove_file(&path);
        f(self).with_context(|| format!("stage {stage}"))?;
        let seconds = start.elapsed().as_secs_f64();
        eprintln!("[{n}/6] {stage}: done in {seconds:.1} s");
        std::fs::create_dir_all(self.dir.join(".stamps"))?;
        crate::blob_cmds::write_atomic(
            &path,
            serde_json::to_vec_pretty(&json!({"inputs": inputs, "seconds": seconds}))?.as_slice(),
        )?;
        self.times.push(StageTime {
            name: stage.into(),
            seconds,
            skipped: false,
        });
        Ok(())
    }
}

/// The variants the pipeline makes: name, display label and how.
pub fn variants(cfg: &PipelineConfig) -> Vec<(String, String, Variant)> {
    let g = Granularity::Group(cfg.group_size);
    let train = TrainConfig {
        lr: 3e-4,
        warmup_steps: cfg.finetune_steps() / 10,
        seed: cfg.seed,
        ..TrainConfig::default()
    };
    let plain = |export: ExportOptions| Variant {
        export,
        prune: PruneSpec::default(),
        order: Order::PruneThenQuantize,
        finetune_steps: 0,
        qat: false,
        train: train.clone(),
    };
    let p = PruneSpec {
        unstructured: cfg.prune_unstructured,
        structured: cfg.prune_structured,
        heads: 0.0,
        global: false,
    };
    let mut v = vec![(
        "fp32".to_string(),
        "fp32".to_string(),
        plain(ExportOptions::fp32()),
    )];
    for &b in &cfg.bits {
        v.push((
            format!("q{b}"),
            format!("Q{b}"),
            plain(ExportOptions::quantized(b, g)),
        ));
    }
    let q4 = ExportOptions::quantized(4, g);
    v.push((
        "p".into(),
        "P".into(),
        Variant {
            prune: p,
            ..plain(ExportOptions::fp32())
        },
    ));
    v.push((
        "p_q4".into(),
        "P+Q4".into(),
        Variant {
            prune: p,
            ..plain(q4)
        },
    ));
    v.push((
        "q4_p".into(),
        "Q4+P".into(),
        Variant {
            prune: p,
            order: Order::QuantizeThenPrune,
            ..plain(q4)
        },
    ));
    v.push((
        "p_ft_q4".into(),
        "P+FT+Q4".into(),
        Variant {
            prune: p,
            finetune_steps: cfg.finetune_steps(),
            ..plain(q4)
        },
    ));
    v.push((
        "qat4".into(),
        "QAT-4".into(),
        Variant {
            finetune_steps: cfg.finetune_steps(),
            qat: true,
            ..plain(q4)
        },
    ));
    v
}

/// Runs `tinydt pipeline`.
pub fn run(args: &PipelineArgs) -> anyhow::Result<()> {
    let cfg = resolve(args)?;
    let dir = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(&cfg.preset));
    std::fs::create_dir_all(&dir).with_context(|| format!("{}: cannot create", dir.display()))?;
    crate::blob_cmds::write_atomic(
        &dir.join("config.toml"),
        toml::to_string_pretty(&cfg)?.as_bytes(),
    )?;
    let started = Instant::now();
    let mut run = Run {
        dir: dir.clone(),
        robot: format!("{:?}", args.robot),
        cfg: cfg.clone(),
        force: args.force,
        times: Vec::new(),
    };
    let (model, env_config) = args.robot.load()?;
    let urdf = args.robot.urdf_text()?;

    run.stage(
        "gaits",
        &format!("scoring 6 gaits on {} episodes each", cfg.gait_episodes),
        |r| {
            let scores = select(
                &model,
                &env_config,
                0.2,
                r.cfg.gait_episodes,
                r.cfg.seed,
                r.cfg.threads,
                2,
            )?;
            let selected: Vec<_> = scores
                .iter()
                .filter(|s| s.selected)
                .map(|s| s.gait)
                .collect();
            crate::blob_cmds::write_atomic(
                &r.dir.join("gaits.json"),
                serde_json::to_vec_pretty(&json!({"selected": selected, "gaits": scores}))?
                    .as_slice(),
            )
        },
    )?;
    let gaits: Vec<GaitKind> = {
        let v: Value = serde_json::from_slice(&std::fs::read(dir.join("gaits.json"))?)?;
        serde_json::from_value(v["selected"].clone())?
    };
    if gaits.is_empty() {
        bail!("{}: no gait was selected", dir.join("gaits.json").display());
    }

    let demos = dir.join("demos");
    run.stage(
        "collect",
        &format!("{} demonstrations with {:?}", cfg.demos, gaits),
        |r| {
            let _ = std::fs::remove_dir_all(&demos);
            let c = CollectConfig {
                episodes: r.cfg.demos,
                seed: r.cfg.seed,
                threads: r.cfg.threads,
                gaits: gaits.clone(),
                ..CollectConfig::default()
            };
            let bar = progress(c.episodes as u64, "episodes");
            let out = collect(&model, &env_config, &urdf, &c, &demos, &|_| bar.inc(1));
            bar.finish_and_clear();
            out?;
            Ok(())
        },
    )?;

    let models = dir.join("models");
    run.stage(
        "train",
        &format!(
            "decision transformer and BC, {} steps each",
            cfg.train_steps
        ),
        |r| {
            let data = Dataset::new(load_trajectories(&demos)?, STATE_DIM, ACTION_DIM)?;
            for (kind, name) in [(ModelKind::Dt, "dt"), (ModelKind::Bc, "bc")] {
                let t = TrainArgs {
                    data: demos.clone(),
                    out: models.join(format!("{name}.safetensors")),
                    preset: r.cfg.preset.clone(),
                    model: kind,
                    steps: Some(r.cfg.train_steps),
                    batch_size: 64,
                    lr: None,
                    seed: r.cfg.seed,
                    bc_top: r.cfg.bc_top,
                    checkpoint_every: 250,
                    resume: false,
                    json: false,
                };
                let v = crate::train::train_on(&t, &data, true)?;
                eprintln!(
                    "      {name}: final loss {:.5} in {:.1} s",
                    v["final_loss"].as_f64().unwrap_or(f64::NAN),
                    v["seconds"].as_f64().unwrap_or(0.0)
                );
            }
            Ok(())
        },
    )?;

    let all = variants(&cfg);
    run.stage("compress", &format!("{} variants", all.len()), |_| {
        let dt = crate::model_policy::read_checkpoint(&models.join("dt.safetensors"))?;
        let fp32_bytes = std::fs::metadata(models.join("dt.safetensors"))?.len();
        let data = Dataset::new(load_trajectories(&demos)?, STATE_DIM, ACTION_DIM)?;
        let mut records = Vec::new();
        for (name, label, v) in &all {
            let bar = progress(v.finetune_steps as u64, "fine-tuning steps");
            if v.finetune_steps == 0 {
                bar.finish_and_clear();
            }
            let made = dt_compress::compress(&dt, v, Some(&data), |p| bar.set_position(p.step as u64));
            bar.finish_and_clear();
            let made = made.with_context(|| format!("variant {name}"))?;
            let path = models.join(format!("{name}.tdt"));
            crate::blob_cmds::write_atomic(&path, &made.blob)?;
            let m = dt_runtime::Model::parse(&made.blob)?;
            let stats = crate::blob_cmds::blob_stats(&m);
            records.push(json!({
                "name": name, "label": label, "bits": v.export.bits,
                "prune": {"unstructured": v.prune.unstructured, "structured": v.prune.structured,
                          "order": match v.order { Order::PruneThenQuantize => "pq", Order::QuantizeThenPrune => "qp" },
                          "finetune_steps": v.finetune_steps, "qat": v.qat},
                "file": path.file_name().map(|f| f.to_string_lossy().into_owned()),
                "file_bytes": made.blob.len(), "params": stats.params, "sparsity": stats.sparsity(),
                "size_reduction": 1.0 - made.blob.len() as f64 / fp32_bytes as f64,
                "fp32_safetensors_bytes": fp32_bytes, "scratch_bytes": m.scratch_bytes(),
            }));
            eprintln!("      {label}: {} bytes", made.blob.len());
        }
        crate::blob_cmds::write_atomic(&models.join("variants.json"), serde_json::to_vec_pretty(&records)?.as_slice())
    })?;

    let eval_dir = dir.join("eval");
    run.stage(
        "evaluate",
        &format!(
            "expert, BC and {} variants on {} episodes each",
            all.len(),
            cfg.eval_episodes
        ),
        |r| {
            std::fs::create_dir_all(&eval_dir)?;
            let config = EvalConfig {
                threads: crate::eval::threads_for(r.cfg.threads, r.cfg.eval_episodes),
                batch: crate::eval::DEFAULT_BATCH,
                ..EvalConfig::new(r.cfg.eval_episodes, eval_seed(r.cfg.seed))
            };
            let mut policies = vec![
                ("expert".to_string(), "expert".to_string()),
                (
                    "bc".to_string(),
                    models.join("bc.safetensors").display().to_string(),
                ),
            ];
            for (name, _, _) in &all {
                policies.push((
                    name.clone(),
                    models.join(format!("{name}.tdt")).display().to_string(),
                ));
            }
            for (name, policy) in &policies {
                let what = PolicyRun {
                    policy: policy.clone(),
                    gait: gaits[0].name().to_string(),
                    velocity: 0.2,
                    target_return: None,
                    int8: false,
                };
                let bar = progress(config.episodes as u64, &format!("episodes ({name})"));
                let results = evaluate_policy(&model, &env_config, config, &what, &|_| bar.inc(1));
                bar.finish_and_clear();
                let results = results?;
                let mut v = json!({
                    "name": name,
                    "policy": policy,
                    "episodes": results.iter().map(|e| json!({"index": e.index, "seed": e.seed,
                        "return": e.episode_return, "length": e.length, "fell": e.fell,
                        "forward_speed": e.forward_speed})).collect::<Vec<_>>(),
                    "summary": crate::eval::summary_json(&EvalSummary::of(&results)),
                });
                if policy.ends_with(".tdt") {
                    let (us, scratch) = latency(Path::new(policy))?;
                    v["us_per_action"] = json!(us);
                    v["scratch_bytes"] = json!(scratch);
                }
                crate::blob_cmds::write_atomic(
                    &eval_dir.join(format!("{name}.json")),
                    serde_json::to_vec_pretty(&v)?.as_slice(),
                )?;
                eprintln!(
                    "      {name}: mean return {:.1}",
                    v["summary"]["reward"]["mean"].as_f64().unwrap_or(f64::NAN)
                );
                if ["expert", "fp32", "q4"].contains(&name.as_str()) {
                    record(
                        &model,
                        &env_config,
                        &urdf,
                        &what,
                        name,
                        r.cfg.mcap_episodes,
                        config.seed,
                        &eval_dir,
                    )?;
                }
            }
            Ok(())
        },
    )?;

    let report_start = Instant::now();
    let mut times = run.times.clone();
    times.push(StageTime {
        name: "report".into(),
        seconds: 0.0,
        skipped: false,
    });
    crate::report::write(&dir, &cfg, &times, &all, started.elapsed().as_secs_f64())?;
    // Written again with its own time, so the report states every stage's (it is cheap).
    let report_seconds = report_start.elapsed().as_secs_f64();
    if let Some(t) = times.last_mut() {
        t.seconds = report_seconds;
    }
    let report = crate::report::write(&dir, &cfg, &times, &all, started.elapsed().as_secs_f64())?;
    eprintln!("[6/6] report: done in {report_seconds:.1} s");
    if args.json {
        println!("{report}");
    } else {
        println!("{}", crate::report::summary(&report));
        println!("report: {}", dir.join("report.md").display());
    }
    Ok(())
}

/// The evaluation seed of a run: apart from the demonstrations' seed.
pub fn eval_seed(seed: u64) -> u64 {
    seed ^ 0x5eed_e7a1
}

/// Median µs per action of a blob on a full context (fastest kernel), and its scratch bytes.
fn latency(path: &Path) -> anyhow::Result<(f64, usize)> {
    let bytes = crate::model_policy::read_blob(path)?;
    let m = crate::model_policy::parse_blob(path, &bytes)?;
    let c = *m.config();
    let k = c.context;
    let states = vec![0.1f32; k * c.state_dim];
    let actions = vec![0.0f32; (k - 1) * c.act_dim];
    let rtg: Vec<f32> = (0..k).map(|i| 100.0 - i as f32).collect();
    let ts: Vec<u32> = (0..k as u32).map(|t| t + 100).collect();
    let ctx = dt_runtime::Context {
        states: &states,
        actions: &actions,
        returns_to_go: &rtg,
        timesteps: &ts,
    };
    let mut scratch = vec![0.0; m.scratch_len()];
    let mut out = vec![0.0; c.act_dim];
    let mut times = Vec::new();
    for i in 0..40 {
        let t = Instant::now();
        m.infer(&ctx, &mut scratch, &mut out)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        if i >= 5 {
            times.push(t.elapsed().as_secs_f64() * 1e6);
        }
    }
    times.sort_by(f64::total_cmp);
    Ok((times[times.len() / 2], m.scratch_bytes()))
}

/// Writes the first `n` evaluation episodes of `what` as MCAP (`eval/NAME-episode-NNNNNN.mcap`).
#[allow(clippy::too_many_arguments)]
fn record(
    model: &std::sync::Arc<dt_sim::RobotModel>,
    env_config: &dt_sim::EnvConfig,
    urdf: &str,
    what: &PolicyRun,
    name: &str,
    n: usize,
    seed: u64,
    dir: &Path,
) -> anyhow::Result<()> {
    let mut env = dt_sim::Env::new(model.clone(), env_config.clone())?;
    let source = crate::model_policy::PolicySource::parse(&what.policy)?;
    for i in 0..n {
        let s = episode_seed(seed, i as u64);
        let path = dir.join(format!("{name}-{}", dt_expert::episode_file_name(i)));
        let actor = Actor {
            name: name.to_string(),
            velocity: what.velocity,
            action_noise: 0.0,
        };
        let config = json!({"pipeline_policy": name, "policy": what.policy, "eval_seed": seed, "episode_index": i});
        match &source {
            crate::model_policy::PolicySource::Builtin(_) => {
                let gait = GaitKind::parse(&what.gait)?.gait();
                let mut expert = dt_expert::Expert::new(
                    model,
                    dt_expert::Command {
                        gait,
                        velocity: what.velocity,
                        action_noise: 0.0,
                        seed: 0,
                    },
                )?;
                dt_expert::record_episode(
                    &mut env,
                    &mut expert,
                    urdf,
                    &config,
                    &actor,
                    i,
                    s,
                    &path,
                )?;
            }
            crate::model_policy::PolicySource::Blob(p) => {
                let bytes = crate::model_policy::read_blob(p)?;
                let blob = crate::model_policy::parse_blob(p, &bytes)?;
                let target = blob.config().return_scale;
                let plan = dt_runtime::Plan::new(dt_runtime::Kernel::best());
                let mut policy = dt_sim::RuntimePolicy::new(blob, plan, target)
                    .map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?;
                dt_expert::record_episode(
                    &mut env,
                    &mut policy,
                    urdf,
                    &config,
                    &actor,
                    i,
                    s,
                    &path,
                )?;
            }
            crate::model_policy::PolicySource::Checkpoint(_) => {
                bail!("{name}: only the expert and blobs are recorded")
            }
        }
    }
    Ok(())
}
