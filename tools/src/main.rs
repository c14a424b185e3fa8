//! `dlepvt`: the DLE-PVT command line.

mod baseline_cmd;
mod bench_cmd;
mod orbit_check_cmd;
mod prepare_cmd;

use clap::{Parser, Subcommand};

/// Deep-learning-enhanced GNSS positioning for u-blox receivers in dense cities.
#[derive(Parser)]
#[command(name = "dlepvt", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Baseline weighted-least-squares PVT of scenarios, with errors against ground truth.
    Baseline(baseline_cmd::BaselineArgs),
    /// Benchmarks (speed), written as a table for docs/RESULTS.md.
    Bench(bench_cmd::BenchArgs),
    /// Tokens, labels and standardization statistics: one dataset file per scenario.
    Prepare(prepare_cmd::PrepareArgs),
    /// Satellite positions against an independent source (libRSF pseudorange3 records).
    OrbitCheck(orbit_check_cmd::OrbitCheckArgs),
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().command {
        Command::Baseline(args) => baseline_cmd::run(&args),
        Command::Bench(args) => bench_cmd::run(&args),
        Command::OrbitCheck(args) => orbit_check_cmd::run(&args),
        Command::Prepare(args) => prepare_cmd::run(&args),
    }
}
