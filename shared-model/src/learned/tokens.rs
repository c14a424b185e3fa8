//! Tokens: what the network sees of one satellite in one epoch, computed from the initial fix.
//!
//! Contextual features: azimuth and elevation (deg), satellite identity (constellation +
//! number), GPS time, receiver velocity in ENU (m/s). Multipath indicators ([`MP_INDICATORS`]):
//! 1. rover C/N0 (dB-Hz);
//! 2. C/N0 ratio (dB): SD mode rover − base C/N0; UD mode (no base) the documented substitute
//!    rover C/N0 − [`Cn0Template`], a clear-sky C/N0-versus-elevation curve fitted on training
//!    data and shipped with the model;
//! 3. range-rate consistency (m/s): change of the code observable since the previous epoch
//!    divided by the time step, minus the mean Doppler range rate of both epochs;
//! 4. Doppler (range-rate) residual of the initial velocity fit (m/s);
//! 5. code residual of the initial position fit (m).
//!
//! Inclusion ranges ([`Exclusion`]): a token goes to the network only if azimuth ∈ ]0, 360],
//! elevation ∈ ]0, 90], C/N0 > 5, range-rate consistency and Doppler residual ∈ ]−10, 10[ \ {0},
//! code residual ∈ ]−150, 150[ \ {0}, and no feature is missing. Excluded tokens stay in the
//! solver with σ = [`EXCLUDED_SIGMA_M`]. Every rule that fails is counted ([`RuleCounts`]).

use crate::fix::initial::{InitialFix, Mode};
use crate::gnss::geometry::{ecef_to_enu, ecef_to_geodetic};
use crate::gnss::satellite::SatId;
use crate::gnss::time::GpsTime;
use crate::MAX_SATS;

/// Code σ (m) of measurements whose token is not given to the network.
pub const EXCLUDED_SIGMA_M: f64 = 500.0;
/// Number of multipath indicators.
pub const MP_INDICATORS: usize = 5;
/// Longest gap (s) across which the range-rate consistency is formed.
pub const MAX_CONSISTENCY_GAP_S: f64 = 2.0;

/// Elevation bins of the clear-sky template: 0-10°, 10-20°, ..., 80-90°.
pub const TEMPLATE_BINS: usize = 9;

/// Clear-sky C/N0 (dB-Hz) per 10° elevation bin, linearly interpolated between bin centres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cn0Template {
    /// C/N0 at the centre of each bin (5°, 15°, ..., 85°).
    pub cn0: [f32; TEMPLATE_BINS],
}

impl Cn0Template {
    /// A typical u-blox L1 clear-sky curve (dB-Hz at 5°, 15°, ..., 85°): the template before
    /// one is fitted, and for bins without training measurements.
    pub const TYPICAL_U_BLOX_L1: Cn0Template = Cn0Template { cn0: [34.0, 38.0, 41.0, 43.0, 45.0, 46.0, 47.0, 48.0, 48.0] };

    /// Template C/N0 at elevation `el_deg`.
    pub fn at(&self, el_deg: f32) -> f32 {
        let x = (el_deg / 10.0 - 0.5).clamp(0.0, (TEMPLATE_BINS - 1) as f32);
        let i = libm::floorf(x) as usize;
        let f = x - i as f32;
        let a = self.cn0.get(i).copied().unwrap_or(0.0);
        let b = self.cn0.get(i + 1).copied().unwrap_or(a);
        a + (b - a) * f
    }
}

/// Which inclusion rules a token fails (bit set = rule failed).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Exclusion(pub u8);

