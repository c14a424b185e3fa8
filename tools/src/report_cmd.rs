//! `dlepvt report`: docs/REPORT.md from saved models and data — the evaluation tables of
//! `dlepvt eval` (test split, f32 network), PNG figures (3D error CDF per category and method,
//! 3D error over time per scenario), the trajectories as GeoJSON and KML, and the tables the
//! other commands left in the report's folder (audit, analyses).

use crate::eval_cmd::{evaluate_runs, load_scenarios};
use crate::figures::{empirical_cdf, heatmaps_png, lines_png, Heatmap, Series};
use crate::prepared::RunDir;
use crate::trajectory::{geojson, kml, Track};
use anyhow::Context;
use clap::Args;
use host_gnss::comparison::{engine_config, markdown_per_scenario, markdown_table, methods, pool, rows, Precision, RunEvaluation};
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

/// A file-name-safe form of a scenario name.
fn file_stem(name: &str) -> String {
    name.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '_' }).collect()
}

/// The first run of each method on scenario `k`, with the method's name.
fn first_runs(evaluations: &[RunEvaluation], k: usize) -> Vec<(&str, &ScenarioEval)> {
    methods(evaluations).into_iter().filter_map(|m| evaluations.iter().find(|e| e.method == m).and_then(|e| e.scenarios.get(k)).map(|s| (m, s))).collect()
}

