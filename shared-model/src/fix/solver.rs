//! Fixed-dimension weighted least squares for one epoch: Gauss-Newton on code for position +
//! one clock per constellation (7 states), then a linear fit on range rates for velocity +
//! clock drift (4 states).
//!
//! Weights follow goGPS (Herrera et al. 2016): σ² = σ0² · q(C/N0) / sin²(el), with the goGPS
//! C/N0 function q (1 at 50 dB-Hz and above, 30 at 10 dB-Hz). A measurement may carry its own
//! σ instead (tokens outside the network at 500 m, MAPA's predicted σ).
//!
//! [`Robust::Huber`] re-weights measurements whose normalised residual exceeds `k` times a
//! robust (MAD) scale, by iteratively re-weighted least squares; [`Robust::Plain`] is the
//! paper's plain WLS.

use crate::fix::validity::{validity, DopGeometry, Validity};
use crate::gnss::atmosphere::{Klobuchar, Troposphere};
use crate::gnss::geometry::{azimuth_elevation_f32_of_enu, sagnac, Geodetic, Site, OMEGA_EARTH};
use crate::gnss::observables::Measurement;
use crate::gnss::satellite::CONSTELLATIONS;
use crate::{Vec3, MAX_SATS, SPEED_OF_LIGHT};
use nalgebra::{SMatrix, SVector};

/// Position states: ECEF x, y, z and one clock (m) per constellation.
pub const POSITION_STATES: usize = 3 + CONSTELLATIONS;
type PosVec = SVector<f64, POSITION_STATES>;
type PosMat = SMatrix<f64, POSITION_STATES, POSITION_STATES>;
type Vec3f = nalgebra::Vector3<f32>;

/// Receiver positions closer than this to the Earth's centre are "unknown" (first iteration):
/// no elevation mask, no atmosphere, zenith weights.
const KNOWN_POSITION_RADIUS: f64 = 6.0e6;
const CONVERGED_STEP_M: f64 = 1e-4;

/// Why an epoch has no solution.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SolveError {
    /// Fewer usable measurements than unknowns.
    TooFewSatellites {
        /// Measurements that passed the mask.
        used: u8,
        /// Unknowns of the fit.
        needed: u8,
    },
    /// The normal matrix is not positive definite (degenerate geometry).
    SingularGeometry,
    /// Gauss-Newton did not converge within the iteration limit.
    NoConvergence,
    /// The fit converged to a position no receiver can have: its distance from the Earth's
    /// centre is outside [`PLAUSIBLE_RADIUS_M`] (damaged or hostile measurements that passed
    /// every check).
    Implausible,
}

/// The geocentric distances (m) a fix may have: from 50 km below the polar radius
/// (6 356.8 km) to 100 km above the equatorial one (6 378.1 km): cars, aircraft, balloons.
pub const PLAUSIBLE_RADIUS_M: (f64, f64) = (6_306_752.0, 6_478_137.0);
/// The fastest velocity (m/s) reported with a fix; a faster one is dropped (the position
/// stays): beyond aircraft, inside the export limit of receivers (515 m/s).
pub const PLAUSIBLE_SPEED_MPS: f64 = 515.0;

/// Robust estimation mode.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Robust {
    /// Plain weighted least squares.
    Plain,
    /// Huber M-estimator: weight `k·s/|u|` beyond `k·s`, `u` normalised residual, `s` MAD scale.
    Huber {
        /// Threshold in robust standard deviations.
        k: f64,
    },
}

/// Noise model and fit options.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SolverConfig {
    /// Code noise at zenith and high C/N0 (m).
    pub code_sigma: f64,
    /// Range-rate noise at zenith and high C/N0 (m/s).
    pub rate_sigma: f64,
    /// Scale σ with C/N0 (goGPS function).
    pub cn0_weighting: bool,
    /// Scale σ with 1/sin(el).
    pub elevation_weighting: bool,
    /// Measurements below this elevation (rad) are left out of the fit.
    pub elevation_mask: f64,
    /// Robust estimation.
    pub robust: Robust,
    /// Gauss-Newton iteration limit.
    pub max_iterations: u8,
    /// Damp the position fit's steps (Levenberg-Marquardt) instead of plain Gauss-Newton.
    pub levenberg_marquardt: bool,
}

impl SolverConfig {
    /// The initial WLS's settings (`const`, for a firmware `static`).
    pub const DEFAULT: SolverConfig = SolverConfig {
        code_sigma: 1.0,
        rate_sigma: 0.1,
        cn0_weighting: true,
        elevation_weighting: true,
        elevation_mask: 15f64.to_radians(),
        robust: Robust::Huber { k: 2.0 },
        max_iterations: 20,
        levenberg_marquardt: false,
    };
}

impl Default for SolverConfig {
    fn default() -> Self {
        SolverConfig::DEFAULT
    }
}

/// What the atmosphere model needs in UD mode; `None` in SD mode.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Atmosphere {
    /// Broadcast ionosphere.
    pub klobuchar: Klobuchar,
    /// GPS seconds of week of the epoch.
    pub tow: f64,
}

/// Fit details of one measurement, aligned with the input slice.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SatFit {
    /// Azimuth (rad) at the solution.
    pub az: f64,
    /// Elevation (rad) at the solution.
    pub el: f64,
    /// Code residual: observed − modelled (m).
    pub code_residual: f64,
    /// Range-rate residual (m/s), when a range rate exists and the velocity was solved.
    pub rate_residual: Option<f64>,
    /// Code σ used (m), before robust down-weighting.
    pub code_sigma: f64,
    /// Modelled ionosphere + troposphere (m), UD mode.
    pub atmosphere: f64,
    /// In the position fit (above the mask).
    pub used: bool,
    /// Final robust weight multiplier (1 = full weight).
    pub robust_weight: f64,
}

/// Position, clocks, velocity and per-measurement fit of one epoch.
#[derive(Clone, Debug, PartialEq)]
pub struct Pvt {
    /// ECEF position (m).
    pub pos: Vec3,
    /// Receiver clock (m) per constellation, `None` where no measurement of it was used.
    pub clocks: [Option<f64>; CONSTELLATIONS],
    /// ECEF velocity (m/s) and clock drift (m/s), when enough range rates exist.
    pub velocity: Option<(Vec3, f64)>,
    /// Gauss-Newton iterations of the last fit.
    pub iterations: u8,
    /// Formal ECEF position covariance (m²) of the weighted fit.
    pub pos_covariance: nalgebra::Matrix3<f64>,
    /// Geometry and residual consistency of the fit.
    pub validity: Validity,
    /// Per measurement, same order as the input.
    pub sats: heapless::Vec<SatFit, MAX_SATS>,
    /// Where the satellites' UD atmospheric delays ([`SatFit::atmosphere`]) were computed:
    /// within [`ATMOSPHERE_REUSE_M`] of `pos` unless the fit ran out of refreshes; `None` in
    /// SD mode. A later fit of the same measurements starts from them ([`refit_into`]).
    pub atmosphere_at: Option<Vec3>,
}

