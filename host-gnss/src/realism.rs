//! Realism statistics of a scenario's UD initial fix, to compare simulated and real drives:
//! C/N0 against elevation, the share of NLOS-like code residuals, the code-residual
//! distribution and the initial fix's score.

use crate::evaluation::{percentile, ErrorStats};
use crate::initial_fix_run::{summarize, InitialFixRun};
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
pub fn realism(scenario: &Scenario, run: &InitialFixRun) -> Realism {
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

/// A statistic of a real set against its simulated twins, with its tolerance.
#[derive(Debug, Clone, PartialEq)]
pub struct TwinCheck {
    /// What is compared.
    pub statistic: &'static str,
    /// The real set's value.
    pub real: f64,
    /// The median over the twins.
    pub twins: f64,
    /// The tolerance, in words.
    pub tolerance: &'static str,
    /// Whether the twins' median is within it.
    pub within: bool,
}

/// Largest mean absolute difference of the median C/N0 over the elevation bins both have (dB-Hz).
pub const CN0_TOLERANCE_DBHZ: f64 = 4.0;
/// Ratio band (twin / real) for satellites per epoch.
pub const SATS_RATIO: (f64, f64) = (0.7, 1.3);
/// Ratio band (twin / real) for the NLOS-like share, the residual p95 and the UD 3D score.
pub const SPREAD_RATIO: (f64, f64) = (0.5, 2.0);

/// Compares `real` with the median of `twins` statistic by statistic (tolerances above, fixed
/// before any twin was simulated). `None` when there are no twins.
pub fn twin_checks(real: &Realism, twins: &[&Realism]) -> Option<Vec<TwinCheck>> {
    if twins.is_empty() {
        return None;
    }
    let median = |f: &dyn Fn(&Realism) -> Option<f64>| percentile(&twins.iter().filter_map(|t| f(t)).collect::<Vec<_>>(), 50.0);
    let mut checks = Vec::new();
    let mut ratio = |statistic, tolerance, band: (f64, f64), f: &dyn Fn(&Realism) -> Option<f64>| {
        if let (Some(r), Some(t)) = (f(real), median(f)) {
            checks.push(TwinCheck { statistic, real: r, twins: t, tolerance, within: r > 0.0 && (band.0..=band.1).contains(&(t / r)) });
        }
    };
    ratio("satellites per epoch", "0.7-1.3x", SATS_RATIO, &|r| Some(r.sats_per_epoch));
    ratio("NLOS-like share", "0.5-2x", SPREAD_RATIO, &|r| Some(r.nlos_like_share));
    ratio("code residual p95 (m)", "0.5-2x", SPREAD_RATIO, &|r| Some(r.residual_percentiles[2]));
    ratio("UD 3D score (m)", "0.5-2x", SPREAD_RATIO, &|r| r.d3.map(|s| s.score));
    let gaps: Vec<f64> = (0..ELEVATION_BINS).filter_map(|b| Some(real.cn0_by_elevation[b]? - median(&|t| t.cn0_by_elevation[b])?)).map(f64::abs).collect();
    if !gaps.is_empty() {
        let gap = gaps.iter().sum::<f64>() / gaps.len() as f64;
        checks.push(TwinCheck {
            statistic: "C/N0 by elevation, mean |difference| (dB-Hz)",
            real: 0.0,
            twins: gap,
            tolerance: "≤ 4 dB-Hz",
            within: gap <= CN0_TOLERANCE_DBHZ,
        });
    }
    Some(checks)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(name: &str, cn0: f64, nlos: f64, p95: f64) -> Realism {
        Realism {
            name: name.into(),
            cn0_by_elevation: [Some(cn0); ELEVATION_BINS],
            nlos_like_share: nlos,
            residual_percentiles: [-p95, 0.0, p95],
            abs_residuals: Vec::new(),
            sats_per_epoch: 20.0,
            d3: None,
            horizontal: None,
        }
    }

    #[test]
    fn twins_within_and_outside_their_tolerances() {
        let real = row("real", 40.0, 0.2, 30.0);
        let close = [row("a", 42.0, 0.15, 25.0), row("b", 43.0, 0.3, 50.0), row("c", 38.0, 0.25, 40.0)];
        let checks = twin_checks(&real, &close.iter().collect::<Vec<_>>()).unwrap();
        assert!(checks.iter().all(|c| c.within), "{checks:?}");
        let nlos = checks.iter().find(|c| c.statistic == "NLOS-like share").unwrap();
        assert_eq!(nlos.twins, 0.25);
        let far = [row("d", 30.0, 0.05, 5.0)];
        let checks = twin_checks(&real, &far.iter().collect::<Vec<_>>()).unwrap();
        assert_eq!(checks.iter().filter(|c| !c.within).map(|c| c.statistic).collect::<Vec<_>>().len(), 3, "{checks:?}");
        assert!(twin_checks(&real, &[]).is_none());
    }
}
