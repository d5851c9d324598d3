//! `tinydt`: the command-line tool of the tinydt project.

mod bench;
mod eval;
mod robot_args;

use clap::{Parser, Subcommand};

/// Tiny decision transformers for the Petoi Bittle quadruped: simulate, evaluate, benchmark.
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
    /// Measure speed (physics steps per second, ...).
    #[command(subcommand)]
    Bench(bench::BenchCommand),
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Eval(args) => eval::run(&args),
        Command::Bench(cmd) => bench::run(&cmd),
    };
    if let Err(err) = result {
        eprintln!("error: {err:#}");
        std::process::exit(1);
    }
}