impl Exclusion {
    /// Azimuth outside ]0, 360].
    pub const AZIMUTH: u8 = 1 << 0;
    /// Elevation outside ]0, 90].
    pub const ELEVATION: u8 = 1 << 1;
    /// C/N0 ≤ 5 dB-Hz.
    pub const CN0: u8 = 1 << 2;
    /// Range-rate consistency outside ]−10, 10[ or exactly 0.
    pub const RANGE_RATE: u8 = 1 << 3;
    /// Doppler residual outside ]−10, 10[ or exactly 0.
    pub const DOPPLER_RESIDUAL: u8 = 1 << 4;
    /// Code residual outside ]−150, 150[ or exactly 0.
    pub const CODE_RESIDUAL: u8 = 1 << 5;
    /// A feature is missing (no C/N0, no base C/N0, no previous epoch, no Doppler, no velocity).
    pub const MISSING: u8 = 1 << 6;
    /// Number of rules.
    pub const RULES: usize = 7;
    /// Rule names, in bit order.
    pub const NAMES: [&'static str; Self::RULES] = ["azimuth", "elevation", "cn0", "range_rate", "doppler_residual", "code_residual", "missing"];

    /// Whether the token goes to the network.
    pub fn included(self) -> bool {
        self.0 == 0
    }
}

/// Tokens per rule that failed it (a token failing two rules counts in both).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RuleCounts {
    /// Tokens produced.
    pub tokens: u64,
    /// Tokens that passed every rule.
    pub included: u64,
    /// Per rule, in [`Exclusion::NAMES`] order.
    pub failed: [u64; Exclusion::RULES],
}

impl RuleCounts {
    fn count(&mut self, e: Exclusion) {
        self.tokens += 1;
        if e.included() {
            self.included += 1;
        }
        for (bit, slot) in self.failed.iter_mut().enumerate() {
            if e.0 & (1 << bit) != 0 {
                *slot += 1;
            }
        }
    }

    /// Adds another count.
    pub fn add(&mut self, o: &RuleCounts) {
        self.tokens += o.tokens;
        self.included += o.included;
        for (a, b) in self.failed.iter_mut().zip(o.failed.iter()) {
            *a += b;
        }
    }
}

/// One satellite in one epoch. Missing values are NaN.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Token {
    /// Satellite.
    pub sat: SatId,
    /// Epoch time (GPS), the rover's tag.
    pub time: GpsTime,
    /// Azimuth (deg).
    pub azimuth: f32,
    /// Elevation (deg).
    pub elevation: f32,
    /// Receiver velocity, east/north/up (m/s).
    pub velocity_enu: [f32; 3],
    /// The five multipath indicators, in the order of the module documentation.
    pub mp: [f32; MP_INDICATORS],
    /// Inclusion rules failed.
    pub exclusion: Exclusion,
}

fn open_range(v: f32, limit: f32) -> bool {
    v > -limit && v < limit && v != 0.0
}

fn exclusion_of(t: &Token) -> Exclusion {
    let mut e = 0;
    let missing = [t.azimuth, t.elevation].iter().chain(t.velocity_enu.iter()).chain(t.mp.iter()).any(|v| v.is_nan());
    if missing {
        e |= Exclusion::MISSING;
    }
    if !(t.azimuth > 0.0 && t.azimuth <= 360.0) {
        e |= Exclusion::AZIMUTH;
    }
    if !(t.elevation > 0.0 && t.elevation <= 90.0) {
        e |= Exclusion::ELEVATION;
    }
    let [cn0, _, rrc, doppler, code] = t.mp;
    if cn0.is_nan() || cn0 <= 5.0 {
        e |= Exclusion::CN0;
    }
    if !open_range(rrc, 10.0) {
        e |= Exclusion::RANGE_RATE;
    }
    if !open_range(doppler, 10.0) {
        e |= Exclusion::DOPPLER_RESIDUAL;
    }
    if !open_range(code, 150.0) {
        e |= Exclusion::CODE_RESIDUAL;
    }
    Exclusion(e)
}

/// Satellite, code observable (m) and range rate (m/s) of the previous epoch.
type PreviousEpoch = heapless::Vec<(SatId, f64, Option<f64>), MAX_SATS>;

