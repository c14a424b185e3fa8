//! The initial fix over a scenario, epoch by epoch as its receivers' streams are read: the base
//! receiver's clock jumps repaired and its epochs held in time order in a window around the
//! rover's time ([`BaseWindow`]), then every rover epoch through
//! `shared_model::engine::driver::EpochDriver` (the rover's clock-jump repair, the base epoch,
//! the initial WLS and the tokens, as the co-processor and every other path do), errors against
//! truth. [`for_each_initial_fix`] hands each epoch on as it is done (memory bounded by the
//! windows: `dlepvt baseline`); [`run_initial_fix`] keeps them all for a loaded scenario.

use crate::error::IngestError;
use crate::evaluation::{error_stats, ErrorStats};
use crate::rinex::nav::NavData;
use crate::scenario::{Category, Manifest, Scenario};
use crate::time_window::{TimeWindow, Timed};
use shared_model::engine::driver::{BaseCandidates, EpochDriver, EpochFailure};
use shared_model::fix::initial::{InitialFix, Mode, Rejections};
use shared_model::fix::solver::SolverConfig;
use shared_model::gnss::atmosphere::Klobuchar;
use shared_model::gnss::clock_jump::ClockJumpRepair;
use shared_model::gnss::geometry::{ecef_to_enu, ecef_to_geodetic};
use shared_model::gnss::observables::ObsEpoch;
use shared_model::gnss::time::GpsTime;
use shared_model::learned::tokens::{Cn0Template, RuleCounts, Token};
use shared_model::Vec3;

/// Options of an initial-fix run.
#[derive(Debug, Clone, Copy)]
pub struct InitialFixOptions {
    /// Undifferenced even when the scenario has a base.
    pub force_ud: bool,
    /// Solver noise model, mask and robust mode.
    pub solver: SolverConfig,
    /// UD clear-sky C/N0 template of the tokens (C/N0 ratio substitute).
    pub template: Cn0Template,
}

impl Default for InitialFixOptions {
    fn default() -> Self {
        InitialFixOptions { force_ud: false, solver: SolverConfig::default(), template: Cn0Template::TYPICAL_U_BLOX_L1 }
    }
}

/// Position error against the truth (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PositionError {
    /// 3D error.
    pub d3: f64,
    /// Horizontal error (local east-north plane of the truth).
    pub horizontal: f64,
    /// Vertical error: the absolute up component at the truth.
    pub vertical: f64,
}

/// One rover epoch of a run.
#[derive(Debug, Clone)]
pub struct EpochOutcome {
    /// Rover time tag after clock-jump repair.
    pub tag: GpsTime,
    /// The fix (boxed: it is large and handed on by value) or why there is none.
    pub result: Result<Box<InitialFix>, EpochFailure>,
    /// The fix's tokens, one per measurement (none without a fix).
    pub tokens: Vec<Token>,
    /// Error against truth, when both exist.
    pub error: Option<PositionError>,
}

/// A whole scenario's initial fixes.
#[derive(Debug, Clone)]
pub struct InitialFixRun {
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
    /// The tokens' counts by inclusion rule.
    pub rule_counts: RuleCounts,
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

/// Error of `pos` against the truth position `truth`.
pub fn error_against(pos: &Vec3, truth: &Vec3) -> PositionError {
    let enu = ecef_to_enu(&(pos - truth), &ecef_to_geodetic(truth));
    PositionError { d3: (pos - truth).norm(), horizontal: (enu.x * enu.x + enu.y * enu.y).sqrt(), vertical: enu.z.abs() }
}

/// Epochs a receiver's stream yields: read from a file as they are needed, or from memory.
pub type EpochSource<'s> = Box<dyn Iterator<Item = Result<ObsEpoch, IngestError>> + Send + 's>;

/// Base epochs beyond the rover's time that the window reads before it takes the first as the
/// next one: a base file's epochs may be out of time order by this many places.
pub const BASE_LOOKAHEAD: usize = 8;
/// Base epochs before the rover's time that the window keeps, for rover time tags that step
/// back (after a repaired clock jump).
pub const BASE_HISTORY: usize = 8;

impl Timed for ObsEpoch {
    fn time(&self) -> GpsTime {
        self.time
    }
}

/// A receiver's epochs with their clock jumps repaired in file order; epochs with an
/// inconsistent clock are left out, as the stream engine leaves them out.
pub struct Repaired<'s> {
    source: EpochSource<'s>,
    repair: ClockJumpRepair,
}

