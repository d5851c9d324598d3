//! Stages 1 and 2: the gaits scored and chosen, the demonstrations and held-out episodes
//! collected (whole, or one shard).

use std::path::{Path, PathBuf};

use dt_expert::{collect, select, CollectConfig, GaitKind, SelectConfig};

use super::run::{note, *};
use crate::records::{write_json, GaitsRecord};
use crate::stage::Stage;
use crate::stamp::Digest;
use dt_eval::shard::Shard;

/// Stage 1: score every gait, keep the best two (`gaits.json`).
pub(super) fn select_gaits(r: &Run) -> crate::Result<GaitsRecord> {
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
pub(super) fn demo_sets(r: &Run, gaits: &[GaitKind]) -> [(CollectConfig, PathBuf); 2] {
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

pub(super) fn collect_demos(r: &Run, gaits: &[GaitKind]) -> crate::Result<()> {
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
pub(super) fn collect_shard(r: &Run, gaits: &[GaitKind], shard: Shard) -> crate::Result<()> {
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
