//! `--shard I/N|auto`: one share of a long command's episodes, for Slurm job arrays and
//! Kubernetes Indexed Jobs. Every result depends only on the seed and the episode's index, so
//! the shards together give exactly the unsharded run.

use std::ops::Range;
use std::path::{Path, PathBuf};

use dt_sim::EpisodeResult;
use serde::{Deserialize, Serialize};

use crate::error::{EvalError, Result};

macro_rules! bail {
    ($($t:tt)*) => {
        return Err(EvalError::invalid(format!($($t)*)))
    };
}

/// Share `index` of `count`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// From 0.
    pub index: usize,
    /// How many shards.
    pub count: usize,
}

/// Most shards a run may have.
pub const MAX_SHARDS: usize = 100_000;

impl Shard {
    /// The whole run.
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// `--shard` (`I/N` or `auto`) and `--shard-count`, with `env` the process's environment
    /// (a function, so tests and callers give their own).
    pub fn resolve(
        shard: Option<&str>,
        shard_count: Option<usize>,
        env: &dyn Fn(&str) -> Option<String>,
    ) -> Result<Option<Shard>> {
        let Some(spec) = shard else {
            if shard_count.is_some() {
                bail!("--shard-count goes with --shard auto");
            }
            return Ok(None);
        };
        if spec == "auto" {
            return Self::from_env(shard_count, env).map(Some);
        }
        if shard_count.is_some() {
            bail!("--shard-count goes with --shard auto, not --shard {spec}");
        }
        let (i, n) = spec.split_once('/').ok_or_else(|| {
            EvalError::invalid(format!("--shard {spec}: give I/N (e.g. 0/4) or auto"))
        })?;
        let parse = |s: &str, what: &str| {
            s.trim().parse::<usize>().map_err(|_| {
                EvalError::invalid(format!(
                    "--shard {spec}: {what} {s:?} is not a whole number"
                ))
            })
        };
        Self::new(
            parse(i, "index")?,
            parse(n, "count")?,
            &format!("--shard {spec}"),
        )
        .map(Some)
    }

    /// Share `index` of `count` (`what` names them in an error).
    pub fn new(index: usize, count: usize, what: &str) -> Result<Shard> {
        if count == 0 || count > MAX_SHARDS {
            bail!("{what}: the count must be 1 to {MAX_SHARDS}");
        }
        if index >= count {
            bail!("{what}: shards count from 0, so the index must be below {count}");
        }
        Ok(Shard { index, count })
    }

    fn from_env(count: Option<usize>, env: &dyn Fn(&str) -> Option<String>) -> Result<Shard> {
        let number = |name: &str| -> Result<Option<usize>> {
            match env(name) {
                None => Ok(None),
                Some(v) => v.trim().parse().map(Some).map_err(|_| {
                    EvalError::invalid(format!("--shard auto: {name}={v:?} is not a whole number"))
                }),
            }
        };
        if let Some(id) = number("SLURM_ARRAY_TASK_ID")? {
            let Some(n) = number("SLURM_ARRAY_TASK_COUNT")? else {
                bail!("--shard auto: SLURM_ARRAY_TASK_ID is set but SLURM_ARRAY_TASK_COUNT is not");
            };
            // Arrays may start anywhere (`--array=1-8`): the share is the offset from the first.
            let min = number("SLURM_ARRAY_TASK_MIN")?.unwrap_or(0);
            let Some(index) = id.checked_sub(min) else {
                bail!("--shard auto: SLURM_ARRAY_TASK_ID {id} is below SLURM_ARRAY_TASK_MIN {min}");
            };
            if count.is_some_and(|c| c != n) {
                bail!(
                    "--shard auto: --shard-count {} but SLURM_ARRAY_TASK_COUNT is {n}",
                    count.unwrap_or(0)
                );
            }
            return Self::new(index, n, "--shard auto (Slurm)");
        }
        if let Some(index) = number("JOB_COMPLETION_INDEX")? {
            let Some(n) = count else {
                bail!("--shard auto: JOB_COMPLETION_INDEX is set (a Kubernetes Indexed Job); give the Job's completions as --shard-count N");
            };
            return Self::new(index, n, "--shard auto (Kubernetes)");
        }
        bail!(
            "--shard auto: no job array here (neither SLURM_ARRAY_TASK_ID and \
             SLURM_ARRAY_TASK_COUNT from Slurm nor JOB_COMPLETION_INDEX from Kubernetes is set); \
             give --shard I/N"
        )
    }

