//! PNG figures of the report (plotters' bitmap backend): empirical CDFs and lines over an x
//! axis, and grids of heatmaps. Text uses DejaVu Sans, embedded in the binary (`tools/assets`, Bitstream Vera
//! licence), so the figures do not depend on the fonts of the machine.

use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};
use std::path::Path;
use std::sync::Once;

/// One named series of points.
pub struct Series {
    /// Legend label.
    pub label: String,
    /// Points `(x, y)` in drawing order.
    pub points: Vec<(f64, f64)>,
}

/// The empirical CDF of `values` (NaN dropped): `(value, share of values ≤ it)` for each value
/// in ascending order.
pub fn empirical_cdf(values: &[f64]) -> Vec<(f64, f64)> {
    let mut sorted: Vec<f64> = values.iter().copied().filter(|v| !v.is_nan()).collect();
    sorted.sort_by(f64::total_cmp);
    let n = sorted.len() as f64;
    sorted.iter().enumerate().map(|(i, v)| (*v, (i + 1) as f64 / n)).collect()
}

/// Registers the embedded DejaVu Sans as "sans-serif" (once): every figure calls this first,
/// since plotters' text backend knows no font of the machine.
pub fn embedded_font() {
    static REGISTER: Once = Once::new();
    REGISTER.call_once(|| {
        // The bytes are a valid TrueType font; a failure would only lose the text.
        let _ = register_font("sans-serif", FontStyle::Normal, include_bytes!("../assets/DejaVuSans.ttf"));
    });
}

const COLORS: [RGBColor; 6] =
    [RGBColor(90, 90, 90), RGBColor(31, 119, 180), RGBColor(214, 39, 40), RGBColor(44, 160, 44), RGBColor(148, 103, 189), RGBColor(255, 127, 14)];