/// Turns initial fixes into tokens, epoch by epoch; keeps the previous epoch's code and
/// range rate per satellite for the range-rate consistency. Deterministic.
#[derive(Clone, Debug, Default)]
pub struct Tokenizer {
    /// Time of the previous epoch (`None`: none, or forgotten).
    previous_time: Option<GpsTime>,
    previous: PreviousEpoch,
    counts: RuleCounts,
}

impl Tokenizer {
    /// A tokenizer that has seen no epoch (`const`, for a firmware `static`).
    pub const fn new() -> Self {
        Tokenizer { previous_time: None, previous: heapless::Vec::new(), counts: RuleCounts { tokens: 0, included: 0, failed: [0; Exclusion::RULES] } }
    }

    /// Counts of every token produced so far.
    pub fn counts(&self) -> &RuleCounts {
        &self.counts
    }

    /// Forgets the previous epoch (after an epoch without a fix).
    pub fn reset(&mut self) {
        self.previous_time = None;
    }

    /// The tokens of one fix, one per measurement, in the fix's order. `template` is used in
    /// UD mode for the C/N0-ratio substitute.
    pub fn tokens(&mut self, fix: &InitialFix, template: &Cn0Template) -> heapless::Vec<Token, MAX_SATS> {
        let mut out = heapless::Vec::new();
        self.tokens_into(fix, template, &mut out);
        out
    }