/// goGPS C/N0 variance factor: 1 at ≥ 50 dB-Hz, 30 at 10 dB-Hz.
pub fn cn0_variance_factor(cn0: f64) -> f64 {
    const S1: f64 = 50.0;
    const S0: f64 = 10.0;
    const A: f64 = 30.0;
    const SLOPE: f64 = 20.0;
    /// 10^((S1 − S0) / SLOPE), exactly.
    const AT_S0: f64 = 100.0;
    let s = cn0.clamp(0.0, S1);
    // Receivers report whole dB-Hz (UBX, RTCM MSM4/5): the power from its table.
    let power = match POWERS_OF_WHOLE_CN0.get(s as usize) {
        Some(bits) if s == libm::trunc(s) => f64::from_bits(*bits),
        _ => libm::pow(10.0, -(s - S1) / SLOPE),
    };
    power * ((A / AT_S0 - 1.0) / (S0 - S1) * (s - S1) + 1.0)
}

/// `libm::pow(10, (50 − k) / 20)` for `k = 0..=50` dB-Hz, bit for bit (the test
/// `cn0_powers_are_libms` checks every entry): the goGPS factor's power without its `pow`,
/// a few thousand instructions each on the MCU.
const POWERS_OF_WHOLE_CN0: [u64; 51] = [
    0x4073c3a4edfa9758,
    0x40719d69a60da8b8,
    0x406f66095d5c7f53,
    0x406bfbe85b51afb2,
    0x4068f0d6e36fa846,
    0x40663a7e7e21d783,
    0x4063cfa880d5eb43,
    0x4061a81ec1ad95fb,
    0x405f791f6509fb68,
    0x405c0ceb09186292,
    0x4059000000000000,
    0x40564801897b580a,
    0x4053dbb36138c148,
    0x4051b2da5f85c605,
    0x404f8c4106c1abfc,
    0x404c1df80dec17af,
    0x40490f3253c017a0,
    0x4046558ccb7568d0,
    0x4043e7c5939384ad,
    0x4041bd9c838b0e67,
    0x403f9f6e4990f227,
    0x403c2f0f7015dabc,
    0x40391e6de449ff75,
    0x40366320490e2628,
    0x4033f3df1c59536e,
    0x4031c86531b4ac69,
    0x402fb2a734897866,
    0x402c403135e28992,
    0x40292db2b73b2f86,
    0x402670bc0746b545,
    0x4024000000000000,
    0x4021d3346dfc466e,
    0x401fc5ebcec13542,
    0x401c515d65a2d66c,
    0x40193d00d2348997,
    0x40167e600b234626,
    0x40140c28430012e6,
    0x4011de0a3c5ded75,
    0x400fd93c1f526ddf,
    0x400c629405ab4a3f,
    0x40094c583ada5b53,
    0x40068c0c59ab1564,
    0x40041857e9d4cc5f,
    0x4001e8e6a0d81e85,
    0x3fffec982d5bb8af,
    0x3ffc73d51c54470e,
    0x3ff95bb8f6d46053,
    0x3ff699c0f7e86e10,
    0x3ff4248ef8fc2604,
    0x3ff1f3c99f6bc436,
    0x3ff0000000000000,
];

impl SolverConfig {
    /// The modelled code σ (m) of a measurement at elevation `el` (rad) ([`SigmaModel`]).
    pub fn modelled_code_sigma(&self, m: &Measurement, el: f64) -> f64 {
        f64::from(self.sigma_model(m).code(self, libm::sin(el) as f32))
    }

    /// The C/N0 part `q` of the variance factor (computed once per measurement and fit: it
    /// does not change with the iterate).
    fn cn0_factor(&self, cn0: Option<f64>) -> f64 {
        if self.cn0_weighting {
            cn0.map_or(cn0_variance_factor(30.0), cn0_variance_factor)
        } else {
            1.0
        }
    }

    /// The noise model of `m` in a fit with this configuration.
    fn sigma_model(&self, m: &Measurement) -> SigmaModel {
        SigmaModel { sqrt_q: libm::sqrtf(self.cn0_factor(m.cn0) as f32), fixed: m.code_sigma.map(|s| s as f32) }
    }

    /// The elevation's part of σ, `1 / sin(el)` with the sine at least 0.05, where σ scales
    /// with the elevation; 1 otherwise.
    fn elevation_factor(&self, sin_el: f32) -> f32 {
        if self.elevation_weighting {
            1.0 / sin_el.max(0.05)
        } else {
            1.0
        }
    }
}

/// One measurement's goGPS noise model in a fit, `σ = σ0 · √q / sin(el)` (the C/N0 part `q`
/// computed once per fit, it does not change with the iterate), or its own code σ. In f32:
/// σ weighs the fit, to relative 10⁻⁷.
#[derive(Clone, Copy, Debug)]
struct SigmaModel {
    /// √q of its C/N0 ([`cn0_variance_factor`]; 1 without C/N0 weighting).
    sqrt_q: f32,
    /// Its own code σ (m), which replaces the modelled one.
    fixed: Option<f32>,
}

impl SigmaModel {
    const EMPTY: SigmaModel = SigmaModel { sqrt_q: 1.0, fixed: None };

    /// The code σ (m) at an elevation whose sine is `sin_el`.
    fn code(&self, cfg: &SolverConfig, sin_el: f32) -> f32 {
        self.fixed.unwrap_or_else(|| cfg.code_sigma as f32 * self.sqrt_q * cfg.elevation_factor(sin_el))
    }

    /// The range-rate σ (m/s) at an elevation whose sine is `sin_el`.
    fn rate(&self, cfg: &SolverConfig, sin_el: f32) -> f32 {
        cfg.rate_sigma as f32 * self.sqrt_q * cfg.elevation_factor(sin_el)
    }
}

/// One measurement's geometry at one state. The elevation enters the fit as its sine (the
/// line of sight's up component: the mask test and the weights), so no `atan2` or `sin` runs
/// inside the iterations; the elevation itself is computed for the reported satellites and
/// the UD atmosphere only. What only weighs or directs the fit is f32 (the line of sight,
/// the elevation's sine, σ); the modelled code is f64.
#[derive(Clone, Copy, Debug)]
struct Geometry {
    /// Unit vector from the receiver to the satellite (ECEF).
    los: Vec3f,
    sin_el: f32,
    /// The code σ at this elevation ([`SigmaModel::code`]).
    sigma: f32,
    atmosphere: f64,
    predicted: f64,
}

impl Geometry {
    const EMPTY: Geometry = Geometry { los: Vec3f::new(0.0, 0.0, 0.0), sin_el: 0.0, sigma: 0.0, atmosphere: 0.0, predicted: 0.0 };
}

/// Receiver motion (m) from the point where a fit last computed its ranges exactly within
/// which its geometry follows the iterate by f32 increments ([`BaseRange::moved`]): their
/// error grows with the motion, about 10⁻⁷ of it (0.1 µm at this radius); further away the
/// ranges are computed exactly again there. Converging fits take their last, short steps
/// within it. At 10 m (1 µm) a badly conditioned fit (5 satellites, Galway's M8P in UD) no
/// longer met the 0.1 mm convergence step: the residuals' rounding, times its dilution of
/// precision, moved each step by about as much.
pub const INCREMENT_RADIUS_M: f64 = 1.0;

/// The [`sagnac`] term's factor ω/c (1/m) in f32, for its increments.
const SAGNAC_F32: f32 = (OMEGA_EARTH / SPEED_OF_LIGHT) as f32;