/// Draws `series` as lines on `x_range` × `y_range` into the PNG `path` (800 × 480 pixels),
/// with a legend; the first series is grey (the baseline by convention). Points outside the
/// ranges are drawn at their edge.
pub fn lines_png(path: &Path, title: &str, x_label: &str, y_label: &str, x_range: (f64, f64), y_range: (f64, f64), series: &[Series]) -> anyhow::Result<()> {
    embedded_font();
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let root = BitMapBackend::new(path, (800, 480)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(x_range.0..x_range.1, y_range.0..y_range.1)?;
    chart.configure_mesh().x_desc(x_label).y_desc(y_label).label_style(("sans-serif", 14)).draw()?;
    for (s, color) in series.iter().zip(COLORS.iter().cycle()) {
        let color = *color;
        let clamped = s.points.iter().map(|(x, y)| (x.clamp(x_range.0, x_range.1), y.clamp(y_range.0, y_range.1)));
        chart
            .draw_series(LineSeries::new(clamped, color.stroke_width(1)))?
            .label(s.label.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(1)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .label_font(("sans-serif", 14))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    Ok(())
}

/// One panel of a heatmap figure: `values[row][column]`, rows drawn bottom to top.
pub struct Heatmap {
    /// Panel caption.
    pub title: String,
    /// Cell values.
    pub values: Vec<Vec<f64>>,
}

/// Blue (`lo`) → white (midpoint) → red (`hi`).
fn diverging(v: f64, (lo, hi): (f64, f64)) -> RGBColor {
    let t = if hi > lo { ((v - lo) / (hi - lo)).clamp(0.0, 1.0) } else { 0.5 };
    let fade = |c: f64| (255.0 - (255.0 - c) * (2.0 * (t - 0.5)).abs()) as u8;
    if t < 0.5 {
        RGBColor(fade(33.0), fade(102.0), fade(172.0))
    } else {
        RGBColor(fade(178.0), fade(24.0), fade(43.0))
    }
}

/// The `panels` as a grid of heatmaps (`per_row` panels per row, `panel` pixels each) into
/// the PNG `path`, cells coloured on the diverging scale over `range` (stated in the title)
/// and labelled by `x_names` / `y_names` at their centres.
#[allow(clippy::too_many_arguments)]
pub fn heatmaps_png(
    path: &Path,
    title: &str,
    panels: &[Heatmap],
    (per_row, panel): (usize, (u32, u32)),
    x_names: &[String],
    y_names: &[String],
    x_label: &str,
    y_label: &str,
    range: (f64, f64),
) -> anyhow::Result<()> {
    embedded_font();
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let per_row = per_row.max(1);
    let grid_rows = panels.len().div_ceil(per_row).max(1);
    let root = BitMapBackend::new(path, (panel.0 * per_row as u32, panel.1 * grid_rows as u32 + 40)).into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(&format!("{title} (blue {:.2} … white … red {:.2})", range.0, range.1), ("sans-serif", 20))?;
    let (columns, rows) = (x_names.len() as u32, y_names.len() as u32);
    for (area, panel) in root.split_evenly((grid_rows, per_row)).iter().zip(panels) {
        let mut chart = ChartBuilder::on(area)
            .caption(panel.title.as_str(), ("sans-serif", 15))
            .margin(6)
            .x_label_area_size(36)
            .y_label_area_size(12 + 7 * y_names.iter().map(|n| n.chars().count()).max().unwrap_or(0) as u32)
            // A segmented range a..b has the segments a..=b: one per cell here.
            .build_cartesian_2d((0..columns.saturating_sub(1)).into_segmented(), (0..rows.saturating_sub(1)).into_segmented())?;
        let name = |names: &[String], v: &SegmentValue<u32>| match v {
            SegmentValue::CenterOf(i) => names.get(*i as usize).cloned().unwrap_or_default(),
            _ => String::new(),
        };
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc(x_label)
            .y_desc(y_label)
            .x_labels(columns as usize)
            .y_labels(rows as usize)
            .x_label_formatter(&|v| name(x_names, v))
            .y_label_formatter(&|v| name(y_names, v))
            .label_style(("sans-serif", 12))
            .draw()?;
        let cells = panel.values.iter().enumerate().flat_map(|(r, row)| {
            row.iter().enumerate().map(move |(c, v)| {
                let (c, r) = (c as u32, r as u32);
                Rectangle::new(
                    [(SegmentValue::Exact(c), SegmentValue::Exact(r)), (SegmentValue::Exact(c + 1), SegmentValue::Exact(r + 1))],
                    diverging(*v, range).filled(),
                )
            })
        });
        chart.draw_series(cells)?;
    }
    root.present()?;
    Ok(())
}

/// A file-name-safe form of a scenario name.
pub fn file_stem(name: &str) -> String {
    name.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '_' }).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_empirical_cdf_counts_values_at_or_below() {
        let cdf = empirical_cdf(&[3.0, 1.0, f64::NAN, 2.0, 2.0]);
        assert_eq!(cdf, vec![(1.0, 0.25), (2.0, 0.5), (2.0, 0.75), (3.0, 1.0)]);
        assert!(empirical_cdf(&[]).is_empty());
    }

    #[test]
    fn the_diverging_scale_runs_blue_white_red() {
        assert_eq!(diverging(-1.0, (-1.0, 1.0)), RGBColor(33, 102, 172));
        assert_eq!(diverging(0.0, (-1.0, 1.0)), RGBColor(255, 255, 255));
        assert_eq!(diverging(5.0, (-1.0, 1.0)), RGBColor(178, 24, 43));
    }

    #[test]
    fn a_png_figure_is_written() {
        let path = std::env::temp_dir().join(format!("dlepvt-figure-{}.png", std::process::id()));
        let series = [Series { label: "a".into(), points: vec![(0.0, 0.0), (1.0, 1.0)] }];
        lines_png(&path, "test", "x", "y", (0.0, 1.0), (0.0, 1.0), &series).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        let panels = [Heatmap { title: "p".into(), values: vec![vec![0.0, 1.0], vec![-1.0, 0.5]] }];
        let names: Vec<String> = vec!["a".into(), "b".into()];
        heatmaps_png(&path, "test", &panels, (1, (300, 200)), &names, &names, "x", "y", (-1.0, 1.0)).unwrap();
        assert!(std::fs::read(&path).unwrap().starts_with(b"\x89PNG"));
        let _ = std::fs::remove_file(&path);
    }
}
