//! Stage 3: the decision transformer (a snapshot chosen by how it walks), the BC baseline and
//! the board's tiny students.

use std::path::{Path, PathBuf};

use crate::error::Context;
use dt_expert::GaitKind;
use dt_model::{Dataset, DtConfig, ModelKind, TrainConfig, TrainRun};
use dt_sim::{EvalConfig, EvalSummary, Watch};

use super::run::{note, *};
use crate::catalogue::{checkpoint_of, variants, NamedVariant};
use crate::catalogue::{BC, EXPERT, FP32, Q4, TINY};
use crate::progress::{Counter, Progress};
use crate::records::{
    read_json, write_json, GaitsRecord, Score, Selection, TrainRecord, Yardstick,
};
use dt_eval::evaluate as evaluate_policy;

/// Snapshots of the board's students the selection considers, all students together (each
/// student's evenly spaced, its last included, and at least [`TINY_SNAPSHOTS_EACH`] of each).
pub(super) const TINY_SNAPSHOTS: usize = 6;

pub(super) const TINY_SNAPSHOTS_EACH: usize = 3;

/// How many snapshots of each of `students` the selection considers.
pub(super) fn tiny_snapshots_each(students: usize) -> usize {
    (TINY_SNAPSHOTS / students.max(1)).max(TINY_SNAPSHOTS_EACH)
}

/// Stage 3: the decision transformer, the BC baseline and the board's tiny decision
/// transformer (`models/`, `models/board/`, `models/train.json`).
pub(super) fn train_models(r: &Run) -> crate::Result<TrainRecord> {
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
pub(super) fn train_dt(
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
pub(super) fn scored_snapshots(
    snapshots: Vec<(usize, PathBuf)>,
    steps: usize,
) -> Vec<(usize, PathBuf)> {
    snapshots
        .into_iter()
        .filter(|(step, _)| *step >= steps / 2 && (step % 500 == 0 || *step == steps))
        .collect()
}

/// How the train stage scores snapshots: the selection episodes, the expert on them (run
/// once for the DT's and the students' selections) and the variants a snapshot is exported as.
pub(super) struct Scoring {
    pub(super) episodes: EvalConfig,
    pub(super) yardstick: Yardstick,
    pub(super) fp32: NamedVariant,
    /// The run's Q4, where its bit widths make one.
    pub(super) q4: Option<NamedVariant>,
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
            Watch::NONE,
        )?);
        let yardstick = Yardstick {
            episodes: episodes.episodes,
            expert_speed: expert.forward_speed.mean,
            expert_drift: expert.lateral_drift.mean.abs(),
            expert_stride: expert.gait.stride_frequency,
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
        let what = eval_run(&blob.display().to_string(), GaitKind::Trot)?;
        let unit = format!("selection episodes ({label})");
        let results = r.evaluate_counted(self.episodes, &what, &unit)?;
        Ok(Score::of(&EvalSummary::of(&results)))
    }
}

pub(super) fn candidate(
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
        stride_frequency: score.stride_frequency,
        rear_duty: score.rear_duty,
        q4: None,
        file,
    }
}

/// One line on what a selection chose.
pub(super) fn choice_line(name: &str, s: &Selection) -> String {
    let w = s.winner();
    let q4 =
        w.q4.map(|q| {
            format!(
                "; its Q4 {:.1}, {:.3} m/s",
                q.selection_return, q.forward_speed
            )
        })
        .unwrap_or_default();
    let gait = format!(
        "strode within {:.0}% of the expert's {:.2} Hz with its rear feet lifted {:.0}% of the time",
        100.0 * Selection::STRIDE_TOLERANCE,
        s.expert_stride,
        100.0 * (1.0 - Selection::MAX_REAR_DUTY)
    );
    let drifted = format!(
        "every walker drifted past the expert's {:.2} m + {} m",
        s.expert_drift,
        Selection::DRIFT_MARGIN
    );
    let verdict = match (s.floor_met, s.drift_met) {
        (true, true) if s.gait_met => String::new(),
        (true, true) => format!("; no straight walker {gait}"),
        (true, false) if s.gait_met => format!("; {drifted}, so the best that {gait}"),
        (true, false) => format!("; {drifted}, and none {gait}"),
        (false, _) => format!(
            "; none reached {:.0}% of it, so the fastest",
            100.0 * s.floor_fraction
        ),
    };
    format!(
        "      {name}: the snapshot at step {} of {} candidates (selection return {:.1}, forward {:.3} m/s, drift {:+.2} m, stride {:.2} Hz, rear duty {:.2}{q4}; the expert's {:.3} m/s{verdict})",
        w.step,
        s.candidates.len(),
        w.selection_return,
        w.forward_speed,
        w.lateral_drift,
        w.stride_frequency,
        w.rear_duty,
        s.expert_speed,
    )
}

/// A trained student and its snapshots (`(step, file)`, in step order).
pub(super) struct Student {
    pub(super) outcome: dt_model::TrainOutcome,
    pub(super) snapshots: Vec<(usize, PathBuf)>,
}

/// Trains `run`, keeping a copy of its checkpoint at every save as `dir/STEM.stepN.safetensors`.
pub(super) fn train_student(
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
pub(super) fn student_runs(r: &Run, base: &TrainRun, dir: &Path) -> (Vec<TrainRun>, bool) {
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
pub(super) fn train_students(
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
pub(super) fn train_tiny(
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
