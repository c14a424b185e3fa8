//! The simulation: a city and a drive, satellites from real broadcast ephemerides, and per
//! satellite and epoch the signal the receiver tracks (direct, direct + reflection, reflection
//! only, diffracted, or none), turned into code, Doppler and C/N0 with receiver clocks,
//! atmosphere and thermal noise; a static open-sky base a few km away sees the same sky.
//!
//! Observables (rover and base alike, `ρ` with the Sagnac term, transmission time iterated):
//! `P = ρ + b − c·dts + I + T + e_orbit + m + n`,
//! `−λD = u·(v_sat − v) + ḃ − c·ḋts (+ δ̇ for reflections) + n_rate`,
//! with `b` the receiver clock (a drifting oscillator kept within ±1 ms by millisecond jumps,
//! as u-blox receivers do), `I` = Klobuchar × (1 + a scenario-wide error), `T` = Saastamoinen
//! × (1 + another), `e_orbit` a constant per-satellite broadcast orbit/clock error shared
//! by both receivers, `m` the multipath error of the tracked signal, `n` thermal noise from C/N0.

use crate::city::{City, CityParams};
use crate::signal::{clear_sky_cn0, code_noise_sigma, dll_error_chips, knife_edge_loss_db, range_rate_noise_sigma};
use crate::trajectory::{drive, DriveParams};
use host_gnss::rinex::nav::NavData;
use host_gnss::rng::Rng;
use host_gnss::scenario::Category;
use shared_model::gnss::atmosphere::{saastamoinen, Klobuchar};
use shared_model::gnss::ephemeris::select;
use shared_model::gnss::geometry::{azimuth_elevation, ecef_to_geodetic, enu_rotation, geodetic_to_ecef, range_with_sagnac, Geodetic};
use shared_model::gnss::observables::{ObsEpoch, Observation};
use shared_model::gnss::satellite::{carrier_frequency, Constellation, SatId};
use shared_model::gnss::time::GpsTime;
use shared_model::{Vec3, SPEED_OF_LIGHT};

/// The presets, mirroring the paper's categories.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Preset {
    /// Open sky / highway: sparse low buildings, fast (in-distribution).
    Open,
    /// Medium urban: mid-rise blocks, trees (slight OOD).
    Medium,
    /// Deep urban canyon: tall dense blocks, narrow streets (heavy OOD).
    Deep,
}

impl Preset {
    /// The evaluation category of scenarios of this preset.
    pub fn category(self) -> Category {
        match self {
            Preset::Open => Category::InDistribution,
            Preset::Medium => Category::SlightOod,
            Preset::Deep => Category::HeavyOod,
        }
    }

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Preset::Open => "open",
            Preset::Medium => "medium",
            Preset::Deep => "deep",
        }
    }
}

/// Everything that defines a simulation besides the seed, the time and the ephemerides.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimConfig {
    /// The city.
    pub city: CityParams,
    /// The drive.
    pub drive: DriveParams,
    /// Epoch rate (Hz).
    pub rate_hz: f64,
    /// Duration (s).
    pub duration_s: f64,
    /// Geodetic position of the city frame's origin.
    pub origin: Geodetic,
    /// Base distance from the origin (m).
    pub base_distance_m: f64,
    /// Reflections and diffraction (off: blocked signals are lost, direct ones are clean).
    pub multipath: bool,
    /// Thermal noise on code and Doppler.
    pub thermal_noise: bool,
    /// Largest scenario-wide relative error of the broadcast ionosphere model.
    pub iono_error: f64,
    /// Largest scenario-wide relative error of the troposphere model.
    pub tropo_error: f64,
    /// σ of the constant per-satellite broadcast orbit/clock range error (m).
    pub orbit_error_m: f64,
    /// Early-late correlator spacing (chips).
    pub correlator_spacing: f64,
    /// Signals below this C/N0 are not tracked (dB-Hz).
    pub tracking_threshold_dbhz: f64,
    /// Extra loss of reflection-only (NLOS) signals: depolarisation, roughness (dB).
    pub nlos_extra_loss_db: f64,
    /// Foliage attenuation (dB per metre of crown).
    pub foliage_db_per_m: f64,
    /// A drifting receiver clock with millisecond jumps (off: clocks stay at 0).
    pub receiver_clock: bool,
}

