//! The paper's whole study (what `tinydt pipeline` runs), each stage skipped when its output
//! already exists for the same configuration.
//!
//! Stages: select gaits → collect demonstrations → train the decision transformer and the BC
//! baseline → compress into the variants → evaluate the expert, BC and every variant on the
//! same seeds → report. A stage writes `.stamps/STAGE.json` (the configuration it depends on
//! and its time) only when it finished, so a run stopped at any point resumes at the first
//! stage whose stamp is missing or stale.

use std::cell::OnceCell;
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::sync::Arc;
use std::time::Instant;

use crate::error::{bail, Context};
use dt_compress::Order;
use dt_expert::{collect, select, Actor, CollectConfig, GaitKind, Recording, SelectConfig};
use dt_model::{Dataset, DtConfig, ModelKind, TrainConfig, TrainRun};
use dt_sim::{episode_seed, EnvConfig, EvalConfig, EvalSummary, RobotModel, ACTION_DIM, STATE_DIM};
use serde::{Deserialize, Serialize};
use serde_json::json;

use crate::catalogue::{checkpoint_of, swept, variants, NamedVariant, DRAWN};
use crate::catalogue::{BC, EXPERT, FP32, Q4, TINY};
use crate::progress::{Counter, Progress};
use crate::records::{
    read_json, write_json, EvalRecord, GaitsRecord, PruneRecord, Score, Selection, SizeRecord,
    TrainRecord, VariantId, VariantRecord, Yardstick,
};
use crate::records::{ConditioningRecord, Draw, StageTime};
use crate::report::Report;
use crate::run_config::PipelineConfig;
use crate::stamp::{Digest, Stamp};
use dt_eval::load::load_trajectories;
use dt_eval::shard::Shard;
use dt_eval::{evaluate as evaluate_policy, PolicyRun};

/// `note!(receiver, format...)`: one line on the receiver's progress.
macro_rules! note {
    ($r:expr, $($arg:tt)*) => {
        $r.progress.note(&format!($($arg)*))
    };
}

/// The pipeline's stages, in order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    Gaits,
    Collect,
    Train,
    Compress,
    Evaluate,
    Conditioning,
    Report,
}

impl Stage {
    /// How many there are.
    pub const COUNT: usize = 7;

    /// Every stage, in the order they run.
    pub const ALL: [Stage; 7] = [
        Stage::Gaits,
        Stage::Collect,
        Stage::Train,
        Stage::Compress,
        Stage::Evaluate,
        Stage::Conditioning,
        Stage::Report,
    ];

    /// The stage called `name` (`gaits`, `collect`, ...).
    pub fn named(name: &str) -> Option<Stage> {
        Stage::ALL.into_iter().find(|s| s.name() == name)
    }

    /// Its name, as `--stage` takes it.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Gaits => "gaits",
            Stage::Collect => "collect",
            Stage::Train => "train",
            Stage::Compress => "compress",
            Stage::Evaluate => "evaluate",
            Stage::Conditioning => "conditioning",
            Stage::Report => "report",
        }
    }

    /// 1-based position, for `[n/7]`.
    fn number(self) -> usize {
        self as usize + 1
    }
}

/// The robot every stage runs.
#[derive(Debug, Clone)]
pub struct Robot {
    /// The robot's model (from its URDF).
    pub model: Arc<RobotModel>,
    /// Physics, servos, randomisation, IMU and reward.
    pub env: EnvConfig,
    /// The URDF's text (logged into every episode file and part of the stages' digests).
    pub urdf: String,
}

/// What a pipeline run is asked to do.
#[derive(Debug, Clone)]
pub struct Request {
    /// Every setting of the run (written to `config.toml` in `dir`).
    pub cfg: PipelineConfig,
    /// The run directory.
    pub dir: PathBuf,
    /// The robot.
    pub robot: Robot,
    /// Redo every stage, even those whose outputs are up to date.
    pub force: bool,
    /// Stop after this stage (None: run to the report).
    pub last: Option<Stage>,
    /// Run only this shard of the `last` stage (collect or evaluate); every earlier stage
    /// must be done.
    pub shard: Option<Shard>,
    /// The `tinydt` binary the board's run checks its action against (`predict`); None:
    /// the board's cost is not measured.
    pub tinydt: Option<PathBuf>,
}

/// A run in progress: where, with what, and the stages' times so far. A further training
/// draw is a run of its own whose models, evaluations and stamps live in `draws/dN/`, on the
/// first's demonstrations and gaits.
struct Run<'p> {
    /// Models, evaluations, stamps (and for the first draw, the report).
    dir: PathBuf,
    /// Demonstrations, held-out episodes and `gaits.json`.
    data_dir: PathBuf,
    /// Which training draw (0: the run itself).
    draw: usize,
    cfg: PipelineConfig,
    robot: Robot,
    force: bool,
    /// A shard runs: every earlier stage must be up to date, none is run.
    require_done: bool,
    times: Vec<StageTime>,
    demos_digest: Rc<OnceCell<String>>,
    dataset: Rc<OnceCell<Dataset>>,
    tinydt: Option<PathBuf>,
    progress: &'p dyn Progress,
}

impl<'p> Run<'p> {
    /// The run `request` describes: its configuration checked and written to `config.toml`,
    /// its directory made.
    fn start(request: &Request, progress: &'p dyn Progress) -> crate::Result<Run<'p>> {
        request.cfg.validate()?;
        let dir = request.dir.clone();
        std::fs::create_dir_all(&dir)
            .with_context(|| format!("{}: cannot create", dir.display()))?;
        crate::records::write_atomic(
            &dir.join("config.toml"),
            toml::to_string_pretty(&request.cfg)?.as_bytes(),
        )?;
        Ok(Run {
            data_dir: dir.clone(),
            dir,
            draw: 0,
            cfg: request.cfg.clone(),
            robot: request.robot.clone(),
            force: request.force,
            require_done: request.shard.is_some(),
            times: Vec::new(),
            demos_digest: Rc::default(),
            dataset: Rc::default(),
            tinydt: request.tinydt.clone(),
            progress,
        })
    }

    /// Worker threads for `work` items: the run's `threads`, lowered (with a note) past 4 per
    /// core or past the work.
    fn threads(&self, work: usize) -> usize {
        let t = dt_sim::Threads::resolve(self.cfg.threads, work);
        if let Some(asked) = t.clamped_from {
            note!(
                self,
                "note: --threads {asked} lowered to {} ({} cores, {work} items of work)",
                t.count,
                dt_sim::available_cores()
            );
        }
        t.count
    }

    /// Training draw `draw` (from 1) of this run, in `draws/dN/`.
    fn draw_run(&self, draw: usize) -> crate::Result<Run<'p>> {
        let dir = self.data_dir.join("draws").join(format!("d{draw}"));
        std::fs::create_dir_all(&dir)
            .with_context(|| format!("{}: cannot create", dir.display()))?;
        Ok(Run {
            dir,
            data_dir: self.data_dir.clone(),
            draw,
            cfg: self.cfg.clone(),
            robot: self.robot.clone(),
            force: self.force,
            require_done: false,
            times: Vec::new(),
            demos_digest: self.demos_digest.clone(),
            dataset: self.dataset.clone(),
            tinydt: self.tinydt.clone(),
            progress: self.progress,
        })
    }

