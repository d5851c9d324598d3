//! `tinydt pipeline`: the paper's whole study in one command ([`dt_study::pipeline`]), each
//! stage skipped when its output already exists for the same configuration.

use std::path::PathBuf;

use anyhow::{bail, Context};
use clap::Args;
use dt_study::pipeline::{Request, Robot, Stage};
use dt_study::PipelineConfig;

/// Run the whole study: demonstrations, training, compression, evaluation, report.
#[derive(Debug, Args)]
pub struct PipelineArgs {
    /// `quick` (a few minutes on 2 cores) or `paper` (the paper's scale).
    #[arg(long)]
    pub preset: Option<String>,
    /// Run directory [default: runs/PRESET].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Run seed (demonstrations, training, evaluation seeds derive from it).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Worker threads for simulation (0: every core). Results do not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
    /// A TOML file setting any option of the run (see `config.toml` in a run directory for
    /// every key); flags win over it.
    #[arg(long, value_name = "FILE.toml")]
    pub config: Option<PathBuf>,
    /// Redo every stage, even those whose outputs are up to date.
    #[arg(long)]
    pub force: bool,
    /// Training draws: the first is the run itself; each further one trains the decision
    /// transformer, BC and the board's model again with another seed on the same
    /// demonstrations, makes fp32, Q4 and tiny from it and evaluates them on the same episodes
    /// (in `draws/dN/`); the report gives every policy's mean and 95% interval across draws.
    #[arg(long, value_name = "N")]
    pub seeds: Option<usize>,
    /// Stop after this stage (gaits, collect, train, compress, evaluate, conditioning,
    /// report). With --shard (collect or evaluate only): run just that shard of that stage;
    /// the stages before it must be done, and a later plain `pipeline` picks the shards up.
    #[arg(long, value_name = "STAGE", value_parser = [
        "gaits", "collect", "train", "compress", "evaluate", "conditioning", "report"])]
    pub stage: Option<String>,
    #[command(flatten)]
    pub shard: crate::shard::ShardArgs,
    /// Print the report's JSON at the end instead of the summary.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub robot: crate::robot_args::RobotArgs,
}

/// The configuration `args` describe: the preset, then the file, then the flags.
pub fn resolve(args: &PipelineArgs) -> anyhow::Result<PipelineConfig> {
    let file: Option<toml::Table> = match &args.config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("{}: cannot read", path.display()))?;
            Some(
                text.parse::<toml::Table>()
                    .map_err(|e| anyhow::anyhow!("{}: not TOML: {e}", path.display()))?,
            )
        }
        None => None,
    };
    let preset = args
        .preset
        .clone()
        .or_else(|| {
            file.as_ref()
                .and_then(|t| t.get("preset"))
                .and_then(|v| v.as_str().map(String::from))
        })
        .unwrap_or_else(|| "quick".into());
    let mut cfg = PipelineConfig::preset(&preset)?;
    if let (Some(table), Some(path)) = (file, &args.config) {
        let mut base = toml::Table::try_from(&cfg)?;
        for (k, v) in table {
            base.insert(k, v);
        }
        cfg = base
            .try_into()
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        cfg.preset = preset;
    }
    if let Some(n) = args.seeds {
        cfg.seeds = n;
    }
    if let Some(s) = args.seed {
        cfg.seed = s;
    }
    if let Some(t) = args.threads {
        cfg.threads = t;
    }
    cfg.validate()?;
    Ok(cfg)
}

/// Runs `tinydt pipeline`: the stages, then the summary (or the report's JSON).
pub fn run(args: &PipelineArgs) -> anyhow::Result<()> {
    let last = args.stage.as_deref().and_then(Stage::named);
    let shard = args.shard.resolve()?;
    if shard.is_some() && !matches!(last, Some(Stage::Collect | Stage::Evaluate)) {
        bail!("--shard runs one shard of one stage: add --stage collect or --stage evaluate");
    }
    let cfg = resolve(args)?;
    let dir = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(&cfg.preset));
    let (model, env) = args.robot.load()?;
    let tinydt = match dt_study::board::unavailable() {
        None => Some(std::env::current_exe().context("cannot find the tinydt binary")?),
        Some(_) => None,
    };
    let request = Request {
        robot: Robot {
            model,
            env,
            urdf: args.robot.urdf_text()?,
        },
        cfg,
        dir: dir.clone(),
        force: args.force,
        last,
        shard,
        tinydt,
    };
    let Some(report) = dt_study::pipeline::run(&request, &crate::progress::Bars)? else {
        return Ok(());
    };
    if args.json {
        println!("{}", dt_study::records::to_json_line(&report)?);
    } else {
        println!("{}", dt_study::report::summary(&report));
        println!("report: {}", dir.join("report.md").display());
    }
    Ok(())
}