    /// This shard's episodes of `total`: contiguous, in index order, the first
    /// `total mod count` shards one longer.
    pub fn range(&self, total: usize) -> Range<usize> {
        let (n, i) = (self.count, self.index);
        let (base, extra) = (total / n, total % n);
        let start = i * base + i.min(extra);
        start..start + base + usize::from(i < extra)
    }

    /// `shard 2/8: episodes 500–749`, or `episodes 0–999` for the whole run.
    pub fn label(&self, total: usize) -> String {
        let r = self.range(total);
        let episodes = if r.is_empty() {
            "no episodes".to_string()
        } else {
            format!("episodes {}–{}", r.start, r.end - 1)
        };
        if *self == Shard::ALL {
            episodes
        } else {
            format!("shard {}/{}: {episodes}", self.index, self.count)
        }
    }
}

/// Checks the parts' ranges (`[first, end)` of each named part) cover episodes `0..total`
/// once each, whatever their order.
pub fn check_cover(parts: &[(&std::path::Path, [usize; 2])], total: usize) -> Result<()> {
    let mut sorted = parts.to_vec();
    sorted.sort_by_key(|(_, r)| r[0]);
    let mut next = 0;
    let mut previous: Option<&std::path::Path> = None;
    for (path, [a, b]) in sorted {
        if a > b || b > total {
            bail!(
                "{}: episodes {a}..{b} are not a range of the run's {total}",
                path.display()
            );
        }
        if a < next {
            bail!(
                "{} and {}: both have episode {a}",
                previous.map_or_else(String::new, |p| p.display().to_string()),
                path.display()
            );
        }
        if a > next {
            bail!(
                "{}: episodes {next}–{} before its own are in no part",
                path.display(),
                a - 1
            );
        }
        next = b;
        previous = Some(path);
    }
    if next < total {
        let after = previous.map_or_else(String::new, |p| format!("{}: ", p.display()));
        bail!(
            "{after}episodes {next}–{} after it are in no part",
            total - 1
        );
    }
    Ok(())
}

/// One shard's episodes, as `eval --shard I/N --out PART.json` writes them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalPart {
    /// [`PART_FORMAT`].
    pub format: String,
    /// The policy's name (`--policy`).
    pub policy: String,
    /// [`crate::policy_digest`] of its file.
    pub policy_digest: String,
    /// Everything else the results depend on (options and the robot), compared on merging.
    pub run: serde_json::Value,
    /// Run seed.
    pub seed: u64,
    /// Episodes of the whole run.
    pub episodes: usize,
    /// Which shard, `[index, count]`.
    pub shard: [usize; 2],
    /// Its episodes, `[first, end)`.
    pub range: [usize; 2],
    /// Their results, in index order.
    pub results: Vec<EpisodeResult>,
}

/// What an [`EvalPart`]'s `format` says.
pub const PART_FORMAT: &str = "tinydt eval part 1";

/// Joins the episodes of `parts` (each with the file it came from), checking they are the
/// parts of one run with every episode exactly once. Returns the policy and the results in
/// index order.
pub fn merge_parts(mut parts: Vec<(PathBuf, EvalPart)>) -> Result<(String, Vec<EpisodeResult>)> {
    for (k, (path, part)) in parts.iter().enumerate() {
        check_part(path, part)?;
        let (first_path, first) = &parts[0];
        let same = first.policy == part.policy
            && first.policy_digest == part.policy_digest
            && first.run == part.run
            && first.seed == part.seed
            && first.episodes == part.episodes;
        if k > 0 && !same {
            bail!(
                "{} and {}: parts of different runs (policy, its file, seed, episode count, options or robot differ)",
                first_path.display(),
                path.display()
            );
        }
    }
    let total = parts.first().map_or(0, |(_, p)| p.episodes);
    let ranges: Vec<_> = parts
        .iter()
        .map(|(path, p)| (path.as_path(), p.range))
        .collect();
    check_cover(&ranges, total)?;
    parts.sort_by_key(|(_, p)| p.range[0]);
    let policy = parts
        .first()
        .map(|(_, p)| p.policy.clone())
        .unwrap_or_default();
    let results = parts.into_iter().flat_map(|(_, p)| p.results).collect();
    Ok((policy, results))
}