impl SimConfig {
    /// The configuration of a preset (duration 600 s at 1 Hz; change the fields to vary it).
    pub fn preset(p: Preset) -> SimConfig {
        let (city, cruise, turn, stops) = match p {
            Preset::Open => (
                CityParams { blocks: 6, block_m: 300.0, street_m: 40.0, fill: 0.08, height_m: (3.0, 10.0), tree_probability: 0.2, glass_share: 0.0 },
                25.0,
                8.0,
                0.05,
            ),
            Preset::Medium => (
                CityParams { blocks: 10, block_m: 100.0, street_m: 25.0, fill: 0.75, height_m: (8.0, 25.0), tree_probability: 0.5, glass_share: 0.0 },
                12.0,
                5.0,
                0.25,
            ),
            Preset::Deep => (
                CityParams { blocks: 12, block_m: 70.0, street_m: 25.0, fill: 0.85, height_m: (25.0, 110.0), tree_probability: 0.3, glass_share: 0.0 },
                8.0,
                4.0,
                0.35,
            ),
        };
        SimConfig {
            city,
            drive: DriveParams {
                cruise_mps: cruise,
                turn_mps: turn,
                accel_mps2: 2.0,
                stop_probability: stops,
                stop_s: (5.0, 30.0),
                lane_offset_m: 3.0,
                antenna_m: 1.5,
            },
            rate_hz: 1.0,
            duration_s: 600.0,
            origin: Geodetic { lat: 52.5f64.to_radians(), lon: 13.4f64.to_radians(), height: 40.0 },
            base_distance_m: 3000.0,
            multipath: true,
            thermal_noise: true,
            iono_error: 0.2,
            tropo_error: 0.05,
            orbit_error_m: 0.5,
            correlator_spacing: 0.5,
            tracking_threshold_dbhz: 18.0,
            nlos_extra_loss_db: 3.0,
            foliage_db_per_m: 1.2,
            receiver_clock: true,
        }
    }

    /// Domain randomisation: the city, the drive and the receiver drawn from `seed` (a stream of
    /// its own, so the scenario's other draws are those of the same seed without it), on top of
    /// the preset's blockage category. Ranges: building heights from U(5, 40) m to that plus
    /// U(20, 200) m, streets 12-45 m wide, blocks 40-140 m, 40-95 % of lots built, tree rows
    /// 0-60 %, glass facades on 0-60 % of buildings, cruise 5-15 m/s; the receiver's
    /// correlator spacing 0.1-0.5 chip (F9-class narrow to M8-class wide), tracking threshold
    /// 15-22 dB-Hz, extra NLOS loss 0-6 dB.
    pub fn randomized(self, seed: u64) -> SimConfig {
        let mut r = Rng::new(seed).fork(RANDOMIZATION_STREAM);
        let low = r.range(5.0, 40.0);
        let city = CityParams {
            height_m: (low, low + r.range(20.0, 200.0)),
            street_m: r.range(12.0, 45.0),
            block_m: r.range(40.0, 140.0),
            fill: r.range(0.4, 0.95),
            tree_probability: r.range(0.0, 0.6),
            glass_share: r.range(0.0, 0.6),
            ..self.city
        };
        let cruise_mps = r.range(5.0, 15.0);
        let drive = DriveParams { cruise_mps, turn_mps: self.drive.turn_mps.min(cruise_mps), ..self.drive };
        SimConfig {
            city,
            drive,
            correlator_spacing: r.range(0.1, 0.5),
            tracking_threshold_dbhz: r.range(15.0, 22.0),
            nlos_extra_loss_db: r.range(0.0, 6.0),
            ..self
        }
    }

    /// No multipath, no noise, exact atmosphere and orbits, ideal clocks: the simulated
    /// observables are exactly the models of the receiver software.
    pub fn ideal(self) -> SimConfig {
        SimConfig { multipath: false, thermal_noise: false, iono_error: 0.0, tropo_error: 0.0, orbit_error_m: 0.0, receiver_clock: false, ..self }
    }
}

/// How the tracked signal of an observation reached the receiver.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SignalKind {
    /// Direct only.
    Direct,
    /// Direct plus a facade reflection (code bias through the DLL).
    DirectAndReflection,
    /// Direct blocked, tracking a reflection (pure extra delay).
    ReflectionOnly,
    /// Direct blocked, diffracted over a roof edge.
    Diffracted,
}

