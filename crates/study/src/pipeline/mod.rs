//! The paper's whole study (what `tinydt pipeline` runs), each stage skipped when its output
//! already exists for the same configuration.
//!
//! Stages: select gaits → collect demonstrations → train the decision transformer and the BC
//! baseline → compress into the variants → evaluate the expert, BC and every variant on the
//! same seeds → report. A stage writes `.stamps/STAGE.json` (the configuration it depends on
//! and its time) only when it finished, so a run stopped at any point resumes at the first
//! stage whose stamp is missing or stale.

mod compress;
mod conditioning;
mod data;
mod evaluate;
mod run;
mod train;

use std::time::Instant;

use crate::error::{bail, Context};
use dt_expert::GaitKind;

use crate::catalogue::{swept, variants, NamedVariant, DRAWN};
use crate::progress::Progress;
use crate::records::{read_json, EvalRecord, TrainRecord, VariantRecord};
use crate::records::{ConditioningRecord, Draw};
use crate::report::Report;
use crate::run_config::PipelineConfig;
use dt_eval::shard::Shard;

use compress::compress_variants;
use conditioning::sweep_conditioning;
use data::{collect_demos, collect_shard, select_gaits};
use evaluate::{evaluate_policies, evaluate_shard, policies};
use run::{eval_file, present, Run};
use train::train_models;

pub use crate::stage::Stage;
pub use data::collect_shard_into;
pub use run::{draw_seed, eval_seed, heldout_seed, Request, Robot};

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

/// What a draw's model stages made.
struct ModelOutputs {
    pub(super) records: Vec<VariantRecord>,
    pub(super) evals: Vec<EvalRecord>,
    pub(super) conditioning: ConditioningRecord,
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