/// A measurement's exact range at a fit's base point ([`GeometryAt`]) and what the range's
/// increments from there take.
#[derive(Clone, Copy, Debug)]
struct BaseRange {
    /// Geometric range with the Sagnac term (m), in f64.
    range: f64,
    /// The satellite minus the base point (m).
    to_sat: Vec3f,
    /// The length of `to_sat` (m).
    length: f32,
    /// The satellite's ECEF x and y (m), for the Sagnac term's increment.
    sat_xy: [f32; 2],
}

impl BaseRange {
    const EMPTY: BaseRange = BaseRange { range: 0.0, to_sat: Vec3f::new(0.0, 0.0, 0.0), length: 0.0, sat_xy: [0.0; 2] };

    /// The exact range of `m` from `at` (m, with the [`sagnac`] term, as
    /// [`crate::gnss::geometry::range_with_sagnac`] gives it).
    fn at(m: &Measurement, at: &Vec3) -> BaseRange {
        let to_sat = m.sat_pos - at;
        let length = to_sat.norm();
        BaseRange {
            range: length + sagnac(&m.sat_pos, at),
            to_sat: to_sat.cast::<f32>(),
            length: length as f32,
            sat_xy: [m.sat_pos.x as f32, m.sat_pos.y as f32],
        }
    }

    /// The range (m) and unit line of sight from the base point moved by `delta` (m, whose
    /// squared length is `delta_sq`): `|s − δ| − |s| = (δ·δ − 2 s·δ) / (|s − δ| + |s|)` with
    /// the denominator from a first-order estimate, and the Sagnac term's linear change.
    fn moved(&self, delta: &Vec3f, delta_sq: f32) -> (f64, Vec3f) {
        let numerator = delta_sq - 2.0 * self.to_sat.dot(delta);
        let first = numerator / (2.0 * self.length);
        let change = numerator / (2.0 * self.length + first);
        let [x, y] = self.sat_xy;
        let sagnac = SAGNAC_F32 * (x * delta.y - y * delta.x);
        let los = (self.to_sat - delta) / (self.length + change);
        (self.range + f64::from(change + sagnac), los)
    }
}

/// The geometry of every measurement of one fit problem at one state. The Huber loop's
/// residuals, the next fit's first linearization and the reported satellites all come back
/// to the state the last fit ended at: each state's geometry is computed once. The ranges
/// are exact at a base point, the first state and each state further than
/// [`INCREMENT_RADIUS_M`] from the last base point, and follow the iterates from there by
/// increments ([`BaseRange::moved`]); the elevations' sines take the base point's up
/// direction (within 2·10⁻⁷ at the radius).
struct GeometryAt {
    /// Bits of the state the entries belong to; `None` before the first.
    state: Option<[u64; POSITION_STATES]>,
    /// The base point and its up direction (`None` while the position is unknown, near the
    /// Earth's centre).
    base: Option<(Vec3, Option<Vec3f>)>,
    ranges: [BaseRange; MAX_SATS],
    entries: [Geometry; MAX_SATS],
    /// Where the entries' UD atmospheric delays were computed; `None` before the first
    /// state with a site, after [`Self::settle`] moved them, or in SD mode.
    delays_at: Option<Vec3>,
}

/// Receiver motion (m) within which a converged fit keeps the atmospheric delays it
/// computed. The delays follow the receiver's height through the troposphere's pressure
/// (0.27 mm of zenith delay per metre, 1.1 mm at the 15° mask); the elevation and the
/// ionospheric pierce point move by 5·10⁻⁸ rad and 1 m per metre, which changes the delays
/// by micrometres. So a delay kept over 1 m is within about 1 mm of the exact one, far below
/// the models' own error (Klobuchar removes about half of the ionosphere: decimetres to
/// metres).
pub const ATMOSPHERE_REUSE_M: f64 = 1.0;

/// How often one fit recomputes its delays where it converged and runs again ([`converge`]):
/// the bound ends an alternation that a discontinuity of the models (the troposphere's
/// height range) could cause on hostile input.
const ATMOSPHERE_REFRESHES: u8 = 2;

impl GeometryAt {
    fn new() -> Self {
        GeometryAt { state: None, base: None, ranges: [BaseRange::EMPTY; MAX_SATS], entries: [Geometry::EMPTY; MAX_SATS], delays_at: None }
    }

    /// The geometry of each measurement of `p` at `state` (the UD delays those of the first
    /// state with a site since the last [`Self::settle`]: [`converge`] recomputes them where
    /// a fit ends more than [`ATMOSPHERE_REUSE_M`] from there).
    fn of(&mut self, p: &Problem<'_>, state: &PosVec) -> &[Geometry] {
        let bits: [u64; POSITION_STATES] = core::array::from_fn(|i| state.get(i).map_or(0, |v| v.to_bits()));
        if self.state != Some(bits) {
            self.compute(p, state);
            self.state = Some(bits);
        }
        self.entries.get(..p.meas.len()).unwrap_or(&[])
    }

    /// [`Self::of`] with the receiver site of `state` ([`site_of`]).
    fn with_site(&mut self, p: &Problem<'_>, state: &PosVec) -> (Option<Site>, &[Geometry]) {
        (site_of(state), self.of(p, state))
    }

    fn compute(&mut self, p: &Problem<'_>, state: &PosVec) {
        let pos = position_of(state);
        let known = pos.norm() >= KNOWN_POSITION_RADIUS;
        let near = self.base.filter(|(at, up)| up.is_some() == known && (pos - at).norm_squared() <= INCREMENT_RADIUS_M * INCREMENT_RADIUS_M);
        let (at, up) = near.unwrap_or_else(|| {
            for (r, m) in self.ranges.iter_mut().zip(p.meas) {
                *r = BaseRange::at(m, &pos);
            }
            let up = known.then(|| Site::at(&pos).up().cast::<f32>());
            self.base = Some((pos, up));
            (pos, up)
        });
        let delta = (pos - at).cast::<f32>();
        let delta_sq = delta.norm_squared();
        let atmosphere = p.atmosphere.filter(|_| known);
        if atmosphere.is_none() {
            self.delays_at = None;
        }
        let refresh = atmosphere.filter(|_| self.delays_at.is_none()).map(|a| {
            let site = Site::at(&pos);
            let troposphere = Troposphere::at(&site.geodetic);
            (a, site.geodetic, site.enu.cast::<f32>(), troposphere)
        });
        for (((e, m), r), model) in self.entries.iter_mut().zip(p.meas).zip(&self.ranges).zip(p.sigma_models) {
            let kept = e.atmosphere;
            let (range, los) = r.moved(&delta, delta_sq);
            // At the zenith while the position is unknown.
            let sin_el = up.map_or(1.0, |u| u.dot(&los));
            let predicted = range + clock_of(state, m.sat.constellation.index());
            *e = Geometry { los, sin_el, sigma: model.code(p.cfg, sin_el), atmosphere: 0.0, predicted };
            if atmosphere.is_some() {
                let delay = refresh.as_ref().map_or(kept, |(a, rx, enu, t)| atmosphere_delay(m, rx, enu, &los, a, t));
                e.atmosphere = delay;
                e.predicted += delay;
            }
        }
        if refresh.is_some() {
            self.delays_at = Some(pos);
        }
    }