/// The true error content of one simulated observation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObservationTruth {
    /// Receiver time tag of the epoch.
    pub tag: GpsTime,
    /// `true` for the rover, `false` for the base.
    pub rover: bool,
    /// Satellite.
    pub sat: SatId,
    /// Tracked signal.
    pub kind: SignalKind,
    /// Code multipath error (m): DLL bias or extra path delay.
    pub multipath_m: f64,
    /// Thermal code noise (m).
    pub noise_m: f64,
    /// True ionosphere + troposphere delay (m).
    pub atmosphere_m: f64,
    /// What the broadcast models miss (m): atmosphere model error + orbit/clock error; the
    /// part of a UD label that is neither multipath nor noise.
    pub model_error_m: f64,
    /// C/N0 (dB-Hz).
    pub cn0: f64,
}

/// A simulated scenario.
#[derive(Debug, Clone)]
pub struct Simulated {
    /// Rover epochs (receiver time tags).
    pub rover: Vec<ObsEpoch>,
    /// Base epochs.
    pub base: Vec<ObsEpoch>,
    /// True rover antenna positions (ECEF) at the true epoch times.
    pub truth: Vec<(GpsTime, Vec3)>,
    /// Base antenna (ECEF).
    pub base_position: Vec3,
    /// The error content of every observation.
    pub observations: Vec<ObservationTruth>,
    /// The city.
    pub city: City,
}

/// Chip length (m) of the main signal.
fn chip_m(c: Constellation) -> f64 {
    match c {
        Constellation::Gps | Constellation::Galileo => SPEED_OF_LIGHT / 1.023e6,
        Constellation::BeiDou => SPEED_OF_LIGHT / 2.046e6,
        Constellation::Glonass => SPEED_OF_LIGHT / 0.511e6,
    }
}

/// A receiver oscillator: clock (m) and drift (m/s) with random walks, kept within ±1 ms.
struct Oscillator {
    bias: f64,
    drift: f64,
    on: bool,
}

impl Oscillator {
    fn new(on: bool, rng: &mut Rng) -> Self {
        let ms = SPEED_OF_LIGHT * 1e-3;
        Oscillator { bias: if on { rng.range(-0.5, 0.5) * ms } else { 0.0 }, drift: if on { rng.range(-100.0, 100.0) } else { 0.0 }, on }
    }

    fn advance(&mut self, dt: f64, rng: &mut Rng) {
        if !self.on || dt <= 0.0 {
            return;
        }
        self.drift += 0.05 * dt.sqrt() * rng.gauss();
        self.bias += self.drift * dt + 0.1 * dt.sqrt() * rng.gauss();
        let ms = SPEED_OF_LIGHT * 1e-3;
        if self.bias.abs() > ms {
            self.bias -= ms * self.bias.signum();
        }
    }
}

/// One satellite as seen from the receiver: unit direction (city frame), elevation (rad),
/// chip length and carrier wavelength (m).
struct Arrival {
    dir: Vec3,
    el: f64,
    chip_m: f64,
    lambda_m: f64,
}

/// The signal a receiver tracks: how it arrived, C/N0 (dB-Hz), code error (m) and extra
/// range rate of a reflected path (m/s).
struct Tracked {
    kind: SignalKind,
    cn0: f64,
    code_error: f64,
    extra_rate: f64,
}

