//! A run in progress: its request, directories, digests and the stage machinery (a stage
//! skipped when its stamp holds the same inputs), and the seeds every stage derives.

use std::cell::OnceCell;
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::sync::Arc;
use std::time::Instant;

use crate::error::{bail, Context};
use dt_expert::GaitKind;
use dt_model::Dataset;
use dt_sim::{EnvConfig, RobotModel, ACTION_DIM, STATE_DIM};

use crate::catalogue::TINY;
use crate::catalogue::{checkpoint_of, swept};
use crate::progress::Progress;
use crate::records::StageTime;
use crate::records::{read_json, write_json};
use crate::run_config::PipelineConfig;
use crate::stage::Stage;
use crate::stamp::{Digest, Stamp};
use dt_eval::load::load_trajectories;
use dt_eval::shard::Shard;
use dt_eval::PolicyRun;

/// `note!(receiver, format...)`: one line on the receiver's progress.
macro_rules! note {
    ($r:expr, $($arg:tt)*) => {
        $r.progress.note(&format!($($arg)*))
    };
}
pub(super) use note;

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
pub(super) struct Run<'p> {
    /// Models, evaluations, stamps (and for the first draw, the report).
    pub(super) dir: PathBuf,
    /// Demonstrations, held-out episodes and `gaits.json`.
    pub(super) data_dir: PathBuf,
    /// Which training draw (0: the run itself).
    pub(super) draw: usize,
    pub(super) cfg: PipelineConfig,
    pub(super) robot: Robot,
    pub(super) force: bool,
    /// A shard runs: every earlier stage must be up to date, none is run.
    pub(super) require_done: bool,
    pub(super) times: Vec<StageTime>,
    pub(super) demos_digest: Rc<OnceCell<String>>,
    pub(super) dataset: Rc<OnceCell<Dataset>>,
    pub(super) tinydt: Option<PathBuf>,
    pub(super) progress: &'p dyn Progress,
}

impl<'p> Run<'p> {
    /// `what` on `config`'s episodes of the run's robot, counted on a counter named `unit`.
    pub(super) fn evaluate_counted(
        &self,
        config: dt_sim::EvalConfig,
        what: &PolicyRun,
        unit: &str,
    ) -> crate::Result<Vec<dt_sim::EpisodeResult>> {
        let bar = self.progress.counter(config.episodes as u64, unit);
        let done = |_: &dt_sim::EpisodeResult| bar.inc(1);
        let (model, env) = (&self.robot.model, &self.robot.env);
        let results = dt_eval::evaluate(model, env, config, what, dt_sim::Watch::done(&done));
        bar.finish();
        Ok(results?)
    }

