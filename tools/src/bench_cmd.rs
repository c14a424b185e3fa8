//! `dlepvt bench`: speed measurements for docs/RESULTS.md.

use clap::Args;
use host_trainer::baseline_run::{run_baseline, BaselineOptions};
use host_trainer::scenario::load_scenario;
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `dlepvt bench`.
#[derive(Args)]
pub struct BenchArgs {
    /// Scenario manifests to time ingest + baseline on.
    #[arg(required = true)]
    manifests: Vec<PathBuf>,
    /// Repetitions (the best is reported).
    #[arg(long, default_value_t = 3)]
    repeat: usize,
}

/// Runs the subcommand: epochs per second of ingest (reading every file of the manifest)
/// and of the baseline, single-threaded.
pub fn run(args: &BenchArgs) -> anyhow::Result<()> {
    println!("| scenario | epochs | ingest (s) | baseline (s) | ingest + baseline (epochs/s) |");
    println!("|---|---:|---:|---:|---:|");
    for path in &args.manifests {
        let mut best: Option<(f64, f64, usize)> = None;
        for _ in 0..args.repeat.max(1) {
            let t0 = Instant::now();
            let scenario = load_scenario(path)?;
            let t1 = Instant::now();
            let run = run_baseline(&scenario, &BaselineOptions::default(), &mut || {});
            let t2 = Instant::now();
            let sample = ((t1 - t0).as_secs_f64(), (t2 - t1).as_secs_f64(), run.epochs.len());
            if best.is_none_or(|b| sample.0 + sample.1 < b.0 + b.1) {
                best = Some(sample);
            }
        }
        if let Some((ingest, baseline, epochs)) = best {
            let name = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
            println!("| {name} | {epochs} | {ingest:.3} | {baseline:.3} | {:.0} |", epochs as f64 / (ingest + baseline));
        }
    }
    Ok(())
}
