//! The baseline over a whole scenario: clock-jump repair of both receivers, base epoch
//! matching, one `shared_model::baseline::solve_epoch` per rover epoch, errors against truth.

use crate::evaluation::{error_stats, ErrorStats};
use crate::scenario::{Category, Scenario};
use shared_model::atmosphere::Klobuchar;
use shared_model::baseline::{solve_epoch, Base, BaselineError, BaselineFix, Mode, Rejections};
use shared_model::clock_jump::ClockJumpRepair;
use shared_model::geometry::{ecef_to_enu, ecef_to_geodetic};
use shared_model::observables::ObsEpoch;
use shared_model::solver::SolverConfig;
use shared_model::time::GpsTime;
use shared_model::Vec3;

/// Options of a baseline run.
#[derive(Debug, Clone, Copy)]
pub struct BaselineOptions {
    /// Undifferenced even when the scenario has a base.
    pub force_ud: bool,
    /// Solver noise model, mask and robust mode.
    pub solver: SolverConfig,
    /// Largest rover−base epoch time difference (s) for single differencing.
    pub max_base_age_s: f64,
}

impl Default for BaselineOptions {
    fn default() -> Self {
        BaselineOptions { force_ud: false, solver: SolverConfig::default(), max_base_age_s: 1.5 }
    }
}

/// Position error against the truth (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PositionError {
    /// 3D error.
    pub d3: f64,
    /// Horizontal error (local east-north plane of the truth).
    pub horizontal: f64,
}

/// Why a rover epoch has no fix.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EpochFailure {
    /// SD mode and no base epoch within the allowed age.
    NoBaseEpoch,
    /// The baseline solver failed.
    Baseline(BaselineError),
}

/// One rover epoch of a run.
#[derive(Debug, Clone)]
pub struct EpochOutcome {
    /// Rover time tag after clock-jump repair.
    pub tag: GpsTime,
    /// The fix or why there is none.
    pub result: Result<BaselineFix, EpochFailure>,
    /// Error against truth, when both exist.
    pub error: Option<PositionError>,
}

/// A whole scenario's baseline.
#[derive(Debug, Clone)]
pub struct BaselineRun {
    /// SD or UD.
    pub mode: Mode,
    /// One per rover epoch.
    pub epochs: Vec<EpochOutcome>,
    /// Rover clock jumps repaired.
    pub rover_clock_jumps: u32,
    /// Base clock jumps repaired.
    pub base_clock_jumps: u32,
    /// Observations that gave no measurement, summed over epochs.
    pub rejections: Rejections,
}

/// Per-scenario summary: the printed table row.
#[derive(Debug, Clone)]
pub struct RunSummary {
    /// Scenario name.
    pub name: String,
    /// Category.
    pub category: Category,
    /// SD or UD.
    pub mode: Mode,
    /// Rover epochs.
    pub epochs: usize,
    /// Epochs with a fix.
    pub solved: usize,
    /// 3D error statistics over epochs with fix and truth.
    pub d3: Option<ErrorStats>,
    /// Horizontal error statistics.
    pub horizontal: Option<ErrorStats>,
}

impl RunSummary {
    /// Share of rover epochs with a fix.
    pub fn availability(&self) -> f64 {
        if self.epochs == 0 {
            0.0
        } else {
            self.solved as f64 / self.epochs as f64
        }
    }
}

/// Applies clock-jump repair to a receiver's epochs in place; returns the jumps found.
pub fn repair_clock_jumps(epochs: &mut [ObsEpoch]) -> u32 {
    let mut repair = ClockJumpRepair::new();
    for e in epochs.iter_mut() {
        repair.repair(e);
    }
    repair.jumps()
}

/// The base epoch nearest `t` within `max_age` seconds (`epochs` sorted by time).
fn nearest_epoch(epochs: &[ObsEpoch], t: GpsTime, max_age: f64) -> Option<&ObsEpoch> {
    let i = epochs.partition_point(|e| e.time.diff(t) < 0.0);
    [i.checked_sub(1), Some(i)]
        .into_iter()
        .flatten()
        .filter_map(|k| epochs.get(k))
        .min_by(|a, b| a.time.diff(t).abs().total_cmp(&b.time.diff(t).abs()))
        .filter(|e| e.time.diff(t).abs() <= max_age)
}

/// Error of `pos` against the truth position `truth`.
pub fn error_against(pos: &Vec3, truth: &Vec3) -> PositionError {
    let enu = ecef_to_enu(&(pos - truth), &ecef_to_geodetic(truth));
    PositionError { d3: (pos - truth).norm(), horizontal: (enu.x * enu.x + enu.y * enu.y).sqrt() }
}