    /// The training seed of this draw: the run's own for the first.
    fn train_seed(&self) -> u64 {
        draw_seed(self.cfg.seed, self.draw)
    }

    fn gaits_inputs(&self) -> Digest {
        let mut d = self.robot_digest();
        d.value(&("gaits", self.cfg.seed, self.cfg.gait_episodes));
        d
    }

    fn collect_inputs(&self) -> crate::Result<Digest> {
        let mut d = self.robot_digest();
        d.file(&self.data_dir.join("gaits.json"))?.value(&(
            "collect",
            self.cfg.seed,
            self.cfg.demos,
            self.cfg.heldout_episodes,
        ));
        Ok(d)
    }

    fn conditioning_inputs(&self) -> crate::Result<Digest> {
        let c = &self.cfg;
        let mut d = self.robot_digest();
        d.file(&self.demos().join("dataset.json"))?
            .files_in(&self.heldout(), ".mcap")?
            .file(&self.eval_dir().join("bc.json"))?;
        for name in swept(c) {
            d.file(&self.models().join(format!("{name}.tdt")))?;
        }
        d.value(&("conditioning", c.seed, c.sweep_targets, c.sweep_episodes));
        Ok(d)
    }

    fn train_inputs(&self) -> crate::Result<Digest> {
        let c = &self.cfg;
        let mut d = Digest::default();
        d.value(&(
            "train with the board's tiny students",
            self.demos_digest()?,
            &c.preset,
            self.train_seed(),
            c.train_steps,
            c.bc_top,
            c.return_horizon,
            selection_episodes(c),
            c.selection_floor,
            c.final_lr_fraction,
            (c.tiny_students, c.tiny_steps_factor),
        ));
        Ok(d)
    }

    fn compress_inputs(&self) -> crate::Result<Digest> {
        let c = &self.cfg;
        let mut d = Digest::default();
        d.file(&self.models().join("dt.safetensors"))?
            .file(&checkpoint_of(&self.models(), TINY))?
            .value(&(
                "compress on the board",
                self.demos_digest()?,
                c.seed,
                c.train_steps,
                &c.bits,
                c.group_size,
                (c.prune_unstructured, c.prune_structured),
                c.finetune_fraction,
            ));
        Ok(d)
    }

    fn evaluate_inputs(&self) -> crate::Result<Digest> {
        let c = &self.cfg;
        let mut d = self.robot_digest();
        d.file(&self.data_dir.join("gaits.json"))?
            .file(&self.models().join("bc.safetensors"))?
            .files_in(&self.models(), ".tdt")?
            .value(&("evaluate", c.seed, c.eval_episodes, c.mcap_episodes));
        Ok(d)
    }

    /// The report: the plots drawn (that is the stage's time), then `report.json` and
    /// `report.md` written with every stage's time, this one's included.
    fn report(
        &mut self,
        parts: &crate::report::Parts<'_>,
        started: Instant,
    ) -> crate::Result<crate::report::Report> {
        let report_start = Instant::now();
        let drawn = crate::report::draw(&self.dir, parts)?;
        let seconds = report_start.elapsed().as_secs_f64();
        self.times.push(StageTime {
            name: Stage::Report.name().into(),
            seconds,
            skipped: false,
        });
        let total = started.elapsed().as_secs_f64();
        let report = crate::report::write(&self.dir, parts, drawn, &self.times, total)?;
        note!(
            self,
            "[{}/{}] report: done in {seconds:.1} s",
            Stage::Report.number(),
            Stage::COUNT
        );
        Ok(report)
    }

    fn demos(&self) -> PathBuf {
        self.data_dir.join("demos")
    }

    fn heldout(&self) -> PathBuf {
        self.data_dir.join("heldout")
    }

    fn models(&self) -> PathBuf {
        self.dir.join("models")
    }

    fn eval_dir(&self) -> PathBuf {
        self.dir.join("eval")
    }

    /// What the robot is: the URDF's text and every physics, servo and randomisation setting.
    fn robot_digest(&self) -> Digest {
        let mut d = Digest::default();
        d.robot(&self.robot.urdf, &self.robot.env);
        d
    }

    /// The demonstrations' bytes, hashed once per run (the train and compress stages read them).
    fn demos_digest(&self) -> crate::Result<String> {
        if let Some(d) = self.demos_digest.get() {
            return Ok(d.clone());
        }
        let d = Digest::default().files_in(&self.demos(), ".mcap")?.hex();
        Ok(self.demos_digest.get_or_init(|| d).clone())
    }

    /// The demonstrations as a dataset, read once per run (train and compress both use it;
    /// only after the collect stage is done).
    fn dataset(&self) -> crate::Result<&Dataset> {
        if let Some(d) = self.dataset.get() {
            return Ok(d);
        }
        let d = Dataset::new(load_trajectories(&self.demos())?, STATE_DIM, ACTION_DIM)?;
        Ok(self.dataset.get_or_init(|| d))
    }

    /// Runs `make` unless the stage's stamp holds `inputs` and `load` reads its record back;
    /// prints one line either way.
    fn stage<T>(
        &mut self,
        stage: Stage,
        what: &str,
        inputs: &Digest,
        load: impl FnOnce(&Run) -> crate::Result<T>,
        make: impl FnOnce(&Run) -> crate::Result<T>,
    ) -> crate::Result<T> {
        let (n, name) = (stage.number(), stage.name());
        let tag = match self.draw {
            0 => String::new(),
            d => format!(" (draw {})", d + 1),
        };
        let (name, stage_name) = (format!("{name}{tag}"), name);
        let path = self.dir.join(".stamps").join(format!("{stage_name}.json"));
        let inputs = inputs.hex();
        let old = read_json::<Stamp>(&path)
            .ok()
            .filter(|s| s.inputs == inputs);
        if let (Some(old), false) = (&old, self.force) {
            if let Ok(record) = load(self) {
                note!(
                    self,
                    "[{n}/{}] {name}: up to date, skipped ({what})",
                    Stage::COUNT
                );
                self.times.push(StageTime {
                    name: name.clone(),
                    seconds: old.seconds,
                    skipped: true,
                });
                return Ok(record);
            }
        }
        if self.require_done {
            bail!(
                "stage {stage_name} is not done: run `tinydt pipeline --stage {stage_name}` (with the same options) once before the shards"
            );
        }
        note!(self, "[{n}/{}] {name}: {what}", Stage::COUNT);
        let start = Instant::now();
        let _ = std::fs::remove_file(&path);
        let record = make(self).with_context(|| format!("stage {name}"))?;
        let seconds = start.elapsed().as_secs_f64();
        note!(
            self,
            "[{n}/{}] {name}: done in {seconds:.1} s",
            Stage::COUNT
        );
        std::fs::create_dir_all(self.dir.join(".stamps"))?;
        write_json(&path, &Stamp { inputs, seconds })?;
        self.times.push(StageTime {
            name,
            seconds,
            skipped: false,
        });
        Ok(record)
    }
}

