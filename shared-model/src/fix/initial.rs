//! The initial fix of one epoch: observations → measurements (SD with a base, UD without) →
//! weighted least squares. This is the paper's "initial WLS"; its residuals become the
//! multipath indicators of the tokens.

use crate::fix::solver::{solve_into, Atmosphere, Pvt, SolveError, SolverConfig};
use crate::gnss::atmosphere::Klobuchar;
use crate::gnss::ephemeris::{select, Ephemeris, EphemerisError, GlonassSteps};
use crate::gnss::observables::{single_differenced, undifferenced, Measurement, MeasurementError, ObsEpoch};
use crate::gnss::satellite::CONSTELLATIONS;
use crate::gnss::time::GpsTime;
use crate::{Vec3, MAX_SATS, SPEED_OF_LIGHT};

/// How observables are formed; a property of the scenario, recorded with its data.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Undifferenced: broadcast clocks, Klobuchar and Saastamoinen.
    Undifferenced,
    /// Single-differenced against a base station.
    SingleDifferenced,
}

/// A base station epoch and its surveyed ECEF position.
#[derive(Clone, Copy, Debug)]
pub struct Base<'a> {
    /// The base observations nearest the rover epoch.
    pub epoch: &'a ObsEpoch,
    /// Surveyed antenna position (m, ECEF).
    pub position: Vec3,
}

/// Counts of observations that gave no measurement, by reason.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Rejections {
    /// No ephemeris for the satellite.
    pub missing_ephemeris: u16,
    /// Ephemeris too old or too new.
    pub stale_ephemeris: u16,
    /// Only unhealthy ephemerides.
    pub unhealthy: u16,
    /// Ephemeris elements that describe no orbit.
    pub invalid_ephemeris: u16,
    /// Pseudorange missing or implausible.
    pub implausible_code: u16,
    /// SD mode: satellite not seen by the base.
    pub no_base_observation: u16,
}

impl Rejections {
    fn count(&mut self, e: MeasurementError) {
        let slot = match e {
            MeasurementError::Ephemeris(EphemerisError::Missing) => &mut self.missing_ephemeris,
            MeasurementError::Ephemeris(EphemerisError::Stale) => &mut self.stale_ephemeris,
            MeasurementError::Ephemeris(EphemerisError::Unhealthy) => &mut self.unhealthy,
            MeasurementError::Ephemeris(EphemerisError::InvalidElements) => &mut self.invalid_ephemeris,
            MeasurementError::ImplausibleCode => &mut self.implausible_code,
            MeasurementError::NoBaseObservation => &mut self.no_base_observation,
        };
        *slot = slot.saturating_add(1);
    }

    /// Adds another epoch's counts.
    pub fn add(&mut self, o: &Rejections) {
        self.missing_ephemeris = self.missing_ephemeris.saturating_add(o.missing_ephemeris);
        self.stale_ephemeris = self.stale_ephemeris.saturating_add(o.stale_ephemeris);
        self.unhealthy = self.unhealthy.saturating_add(o.unhealthy);
        self.invalid_ephemeris = self.invalid_ephemeris.saturating_add(o.invalid_ephemeris);
        self.implausible_code = self.implausible_code.saturating_add(o.implausible_code);
        self.no_base_observation = self.no_base_observation.saturating_add(o.no_base_observation);
    }
}

/// The measurements of one epoch and the observations that gave none.
#[derive(Clone, Debug)]
pub struct EpochMeasurements {
    /// SD when a base was given, else UD.
    pub mode: Mode,
    /// One per usable rover observation, in the rover's order.
    pub measurements: heapless::Vec<Measurement, MAX_SATS>,
    /// Why the other observations were dropped.
    pub rejections: Rejections,
}

impl EpochMeasurements {
    /// No measurements (`const`, for a firmware `static`).
    pub const EMPTY: EpochMeasurements = EpochMeasurements {
        mode: Mode::Undifferenced,
        measurements: heapless::Vec::new(),
        rejections: Rejections { missing_ephemeris: 0, stale_ephemeris: 0, unhealthy: 0, invalid_ephemeris: 0, implausible_code: 0, no_base_observation: 0 },
    };
}

