//! A whole training run on disk: a fresh or resumed [`Trainer`], checkpoints and the training
//! state every N steps, the loss log as CSV, and a typed summary of what was trained.
//!
//! Files, for a checkpoint `NAME.safetensors`: `config.json` beside it (decision transformer
//! only), `NAME.loss.csv` (step, loss, learning rate, gradient norm) and
//! `NAME.state.safetensors` (what a resumed run continues from).

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::bc::{BcCheckpoint, BcConfig};
use crate::checkpoint::{write_atomic, Checkpoint, Weights};
use crate::config::DtConfig;
use crate::dataset::Dataset;
use crate::error::{ModelError, Result};
use crate::model::DecisionTransformer;
use crate::norm::Normalization;
use crate::train::{Learner, LossPoint, TrainConfig, Trainer};

/// The return horizon training uses unless told otherwise (control steps): 2 s at 50 Hz,
/// one or two strides of the slowest gait. Why a horizon at all: ARCHITECTURE.md, "The
/// return token".
pub const DEFAULT_RETURN_HORIZON: usize = 100;

/// Which model a run trains.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ModelKind {
    /// The decision transformer.
    Dt,
    /// The behaviour-cloning MLP baseline, on the best fraction of the episodes.
    Bc,
}

/// What to train and where to write it.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainRun {
    /// The model.
    pub kind: ModelKind,
    /// The decision transformer's shape (BC takes its context and dropout).
    pub model: DtConfig,
    /// The schedule.
    pub schedule: TrainConfig,
    /// BC only: the best fraction of the episodes by return it trains on, in (0, 1].
    pub bc_top: f32,
    /// What the decision transformer's return token measures: 0 the return to the episode's
    /// end (the original DT), H the mean reward per step over the next H steps
    /// ([`Normalization::return_horizon`]). BC ignores it.
    pub return_horizon: usize,
    /// The checkpoint to write, a `.safetensors` file.
    pub out: PathBuf,
    /// Save the checkpoint and the training state every N steps (0: only at the end).
    pub checkpoint_every: usize,
    /// Continue from `NAME.state.safetensors` instead of starting afresh.
    pub resume: bool,
    /// Distil this decision transformer (its checkpoint): train on its actions on the
    /// demonstrations' windows instead of the demonstrations' own. Decision transformers only;
    /// the teacher must have been trained on the same data with the same return horizon.
    pub distill_from: Option<PathBuf>,
    /// Threads for each step's shards (0: one per shard, as far as there are cores; see
    /// [`crate::Trainer::set_threads`]). The results do not depend on it.
    pub threads: usize,
}

/// What a finished run trained, as `tinydt train --json` prints it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainOutcome {
    /// The checkpoint written.
    pub model: PathBuf,
    /// The model trained.
    pub kind: ModelKind,
    /// Optimizer steps done in all (a resumed run counts the earlier ones).
    pub steps: usize,
    /// Mean batch loss over the last 5% of the steps.
    pub final_loss: f64,
    /// Wall-clock seconds of this run.
    pub seconds: f64,
    /// Trained parameters.
    pub params: usize,
    /// Episodes trained on (BC: the kept fraction).
    pub episodes: usize,
    /// Control steps in those episodes.
    pub dataset_steps: usize,
    /// The best demonstration return (the decision transformer's default target).
    pub best_return: f32,
    /// The loss log.
    pub loss_csv: PathBuf,
}

/// `NAME.suffix` beside `out` (`model.safetensors` → `model.loss.csv`).
pub fn sibling(out: &Path, suffix: &str) -> PathBuf {
    let stem = out
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "model".into());
    out.with_file_name(format!("{stem}.{suffix}"))
}

