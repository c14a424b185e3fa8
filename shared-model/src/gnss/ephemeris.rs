//! Broadcast ephemerides to satellite position, velocity and clock.
//!
//! - GPS, Galileo and BeiDou: Keplerian elements with harmonic corrections (IS-GPS-200,
//!   Galileo OS SIS ICD, BDS-SIS-ICD), BeiDou GEO satellites through their −5° inclined frame;
//!   clock polynomial, relativistic eccentricity term and the group delay of the main signal.
//! - GLONASS: PZ-90 state vector integrated with 4th-order Runge-Kutta under J2, Earth rotation
//!   and the broadcast luni-solar acceleration (GLONASS ICD 5.1, A.3.1.2).
//!
//! Positions are ECEF at the time of transmission (no Earth rotation during flight applied);
//! every time is GPS time.

use crate::gnss::satellite::{Constellation, SatId};
use crate::gnss::time::GpsTime;
use crate::{Vec3, SPEED_OF_LIGHT};

/// Errors of ephemeris evaluation and selection.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EphemerisError {
    /// No ephemeris for the satellite at all.
    Missing,
    /// The nearest ephemeris is further from the requested time than its validity.
    Stale,
    /// The only ephemerides available are flagged unhealthy.
    Unhealthy,
    /// Elements that cannot describe an orbit (zero semi-major axis, e ≥ 1, non-finite...).
    InvalidElements,
}

/// Satellite state from an ephemeris.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SatState {
    /// ECEF position (m) at the evaluation time.
    pub pos: Vec3,
    /// ECEF velocity (m/s).
    pub vel: Vec3,
    /// Satellite clock offset (s) for the main signal: polynomial + relativity − group delay.
    pub clock_bias: f64,
    /// Satellite clock drift (s/s).
    pub clock_drift: f64,
}

/// Keplerian broadcast ephemeris (GPS LNAV, Galileo I/NAV, BeiDou D1/D2).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KeplerEphemeris {
    /// Satellite.
    pub sat: SatId,
    /// Clock reference time (GPS time).
    pub toc: GpsTime,
    /// Ephemeris reference time (GPS time).
    pub toe: GpsTime,
    /// Ephemeris reference time as seconds of the constellation's own week (BDT for BeiDou).
    pub toe_sow: f64,
    /// Clock bias (s), drift (s/s), drift rate (s/s²).
    pub af: [f64; 3],
    /// Issue of data (IODE / IODnav / AODE), for matching with corrections.
    pub iode: u16,
    /// Square root of the semi-major axis (m^½).
    pub sqrt_a: f64,
    /// Eccentricity.
    pub e: f64,
    /// Inclination at reference time (rad) and its rate (rad/s).
    pub i0: f64,
    /// Rate of inclination (rad/s).
    pub idot: f64,
    /// Longitude of ascending node at weekly epoch (rad).
    pub omega0: f64,
    /// Rate of right ascension (rad/s).
    pub omega_dot: f64,
    /// Argument of perigee (rad).
    pub omega: f64,
    /// Mean anomaly at reference time (rad).
    pub m0: f64,
    /// Mean motion difference (rad/s).
    pub delta_n: f64,
    /// Harmonic corrections: argument of latitude (rad).
    pub cuc: f64,
    /// Harmonic correction (rad).
    pub cus: f64,
    /// Harmonic corrections: orbit radius (m).
    pub crc: f64,
    /// Harmonic correction (m).
    pub crs: f64,
    /// Harmonic corrections: inclination (rad).
    pub cic: f64,
    /// Harmonic correction (rad).
    pub cis: f64,
    /// Group delay of the main signal (s): GPS TGD, Galileo BGD(E1,E5b), BeiDou TGD1.
    pub group_delay: f64,
    /// Health flag of the main signal.
    pub healthy: bool,
}

/// GLONASS broadcast ephemeris (PZ-90 state vector at `toe`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GlonassEphemeris {
    /// Satellite (slot number).
    pub sat: SatId,
    /// Reference time tb (GPS time).
    pub toe: GpsTime,
    /// Clock bias at `toe`, −τn (s), as broadcast in RINEX.
    pub clock_bias: f64,
    /// Relative frequency bias γn.
    pub relative_frequency_bias: f64,
    /// Position (m), velocity (m/s), luni-solar acceleration (m/s²), PZ-90 ECEF.
    pub pos: Vec3,
    /// Velocity (m/s).
    pub vel: Vec3,
    /// Luni-solar acceleration (m/s²).
    pub acc: Vec3,
    /// FDMA frequency channel number k (−7..=6).
    pub channel: i8,
    /// Health flag.
    pub healthy: bool,
}

/// Any broadcast ephemeris.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Ephemeris {
    /// GPS / Galileo / BeiDou.
    Kepler(KeplerEphemeris),
    /// GLONASS.
    Glonass(GlonassEphemeris),
}

