//! `--shard I/N|auto`: one share of a long command's episodes, for Slurm job arrays and
//! Kubernetes Indexed Jobs. Every result depends only on the seed and the episode's index, so
//! the shards together give exactly the unsharded run.

use clap::Args;
pub use dt_eval::shard::Shard;

/// The sharding options of `collect`, `eval` and `pipeline`.
#[derive(Debug, Clone, Default, Args)]
pub struct ShardArgs {
    /// Run only share I of N (I from 0) of the episodes: `I/N`, or `auto` to read Slurm's
    /// `SLURM_ARRAY_TASK_ID` and `SLURM_ARRAY_TASK_COUNT` (a job array), or Kubernetes'
    /// `JOB_COMPLETION_INDEX` with --shard-count (an Indexed Job).
    #[arg(long, value_name = "I/N|auto")]
    pub shard: Option<String>,
    /// With `--shard auto` under Kubernetes: the Job's `completions`.
    #[arg(long, value_name = "N")]
    pub shard_count: Option<usize>,
}

impl ShardArgs {
    /// The shard these options name (None: the whole run); `auto` reads the process's
    /// environment.
    pub fn resolve(&self) -> anyhow::Result<Option<Shard>> {
        Ok(Shard::resolve(
            self.shard.as_deref(),
            self.shard_count,
            &|name| std::env::var(name).ok(),
        )?)
    }
}