    /// At a converged `state`: whether its UD delays were computed more than
    /// [`ATMOSPHERE_REUSE_M`] away, in which case they are recomputed at the next
    /// [`Self::of`] (the fit then runs again).
    fn settle(&mut self, state: &PosVec) -> bool {
        let moved = self.delays_at.is_some_and(|at| (at - position_of(state)).norm() > ATMOSPHERE_REUSE_M);
        if moved {
            (self.delays_at, self.state) = (None, None);
        }
        moved
    }
}

fn position_of(state: &PosVec) -> Vec3 {
    state.fixed_rows::<3>(0).into_owned()
}

fn clock_of(state: &PosVec, k: usize) -> f64 {
    state.get(3 + k).copied().unwrap_or(0.0)
}

/// The receiver site of a state, `None` while the position is still unknown (near the
/// Earth's centre).
fn site_of(state: &PosVec) -> Option<Site> {
    let pos = position_of(state);
    (pos.norm() >= KNOWN_POSITION_RADIUS).then(|| Site::at(&pos))
}

/// The UD atmosphere's delay (m) of measurement `m` along the unit direction `los` from the
/// site `rx`, whose ECEF → ENU rotation is `enu` and troposphere `troposphere`: the angles in
/// f32 ([`crate::gnss::atmosphere::Klobuchar::delay_toward`]; the elevation's sine is the up
/// component).
fn atmosphere_delay(m: &Measurement, rx: &Geodetic, enu: &nalgebra::Matrix3<f32>, los: &Vec3f, atmosphere: &Atmosphere, troposphere: &Troposphere) -> f64 {
    let d = enu * los;
    let sin_el = d.z / d.norm();
    atmosphere.klobuchar.delay_toward(atmosphere.tow, rx, [d.x, d.y, d.z], m.frequency) + troposphere.slant_delay_at_sine(f64::from(sin_el))
}

fn solve_normal<const N: usize>(normal: &SMatrix<f64, N, N>, rhs: &SVector<f64, N>) -> Result<SVector<f64, N>, SolveError> {
    let chol = nalgebra::linalg::Cholesky::new(*normal).ok_or(SolveError::SingularGeometry)?;
    let x = chol.solve(rhs);
    if x.iter().all(|v| v.is_finite()) {
        Ok(x)
    } else {
        Err(SolveError::SingularGeometry)
    }
}

/// Median of the first `n` values of `buf` (sorted in place); 0 for an empty set.
fn median(buf: &mut [f64]) -> f64 {
    buf.sort_unstable_by(|a, b| a.total_cmp(b));
    let n = buf.len();
    match n {
        0 => 0.0,
        _ if n % 2 == 1 => buf.get(n / 2).copied().unwrap_or(0.0),
        _ => (buf.get(n / 2 - 1).copied().unwrap_or(0.0) + buf.get(n / 2).copied().unwrap_or(0.0)) / 2.0,
    }
}

/// Huber weights from normalised residuals of the used measurements; returns whether any
/// weight changed by more than 1 %.
fn update_huber(k: f64, normalized: &[f64], used: &[bool], weights: &mut [f64]) -> bool {
    let mut abs = [0.0; MAX_SATS];
    let mut n = 0;
    for (u, _) in normalized.iter().zip(used).filter(|(_, &used)| used) {
        if let Some(slot) = abs.get_mut(n) {
            *slot = libm::fabs(*u);
            n += 1;
        }
    }
    let scale = (1.4826 * median(abs.get_mut(..n).unwrap_or(&mut []))).max(1.0);
    let mut changed = false;
    for ((u, w), _) in normalized.iter().zip(weights.iter_mut()).zip(used) {
        let a = libm::fabs(*u);
        let new = if a <= k * scale { 1.0 } else { k * scale / a };
        changed |= libm::fabs(new - *w) > 0.01;
        *w = new;
    }
    changed
}

/// Gauss-Newton from `state` with fixed robust weights; returns the state and iterations.
/// The normal equations of the code fit at one state.
struct Linearization {
    normal: PosMat,
    rhs: PosVec,
    /// Weighted sum of squared residuals.
    cost: f64,
}

/// What every iterate of one fit shares: the measurements with their noise models, the
/// atmosphere model and the configuration.
struct Problem<'a> {
    meas: &'a [Measurement],
    sigma_models: &'a [SigmaModel],
    atmosphere: Option<&'a Atmosphere>,
    cfg: &'a SolverConfig,
    /// Sine of the elevation mask (a measurement is used when its elevation's sine reaches it).
    sin_mask: f32,
}

fn linearize(p: &Problem<'_>, at: &mut GeometryAt, robust_weights: &[f64], state: &PosVec) -> Result<Linearization, SolveError> {
    let mut sums = NormalSums::<POSITION_STATES>::new();
    let mut cost = 0.0;
    let mut present = [false; CONSTELLATIONS];
    let mut used: u8 = 0;
    for ((m, w), g) in p.meas.iter().zip(robust_weights).zip(at.of(p, state)) {
        if g.sin_el < p.sin_mask || *w <= 0.0 {
            continue;
        }
        let weight = *w as f32 / (g.sigma * g.sigma);
        let k = m.sat.constellation.index();
        if let Some(p) = present.get_mut(k) {
            *p = true;
        }
        let residual = m.code - g.predicted;
        sums.add_row(&g.los, k, weight, weight * residual as f32);
        cost += f64::from(weight) * residual * residual;
        used = used.saturating_add(1);
    }
    let clocks = present.iter().filter(|p| **p).count() as u8;
    if used < 3 + clocks || clocks == 0 {
        return Err(SolveError::TooFewSatellites { used, needed: 3 + clocks.max(1) });
    }
    let mut lin = Linearization { normal: sums.normal(), rhs: sums.rhs(), cost };
    for (k, p) in present.iter().enumerate() {
        if !p {
            if let Some(d) = lin.normal.get_mut((3 + k, 3 + k)) {
                *d = 1.0;
            }
        }
    }
    Ok(lin)
}

/// The sums of the normal equations `N = Σ h hᵀ·weight`, `b = Σ h·(weight·residual)` over the
/// measurements' rows `h` (position part −los, 1 at the clock `3 + k`), accumulated in `f32`
/// (the Cortex-M4F's FPU; the residuals themselves are computed in `f64`): the step's
/// relative error is about 1e-7 — micrometres at convergence, far below the 0.1 mm
/// convergence threshold — and the fixed point, where the residuals balance, is the same.
/// Only the upper triangle's non-zero entries are summed. `N` states: the position fit's
/// [`POSITION_STATES`], or the velocity fit's 4 (velocity and one clock drift, `k` = 0).
struct NormalSums<const N: usize> {
    normal: [[f32; N]; N],
    rhs: [f32; N],
}

impl<const N: usize> NormalSums<N> {
    fn new() -> Self {
        NormalSums { normal: [[0.0; N]; N], rhs: [0.0; N] }
    }