const GPS_MU: f64 = 3.986_005e14;
const GAL_BDS_MU: f64 = 3.986_004_418e14;
const GPS_GAL_OMEGA_E: f64 = 7.292_115_146_7e-5;
const BDS_OMEGA_E: f64 = 7.292_115e-5;
const GLO_MU: f64 = 3.986_004_4e14;
const GLO_J2: f64 = 1.082_625_7e-3;
const GLO_RE: f64 = 6_378_136.0;
const GLO_OMEGA_E: f64 = 7.292_115e-5;
const GLO_STEP_S: f64 = 60.0;
/// sin and cos of −5°, the BeiDou GEO frame inclination.
const SIN_M5: f64 = -0.087_155_742_747_658_2;
const COS_M5: f64 = 0.996_194_698_091_745_6;
/// Step (s) for the numerical velocity of Keplerian orbits.
const VELOCITY_STEP_S: f64 = 1e-3;

impl Ephemeris {
    /// The satellite this ephemeris describes.
    pub fn sat(&self) -> SatId {
        match self {
            Ephemeris::Kepler(k) => k.sat,
            Ephemeris::Glonass(g) => g.sat,
        }
    }

    /// Reference time of the orbit.
    pub fn toe(&self) -> GpsTime {
        match self {
            Ephemeris::Kepler(k) => k.toe,
            Ephemeris::Glonass(g) => g.toe,
        }
    }

    /// Health flag of the main signal.
    pub fn healthy(&self) -> bool {
        match self {
            Ephemeris::Kepler(k) => k.healthy,
            Ephemeris::Glonass(g) => g.healthy,
        }
    }

    /// Largest |t − toe| (s) for which the ephemeris is used (RTKLIB's limits).
    pub fn max_age_s(&self) -> f64 {
        match self.sat().constellation {
            Constellation::Gps => 7200.0,
            Constellation::Galileo => 10_800.0,
            Constellation::BeiDou => 21_600.0,
            Constellation::Glonass => 1800.0,
        }
    }

    /// GLONASS FDMA channel (0 for CDMA systems).
    pub fn glonass_channel(&self) -> i8 {
        match self {
            Ephemeris::Kepler(_) => 0,
            Ephemeris::Glonass(g) => g.channel,
        }
    }

    /// Satellite state at GPS time `t` (the signal's transmission time).
    pub fn state_at(&self, t: GpsTime) -> Result<SatState, EphemerisError> {
        self.state_from(t, None)
    }

    /// [`Self::state_at`], a GLONASS orbit integrated from the step `kept` holds for this
    /// ephemeris, and its last whole step kept there for the next call: the same state, bit
    /// for bit ([`GlonassSteps`]).
    pub fn state_at_kept(&self, t: GpsTime, kept: &mut GlonassSteps) -> Result<SatState, EphemerisError> {
        self.state_from(t, Some(kept))
    }

    fn state_from(&self, t: GpsTime, kept: Option<&mut GlonassSteps>) -> Result<SatState, EphemerisError> {
        self.check_age(t)?;
        match self {
            Ephemeris::Kepler(k) => k.state_at(t),
            Ephemeris::Glonass(g) => g.state_at(t, kept),
        }
    }

    /// [`EphemerisError::Stale`] where `t` lies further from the reference time than
    /// [`Self::max_age_s`].
    fn check_age(&self, t: GpsTime) -> Result<(), EphemerisError> {
        if libm::fabs(t.diff(self.toe())) > self.max_age_s() {
            return Err(EphemerisError::Stale);
        }
        Ok(())
    }

    /// The state at the transmission time of a signal that left when the satellite's clock
    /// read `t_sv`, and that time (GPS time): `t_sv` less the clock bias there (the
    /// light-time iteration's first pass: Kepler solves only the eccentric anomaly, GLONASS
    /// integrates nothing), then the state there ([`Self::state_at_kept`]). Kepler's second
    /// eccentric anomaly starts from the first, a few microradians away.
    pub fn transmission_state(&self, t_sv: GpsTime, kept: &mut GlonassSteps) -> Result<(SatState, GpsTime), EphemerisError> {
        self.check_age(t_sv)?;
        match self {
            Ephemeris::Kepler(k) => {
                let first = k.eccentric_anomaly(t_sv, None)?;
                let t_tx = t_sv.add_seconds(-k.clock_bias(t_sv, first.sin));
                self.check_age(t_tx)?;
                Ok((k.state_with(t_tx, k.eccentric_anomaly(t_tx, Some(first))?)?, t_tx))
            }
            Ephemeris::Glonass(g) => {
                g.check()?;
                let t_tx = t_sv.add_seconds(-g.clock_bias(t_sv));
                Ok((self.state_at_kept(t_tx, kept)?, t_tx))
            }
        }
    }
}

/// Steps below this (rad) turn the sine and cosine by series ([`rotated_back`]).
const SERIES_STEP: f64 = 0.05;

