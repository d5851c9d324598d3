//! `tinydt predict`: the action a model takes for a given context.

use std::path::PathBuf;

use anyhow::{bail, Context};
use clap::Args;
use serde::Deserialize;
use serde_json::json;

use dt_runtime::OwnedContext;

use dt_eval::load::{parse_blob, read_blob, read_checkpoint};
use dt_eval::PolicySpec;

/// Print the action a model takes for a context.
#[derive(Debug, Args)]
pub struct PredictArgs {
    /// A `.safetensors` checkpoint (run by candle) or a `.tdt` blob (run by dt-runtime).
    #[arg(long, value_name = "FILE")]
    pub model: PathBuf,
    /// JSON with `states` (17-vectors), `actions` (8-vectors; the last one is ignored),
    /// `returns_to_go` and `timesteps`, raw, up to K steps, oldest first. `returns_to_go` are
    /// the model's return tokens as they are: returns to the episode's end for a model with
    /// return horizon 0, reward rates per step for one with a horizon (`tinydt inspect`).
    #[arg(long, value_name = "CONTEXT.json")]
    pub context: PathBuf,
    /// With a blob: use the portable kernel instead of the fastest one.
    #[arg(long)]
    pub portable: bool,
    /// Print `{"action": [...]}`.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ContextFile {
    states: Vec<Vec<f32>>,
    actions: Vec<Vec<f32>>,
    returns_to_go: Vec<f32>,
    timesteps: Vec<u32>,
}

impl ContextFile {
    /// Reads and checks the lengths of `path`.
    fn read(path: &std::path::Path) -> anyhow::Result<ContextFile> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).with_context(|| format!("{name}: cannot read"))?;
        let ctx: ContextFile =
            serde_json::from_str(&text).with_context(|| format!("{name}: not a context file"))?;
        let n = ctx.states.len();
        if ctx.returns_to_go.len() != n || ctx.timesteps.len() != n {
            bail!(
                "{name}: states, returns_to_go and timesteps must have the same length ({n}, {}, {})",
                ctx.returns_to_go.len(),
                ctx.timesteps.len()
            );
        }
        if ctx.actions.len() != n && ctx.actions.len() + 1 != n {
            bail!("{name}: actions must have as many entries as states, or one fewer");
        }
        Ok(ctx)
    }

    /// The context for a model of `state_dim` and `act_dim` (`name` is the file, for errors);
    /// the action of the current step, if given, is left out.
    fn for_model(
        &self,
        name: &str,
        state_dim: usize,
        act_dim: usize,
    ) -> anyhow::Result<OwnedContext> {
        let flat = |rows: &[Vec<f32>], dim: usize, what: &str| -> anyhow::Result<Vec<f32>> {
            if let Some((i, r)) = rows.iter().enumerate().find(|(_, r)| r.len() != dim) {
                bail!(
                    "{name}: {what}[{i}] has {} values, the model needs {dim}",
                    r.len()
                );
            }
            Ok(rows.iter().flatten().copied().collect())
        };
        let mut actions = flat(&self.actions, act_dim, "actions")?;
        actions.truncate(self.states.len().saturating_sub(1) * act_dim);
        Ok(OwnedContext {
            states: flat(&self.states, state_dim, "states")?,
            actions,
            returns_to_go: self.returns_to_go.clone(),
            timesteps: self.timesteps.clone(),
        })
    }
}

/// Runs `tinydt predict`.
pub fn run(args: &PredictArgs) -> anyhow::Result<()> {
    let name = args.context.display().to_string();
    let ctx = ContextFile::read(&args.context)?;
    let spec = PolicySpec::parse(&args.model.display().to_string(), "trot", 0.0, false)?;
    let action = match spec {
        PolicySpec::Blob { path, .. } => {
            let bytes = read_blob(&path)?;
            let model = parse_blob(&path, &bytes)?;
            let c = *model.config();
            let rc = ctx.for_model(&name, c.state_dim, c.act_dim)?;
            let mut scratch = vec![0.0; model.scratch_len()];
            let mut out = vec![0.0; c.act_dim];
            let kernel = if args.portable {
                dt_runtime::Kernel::portable()
            } else {
                dt_runtime::Kernel::best()
            };
            model
                .infer_with(kernel, &rc.view(), &mut scratch, &mut out)
                .map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
            out
        }
        PolicySpec::Checkpoint { path } => {
            let ck = read_checkpoint(&path)?;
            let rc = ctx.for_model(&name, ck.config.state_dim, ck.config.act_dim)?;
            let model = ck
                .model()
                .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
            model
                .act(&ck.normalization, &rc.view())
                .map_err(|e| anyhow::anyhow!("{name}: {e}"))?
        }
        _ => {
            bail!("--model must be a .safetensors checkpoint or a .tdt blob")
        }
    };
    if args.json {
        println!("{}", json!({ "action": action }));
    } else {
        let parts: Vec<String> = action.iter().map(|a| format!("{a:.6}")).collect();
        println!("action: [{}]", parts.join(", "));
    }
    Ok(())
}