/// Runs the stages `request` asks for, in order, and returns the report (None: the run stopped
/// before it, or ran a shard).
pub fn run(request: &Request, progress: &dyn Progress) -> crate::Result<Option<Report>> {
    let started = Instant::now();
    let (last, shard) = (request.last, request.shard);
    if shard.is_some() && !matches!(last, Some(Stage::Collect | Stage::Evaluate)) {
        bail!(
            "a shard runs one shard of the collect or the evaluate stage: stop after one of them"
        );
    }
    let mut run = Run::start(request, progress)?;
    let cfg = run.cfg.clone();
    let all = variants(&cfg);
    let stop = |stage: Stage| last == Some(stage);

    let gaits = run.stage(
        Stage::Gaits,
        &format!("scoring 6 gaits on {} episodes each", cfg.gait_episodes),
        &run.gaits_inputs(),
        |r| read_json(&r.data_dir.join("gaits.json")),
        select_gaits,
    )?;
    if gaits.selected.is_empty() {
        bail!(
            "{}: no gait was selected",
            run.dir.join("gaits.json").display()
        );
    }
    if stop(Stage::Gaits) {
        return Ok(None);
    }
    if let (Some(s), Some(Stage::Collect)) = (shard, last) {
        collect_shard(&run, &gaits.selected, s)?;
        return Ok(None);
    }
    run.stage(
        Stage::Collect,
        &format!("{} demonstrations with {:?}", cfg.demos, gaits.selected),
        &run.collect_inputs()?,
        |r| {
            present(&r.heldout(), ["dataset.json"])?;
            r.demos_digest().map(|_| ())
        },
        |r| collect_demos(r, &gaits.selected),
    )?;
    if stop(Stage::Collect) {
        return Ok(None);
    }
    let Some(first) = model_stages(&mut run, &all, gaits.selected[0], last, shard)? else {
        return Ok(None);
    };
    let draws = training_draws(&mut run, &all, &first, gaits.selected[0])?;
    let parts = crate::report::Parts {
        cfg: &cfg,
        gaits: &gaits,
        variants: &all,
        records: &first.records,
        evals: &first.evals,
        conditioning: Some(&first.conditioning),
        imu: run.robot.env.imu.velocity,
        reward: run.robot.env.reward.kind,
        draws: if cfg.seeds > 1 { &draws } else { &[] },
    };
    Ok(Some(run.report(&parts, started)?))
}

/// The run's own draw (`first`), then the further training draws: the same demonstrations and
/// evaluation episodes, another seed, the [`DRAWN`] variants of `all`.
fn training_draws(
    run: &mut Run,
    all: &[NamedVariant],
    first: &ModelOutputs,
    gait: GaitKind,
) -> crate::Result<Vec<Draw>> {
    let subset: Vec<NamedVariant> = all
        .iter()
        .filter(|v| DRAWN.contains(&v.name.as_str()))
        .cloned()
        .collect();
    let mut draws = vec![Draw {
        seed: run.train_seed(),
        evals: first.evals.clone(),
        conditioning: first.conditioning.clone(),
    }];
    for d in 1..run.cfg.seeds {
        let mut dr = run.draw_run(d)?;
        let out =
            model_stages(&mut dr, &subset, gait, None, None)?.context("a draw runs every stage")?;
        run.times.append(&mut dr.times);
        draws.push(Draw {
            seed: dr.train_seed(),
            evals: out.evals,
            conditioning: out.conditioning,
        });
    }
    Ok(draws)
}

/// The training seed of draw `draw` of a run seeded `seed` (draw 0: `seed` itself).
pub fn draw_seed(seed: u64, draw: usize) -> u64 {
    match draw {
        0 => seed,
        d => seed.wrapping_add((d as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15)),
    }
}

/// What a draw's model stages made.
struct ModelOutputs {
    records: Vec<VariantRecord>,
    evals: Vec<EvalRecord>,
    conditioning: ConditioningRecord,
}

/// What the train stage's line says it does.
fn train_stage_line(cfg: &PipelineConfig) -> String {
    format!(
        "decision transformer (its snapshots scored on selection episodes) and BC, {} steps \
         each; the board's tiny DT, {} distilled for {} steps",
        cfg.train_steps,
        match cfg.tiny_students {
            1 => "1 student".to_string(),
            n => format!("{n} students"),
        },
        cfg.train_steps * cfg.tiny_steps_factor
    )
}

/// The stages of one training draw on the run's demonstrations: train, compress `all`,
/// evaluate them, sweep their conditioning. `None` when `last` stops before the end or a shard
/// ran.
fn model_stages(
    run: &mut Run,
    all: &[NamedVariant],
    gait: GaitKind,
    last: Option<Stage>,
    shard: Option<Shard>,
) -> crate::Result<Option<ModelOutputs>> {
    let cfg = run.cfg.clone();
    let stop = |stage: Stage| last == Some(stage);
    run.stage::<TrainRecord>(
        Stage::Train,
        &train_stage_line(&cfg),
        &run.train_inputs()?,
        |r| {
            present(&r.models(), ["dt.safetensors", "bc.safetensors"])?;
            read_json(&r.models().join("train.json"))
        },
        train_models,
    )?;
    if stop(Stage::Train) {
        return Ok(None);
    }
    let records = run.stage(
        Stage::Compress,
        &format!("{} variants", all.len()),
        &run.compress_inputs()?,
        |r| {
            let records: Vec<VariantRecord> = read_json(&r.models().join("variants.json"))?;
            present(&r.models(), records.iter().map(|v| v.file.as_str()))?;
            Ok(records)
        },
        |r| compress_variants(r, all),
    )?;
    if stop(Stage::Compress) {
        return Ok(None);
    }
    if let (Some(s), Some(Stage::Evaluate)) = (shard, last) {
        evaluate_shard(run, all, gait, s)?;
        return Ok(None);
    }
    let evals = run.stage(
        Stage::Evaluate,
        &format!(
            "expert, BC and {} variants on {} episodes each",
            all.len(),
            cfg.eval_episodes
        ),
        &run.evaluate_inputs()?,
        |r| {
            policies(r, all)
                .iter()
                .map(|p| read_json(&eval_file(r, &p.name)))
                .collect()
        },
        |r| evaluate_policies(r, all, gait),
    )?;
    if stop(Stage::Evaluate) {
        return Ok(None);
    }
    let conditioning = run.stage(
        Stage::Conditioning,
        &format!(
            "{} at {} target returns, {} episodes each",
            swept(&cfg).join(" and "),
            cfg.sweep_targets + 2,
            cfg.sweep_episodes
        ),
        &run.conditioning_inputs()?,
        |r| read_json(&r.eval_dir().join("conditioning.json")),
        sweep_conditioning,
    )?;
    if stop(Stage::Conditioning) {
        return Ok(None);
    }
    Ok(Some(ModelOutputs {
        records,
        evals,
        conditioning,
    }))
}

