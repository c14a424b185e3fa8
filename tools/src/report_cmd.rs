//! `dlepvt report`: docs/REPORT.md from saved models and data — the evaluation tables of
//! `dlepvt eval` (test split, f32 network), PNG figures (3D error CDF per category and method,
//! 3D error over time per scenario), the trajectories as GeoJSON and KML, and the tables the
//! other commands left in the report's folder (audit, analyses).

use crate::analysis_figures::{attention_figures, correlation_figure, weighted_residual_figure};
use crate::eval_cmd::{evaluate_runs, load_scenarios};
use crate::figures::{empirical_cdf, file_stem, lines_png, Series};
use crate::prepared::RunDir;
use crate::trajectory::{geojson, kml, Track};
use anyhow::Context;
use clap::Args;
use host_gnss::calibration::markdown_uncertainty;
use host_gnss::comparison::{engine_config, markdown_components, markdown_per_scenario, markdown_table, methods, pool, rows, Precision, RunEvaluation};
use host_gnss::dle_run::ScenarioEval;
use host_gnss::evaluation::percentile;
use host_gnss::split::{read_split, SplitName};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Arguments of `dlepvt report`.
#[derive(Args)]
pub struct ReportArgs {
    /// Finished SPRVO / FNT runs with an exported model.dleb (several seeds per method pool);
    /// put another option or `--` between this list and the scenarios.
    #[arg(long, num_args = 1.., required = true)]
    models: Vec<PathBuf>,
    /// Scenario manifests; only their test-split epochs are used.
    #[arg(required = true)]
    scenarios: Vec<PathBuf>,
    /// Scenario-level split (TOML).
    #[arg(long, default_value = "config/split.toml")]
    split: PathBuf,
    /// The report; figures go to `figures/report/` and trajectories to `trajectories/`
    /// beside it.
    #[arg(long, default_value = "docs/REPORT.md")]
    out: PathBuf,
}

/// Tables other commands write into the report's folder, included when present.
const INCLUDED: [(&str, &str); 6] = [
    ("diversity.md", "Data diversity in pretraining and finetuning (the paper's Table 6 for our data; `scripts/diversity_experiment.sh`)"),
    ("diversity-500k.md", "The same with the paper's 500k variant (`WIDE=1 scripts/diversity_experiment.sh`)"),
    ("scaling.md", "Scaling the unlabelled pretraining data (`scripts/scaling_study.sh`)"),
    ("audit.md", "Integer network against f32 (`dlepvt audit`)"),
    ("analysis.md", "What the network's outputs follow (`dlepvt analyze`)"),
    ("attention.md", "Attention per layer (`dlepvt analyze --attention`)"),
];

/// Upper end of an error axis: the largest 99th percentile of the series, at least 1 m.
fn error_axis(series: &[&[f64]]) -> f64 {
    series.iter().filter_map(|s| percentile(s, 99.0)).fold(1.0, f64::max) * 1.05
}

/// The first run of each method on scenario `k`, with the method's name.
fn first_runs(evaluations: &[RunEvaluation], k: usize) -> Vec<(&str, &ScenarioEval)> {
    methods(evaluations).into_iter().filter_map(|m| evaluations.iter().find(|e| e.method == m).and_then(|e| e.scenarios.get(k)).map(|s| (m, s))).collect()
}