    /// The run `request` describes: its configuration checked and written to `config.toml`,
    /// its directory made.
    pub(super) fn start(request: &Request, progress: &'p dyn Progress) -> crate::Result<Run<'p>> {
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
    pub(super) fn threads(&self, work: usize) -> usize {
        let t = dt_sim::Threads::resolve(self.cfg.threads, work);
        if let Some(line) = t.lowered_note() {
            self.progress.note(&line);
        }
        t.count
    }

    /// Training draw `draw` (from 1) of this run, in `draws/dN/`.
    pub(super) fn draw_run(&self, draw: usize) -> crate::Result<Run<'p>> {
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
    pub(super) fn train_seed(&self) -> u64 {
        draw_seed(self.cfg.seed, self.draw)
    }

    pub(super) fn gaits_inputs(&self) -> Digest {
        let mut d = self.robot_digest();
        d.value(&("gaits", self.cfg.seed, self.cfg.gait_episodes));
        d
    }

    pub(super) fn collect_inputs(&self) -> crate::Result<Digest> {
        let mut d = self.robot_digest();
        d.file(&self.data_dir.join("gaits.json"))?.value(&(
            "collect",
            self.cfg.seed,
            self.cfg.demos,
            self.cfg.heldout_episodes,
        ));
        Ok(d)
    }

    pub(super) fn conditioning_inputs(&self) -> crate::Result<Digest> {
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

    pub(super) fn train_inputs(&self) -> crate::Result<Digest> {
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

    pub(super) fn compress_inputs(&self) -> crate::Result<Digest> {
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

    pub(super) fn evaluate_inputs(&self) -> crate::Result<Digest> {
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
    pub(super) fn report(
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

    pub(super) fn demos(&self) -> PathBuf {
        self.data_dir.join("demos")
    }

    pub(super) fn heldout(&self) -> PathBuf {
        self.data_dir.join("heldout")
    }

    pub(super) fn models(&self) -> PathBuf {
        self.dir.join("models")
    }

    pub(super) fn eval_dir(&self) -> PathBuf {
        self.dir.join("eval")
    }

    /// What the robot is: the URDF's text and every physics, servo and randomisation setting.
    pub(super) fn robot_digest(&self) -> Digest {
        let mut d = Digest::default();
        d.robot(&self.robot.urdf, &self.robot.env);
        d
    }

    /// The demonstrations' bytes, hashed once per run (the train and compress stages read them).
    pub(super) fn demos_digest(&self) -> crate::Result<String> {
        if let Some(d) = self.demos_digest.get() {
            return Ok(d.clone());
        }
        let d = Digest::default().files_in(&self.demos(), ".mcap")?.hex();
        Ok(self.demos_digest.get_or_init(|| d).clone())
    }

    /// The demonstrations as a dataset, read once per run (train and compress both use it;
    /// only after the collect stage is done).
    pub(super) fn dataset(&self) -> crate::Result<&Dataset> {
        if let Some(d) = self.dataset.get() {
            return Ok(d);
        }
        let d = Dataset::new(load_trajectories(&self.demos())?, STATE_DIM, ACTION_DIM)?;
        Ok(self.dataset.get_or_init(|| d))
    }

    /// Runs `make` unless the stage's stamp holds `inputs` and `load` reads its record back;
    /// prints one line either way.
    pub(super) fn stage<T>(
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

/// The training seed of draw `draw` of a run seeded `seed` (draw 0: `seed` itself).
pub fn draw_seed(seed: u64, draw: usize) -> u64 {
    match draw {
        0 => seed,
        d => seed.wrapping_add((d as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15)),
    }
}

/// An error unless every one of `files` is in `dir`: a skipped stage's outputs must still be
/// there (someone may have deleted one), or the stage runs again.
pub(super) fn present<'a>(
    dir: &Path,
    files: impl IntoIterator<Item = &'a str>,
) -> crate::Result<()> {
    for f in files {
        let path = dir.join(f);
        if !path.is_file() {
            bail!("{}: missing", path.display());
        }
    }
    Ok(())
}

pub(super) fn eval_file(r: &Run, name: &str) -> PathBuf {
    r.eval_dir().join(format!("{name}.json"))
}

/// The seed of the held-out demonstrations: apart from the training ones'.
pub fn heldout_seed(seed: u64) -> u64 {
    seed ^ 0x4e1d_0a7e
}

/// The episodes each snapshot of the board's students is scored on: the evaluation's, up to
/// 16 (part of the train stage's inputs: another count can choose another student).
pub(super) fn selection_episodes(c: &PipelineConfig) -> usize {
    c.eval_episodes.min(16)
}

/// The seed of the episodes the board's model is selected on: apart from the
/// demonstrations' and the evaluation's.
pub(super) fn selection_seed(seed: u64) -> u64 {
    eval_seed(seed) ^ 0x7e1e_c7ed
}

/// How the evaluate stage runs `policy`.
pub(super) fn eval_run(policy: &str, gait: GaitKind) -> crate::Result<PolicyRun> {
    Ok(dt_eval::PolicySpec::parse(policy, gait.name(), 0.2, false)?.run())
}

/// The evaluation seed of a run: apart from the demonstrations' seed.
pub fn eval_seed(seed: u64) -> u64 {
    seed ^ 0x5eed_e7a1
}