/// What the rover at `local` moving at `vel` (city frame) tracks of `a`; `None` when nothing
/// is trackable.
fn rover_signal(cfg: &SimConfig, city: &City, local: &Vec3, vel: &Vec3, a: &Arrival) -> Option<Tracked> {
    let dir = &a.dir;
    let clear = clear_sky_cn0(a.el) - (cfg.foliage_db_per_m * city.foliage_m(local, dir)).min(20.0);
    if city.line_of_sight(local, dir) {
        let dominant = if cfg.multipath { city.reflections(local, dir).into_iter().min_by(|x, y| x.delay_m.total_cmp(&y.delay_m)) } else { None };
        return Some(match dominant {
            None => Tracked { kind: SignalKind::Direct, cn0: clear, code_error: 0.0, extra_rate: 0.0 },
            Some(r) => {
                let alpha = 10f64.powf(-r.loss_db / 20.0);
                let phase = 2.0 * std::f64::consts::PI * r.delay_m / a.lambda_m + std::f64::consts::PI;
                let code_error = dll_error_chips(alpha, r.delay_m / a.chip_m, phase, cfg.correlator_spacing) * a.chip_m;
                let fading = 20.0 * ((1.0 + alpha * phase.cos()).powi(2) + (alpha * phase.sin()).powi(2)).sqrt().log10();
                Tracked { kind: SignalKind::DirectAndReflection, cn0: clear + fading, code_error, extra_rate: 0.0 }
            }
        });
    }
    if !cfg.multipath {
        return None;
    }
    // Direct path blocked: the receiver locks on the strongest reflection (least loss) or on
    // the signal diffracted over the roof edge, whichever is stronger.
    let reflected = city.reflections(local, dir).into_iter().min_by(|x, y| x.loss_db.total_cmp(&y.loss_db)).map(|r| Tracked {
        kind: SignalKind::ReflectionOnly,
        cn0: clear - r.loss_db - cfg.nlos_extra_loss_db,
        code_error: r.delay_m,
        extra_rate: 2.0 * vel.dot(&r.normal) * dir.dot(&r.normal),
    });
    let diffracted = city.roof_clearance(local, dir).map(|(h, dist)| {
        let nu = h * (2.0 / (a.lambda_m * dist.max(1.0))).sqrt();
        Tracked { kind: SignalKind::Diffracted, cn0: clear - knife_edge_loss_db(nu), code_error: h.max(0.0).powi(2) / (2.0 * dist.max(1.0)), extra_rate: 0.0 }
    });
    [reflected, diffracted].into_iter().flatten().max_by(|x, y| x.cn0.total_cmp(&y.cn0))
}

/// The seed's random stream reserved for [`SimConfig::randomized`] (the scenario uses 1-5).
const RANDOMIZATION_STREAM: u64 = 17;

