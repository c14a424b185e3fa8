//! Realism statistics of a scenario's UD baseline, to compare simulated and real drives:
//! C/N0 against elevation, the share of NLOS-like code residuals, the code-residual
//! distribution and the baseline score.

use crate::baseline_run::{summarize, BaselineRun};
use crate::evaluation::{percentile, ErrorStats};
use crate::scenario::Scenario;

/// Residuals beyond this (m) count as NLOS-like.
pub const NLOS_LIKE_M: f64 = 10.0;
/// Elevation bins (10° each) of the C/N0 curve.
pub const ELEVATION_BINS: usize = 9;

/// The realism statistics of one run.
#[derive(Debug, Clone)]
pub struct Realism {
    /// Scenario name.
    pub name: String,
    /// Median rover C/N0 (dB-Hz) per 10° elevation bin (`None` when the bin is empty).
    pub cn0_by_elevation: [Option<f64>; ELEVATION_BINS],
    /// Share of fitted measurements with |code residual| > [`NLOS_LIKE_M`].
    pub nlos_like_share: f64,
    /// 5th, 50th, 95th percentiles of the code residual (m).
    pub residual_percentiles: [f64; 3],
    /// |code residual| of every fitted measurement, sorted (for CDF plots).
    pub abs_residuals: Vec<f64>,
    /// Satellites per epoch with a measurement.
    pub sats_per_epoch: f64,
    /// 3D error statistics.
    pub d3: Option<ErrorStats>,
    /// Horizontal error statistics.
    pub horizontal: Option<ErrorStats>,
}

/// Computes the statistics of `run` (normally UD) of `scenario`.
pub fn realism(scenario: &Scenario, run: &BaselineRun) -> Realism {
    let mut bins: Vec<Vec<f64>> = vec![Vec::new(); ELEVATION_BINS];
    let mut residuals = Vec::new();
    let mut sats = 0usize;
    let mut fixes = 0usize;
    for fix in run.epochs.iter().filter_map(|e| e.result.as_ref().ok()) {
        fixes += 1;
        sats += fix.epoch.measurements.len();
        for (m, s) in fix.epoch.measurements.iter().zip(&fix.pvt.sats) {
            let el = s.el.to_degrees();
            if let (Some(c), true) = (m.cn0, el > 0.0 && el < 90.0) {
                bins[((el / 10.0) as usize).min(ELEVATION_BINS - 1)].push(c);
            }
            if s.used {
                residuals.push(s.code_residual);
            }
        }
    }
    let mut abs_residuals: Vec<f64> = residuals.iter().map(|r| r.abs()).collect();
    abs_residuals.sort_by(f64::total_cmp);
    let summary = summarize(scenario, run);
    let pct = |p| percentile(&residuals, p).unwrap_or(f64::NAN);
    Realism {
        name: scenario.manifest.name.clone(),
        cn0_by_elevation: std::array::from_fn(|i| percentile(&bins[i], 50.0)),
        nlos_like_share: if abs_residuals.is_empty() {
            0.0
        } else {
            abs_residuals.iter().filter(|r| **r > NLOS_LIKE_M).count() as f64 / abs_residuals.len() as f64
        },
        residual_percentiles: [pct(5.0), pct(50.0), pct(95.0)],
        abs_residuals,
        sats_per_epoch: if fixes == 0 { 0.0 } else { sats as f64 / fixes as f64 },
        d3: summary.d3,
        horizontal: summary.horizontal,
    }
}
