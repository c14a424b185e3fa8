//! Raw observations of one epoch and the ranging observables the solver fits: undifferenced
//! (UD) or single-differenced against a base station (SD).
//!
//! Both are written as one [`Measurement`] with the same model, so the solver does not care
//! about the mode:
//! - `code = ρ(sat, x) + c·δt_k [+ I + T in UD]`, ρ with the Sagnac term, `k` the constellation;
//! - `range_rate = u·(v_sat − v) + c·δṫ`.
//!
//! UD: `code = P + c·dts`, `range_rate = −λD + c·ḋts`.
//! SD: `code = (P_r + c·dts_r) − (P_b + c·dts_b − ρ_b)`, the base's geometric range removed;
//! atmosphere and orbit errors cancel, `δt_k` becomes the rover−base clock difference.

use crate::ephemeris::{Ephemeris, EphemerisError, SatState};
use crate::geometry::range_with_sagnac;
use crate::satellite::{carrier_frequency, SatId};
use crate::time::GpsTime;
use crate::{Vec3, MAX_SATS, SPEED_OF_LIGHT};

/// One satellite's raw main-frequency observation in one epoch.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Observation {
    /// Satellite.
    pub sat: SatId,
    /// Pseudorange (m).
    pub code: f64,
    /// Doppler (Hz), positive when the satellite approaches.
    pub doppler: Option<f64>,
    /// Carrier-to-noise density (dB-Hz).
    pub cn0: Option<f64>,
}

/// All observations of one receiver at one epoch (receiver time tag, GPS time scale).
#[derive(Clone, Debug, PartialEq)]
pub struct ObsEpoch {
    /// Receiver time tag of the measurements.
    pub time: GpsTime,
    /// One entry per satellite, at most [`MAX_SATS`].
    pub observations: heapless::Vec<Observation, MAX_SATS>,
}

/// The epoch already holds [`MAX_SATS`] observations.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CapacityExceeded;

impl ObsEpoch {
    /// No observations at [`GpsTime::ORIGIN`] (`const`, for a firmware `static`).
    pub const EMPTY: ObsEpoch = ObsEpoch { time: GpsTime::ORIGIN, observations: heapless::Vec::new() };

    /// An epoch without observations.
    pub fn new(time: GpsTime) -> ObsEpoch {
        ObsEpoch { time, observations: heapless::Vec::new() }
    }

    /// Adds an observation; a second one of the same satellite replaces the first.
    pub fn push(&mut self, obs: Observation) -> Result<(), CapacityExceeded> {
        if let Some(existing) = self.observations.iter_mut().find(|o| o.sat == obs.sat) {
            *existing = obs;
            return Ok(());
        }
        self.observations.push(obs).map_err(|_| CapacityExceeded)
    }

    /// The observation of `sat`, if any.
    pub fn find(&self, sat: SatId) -> Option<&Observation> {
        self.observations.iter().find(|o| o.sat == sat)
    }
}

/// A ranging measurement ready for the solver (see the module documentation for its model).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Measurement {
    /// Satellite.
    pub sat: SatId,
    /// Satellite position at transmission (m, ECEF of the transmission time).
    pub sat_pos: Vec3,
    /// Satellite velocity (m/s).
    pub sat_vel: Vec3,
    /// Code observable (m).
    pub code: f64,
    /// Range-rate observable (m/s), when a Doppler is available (both receivers in SD).
    pub range_rate: Option<f64>,
    /// Rover C/N0 (dB-Hz).
    pub cn0: Option<f64>,
    /// Base C/N0 (dB-Hz), SD mode only.
    pub base_cn0: Option<f64>,
    /// Carrier frequency (Hz), for the ionosphere and the Doppler wavelength.
    pub frequency: f64,
    /// Code noise (m) to use instead of the C/N0-elevation model (excluded tokens, MAPA).
    pub code_sigma: Option<f64>,
    /// SD mode: the base term removed from the code, `P_b + c·dts_b − ρ_b` (m): the base
    /// receiver clock plus the common atmosphere. 0 in UD mode.
    pub base_offset: f64,
}

/// Why an observation gave no measurement.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MeasurementError {
    /// No usable ephemeris.
    Ephemeris(EphemerisError),
    /// Pseudorange outside 1e6 .. 1e8 m (or not finite).
    ImplausibleCode,
    /// SD mode: the base did not observe the satellite.
    NoBaseObservation,
}

impl From<EphemerisError> for MeasurementError {
    fn from(e: EphemerisError) -> Self {
        MeasurementError::Ephemeris(e)
    }
}

/// The satellite state at the transmission time of a signal received at receiver time tag
/// `t_rx` with pseudorange `code` (the receiver clock cancels: `t_rx − P/c` is the
/// satellite's transmission time by its own clock).
pub fn transmission_state(eph: &Ephemeris, t_rx: GpsTime, code: f64) -> Result<SatState, MeasurementError> {
    if !(code.is_finite() && (1e6..1e8).contains(&code)) {
        return Err(MeasurementError::ImplausibleCode);
    }
    let t_sv = t_rx.add_seconds(-code / SPEED_OF_LIGHT);
    let clock_bias = eph.clock_bias_at(t_sv)?;
    Ok(eph.state_at(t_sv.add_seconds(-clock_bias))?)
}