/// Runs `run` on `data`. `on_step` sees every logged step; `on_save` the whole log each time
/// the checkpoint is written (to draw it, say).
pub fn train(
    run: &TrainRun,
    data: &Dataset,
    on_step: &mut dyn FnMut(&LossPoint),
    on_save: &mut dyn FnMut(&[LossPoint]) -> Result<()>,
) -> Result<TrainOutcome> {
    if run.out.extension().and_then(|e| e.to_str()) != Some("safetensors") {
        return Err(ModelError::Config(format!(
            "{}: the checkpoint must be a .safetensors file",
            run.out.display()
        )));
    }
    run.schedule.validate()?;
    // A blob stores the horizon in a u16, and it cannot be longer than an episode: refused
    // here rather than by the export after training.
    let longest = run.model.max_ep_len.min(u16::MAX as usize);
    if run.return_horizon > longest {
        return Err(ModelError::Config(format!(
            "return horizon {} is longer than {longest} steps (the model's max_ep_len, at most 65535)",
            run.return_horizon
        )));
    }
    if let Some(dir) = run.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|source| ModelError::Io {
            path: dir.display().to_string(),
            source,
        })?;
    }
    let started = Instant::now();
    // Normalised with the whole dataset, BC as the decision transformer.
    let norm = data.normalization(run.return_horizon, run.model.max_ep_len);
    let seed = run.schedule.seed;
    let (log, params, best) = match run.kind {
        ModelKind::Dt => {
            let init = Checkpoint::init(&run.model, norm.clone(), seed)?;
            let teacher = match &run.distill_from {
                Some(path) => Some(teacher(path, &run.model, &norm)?),
                None => None,
            };
            let hooks = Hooks { on_step, on_save };
            let (log, params) = train_loop(run, init, &norm, data, teacher, hooks)?;
            (log, params, None)
        }
        ModelKind::Bc => {
            let best = data.best_fraction(run.bc_top)?;
            let config = BcConfig {
                dropout: run.model.dropout,
                ..BcConfig::with_history(run.model.context)
            };
            if let Some(path) = &run.distill_from {
                return Err(ModelError::Config(format!(
                    "{}: only a decision transformer can be distilled from a teacher, not BC",
                    path.display()
                )));
            }
            let init = BcCheckpoint::init(&config, norm.clone(), seed)?;
            let hooks = Hooks { on_step, on_save };
            let (log, params) = train_loop(run, init, &norm, &best, None, hooks)?;
            (log, params, Some(best))
        }
    };
    let trained_on = best.as_ref().unwrap_or(data);
    Ok(TrainOutcome {
        model: run.out.clone(),
        kind: run.kind,
        steps: log.last().map(|p| p.step).unwrap_or(0),
        final_loss: tail_mean(&log),
        seconds: started.elapsed().as_secs_f64(),
        params,
        episodes: trained_on.trajectories().len(),
        dataset_steps: trained_on.steps(),
        best_return: data.best_return(),
        loss_csv: sibling(&run.out, "loss.csv"),
    })
}

fn params(w: &Weights) -> usize {
    w.values().map(|p| p.data.len()).sum()
}

/// The mean loss over the last 5% of the log (at least one point; NaN for none).
fn tail_mean(log: &[LossPoint]) -> f64 {
    let n = (log.len() / 20).max(1).min(log.len());
    if n == 0 {
        return f64::NAN;
    }
    log[log.len() - n..]
        .iter()
        .map(|p| p.loss as f64)
        .sum::<f64>()
        / n as f64
}

/// The teacher at `path`, checked against the student's shape and the data's normalisation.
fn teacher(path: &Path, student: &DtConfig, norm: &Normalization) -> Result<DecisionTransformer> {
    let t = Checkpoint::load(path)?;
    let bad = |what: &str| {
        Err(ModelError::Config(format!(
            "{}: cannot distil from it: {what}",
            path.display()
        )))
    };
    if (t.config.state_dim, t.config.act_dim) != (student.state_dim, student.act_dim) {
        return bad("its observation or action size differs from the student's");
    }
    if t.config.max_ep_len < student.max_ep_len {
        return bad("its timestep embedding is shorter than the student's");
    }
    if t.normalization != *norm {
        return bad(
            "it was trained on other demonstrations or another return horizon (its normalisation differs)",
        );
    }
    t.model()
}

