//! PNG figures of the report (plotters' bitmap backend): empirical CDFs and lines over an x
//! axis. Text uses DejaVu Sans, embedded in the binary (`tools/assets`, Bitstream Vera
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

fn font() {
    static REGISTER: Once = Once::new();
    REGISTER.call_once(|| {
        // The bytes are a valid TrueType font; a failure would only lose the text.
        let _ = register_font("sans-serif", FontStyle::Normal, include_bytes!("../assets/DejaVuSans.ttf"));
    });
}

const COLORS: [RGBColor; 6] = [RGBColor(90, 90, 90), RGBColor(31, 119, 180), RGBColor(214, 39, 40), RGBColor(44, 160, 44), RGBColor(148, 103, 189), RGBColor(255, 127, 14)];

/// Draws `series` as lines on `x_range` × `y_range` into the PNG `path` (800 × 480 pixels),
/// with a legend; the first series is grey (the baseline by convention). Points outside the
/// ranges are drawn at their edge.
pub fn lines_png(path: &Path, title: &str, x_label: &str, y_label: &str, x_range: (f64, f64), y_range: (f64, f64), series: &[Series]) -> anyhow::Result<()> {
    font();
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
        chart.draw_series(LineSeries::new(clamped, color.stroke_width(1)))?.label(s.label.as_str()).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(1)));
    }
    chart.configure_series_labels().position(SeriesLabelPosition::LowerRight).label_font(("sans-serif", 14)).background_style(WHITE.mix(0.85)).border_style(BLACK).draw()?;
    root.present()?;
    Ok(())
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
    fn a_png_figure_is_written() {
        let path = std::env::temp_dir().join(format!("dlepvt-figure-{}.png", std::process::id()));
        let series = [Series { label: "a".into(), points: vec![(0.0, 0.0), (1.0, 1.0)] }];
        lines_png(&path, "test", "x", "y", (0.0, 1.0), (0.0, 1.0), &series).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        let _ = std::fs::remove_file(&path);
    }
}
