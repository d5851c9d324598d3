//! `tinydt render EPISODE.mcap --out FILE.svg`: a side-view filmstrip of an episode,
//! stick-figure frames drawn from the file's own poses (the paper's Fig. 1).

use std::path::{Path, PathBuf};

use anyhow::bail;
use clap::Args;
use dt_study::filmstrip::filmstrip;

/// Draw the filmstrip of an episode file.
#[derive(Debug, Args)]
pub struct RenderArgs {
    /// Episode files (MCAP from `tinydt collect` or the pipeline's `eval/`), one row each.
    #[arg(required = true, value_name = "EPISODE.mcap")]
    pub episodes: Vec<PathBuf>,
    /// The SVG to write.
    #[arg(long, value_name = "FILE.svg")]
    pub out: PathBuf,
    /// Frames per row.
    #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(u64).range(1..=64))]
    pub frames: u64,
    /// Time of the first frame (s).
    #[arg(long, default_value_t = 2.0)]
    pub start: f64,
    /// Time between frames (s).
    #[arg(long, default_value_t = 0.1)]
    pub every: f64,
}

/// Runs `tinydt render`.
pub fn run(args: &RenderArgs) -> anyhow::Result<()> {
    if !(args.every.is_finite() && args.every > 0.0 && args.start.is_finite() && args.start >= 0.0)
    {
        bail!("--start must be ≥ 0 and --every > 0 seconds");
    }
    let rows: Vec<(String, PathBuf)> = args
        .episodes
        .iter()
        .map(|p| {
            let label = Path::new(p)
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            (label, p.clone())
        })
        .collect();
    let svg = filmstrip(&rows, args.frames as usize, args.start, args.every)?;
    dt_study::records::write_atomic(&args.out, svg.as_bytes())?;
    println!("wrote {}", args.out.display());
    Ok(())
}