/// An error unless every one of `files` is in `dir`: a skipped stage's outputs must still be
/// there (someone may have deleted one), or the stage runs again.
fn present<'a>(dir: &Path, files: impl IntoIterator<Item = &'a str>) -> crate::Result<()> {
    for f in files {
        let path = dir.join(f);
        if !path.is_file() {
            bail!("{}: missing", path.display());
        }
    }
    Ok(())
}

fn eval_file(r: &Run, name: &str) -> PathBuf {
    r.eval_dir().join(format!("{name}.json"))
}

/// Stage 1: score every gait, keep the best two (`gaits.json`).
fn select_gaits(r: &Run) -> crate::Result<GaitsRecord> {
    let cfg = SelectConfig {
        episodes: r.cfg.gait_episodes,
        seed: r.cfg.seed,
        threads: r.cfg.threads,
        ..SelectConfig::default()
    };
    let scores = select(&r.robot.model, &r.robot.env, &cfg)?;
    let record = GaitsRecord {
        selected: scores
            .iter()
            .filter(|s| s.selected)
            .map(|s| s.gait)
            .collect(),
        gaits: scores,
    };
    write_json(&r.dir.join("gaits.json"), &record)?;
    Ok(record)
}

/// Stage 2: the demonstrations (`demos/`).
/// The demonstrations' and the held-out episodes' collections, with their directories.
fn demo_sets(r: &Run, gaits: &[GaitKind]) -> [(CollectConfig, PathBuf); 2] {
    let c = CollectConfig {
        episodes: r.cfg.demos,
        seed: r.cfg.seed,
        threads: r.cfg.threads,
        gaits: gaits.to_vec(),
        ..CollectConfig::default()
    };
    let heldout = CollectConfig {
        episodes: r.cfg.heldout_episodes,
        seed: heldout_seed(r.cfg.seed),
        ..c.clone()
    };
    [(c, r.demos()), (heldout, r.heldout())]
}

fn collect_demos(r: &Run, gaits: &[GaitKind]) -> crate::Result<()> {
    let sets = demo_sets(r, gaits);
    // Shards (`pipeline --stage collect --shard I/N`) may have collected them already.
    let mut sharded = true;
    let robot = r.robot_digest().hex();
    for (cfg, dir) in &sets {
        sharded &= !r.force && dt_eval::collect_parts::sharded_run_complete(dir, cfg, &robot)?;
    }
    if sharded {
        note!(r, "      demonstrations collected by shards: picked up");
        return Ok(());
    }
    let total: usize = sets.iter().map(|(c, _)| c.episodes).sum();
    let bar = r.progress.counter(total as u64, "episodes");
    let out = sets.iter().try_for_each(|(cfg, dir)| {
        let _ = std::fs::remove_dir_all(dir);
        let on_done = |_: &dt_expert::EpisodeMeta| bar.inc(1);
        collect(
            &r.robot.model,
            &r.robot.env,
            &r.robot.urdf,
            cfg,
            dir,
            &on_done,
        )
        .map(|_| ())
    });
    bar.finish();
    out?;
    Ok(())
}

/// `pipeline --stage collect --shard I/N`: this shard's share of the demonstrations and of
/// the held-out episodes.
fn collect_shard(r: &Run, gaits: &[GaitKind], shard: Shard) -> crate::Result<()> {
    for (cfg, dir) in demo_sets(r, gaits) {
        let label = shard.label(cfg.episodes);
        let bar = r
            .progress
            .counter(shard.range(cfg.episodes).len() as u64, &label);
        let on_done = |_: &dt_expert::EpisodeMeta| bar.inc(1);
        let robot = dt_eval::collect_parts::Robot {
            model: &r.robot.model,
            env: &r.robot.env,
            urdf: &r.robot.urdf,
        };
        let done = collect_shard_into(&robot, &cfg, shard, &dir, &on_done, &|_, _| {});
        bar.finish();
        done?;
        note!(
            r,
            "[2/{}] collect: {label} of {} done",
            Stage::COUNT,
            dir.display()
        );
    }
    Ok(())
}

/// Collects `shard`'s episodes of the collection `cfg` into `dir`
/// ([`dt_eval::collect_parts::collect_shard`]), the robot's digest from [`Digest::robot`] (what
/// `tinydt collect --shard` runs too).
pub fn collect_shard_into(
    robot: &dt_eval::collect_parts::Robot<'_>,
    cfg: &CollectConfig,
    shard: Shard,
    dir: &Path,
    on_done: &(dyn Fn(&dt_expert::EpisodeMeta) + Sync),
    on_step: dt_sim::OnStep<'_>,
) -> crate::Result<Vec<dt_expert::EpisodeMeta>> {
    let digest = Digest::default().robot(robot.urdf, robot.env).hex();
    let job = dt_eval::collect_parts::ShardJob {
        config: cfg,
        shard,
        dir,
        robot_digest: &digest,
    };
    Ok(dt_eval::collect_parts::collect_shard(
        robot, &job, on_done, on_step,
    )?)
}

/// One policy's share of the evaluation (`eval/.shards/NAME.I-of-N.json`).
#[derive(Debug, Serialize, Deserialize)]
struct EvalShard {
    /// The evaluate stage's inputs digest: shards of other inputs are not picked up.
    inputs: String,
    /// Episodes of the whole evaluation.
    episodes: usize,
    /// `[first, end)`.
    range: [usize; 2],
    /// Their results, in index order.
    results: Vec<dt_sim::EpisodeResult>,
}

fn eval_shard_dir(r: &Run) -> PathBuf {
    r.eval_dir().join(".shards")
}

/// `pipeline --stage evaluate --shard I/N`: every policy on this shard's episodes.
fn evaluate_shard(
    r: &Run,
    all: &[NamedVariant],
    gait: GaitKind,
    shard: Shard,
) -> crate::Result<()> {
    let inputs = r.evaluate_inputs()?.hex();
    let total = r.cfg.eval_episodes;
    let range = shard.range(total);
    let dir = eval_shard_dir(r);
    std::fs::create_dir_all(&dir)?;
    let config = EvalConfig {
        threads: r.threads(range.len().max(1)),
        batch: dt_eval::DEFAULT_BATCH,
        first: range.start,
        ..EvalConfig::new(range.len(), eval_seed(r.cfg.seed))
    };
    for Evaluated { name, policy } in policies(r, all) {
        let what = eval_run(&policy, gait)?;
        let bar = r.progress.counter(
            range.len() as u64,
            &format!("{} ({name})", shard.label(total)),
        );
        let results = if range.is_empty() {
            Ok(Vec::new())
        } else {
            evaluate_policy(&r.robot.model, &r.robot.env, config, &what, &|_| bar.inc(1))
        };
        bar.finish();
        let part = EvalShard {
            inputs: inputs.clone(),
            episodes: total,
            range: [range.start, range.end],
            results: results?,
        };
        write_json(
            &dir.join(format!("{name}.{}-of-{}.json", shard.index, shard.count)),
            &part,
        )?;
    }
    note!(
        r,
        "[5/{}] evaluate: {} done",
        Stage::COUNT,
        shard.label(total)
    );
    Ok(())
}