    fn add_row(&mut self, los: &Vec3f, k: usize, weight: f32, weighted_residual: f32) {
        let clock = 3 + k;
        let h = [-los.x, -los.y, -los.z];
        for (i, hi) in h.iter().enumerate() {
            if let Some(row) = self.normal.get_mut(i) {
                for (n, hj) in row.iter_mut().skip(i).zip(h.iter().skip(i)) {
                    *n += hi * hj * weight;
                }
                if let Some(n) = row.get_mut(clock) {
                    *n += hi * weight;
                }
            }
            if let Some(b) = self.rhs.get_mut(i) {
                *b += hi * weighted_residual;
            }
        }
        if let Some(n) = self.normal.get_mut(clock).and_then(|row| row.get_mut(clock)) {
            *n += weight;
        }
        if let Some(b) = self.rhs.get_mut(clock) {
            *b += weighted_residual;
        }
    }

    /// `N` (symmetric, in `f64`).
    fn normal(&self) -> SMatrix<f64, N, N> {
        let entry = |i: usize, j: usize| self.normal.get(i.min(j)).and_then(|row| row.get(i.max(j))).copied().unwrap_or(0.0);
        SMatrix::from_fn(|i, j| f64::from(entry(i, j)))
    }

    /// `b` (in `f64`).
    fn rhs(&self) -> SVector<f64, N> {
        SVector::from_fn(|i, _| f64::from(self.rhs.get(i).copied().unwrap_or(0.0)))
    }
}

/// Initial Levenberg-Marquardt damping, and its bounds.
const LM_INITIAL_DAMPING: f64 = 1e-3;
const LM_MIN_DAMPING: f64 = 1e-12;
const LM_MAX_DAMPING: f64 = 1e12;

/// Iterates the code fit from `state`: Gauss-Newton, or Levenberg-Marquardt (diagonal
/// damping `(1 + λ)·diag(N)`, λ ÷10 on a cost decrease, ×10 and retry on an increase) when
/// configured. Returns the state, the iterations and the normal matrix at the state.
fn gauss_newton(p: &Problem<'_>, at: &mut GeometryAt, robust_weights: &[f64], mut state: PosVec) -> Result<(PosVec, u8, PosMat), SolveError> {
    let cfg = p.cfg;
    let mut damping = cfg.levenberg_marquardt.then_some(LM_INITIAL_DAMPING);
    let mut lin = linearize(p, at, robust_weights, &state)?;
    for iteration in 1..=cfg.max_iterations {
        let mut normal = lin.normal;
        if let Some(l) = damping {
            for i in 0..POSITION_STATES {
                if let Some(d) = normal.get_mut((i, i)) {
                    *d *= 1.0 + l;
                }
            }
        }
        let step = solve_normal(&normal, &lin.rhs)?;
        let candidate = state + step;
        let converged = step.norm() < CONVERGED_STEP_M;
        if !converged && iteration == cfg.max_iterations {
            break;
        }
        let next = linearize(p, at, robust_weights, &candidate);
        let next = match damping.as_mut() {
            None => next?,
            Some(l) => match next {
                // A step that raises the cost or loses the geometry is retried, more damped.
                Ok(n) if n.cost <= lin.cost || converged => {
                    *l = (*l / 10.0).max(LM_MIN_DAMPING);
                    n
                }
                _ => {
                    *l = (*l * 10.0).min(LM_MAX_DAMPING);
                    continue;
                }
            },
        };
        state = candidate;
        lin = next;
        if converged {
            return Ok((state, iteration, lin.normal));
        }
    }
    Err(SolveError::NoConvergence)
}

/// [`gauss_newton`] until its UD delays belong to where it converged: a fit that converged
/// more than [`ATMOSPHERE_REUSE_M`] from where they were computed is run again from there
/// with them recomputed ([`GeometryAt::settle`]), at most [`ATMOSPHERE_REFRESHES`] times.
fn converge(p: &Problem<'_>, at: &mut GeometryAt, robust_weights: &[f64], mut state: PosVec) -> Result<(PosVec, u8, PosMat), SolveError> {
    let mut refreshes = 0;
    loop {
        let fit = gauss_newton(p, at, robust_weights, state)?;
        if refreshes == ATMOSPHERE_REFRESHES || !at.settle(&fit.0) {
            return Ok(fit);
        }
        (state, refreshes) = (fit.0, refreshes + 1);
    }
}

/// A fit's solution without the per-measurement details (what MAPA reports).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Solution {
    /// ECEF position (m).
    pub pos: Vec3,
    /// Receiver clock (m) per constellation, `None` where no measurement of it was used.
    pub clocks: [Option<f64>; CONSTELLATIONS],
    /// ECEF velocity (m/s) and clock drift (m/s), when enough range rates exist.
    pub velocity: Option<(Vec3, f64)>,
    /// Gauss-Newton iterations of the last fit.
    pub iterations: u8,
    /// Formal ECEF position covariance (m²) of the weighted fit.
    pub pos_covariance: nalgebra::Matrix3<f64>,
    /// Geometry and residual consistency of the fit.
    pub validity: Validity,
}

impl Pvt {
    /// The solution without the per-measurement details.
    pub fn solution(&self) -> Solution {
        Solution {
            pos: self.pos,
            clocks: self.clocks,
            velocity: self.velocity,
            iterations: self.iterations,
            pos_covariance: self.pos_covariance,
            validity: self.validity,
        }
    }

    /// No solution (origin, no clocks, no satellites; `const`, for a firmware `static`).
    pub const EMPTY: Pvt = Pvt {
        pos: Vec3::new(0.0, 0.0, 0.0),
        clocks: [None; CONSTELLATIONS],
        velocity: None,
        iterations: 0,
        pos_covariance: nalgebra::Matrix3::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        validity: Validity::NONE,
        sats: heapless::Vec::new(),
        atmosphere_at: None,
    };
}

/// Solves position, clocks and (when range rates allow) velocity for one epoch.
///
/// `initial` seeds Gauss-Newton (the previous epoch's position, or `None` for the Earth's
/// centre). `atmosphere` is `Some` in UD mode. Measurements beyond [`MAX_SATS`] are ignored.
pub fn solve(meas: &[Measurement], atmosphere: Option<&Atmosphere>, cfg: &SolverConfig, initial: Option<Vec3>) -> Result<Pvt, SolveError> {
    let mut pvt = Pvt::EMPTY;
    solve_into(meas, atmosphere, cfg, initial, &mut pvt).map(|()| pvt)
}

/// [`solve`] writing the solution into `out` (no stack copy on the MCU); `out` holds no
/// meaningful solution after an error.
pub fn solve_into(meas: &[Measurement], atmosphere: Option<&Atmosphere>, cfg: &SolverConfig, initial: Option<Vec3>, out: &mut Pvt) -> Result<(), SolveError> {
    let mut state = PosVec::zeros();
    if let Some(p) = initial {
        state.fixed_rows_mut::<3>(0).copy_from(&p);
    }
    fit_into(meas, atmosphere, cfg, state, &mut GeometryAt::new(), out)
}

/// [`solve_into`] of the measurements `from` was fitted to, with other codes or σ (MAPA's
/// fits after the initial fix): from `from`'s position, and in UD mode from its atmospheric
/// delays where it gives one per measurement.
pub fn refit_into(meas: &[Measurement], atmosphere: Option<&Atmosphere>, cfg: &SolverConfig, from: &Pvt, out: &mut Pvt) -> Result<(), SolveError> {
    let mut state = PosVec::zeros();
    state.fixed_rows_mut::<3>(0).copy_from(&from.pos);
    let mut at = GeometryAt::new();
    if from.sats.len() == meas.len().min(MAX_SATS) {
        at.delays_at = from.atmosphere_at;
        for (e, s) in at.entries.iter_mut().zip(&from.sats) {
            e.atmosphere = s.atmosphere;
        }
    }
    fit_into(meas, atmosphere, cfg, state, &mut at, out)
}

