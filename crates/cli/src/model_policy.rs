//! `--policy` and the options that shape it, as `eval` and `drive` share them.

/// What `--policy` accepts, for its help.
pub const POLICY_HELP: &str = dt_eval::POLICY_NAMES;

/// The options of `--policy` that `eval` and `drive` share.
#[derive(Debug, Clone, clap::Args)]
pub struct PolicyArgs {
    /// The expert's gait (walk, trot, pace, bound, pronk, gallop).
    #[arg(long, default_value = "trot")]
    pub gait: String,
    /// The expert's commanded forward speed (m/s).
    #[arg(long, default_value_t = 0.2)]
    pub velocity: f32,
    /// Return a decision transformer is conditioned on, decremented by each reward.
    /// Default: the best demonstration return, which training stores in the model.
    #[arg(long, value_name = "R")]
    pub target_return: Option<f32>,
}

impl PolicyArgs {
    /// `--policy NAME` with these options (`int8`: a blob's int8-activation mode).
    pub fn run(&self, name: &str, int8: bool) -> anyhow::Result<dt_eval::PolicyRun> {
        Ok(dt_eval::PolicyRun {
            spec: dt_eval::PolicySpec::parse(name, &self.gait, self.velocity, int8)?,
            target_return: self.target_return,
        })
    }
}