/// The results of `name` from complete shards of this evaluation, if they are all there.
fn sharded_results(
    r: &Run,
    name: &str,
    inputs: &str,
) -> crate::Result<Option<Vec<dt_sim::EpisodeResult>>> {
    let Ok(entries) = std::fs::read_dir(eval_shard_dir(r)) else {
        return Ok(None);
    };
    let prefix = format!("{name}.");
    let mut parts: Vec<EvalShard> = Vec::new();
    for e in entries.filter_map(|e| e.ok()) {
        let file = e.file_name().to_string_lossy().into_owned();
        let shard_file = file
            .strip_prefix(&prefix)
            .and_then(|rest| rest.strip_suffix(".json"))
            .and_then(|rest| rest.split_once("-of-"))
            .is_some_and(|(i, n)| i.parse::<usize>().is_ok() && n.parse::<usize>().is_ok());
        if !shard_file {
            continue;
        }
        let part: EvalShard = read_json(&e.path())?;
        if part.inputs == inputs && part.episodes == r.cfg.eval_episodes {
            parts.push(part);
        }
    }
    parts.sort_by_key(|p| p.range[0]);
    let mut results = Vec::new();
    for p in parts {
        if p.range[0] == results.len()
            && Some(p.results.len()) == p.range[1].checked_sub(p.range[0])
        {
            results.extend(p.results);
        }
    }
    Ok((results.len() == r.cfg.eval_episodes).then_some(results))
}

/// The seed of the held-out demonstrations: apart from the training ones'.
pub fn heldout_seed(seed: u64) -> u64 {
    seed ^ 0x4e1d_0a7e
}

/// Stage 6: fp32 and Q4 across target returns, and the return-token probe on the held-out
/// demonstrations (`eval/conditioning.json`).
fn sweep_conditioning(r: &Run) -> crate::Result<ConditioningRecord> {
    use dt_eval::conditioning::{measure, DemoReturns, Measurement, RobotEnv};
    let demos = DemoReturns::read(&r.demos())?;
    let n = r.cfg.sweep_targets;
    let config = EvalConfig {
        threads: r.threads(r.cfg.sweep_episodes),
        batch: dt_eval::DEFAULT_BATCH,
        ..EvalConfig::new(r.cfg.sweep_episodes, eval_seed(r.cfg.seed))
    };
    let heldout = dt_eval::load::load_trajectories(&r.heldout())?;
    let mut policies = Vec::new();
    for name in swept(&r.cfg) {
        let what = dt_eval::PolicySpec::blob(r.models().join(format!("{name}.tdt"))).run();
        let bar = r.progress.counter(
            (demos.targets(n).len() * config.episodes) as u64,
            &format!("episodes ({name}, all targets)"),
        );
        let robot = RobotEnv {
            model: &r.robot.model,
            env: &r.robot.env,
        };
        let measurement = Measurement {
            what: &what,
            name,
            demos: &demos,
            targets: n,
            probe_on: Some((heldout.clone(), r.cfg.seed)),
        };
        let c = measure(&robot, config, measurement, &|| bar.inc(1));
        bar.finish();
        let c = c?;
        note!(
            r,
            "      {name}: Spearman {}, mean |achieved − target| {:.2} of the range, best {:.1}",
            c.spearman_label(),
            c.error_fraction,
            c.best.0
        );
        policies.push(c);
    }
    let record = ConditioningRecord { demos, policies };
    write_json(&r.eval_dir().join("conditioning.json"), &record)?;
    Ok(record)
}

/// Snapshots of the board's students the selection considers, all students together (each
/// student's evenly spaced, its last included, and at least [`TINY_SNAPSHOTS_EACH`] of each).
const TINY_SNAPSHOTS: usize = 6;
const TINY_SNAPSHOTS_EACH: usize = 3;

/// How many snapshots of each of `students` the selection considers.
fn tiny_snapshots_each(students: usize) -> usize {
    (TINY_SNAPSHOTS / students.max(1)).max(TINY_SNAPSHOTS_EACH)
}

/// Stage 3: the decision transformer, the BC baseline and the board's tiny decision
/// transformer (`models/`, `models/board/`, `models/train.json`).
fn train_models(r: &Run) -> crate::Result<TrainRecord> {
    let data = r.dataset()?;
    let run = |kind: ModelKind, name: &str| -> crate::Result<TrainRun> {
        Ok(TrainRun {
            kind,
            model: DtConfig::preset(&r.cfg.preset)?,
            schedule: TrainConfig {
                steps: r.cfg.train_steps,
                seed: r.train_seed(),
                final_lr_fraction: r.cfg.final_lr_fraction,
                batch_size: 64,
                ..TrainConfig::preset(&r.cfg.preset)?
            },
            bc_top: r.cfg.bc_top,
            return_horizon: r.cfg.return_horizon,
            out: checkpoint_of(&r.models(), name),
            checkpoint_every: 250,
            resume: false,
            distill_from: None,
            threads: 0,
        })
    };
    let train = |run: &TrainRun, name: &str| -> crate::Result<dt_model::TrainOutcome> {
        let bar = r.progress.counter(run.schedule.steps as u64, "steps");
        let out = crate::training::train(run, data, &*bar, &mut |_| Ok(()))?;
        note!(
            r,
            "      {name}: final loss {:.5} in {:.1} s",
            out.final_loss,
            out.seconds
        );
        Ok(out)
    };
    let scoring = Scoring::new(r)?;
    let (dt, dt_selection) = train_dt(r, data, run(ModelKind::Dt, "dt")?, &scoring)?;
    let bc = train(&run(ModelKind::Bc, BC)?, BC)?;
    let tiny = train_tiny(r, data, run(ModelKind::Dt, TINY)?, &scoring)?;
    let record = TrainRecord {
        dt,
        dt_selection: Some(dt_selection),
        bc,
        tiny: Some(tiny),
    };
    write_json(&r.models().join("train.json"), &record)?;
    Ok(record)
}

/// The decision transformer: trained with a checkpoint every 250 steps, those of the second
/// half of training every 500 steps (and the last) exported to fp32 and Q4 and run on the
/// selection episodes, and the best by [`Selection::choose`] (each judged by its worse
/// variant: the floor on forward progress and the drift cap first, then the return) becomes
/// `models/dt.safetensors`, which the variants and the board's students start from. One
/// training draw's last step can stand still where an earlier one walks (the quick preset's
/// seed 0: 0.009 m/s at the end).
fn train_dt(
    r: &Run,
    data: &Dataset,
    run: TrainRun,
    scoring: &Scoring,
) -> crate::Result<(dt_model::TrainOutcome, Selection)> {
    let dir = r.models().join("snapshots");
    std::fs::create_dir_all(&dir).with_context(|| format!("{}: cannot create", dir.display()))?;
    let bar = r.progress.counter(run.schedule.steps as u64, "steps");
    let Student { outcome, snapshots } = train_student(&run, data, &*bar, &dir, "dt")?;
    note!(
        r,
        "      dt: final loss {:.5} in {:.1} s",
        outcome.final_loss,
        outcome.seconds
    );
    let mut candidates = Vec::new();
    for (step, path) in scored_snapshots(snapshots, run.schedule.steps) {
        let ck = dt_eval::load::read_checkpoint(&path)?;
        let label = format!("dt step {step}");
        let fp32 = scoring.score(r, &ck, &scoring.fp32, &path, "tdt", &label)?;
        let mut c = candidate(0, run.schedule.seed, step, fp32, path.clone());
        if let Some(q4) = &scoring.q4 {
            c.q4 = Some(scoring.score(r, &ck, q4, &path, "q4.tdt", &format!("{label}, Q4"))?);
        }
        candidates.push(c);
    }
    let chosen = Selection::choose(candidates, scoring.yardstick)
        .context("the decision transformer saved no snapshot in its second half")?;
    let winner = chosen.winner();
    std::fs::copy(&winner.file, &run.out)
        .with_context(|| format!("{}: cannot write", run.out.display()))?;
    r.progress.note(&choice_line("dt", &chosen));
    Ok((outcome, chosen))
}

