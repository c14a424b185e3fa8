//! The report's figures of the analyses (`dlepvt analyze`): read from the JSON files that
//! command leaves in the report's folder, drawn as PNG beside them.

use crate::figures::{file_stem, heatmaps_png, lines_png, Heatmap, Series};
use anyhow::Context;
use std::path::Path;

/// The weighted residual error per bin of reference multipath (analysis (a)) from the
/// `dlepvt analyze --data` JSON in the report's folder: 5th, 50th and 95th percentile per
/// bin and route; returns the figure's path and the bins' labels, `None` without the JSON.
pub fn weighted_residual_figure(folder: &Path) -> anyhow::Result<Option<(String, String)>> {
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
pub fn correlation_figure(folder: &Path) -> anyhow::Result<Option<String>> {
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
pub fn attention_figures(folder: &Path) -> anyhow::Result<Vec<String>> {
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

#[cfg(test)]
mod tests {
    use super::*;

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