/// The CDF figures, one per category; returns their paths relative to the report.
fn cdf_figures(evaluations: &[RunEvaluation], folder: &Path) -> anyhow::Result<Vec<String>> {
    let pooled = pool(evaluations);
    let mut written = Vec::new();
    let d3 = |errors: &[host_gnss::initial_fix_run::PositionError]| errors.iter().map(|e| e.d3).collect::<Vec<f64>>();
    for (category, baseline) in &pooled.reference_fit {
        let mut owned: Vec<(String, Vec<f64>)> = vec![("baseline".into(), d3(baseline))];
        owned.extend(
            pooled
                .methods
                .iter()
                .filter(|((c, _), _)| c == category)
                .map(|((_, m), (errors, runs, _))| (format!("{m} ({runs} run{})", if *runs == 1 { "" } else { "s" }), d3(errors))),
        );
        let data: Vec<(String, &[f64])> = owned.iter().map(|(label, e)| (label.clone(), &e[..])).collect();
        let x_max = error_axis(&data.iter().map(|(_, e)| *e).collect::<Vec<_>>());
        let series: Vec<Series> = data.iter().map(|(label, e)| Series { label: label.clone(), points: empirical_cdf(e) }).collect();
        let name = format!("figures/report/cdf_{}.png", category.manifest_name());
        lines_png(
            &folder.join(&name),
            &format!("3D error CDF, {} (test split)", category.manifest_name()),
            "3D error (m)",
            "share of epochs",
            (0.0, x_max),
            (0.0, 1.0),
            &series,
        )?;
        written.push(name);
    }
    Ok(written)
}

/// The error-over-time figure and the trajectories of scenario `k`; returns the figure's
/// path relative to the report.
fn scenario_outputs(evaluations: &[RunEvaluation], k: usize, folder: &Path) -> anyhow::Result<Option<String>> {
    let runs = first_runs(evaluations, k);
    let Some((_, first)) = runs.first() else { return Ok(None) };
    let Some(start) = first.epochs.first().map(|e| e.tag) else { return Ok(None) };
    let seconds = |e: &host_gnss::dle_run::DleEpoch| e.tag.diff(start);
    let mut series = vec![Series { label: "baseline".into(), points: first.epochs.iter().filter_map(|e| Some((seconds(e), e.reference_fit?.d3))).collect() }];
    series.extend(runs.iter().map(|(m, s)| Series { label: (*m).into(), points: s.epochs.iter().filter_map(|e| Some((seconds(e), e.dle?.d3))).collect() }));
    let errors: Vec<Vec<f64>> = series.iter().map(|s| s.points.iter().map(|p| p.1).collect()).collect();
    let y_max = error_axis(&errors.iter().map(|e| &e[..]).collect::<Vec<_>>());
    let x_max = first.epochs.last().map_or(1.0, seconds).max(1.0);
    let stem = file_stem(&first.name);
    let name = format!("figures/report/error_{stem}.png");
    lines_png(
        &folder.join(&name),
        &format!("3D error over time, {} ({})", first.name, first.category.manifest_name()),
        "time since the first test epoch (s)",
        "3D error (m)",
        (0.0, x_max),
        (0.0, y_max),
        &series,
    )?;
    let mut tracks = vec![Track { name: "truth".into(), points: first.epochs.iter().filter_map(|e| Some((e.tag, e.fixes.truth?))).collect() }];
    tracks.push(Track { name: "baseline".into(), points: first.epochs.iter().filter_map(|e| Some((e.tag, e.fixes.reference_fit?.pos))).collect() });
    tracks.extend(runs.iter().map(|(m, s)| Track { name: (*m).into(), points: s.epochs.iter().filter_map(|e| Some((e.tag, e.fixes.dle?.pos))).collect() }));
    let dir = folder.join("trajectories");
    std::fs::create_dir_all(&dir)?;
    std::fs::write(dir.join(format!("{stem}.geojson")), geojson(&tracks))?;
    std::fs::write(dir.join(format!("{stem}.kml")), kml(&first.name, &tracks))?;
    Ok(Some(name))
}