/// `sin(x − step)` and `cos(x − step)` from `sin x` and `cos x` (`x − step` is `at`): the angle
/// difference with the step's sine and cosine from their Taylor series to the 7th / 8th power
/// for `|step| <` [`SERIES_STEP`] (truncation below 10⁻¹⁷), from `libm` at `at` otherwise.
/// The Newton steps of Kepler's equation shrink fast, so after the first one this costs a
/// few products instead of two trigonometric functions.
fn rotated_back(sin: f64, cos: f64, step: f64, at: f64) -> (f64, f64) {
    if libm::fabs(step) >= SERIES_STEP {
        return (libm::sin(at), libm::cos(at));
    }
    rotated_by_series(sin, cos, step)
}

/// `sin(x − step)` and `cos(x − step)` from `sin x` and `cos x` by the angle difference, the
/// step's sine and cosine from their series ([`rotated_back`]; `|step| <` [`SERIES_STEP`]).
fn rotated_by_series(sin: f64, cos: f64, step: f64) -> (f64, f64) {
    let d2 = step * step;
    let sin_step = step * (1.0 - d2 / 6.0 * (1.0 - d2 / 20.0 * (1.0 - d2 / 42.0)));
    let cos_step = 1.0 - d2 / 2.0 * (1.0 - d2 / 12.0 * (1.0 - d2 / 30.0 * (1.0 - d2 / 56.0)));
    (sin * cos_step - cos * sin_step, cos * cos_step + sin * sin_step)
}

/// An eccentric anomaly with its sine and cosine ([`KeplerEphemeris::eccentric_anomaly`]).
#[derive(Clone, Copy, Debug)]
struct Anomaly {
    e: f64,
    sin: f64,
    cos: f64,
}

/// A Keplerian orbit at one time, in its plane: the eccentric anomaly's sine and cosine, the harmonically
/// corrected radius and argument of latitude, the inclination's sine and cosine, and what the
/// velocity needs besides.
#[derive(Clone, Copy, Debug)]
struct Orbit {
    sin_e: f64,
    cos_e: f64,
    /// √(1 − e²).
    root: f64,
    sin2u: f64,
    cos2u: f64,
    /// Time from the ephemeris reference (s).
    tk: f64,
    r: f64,
    sin_u: f64,
    cos_u: f64,
    x: f64,
    y: f64,
    sin_i: f64,
    cos_i: f64,
}

impl KeplerEphemeris {
    fn constants(&self) -> (f64, f64) {
        match self.sat.constellation {
            Constellation::Gps => (GPS_MU, GPS_GAL_OMEGA_E),
            Constellation::Galileo => (GAL_BDS_MU, GPS_GAL_OMEGA_E),
            Constellation::BeiDou | Constellation::Glonass => (GAL_BDS_MU, BDS_OMEGA_E),
        }
    }

    /// The eccentric anomaly `E` (rad) at `t`, from Kepler's equation by Newton's method from
    /// the mean anomaly, or from `near` (another time's anomaly), with the `sin E` and `cos E`
    /// of its last iteration (within 1e-14 of `E`'s own: what the orbit and the relativistic
    /// clock term take, so they need no trigonometry of their own), carried from step to step
    /// by [`rotated_back`] (within about 10⁻¹⁵ of `libm`'s).
    fn eccentric_anomaly(&self, t: GpsTime, near: Option<Anomaly>) -> Result<Anomaly, EphemerisError> {
        let (mu, _) = self.constants();
        let a = self.sqrt_a * self.sqrt_a;
        if !(a > 1e6 && a < 1e9 && self.e >= 0.0 && self.e < 1.0) {
            return Err(EphemerisError::InvalidElements);
        }
        let tk = t.diff(self.toe);
        let n = libm::sqrt(mu / (a * a * a)) + self.delta_n;
        let m = self.m0 + n * tk;
        let mut anomaly = near.unwrap_or_else(|| Anomaly { e: m, sin: libm::sin(m), cos: libm::cos(m) });
        for _ in 0..30 {
            let step = (anomaly.e - self.e * anomaly.sin - m) / (1.0 - self.e * anomaly.cos);
            anomaly.e -= step;
            if libm::fabs(step) < 1e-14 {
                break;
            }
            (anomaly.sin, anomaly.cos) = rotated_back(anomaly.sin, anomaly.cos, step, anomaly.e);
        }
        Ok(anomaly)
    }