/// A scenario's receivers ready for epoch-by-epoch processing: clock jumps repaired, base
/// epochs sorted (SD mode) and the broadcast ionosphere.
pub struct ReceiverStreams {
    /// Rover epochs after clock-jump repair.
    pub rover: Vec<ObsEpoch>,
    /// Base epochs (sorted), surveyed position, in SD mode.
    pub base: Option<(Vec<ObsEpoch>, Vec3)>,
    /// Rover clock jumps repaired.
    pub rover_clock_jumps: u32,
    /// Base clock jumps repaired.
    pub base_clock_jumps: u32,
    /// Broadcast ionosphere (default coefficients when the navigation data has none).
    pub klobuchar: Klobuchar,
    /// Largest rover−base epoch time difference (s).
    pub max_base_age_s: f64,
}

impl ReceiverStreams {
    /// The streams of `scenario`; SD when it has a base and neither the options nor the
    /// manifest ask for UD.
    pub fn new(scenario: &Scenario, opts: &BaselineOptions) -> Self {
        let mut rover = scenario.rover.epochs.clone();
        let rover_clock_jumps = repair_clock_jumps(&mut rover);
        let mut base_clock_jumps = 0;
        let base = scenario.base.as_ref().filter(|_| !opts.force_ud && !scenario.manifest.undifferenced).map(|b| {
            let mut epochs = b.obs.epochs.clone();
            base_clock_jumps = repair_clock_jumps(&mut epochs);
            epochs.sort_by(|x, y| x.time.diff(y.time).total_cmp(&0.0));
            (epochs, b.position)
        });
        let klobuchar = scenario.nav.klobuchar.unwrap_or(Klobuchar::DEFAULT);
        ReceiverStreams { rover, base, rover_clock_jumps, base_clock_jumps, klobuchar, max_base_age_s: opts.max_base_age_s }
    }

    /// SD or UD.
    pub fn mode(&self) -> Mode {
        if self.base.is_some() {
            Mode::SingleDifferenced
        } else {
            Mode::Undifferenced
        }
    }

    /// The base epoch for a rover epoch at `t`: `Ok(None)` in UD mode, an error when SD
    /// mode has no base epoch close enough.
    pub fn base_for(&self, t: GpsTime) -> Result<Option<Base<'_>>, EpochFailure> {
        match &self.base {
            None => Ok(None),
            Some((epochs, pos)) => nearest_epoch(epochs, t, self.max_base_age_s).map(|e| Some(Base { epoch: e, position: *pos })).ok_or(EpochFailure::NoBaseEpoch),
        }
    }
}

/// Error of `pos` at time `t` against the scenario's truth, when it has one there.
pub fn error_at(scenario: &Scenario, t: GpsTime, pos: &Vec3) -> Option<PositionError> {
    let truth = scenario.truth.as_ref()?.at(t)?;
    Some(error_against(pos, &truth))
}

/// Runs the baseline on every rover epoch; `progress` is called once per epoch.
pub fn run_baseline(scenario: &Scenario, opts: &BaselineOptions, progress: &mut dyn FnMut()) -> BaselineRun {
    let streams = ReceiverStreams::new(scenario, opts);
    let mut run = BaselineRun {
        mode: streams.mode(),
        epochs: Vec::with_capacity(streams.rover.len()),
        rover_clock_jumps: streams.rover_clock_jumps,
        base_clock_jumps: streams.base_clock_jumps,
        rejections: Rejections::default(),
    };
    let mut previous: Option<Vec3> = None;
    for epoch in &streams.rover {
        let result = streams.base_for(epoch.time).and_then(|b| {
            solve_epoch(epoch, b.as_ref(), &scenario.nav.ephemerides, &streams.klobuchar, &opts.solver, previous).map_err(EpochFailure::Baseline)
        });
        match &result {
            Ok(fix) => run.rejections.add(&fix.epoch.rejections),
            Err(EpochFailure::Baseline(e)) => run.rejections.add(&e.rejections),
            Err(EpochFailure::NoBaseEpoch) => {}
        }
        previous = result.as_ref().ok().map(|f| f.pvt.pos);
        let error = result.as_ref().ok().and_then(|fix| error_at(scenario, fix.time, &fix.pvt.pos));
        run.epochs.push(EpochOutcome { tag: epoch.time, result, error });
        progress();
    }
    run
}

/// The table row of a run.
pub fn summarize(scenario: &Scenario, run: &BaselineRun) -> RunSummary {
    let d3: Vec<f64> = run.epochs.iter().filter_map(|e| e.error.map(|x| x.d3)).collect();
    let h: Vec<f64> = run.epochs.iter().filter_map(|e| e.error.map(|x| x.horizontal)).collect();
    RunSummary {
        name: scenario.manifest.name.clone(),
        category: scenario.manifest.category,
        mode: run.mode,
        epochs: run.epochs.len(),
        solved: run.epochs.iter().filter(|e| e.result.is_ok()).count(),
        d3: error_stats(&d3),
        horizontal: error_stats(&h),
    }
}
