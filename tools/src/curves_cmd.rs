//! `dlepvt curves`: training curves of runs (their curve.csv) as one SVG figure.

use anyhow::Context;
use clap::Args;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// Arguments of `dlepvt curves`.
#[derive(Args)]
pub struct CurvesArgs {
    /// Run folders (each with curve.csv, written by `dlepvt train`).
    #[arg(required = true)]
    runs: Vec<PathBuf>,
    /// Output SVG.
    #[arg(long, default_value = "docs/figures/training_curves.svg")]
    figure: PathBuf,
}

struct Curve {
    name: String,
    train: Vec<(f64, f64)>,
    val: Vec<(f64, f64)>,
}

fn read(dir: &Path) -> anyhow::Result<Curve> {
    let path = dir.join("curve.csv");
    let text = std::fs::read_to_string(&path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut c = Curve { name: dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(), train: Vec::new(), val: Vec::new() };
    for (i, line) in text.lines().enumerate().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let num = |k: usize| f.get(k).and_then(|v| v.parse::<f64>().ok());
        let epoch = num(0).with_context(|| format!("{}:{}: no epoch", path.display(), i + 1))?;
        if let Some(v) = num(1) {
            c.train.push((epoch, v));
        }
        if let Some(v) = num(4) {
            c.val.push((epoch, v));
        }
    }
    Ok(c)
}

/// Runs the subcommand: one panel per run, training and validation loss per epoch.
pub fn run(args: &CurvesArgs) -> anyhow::Result<()> {
    let curves: Vec<Curve> = args.runs.iter().map(|r| read(r)).collect::<anyhow::Result<_>>()?;
    crate::figures::embedded_font();
    if let Some(dir) = args.figure.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let root = SVGBackend::new(&args.figure, (380 * curves.len() as u32, 340)).into_drawing_area();
    root.fill(&WHITE)?;
    for (panel, c) in root.split_evenly((1, curves.len())).iter().zip(&curves) {
        let all: Vec<f64> = c.train.iter().chain(&c.val).map(|p| p.1).collect();
        let (lo, hi) = all.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(*v), b.max(*v)));
        let pad = ((hi - lo) * 0.1).max(1e-3);
        let epochs = c.train.iter().map(|p| p.0).fold(1.0, f64::max);
        let mut chart = ChartBuilder::on(panel)
            .caption(format!("{}: loss per epoch", c.name), ("sans-serif", 16))
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(45)
            .build_cartesian_2d(1f64..epochs.max(2.0), (lo - pad)..(hi + pad))?;
        chart.configure_mesh().x_desc("epoch").draw()?;
        chart
            .draw_series(LineSeries::new(c.train.clone(), BLUE.stroke_width(2)))?
            .label("train")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLUE));
        chart
            .draw_series(LineSeries::new(c.val.clone(), RED.stroke_width(2)))?
            .label("validation")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], RED));
        chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw()?;
    }
    root.present()?;
    println!("figure written to {}", args.figure.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_a_panel_per_run_with_its_title() {
        let dir = std::env::temp_dir().join(format!("dlepvt-curves-{}", std::process::id()));
        let folder = dir.join("sprvo-test");
        std::fs::create_dir_all(&folder).unwrap();
        let csv = "epoch,train_loss,learning_rate,tokens_per_s,val_loss,val_mae_m,val_sigma_coverage\n1,0.9,1e-4,1000,1.0,,\n2,0.5,1e-4,1000,0.7,,\n";
        std::fs::write(folder.join("curve.csv"), csv).unwrap();
        let figure = dir.join("curves.svg");
        run(&CurvesArgs { runs: vec![folder.clone()], figure: figure.clone() }).unwrap();
        let svg = std::fs::read_to_string(&figure).unwrap();
        assert!(svg.contains("sprvo-test: loss per epoch"), "the title is drawn");
        assert!(svg.contains("<polyline") || svg.contains("<path"), "the curves are drawn");
        std::fs::write(folder.join("curve.csv"), "epoch,train_loss\nx,1\n").unwrap();
        assert!(run_err(&folder, &figure).contains("no epoch"));
        let _ = std::fs::remove_dir_all(&dir);
    }

    fn run_err(dir: &Path, figure: &Path) -> String {
        run(&CurvesArgs { runs: vec![dir.to_path_buf()], figure: figure.to_path_buf() }).err().map(|e| format!("{e:#}")).unwrap_or_default()
    }
}