    /// IS-GPS-200's orbit at `t` up to the orbital-plane coordinates, whose eccentric anomaly
    /// is `anomaly`. The argument of latitude's sine and cosine by angle addition: the true
    /// anomaly's from `E`'s, plus the perigee's, doubled for the harmonic terms, and turned by
    /// the harmonic correction ([`rotated_by_series`]); `atan2` only where the correction is
    /// beyond the series (never for broadcast values, about 10⁻⁵ rad).
    fn orbit(&self, t: GpsTime, anomaly: Anomaly) -> Orbit {
        let Anomaly { sin: sin_e, cos: cos_e, .. } = anomaly;
        let a = self.sqrt_a * self.sqrt_a;
        let tk = t.diff(self.toe);
        let root = libm::sqrt(1.0 - self.e * self.e);
        let one_minus = 1.0 - self.e * cos_e;
        let (sin_nu, cos_nu) = (root * sin_e / one_minus, (cos_e - self.e) / one_minus);
        let (sin_w, cos_w) = (libm::sin(self.omega), libm::cos(self.omega));
        let (sin_phi, cos_phi) = (sin_nu * cos_w + cos_nu * sin_w, cos_nu * cos_w - sin_nu * sin_w);
        let (sin2u, cos2u) = (2.0 * sin_phi * cos_phi, cos_phi * cos_phi - sin_phi * sin_phi);
        let du = self.cus * sin2u + self.cuc * cos2u;
        let (sin_u, cos_u) = if libm::fabs(du) < SERIES_STEP {
            rotated_by_series(sin_phi, cos_phi, -du)
        } else {
            let u = libm::atan2(sin_phi, cos_phi) + du;
            (libm::sin(u), libm::cos(u))
        };
        let r = a * one_minus + self.crs * sin2u + self.crc * cos2u;
        let i = self.i0 + self.idot * tk + self.cis * sin2u + self.cic * cos2u;
        Orbit { sin_e, cos_e, root, sin2u, cos2u, tk, r, sin_u, cos_u, x: r * cos_u, y: r * sin_u, sin_i: libm::sin(i), cos_i: libm::cos(i) }
    }

    /// The sine and cosine of the orbit's node longitude at `tk` (s from the reference time)
    /// as [`Self::position`] and [`Self::velocity`] take it: in the Earth-fixed frame, or for
    /// a BeiDou GEO satellite in the frame its elements are given in.
    fn node(&self, tk: f64) -> (f64, f64) {
        let (_, omega_e) = self.constants();
        let node = if self.sat.is_beidou_geo() {
            self.omega0 + self.omega_dot * tk - omega_e * self.toe_sow
        } else {
            self.omega0 + (self.omega_dot - omega_e) * tk - omega_e * self.toe_sow
        };
        (libm::sin(node), libm::cos(node))
    }

    /// The ECEF position (m) of `o`, whose node's sine and cosine are `node` ([`Self::node`]).
    fn position(&self, o: &Orbit, (sin_o, cos_o): (f64, f64)) -> Result<Vec3, EphemerisError> {
        let (_, omega_e) = self.constants();
        let Orbit { tk, x, y, sin_i, cos_i, .. } = *o;
        let pos = if self.sat.is_beidou_geo() {
            let xg = x * cos_o - y * cos_i * sin_o;
            let yg = x * sin_o + y * cos_i * cos_o;
            let zg = y * sin_i;
            let (s, c) = (libm::sin(omega_e * tk), libm::cos(omega_e * tk));
            Vec3::new(xg * c + yg * s * COS_M5 + zg * s * SIN_M5, -xg * s + yg * c * COS_M5 + zg * c * SIN_M5, -yg * SIN_M5 + zg * COS_M5)
        } else {
            Vec3::new(x * cos_o - y * cos_i * sin_o, x * sin_o + y * cos_i * cos_o, y * sin_i)
        };
        if pos.iter().all(|v| v.is_finite()) {
            Ok(pos)
        } else {
            Err(EphemerisError::InvalidElements)
        }
    }

    /// The ECEF velocity (m/s) of a satellite at `o` and `pos` (its [`Self::position`] with
    /// the node `node`): the orbit's exact time derivative, term by term (the harmonic
    /// corrections, the inclination rate, the node's rate less the Earth's rotation); the
    /// BeiDou GEO frame's as a 1 ms difference of positions.
    fn velocity(&self, t: GpsTime, o: &Orbit, (sin_o, cos_o): (f64, f64), pos: &Vec3) -> Result<Vec3, EphemerisError> {
        let (mu, omega_e) = self.constants();
        if self.sat.is_beidou_geo() {
            let t_ahead = t.add_seconds(VELOCITY_STEP_S);
            let ahead = self.orbit(t_ahead, self.eccentric_anomaly(t_ahead, None)?);
            let ahead = self.position(&ahead, self.node(ahead.tk))?;
            return Ok((ahead - pos) / VELOCITY_STEP_S);
        }
        let Orbit { sin_e, cos_e, root, sin2u, cos2u, r, sin_u, cos_u, y, sin_i, cos_i, .. } = *o;
        let a = self.sqrt_a * self.sqrt_a;
        let one_minus = 1.0 - self.e * cos_e;
        let e_dot = (libm::sqrt(mu / (a * a * a)) + self.delta_n) / one_minus;
        let phi_dot = root * e_dot / one_minus;
        let u_dot = phi_dot * (1.0 + 2.0 * (self.cus * cos2u - self.cuc * sin2u));
        let r_dot = a * self.e * sin_e * e_dot + 2.0 * phi_dot * (self.crs * cos2u - self.crc * sin2u);
        let i_dot = self.idot + 2.0 * phi_dot * (self.cis * cos2u - self.cic * sin2u);
        let (x_dot, y_dot) = (r_dot * cos_u - r * u_dot * sin_u, r_dot * sin_u + r * u_dot * cos_u);
        let o_dot = self.omega_dot - omega_e;
        let vel = Vec3::new(
            x_dot * cos_o - y_dot * cos_i * sin_o + y * sin_i * sin_o * i_dot - pos.y * o_dot,
            x_dot * sin_o + y_dot * cos_i * cos_o - y * sin_i * cos_o * i_dot + pos.x * o_dot,
            y_dot * sin_i + y * cos_i * i_dot,
        );
        if vel.iter().all(|v| v.is_finite()) {
            Ok(vel)
        } else {
            Err(EphemerisError::InvalidElements)
        }
    }