/// The snapshots worth scoring: those of the second half of training, one every 500 steps
/// (and the last).
fn scored_snapshots(snapshots: Vec<(usize, PathBuf)>, steps: usize) -> Vec<(usize, PathBuf)> {
    snapshots
        .into_iter()
        .filter(|(step, _)| *step >= steps / 2 && (step % 500 == 0 || *step == steps))
        .collect()
}

/// How the train stage scores snapshots: the selection episodes, the expert on them (run
/// once for the DT's and the students' selections) and the variants a snapshot is exported as.
struct Scoring {
    episodes: EvalConfig,
    yardstick: Yardstick,
    fp32: NamedVariant,
    /// The run's Q4, where its bit widths make one.
    q4: Option<NamedVariant>,
}

impl Scoring {
    fn new(r: &Run) -> crate::Result<Scoring> {
        let episodes = EvalConfig {
            threads: r.threads(selection_episodes(&r.cfg)),
            batch: dt_eval::DEFAULT_BATCH,
            ..EvalConfig::new(selection_episodes(&r.cfg), selection_seed(r.cfg.seed))
        };
        let gaits: GaitsRecord = read_json(&r.data_dir.join("gaits.json"))?;
        let what = eval_run(EXPERT, gaits.selected[0])?;
        let expert = EvalSummary::of(&evaluate_policy(
            &r.robot.model,
            &r.robot.env,
            episodes,
            &what,
            &|_| {},
        )?);
        let yardstick = Yardstick {
            episodes: episodes.episodes,
            expert_speed: expert.forward_speed.mean,
            expert_drift: expert.lateral_drift.mean.abs(),
            floor_fraction: r.cfg.selection_floor,
        };
        let made = variants(&r.cfg);
        let take = |name: &str| made.iter().find(|v| v.name == name).cloned();
        let fp32 = take(FP32).context("the fp32 variant")?;
        let q4 = take(Q4);
        Ok(Scoring {
            episodes,
            yardstick,
            fp32,
            q4,
        })
    }

    /// `ck` made into `variant` beside `path` (with `extension`) and run on the selection
    /// episodes through dt-runtime.
    fn score(
        &self,
        r: &Run,
        ck: &dt_model::Checkpoint,
        variant: &NamedVariant,
        path: &Path,
        extension: &str,
        label: &str,
    ) -> crate::Result<Score> {
        let made = dt_compress::compress(ck, &variant.variant, None, |_| {})
            .with_context(|| format!("{}: cannot make {}", path.display(), variant.label))?;
        let blob = path.with_extension(extension);
        crate::records::write_atomic(&blob, &made.blob)?;
        let bar = r.progress.counter(
            self.episodes.episodes as u64,
            &format!("selection episodes ({label})"),
        );
        let what = eval_run(&blob.display().to_string(), GaitKind::Trot)?;
        let results = evaluate_policy(&r.robot.model, &r.robot.env, self.episodes, &what, &|_| {
            bar.inc(1)
        });
        bar.finish();
        Ok(Score::of(&EvalSummary::of(&results?)))
    }
}

fn candidate(
    student: usize,
    seed: u64,
    step: usize,
    score: Score,
    file: PathBuf,
) -> crate::records::Candidate {
    crate::records::Candidate {
        student,
        seed,
        step,
        selection_return: score.selection_return,
        forward_speed: score.forward_speed,
        lateral_drift: score.lateral_drift,
        q4: None,
        file,
    }
}

/// One line on what a selection chose.
fn choice_line(name: &str, s: &Selection) -> String {
    let w = s.winner();
    let q4 =
        w.q4.map(|q| {
            format!(
                "; its Q4 {:.1}, {:.3} m/s",
                q.selection_return, q.forward_speed
            )
        })
        .unwrap_or_default();
    let verdict = match (s.floor_met, s.drift_met) {
        (true, true) => String::new(),
        (true, false) => format!(
            "; every walker drifted past the expert's {:.2} m + {} m",
            s.expert_drift,
            Selection::DRIFT_MARGIN
        ),
        (false, _) => format!(
            "; none reached {:.0}% of it, so the fastest",
            100.0 * s.floor_fraction
        ),
    };
    format!(
        "      {name}: the snapshot at step {} of {} candidates (selection return {:.1}, forward {:.3} m/s, drift {:+.2} m{q4}; the expert's {:.3} m/s{verdict})",
        w.step,
        s.candidates.len(),
        w.selection_return,
        w.forward_speed,
        w.lateral_drift,
        s.expert_speed,
    )
}

/// A trained student and its snapshots (`(step, file)`, in step order).
struct Student {
    outcome: dt_model::TrainOutcome,
    snapshots: Vec<(usize, PathBuf)>,
}

/// Trains `run`, keeping a copy of its checkpoint at every save as `dir/STEM.stepN.safetensors`.
fn train_student(
    run: &TrainRun,
    data: &Dataset,
    bar: &dyn Counter,
    dir: &Path,
    stem: &str,
) -> crate::Result<Student> {
    let mut snapshots = Vec::new();
    let outcome = crate::training::train(run, data, bar, &mut |log| {
        let step = log.last().map_or(0, |p| p.step);
        let path = dir.join(format!("{stem}.step{step}.safetensors"));
        if !snapshots.iter().any(|(s, _)| *s == step) {
            std::fs::copy(&run.out, &path)
                .with_context(|| format!("{}: cannot write", path.display()))?;
            snapshots.push((step, path));
        }
        Ok(())
    })?;
    Ok(Student { outcome, snapshots })
}