/// The CDF figures, one per category; returns their paths relative to the report.
fn cdf_figures(evaluations: &[RunEvaluation], folder: &Path) -> anyhow::Result<Vec<String>> {
    let pooled = pool(evaluations);
    let mut written = Vec::new();
    for (category, baseline) in &pooled.baseline {
        let mut data: Vec<(String, &[f64])> = vec![("baseline".into(), baseline)];
        data.extend(
            pooled
                .methods
                .iter()
                .filter(|((c, _), _)| c == category)
                .map(|((_, m), (errors, runs, _))| (format!("{m} ({runs} run{})", if *runs == 1 { "" } else { "s" }), &errors[..])),
        );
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
    let mut series = vec![Series { label: "baseline".into(), points: first.epochs.iter().filter_map(|e| Some((seconds(e), e.baseline?))).collect() }];
    series.extend(runs.iter().map(|(m, s)| Series { label: (*m).into(), points: s.epochs.iter().filter_map(|e| Some((seconds(e), e.dle?))).collect() }));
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
    let mut tracks = vec![Track { name: "truth".into(), positions: first.epochs.iter().filter_map(|e| e.positions.truth).collect() }];
    tracks.push(Track { name: "baseline".into(), positions: first.epochs.iter().filter_map(|e| e.positions.baseline).collect() });
    tracks.extend(runs.iter().map(|(m, s)| Track { name: (*m).into(), positions: s.epochs.iter().filter_map(|e| e.positions.dle).collect() }));
    let dir = folder.join("trajectories");
    std::fs::create_dir_all(&dir)?;
    std::fs::write(dir.join(format!("{stem}.geojson")), geojson(&tracks))?;
    std::fs::write(dir.join(format!("{stem}.kml")), kml(&first.name, &tracks))?;
    Ok(Some(name))
}

/// The weighted residual error per bin of reference multipath (analysis (a)) from the
/// `dlepvt analyze --data` JSON in the report's folder: 5th, 50th and 95th percentile per
/// bin and route; returns the figure's path and the bins' labels, `None` without the JSON.
fn weighted_residual_figure(folder: &Path) -> anyhow::Result<Option<(String, String)>> {
    let Some(json) = read_json(folder, "analysis.json")? else { return Ok(None) };
    let mut series = Vec::new();
    let mut bins = String::new();
    for (key, value) in json.as_object().into_iter().flatten() {
        let Some(route) = key.strip_suffix(" weighted residuals") else { continue };
        let rows = value.as_array().map_or(&[][..], |v| &v[..]);
        bins = rows
            .iter()
            .map(|b| match (b["from_m"].as_f64(), b["to_m"].as_f64()) {
                (Some(f), Some(t)) => format!("{f}-{t} m"),
                (Some(f), None) => format!("> {f} m"),
                _ => "?".into(),
            })
            .collect::<Vec<_>>()
            .join(", ");
        for (k, name) in [(0, "p5"), (2, "p50"), (4, "p95")] {
            let points = rows.iter().enumerate().filter_map(|(i, b)| Some((i as f64, b["p5_p25_p50_p75_p95"][k].as_f64()?))).collect();
            series.push(Series { label: format!("{route} {name}"), points });
        }
    }
    if series.is_empty() {
        return Ok(None);
    }
    let values: Vec<f64> = series.iter().flat_map(|s| s.points.iter().map(|p| p.1)).collect();
    let (lo, hi) = values.iter().fold((0.0f64, 0.0f64), |(a, b), v| (a.min(*v), b.max(*v)));
    let bins_count = series.iter().map(|s| s.points.len()).max().unwrap_or(1) as f64;
    let name = "figures/report/weighted_residuals.png".to_string();
    lines_png(
        &folder.join(&name),
        "(label − correction) / σ per reference-multipath bin, heavy OOD",
        "bin of |reference multipath| (index)",
        "weighted residual",
        (0.0, (bins_count - 1.0).max(1.0)),
        (lo - 0.5, hi + 0.5),
        &series,
    )?;
    Ok(Some((name, bins)))
}

/// A JSON file of the report's folder, `None` when absent.
fn read_json(folder: &Path, file: &str) -> anyhow::Result<Option<serde_json::Value>> {
    let Ok(text) = std::fs::read_to_string(folder.join(file)) else { return Ok(None) };
    Ok(Some(serde_json::from_str(&text).with_context(|| format!("{}", folder.join(file).display()))?))
}

/// The correlation of the predicted correction and log σ with each feature (analysis (b)),
/// per route, as one heatmap from `analysis.json`; returns the figure's path.
fn correlation_figure(folder: &Path) -> anyhow::Result<Option<String>> {
    let Some(json) = read_json(folder, "analysis.json")? else { return Ok(None) };
    let routes: Vec<(&String, &Vec<serde_json::Value>)> =
        json.as_object().into_iter().flatten().filter_map(|(k, v)| Some((k, v["rows"].as_array()?))).collect();
    let Some((_, first)) = routes.first() else { return Ok(None) };
    let features: Vec<String> = first.iter().map(|r| r["feature"].as_str().unwrap_or("?").to_string()).collect();
    let columns: Vec<String> = routes.iter().flat_map(|(route, _)| [format!("{route} correction"), format!("{route} log σ")]).collect();
    let values: Vec<Vec<f64>> = (0..features.len())
        .map(|i| routes.iter().flat_map(|(_, rows)| ["correction", "log_sigma"].map(|k| rows.get(i).and_then(|r| r[k].as_f64()).unwrap_or(0.0))).collect())
        .collect();
    let name = "figures/report/correlations.png".to_string();
    let panels = [Heatmap { title: "Pearson correlation with each feature".into(), values }];
    heatmaps_png(
        &folder.join(&name),
        "Correction and log σ against the features, heavy OOD",
        &panels,
        (1, (900, 520)),
        &columns,
        &features,
        "",
        "",
        (-1.0, 1.0),
    )?;
    Ok(Some(name))
}

/// The mean attention per layer over elevation × azimuth difference, relative to uniform
/// (analysis (c)), one figure per route from `attention.json`; returns the figures' paths.
fn attention_figures(folder: &Path) -> anyhow::Result<Vec<String>> {
    let Some(json) = read_json(folder, "attention.json")? else { return Ok(Vec::new()) };
    let mut written = Vec::new();
    for (key, layers) in json.as_object().into_iter().flatten() {
        let (Some(route), Some(layers)) = (key.strip_suffix(" attention sky"), layers.as_array()) else { continue };
        let panels: Vec<Heatmap> = layers
            .iter()
            .map(|l| Heatmap {
                title: l["layer"].as_str().unwrap_or("?").to_string(),
                values: l["mean_relative_attention"]
                    .as_array()
                    .into_iter()
                    .flatten()
                    .map(|row| row.as_array().into_iter().flatten().filter_map(|v| v.as_f64()).collect())
                    .collect(),
            })
            .collect();
        let bin = |k: &str| layers.first().and_then(|l| l[k].as_f64()).unwrap_or(1.0);
        let (el_bin, az_bin) = (bin("elevation_bins_deg"), bin("azimuth_bins_deg"));
        let rows = panels.iter().map(|p| p.values.len()).max().unwrap_or(0);
        let columns = panels.iter().flat_map(|p| p.values.iter().map(Vec::len)).max().unwrap_or(0);
        let y_names: Vec<String> = (0..rows).map(|i| format!("{:.0}-{:.0}°", i as f64 * el_bin, (i + 1) as f64 * el_bin)).collect();
        let x_names: Vec<String> = (0..columns).map(|i| format!("{:.0}", (i as f64 + 0.5) * az_bin)).collect();
        let spread = panels.iter().flat_map(|p| p.values.iter().flatten()).fold(0.1f64, |m, v| m.max((v - 1.0).abs()));
        let name = format!("figures/report/attention_{}.png", file_stem(route));
        heatmaps_png(
            &folder.join(&name),
            &format!("{route}: mean attention relative to uniform, heads averaged"),
            &panels,
            (4, (380, 320)),
            &x_names,
            &y_names,
            "Δ azimuth (°, bin centre)",
            "elevation of the attending token",
            (1.0 - spread, 1.0 + spread),
        )?;
        written.push(name);
    }
    Ok(written)
}

/// Runs the subcommand.
pub fn run(args: &ReportArgs) -> anyhow::Result<()> {
    let split = read_split(&args.split)?;
    let scenarios = load_scenarios(&args.scenarios)?;
    let runs: Vec<RunDir> = args.models.iter().map(|m| RunDir::open_named(m)).collect::<anyhow::Result<_>>()?;
    let evaluations = evaluate_runs(&runs, &scenarios, &split, SplitName::Test, Precision::F32, engine_config(false))?;
    let folder = args.out.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new(".")).to_path_buf();
    let command: Vec<String> = std::env::args().skip(1).collect();
    let mut md = String::from("# DLE-PVT report\n\n");
    writeln!(md, "Written by `dlepvt {}` from the saved models and the scenario data: the test split of `{}`, the f32 network (the integer network's differences are in the audit section), engine defaults. Every figure and table below comes from this command, except the included sections, which name theirs.\n", command.join(" "), args.split.display())?;
    md += "## Accuracy per category (the paper's Table 5 for our data)\n\nScore = mean(p50, p95) of the 3D error; runs (seeds) and scenarios pooled before the percentiles; epochs where both the baseline and the method have a fix and truth exists.\n\n";
    md += &markdown_table(&rows(&pool(&evaluations)));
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

    #[test]
    fn the_weighted_residual_figure_reads_the_analysis_bins() {
        let folder = std::env::temp_dir().join(format!("dlepvt-report-{}", std::process::id()));
        std::fs::create_dir_all(&folder).unwrap();
        assert!(weighted_residual_figure(&folder).unwrap().is_none(), "no JSON, no figure");
        let bins = r#"[{"from_m": 0.0, "to_m": 1.0, "p5_p25_p50_p75_p95": [-1.6, -0.6, 0.0, 0.6, 1.6], "tokens": 10},
                      {"from_m": 1.0, "to_m": null, "p5_p25_p50_p75_p95": [-2.0, -1.0, 0.5, 1.0, 3.0], "tokens": 5}]"#;
        std::fs::write(folder.join("analysis.json"), format!(r#"{{"SPRVO": {{"rows": []}}, "SPRVO weighted residuals": {bins}}}"#)).unwrap();
        let (figure, labels) = weighted_residual_figure(&folder).unwrap().unwrap();
        assert_eq!(labels, "0-1 m, > 1 m");
        assert!(std::fs::read(folder.join(&figure)).unwrap().starts_with(b"\x89PNG"));
        let _ = std::fs::remove_dir_all(&folder);
    }
}