    /// Clock bias (s) at `t` whose eccentric anomaly's sine is `sin_e`: polynomial, relativistic
    /// term, group delay.
    fn clock_bias(&self, t: GpsTime, sin_e: f64) -> f64 {
        let (mu, _) = self.constants();
        let dt = t.diff(self.toc);
        let relativity = -2.0 * libm::sqrt(mu) * self.sqrt_a * self.e * sin_e / (SPEED_OF_LIGHT * SPEED_OF_LIGHT);
        self.af[0] + self.af[1] * dt + self.af[2] * dt * dt + relativity - self.group_delay
    }

    fn state_at(&self, t: GpsTime) -> Result<SatState, EphemerisError> {
        self.state_with(t, self.eccentric_anomaly(t, None)?)
    }

    /// [`Self::state_at`] whose eccentric anomaly is `anomaly`.
    fn state_with(&self, t: GpsTime, anomaly: Anomaly) -> Result<SatState, EphemerisError> {
        let orbit = self.orbit(t, anomaly);
        let node = self.node(orbit.tk);
        let pos = self.position(&orbit, node)?;
        let vel = self.velocity(t, &orbit, node, &pos)?;
        let dt = t.diff(self.toc);
        Ok(SatState { pos, vel, clock_bias: self.clock_bias(t, orbit.sin_e), clock_drift: self.af[1] + 2.0 * self.af[2] * dt })
    }
}

/// Time derivative of the GLONASS state [x, y, z, vx, vy, vz] in PZ-90 (ECEF).
fn glonass_derivative(s: &[f64; 6], acc: &Vec3) -> [f64; 6] {
    let [x, y, z, vx, vy, vz] = *s;
    let r2 = x * x + y * y + z * z;
    let r3 = r2 * libm::sqrt(r2);
    let w2 = GLO_OMEGA_E * GLO_OMEGA_E;
    let a = 1.5 * GLO_J2 * GLO_MU * GLO_RE * GLO_RE / (r2 * r3);
    let b = 5.0 * z * z / r2;
    let c = -GLO_MU / r3 - a * (1.0 - b);
    [vx, vy, vz, (c + w2) * x + 2.0 * GLO_OMEGA_E * vy + acc.x, (c + w2) * y - 2.0 * GLO_OMEGA_E * vx + acc.y, (c - 2.0 * a) * z + acc.z]
}

fn axpy(s: &[f64; 6], k: &[f64; 6], h: f64) -> [f64; 6] {
    core::array::from_fn(|i| s.get(i).copied().unwrap_or(0.0) + h * k.get(i).copied().unwrap_or(0.0))
}

impl GlonassEphemeris {
    /// The elements are usable: a position outside the Earth, finite position and velocity.
    fn check(&self) -> Result<(), EphemerisError> {
        if self.pos.norm() < 1e7 || !self.pos.iter().chain(self.vel.iter()).all(|v| v.is_finite()) {
            return Err(EphemerisError::InvalidElements);
        }
        Ok(())
    }

    /// Clock bias (s) at `t`.
    fn clock_bias(&self, t: GpsTime) -> f64 {
        self.clock_bias + self.relative_frequency_bias * t.diff(self.toe)
    }