/// The fit of [`solve_into`] from `state`, with the geometry `at` (empty, or carrying a
/// previous fit's delays).
fn fit_into(
    meas: &[Measurement],
    atmosphere: Option<&Atmosphere>,
    cfg: &SolverConfig,
    state: PosVec,
    at: &mut GeometryAt,
    out: &mut Pvt,
) -> Result<(), SolveError> {
    let meas = meas.get(..meas.len().min(MAX_SATS)).unwrap_or(&[]);
    let n = meas.len();
    let mut weights = [1.0; MAX_SATS];
    let weights = weights.get_mut(..n).unwrap_or(&mut []);
    let mut sigma_models = [SigmaModel::EMPTY; MAX_SATS];
    for (model, m) in sigma_models.iter_mut().zip(meas) {
        *model = cfg.sigma_model(m);
    }
    let sigma_models = sigma_models.get(..n).unwrap_or(&[]);
    let problem = Problem { meas, sigma_models, atmosphere, cfg, sin_mask: libm::sin(cfg.elevation_mask) as f32 };
    let (mut state, mut iterations, mut normal) = converge(&problem, at, weights, state)?;
    if let Robust::Huber { k } = cfg.robust {
        for _ in 0..10 {
            let mut normalized = [0.0; MAX_SATS];
            let mut used = [false; MAX_SATS];
            for (((m, g), u), flag) in meas.iter().zip(at.of(&problem, &state)).zip(normalized.iter_mut()).zip(used.iter_mut()) {
                *u = (m.code - g.predicted) / f64::from(g.sigma);
                *flag = g.sin_el >= problem.sin_mask;
            }
            if !update_huber(k, normalized.get(..n).unwrap_or(&[]), used.get(..n).unwrap_or(&[]), weights) {
                break;
            }
            (state, iterations, normal) = converge(&problem, at, weights, state)?;
        }
    }
    let pos = position_of(&state);
    out.atmosphere_at = at.delays_at;
    let sats = &mut out.sats;
    sats.clear();
    let mut clocks = [None; CONSTELLATIONS];
    let (site, geometries) = at.with_site(&problem, &state);
    let mut dop_geometry = DopGeometry::new();
    for ((m, w), g) in meas.iter().zip(weights.iter()).zip(geometries) {
        let used = g.sin_el >= problem.sin_mask;
        let k = m.sat.constellation.index();
        if used {
            if let Some(c) = clocks.get_mut(k) {
                *c = Some(clock_of(&state, k));
            }
        }
        // Capacity equals the input bound, so this push cannot fail.
        let enu = site.as_ref().map(|s| s.to_enu(&g.los.cast::<f64>()));
        let (az, el) = enu.map_or((0.0, core::f64::consts::FRAC_PI_2), |enu| azimuth_elevation_f32_of_enu(&enu));
        if used {
            // Without a site the direction is the zenith, as the elevation reported.
            dop_geometry.add(&enu.unwrap_or(Vec3::new(0.0, 0.0, 1.0)), k);
        }
        let _ = sats.push(SatFit {
            az,
            el,
            code_residual: m.code - g.predicted,
            rate_residual: None,
            code_sigma: f64::from(g.sigma),
            atmosphere: g.atmosphere,
            used,
            robust_weight: *w,
        });
    }
    let radius = pos.norm();
    if !(PLAUSIBLE_RADIUS_M.0..=PLAUSIBLE_RADIUS_M.1).contains(&radius) {
        return Err(SolveError::Implausible);
    }
    out.velocity = solve_velocity(&problem, &pos, geometries, sats).filter(|(v, _)| v.norm() <= PLAUSIBLE_SPEED_MPS);
    let covariance = nalgebra::linalg::Cholesky::new(normal).ok_or(SolveError::SingularGeometry)?.inverse();
    out.pos_covariance = covariance.fixed_view::<3, 3>(0, 0).into_owned();
    out.validity = validity(sats, dop_geometry);
    (out.pos, out.clocks, out.iterations) = (pos, clocks, iterations);
    Ok(())
}