/// What sees a training run as it goes: every logged step, and the whole log at each save.
struct Hooks<'a> {
    on_step: &'a mut dyn FnMut(&LossPoint),
    on_save: &'a mut dyn FnMut(&[LossPoint]) -> Result<()>,
}

fn train_loop<L: Learner + Clone>(
    run: &TrainRun,
    init: L,
    norm: &Normalization,
    data: &Dataset,
    teacher: Option<DecisionTransformer>,
    hooks: Hooks<'_>,
) -> Result<(Vec<LossPoint>, usize)> {
    let Hooks { on_step, on_save } = hooks;
    let state_path = sibling(&run.out, "state.safetensors");
    let norm = norm.clone();
    let mut trainer = if run.resume {
        if !state_path.exists() {
            return Err(ModelError::Config(format!(
                "{}: no saved training state to resume (start afresh instead)",
                state_path.display()
            )));
        }
        Trainer::resume(init.clone(), norm, run.schedule.clone(), &state_path)?
    } else {
        Trainer::new(init.clone(), norm, run.schedule.clone())?
    };
    if let Some(t) = teacher {
        trainer.distill_from(t);
    }
    trainer.set_threads(run.threads);
    let mut save = |t: &Trainer<L>| -> Result<()> {
        init.save_with(&t.weights()?, &run.out)?;
        t.save_state(&state_path)?;
        write_atomic(&sibling(&run.out, "loss.csv"), loss_csv(t.log()).as_bytes())?;
        on_save(t.log())
    };
    while !trainer.is_done() {
        let p = trainer.step(data)?;
        on_step(&p);
        if run.checkpoint_every > 0 && p.step % run.checkpoint_every == 0 {
            save(&trainer)?;
        }
    }
    save(&trainer)?;
    Ok((trainer.log().to_vec(), params(&trainer.weights()?)))
}

/// The loss log as CSV: `step,loss,lr,grad_norm`, one line a step.
pub fn loss_csv(log: &[LossPoint]) -> String {
    let mut csv = String::from("step,loss,lr,grad_norm,return_grad_norm,return_embed_norm\n");
    for p in log {
        csv.push_str(&format!(
            "{},{},{},{},{},{}\n",
            p.step, p.loss, p.lr, p.grad_norm, p.return_grad_norm, p.return_embed_norm
        ));
    }
    csv
}

/// The `(step, loss)` points of a loss CSV written by [`loss_csv`]; lines that do not parse
/// are left out.
pub fn read_loss_csv(text: &str) -> Vec<(f64, f64)> {
    text.lines()
        .skip(1)
        .filter_map(|l| {
            let mut it = l.split(',');
            Some((it.next()?.parse().ok()?, it.next()?.parse().ok()?))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn siblings_share_the_stem() {
        assert_eq!(
            sibling(Path::new("runs/a/dt.safetensors"), "loss.csv"),
            PathBuf::from("runs/a/dt.loss.csv")
        );
    }

    #[test]
    fn the_loss_log_reads_back() {
        let log = [
            LossPoint {
                step: 1,
                loss: 0.5,
                lr: 1e-3,
                grad_norm: 2.0,
                return_grad_norm: 0.1,
                return_embed_norm: 3.0,
            },
            LossPoint {
                step: 2,
                loss: 0.25,
                lr: 1e-3,
                grad_norm: 1.0,
                return_grad_norm: 0.0,
                return_embed_norm: 2.5,
            },
        ];
        assert_eq!(
            read_loss_csv(&loss_csv(&log)),
            vec![(1.0, 0.5), (2.0, 0.25)]
        );
        assert_eq!(tail_mean(&log), 0.25);
        assert!(tail_mean(&[]).is_nan());
    }
}