/// Checks `part` (read from `path`) is an eval part whose results are its range's episodes.
fn check_part(path: &Path, part: &EvalPart) -> Result<()> {
    if part.format != PART_FORMAT {
        bail!("{}: not a `tinydt eval --shard` part", path.display());
    }
    let [a, b] = part.range;
    let indices_ok = part.results.len() == b.saturating_sub(a)
        && part
            .results
            .iter()
            .enumerate()
            .all(|(k, r)| r.index == a + k);
    if !indices_ok || b > part.episodes {
        bail!(
            "{}: its results are not episodes {a}–{} of {}",
            path.display(),
            b.saturating_sub(1),
            part.episodes
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn resolve(
        shard: &str,
        count: Option<usize>,
        env: &dyn Fn(&str) -> Option<String>,
    ) -> Result<Option<Shard>> {
        Shard::resolve(Some(shard), count, env)
    }

    fn env<'a>(vars: &'a [(&'a str, &'a str)]) -> impl Fn(&str) -> Option<String> + 'a {
        move |name| {
            vars.iter()
                .find(|(k, _)| *k == name)
                .map(|(_, v)| v.to_string())
        }
    }

    #[test]
    fn shards_cover_every_episode_once() {
        for total in [0, 1, 7, 100, 1001] {
            for count in [1, 2, 3, 8, 13] {
                let mut next = 0;
                for index in 0..count {
                    let r = Shard { index, count }.range(total);
                    assert_eq!(r.start, next);
                    assert!(r.len() <= total.div_ceil(count));
                    next = r.end;
                }
                assert_eq!(next, total);
            }
        }
        assert_eq!(
            Shard { index: 2, count: 8 }.label(2000),
            "shard 2/8: episodes 500–749"
        );
        assert_eq!(Shard::ALL.label(10), "episodes 0–9");
    }

    #[test]
    fn covers_are_checked() {
        let (a, b) = (std::path::Path::new("a"), std::path::Path::new("b"));
        assert!(check_cover(&[(b, [3, 5]), (a, [0, 3])], 5).is_ok());
        let e = |parts: &[(&std::path::Path, [usize; 2])]| {
            check_cover(parts, 5).unwrap_err().to_string()
        };
        assert!(e(&[(a, [0, 3])]).contains("a: episodes 3–4 after it are in no part"));
        assert!(e(&[(a, [0, 3]), (b, [2, 5])]).contains("both have episode 2"));
        assert!(e(&[(a, [1, 5])]).contains("a: episodes 0–0 before its own"));
        assert!(e(&[(a, [0, 5]), (b, [5, 3])]).contains("not a range"));
        assert!(e(&[(a, [0, 6])]).contains("not a range"));
    }

    #[test]
    fn explicit_shards_are_checked() {
        let none = env(&[]);
        assert_eq!(
            resolve("1/4", None, &none).unwrap(),
            Some(Shard { index: 1, count: 4 })
        );
        for (bad, why) in [
            ("3/3", "must be below 3"),
            ("0/0", "1 to"),
            ("a/3", "index \"a\""),
            ("2", "give I/N"),
            ("-1/3", "not a whole number"),
        ] {
            let e = resolve(bad, None, &none).unwrap_err().to_string();
            assert!(e.contains(why), "{bad}: {e}");
        }
        assert_eq!(Shard::resolve(None, None, &none).unwrap(), None);
    }

    #[test]
    fn auto_reads_slurm_and_kubernetes() {
        let slurm = env(&[
            ("SLURM_ARRAY_TASK_ID", "5"),
            ("SLURM_ARRAY_TASK_COUNT", "8"),
            ("SLURM_ARRAY_TASK_MIN", "1"),
        ]);
        assert_eq!(
            resolve("auto", None, &slurm).unwrap(),
            Some(Shard { index: 4, count: 8 })
        );
        let k8s = env(&[("JOB_COMPLETION_INDEX", "3")]);
        assert_eq!(
            resolve("auto", Some(4), &k8s).unwrap(),
            Some(Shard { index: 3, count: 4 })
        );
        let e = resolve("auto", None, &k8s).unwrap_err().to_string();
        assert!(e.contains("--shard-count"), "{e}");
        let e = resolve("auto", None, &env(&[])).unwrap_err().to_string();
        assert!(
            e.contains("SLURM_ARRAY_TASK_ID") && e.contains("JOB_COMPLETION_INDEX"),
            "{e}"
        );
        let over = env(&[("JOB_COMPLETION_INDEX", "4")]);
        assert!(resolve("auto", Some(4), &over).is_err());
        let half = env(&[("SLURM_ARRAY_TASK_ID", "0")]);
        assert!(resolve("auto", None, &half).is_err());
        assert!(resolve("1/2", Some(2), &env(&[])).is_err());
    }
}
