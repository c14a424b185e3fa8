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

use crate::gnss::ephemeris::{Ephemeris, EphemerisError, GlonassSteps, SatState};
use crate::gnss::geometry::range_with_sagnac;
use crate::gnss::satellite::{carrier_frequency, SatId};
use crate::gnss::time::GpsTime;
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
    /// Observations of further satellites that did not fit (counted, not kept).
    pub dropped: u16,
    /// Observations refused by the decoder for a pseudorange outside [`PLAUSIBLE_CODE_M`].
    pub implausible: u16,
}

/// The epoch already holds [`MAX_SATS`] observations.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CapacityExceeded;

impl ObsEpoch {
    /// No observations at [`GpsTime::ORIGIN`] (`const`, for a firmware `static`).
    pub const EMPTY: ObsEpoch = ObsEpoch { time: GpsTime::ORIGIN, observations: heapless::Vec::new(), dropped: 0, implausible: 0 };

    /// An epoch without observations.
    pub fn new(time: GpsTime) -> ObsEpoch {
        ObsEpoch { time, observations: heapless::Vec::new(), dropped: 0, implausible: 0 }
    }

    /// Empties the epoch in place and gives it the time `time`.
    pub fn restart(&mut self, time: GpsTime) {
        (self.time, self.dropped, self.implausible) = (time, 0, 0);
        self.observations.clear();
    }

    /// Adds an observation; a second one of the same satellite replaces the first. Beyond
    /// [`MAX_SATS`] satellites it is counted in [`ObsEpoch::dropped`] and refused.
    pub fn push(&mut self, obs: Observation) -> Result<(), CapacityExceeded> {
        if let Some(existing) = self.observations.iter_mut().find(|o| o.sat == obs.sat) {
            *existing = obs;
            return Ok(());
        }
        self.observations.push(obs).map_err(|_| {
            self.dropped = self.dropped.saturating_add(1);
            CapacityExceeded
        })
    }

    /// The observation of `sat`, if any.
    pub fn find(&self, sat: SatId) -> Option<&Observation> {
        self.observations.iter().find(|o| o.sat == sat)
    }
}

/// Pseudoranges a GNSS signal can have (m): 1 000 to 100 000 km, which covers every orbit
/// (MEO about 20 000 km, GEO/IGSO about 36 000 km) and any receiver clock offset a receiver
/// keeps.
pub const PLAUSIBLE_CODE_M: core::ops::Range<f64> = 1e6..1e8;

