//! `dlepvt`: the DLE-PVT command line.

mod analysis_figures;
mod analyze_cmd;
mod audit_cmd;
mod baseline_cmd;
mod bench_cmd;
mod curves_cmd;
mod decoder_bench;
mod eval_cmd;
mod eval_outputs;
mod export_cmd;
mod figures;
mod orbit_check_cmd;
mod prepare_cmd;
mod prepared;
mod realism_cmd;
mod released;
mod replay_cmd;
mod report_cmd;
mod simulate_cmd;
mod solve_cmd;
mod train_cmd;
mod trajectory;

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
    /// Simulated urban scenario (RINEX rover + base, truth, manifest) from a preset and a seed.
    Simulate(simulate_cmd::SimulateArgs),
    /// Simulated against real drives: C/N0 by elevation, NLOS-like residuals, scores (table + SVG).
    Realism(realism_cmd::RealismArgs),
    /// Train the transformer: SPRVO, SSL (JEPA + VICReg) or FNT, with checkpoints and --resume.
    Train(train_cmd::TrainArgs),
    /// Training curves of runs (their curve.csv) as one SVG figure.
    Curves(curves_cmd::CurvesArgs),
    /// Export a trained run as the weights blob of shared-model and the firmware (f32 + int8).
    Export(export_cmd::ExportArgs),
    /// DLE-PVT positions of your own recording (RINEX or u-blox log): .pos, CSV, NMEA, GeoJSON, KML.
    Solve(solve_cmd::SolveArgs),
    /// DLE-PVT against the baseline per scenario category (the paper's Table 5).
    Eval(eval_cmd::EvalArgs),
    /// What the network's outputs follow: correlation of corrections and log σ with each feature.
    Analyze(analyze_cmd::AnalyzeArgs),
    /// The released run of each method (runs/released.toml), as `eval --models` arguments.
    Released(released::ReleasedArgs),
    /// Integer network against f32: per-token differences and score change per category.
    Audit(audit_cmd::AuditArgs),
    /// A scenario's RINEX as the rover UBX and base RTCM 3 byte streams the firmware reads.
    Replay(replay_cmd::ReplayArgs),
    /// docs/REPORT.md: the evaluation tables, PNG figures (error CDFs, error over time) and trajectories (GeoJSON, KML).
    Report(report_cmd::ReportArgs),
    /// Satellite positions against an independent source (libRSF pseudorange3 records).
    OrbitCheck(orbit_check_cmd::OrbitCheckArgs),
}

fn main() -> anyhow::Result<()> {
    // Rust ignores SIGPIPE, so a closed pipe (`dlepvt eval … | head`) would make every print
    // panic; a command-line tool ends quietly instead, as the shell expects.
    #[cfg(unix)]
    // SAFETY: restores the default disposition of one signal before any other thread exists.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    match Cli::parse().command {
        Command::Baseline(args) => baseline_cmd::run(&args),
        Command::Bench(args) => bench_cmd::run(&args),
        Command::OrbitCheck(args) => orbit_check_cmd::run(&args),
        Command::Prepare(args) => prepare_cmd::run(&args),
        Command::Simulate(args) => simulate_cmd::run(&args),
        Command::Realism(args) => realism_cmd::run(&args),
        Command::Train(args) => train_cmd::run(&args),
        Command::Curves(args) => curves_cmd::run(&args),
        Command::Export(args) => export_cmd::run(&args),
        Command::Solve(args) => solve_cmd::run(&args),
        Command::Eval(args) => eval_cmd::run(&args),
        Command::Audit(args) => audit_cmd::run(&args),
        Command::Released(args) => released::run(&args),
        Command::Analyze(args) => analyze_cmd::run(&args),
        Command::Replay(args) => replay_cmd::run(&args),
        Command::Report(args) => report_cmd::run(&args),
    }
}
