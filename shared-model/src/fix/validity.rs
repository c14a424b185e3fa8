//! Validity of a fix, as RTKLIB's `valsol` judges a single-point solution: the geometry
//! (dilution of precision of the used measurements, GDOP at most [`MAX_GDOP`]) and the
//! consistency of the residuals with the noise model (the weighted sum of squared normalized
//! code residuals against the χ² quantile at 1 − [`FALSE_ALARM`] for its degrees of freedom).
//!
//! Both are reported with every fix and never remove one: in dense cities the code errors
//! exceed the open-sky noise model on most epochs (that is what the network learns to
//! correct): of the initial fixes of the shipped Berlin excerpt 1 in 150 passes, of the
//! open-sky Nagoya pair all 301 (tests/tests/shipped_data.rs).

use crate::fix::solver::SatFit;
use crate::gnss::satellite::CONSTELLATIONS;
use crate::{Vec3, MAX_SATS};
use nalgebra::SMatrix;

/// Largest GDOP of a valid fix (RTKLIB's default `maxgdop`).
pub const MAX_GDOP: f64 = 30.0;
/// False-alarm probability of the χ² test (RTKLIB's).
pub const FALSE_ALARM: f64 = 0.001;

/// χ² quantiles at 1 − [`FALSE_ALARM`] for 1 ... 60 degrees of freedom (the most a fix of
/// [`MAX_SATS`] measurements has: 64 − 3 position − 1 clock), to three decimals, from the
/// regularized incomplete gamma function.
const CHI_SQUARE_999: [f64; MAX_SATS - 4] = [
    10.828, 13.816, 16.266, 18.467, 20.515, 22.458, 24.322, 26.124, 27.877, 29.588, 31.264, 32.909, 34.528, 36.123, 37.697, 39.252, 40.790, 42.312, 43.820,
    45.315, 46.797, 48.268, 49.728, 51.179, 52.620, 54.052, 55.476, 56.892, 58.301, 59.703, 61.098, 62.487, 63.870, 65.247, 66.619, 67.985, 69.346, 70.703,
    72.055, 73.402, 74.745, 76.084, 77.419, 78.750, 80.077, 81.400, 82.720, 84.037, 85.351, 86.661, 87.968, 89.272, 90.573, 91.872, 93.168, 94.461, 95.751,
    97.039, 98.324, 99.607,
];

/// Dilutions of precision of the used measurements' geometry (unweighted, local east, north,
/// up and one clock per constellation used). Computed in f32 (the Cortex-M4F's FPU; its
/// relative error of about 10⁻⁶ is far below the 0.1 NMEA reports them to).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Dops {
    /// Geometric: position and every clock.
    pub gdop: f64,
    /// Position.
    pub pdop: f64,
    /// Horizontal (east, north).
    pub hdop: f64,
    /// Vertical.
    pub vdop: f64,
}

/// How far a fix can be trusted (module documentation).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Validity {
    /// `None` when the used geometry is singular.
    pub dops: Option<Dops>,
    /// Σ robust weight · (code residual / σ)² over the used measurements.
    pub chi_square: f64,
    /// Used measurements minus estimated states (3 + one clock per constellation used).
    pub dof: u8,
    /// GDOP within [`MAX_GDOP`] and χ² below its quantile (with no redundancy the χ² test
    /// cannot fail).
    pub valid: bool,
}

impl Validity {
    /// Of no fix (`const`, for a firmware `static`).
    pub const NONE: Validity = Validity { dops: None, chi_square: 0.0, dof: 0, valid: false };
}

/// States of the DOPs' geometry: east, north, up and one clock per constellation.
const STATES: usize = 3 + CONSTELLATIONS;

/// The unweighted normal matrix of the used measurements' geometry, summed one line of sight
/// at a time where the fit has them (in f32, as the DOPs are computed).
#[derive(Clone, Debug)]
pub struct DopGeometry {
    normal: SMatrix<f32, STATES, STATES>,
    clock_used: [bool; CONSTELLATIONS],
}

impl DopGeometry {
    /// No measurement yet.
    pub fn new() -> Self {
        DopGeometry { normal: SMatrix::zeros(), clock_used: [false; CONSTELLATIONS] }
    }

    /// Adds a used measurement of constellation `k` (its index) seen along the unit vector
    /// `enu` (local east, north, up) from the receiver.
    pub fn add(&mut self, enu: &Vec3, k: usize) {
        if let Some(u) = self.clock_used.get_mut(k) {
            *u = true;
        }
        // The row's non-zero entries: the line of sight and the constellation's clock (the
        // other products are zeros, which would leave the sums as they are).
        let h = [(0, -enu.x as f32), (1, -enu.y as f32), (2, -enu.z as f32), (3 + k, 1.0)];
        for (i, hi) in h {
            for (j, hj) in h {
                if let Some(n) = self.normal.get_mut((i, j)) {
                    *n += hi * hj;
                }
            }
        }
    }
}

impl Default for DopGeometry {
    fn default() -> Self {
        Self::new()
    }
}

