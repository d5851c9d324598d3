//! Stage 5: every policy on the same episodes (whole, or one shard), its latency, and MCAP
//! of a few episodes.

use std::path::{Path, PathBuf};
use std::time::Instant;

use dt_expert::{Actor, GaitKind, Recording};
use dt_sim::{episode_seed, EvalConfig, EvalSummary};
use serde::{Deserialize, Serialize};
use serde_json::json;

use super::run::{note, *};
use crate::catalogue::NamedVariant;
use crate::catalogue::{BC, EXPERT, FP32, Q4};
use crate::records::{read_json, write_json, EvalRecord};
use crate::stage::Stage;
use dt_eval::shard::Shard;
use dt_eval::PolicyRun;

/// One policy's share of the evaluation (`eval/.shards/NAME.I-of-N.json`).
#[derive(Debug, Serialize, Deserialize)]
pub(super) struct EvalShard {
    /// The evaluate stage's inputs digest: shards of other inputs are not picked up.
    pub(super) inputs: String,
    /// Episodes of the whole evaluation.
    pub(super) episodes: usize,
    /// `[first, end)`.
    pub(super) range: [usize; 2],
    /// Their results, in index order.
    pub(super) results: Vec<dt_sim::EpisodeResult>,
}

pub(super) fn eval_shard_dir(r: &Run) -> PathBuf {
    r.eval_dir().join(".shards")
}

/// `pipeline --stage evaluate --shard I/N`: every policy on this shard's episodes.
pub(super) fn evaluate_shard(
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
        let results = if range.is_empty() {
            Vec::new()
        } else {
            r.evaluate_counted(config, &what, &format!("{} ({name})", shard.label(total)))?
        };
        let part = EvalShard {
            inputs: inputs.clone(),
            episodes: total,
            range: [range.start, range.end],
            results,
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
pub(super) fn sharded_results(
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

/// A policy the evaluate stage runs: its name and what `--policy` it is.
pub(super) struct Evaluated {
    pub(super) name: String,
    pub(super) policy: String,
}

/// The expert, BC and every variant, in the report's order.
pub(super) fn policies(r: &Run, all: &[NamedVariant]) -> Vec<Evaluated> {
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
pub(super) fn evaluate_policies(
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
            _ => r.evaluate_counted(config, &what, &format!("episodes ({name})"))?,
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

/// Median µs per action of a blob on a full context, as a host policy runs it (fastest
/// kernel, weights packed once), and its scratch bytes.
pub(super) fn latency(path: &Path) -> crate::Result<(f64, usize)> {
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
pub(super) fn record_mcap(r: &Run, what: &PolicyRun, name: &str, seed: u64) -> crate::Result<()> {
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