/// Linear WLS for velocity and clock drift from the range rates of used measurements; fills
/// the range-rate residuals of every measurement with a range rate (also those below the
/// mask). `geometries`: each measurement's geometry at the fitted position `pos` (its line
/// of sight). `None` with fewer than 5 range rates (no redundancy).
fn solve_velocity(p: &Problem<'_>, pos: &Vec3, geometries: &[Geometry], sats: &mut [SatFit]) -> Option<(Vec3, f64)> {
    type V4 = SVector<f64, 4>;
    let Problem { meas, sigma_models, cfg, .. } = *p;
    // Each measurement's range-rate observation — minus the satellite's velocity along the
    // line of sight, in f64 (a satellite's 4 km/s need it: the f32 direction would be off by
    // 0.2 mm/s) — and its σ, the same in every pass: computed once (0 without a range rate).
    let (mut observed, mut sigmas) = ([0.0; MAX_SATS], [0.0; MAX_SATS]);
    for ((((y, sigma), m), model), g) in observed.iter_mut().zip(sigmas.iter_mut()).zip(meas).zip(sigma_models).zip(geometries) {
        if let Some(rr) = m.range_rate {
            let to_sat = m.sat_pos - pos;
            (*y, *sigma) = (rr - to_sat.dot(&m.sat_vel) / to_sat.norm(), f64::from(model.rate(cfg, g.sin_el)));
        }
    }
    let row = |g: &Geometry| V4::new(-f64::from(g.los.x), -f64::from(g.los.y), -f64::from(g.los.z), 1.0);
    let observations = || meas.iter().zip(observed.iter().zip(&sigmas)).map(|(m, (y, sigma))| m.range_rate.map(|_| (*y, *sigma)));
    let mut weights = [1.0; MAX_SATS];
    let mut x = V4::zeros();
    // The residuals at `x` (at 0 the observations). Each pass solves for the correction to
    // `x` from them, with the f32 sums' error relative to the correction: the first solve,
    // from 0, is repeated with the same weights, and from then on the solution is within
    // about 10⁻⁹ of the f64 one. Then a pass per Huber re-weighting, as long as the weights
    // change.
    let mut residuals = observed;
    for pass in 0..11 {
        let mut sums = NormalSums::<4>::new();
        let mut count = 0;
        for ((((o, s), g), w), r) in observations().zip(sats.iter()).zip(geometries).zip(weights.iter()).zip(&residuals) {
            if let Some((_, sigma)) = o.filter(|_| s.used) {
                let weight = (w / (sigma * sigma)) as f32;
                sums.add_row(&g.los, 0, weight, weight * *r as f32);
                count += 1;
            }
        }
        if count < 5 {
            return None;
        }
        x += solve_normal(&sums.normal(), &sums.rhs()).ok()?;
        let mut normalized = [0.0; MAX_SATS];
        let mut has = [false; MAX_SATS];
        for (((((o, s), g), r), u), f) in
            observations().zip(sats.iter()).zip(geometries).zip(residuals.iter_mut()).zip(normalized.iter_mut()).zip(has.iter_mut())
        {
            if let Some((y, sigma)) = o.filter(|_| s.used) {
                *r = y - row(g).dot(&x);
                (*u, *f) = (*r / sigma, true);
            }
        }
        if pass == 0 {
            continue;
        }
        let Robust::Huber { k } = cfg.robust else { break };
        let n = meas.len().min(MAX_SATS);
        let w = weights.get_mut(..n).unwrap_or(&mut []);
        if !update_huber(k, normalized.get(..n).unwrap_or(&[]), has.get(..n).unwrap_or(&[]), w) {
            break;
        }
    }
    for ((o, s), g) in observations().zip(sats.iter_mut()).zip(geometries) {
        s.rate_residual = o.map(|(y, _)| y - row(g).dot(&x));
    }
    Some((Vec3::new(x.x, x.y, x.z), x.w))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gnss::geometry::{ecef_to_geodetic, geodetic_to_ecef, range_with_sagnac, Geodetic};
    use crate::gnss::satellite::{Constellation, SatId};

    /// Satellites on a sky grid around `rx`, with exact codes for clocks `clk` and velocity `v`.
    fn synthetic(rx: &Vec3, clk: [f64; 4], v: &Vec3, drift: f64, n: usize) -> heapless::Vec<Measurement, MAX_SATS> {
        let g = ecef_to_geodetic(rx);
        let mut out = heapless::Vec::new();
        for i in 0..n {
            let az = (i as f64) * 2.399; // golden-angle spread
            let el = (20.0 + 60.0 * ((i * 7 % n) as f64) / n as f64).to_radians();
            let enu = Vec3::new(el.cos() * az.sin(), el.cos() * az.cos(), el.sin());
            let (sl, cl, sp, cp) = (g.lon.sin(), g.lon.cos(), g.lat.sin(), g.lat.cos());
            let dir = Vec3::new(-sl * enu.x - sp * cl * enu.y + cp * cl * enu.z, cl * enu.x - sp * sl * enu.y + cp * sl * enu.z, cp * enu.y + sp * enu.z);
            let sat_pos = rx + dir * 2.2e7;
            let sat_vel = Vec3::new(-dir.y, dir.x, 0.3) * 3000.0;
            let constellation = Constellation::ALL[i % 3];
            let sat = SatId { constellation, prn: (i + 1) as u8 };
            let (range, los) = range_with_sagnac(&sat_pos, rx);
            let m = Measurement {
                sat,
                sat_pos,
                sat_vel,
                code: range + clk[constellation.index()],
                range_rate: Some(los.dot(&(sat_vel - v)) + drift),
                cn0: Some(45.0),
                base_cn0: None,
                frequency: 1.57542e9,
                code_sigma: None,
                base_offset: 0.0,
            };
            let _ = out.push(m);
        }
        out
    }

    fn receiver() -> Vec3 {
        geodetic_to_ecef(&Geodetic { lat: 0.593, lon: -2.048, height: 300.0 })
    }

    #[test]
    fn a_fix_off_the_earth_is_refused_and_a_supersonic_velocity_dropped() {
        let cfg = SolverConfig { elevation_mask: -1.0, ..SolverConfig::default() };
        // Measurements consistent with a receiver 200 km up or 100 km down: no fix.
        for height in [200e3, -100e3] {
            let rx = geodetic_to_ecef(&Geodetic { lat: 0.593, lon: -2.048, height });
            let meas = synthetic(&rx, [1.0e5; 4], &Vec3::zeros(), 0.0, 12);
            assert_eq!(solve(&meas, None, &cfg, None), Err(SolveError::Implausible), "{height} m");
        }
        // 90 km up (a balloon's ceiling is 50): a fix.
        let rx = geodetic_to_ecef(&Geodetic { lat: 0.593, lon: -2.048, height: 90e3 });
        assert!(solve(&synthetic(&rx, [1.0e5; 4], &Vec3::zeros(), 0.0, 12), None, &cfg, None).is_ok());
        // The position of a 600 m/s fix stays, its velocity goes; 300 m/s is kept.
        let rx = receiver();
        for (speed, kept) in [(600.0, false), (300.0, true)] {
            let pvt = solve(&synthetic(&rx, [1.0e5; 4], &Vec3::new(speed, 0.0, 0.0), 0.0, 12), None, &cfg, None).unwrap();
            assert!((pvt.pos - rx).norm() < 1e-3);
            assert_eq!(pvt.velocity.is_some(), kept, "{speed} m/s");
        }
    }

    #[test]
    fn exact_measurements_give_the_exact_solution_from_the_earth_centre() {
        let rx = receiver();
        let v = Vec3::new(10.0, -5.0, 1.0);
        let clk = [1.2e5, 1.2e5 + 30.0, 1.2e5 - 12.0, 0.0];
        let meas = synthetic(&rx, clk, &v, 77.0, 12);
        for (robust, levenberg_marquardt) in
            [(Robust::Plain, false), (Robust::Huber { k: 2.0 }, false), (Robust::Plain, true), (Robust::Huber { k: 2.0 }, true)]
        {
            let cfg = SolverConfig { robust, levenberg_marquardt, ..SolverConfig::default() };
            let pvt = solve(&meas, None, &cfg, None).unwrap();
            assert!((pvt.pos - rx).norm() < 1e-3, "{}", (pvt.pos - rx).norm());
            assert!((pvt.clocks[1].unwrap() - clk[1]).abs() < 1e-3);
            assert_eq!(pvt.clocks[3], None);
            let (vel, drift) = pvt.velocity.unwrap();
            assert!((vel - v).norm() < 1e-6 && (drift - 77.0).abs() < 1e-6, "{} {}", (vel - v).norm(), drift - 77.0);
            assert!(pvt.sats.iter().all(|s| s.code_residual.abs() < 1e-3 && s.used));
        }
    }

    #[test]
    fn huber_resists_one_gross_error_that_plain_wls_absorbs() {
        let rx = receiver();
        let mut meas = synthetic(&rx, [0.0; 4], &Vec3::zeros(), 0.0, 14);
        meas[4].code += 80.0;
        let plain = solve(&meas, None, &SolverConfig { robust: Robust::Plain, ..Default::default() }, None).unwrap();
        let huber = solve(&meas, None, &SolverConfig::default(), None).unwrap();
        let (e_plain, e_huber) = ((plain.pos - rx).norm(), (huber.pos - rx).norm());
        assert!(e_huber < e_plain / 3.0, "plain {e_plain} huber {e_huber}");
        assert!(huber.sats[4].robust_weight < 0.2);
        assert!(huber.sats[4].code_residual > 60.0);
    }

    #[test]
    fn error_cases_are_reported() {
        let rx = receiver();
        let meas = synthetic(&rx, [0.0; 4], &Vec3::zeros(), 0.0, 12);
        let cfg = SolverConfig::default();
        // Three constellations need 6 measurements.
        assert_eq!(solve(&meas[..5], None, &cfg, None), Err(SolveError::TooFewSatellites { used: 5, needed: 6 }));
        assert!(matches!(solve(&[], None, &cfg, None), Err(SolveError::TooFewSatellites { .. })));
        // All satellites in one direction: singular.
        let mut same = meas.clone();
        for m in same.iter_mut() {
            m.sat_pos = meas[0].sat_pos;
            m.code = meas[0].code;
        }
        assert!(matches!(solve(&same, None, &cfg, Some(rx)), Err(SolveError::SingularGeometry | SolveError::NoConvergence)));
        // Nonsense codes: no convergence within one iteration.
        let mut wild = meas.clone();
        for (i, m) in wild.iter_mut().enumerate() {
            m.code += 1e7 * (i as f64 - 6.0);
        }
        let once = SolverConfig { max_iterations: 1, ..cfg };
        assert_eq!(solve(&wild, None, &once, None), Err(SolveError::NoConvergence));
    }

    /// The UD delay of `m` at `pos`, computed afresh.
    fn exact_delay(m: &Measurement, pos: &Vec3, atmosphere: &Atmosphere) -> f64 {
        let site = Site::at(pos);
        let (_, los) = range_with_sagnac(&m.sat_pos, pos);
        atmosphere_delay(m, &site.geodetic, &site.enu.cast(), &los.cast(), atmosphere, &Troposphere::at(&site.geodetic))
    }

    /// UD measurements of `rx` with the exact delays of the broadcast ionosphere and the
    /// troposphere added to the codes.
    fn with_delays(rx: &Vec3, atmosphere: &Atmosphere) -> heapless::Vec<Measurement, MAX_SATS> {
        let mut meas = synthetic(rx, [3.0e4; 4], &Vec3::zeros(), 0.0, 14);
        for m in meas.iter_mut() {
            m.code += exact_delay(m, rx, atmosphere);
        }
        meas
    }

    #[test]
    fn incremental_ranges_stay_within_micrometres_of_the_exact_ones() {
        // Satellites all over a receiver's sky (MEO to GEO distances), the receiver moved from
        // the base point by up to the increment radius in every direction: the range within
        // 0.3 µm of the exact f64 one (Sagnac term included), the direction within 3e-7.
        let base = receiver();
        let (mut worst_range, mut worst_los) = (0.0f64, 0.0f64);
        for (i, m) in synthetic(&base, [0.0; 4], &Vec3::zeros(), 0.0, 24).iter().enumerate() {
            let radius = [2.0e7, 2.6e7, 3.6e7][i % 3];
            let m = Measurement { sat_pos: base + (m.sat_pos - base).normalize() * radius, ..*m };
            let r = BaseRange::at(&m, &base);
            assert_eq!(r.range, range_with_sagnac(&m.sat_pos, &base).0);
            for j in 0..50 {
                let t = f64::from(j) * 0.77;
                let delta = Vec3::new(libm::cos(t) * libm::sin(2.1 * t), libm::sin(t) * libm::sin(2.1 * t), libm::cos(2.1 * t))
                    * (INCREMENT_RADIUS_M * f64::from(j % 10 + 1) / 10.0);
                let delta_f32 = delta.cast::<f32>();
                let (range, los) = r.moved(&delta_f32, delta_f32.norm_squared());
                let (exact, exact_los) = range_with_sagnac(&m.sat_pos, &(base + delta));
                worst_range = worst_range.max((range - exact).abs());
                worst_los = worst_los.max((los.cast::<f64>() - exact_los).norm());
            }
        }
        assert!(worst_range < 3e-7 && worst_los < 3e-7, "{worst_range} m, {worst_los}");
    }

    #[test]
    fn kept_atmospheric_delays_stay_within_a_millimetre_of_the_exact_ones() {
        let atmosphere = Atmosphere { klobuchar: Klobuchar::DEFAULT, tow: 50_000.0 };
        let rx = receiver();
        let meas = with_delays(&rx, &atmosphere);
        for levenberg_marquardt in [false, true] {
            let cfg = SolverConfig { levenberg_marquardt, ..SolverConfig::default() };
            // From the Earth's centre the first delays are computed kilometres away: the
            // converged fit recomputes them where it ended.
            let pvt = solve(&meas, Some(&atmosphere), &cfg, None).unwrap();
            assert!((pvt.pos - rx).norm() < 2e-3, "{} m", (pvt.pos - rx).norm());
            let at = pvt.atmosphere_at.unwrap();
            assert!((at - pvt.pos).norm() <= ATMOSPHERE_REUSE_M);
            for (m, s) in meas.iter().zip(&pvt.sats) {
                assert!(s.atmosphere > 2.0 && (s.atmosphere - exact_delay(m, &pvt.pos, &atmosphere)).abs() < 2e-3);
            }
            // A refit that stays put keeps the delays bit for bit; one whose codes move the
            // receiver 30 m east converges there with delays computed there.
            let mut kept = Pvt::EMPTY;
            refit_into(&meas, Some(&atmosphere), &cfg, &pvt, &mut kept).unwrap();
            assert!(kept.sats.iter().zip(&pvt.sats).all(|(a, b)| a.atmosphere.to_bits() == b.atmosphere.to_bits()));
            let site = Site::at(&rx);
            let moved_rx = rx + site.enu.row(0).transpose() * 30.0;
            let moved = with_delays(&moved_rx, &atmosphere);
            let mut refit = Pvt::EMPTY;
            refit_into(&moved, Some(&atmosphere), &cfg, &pvt, &mut refit).unwrap();
            assert!((refit.pos - moved_rx).norm() < 2e-3, "{} m", (refit.pos - moved_rx).norm());
            assert!((refit.atmosphere_at.unwrap() - refit.pos).norm() <= ATMOSPHERE_REUSE_M);
        }
        // SD: no delays.
        assert_eq!(solve(&synthetic(&rx, [0.0; 4], &Vec3::zeros(), 0.0, 12), None, &SolverConfig::default(), None).unwrap().atmosphere_at, None);
    }

    #[test]
    fn goggps_weights_are_monotone_and_pinned() {
        assert!((cn0_variance_factor(50.0) - 1.0).abs() < 1e-12);
        assert_eq!(
            cn0_variance_factor(30.5),
            libm::pow(10.0, 19.5 / 20.0) * ((30.0 / 100.0 - 1.0) / -40.0 * -19.5 + 1.0),
            "between whole dB-Hz: the power itself"
        );
        assert!((cn0_variance_factor(10.0) - 30.0).abs() < 1e-9);
        assert!(cn0_variance_factor(20.0) > cn0_variance_factor(30.0));
        assert_eq!(cn0_variance_factor(60.0), 1.0);
        let cfg = SolverConfig::default();
        let rx = receiver();
        let m = synthetic(&rx, [0.0; 4], &Vec3::zeros(), 0.0, 6)[0];
        let high = cfg.modelled_code_sigma(&m, 1.5);
        let low = cfg.modelled_code_sigma(&m, 0.3);
        assert!(low > 3.0 * high);
        let fixed = Measurement { code_sigma: Some(500.0), ..m };
        assert_eq!(cfg.modelled_code_sigma(&fixed, 0.3), 500.0);
    }

    #[test]
    fn cn0_powers_are_libms() {
        for (k, bits) in POWERS_OF_WHOLE_CN0.iter().enumerate() {
            assert_eq!(*bits, libm::pow(10.0, -(k as f64 - 50.0) / 20.0).to_bits(), "{k} dB-Hz");
        }
    }
}