impl Iterator for Repaired<'_> {
    type Item = Result<ObsEpoch, IngestError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            let mut epoch = match self.source.next()? {
                Ok(epoch) => epoch,
                Err(e) => return Some(Err(e)),
            };
            if self.repair.repair(&mut epoch).is_ok() {
                return Some(Ok(epoch));
            }
        }
    }
}

/// The base epochs around the rover's time ([`Repaired`]), read from the base stream as the
/// rover's time advances ([`TimeWindow`] of [`BASE_LOOKAHEAD`] and [`BASE_HISTORY`] epochs):
/// memory is bounded by the window, not by the base file.
pub struct BaseWindow<'s> {
    window: TimeWindow<ObsEpoch, Repaired<'s>>,
    position: Vec3,
}

impl<'s> BaseWindow<'s> {
    /// The window over `source`, the base at surveyed ECEF `position` (m).
    pub fn new(source: EpochSource<'s>, position: Vec3) -> Self {
        let repaired = Repaired { source, repair: ClockJumpRepair::new() };
        BaseWindow { window: TimeWindow::new(repaired, BASE_LOOKAHEAD, BASE_HISTORY), position }
    }

    /// What a rover epoch at `t` may difference against: the base epochs either side of `t`.
    pub fn candidates(&mut self, t: GpsTime) -> Result<BaseCandidates<'_>, IngestError> {
        Ok(BaseCandidates { position: self.position, epochs: self.window.around(t)? })
    }

    /// Reads the rest of the base stream; returns the clock jumps repaired over all of it.
    pub fn finish(self) -> Result<u32, IngestError> {
        let mut rest = self.window.into_source();
        for epoch in rest.by_ref() {
            epoch?;
        }
        Ok(rest.repair.jumps())
    }
}

/// A scenario's receivers ready for epoch-by-epoch processing: the rover's epochs as recorded
/// (the epoch driver repairs them in order), the base window in SD mode, the broadcast
/// ionosphere.
pub struct ReceiverStreams<'s> {
    /// Rover epochs as recorded.
    pub rover: EpochSource<'s>,
    /// The base epochs around the rover's time, in SD mode.
    pub base: Option<BaseWindow<'s>>,
    /// Broadcast ionosphere (default coefficients when the navigation data has none).
    pub klobuchar: Klobuchar,
}

impl<'s> ReceiverStreams<'s> {
    /// The streams of a loaded `scenario`; SD when it has a base and neither the options nor
    /// the manifest ask for UD.
    pub fn new(scenario: &'s Scenario, opts: &InitialFixOptions) -> Self {
        let base = scenario.base.as_ref().filter(|_| differenced(&scenario.manifest, opts));
        ReceiverStreams {
            rover: Box::new(scenario.rover.epochs.iter().cloned().map(Ok)),
            base: base.map(|b| BaseWindow::new(Box::new(b.obs.epochs.iter().cloned().map(Ok)), b.position)),
            klobuchar: scenario.nav.klobuchar.unwrap_or(Klobuchar::DEFAULT),
        }
    }

    /// SD or UD.
    pub fn mode(&self) -> Mode {
        if self.base.is_some() {
            Mode::SingleDifferenced
        } else {
            Mode::Undifferenced
        }
    }
}

/// Whether a scenario with a base is processed single-differenced: unless the options or the
/// manifest ask for UD.
pub fn differenced(manifest: &Manifest, opts: &InitialFixOptions) -> bool {
    !opts.force_ud && !manifest.undifferenced
}

/// What a run counts over all its epochs.
#[derive(Debug, Clone, Copy, Default)]
pub struct RunCounts {
    /// Rover clock jumps repaired.
    pub rover_clock_jumps: u32,
    /// Base clock jumps repaired.
    pub base_clock_jumps: u32,
    /// Observations that gave no measurement, summed over epochs.
    pub rejections: Rejections,
    /// The tokens' counts by inclusion rule.
    pub rule_counts: RuleCounts,
}

