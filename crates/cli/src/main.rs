//! `tinydt`: the command-line tool of the tinydt project.

mod bench;
mod bench_runtime;
mod bench_train;
mod blob_cmds;
mod cli_reference;
mod collect;
mod conditioning;
mod drive;
mod emulate;
mod eval;
mod gaits;
mod live;
mod model_policy;
mod origin_guard;
mod pipeline;
mod predict;
mod progress;
mod render;
mod robot_args;
mod shard;
mod train;

use clap::{Parser, Subcommand};

/// mimalloc keeps freed tensor buffers for reuse; with the system allocator every large
/// tensor of a training step was a fresh mmap, page-faulted and zeroed by the kernel.
#[cfg(not(test))]
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// mimalloc's `mi_option_purge_delay` (its position in `mi_option_t`, the same in mimalloc 2
/// and 3; a test checks it still reads one of the option's defaults).
const MI_OPTION_PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;

/// Never give freed pages back to the OS (mimalloc 3's default purges them 1 s after they fall
/// empty). A training step frees and reallocates hundreds of megabytes of tensors; purged, those
/// pages came back page-faulted and zeroed, about 1,100 faults a paper-size step and a few per
/// cent of its CPU time in the kernel (BENCHMARKS.md). The process keeps its high-water mark
/// instead (the paper pipeline's is under 700 MB).
const PURGE_DELAY_MS: std::os::raw::c_long = -1;

/// Sets [`PURGE_DELAY_MS`], before any thread or allocation that matters exists.
#[allow(unsafe_code)]
fn keep_freed_pages() {
    // SAFETY: `mi_option_set` stores one value in mimalloc's option table; it takes no
    // pointers and is safe to call at any time (mimalloc reads options atomically).
    unsafe { libmimalloc_sys::mi_option_set(MI_OPTION_PURGE_DELAY, PURGE_DELAY_MS) }
}

/// Tiny decision transformers for the Petoi Bittle quadruped: simulate, evaluate, compress,
/// run on the no_std runtime, benchmark.
#[derive(Debug, Parser)]
#[command(name = "tinydt", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Evaluate a policy on randomised episodes and print reward, length, speed and falls.
    Eval(eval::EvalArgs),
    /// Measure speed (physics steps per second, runtime µs per action, ...).
    #[command(subcommand)]
    Bench(bench::BenchCommand),
    /// Score the six candidate gaits on randomised episodes and keep the best two.
    Gaits(gaits::GaitsArgs),
    /// Run the experts in randomised environments and write demonstrations as MCAP.
    Collect(collect::CollectArgs),
    /// Quantize a checkpoint into a .tdt blob for dt-runtime and print its size.
    Compress(blob_cmds::CompressArgs),
    /// Describe a .tdt blob (config, tensors, sizes) or an .mcap episode (topics, counts,
    /// duration, return, gait).
    Inspect(blob_cmds::InspectArgs),
    /// Run the whole study: gaits, demonstrations, training, compression, evaluation, report.
    Pipeline(pipeline::PipelineArgs),
    /// Draw a side-view filmstrip of episode files as SVG.
    Render(render::RenderArgs),
    /// Train a decision transformer (or the BC baseline) on demonstrations.
    Train(train::TrainArgs),
    /// Print the action a model (.safetensors or .tdt) takes for a context file.
    Predict(predict::PredictArgs),
    /// Drive a real Bittle (OpenCat firmware) over its serial port with a policy, logged as
    /// MCAP like a simulated episode.
    Drive(drive::DriveArgs),
    /// Emulate a Bittle's firmware over the simulator behind a pseudo-terminal, for `drive`
    /// without a robot.
    Emulate(emulate::EmulateArgs),
    /// Print every command's help as Markdown (docs/cli.md).
    #[command(hide = true)]
    CliReference,
}

/// candle 0.11 runs large elementwise operations on a process-wide pool of spinning threads
/// sized from `CANDLE_NUM_THREADS` (else the number of cores) and has no API to size or turn it
/// off. tinydt parallelises explicitly (training shards, evaluation workers); that pool
/// competing with the shards made a training step twice as slow (BENCHMARKS.md). So unless the
/// caller chose a value, the binary starts itself again with `CANDLE_NUM_THREADS=1` in its own
/// environment, before any thread exists (nothing else reads that variable; this process never
/// changes its environment).
fn without_candles_pool() {
    const VAR: &str = "CANDLE_NUM_THREADS";
    if std::env::var_os(VAR).is_some() {
        return;
    }
    #[cfg(unix)]
    {
        use std::os::unix::process::CommandExt;
        if let Ok(exe) = std::env::current_exe() {
            let err = std::process::Command::new(exe)
                .args(std::env::args_os().skip(1))
                .env(VAR, "1")
                .exec();
            eprintln!("note: could not restart without candle's thread pool ({err}); training may be slower");
        }
    }
}