/// Runs a simulation from `start` (GPS time) with the ephemerides of `nav`.
pub fn simulate(cfg: &SimConfig, nav: &NavData, start: GpsTime, seed: u64) -> Simulated {
    let mut root = Rng::new(seed);
    let city = City::generate(cfg.city, &mut root.fork(1));
    let poses = drive(&city, &cfg.drive, cfg.duration_s, cfg.rate_hz, &mut root.fork(2));
    let mut noise = root.fork(3);
    let mut clocks_rng = root.fork(4);
    let mut env = root.fork(5);
    let klobuchar = nav.klobuchar.unwrap_or(Klobuchar::DEFAULT);
    let iono_scale = 1.0 + cfg.iono_error * env.range(-1.0, 1.0);
    let tropo_scale = 1.0 + cfg.tropo_error * env.range(-1.0, 1.0);
    let mut sats: Vec<SatId> = nav.ephemerides.iter().map(|e| e.sat()).collect();
    sats.sort();
    sats.dedup();
    let orbit_error: Vec<f64> = sats.iter().map(|_| cfg.orbit_error_m * env.gauss()).collect();
    let cn0_offset: Vec<f64> = sats.iter().map(|_| env.range(-1.0, 1.0)).collect();
    let origin_ecef = geodetic_to_ecef(&cfg.origin);
    let to_ecef = enu_rotation(&cfg.origin).transpose();
    let theta = env.range(0.0, 2.0 * std::f64::consts::PI);
    let base_local = Vec3::new(cfg.base_distance_m * theta.cos(), cfg.base_distance_m * theta.sin(), 2.0);
    let base_position = origin_ecef + to_ecef * base_local;
    let mut rover_clock = Oscillator::new(cfg.receiver_clock, &mut clocks_rng);
    let mut base_clock = Oscillator::new(cfg.receiver_clock, &mut clocks_rng);
    let mut out = Simulated { rover: Vec::new(), base: Vec::new(), truth: Vec::new(), base_position, observations: Vec::new(), city: city.clone() };
    let dt = 1.0 / cfg.rate_hz;
    for (k, pose) in poses.iter().enumerate() {
        let t = start.add_seconds(k as f64 * dt);
        if k > 0 {
            rover_clock.advance(dt, &mut clocks_rng);
            base_clock.advance(dt, &mut clocks_rng);
        }
        let rover_ecef = origin_ecef + to_ecef * pose.pos;
        out.truth.push((t, rover_ecef));
        for (is_rover, pos, local, vel_local, clock) in
            [(true, rover_ecef, pose.pos, pose.vel, &rover_clock), (false, base_position, base_local, Vec3::zeros(), &base_clock)]
        {
            let tag = t.add_seconds(clock.bias / SPEED_OF_LIGHT);
            let mut epoch = ObsEpoch::new(tag);
            let geo = ecef_to_geodetic(&pos);
            let vel = to_ecef * vel_local;
            for (s, sat) in sats.iter().enumerate() {
                let Ok(eph) = select(&nav.ephemerides, *sat, t) else { continue };
                let mut rho = 2.2e7;
                let mut state = None;
                for _ in 0..3 {
                    let Ok(st) = eph.state_at(t.add_seconds(-rho / SPEED_OF_LIGHT)) else { break };
                    rho = range_with_sagnac(&st.pos, &pos).0;
                    state = Some(st);
                }
                let Some(state) = state else { continue };
                let (_, los) = range_with_sagnac(&state.pos, &pos);
                let (az, el) = azimuth_elevation(&los, &geo);
                if el <= 0.0 {
                    continue;
                }
                let dir = Vec3::new(el.cos() * az.sin(), el.cos() * az.cos(), el.sin());
                let freq = carrier_frequency(sat.constellation, eph.glonass_channel());
                let arrival = Arrival { dir, el, chip_m: chip_m(sat.constellation), lambda_m: SPEED_OF_LIGHT / freq };
                let (lambda, chip) = (arrival.lambda_m, arrival.chip_m);
                let signal = if is_rover {
                    rover_signal(cfg, &city, &local, &vel_local, &arrival)
                } else {
                    Some(Tracked { kind: SignalKind::Direct, cn0: clear_sky_cn0(el), code_error: 0.0, extra_rate: 0.0 })
                };
                let Some(Tracked { kind, cn0, code_error: multipath, extra_rate }) = signal else { continue };
                let cn0 = cn0 + cn0_offset[s];
                if cn0 < cfg.tracking_threshold_dbhz {
                    continue;
                }
                let (code_noise, rate_noise) = if cfg.thermal_noise {
                    (code_noise_sigma(cn0, chip, cfg.correlator_spacing) * noise.gauss(), range_rate_noise_sigma(cn0) * noise.gauss())
                } else {
                    (0.0, 0.0)
                };
                let (iono, tropo) = (klobuchar.delay(t.tow(), &geo, az, el, freq), saastamoinen(&geo, el));
                let atmosphere = iono * iono_scale + tropo * tropo_scale;
                let model_error = iono * (iono_scale - 1.0) + tropo * (tropo_scale - 1.0) + orbit_error[s];
                let code = rho + clock.bias - SPEED_OF_LIGHT * state.clock_bias + atmosphere + orbit_error[s] + multipath + code_noise;
                let rate = los.dot(&(state.vel - vel)) + clock.drift - SPEED_OF_LIGHT * state.clock_drift + extra_rate + rate_noise;
                let cn0_reported = cn0.round();
                let _ = epoch.push(Observation { sat: *sat, code, doppler: Some(-rate / lambda), cn0: Some(cn0_reported) });
                out.observations.push(ObservationTruth {
                    tag,
                    rover: is_rover,
                    sat: *sat,
                    kind,
                    multipath_m: multipath,
                    noise_m: code_noise,
                    atmosphere_m: atmosphere,
                    model_error_m: model_error,
                    cn0: cn0_reported,
                });
            }
            if is_rover {
                out.rover.push(epoch)
            } else {
                out.base.push(epoch)
            }
        }
    }
    out
}

/// The default start time: the ephemeris reference time (whole second) at which the most
/// satellites have a usable ephemeris (the earliest such time on ties).
pub fn default_start(nav: &NavData) -> Option<GpsTime> {
    let mut sats: Vec<SatId> = nav.ephemerides.iter().map(|e| e.sat()).collect();
    sats.sort();
    sats.dedup();
    let mut candidates: Vec<GpsTime> = nav.ephemerides.iter().map(|e| e.toe()).map(|t| GpsTime::new(t.week(), t.tow().round())).collect();
    candidates.sort_by(|a, b| a.diff(*b).total_cmp(&0.0));
    candidates.dedup();
    let visible = |t: GpsTime| sats.iter().filter(|s| select(&nav.ephemerides, **s, t).is_ok()).count();
    candidates
        .into_iter()
        .map(|t| (visible(t), t))
        .fold(None, |best: Option<(usize, GpsTime)>, (n, t)| match best {
            Some((b, _)) if b >= n => best,
            _ => Some((n, t)),
        })
        .map(|(_, t)| t)
}