/// Whether `code` is a pseudorange a GNSS signal can have ([`PLAUSIBLE_CODE_M`]).
pub fn plausible_code(code: f64) -> bool {
    PLAUSIBLE_CODE_M.contains(&code)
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
/// satellite's transmission time by its own clock); GLONASS orbits integrated with `kept`
/// ([`Ephemeris::state_at_kept`]).
pub fn transmission_state(eph: &Ephemeris, t_rx: GpsTime, code: f64, kept: &mut GlonassSteps) -> Result<SatState, MeasurementError> {
    transmission(eph, t_rx, code, kept).map(|(state, _)| state)
}

/// [`transmission_state`] with the transmission time (GPS time).
fn transmission(eph: &Ephemeris, t_rx: GpsTime, code: f64, kept: &mut GlonassSteps) -> Result<(SatState, GpsTime), MeasurementError> {
    Ok(eph.transmission_state(signal_sent(t_rx, code)?, kept)?)
}

/// `t_rx − code / c`: when the signal left by the satellite's clock; refuses an implausible
/// pseudorange.
fn signal_sent(t_rx: GpsTime, code: f64) -> Result<GpsTime, MeasurementError> {
    if !plausible_code(code) {
        return Err(MeasurementError::ImplausibleCode);
    }
    Ok(t_rx.add_seconds(-code / SPEED_OF_LIGHT))
}

/// Transmission times of the same satellite's signals to two receivers closer than this (s)
/// share one orbit evaluation ([`transmission_near`]).
const SHARED_ORBIT_S: f64 = 0.01;

/// The state at the transmission time of a signal received at `t_rx` with pseudorange `code`,
/// from the same satellite's state `near` at transmission time `t_near` (another receiver's
/// signal, within [`SHARED_ORBIT_S`]): position, clock moved along the velocity and drift —
/// the position off by half the acceleration times the time difference squared (below
/// 0.03 mm at 10 ms, a micrometre at the 2 ms of a receiver clock offset), the clock by the
/// relativistic term's rate that the drift leaves out (below 1e-11 s/s: 6 µm of range at
/// 2 ms) — instead of
/// a second orbit evaluation; the full evaluation for signals further apart.
fn transmission_near(
    eph: &Ephemeris,
    near: &SatState,
    t_near: GpsTime,
    t_rx: GpsTime,
    code: f64,
    kept: &mut GlonassSteps,
) -> Result<SatState, MeasurementError> {
    let t_sv = signal_sent(t_rx, code)?;
    let dt = t_sv.add_seconds(-(near.clock_bias + near.clock_drift * t_sv.diff(t_near))).diff(t_near);
    if libm::fabs(dt) > SHARED_ORBIT_S {
        return transmission_state(eph, t_rx, code, kept);
    }
    Ok(SatState { pos: near.pos + near.vel * dt, vel: near.vel, clock_bias: near.clock_bias + near.clock_drift * dt, clock_drift: near.clock_drift })
}

fn range_rate(obs: &Observation, frequency: f64, state: &SatState) -> Option<f64> {
    obs.doppler.filter(|d| d.is_finite()).map(|d| -d * SPEED_OF_LIGHT / frequency + SPEED_OF_LIGHT * state.clock_drift)
}

/// Undifferenced measurement of one rover observation (GLONASS orbits integrated with
/// `kept`).
pub fn undifferenced(obs: &Observation, t_rx: GpsTime, eph: &Ephemeris, kept: &mut GlonassSteps) -> Result<Measurement, MeasurementError> {
    Ok(measurement(obs, eph, &transmission_state(eph, t_rx, obs.code, kept)?))
}

/// The undifferenced measurement of `obs` whose satellite was at `state` when it sent it.
fn measurement(obs: &Observation, eph: &Ephemeris, state: &SatState) -> Measurement {
    let frequency = carrier_frequency(obs.sat.constellation, eph.glonass_channel());
    Measurement {
        sat: obs.sat,
        sat_pos: state.pos,
        sat_vel: state.vel,
        code: obs.code + SPEED_OF_LIGHT * state.clock_bias,
        range_rate: range_rate(obs, frequency, state),
        cn0: obs.cn0,
        base_cn0: None,
        frequency,
        code_sigma: None,
        base_offset: 0.0,
    }
}

/// Single-differenced measurement: rover observation minus the base's observation of the same
/// satellite (base epoch tagged `t_base`, surveyed position `base_pos`), base geometry removed.
/// The base's satellite state comes from the rover's (`transmission_near`: the two signals
/// left the satellite within the receivers' clock offsets of each other). GLONASS orbits are
/// integrated with `kept`.
pub fn single_differenced(
    rover: &Observation,
    t_rover: GpsTime,
    base: &Observation,
    t_base: GpsTime,
    base_pos: &Vec3,
    eph: &Ephemeris,
    kept: &mut GlonassSteps,
) -> Result<Measurement, MeasurementError> {
    let (state, t_tx) = transmission(eph, t_rover, rover.code, kept)?;
    let ud = measurement(rover, eph, &state);
    let base_ud = measurement(base, eph, &transmission_near(eph, &state, t_tx, t_base, base.code, kept)?);
    let (base_range, base_los) = range_with_sagnac(&base_ud.sat_pos, base_pos);
    let base_rate = base_ud.range_rate.map(|rr| rr - base_los.dot(&base_ud.sat_vel));
    let base_offset = base_ud.code - base_range;
    Ok(Measurement { code: ud.code - base_offset, base_offset, range_rate: ud.range_rate.zip(base_rate).map(|(r, b)| r - b), base_cn0: base.cn0, ..ud })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gnss::satellite::Constellation;
    use crate::gnss::selftest::reference_ephemeris as ucr_g21;

    fn obs(code: f64) -> Observation {
        Observation { sat: SatId { constellation: Constellation::Gps, prn: 21 }, code, doppler: Some(-798.468), cn0: Some(46.0) }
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
    fn a_nearby_transmission_shares_the_orbit_within_a_micrometre() {
        // The base's signal left 0.1-9 ms (receiver clock offsets, other ranges) after the
        // rover's: the propagated state against a full evaluation; past 10 ms, the full one.
        let eph = Ephemeris::Kepler(ucr_g21());
        let t = GpsTime::new(2114, 5783.994);
        let kept = &mut GlonassSteps::new();
        let (near, t_near) = transmission(&eph, t, 19_069_484.695, kept).unwrap();
        for (offset_s, code) in [(1e-4, 19_069_400.0), (2e-3, 19_075_000.0), (9e-3, 19_060_000.0), (0.05, 19_069_484.695)] {
            let t_base = t.add_seconds(offset_s);
            let full = transmission_state(&eph, t_base, code, kept).unwrap();
            let shared = transmission_near(&eph, &near, t_near, t_base, code, kept).unwrap();
            let tolerance = if offset_s > SHARED_ORBIT_S { 0.0 } else { 1e-4 * (offset_s / 1e-2).powi(2) + 1e-7 };
            assert!((shared.pos - full.pos).norm() <= tolerance, "{offset_s} s: {} m", (shared.pos - full.pos).norm());
            // The drift leaves out the relativistic term's rate (below 1e-11 s/s): micrometres.
            let clock_tolerance = if offset_s > SHARED_ORBIT_S { 0.0 } else { 1e-11 * offset_s + 1e-17 };
            assert!((shared.clock_bias - full.clock_bias).abs() <= clock_tolerance, "{offset_s} s: {} s", (shared.clock_bias - full.clock_bias).abs());
        }
        assert_eq!(transmission_near(&eph, &near, t_near, t, 1.0, kept), Err(MeasurementError::ImplausibleCode));
    }

    #[test]
    fn single_difference_of_a_zero_baseline_is_the_geometric_range() {
        // Rover and base on the same point, same receiver: SD code = geometric range + 0 clock.
        let eph = Ephemeris::Kepler(ucr_g21());
        let t = GpsTime::new(2114, 5783.994);
        let pos = Vec3::new(-2_430_697.636, -4_704_189.056, 3_544_329.070);
        let o = obs(19_069_484.695);
        let m = single_differenced(&o, t, &o, t, &pos, &eph, &mut GlonassSteps::new()).unwrap();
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
            assert_eq!(undifferenced(&obs(bad), t, &eph, &mut GlonassSteps::new()), Err(MeasurementError::ImplausibleCode));
        }
        let late = GpsTime::new(2114, 50_000.0);
        assert_eq!(undifferenced(&obs(2e7), late, &eph, &mut GlonassSteps::new()), Err(MeasurementError::Ephemeris(EphemerisError::Stale)));
    }
}
