//! The parts of sharded `gaits` and `eval` runs read from their files and joined back into
//! exactly the unsharded results (`tinydt gaits --merge`, `tinydt eval --merge`).

use dt_eval::shard::EvalPart;
use dt_expert::{GaitOutcome, SelectConfig};

use crate::error::bail;

/// One shard of `gaits`.
#[derive(Debug, serde::Serialize, serde::Deserialize)]
pub struct GaitsPart {
    /// Everything the outcomes depend on: the selection's options and the robot.
    pub run: serde_json::Value,
    /// Velocity, episodes, seed, keep.
    pub velocity: f32,
    /// Episodes per gait in the whole run.
    pub episodes: usize,
    /// Run seed.
    pub seed: u64,
    /// Gaits to keep.
    pub keep: usize,
    /// `[first, end)`.
    pub range: [usize; 2],
    /// Its outcomes.
    pub outcomes: Vec<GaitOutcome>,
}

/// Reads the parts `paths` of a sharded `gaits` run and joins their outcomes, checking they
/// are of one run and cover its episodes once; the run's selection options with them.
pub fn merge_gaits(
    paths: &[std::path::PathBuf],
) -> crate::Result<(SelectConfig, Vec<GaitOutcome>)> {
    let mut parts: Vec<(std::path::PathBuf, GaitsPart)> = Vec::new();
    for path in paths {
        let part: GaitsPart = crate::records::read_json(path)?;
        let [a, b] = part.range;
        // Every gait's every episode of the range, each once (a count alone would let one
        // gait's episode stand in for another's).
        let mut seen = std::collections::BTreeSet::new();
        let each_once = part
            .outcomes
            .iter()
            .all(|o| (a..b).contains(&o.index) && seen.insert((o.gait, o.index)));
        if !each_once || part.outcomes.len() != dt_expert::GaitKind::ALL.len() * b.saturating_sub(a)
        {
            bail!(
                "{}: its outcomes are not every gait's episodes {a}..{b}, each once",
                path.display()
            );
        }
        if let Some((p0, first)) = parts.first() {
            if (
                first.velocity,
                first.episodes,
                first.seed,
                first.keep,
                &first.run,
            ) != (
                part.velocity,
                part.episodes,
                part.seed,
                part.keep,
                &part.run,
            ) {
                bail!(
                    "{} and {}: parts of different runs",
                    p0.display(),
                    path.display()
                );
            }
        }
        parts.push((path.clone(), part));
    }
    let Some((_, first)) = parts.first() else {
        bail!("--merge: no parts");
    };
    let ranges: Vec<_> = parts
        .iter()
        .map(|(path, p)| (path.as_path(), p.range))
        .collect();
    dt_eval::shard::check_cover(&ranges, first.episodes)?;
    let cfg = SelectConfig {
        velocity: first.velocity,
        episodes: first.episodes,
        seed: first.seed,
        threads: 0,
        keep: first.keep,
    };
    let mut outcomes: Vec<GaitOutcome> = parts.into_iter().flat_map(|(_, p)| p.outcomes).collect();
    let order = |g: dt_expert::GaitKind| dt_expert::GaitKind::ALL.iter().position(|&k| k == g);
    outcomes.sort_by_key(|o| (order(o.gait), o.index));
    Ok((cfg, outcomes))
}

/// Reads `paths` and joins their episodes ([`dt_eval::shard::merge_parts`]).
pub fn merge_eval(
    paths: &[std::path::PathBuf],
) -> crate::Result<(String, Vec<dt_sim::EpisodeResult>)> {
    let parts = paths
        .iter()
        .map(|path| Ok((path.clone(), crate::records::read_json::<EvalPart>(path)?)))
        .collect::<crate::Result<Vec<_>>>()?;
    Ok(dt_eval::shard::merge_parts(parts)?)
}