/// Runs the epoch driver on each rover epoch of `streams` as it is read, handing each outcome
/// to `each` before the next epoch is read (errors against `truth_at`, the reference position
/// at a time when there is one); stops at the first error of a stream or of `each`.
pub fn for_each_initial_fix<E: From<IngestError>>(
    mut streams: ReceiverStreams<'_>,
    nav: &NavData,
    mut truth_at: impl FnMut(GpsTime) -> Result<Option<Vec3>, IngestError>,
    opts: &InitialFixOptions,
    mut each: impl FnMut(EpochOutcome) -> Result<(), E>,
) -> Result<RunCounts, E> {
    let mut counts = RunCounts::default();
    let mut driver = EpochDriver::new(opts.solver, opts.template);
    let (mut fix, mut tokens) = (InitialFix::EMPTY, heapless::Vec::new());
    for raw in streams.rover.by_ref() {
        let mut epoch = raw?;
        // An inconsistent epoch fails its step (EpochFailure::InconsistentClock).
        let _ = driver.repair(&mut epoch);
        let base = streams.base.as_mut().map(|b| b.candidates(epoch.time)).transpose()?;
        let result = driver.step_into(&epoch, base.as_ref(), &nav.ephemerides, &streams.klobuchar, &mut fix, &mut tokens);
        match &result {
            Ok(()) => counts.rejections.add(&fix.epoch.rejections),
            Err(EpochFailure::Initial(e)) => counts.rejections.add(&e.rejections),
            Err(EpochFailure::NoBase | EpochFailure::InconsistentClock) => {}
        }
        let result = result.map(|()| Box::new(fix.clone()));
        let error = match &result {
            Ok(fix) => truth_at(fix.time)?.map(|truth| error_against(&fix.pvt.pos, &truth)),
            Err(_) => None,
        };
        each(EpochOutcome { tag: epoch.time, result, tokens: tokens.to_vec(), error })?;
    }
    (counts.rover_clock_jumps, counts.rule_counts) = (driver.clock_jumps(), *driver.rule_counts());
    counts.base_clock_jumps = streams.base.map(BaseWindow::finish).transpose()?.unwrap_or(0);
    Ok(counts)
}

/// Runs the epoch driver on every rover epoch of a loaded scenario; `progress` is called once
/// per epoch.
pub fn run_initial_fix(scenario: &Scenario, opts: &InitialFixOptions, progress: &mut dyn FnMut()) -> InitialFixRun {
    let streams = ReceiverStreams::new(scenario, opts);
    let mode = streams.mode();
    let mut epochs = Vec::with_capacity(scenario.rover.epochs.len());
    let truth_at = |t| Ok(scenario.truth.as_ref().and_then(|truth| truth.at(t)));
    let counts = for_each_initial_fix::<IngestError>(streams, &scenario.nav, truth_at, opts, |outcome| {
        epochs.push(outcome);
        progress();
        Ok(())
    });
    // Epochs in memory cannot fail to read.
    let counts = counts.unwrap_or_default();
    InitialFixRun {
        mode,
        epochs,
        rover_clock_jumps: counts.rover_clock_jumps,
        base_clock_jumps: counts.base_clock_jumps,
        rejections: counts.rejections,
        rule_counts: counts.rule_counts,
    }
}

/// The counts of a table row, added up epoch by epoch.
#[derive(Debug, Clone, Default)]
pub struct RunTally {
    epochs: usize,
    solved: usize,
    d3: Vec<f64>,
    horizontal: Vec<f64>,
}

impl RunTally {
    /// Counts one more rover epoch.
    pub fn add(&mut self, e: &EpochOutcome) {
        self.epochs += 1;
        self.solved += usize::from(e.result.is_ok());
        if let Some(x) = e.error {
            self.d3.push(x.d3);
            self.horizontal.push(x.horizontal);
        }
    }

    /// The table row of the epochs counted, for scenario `manifest` in `mode`.
    pub fn summary(&self, manifest: &Manifest, mode: Mode) -> RunSummary {
        RunSummary {
            name: manifest.name.clone(),
            category: manifest.category,
            mode,
            epochs: self.epochs,
            solved: self.solved,
            d3: error_stats(&self.d3),
            horizontal: error_stats(&self.horizontal),
        }
    }
}

/// The table row of a run.
pub fn summarize(scenario: &Scenario, run: &InitialFixRun) -> RunSummary {
    let mut tally = RunTally::default();
    run.epochs.iter().for_each(|e| tally.add(e));
    tally.summary(&scenario.manifest, run.mode)
}