/// The validity of the fit whose per-measurement results are `sats`, with `geometry` the
/// lines of sight of its used measurements.
// Kept out of line: its matrices stay out of the solver's stack frame on the MCU.
#[inline(never)]
pub fn validity(sats: &[SatFit], geometry: DopGeometry) -> Validity {
    let DopGeometry { mut normal, clock_used } = geometry;
    let (mut chi_square, mut used) = (0.0, 0usize);
    for s in sats.iter().filter(|s| s.used) {
        let normalized = s.code_residual / s.code_sigma;
        chi_square += s.robust_weight * normalized * normalized;
        used += 1;
    }
    let clocks = clock_used.iter().filter(|u| **u).count();
    // Constellations without a measurement have no clock to estimate.
    for (k, u) in clock_used.iter().enumerate() {
        if let (false, Some(n)) = (*u, normal.get_mut((3 + k, 3 + k))) {
            *n = 1.0;
        }
    }
    let dops = nalgebra::linalg::Cholesky::new(normal).map(|c| c.inverse()).map(|q| {
        let d = |i: usize| q.get((i, i)).copied().unwrap_or(0.0);
        let clock_sum: f32 = (0..CONSTELLATIONS).filter(|k| clock_used.get(*k).copied().unwrap_or(false)).map(|k| d(3 + k)).sum();
        let dop = |variance: f32| f64::from(libm::sqrtf(variance));
        Dops { gdop: dop(d(0) + d(1) + d(2) + clock_sum), pdop: dop(d(0) + d(1) + d(2)), hdop: dop(d(0) + d(1)), vdop: dop(d(2)) }
    });
    let dof = used.saturating_sub(3 + clocks);
    let consistent = dof == 0 || CHI_SQUARE_999.get(dof - 1).is_none_or(|limit| chi_square <= *limit);
    let geometry = dops.is_some_and(|d| d.gdop > 0.0 && d.gdop <= MAX_GDOP);
    Validity { dops, chi_square, dof: dof.min(usize::from(u8::MAX)) as u8, valid: geometry && consistent }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gnss::observables::Measurement;
    use crate::gnss::satellite::{Constellation, SatId};

    fn measurement(prn: u8) -> Measurement {
        Measurement {
            sat: SatId::new(Constellation::Gps, prn).unwrap(),
            sat_pos: Vec3::zeros(),
            sat_vel: Vec3::zeros(),
            code: 0.0,
            range_rate: None,
            cn0: None,
            base_cn0: None,
            frequency: 1_575.42e6,
            code_sigma: None,
            base_offset: 0.0,
        }
    }

    /// The geometry of the used `sats` of `meas`, from their azimuths and elevations.
    fn geometry(meas: &[Measurement], sats: &[SatFit]) -> DopGeometry {
        let mut g = DopGeometry::new();
        for (m, s) in meas.iter().zip(sats).filter(|(_, s)| s.used) {
            let enu = Vec3::new(s.el.cos() * s.az.sin(), s.el.cos() * s.az.cos(), s.el.sin());
            g.add(&enu, m.sat.constellation.index());
        }
        g
    }

    fn check(meas: &[Measurement], sats: &[SatFit]) -> Validity {
        validity(&sats[..meas.len()], geometry(meas, sats))
    }

    fn fit(az_deg: f64, el_deg: f64, residual: f64) -> SatFit {
        SatFit {
            az: az_deg.to_radians(),
            el: el_deg.to_radians(),
            code_residual: residual,
            rate_residual: None,
            code_sigma: 1.0,
            atmosphere: 0.0,
            used: true,
            robust_weight: 1.0,
        }
    }

    #[test]
    fn dops_of_a_known_geometry_and_the_chi_square_test() {
        // Zenith and three satellites at 0° elevation 120° apart: H = [[0,0,-1,1], [-sin a, -cos a, 0, 1] ...].
        // HᵀH = diag(1.5, 1.5, 1, 4) with (2,3) = (3,2) = −1: east/north variance 2/3 each,
        // up and clock from [[1, −1], [−1, 4]]⁻¹ = [[4, 1], [1, 1]] / 3.
        let meas = [measurement(1), measurement(2), measurement(3), measurement(4)];
        let sats = [fit(0.0, 90.0, 0.0), fit(0.0, 0.0, 0.0), fit(120.0, 0.0, 0.0), fit(240.0, 0.0, 0.0)];
        let v = check(&meas, &sats);
        let d = v.dops.unwrap();
        assert!((d.hdop - (4.0f64 / 3.0).sqrt()).abs() < 1e-5, "{d:?}");
        assert!((d.vdop - (4.0f64 / 3.0).sqrt()).abs() < 1e-5, "{d:?}");
        assert!((d.gdop - (4.0f64 / 3.0 + 4.0 / 3.0 + 1.0 / 3.0).sqrt()).abs() < 1e-5, "{d:?}");
        assert_eq!((v.dof, v.valid), (0, true));
        // Two more satellites give two degrees of freedom: residuals of 3σ pass (χ² 18 > 13.8 fails).
        let meas = [measurement(1), measurement(2), measurement(3), measurement(4), measurement(5), measurement(6)];
        let mut sats = [fit(0.0, 90.0, 0.0), fit(0.0, 0.0, 0.0), fit(120.0, 0.0, 0.0), fit(240.0, 0.0, 0.0), fit(60.0, 45.0, 2.0), fit(300.0, 30.0, 2.0)];
        let v = check(&meas, &sats);
        assert_eq!((v.dof, v.chi_square, v.valid), (2, 8.0, true));
        sats[5].code_residual = 3.7;
        assert!(!check(&meas, &sats).valid);
        // A down-weighted outlier counts with its robust weight.
        sats[5].robust_weight = 0.25;
        assert!(check(&meas, &sats).valid);
        // Three satellites cannot give a position and a clock: not valid.
        let three = check(&meas[..3], &sats[..3]);
        assert!(!three.valid && three.dops.is_none_or(|d| d.gdop > MAX_GDOP), "{three:?}");
    }
}
