//! `dlepvt bench`: speed measurements for docs/RESULTS.md.

use clap::Args;
use host_trainer::baseline_run::{run_baseline, BaselineOptions};
use host_trainer::scenario::load_scenario;
use shared_model::tokens::{Cn0Template, Tokenizer, TEMPLATE_BINS};
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `dlepvt bench`.
#[derive(Args)]
pub struct BenchArgs {
    /// Scenario manifests to time.
    #[arg(required = true)]
    manifests: Vec<PathBuf>,
    /// Repetitions (the best is reported).
    #[arg(long, default_value_t = 3)]
    repeat: usize,
}

#[derive(Clone, Copy)]
struct Sample {
    ingest: f64,
    baseline: f64,
    tokenize: f64,
    epochs: usize,
    tokens: u64,
}

/// Runs the subcommand on one thread: ingest (reading every file of the manifest), baseline
/// and feature extraction (tokens from the baseline fixes), best of `repeat`.
pub fn run(args: &BenchArgs) -> anyhow::Result<()> {
    let template = Cn0Template { cn0: [40.0; TEMPLATE_BINS] };
    println!("| scenario | epochs | ingest (s) | baseline (s) | ingest + baseline (epochs/s) | tokens | feature extraction (tokens/s) |");
    println!("|---|---:|---:|---:|---:|---:|---:|");
    for path in &args.manifests {
        let mut best: Option<Sample> = None;
        for _ in 0..args.repeat.max(1) {
            let t0 = Instant::now();
            let scenario = load_scenario(path)?;
            let t1 = Instant::now();
            let run = run_baseline(&scenario, &BaselineOptions::default(), &mut || {});
            let t2 = Instant::now();
            let mut tokenizer = Tokenizer::new();
            for e in &run.epochs {
                match &e.result {
                    Ok(fix) => drop(std::hint::black_box(tokenizer.tokens(fix, &template))),
                    Err(_) => tokenizer.reset(),
                }
            }
            let t3 = Instant::now();
            let s = Sample {
                ingest: (t1 - t0).as_secs_f64(),
                baseline: (t2 - t1).as_secs_f64(),
                tokenize: (t3 - t2).as_secs_f64(),
                epochs: run.epochs.len(),
                tokens: tokenizer.counts().tokens,
            };
            let better = |b: &Sample| s.ingest + s.baseline + s.tokenize < b.ingest + b.baseline + b.tokenize;
            if best.as_ref().is_none_or(better) {
                best = Some(s);
            }
        }
        if let Some(s) = best {
            let name = path.file_stem().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            println!(
                "| {name} | {} | {:.3} | {:.3} | {:.0} | {} | {:.0} |",
                s.epochs,
                s.ingest,
                s.baseline,
                s.epochs as f64 / (s.ingest + s.baseline),
                s.tokens,
                s.tokens as f64 / s.tokenize
            );
        }
    }
    Ok(())
}
