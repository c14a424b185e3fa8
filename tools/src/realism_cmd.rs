//! `dlepvt realism`: simulated against real drives, side by side (table + SVG figure).

use anyhow::Context;
use clap::Args;
use host_gnss::initial_fix_run::{run_initial_fix, InitialFixOptions};
use host_gnss::realism::{realism, twin_checks, Realism, ELEVATION_BINS, NLOS_LIKE_M};
use host_gnss::scenario::load_scenario;
use plotters::prelude::*;
use std::path::PathBuf;

/// Arguments of `dlepvt realism`.
#[derive(Args)]
pub struct RealismArgs {
    /// Scenario manifests (real and simulated); all are run in UD mode.
    #[arg(required = true)]
    manifests: Vec<PathBuf>,
    /// SVG figure: median C/N0 against elevation and the CDF of |code residual|.
    #[arg(long, default_value = "docs/figures/sim_realism.svg")]
    figure: PathBuf,
    /// `REAL=PREFIX`: compare the real scenario named REAL with the median of the given
    /// scenarios whose names start with PREFIX (its simulated twins), statistic by statistic
    /// with stated tolerances (repeatable).
    #[arg(long)]
    twin: Vec<String>,
}

fn print_twin_table(rows: &[Realism], twins: &[String]) -> anyhow::Result<()> {
    println!("\n| real set | twins | statistic | real | twins (median) | tolerance | within |");
    println!("|---|---|---|---:|---:|---|---|");
    for spec in twins {
        let Some((real_name, prefix)) = spec.split_once('=') else { anyhow::bail!("--twin takes REAL=PREFIX, not '{spec}'") };
        let real = rows.iter().find(|r| r.name == real_name).with_context(|| format!("--twin {spec}: no scenario named {real_name} was given"))?;
        let sims: Vec<&Realism> = rows.iter().filter(|r| r.name.starts_with(prefix) && r.name != real_name).collect();
        let checks = twin_checks(real, &sims).with_context(|| format!("--twin {spec}: no scenario name starts with {prefix}"))?;
        for c in checks {
            let real_value = if c.statistic.starts_with("C/N0") { "-".to_string() } else { format!("{:.3}", c.real) };
            println!(
                "| {real_name} | {prefix}* ({}) | {} | {real_value} | {:.3} | {} | {} |",
                sims.len(),
                c.statistic,
                c.twins,
                c.tolerance,
                if c.within { "yes" } else { "no" }
            );
        }
    }
    Ok(())
}

fn fmt(v: Option<f64>) -> String {
    v.map_or_else(|| "-".into(), |x| format!("{x:.1}"))
}

fn print_table(rows: &[Realism]) {
    print!("| scenario | sats/epoch |");
    for b in 0..ELEVATION_BINS {
        print!(" C/N0 {}-{}° |", 10 * b, 10 * b + 10);
    }
    println!(" NLOS-like (|res| > {NLOS_LIKE_M} m) | res p5 | res p50 | res p95 | UD 3D score | UD H score |");
    println!("|---|---:|{}---:|---:|---:|---:|---:|---:|", "---:|".repeat(ELEVATION_BINS));
    for r in rows {
        print!("| {} | {:.1} |", r.name, r.sats_per_epoch);
        for c in r.cn0_by_elevation {
            print!(" {} |", fmt(c));
        }
        let [p5, p50, p95] = r.residual_percentiles;
        println!(
            " {:.1} % | {p5:.2} | {p50:.2} | {p95:.2} | {} | {} |",
            100.0 * r.nlos_like_share,
            r.d3.map_or("-".into(), |s| format!("{:.2}", s.score)),
            r.horizontal.map_or("-".into(), |s| format!("{:.2}", s.score))
        );
    }
}

fn plot(rows: &[Realism], path: &PathBuf) -> anyhow::Result<()> {
    crate::figures::embedded_font();
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let root = SVGBackend::new(path, (1100, 450)).into_drawing_area();
    root.fill(&WHITE)?;
    let (left, right) = root.split_horizontally(550);
    let mut a = ChartBuilder::on(&left)
        .caption("median C/N0 against elevation", ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(45)
        .build_cartesian_2d(0f64..90f64, 15f64..55f64)?;
    a.configure_mesh().x_desc("elevation (deg)").y_desc("C/N0 (dB-Hz)").draw()?;
    let mut b = ChartBuilder::on(&right)
        .caption("CDF of |code residual| (UD initial fix)", ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(45)
        .build_cartesian_2d(0f64..100f64, 0f64..1f64)?;
    b.configure_mesh().x_desc("|residual| (m)").y_desc("share").draw()?;
    for (k, r) in rows.iter().enumerate() {
        let color = Palette99::pick(k).to_rgba();
        let curve: Vec<(f64, f64)> = r.cn0_by_elevation.iter().enumerate().filter_map(|(i, c)| c.map(|c| (10.0 * i as f64 + 5.0, c))).collect();
        a.draw_series(LineSeries::new(curve, color.stroke_width(2)))?
            .label(r.name.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
        let n = r.abs_residuals.len().max(1) as f64;
        let step = (r.abs_residuals.len() / 400).max(1);
        let cdf: Vec<(f64, f64)> = r.abs_residuals.iter().enumerate().step_by(step).map(|(i, v)| (v.min(100.0), (i + 1) as f64 / n)).collect();
        b.draw_series(LineSeries::new(cdf, color.stroke_width(2)))?;
    }
    a.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).position(SeriesLabelPosition::LowerRight).draw()?;
    root.present()?;
    Ok(())
}

/// Runs the subcommand.
pub fn run(args: &RealismArgs) -> anyhow::Result<()> {
    let opts = InitialFixOptions { force_ud: true, ..InitialFixOptions::default() };
    let mut rows = Vec::new();
    for m in &args.manifests {
        let scenario = load_scenario(m)?;
        let run = run_initial_fix(&scenario, &opts, &mut || {});
        rows.push(realism(&scenario, &run));
    }
    print_table(&rows);
    if !args.twin.is_empty() {
        print_twin_table(&rows, &args.twin)?;
    }
    plot(&rows, &args.figure)?;
    println!("figure written to {}", args.figure.display());
    Ok(())
}