fn range_rate(obs: &Observation, frequency: f64, state: &SatState) -> Option<f64> {
    obs.doppler
        .filter(|d| d.is_finite())
        .map(|d| -d * SPEED_OF_LIGHT / frequency + SPEED_OF_LIGHT * state.clock_drift)
}

/// Undifferenced measurement of one rover observation.
pub fn undifferenced(obs: &Observation, t_rx: GpsTime, eph: &Ephemeris) -> Result<Measurement, MeasurementError> {
    let state = transmission_state(eph, t_rx, obs.code)?;
    let frequency = carrier_frequency(obs.sat.constellation, eph.glonass_channel());
    Ok(Measurement {
        sat: obs.sat,
        sat_pos: state.pos,
        sat_vel: state.vel,
        code: obs.code + SPEED_OF_LIGHT * state.clock_bias,
        range_rate: range_rate(obs, frequency, &state),
        cn0: obs.cn0,
        base_cn0: None,
        frequency,
        code_sigma: None,
        base_offset: 0.0,
    })
}

/// Single-differenced measurement: rover observation minus the base's observation of the same
/// satellite (base epoch tagged `t_base`, surveyed position `base_pos`), base geometry removed.
pub fn single_differenced(
    rover: &Observation,
    t_rover: GpsTime,
    base: &Observation,
    t_base: GpsTime,
    base_pos: &Vec3,
    eph: &Ephemeris,
) -> Result<Measurement, MeasurementError> {
    let ud = undifferenced(rover, t_rover, eph)?;
    let base_ud = undifferenced(base, t_base, eph)?;
    let (base_range, base_los) = range_with_sagnac(&base_ud.sat_pos, base_pos);
    let base_rate = base_ud.range_rate.map(|rr| rr - base_los.dot(&base_ud.sat_vel));
    let base_offset = base_ud.code - base_range;
    Ok(Measurement {
        code: ud.code - base_offset,
        base_offset,
        range_rate: ud.range_rate.zip(base_rate).map(|(r, b)| r - b),
        base_cn0: base.cn0,
        ..ud
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::selftest::reference_ephemeris as ucr_g21;
    use crate::satellite::Constellation;

    fn obs(code: f64) -> Observation {
        Observation {
            sat: SatId { constellation: Constellation::Gps, prn: 21 },
            code,
            doppler: Some(-798.468),
            cn0: Some(46.0),
        }
    }

    #[test]
    fn epochs_keep_one_observation_per_satellite_and_refuse_overflow() {
        let mut e = ObsEpoch::new(GpsTime::new(2114, 0.0));
        e.push(obs(2e7)).unwrap();
        e.push(obs(2.1e7)).unwrap();
        assert_eq!(e.observations.len(), 1);
        assert_eq!(e.find(obs(0.0).sat).map(|o| o.code), Some(2.1e7));
        for prn in 1..=32 {
            for c in [Constellation::Gps, Constellation::Galileo] {
                let sat = SatId { constellation: c, prn };
                let _ = e.push(Observation { sat, ..obs(2e7) });
            }
        }
        let extra = SatId { constellation: Constellation::BeiDou, prn: 40 };
        assert_eq!(e.push(Observation { sat: extra, ..obs(2e7) }), Err(CapacityExceeded));
    }

    #[test]
    fn single_difference_of_a_zero_baseline_is_the_geometric_range() {
        // Rover and base on the same point, same receiver: SD code = geometric range + 0 clock.
        let eph = Ephemeris::Kepler(ucr_g21());
        let t = GpsTime::new(2114, 5783.994);
        let pos = Vec3::new(-2_430_697.636, -4_704_189.056, 3_544_329.070);
        let o = obs(19_069_484.695);
        let m = single_differenced(&o, t, &o, t, &pos, &eph).unwrap();
        let (range, _) = range_with_sagnac(&m.sat_pos, &pos);
        assert!((m.code - range).abs() < 1e-6);
        assert!(m.range_rate.is_some_and(|rr| rr.is_finite()));
        assert_eq!(m.base_cn0, Some(46.0));
    }

    #[test]
    fn implausible_codes_are_refused() {
        let eph = Ephemeris::Kepler(ucr_g21());
        let t = GpsTime::new(2114, 5783.994);
        for bad in [0.0, f64::NAN, 3e8] {
            assert_eq!(undifferenced(&obs(bad), t, &eph), Err(MeasurementError::ImplausibleCode));
        }
        let late = GpsTime::new(2114, 50_000.0);
        assert_eq!(
            undifferenced(&obs(2e7), late, &eph),
            Err(MeasurementError::Ephemeris(EphemerisError::Stale))
        );
    }
}
