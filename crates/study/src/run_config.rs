//! A run's options, `config.toml` in a run directory: what the presets fill, `--config`
//! and the flags override, and every stage's digest reads.

use crate::error::bail;
use serde::{Deserialize, Serialize};

/// Most training draws a run may have.
pub const MAX_DRAWS: usize = 20;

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
    /// The decision transformer's return token: mean reward per step over this many control
    /// steps (0: the return to the episode's end, the original DT).
    #[serde(default = "default_return_horizon")]
    pub return_horizon: usize,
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
    /// Held-out demonstrations (never trained on) that the return-token probe reads.
    #[serde(default = "default_heldout")]
    pub heldout_episodes: usize,
    /// Targets of the conditioning sweep between the demonstrations' 10th and 90th
    /// percentile return (the best and 1.25 × the best are added).
    #[serde(default = "default_sweep_targets")]
    pub sweep_targets: usize,
    /// Evaluation episodes per target of the sweep (the first of the evaluation seeds).
    #[serde(default = "default_sweep_episodes")]
    pub sweep_episodes: usize,
    /// A snapshot of the decision transformer (or of a board student) is chosen on its
    /// selection episodes' return only among those going forward at this fraction of the
    /// expert's speed there or faster (the fastest, when none does).
    #[serde(default = "default_selection_floor")]
    pub selection_floor: f64,
    /// Training draws on the same demonstrations (1: the run alone).
    #[serde(default = "one")]
    pub seeds: usize,
    /// The decision transformer's and BC's learning rate at their last step, as a fraction of
    /// the peak (a cosine from the warm-up's end; 1: constant).
    #[serde(default = "constant_lr")]
    pub final_lr_fraction: f64,
    /// Students distilled for the board's model (each snapshot of each is a candidate).
    #[serde(default = "default_tiny_students")]
    pub tiny_students: usize,
    /// Optimizer steps of each student, as a multiple of `train_steps` (a small model
    /// imitating a teacher needs more steps than the teacher did).
    #[serde(default = "default_tiny_steps_factor")]
    pub tiny_steps_factor: usize,
}

impl PipelineConfig {
    /// A preset's configuration.
    pub fn preset(name: &str) -> crate::Result<PipelineConfig> {
        let quick = PipelineConfig {
            preset: "quick".into(),
            seed: 0,
            threads: 0,
            gait_episodes: 10,
            demos: 200,
            train_steps: 3000,
            bc_top: 0.5,
            return_horizon: dt_model::DEFAULT_RETURN_HORIZON,
            eval_episodes: 20,
            bits: vec![8, 7, 6, 5, 4, 3, 2, 1],
            group_size: 32,
            prune_unstructured: 0.3,
            prune_structured: 0.25,
            finetune_fraction: 0.2,
            mcap_episodes: 1,
            heldout_episodes: default_heldout(),
            sweep_targets: default_sweep_targets(),
            sweep_episodes: default_sweep_episodes(),
            selection_floor: default_selection_floor(),
            seeds: 1,
            final_lr_fraction: constant_lr(),
            // One student on both cores for twice the steps (six snapshots of it): the train
            // stage takes 148 s instead of 331 (two for three times; BENCHMARKS.md).
            // The paper preset keeps two.
            tiny_students: 1,
            tiny_steps_factor: 2,
        };
        match name {
            "quick" => Ok(quick),
            "paper" => Ok(PipelineConfig {
                preset: "paper".into(),
                gait_episodes: 20,
                demos: 1500,
                train_steps: 4000,
                eval_episodes: 250,
                heldout_episodes: 20,
                sweep_episodes: 50,
                tiny_students: default_tiny_students(),
                tiny_steps_factor: default_tiny_steps_factor(),
                ..quick
            }),
            other => bail!("--preset {other}: expected quick or paper"),
        }
    }

    /// Checks the numbers.
    pub fn validate(&self) -> crate::Result<()> {
        if self.demos == 0 || self.eval_episodes == 0 || self.train_steps == 0 {
            bail!("config: demos, eval_episodes and train_steps must be at least 1");
        }
        if self.gait_episodes == 0 {
            bail!("config: gait_episodes must be at least 1");
        }
        if self.heldout_episodes == 0 || self.sweep_episodes == 0 || self.sweep_targets < 2 {
            bail!("config: heldout_episodes and sweep_episodes must be at least 1, sweep_targets at least 2");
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
        if !(1..=MAX_DRAWS).contains(&self.seeds) {
            bail!("config: seeds {} must be 1 to {MAX_DRAWS}", self.seeds);
        }
        if !(0.0..=2.0).contains(&self.selection_floor) {
            bail!(
                "config: selection_floor {} must be 0 to 2 (a fraction of the expert's forward speed)",
                self.selection_floor
            );
        }
        if self.bc_top == 0.0 {
            bail!("config: bc_top must be above 0");
        }
        if self
            .train_steps
            .checked_mul(self.tiny_steps_factor)
            .is_none()
        {
            bail!(
                "config: train_steps {} × tiny_steps_factor {} is too many steps",
                self.train_steps,
                self.tiny_steps_factor
            );
        }
        if !(1..=MAX_TINY_STUDENTS).contains(&self.tiny_students) || self.tiny_steps_factor == 0 {
            bail!(
                "config: tiny_students {} must be 1 to {MAX_TINY_STUDENTS} and tiny_steps_factor {} at least 1",
                self.tiny_students,
                self.tiny_steps_factor
            );
        }
        Ok(())
    }

    pub fn finetune_steps(&self) -> usize {
        ((self.train_steps as f64 * self.finetune_fraction as f64).round() as usize).max(1)
    }
}

fn default_return_horizon() -> usize {
    dt_model::DEFAULT_RETURN_HORIZON
}

fn one() -> usize {
    1
}

fn constant_lr() -> f64 {
    1.0
}

fn default_selection_floor() -> f64 {
    0.5
}

fn default_tiny_students() -> usize {
    2
}

fn default_tiny_steps_factor() -> usize {
    3
}

/// The most board students a run distils.
const MAX_TINY_STUDENTS: usize = 8;

fn default_heldout() -> usize {
    10
}

fn default_sweep_targets() -> usize {
    7
}

fn default_sweep_episodes() -> usize {
    20
}