    /// The state at `t`: Runge-Kutta from the reference time in steps of [`GLO_STEP_S`] and a
    /// last, shorter one; from the whole step `kept` holds for this ephemeris where it lies on
    /// the way (the same steps would lead there), and the last whole step kept there.
    fn state_at(&self, t: GpsTime, kept: Option<&mut GlonassSteps>) -> Result<SatState, EphemerisError> {
        self.check()?;
        let dt = t.diff(self.toe);
        let start = [self.pos.x, self.pos.y, self.pos.z, self.vel.x, self.vel.y, self.vel.z];
        let (mut steps, mut s) = kept.as_deref().and_then(|k| k.on_the_way(self, dt)).unwrap_or((0, start));
        // Exact: `steps · 60` and the difference are multiples of `dt`'s last bit smaller than
        // `dt`, as the step-by-step subtraction of 60 s gives them.
        let mut remaining = dt - f64::from(steps) * GLO_STEP_S;
        let mut whole = (steps, s);
        while libm::fabs(remaining) > 1e-9 {
            let h = if remaining < 0.0 { -GLO_STEP_S.min(-remaining) } else { GLO_STEP_S.min(remaining) };
            let k1 = glonass_derivative(&s, &self.acc);
            let k2 = glonass_derivative(&axpy(&s, &k1, h / 2.0), &self.acc);
            let k3 = glonass_derivative(&axpy(&s, &k2, h / 2.0), &self.acc);
            let k4 = glonass_derivative(&axpy(&s, &k3, h), &self.acc);
            s = core::array::from_fn(|i| {
                let k = |v: &[f64; 6]| v.get(i).copied().unwrap_or(0.0);
                k(&s) + h / 6.0 * (k(&k1) + 2.0 * k(&k2) + 2.0 * k(&k3) + k(&k4))
            });
            remaining -= h;
            if libm::fabs(h) == GLO_STEP_S {
                steps += if h < 0.0 { -1 } else { 1 };
                whole = (steps, s);
            }
        }
        if let Some(kept) = kept {
            kept.keep(self, whole);
        }
        let [x, y, z, vx, vy, vz] = s;
        Ok(SatState { pos: Vec3::new(x, y, z), vel: Vec3::new(vx, vy, vz), clock_bias: self.clock_bias(t), clock_drift: self.relative_frequency_bias })
    }
}

/// GLONASS orbits [`GlonassSteps`] keeps at once.
pub const GLONASS_KEPT_ORBITS: usize = 16;

/// The GLONASS orbits' Runge-Kutta states at whole steps from their ephemerides' reference
/// times, kept between evaluations ([`Ephemeris::state_at_kept`]). The state after `k` steps
/// of [`GLO_STEP_S`] is the same whatever time the integration is on its way to, so the next
/// epoch's evaluation starts from it instead of from the reference time and gives the same
/// bits: about one step an epoch instead of up to 30. One entry per ephemeris, at most
/// [`GLONASS_KEPT_ORBITS`], the least recently kept replaced first.
#[derive(Clone, Debug)]
pub struct GlonassSteps {
    entries: [Option<KeptStep>; GLONASS_KEPT_ORBITS],
    /// Stamp of the latest [`Self::keep`].
    clock: u32,
}

/// One ephemeris' whole step: how many (negative backwards from the reference time), the
/// state after them, when it was kept.
#[derive(Clone, Copy, Debug)]
struct KeptStep {
    eph: GlonassEphemeris,
    steps: i32,
    state: [f64; 6],
    stamp: u32,
}

impl Default for GlonassSteps {
    fn default() -> Self {
        Self::new()
    }
}

impl GlonassSteps {
    /// Nothing kept (`const`, for a firmware `static`).
    pub const fn new() -> Self {
        GlonassSteps { entries: [None; GLONASS_KEPT_ORBITS], clock: 0 }
    }

    /// The step kept for `eph` when the integration to `dt` (s from its reference time) passes
    /// it: the same direction, no further than `dt`.
    fn on_the_way(&self, eph: &GlonassEphemeris, dt: f64) -> Option<(i32, [f64; 6])> {
        let e = self.entries.iter().flatten().find(|e| e.eph == *eph)?;
        let covered = f64::from(e.steps) * GLO_STEP_S;
        let on_the_way = if e.steps < 0 { dt <= covered } else { dt >= covered };
        on_the_way.then_some((e.steps, e.state))
    }

    /// Keeps `whole` (steps, state) for `eph`: in its entry, or in place of the least
    /// recently kept one.
    fn keep(&mut self, eph: &GlonassEphemeris, (steps, state): (i32, [f64; 6])) {
        self.clock = self.clock.wrapping_add(1);
        let entry = KeptStep { eph: *eph, steps, state, stamp: self.clock };
        let clock = self.clock;
        let age = |e: &Option<KeptStep>| e.as_ref().map_or(u32::MAX, |e| clock.wrapping_sub(e.stamp));
        let slot = self.entries.iter().position(|e| e.as_ref().is_some_and(|e| e.eph == *eph));
        let slot = slot.or_else(|| self.entries.iter().enumerate().max_by_key(|(_, e)| age(e)).map(|(i, _)| i));
        if let Some(e) = slot.and_then(|i| self.entries.get_mut(i)) {
            *e = Some(entry);
        }
    }
}