/// Forms the epoch's measurements: SD against `base` when given, UD otherwise.
pub fn measurements(rover: &ObsEpoch, base: Option<&Base<'_>>, ephemerides: &[Ephemeris]) -> EpochMeasurements {
    let mut out = EpochMeasurements::EMPTY;
    measurements_into(rover, base, ephemerides, &mut GlonassSteps::new(), &mut out);
    out
}

/// [`measurements`] written into `out` (no stack copy on the MCU), GLONASS orbits integrated
/// with `kept` ([`GlonassSteps`]: the same measurements, fewer steps).
pub fn measurements_into(rover: &ObsEpoch, base: Option<&Base<'_>>, ephemerides: &[Ephemeris], kept: &mut GlonassSteps, out: &mut EpochMeasurements) {
    out.mode = if base.is_some() { Mode::SingleDifferenced } else { Mode::Undifferenced };
    out.measurements.clear();
    out.rejections = Rejections::default();
    for obs in &rover.observations {
        let result = select(ephemerides, obs.sat, rover.time).map_err(MeasurementError::from).and_then(|eph| match base {
            None => undifferenced(obs, rover.time, eph, kept),
            Some(b) => {
                let base_obs = b.epoch.find(obs.sat).ok_or(MeasurementError::NoBaseObservation)?;
                single_differenced(obs, rover.time, base_obs, b.epoch.time, &b.position, eph, kept)
            }
        });
        match result {
            // Capacity equals the rover epoch's, so this push cannot fail.
            Ok(m) => {
                let _ = out.measurements.push(m);
            }
            Err(e) => out.rejections.count(e),
        }
    }
}

/// The initial fix of one epoch.
#[derive(Clone, Debug)]
pub struct InitialFix {
    /// Measurements that entered the fit (aligned with `pvt.sats`).
    pub epoch: EpochMeasurements,
    /// Position, clocks, velocity and per-measurement fit.
    pub pvt: Pvt,
    /// Time of the solution: the rover tag corrected by the receiver clock (GPS time).
    pub time: GpsTime,
    /// The rover epoch's time tag.
    pub rover_tag: GpsTime,
}

impl InitialFix {
    /// No fix (`const`, for a firmware `static`).
    pub const EMPTY: InitialFix = InitialFix { epoch: EpochMeasurements::EMPTY, pvt: Pvt::EMPTY, time: GpsTime::ORIGIN, rover_tag: GpsTime::ORIGIN };
}

/// Why an epoch has no initial fix.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct InitialFixError {
    /// The solver's reason.
    pub solve: SolveError,
    /// Observations that gave no measurement.
    pub rejections: Rejections,
}

/// Solves the initial fix of one rover epoch.
///
/// `klobuchar` is used in UD mode only; `initial` seeds the solver (previous position).
pub fn solve_epoch(
    rover: &ObsEpoch,
    base: Option<&Base<'_>>,
    ephemerides: &[Ephemeris],
    klobuchar: &Klobuchar,
    cfg: &SolverConfig,
    initial: Option<Vec3>,
) -> Result<InitialFix, InitialFixError> {
    let mut fix = InitialFix::EMPTY;
    solve_epoch_into(rover, base, ephemerides, klobuchar, cfg, initial, &mut GlonassSteps::new(), &mut fix).map(|()| fix)
}