/// Runs the subcommand.
pub fn run(args: &ReportArgs) -> anyhow::Result<()> {
    let split = read_split(&args.split)?;
    let scenarios = load_scenarios(&args.scenarios)?;
    let runs: Vec<RunDir> = args.models.iter().map(|m| RunDir::open_named(m)).collect::<anyhow::Result<_>>()?;
    let evaluations = evaluate_runs(&runs, &scenarios, &split, SplitName::Test, Precision::F32, engine_config(false), host_gnss::parallel::cores())?;
    let folder = args.out.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new(".")).to_path_buf();
    let command: Vec<String> = std::env::args().skip(1).collect();
    let mut md = String::from("# DLE-PVT report\n\n");
    writeln!(md, "Written by `dlepvt {}` from the saved models and the scenario data: the test split of `{}`, the f32 network (the integer network's differences are in the audit section), engine defaults. Every figure and table below comes from this command, except the included sections, which name theirs.\n", command.join(" "), args.split.display())?;
    md += "## Accuracy per category (the paper's Table 5 for our data)\n\nScore = mean(p50, p95) of the 3D error; runs (seeds) and scenarios pooled before the percentiles; epochs where both the baseline and the method have a fix and truth exists.\n\n";
    let rows = rows(&pool(&evaluations));
    md += &markdown_table(&rows);
    md += "\nHorizontal (the truth's east-north plane) and vertical (|up|) errors of the same epochs:\n\n";
    md += &markdown_components(&rows);
    md += "\n## Error ellipses against the truth\n\n";
    md += &markdown_uncertainty(&evaluations);
    md += "\n## Per scenario\n\n";
    md += &markdown_per_scenario(&evaluations);
    md += "\n## 3D error CDF per category\n\n";
    for f in cdf_figures(&evaluations, &folder)? {
        writeln!(md, "![{f}]({f})\n")?;
    }
    md += "## 3D error over time and trajectories per scenario\n\nThe first run of each method; trajectories (truth, baseline, each method) as GeoJSON and KML in `trajectories/` for map tools.\n\n";
    for k in 0..evaluations.first().map_or(0, |e| e.scenarios.len()) {
        if let Some(f) = scenario_outputs(&evaluations, k, &folder)? {
            let stem = file_stem(&evaluations[0].scenarios[k].name);
            writeln!(md, "![{f}]({f})\n\n[GeoJSON](trajectories/{stem}.geojson) · [KML](trajectories/{stem}.kml)\n")?;
        }
    }
    if let Some((f, bins)) = weighted_residual_figure(&folder)? {
        writeln!(md, "## Weighted residual error per reference-multipath bin\n\nFrom `analysis.json` (`dlepvt analyze --data`); bins {bins}. A well-calibrated σ keeps p5 … p95 near ±1.64.\n\n![{f}]({f})\n")?;
    }
    if let Some(f) = correlation_figure(&folder)? {
        writeln!(md, "## Correlation of the outputs with the features\n\nFrom `analysis.json` (`dlepvt analyze`).\n\n![{f}]({f})\n")?;
    }
    let attention = attention_figures(&folder)?;
    if !attention.is_empty() {
        md += "## Attention sky per layer\n\nFrom `attention.json` (`dlepvt analyze --attention`): mean attention weight (heads averaged) by the attending token's elevation and the azimuth difference to the attended token (0° = same sector, 180° = opposite), relative to uniform attention (1).\n\n";
        for f in attention {
            writeln!(md, "![{f}]({f})\n")?;
        }
    }
    for (file, title) in INCLUDED {
        if let Ok(text) = std::fs::read_to_string(folder.join(file)) {
            writeln!(md, "## {title}\n\nIncluded from `{file}`.\n\n{}", text.trim_end())?;
            md += "\n\n";
        }
    }
    std::fs::write(&args.out, md).with_context(|| format!("cannot write {}", args.out.display()))?;
    println!("report written to {}", args.out.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_and_axes() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert!((error_axis(&[&v, &[0.5]]) - 99.01 * 1.05).abs() < 1e-9);
        assert_eq!(error_axis(&[&[], &[0.5]]), 1.05);
        assert_eq!(file_stem("a b/c-d_e"), "a_b_c-d_e");
    }
}