/// The ephemeris to use for `sat` at time `t`: the healthy one with the reference time
/// nearest `t`, within its validity.
pub fn select(ephemerides: &[Ephemeris], sat: SatId, t: GpsTime) -> Result<&Ephemeris, EphemerisError> {
    let mut any = false;
    let mut any_healthy = false;
    let mut best: Option<(&Ephemeris, f64)> = None;
    for eph in ephemerides.iter().filter(|e| e.sat() == sat) {
        any = true;
        if !eph.healthy() {
            continue;
        }
        any_healthy = true;
        let age = libm::fabs(t.diff(eph.toe()));
        if age <= eph.max_age_s() && best.is_none_or(|(_, a)| age < a) {
            best = Some((eph, age));
        }
    }
    match best {
        Some((eph, _)) => Ok(eph),
        None if !any => Err(EphemerisError::Missing),
        None if !any_healthy => Err(EphemerisError::Unhealthy),
        None => Err(EphemerisError::Stale),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gnss::selftest::reference_ephemeris as ucr_g21;

    #[test]
    fn gps_orbit_radius_and_speed_are_physical() {
        let eph = Ephemeris::Kepler(ucr_g21());
        let s = eph.state_at(GpsTime::new(2114, 7000.0)).unwrap();
        let r = s.pos.norm();
        assert!((r - 26_560e3).abs() < 700e3, "radius {r}");
        // ECEF speed of a GPS satellite is 3.0-4.0 km/s.
        assert!((2_500.0..4_200.0).contains(&s.vel.norm()));
        // Energy check: |v_inertial|² / 2 − μ/r = −μ/(2a) within the perturbations.
        let v_inertial = s.vel + Vec3::new(-GPS_GAL_OMEGA_E * s.pos.y, GPS_GAL_OMEGA_E * s.pos.x, 0.0);
        let a = 0.515_510_982_132e4f64.powi(2);
        let energy = v_inertial.norm_squared() / 2.0 - GPS_MU / r;
        assert!((energy + GPS_MU / (2.0 * a)).abs() / (GPS_MU / (2.0 * a)) < 1e-3);
        // The velocity is the derivative of the position (central difference over 1 s).
        let later = eph.state_at(GpsTime::new(2114, 7000.5)).unwrap();
        let earlier = eph.state_at(GpsTime::new(2114, 6999.5)).unwrap();
        assert!(((later.pos - earlier.pos) - s.vel).norm() < 0.01);
    }

    #[test]
    fn series_rotation_follows_libm_and_kepler_is_solved() {
        for i in 0..2000 {
            let x = -7.0 + i as f64 * 0.007;
            let step = ((i * 7919) % 1000) as f64 / 1000.0 * 0.1 - 0.05;
            let (s, c) = rotated_back(libm::sin(x), libm::cos(x), step, x - step);
            assert!((s - libm::sin(x - step)).abs() < 1e-15 && (c - libm::cos(x - step)).abs() < 1e-15, "x {x} step {step}");
        }
        // The eccentric anomaly solves Kepler's equation, with its sine and cosine, for
        // eccentricities up to QZSS's.
        for e in [0.0, 0.0002, 0.01, 0.075] {
            let eph = KeplerEphemeris { e, ..ucr_g21() };
            for sow in [3000.0, 7000.0, 11000.0] {
                let t = GpsTime::new(2114, sow);
                let anomaly = eph.eccentric_anomaly(t, None).unwrap();
                let a = eph.sqrt_a * eph.sqrt_a;
                let m = eph.m0 + (libm::sqrt(GPS_MU / (a * a * a)) + eph.delta_n) * t.diff(eph.toe);
                assert!((anomaly.e - e * libm::sin(anomaly.e) - m).abs() < 1e-13);
                assert!((anomaly.sin - libm::sin(anomaly.e)).abs() < 1e-13 && (anomaly.cos - libm::cos(anomaly.e)).abs() < 1e-13);
            }
        }
    }

    #[test]
    fn kepler_velocity_is_the_position_derivative() {
        // The analytic velocity against a 20 ms central difference of positions (its error is
        // below 1e-6 m/s), for GPS, for the same elements with exaggerated harmonic terms and
        // inclination rate, and for a BeiDou GEO (whose frame keeps a numerical velocity).
        let base = ucr_g21();
        let exaggerated = KeplerEphemeris { cus: 1e-5, cuc: -2e-5, crs: 300.0, crc: -200.0, cis: 3e-6, cic: -1e-6, idot: 1e-9, ..base };
        let geo = KeplerEphemeris { sat: SatId { constellation: Constellation::BeiDou, prn: 3 }, ..base };
        for eph in [base, exaggerated, geo] {
            let e = Ephemeris::Kepler(eph);
            for sow in [5000.0, 7000.0, 9100.0] {
                let s = e.state_at(GpsTime::new(2114, sow)).unwrap();
                let later = e.state_at(GpsTime::new(2114, sow + 0.01)).unwrap();
                let earlier = e.state_at(GpsTime::new(2114, sow - 0.01)).unwrap();
                let difference = (later.pos - earlier.pos) / 0.02;
                let tolerance = if eph.sat.is_beidou_geo() { 2e-3 } else { 1e-5 };
                assert!((difference - s.vel).norm() < tolerance, "{:?} at {sow}: {} m/s off", eph.sat, (difference - s.vel).norm());
            }
        }
    }

    #[test]
    fn stale_unhealthy_and_missing_are_distinguished() {
        let mut eph = ucr_g21();
        let list = [Ephemeris::Kepler(eph)];
        let sat = eph.sat;
        assert!(select(&list, sat, GpsTime::new(2114, 9000.0)).is_ok());
        assert_eq!(select(&list, sat, GpsTime::new(2114, 20_000.0)), Err(EphemerisError::Stale));
        let other = SatId { constellation: Constellation::Gps, prn: 1 };
        assert_eq!(select(&list, other, GpsTime::new(2114, 7200.0)), Err(EphemerisError::Missing));
        eph.healthy = false;
        let list = [Ephemeris::Kepler(eph)];
        assert_eq!(select(&list, sat, GpsTime::new(2114, 7200.0)), Err(EphemerisError::Unhealthy));
        assert_eq!(Ephemeris::Kepler(eph).state_at(GpsTime::new(2114, 30_000.0)), Err(EphemerisError::Stale));
    }

    #[test]
    fn invalid_elements_are_refused() {
        let mut eph = ucr_g21();
        eph.e = 1.5;
        assert_eq!(Ephemeris::Kepler(eph).state_at(eph.toe), Err(EphemerisError::InvalidElements));
        eph.e = 0.01;
        eph.sqrt_a = f64::NAN;
        assert_eq!(Ephemeris::Kepler(eph).state_at(eph.toe), Err(EphemerisError::InvalidElements));
    }

    /// R01, brdc1580.16g, 2016-06-06 00:15:00 UTC.
    fn glonass_r01() -> GlonassEphemeris {
        let toe = GpsTime::new(1900, 15.0 * 60.0 + 17.0 + 86_400.0);
        GlonassEphemeris {
            sat: SatId { constellation: Constellation::Glonass, prn: 1 },
            toe,
            clock_bias: -0.142_809_003_591e-3,
            relative_frequency_bias: 0.0,
            pos: Vec3::new(-0.655_342_626_953e4, 0.226_091_289_062e5, 0.985_101_660_156e4) * 1e3,
            vel: Vec3::new(-0.518_354_415_894, 0.124_916_648_865e1, -0.321_309_471_130e1) * 1e3,
            acc: Vec3::new(-0.931_322_574_616e-9, -0.279_396_772_385e-8, 0.0) * 1e3,
            channel: 1,
            healthy: true,
        }
    }

    #[test]
    fn kept_glonass_steps_give_the_same_states_bit_for_bit() {
        // More ephemerides than the kept orbits (the least recently kept replaced), each at
        // times running forward and backward across its reference time, whole multiples of
        // the step among them, and jumps back: every state equals the one integrated from the
        // reference time, bit for bit.
        let ephs: [Ephemeris; GLONASS_KEPT_ORBITS + 3] = core::array::from_fn(|i| {
            let r01 = glonass_r01();
            let sat = SatId { constellation: Constellation::Glonass, prn: i as u8 + 1 };
            Ephemeris::Glonass(GlonassEphemeris { sat, pos: r01.pos * (1.0 + i as f64 * 1e-3), ..r01 })
        });
        let mut offsets: std::vec::Vec<f64> = (-1790..=1790).step_by(7).map(|s| f64::from(s) + 0.3).collect();
        offsets.extend([120.0, 60.0, 0.0, -60.0, -59.9, 1e-10, 1799.0, 3.5, -1799.0, -3.5, 600.0, 600.0, -130.0, 1700.0, 125.0, -61.0, 61.0]);
        let mut kept = GlonassSteps::new();
        let mut resumed = 0;
        for (k, dt) in offsets.iter().enumerate() {
            for (i, e) in ephs.iter().enumerate().filter(|(i, _)| (k + i) % 3 != 0) {
                let t = e.toe().add_seconds(*dt);
                let before = kept.entries.iter().flatten().any(|x| Ephemeris::Glonass(x.eph) == *e);
                let fresh = e.state_at(t).unwrap();
                let from_kept = e.state_at_kept(t, &mut kept).unwrap();
                assert_eq!(format!("{fresh:?}"), format!("{from_kept:?}"), "ephemeris {i} at {dt} s");
                assert_eq!(fresh.pos.map(f64::to_bits), from_kept.pos.map(f64::to_bits));
                assert_eq!(fresh.vel.map(f64::to_bits), from_kept.vel.map(f64::to_bits));
                resumed += usize::from(before);
            }
        }
        // The kept steps were used, not bypassed.
        assert!(resumed > offsets.len(), "{resumed}");
    }

    #[test]
    fn glonass_integration_is_reversible_and_bounded() {
        let eph = glonass_r01();
        let toe = eph.toe;
        let e = Ephemeris::Glonass(eph);
        let s = e.state_at(toe.add_seconds(900.0)).unwrap();
        assert!((s.pos.norm() - 25_500e3).abs() < 200e3);
        // Integrating 900 s forward and then back returns to the broadcast state.
        let back = GlonassEphemeris { toe: toe.add_seconds(900.0), pos: s.pos, vel: s.vel, ..eph };
        let s0 = Ephemeris::Glonass(back).state_at(toe).unwrap();
        assert!((s0.pos - eph.pos).norm() < 1e-3, "{}", (s0.pos - eph.pos).norm());
        assert_eq!(e.state_at(toe.add_seconds(1801.0)), Err(EphemerisError::Stale));
    }
}
