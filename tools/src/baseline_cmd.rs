//! `dlepvt baseline`: the initial WLS of every epoch of each scenario, written as `.pos`, CSV,
//! NMEA and timed GeoJSON / KML tracks (the writers of `dlepvt solve`), and a table of
//! availability and errors.

use crate::trajectory::{geojson, kml, Track};
use anyhow::Context;
use clap::Args;
use host_gnss::initial_fix_run::{run_initial_fix, summarize, InitialFixOptions, RunSummary};
use host_gnss::output::{csv_text, pos_text};
use host_gnss::scenario::load_scenario;
use host_gnss::solve_output::initial_fix_nmea_text;
use indicatif::{ProgressBar, ProgressStyle};
use shared_model::fix::initial::Mode;
use shared_model::fix::solver::{Robust, SolverConfig};
use std::path::PathBuf;

/// Arguments of `dlepvt baseline`.
#[derive(Args)]
pub struct BaselineArgs {
    /// Scenario manifests (TOML). SD mode when a manifest has a [base], UD otherwise.
    #[arg(required = true)]
    manifests: Vec<PathBuf>,
    /// Undifferenced mode even for scenarios with a base station.
    #[arg(long)]
    ud: bool,
    /// Plain WLS (the paper's initial WLS) instead of the Huber-robust WLS.
    #[arg(long)]
    plain: bool,
    /// Huber threshold in robust standard deviations.
    #[arg(long, default_value_t = 2.0)]
    huber_k: f64,
    /// Elevation mask (degrees).
    #[arg(long, default_value_t = 15.0)]
    elevation_mask: f64,
    /// Output folder for <scenario>.pos, .csv, .nmea, .geojson and .kml.
    #[arg(long, default_value = "out/baseline")]
    out: PathBuf,
}

impl BaselineArgs {
    /// The solver and run options these arguments select.
    pub fn options(&self) -> InitialFixOptions {
        let robust = if self.plain { Robust::Plain } else { Robust::Huber { k: self.huber_k } };
        InitialFixOptions {
            force_ud: self.ud,
            solver: SolverConfig { robust, elevation_mask: self.elevation_mask.to_radians(), ..SolverConfig::default() },
            ..InitialFixOptions::default()
        }
    }
}

fn fmt_stat(v: Option<f64>) -> String {
    v.map_or_else(|| "-".into(), |x| format!("{x:.2}"))
}

/// Prints the summary table.
pub fn print_table(rows: &[RunSummary]) {
    println!(
        "{:<36} {:<16} {:>4} {:>7} {:>7} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8}",
        "scenario", "category", "mode", "epochs", "avail%", "3D p50", "3D p95", "3D score", "H p50", "H p95", "H score"
    );
    for r in rows {
        let mode = match r.mode {
            Mode::SingleDifferenced => "SD",
            Mode::Undifferenced => "UD",
        };
        println!(
            "{:<36} {:<16} {:>4} {:>7} {:>7.1} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8}",
            r.name,
            r.category.to_string(),
            mode,
            r.epochs,
            100.0 * r.availability(),
            fmt_stat(r.d3.map(|s| s.p50)),
            fmt_stat(r.d3.map(|s| s.p95)),
            fmt_stat(r.d3.map(|s| s.score)),
            fmt_stat(r.horizontal.map(|s| s.p50)),
            fmt_stat(r.horizontal.map(|s| s.p95)),
            fmt_stat(r.horizontal.map(|s| s.score)),
        );
    }
}

/// Runs the subcommand.
pub fn run(args: &BaselineArgs) -> anyhow::Result<()> {
    let opts = args.options();
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    let mut rows = Vec::new();
    for path in &args.manifests {
        let scenario = load_scenario(path)?;
        let bar = ProgressBar::new(scenario.rover.epochs.len() as u64);
        bar.set_style(ProgressStyle::with_template("{msg:30} [{bar:40}] {pos}/{len} epochs {per_sec}").unwrap_or_else(|_| ProgressStyle::default_bar()));
        bar.set_message(scenario.manifest.name.clone());
        let run = run_initial_fix(&scenario, &opts, &mut || bar.inc(1));
        bar.finish_and_clear();
        let name = &scenario.manifest.name;
        let pos_path = args.out.join(format!("{name}.pos"));
        let csv_path = args.out.join(format!("{name}.csv"));
        std::fs::write(&pos_path, pos_text(&run, name, args.elevation_mask)).with_context(|| format!("cannot write {}", pos_path.display()))?;
        std::fs::write(&csv_path, csv_text(&run)).with_context(|| format!("cannot write {}", csv_path.display()))?;
        let track =
            Track { name: format!("initial WLS {name}"), points: run.epochs.iter().filter_map(|e| Some((e.tag, e.result.as_ref().ok()?.pvt.pos))).collect() };
        for (extension, text) in
            [("nmea", initial_fix_nmea_text(&run)), ("geojson", geojson(std::slice::from_ref(&track))), ("kml", kml(name, std::slice::from_ref(&track)))]
        {
            let path = args.out.join(format!("{name}.{extension}"));
            std::fs::write(&path, text).with_context(|| format!("cannot write {}", path.display()))?;
        }
        if run.rover_clock_jumps + run.base_clock_jumps > 0 {
            eprintln!("{name}: repaired {} rover and {} base receiver-clock jumps", run.rover_clock_jumps, run.base_clock_jumps);
        }
        rows.push(summarize(&scenario, &run));
    }
    print_table(&rows);
    println!("solutions written to {}", args.out.display());
    Ok(())
}