/// [`solve_epoch`] written into `out` (no stack copy on the MCU), GLONASS orbits integrated
/// with `kept` ([`measurements_into`]); after an error `out` holds the measurements but no
/// meaningful solution.
#[allow(clippy::too_many_arguments)]
pub fn solve_epoch_into(
    rover: &ObsEpoch,
    base: Option<&Base<'_>>,
    ephemerides: &[Ephemeris],
    klobuchar: &Klobuchar,
    cfg: &SolverConfig,
    initial: Option<Vec3>,
    kept: &mut GlonassSteps,
    out: &mut InitialFix,
) -> Result<(), InitialFixError> {
    measurements_into(rover, base, ephemerides, kept, &mut out.epoch);
    let epoch = &out.epoch;
    let atmosphere = Atmosphere { klobuchar: *klobuchar, tow: rover.time.tow() };
    let atmosphere = (epoch.mode == Mode::Undifferenced).then_some(&atmosphere);
    solve_into(&epoch.measurements, atmosphere, cfg, initial, &mut out.pvt).map_err(|solve| InitialFixError { solve, rejections: epoch.rejections })?;
    let clock = receiver_clock(&epoch.measurements, &out.pvt);
    (out.time, out.rover_tag) = (rover.time.add_seconds(-clock / SPEED_OF_LIGHT), rover.time);
    Ok(())
}

/// The rover's absolute clock (m) for time-tagging: the first constellation's clock, plus in
/// SD mode the base clock carried in the measurements' base offsets (median).
fn receiver_clock(meas: &[Measurement], pvt: &Pvt) -> f64 {
    for k in 0..CONSTELLATIONS {
        let Some(Some(clock)) = pvt.clocks.get(k).copied() else { continue };
        let mut offsets = [0.0; MAX_SATS];
        let mut n = 0;
        for m in meas.iter().filter(|m| m.sat.constellation.index() == k) {
            if let Some(slot) = offsets.get_mut(n) {
                *slot = m.base_offset;
                n += 1;
            }
        }
        let offsets = offsets.get_mut(..n).unwrap_or(&mut []);
        offsets.sort_unstable_by(|a, b| a.total_cmp(b));
        return clock + offsets.get(n / 2).copied().unwrap_or(0.0);
    }
    0.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gnss::observables::Observation;
    use crate::gnss::satellite::{Constellation, SatId};
    use crate::gnss::selftest::reference_ephemeris;

    #[test]
    fn rejections_are_counted_by_reason() {
        let eph = [Ephemeris::Kepler(reference_ephemeris())];
        let t = GpsTime::new(2114, 7000.0);
        let g21 = Observation { sat: reference_ephemeris().sat, code: 2.1e7, doppler: None, cn0: Some(40.0) };
        let g05 = Observation { sat: SatId { constellation: Constellation::Gps, prn: 5 }, ..g21 };
        let bad = Observation { code: 5.0, ..g21 };
        let mut rover = ObsEpoch::new(t);
        rover.push(g21).unwrap();
        rover.push(g05).unwrap();
        let ud = measurements(&rover, None, &eph);
        assert_eq!(ud.mode, Mode::Undifferenced);
        assert_eq!((ud.measurements.len(), ud.rejections.missing_ephemeris), (1, 1));
        // SD: the base does not see G21.
        let base_epoch = ObsEpoch::new(t);
        let base = Base { epoch: &base_epoch, position: Vec3::new(-2_430_697.6, -4_704_189.1, 3_544_329.1) };
        let sd = measurements(&rover, Some(&base), &eph);
        assert_eq!(sd.mode, Mode::SingleDifferenced);
        assert_eq!((sd.measurements.len(), sd.rejections.no_base_observation), (0, 1));
        let mut wrong = ObsEpoch::new(t);
        wrong.push(bad).unwrap();
        assert_eq!(measurements(&wrong, None, &eph).rejections.implausible_code, 1);
        let late = ObsEpoch { time: GpsTime::new(2114, 30_000.0), ..rover.clone() };
        assert_eq!(measurements(&late, None, &eph).rejections.stale_ephemeris, 1);
        // Two measurements cannot give a fix: the solver's reason comes back with the counts.
        let err = solve_epoch(&rover, None, &eph, &Klobuchar::DEFAULT, &SolverConfig::default(), None).unwrap_err();
        assert!(matches!(err.solve, SolveError::TooFewSatellites { used: 1, .. }));
        assert_eq!(err.rejections.missing_ephemeris, 1);
    }
}