fn main() {
    without_candles_pool();
    keep_freed_pages();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Eval(args) => eval::run(&args),
        Command::Bench(cmd) => bench::run(&cmd),
        Command::Collect(args) => collect::run(&args),
        Command::Gaits(args) => gaits::run(&args),
        Command::Compress(args) => blob_cmds::compress(&args),
        Command::Inspect(args) => blob_cmds::inspect(&args),
        Command::Predict(args) => predict::run(&args),
        Command::Drive(args) => drive::run(&args),
        Command::Emulate(args) => emulate::run(&args),
        Command::Train(args) => train::run(&args),
        Command::Pipeline(args) => pipeline::run(&args),
        Command::Render(args) => render::run(&args),
        Command::CliReference => {
            use clap::CommandFactory;
            print!("{}", cli_reference::markdown(Cli::command()));
            Ok(())
        }
    };
    if let Err(err) = result {
        eprintln!("error: {}", error_line(&err));
        std::process::exit(1);
    }
}

/// Parses a count of at least `MIN` for clap. Its own range check names `u64::MAX` as the top
/// of an open range ("0 is not in 1..18446744073709551615").
pub(crate) fn at_least<const MIN: u64>(s: &str) -> Result<u64, String> {
    let n: u64 = s
        .parse()
        .map_err(|_| format!("`{s}` is not a whole number"))?;
    if n < MIN {
        return Err(format!("{n} is too few: it must be at least {MIN}"));
    }
    Ok(n)
}

/// The one line an error prints: its context and causes joined by `: `, each cause once
/// ([`dt_study::error_line`]).
fn error_line(err: &anyhow::Error) -> String {
    dt_study::error_line(err.as_ref())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An error whose message already holds its source, as the crates' `{path}: {source}` do.
    #[derive(Debug)]
    struct WithSource {
        source: std::io::Error,
        /// Text after the source's.
        hint: &'static str,
    }

    impl std::fmt::Display for WithSource {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            write!(f, "demos/a.mcap: {}{}", self.source, self.hint)
        }
    }

    impl std::error::Error for WithSource {
        fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
            Some(&self.source)
        }
    }

    #[test]
    fn counts_below_their_least_are_refused_by_name() {
        assert_eq!(at_least::<1>("3"), Ok(3));
        assert_eq!(at_least::<7>("7"), Ok(7));
        assert_eq!(
            at_least::<1>("0"),
            Err("0 is too few: it must be at least 1".into())
        );
        assert_eq!(
            at_least::<1>("-2"),
            Err("`-2` is not a whole number".into())
        );
        assert_eq!(
            at_least::<1>("nan"),
            Err("`nan` is not a whole number".into())
        );
    }

    #[test]
    fn an_error_line_names_each_cause_once() {
        let io = || std::io::Error::new(std::io::ErrorKind::NotFound, "no such file");
        let with = |hint| WithSource { source: io(), hint };
        let err = anyhow::Error::new(with("")).context("reading demonstrations");
        assert_eq!(
            error_line(&err),
            "reading demonstrations: demos/a.mcap: no such file"
        );
        // Held in the middle of the line, it is not repeated either.
        let err = anyhow::Error::new(with(" (make them first)")).context("x");
        assert_eq!(
            error_line(&err),
            "x: demos/a.mcap: no such file (make them first)"
        );
        // A cause not yet in the line is still printed.
        let err = anyhow::Error::new(io()).context("collecting into out");
        assert_eq!(error_line(&err), "collecting into out: no such file");
        assert_eq!(error_line(&anyhow::anyhow!("plain")), "plain");
    }

    /// The option number is mimalloc's purge delay: before anything sets it, it reads that
    /// option's default, 1000 ms in mimalloc 3 (10 ms in mimalloc 2), unless the environment
    /// overrides it.
    #[test]
    #[allow(unsafe_code)]
    fn the_purge_delay_option_is_mimallocs() {
        if std::env::var_os("MIMALLOC_PURGE_DELAY").is_some() {
            return;
        }
        // SAFETY: reads one option value.
        let delay = unsafe { libmimalloc_sys::mi_option_get(MI_OPTION_PURGE_DELAY) };
        assert!(matches!(delay, 10 | 1000), "option 15 reads {delay}");
    }
}