/// The board's students' training runs (each `tiny_steps_factor` × `train_steps`, its own
/// seed, snapshots every so many steps, distilled from the run's decision transformer), and
/// whether they train side by side.
fn student_runs(r: &Run, base: &TrainRun, dir: &Path) -> (Vec<TrainRun>, bool) {
    let steps = r.cfg.train_steps * r.cfg.tiny_steps_factor;
    let students = r.cfg.tiny_students;
    let every = steps.div_ceil(tiny_snapshots_each(students)).max(1);
    // The students train side by side, one thread each, when there are cores for both: a
    // small model's step does not keep two cores busy (about 140% of two on the quick
    // preset), so together they finish sooner. Their results do not depend on it.
    let side_by_side =
        students > 1 && dt_sim::Threads::resolve(r.cfg.threads, students).count >= students;
    let runs = (0..students as u64)
        .map(|student| TrainRun {
            model: DtConfig::tiny(),
            schedule: TrainConfig {
                steps,
                seed: r.train_seed().wrapping_add(student),
                ..base.schedule.clone()
            },
            out: dir.join(format!("student{student}.safetensors")),
            checkpoint_every: every,
            distill_from: Some(checkpoint_of(&r.models(), "dt")),
            threads: if side_by_side { 1 } else { base.threads },
            ..base.clone()
        })
        .collect();
    (runs, side_by_side)
}

/// Trains `runs` on `data`, side by side on threads of their own or one after the other, a
/// progress bar each.
fn train_students(
    runs: &[TrainRun],
    data: &Dataset,
    dir: &Path,
    side_by_side: bool,
    progress: &dyn Progress,
) -> Vec<crate::Result<Student>> {
    let lens: Vec<(u64, String)> = runs
        .iter()
        .enumerate()
        .map(|(student, run)| (run.schedule.steps as u64, format!("student {student}")))
        .collect();
    let bars = progress.counters(&lens);
    if !side_by_side {
        return runs
            .iter()
            .zip(&bars)
            .enumerate()
            .map(|(student, (run, bar))| {
                let stem = format!("student{student}");
                train_student(run, data, &**bar, dir, &stem)
            })
            .collect();
    }
    std::thread::scope(|scope| {
        let handles: Vec<_> = runs
            .iter()
            .zip(&bars)
            .enumerate()
            .map(|(student, (run, bar))| {
                let stem = format!("student{student}");
                scope.spawn(move || train_student(run, data, &**bar, dir, &stem))
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join().unwrap_or_else(|_| {
                    Err(crate::StudyError::invalid("a training thread panicked"))
                })
            })
            .collect()
    })
}

/// The board's model: `tiny_students` students of [`DtConfig::tiny`]'s shape distilled from
/// the run's decision transformer, `tiny_steps_factor` × `train_steps` each. A small student
/// that imitates its teacher closely offline still walks differently in closed loop from one
/// seed or snapshot to the next (measured on the quick preset: 226 to 320 against the teacher's
/// 324), so [`tiny_snapshots_each`] snapshots of each are run on selection episodes, seeds apart from
/// the evaluation's, and the best becomes `models/board/tiny.safetensors`.
fn train_tiny(
    r: &Run,
    data: &Dataset,
    base: TrainRun,
    scoring: &Scoring,
) -> crate::Result<crate::records::TinyRecord> {
    let dir = r.models().join("board");
    std::fs::create_dir_all(&dir).with_context(|| format!("{}: cannot create", dir.display()))?;
    let (runs, side_by_side) = student_runs(r, &base, &dir);
    let trained = train_students(&runs, data, &dir, side_by_side, r.progress);
    let mut candidates = Vec::new();
    let mut outcomes = Vec::new();
    for (student, (trained, run)) in trained.into_iter().zip(&runs).enumerate() {
        let Student {
            outcome: out,
            snapshots,
        } = trained?;
        let seed = run.schedule.seed;
        note!(
            r,
            "      tiny student {student}: final loss {:.5} in {:.1} s",
            out.final_loss,
            out.seconds
        );
        for (step, path) in snapshots {
            // Scored through the runtime (an fp32 blob), which batches episodes; candle
            // steps them one at a time.
            let label = format!("student {student}, step {step}");
            let ck = dt_eval::load::read_checkpoint(&path)?;
            let score = scoring.score(r, &ck, &scoring.fp32, &path, "tdt", &label)?;
            candidates.push(candidate(student, seed, step, score, path));
        }
        outcomes.push(out);
    }
    let chosen =
        Selection::choose(candidates, scoring.yardstick).context("no tiny student was trained")?;
    let winner = chosen.winner();
    let out = checkpoint_of(&r.models(), TINY);
    std::fs::copy(&winner.file, &out)
        .with_context(|| format!("{}: cannot write", out.display()))?;
    r.progress.note(&choice_line(TINY, &chosen));
    Ok(crate::records::TinyRecord {
        outcome: outcomes[winner.student].clone(),
        selection: chosen,
    })
}

/// The episodes each snapshot of the board's students is scored on: the evaluation's, up to
/// 16 (part of the train stage's inputs: another count can choose another student).
fn selection_episodes(c: &PipelineConfig) -> usize {
    c.eval_episodes.min(16)
}

/// The seed of the episodes the board's model is selected on: apart from the
/// demonstrations' and the evaluation's.
fn selection_seed(seed: u64) -> u64 {
    eval_seed(seed) ^ 0x7e1e_c7ed
}

/// Stage 4: every variant as a `.tdt` blob (`models/variants.json`).
fn compress_variants(r: &Run, all: &[NamedVariant]) -> crate::Result<Vec<VariantRecord>> {
    let models = r.models();
    let checkpoints: std::collections::BTreeMap<&str, _> = all
        .iter()
        .map(|v| v.from)
        .collect::<std::collections::BTreeSet<_>>()
        .into_iter()
        .map(|from| {
            dt_eval::load::read_checkpoint(&checkpoint_of(&models, from))
                .map(|c| (from, c))
                .map_err(crate::StudyError::from)
        })
        .collect::<crate::Result<_>>()?;
    let fp32_bytes = std::fs::metadata(models.join("dt.safetensors"))?.len();
    let data = r.dataset()?;
    let mut board = match crate::board::unavailable() {
        None => r.tinydt.clone(),
        Some(why) => {
            note!(r, "      the board's cost is not measured: {why}");
            None
        }
    };
    let mut records = Vec::new();
    for NamedVariant {
        name,
        label,
        from,
        variant: v,
    } in all
    {
        let dt = &checkpoints[from];
        let bar = r
            .progress
            .counter(v.finetune_steps as u64, "fine-tuning steps");
        if v.finetune_steps == 0 {
            bar.finish();
        }
        let made = dt_compress::compress(dt, v, Some(data), |p| bar.set_position(p.step as u64));
        bar.finish();
        let made = made.with_context(|| format!("variant {name}"))?;
        let file = format!("{name}.tdt");
        crate::records::write_atomic(&models.join(&file), &made.blob)?;
        let m = dt_runtime::Model::parse(&made.blob)?;
        let stats = dt_compress::BlobStats::of(&m);
        // A board run that fails is reported once and not retried: the variants stay, without
        // their ESP32 time, rather than losing the stage's work.
        let on_board = match &board {
            Some(tinydt) => match crate::board::measure(&models.join(&file), tinydt) {
                Ok(b) => Some(b),
                Err(e) => {
                    note!(
                        r,
                        "      the board's cost is not measured: {}",
                        crate::error::error_line(&e)
                    );
                    board = None;
                    None
                }
            },
            None => None,
        };
        let size = SizeRecord {
            file_bytes: made.blob.len() as u64,
            params: stats.params,
            sparsity: stats.sparsity(),
            size_reduction: 1.0 - made.blob.len() as f64 / fp32_bytes as f64,
        };
        records.push(VariantRecord {
            id: variant_id(name, label, v),
            file,
            size,
            fp32_safetensors_bytes: fp32_bytes,
            scratch_bytes: m.scratch_bytes(),
            board: on_board,
        });
        let on_board = on_board
            .map(|b| format!(", {:.1} ms per action on the ESP32", b.esp32_ms))
            .unwrap_or_default();
        note!(r, "      {label}: {} bytes{on_board}", made.blob.len());
    }
    write_json(&models.join("variants.json"), &records)?;
    Ok(records)
}