    /// The same, written into `out` (cleared first; no stack copy on the MCU).
    pub fn tokens_into(&mut self, fix: &InitialFix, template: &Cn0Template, out: &mut heapless::Vec<Token, MAX_SATS>) {
        out.clear();
        let t = fix.rover_tag;
        let velocity = fix.pvt.velocity.map(|(v, _)| {
            let enu = ecef_to_enu(&v, &ecef_to_geodetic(&fix.pvt.pos));
            [enu.x as f32, enu.y as f32, enu.z as f32]
        });
        let previous = self
            .previous_time
            .filter(|pt| {
                let dt = t.diff(*pt);
                dt > 0.0 && dt <= MAX_CONSISTENCY_GAP_S
            })
            .map(|pt| (pt, &self.previous));
        for (m, s) in fix.epoch.measurements.iter().zip(fix.pvt.sats.iter()) {
            let el = s.el.to_degrees() as f32;
            let cn0 = m.cn0.map_or(f32::NAN, |c| c as f32);
            let ratio = match fix.epoch.mode {
                Mode::SingleDifferenced => m.base_cn0.map_or(f32::NAN, |b| cn0 - b as f32),
                Mode::Undifferenced => cn0 - template.at(el),
            };
            let consistency = previous
                .and_then(|(pt, prev)| {
                    let (_, p_code, p_rate) = prev.iter().find(|(sat, _, _)| *sat == m.sat)?;
                    let (rate, p_rate) = (m.range_rate?, (*p_rate)?);
                    let dt = t.diff(pt);
                    Some(((m.code - p_code) / dt - (rate + p_rate) / 2.0) as f32)
                })
                .unwrap_or(f32::NAN);
            let mut token = Token {
                sat: m.sat,
                time: t,
                azimuth: s.az.to_degrees() as f32,
                elevation: el,
                velocity_enu: velocity.unwrap_or([f32::NAN; 3]),
                mp: [cn0, ratio, consistency, s.rate_residual.map_or(f32::NAN, |r| r as f32), s.code_residual as f32],
                exclusion: Exclusion::default(),
            };
            token.exclusion = exclusion_of(&token);
            self.counts.count(token.exclusion);
            // Capacity equals the measurement capacity: this push cannot fail.
            let _ = out.push(token);
        }
        self.previous.clear();
        for m in &fix.epoch.measurements {
            let _ = self.previous.push((m.sat, m.code, m.range_rate));
        }
        self.previous_time = Some(t);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fix::solver::{Pvt, SatFit};
    use crate::gnss::observables::Measurement;
    use crate::gnss::satellite::Constellation;
    use crate::{Mat3, Vec3};

    const TEMPLATE: Cn0Template = Cn0Template { cn0: [30.0, 35.0, 38.0, 41.0, 43.0, 45.0, 46.0, 47.0, 48.0] };

    fn measurement(prn: u8, code: f64, rate: Option<f64>) -> Measurement {
        Measurement {
            sat: SatId { constellation: Constellation::Gps, prn },
            sat_pos: Vec3::new(2e7, 0.0, 1e7),
            sat_vel: Vec3::zeros(),
            code,
            range_rate: rate,
            cn0: Some(42.0),
            base_cn0: Some(45.0),
            frequency: 1.57542e9,
            code_sigma: None,
            base_offset: 0.0,
        }
    }

    fn fit(az_deg: f64, el_deg: f64, code_res: f64, rate_res: Option<f64>) -> SatFit {
        SatFit {
            az: az_deg.to_radians(),
            el: el_deg.to_radians(),
            code_residual: code_res,
            rate_residual: rate_res,
            code_sigma: 1.0,
            atmosphere: 0.0,
            used: true,
            robust_weight: 1.0,
        }
    }

    /// A hand-built fix at `tow` with the given measurements and fits.
    fn fix(tow: f64, mode: Mode, meas: &[Measurement], fits: &[SatFit]) -> InitialFix {
        let t = GpsTime::new(2114, tow);
        InitialFix {
            epoch: crate::fix::initial::EpochMeasurements { mode, measurements: meas.iter().copied().collect(), rejections: Default::default() },
            pvt: Pvt {
                pos: Vec3::new(-2_430_550.0, -4_703_759.0, 3_544_971.0),
                clocks: [Some(0.0), None, None, None],
                velocity: Some((Vec3::new(0.0, 0.0, 10.0), 0.0)),
                iterations: 3,
                pos_covariance: Mat3::identity(),
                validity: crate::fix::validity::Validity::NONE,
                sats: fits.iter().copied().collect(),
                atmosphere_at: None,
            },
            time: t,
            rover_tag: t,
        }
    }

    #[test]
    fn features_are_computed_from_the_fix() {
        let mut tz = Tokenizer::new();
        let f0 = fix(100.0, Mode::SingleDifferenced, &[measurement(1, 2.0e7, Some(-500.0))], &[fit(120.0, 30.0, 2.5, Some(0.2))]);
        let t0 = tz.tokens(&f0, &TEMPLATE)[0];
        assert_eq!((t0.azimuth, t0.elevation), (120.0, 30.0));
        // SD: ratio = rover − base C/N0; no previous epoch yet: consistency missing.
        assert_eq!(t0.mp[0], 42.0);
        assert_eq!(t0.mp[1], -3.0);
        assert!(t0.mp[2].is_nan());
        assert_eq!(t0.exclusion, Exclusion(Exclusion::MISSING | Exclusion::RANGE_RATE));
        // Velocity (0, 0, 10) ECEF at 33.98° N, 117.3° W: up = sin(lat)·10, north = cos(lat)·10.
        let lat = 33.98f32.to_radians();
        assert!((t0.velocity_enu[2] - 10.0 * lat.sin()).abs() < 0.01 && (t0.velocity_enu[1] - 10.0 * lat.cos()).abs() < 0.01);
        // Next epoch 1 s later: code changed by −499 m, range rates −500 and −502 → −499 + 501 = 2.
        let f1 = fix(101.0, Mode::SingleDifferenced, &[measurement(1, 2.0e7 - 499.0, Some(-502.0))], &[fit(120.0, 30.0, 2.5, Some(0.2))]);
        let t1 = tz.tokens(&f1, &TEMPLATE)[0];
        assert!((t1.mp[2] - 2.0).abs() < 1e-4, "{}", t1.mp[2]);
        assert_eq!((t1.mp[3], t1.mp[4]), (0.2, 2.5));
        assert!(t1.exclusion.included());
        assert_eq!((tz.counts().tokens, tz.counts().included), (2, 1));
    }

    #[test]
    fn ud_uses_the_clear_sky_template() {
        assert_eq!(TEMPLATE.at(5.0), 30.0);
        assert_eq!(TEMPLATE.at(10.0), 32.5);
        assert_eq!(TEMPLATE.at(0.0), 30.0);
        assert_eq!(TEMPLATE.at(90.0), 48.0);
        let mut tz = Tokenizer::new();
        let f = fix(100.0, Mode::Undifferenced, &[measurement(1, 2.0e7, Some(1.0))], &[fit(10.0, 25.0, 1.0, Some(0.1))]);
        let t = tz.tokens(&f, &TEMPLATE)[0];
        assert_eq!(t.mp[1], 42.0 - 38.0);
    }

    #[test]
    fn each_inclusion_rule_is_applied_and_counted() {
        let cases: [(SatFit, Option<f64>, u8); 8] = [
            (fit(0.0, 30.0, 1.0, Some(0.1)), Some(1.0), Exclusion::AZIMUTH),
            (fit(360.0, 30.0, 1.0, Some(0.1)), Some(1.0), 0),
            (fit(90.0, -1.0, 1.0, Some(0.1)), Some(1.0), Exclusion::ELEVATION),
            (fit(90.0, 30.0, 150.0, Some(0.1)), Some(1.0), Exclusion::CODE_RESIDUAL),
            (fit(90.0, 30.0, 0.0, Some(0.1)), Some(1.0), Exclusion::CODE_RESIDUAL),
            (fit(90.0, 30.0, -149.0, Some(-10.0)), Some(1.0), Exclusion::DOPPLER_RESIDUAL),
            (fit(90.0, 30.0, 1.0, None), Some(1.0), Exclusion::MISSING | Exclusion::DOPPLER_RESIDUAL),
            (fit(90.0, 30.0, 1.0, Some(0.1)), Some(40.0), Exclusion::RANGE_RATE),
        ];
        for (s, rate_now, expected) in cases {
            let mut tz = Tokenizer::new();
            let _ = tz.tokens(&fix(100.0, Mode::SingleDifferenced, &[measurement(3, 2.0e7, Some(1.0))], &[s]), &TEMPLATE);
            let t = tz.tokens(&fix(101.0, Mode::SingleDifferenced, &[measurement(3, 2.0e7 + 2.0, rate_now)], &[s]), &TEMPLATE)[0];
            assert_eq!(t.exclusion.0, expected, "{s:?} {rate_now:?} {:?}", t.mp);
            // The first epoch has no consistency (missing), the second fails only `expected`.
            assert_eq!(tz.counts().tokens, 2);
            assert_eq!(tz.counts().included, u64::from(expected == 0));
        }
        // C/N0 at or below 5 dB-Hz.
        let mut tz = Tokenizer::new();
        let weak = Measurement { cn0: Some(5.0), ..measurement(4, 2.0e7, Some(1.0)) };
        let t = tz.tokens(&fix(100.0, Mode::Undifferenced, &[weak], &[fit(90.0, 30.0, 1.0, Some(0.1))]), &TEMPLATE)[0];
        assert_ne!(t.exclusion.0 & Exclusion::CN0, 0);
        assert_eq!(tz.counts().failed[2], 1);
        // A gap longer than 2 s: no consistency.
        let mut tz = Tokenizer::new();
        let s = fit(90.0, 30.0, 1.0, Some(0.1));
        let _ = tz.tokens(&fix(100.0, Mode::Undifferenced, &[measurement(5, 2.0e7, Some(1.0))], &[s]), &TEMPLATE);
        let t = tz.tokens(&fix(103.0, Mode::Undifferenced, &[measurement(5, 2.0e7, Some(1.0))], &[s]), &TEMPLATE)[0];
        assert!(t.mp[2].is_nan());
    }
}
