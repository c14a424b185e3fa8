//! `dlepvt prepare`: datasets and training statistics from scenario manifests.

use anyhow::Context;
use clap::Args;
use host_gnss::dataset::write_dataset;
use host_gnss::initial_fix_run::InitialFixOptions;
use host_gnss::labels::ClockGraphConfig;
use host_gnss::parallel::cores;
use host_gnss::prepare::{prepare, prepare_with_stats, ScenarioSummary, Stats};
use host_gnss::scenario::load_scenario;
use host_gnss::split::read_split;
use indicatif::{ProgressBar, ProgressStyle};
use shared_model::fix::initial::Mode;
use shared_model::learned::tokens::Exclusion;
use std::path::PathBuf;

/// Arguments of `dlepvt prepare`.
#[derive(Args)]
pub struct PrepareArgs {
    /// Scenario manifests (TOML).
    #[arg(required = true)]
    manifests: Vec<PathBuf>,
    /// Train / validation / test split at scenario level (TOML).
    #[arg(long, default_value = "config/split.toml")]
    split: PathBuf,
    /// Undifferenced mode even for scenarios with a base station.
    #[arg(long)]
    ud: bool,
    /// Output folder: <scenario>.dleds per scenario and stats.json.
    #[arg(long, default_value = "out/prepared")]
    out: PathBuf,
    /// The statistics (stats.json) of an earlier preparation: tokenize with its C/N0 template
    /// and keep its statistics instead of fitting them on this call's training split. For
    /// further data to train on beside that preparation (`dlepvt train --data A B`).
    #[arg(long)]
    stats: Option<PathBuf>,
    /// Scenarios processed at a time (default: the machine's cores); the outputs are the same
    /// for any number.
    #[arg(long)]
    threads: Option<usize>,
}

fn print_summary(rows: &[ScenarioSummary]) {
    print!("{:<34} {:>4} {:>6} {:>7} {:>6}", "scenario", "mode", "epochs", "tokens", "incl%");
    for name in Exclusion::NAMES {
        print!(" {:>8}", &name[..name.len().min(8)]);
    }
    println!(" {:>7} {:>7} {:>7} {:>7} {:>7} {:>7}", "labels", "mean", "std", "p5", "p50", "p95");
    for r in rows {
        let c = &r.counts;
        let pct = |n: u64| if c.tokens == 0 { 0.0 } else { 100.0 * n as f64 / c.tokens as f64 };
        let mode = if r.mode == Mode::SingleDifferenced { "SD" } else { "UD" };
        print!("{:<34} {:>4} {:>6} {:>7} {:>6.1}", r.name, mode, r.epochs, c.tokens, pct(c.included));
        for f in c.failed {
            print!(" {:>7.1}%", pct(f));
        }
        match r.labels {
            Some(l) => println!(" {:>7} {:>7.2} {:>7.2} {:>7.2} {:>7.2} {:>7.2}", l.count, l.mean, l.std, l.p5, l.p50, l.p95),
            None => println!(" {:>7}", "-"),
        }
    }
}

/// Runs the subcommand.
pub fn run(args: &PrepareArgs) -> anyhow::Result<()> {
    let split = read_split(&args.split)?;
    let bar = ProgressBar::new((args.manifests.len() * 3) as u64);
    bar.set_style(ProgressStyle::with_template("[{bar:40}] {pos}/{len} {msg}").unwrap_or_else(|_| ProgressStyle::default_bar()));
    let mut scenarios = Vec::new();
    for m in &args.manifests {
        bar.set_message(format!("reading {}", m.display()));
        scenarios.push(load_scenario(m)?);
        bar.inc(1);
    }
    let initial = InitialFixOptions { force_ud: args.ud, ..InitialFixOptions::default() };
    let clock = ClockGraphConfig::default();
    let progress = |msg: &str| {
        bar.set_message(msg.to_string());
        bar.inc(1);
    };
    let threads = args.threads.unwrap_or_else(cores);
    let (datasets, stats, summaries) = match &args.stats {
        Some(path) => {
            let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
            let stats: Stats = serde_json::from_str(&text).with_context(|| format!("{}", path.display()))?;
            let (datasets, summaries) = prepare_with_stats(&scenarios, &stats, &initial, &clock, threads, &progress);
            (datasets, stats, summaries)
        }
        None => prepare(&scenarios, &split, &initial, &clock, threads, &progress),
    };
    bar.finish_and_clear();
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    for d in &datasets {
        write_dataset(&args.out.join(format!("{}.dleds", d.scenario)), d)?;
    }
    let stats_path = args.out.join("stats.json");
    std::fs::write(&stats_path, serde_json::to_string_pretty(&stats)?).with_context(|| format!("cannot write {}", stats_path.display()))?;
    print_summary(&summaries);
    match &args.stats {
        Some(path) => println!("statistics kept from {}", path.display()),
        None => println!("training statistics from {} included tokens of {:?}", stats.train_tokens, stats.train_scenarios),
    }
    println!("datasets and stats.json written to {}", args.out.display());
    Ok(())
}