/// How the variant `name` (`label`) is made, as its record says.
fn variant_id(name: &str, label: &str, v: &dt_compress::Variant) -> VariantId {
    VariantId {
        name: name.to_string(),
        label: label.to_string(),
        bits: v.export.bits,
        prune: PruneRecord {
            unstructured: v.prune.unstructured,
            structured: v.prune.structured,
            order: match v.order {
                Order::PruneThenQuantize => "pq",
                Order::QuantizeThenPrune => "qp",
            }
            .into(),
            finetune_steps: v.finetune_steps,
            qat: v.qat,
        },
    }
}

/// A policy the evaluate stage runs: its name and what `--policy` it is.
struct Evaluated {
    name: String,
    policy: String,
}

/// The expert, BC and every variant, in the report's order.
fn policies(r: &Run, all: &[NamedVariant]) -> Vec<Evaluated> {
    let file = |f: String| r.models().join(f).display().to_string();
    let mut out = vec![
        Evaluated {
            name: EXPERT.into(),
            policy: EXPERT.into(),
        },
        Evaluated {
            name: BC.into(),
            policy: file("bc.safetensors".into()),
        },
    ];
    out.extend(all.iter().map(|v| Evaluated {
        name: v.name.clone(),
        policy: file(format!("{}.tdt", v.name)),
    }));
    out
}

/// Stage 5: every policy on the same episodes (`eval/NAME.json`, and MCAP of a few episodes
/// of the expert, fp32 and Q4).
fn evaluate_policies(
    r: &Run,
    all: &[NamedVariant],
    gait: GaitKind,
) -> crate::Result<Vec<EvalRecord>> {
    std::fs::create_dir_all(r.eval_dir())?;
    let config = EvalConfig {
        threads: r.threads(r.cfg.eval_episodes),
        batch: dt_eval::DEFAULT_BATCH,
        ..EvalConfig::new(r.cfg.eval_episodes, eval_seed(r.cfg.seed))
    };
    let mut records = Vec::new();
    let inputs = r.evaluate_inputs()?.hex();
    for Evaluated { name, policy } in policies(r, all) {
        let what = eval_run(&policy, gait)?;
        let results = match sharded_results(r, &name, &inputs)? {
            Some(results) if !r.force => {
                note!(r, "      {name}: evaluated by shards, picked up");
                results
            }
            _ => {
                let bar = r
                    .progress
                    .counter(config.episodes as u64, &format!("episodes ({name})"));
                let results =
                    evaluate_policy(&r.robot.model, &r.robot.env, config, &what, &|_| bar.inc(1));
                bar.finish();
                results?
            }
        };
        let latency = if policy.ends_with(".tdt") {
            Some(latency(Path::new(&policy))?)
        } else {
            None
        };
        let record = EvalRecord {
            name: name.clone(),
            policy,
            summary: EvalSummary::of(&results),
            episodes: results,
            us_per_action: latency.map(|l| l.0),
            scratch_bytes: latency.map(|l| l.1),
        };
        write_json(&eval_file(r, &name), &record)?;
        note!(
            r,
            "      {name}: mean return {:.1}",
            record.summary.reward.mean
        );
        if [EXPERT, FP32, Q4].contains(&name.as_str()) {
            record_mcap(r, &what, &name, config.seed)?;
        }
        records.push(record);
    }
    Ok(records)
}

/// How the evaluate stage runs `policy`.
fn eval_run(policy: &str, gait: GaitKind) -> crate::Result<PolicyRun> {
    Ok(dt_eval::PolicySpec::parse(policy, gait.name(), 0.2, false)?.run())
}

/// The evaluation seed of a run: apart from the demonstrations' seed.
pub fn eval_seed(seed: u64) -> u64 {
    seed ^ 0x5eed_e7a1
}

/// Median µs per action of a blob on a full context, as a host policy runs it (fastest
/// kernel, weights packed once), and its scratch bytes.
fn latency(path: &Path) -> crate::Result<(f64, usize)> {
    let bytes = dt_eval::load::read_blob(path)?;
    let m = dt_eval::load::parse_blob(path, &bytes)?;
    let at = |e: dt_runtime::Error| crate::StudyError::invalid(format!("{}: {e}", path.display()));
    let packed = dt_runtime::PackedModel::new(m, dt_runtime::Plan::new(dt_runtime::Kernel::best()))
        .map_err(at)?;
    let full = dt_runtime::OwnedContext::full(m.config());
    let ctx = [full.view()];
    let mut scratch = vec![0.0; packed.scratch_len()];
    let mut out = vec![0.0; m.config().act_dim];
    let mut times = Vec::new();
    for i in 0..40 {
        let t = Instant::now();
        packed
            .infer_batch(&ctx, &mut scratch, &mut [], &mut out)
            .map_err(at)?;
        if i >= 5 {
            times.push(t.elapsed().as_secs_f64() * 1e6);
        }
    }
    Ok((dt_sim::Summary::of(&times).median, m.scratch_bytes()))
}

/// Writes the first `mcap_episodes` evaluation episodes of `what` as MCAP
/// (`eval/NAME-episode-NNNNNN.mcap`).
fn record_mcap(r: &Run, what: &PolicyRun, name: &str, seed: u64) -> crate::Result<()> {
    let mut env = dt_sim::Env::new(r.robot.model.clone(), r.robot.env.clone())?;
    let loaded = dt_eval::LoadedPolicy::load(what, &r.robot.model, &r.robot.env)?;
    let actor = Actor {
        name: name.to_string(),
        velocity: match what.spec {
            dt_eval::PolicySpec::Expert { velocity, .. } => velocity,
            _ => 0.2,
        },
        action_noise: 0.0,
    };
    for i in 0..r.cfg.mcap_episodes {
        let path = r
            .eval_dir()
            .join(format!("{name}-{}", dt_expert::episode_file_name(i)));
        let config = json!({"pipeline_policy": name, "policy": what.spec.name(), "eval_seed": seed, "episode_index": i});
        let recording = Recording {
            urdf: &r.robot.urdf,
            config: &config,
            actor: &actor,
            index: i,
            seed: episode_seed(seed, i as u64),
            on_step: &|_, _| {},
        };
        dt_expert::record_episode(&mut env, loaded.policy()?.as_mut(), &recording, &path)?;
    }
    Ok(())
}
