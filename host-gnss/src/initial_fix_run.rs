//! The initial fix over a whole scenario: the base receiver's clock jumps repaired and its
//! epochs sorted, then every rover epoch through `shared_model::engine::driver::EpochDriver` (the
//! rover's clock-jump repair, the base epoch, the initial WLS and the tokens, as the
//! co-processor and every other path do), errors against truth.

use crate::evaluation::{error_stats, ErrorStats};
use crate::scenario::{Category, Scenario};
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
    /// The fix or why there is none.
    pub result: Result<InitialFix, EpochFailure>,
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

/// A scenario's receivers ready for epoch-by-epoch processing: the base epochs with their
/// clock jumps repaired and sorted (SD mode), the broadcast ionosphere. The rover epochs stay
/// raw: the epoch driver repairs them in order.
pub struct ReceiverStreams<'s> {
    /// Rover epochs as recorded.
    pub rover: &'s [ObsEpoch],
    /// Base epochs (sorted), surveyed position, in SD mode.
    pub base: Option<(Vec<ObsEpoch>, Vec3)>,
    /// Base clock jumps repaired.
    pub base_clock_jumps: u32,
    /// Broadcast ionosphere (default coefficients when the navigation data has none).
    pub klobuchar: Klobuchar,
}

impl<'s> ReceiverStreams<'s> {
    /// The streams of `scenario`; SD when it has a base and neither the options nor the
    /// manifest ask for UD.
    pub fn new(scenario: &'s Scenario, opts: &InitialFixOptions) -> Self {
        let mut base_clock_jumps = 0;
        let base = scenario.base.as_ref().filter(|_| !opts.force_ud && !scenario.manifest.undifferenced).map(|b| {
            let mut epochs = b.obs.epochs.clone();
            let mut repair = ClockJumpRepair::new();
            // Base epochs with an inconsistent clock (damaged data) are left out, as the stream
            // engine leaves them out.
            epochs.retain_mut(|e| repair.repair(e).is_ok());
            base_clock_jumps = repair.jumps();
            epochs.sort_by(|x, y| x.time.diff(y.time).total_cmp(&0.0));
            (epochs, b.position)
        });
        let klobuchar = scenario.nav.klobuchar.unwrap_or(Klobuchar::DEFAULT);
        ReceiverStreams { rover: &scenario.rover.epochs, base, base_clock_jumps, klobuchar }
    }

    /// SD or UD.
    pub fn mode(&self) -> Mode {
        if self.base.is_some() {
            Mode::SingleDifferenced
        } else {
            Mode::Undifferenced
        }
    }

    /// What a rover epoch at `t` may difference against (SD mode): the base epochs either
    /// side of `t`; `None` in UD mode.
    pub fn base_for(&self, t: GpsTime) -> Option<BaseCandidates<'_>> {
        let (epochs, position) = self.base.as_ref()?;
        let i = epochs.partition_point(|e| e.time.diff(t) < 0.0);
        let at = |k: Option<usize>| k.and_then(|k| epochs.get(k));
        Some(BaseCandidates { position: *position, epochs: [at(i.checked_sub(1)), at(Some(i))] })
    }
}

/// Error of `pos` at time `t` against the scenario's truth, when it has one there.
pub fn error_at(scenario: &Scenario, t: GpsTime, pos: &Vec3) -> Option<PositionError> {
    let truth = scenario.truth.as_ref()?.at(t)?;
    Some(error_against(pos, &truth))
}

/// Runs the epoch driver on every rover epoch; `progress` is called once per epoch.
pub fn run_initial_fix(scenario: &Scenario, opts: &InitialFixOptions, progress: &mut dyn FnMut()) -> InitialFixRun {
    let streams = ReceiverStreams::new(scenario, opts);
    let mut run = InitialFixRun {
        mode: streams.mode(),
        epochs: Vec::with_capacity(streams.rover.len()),
        rover_clock_jumps: 0,
        base_clock_jumps: streams.base_clock_jumps,
        rejections: Rejections::default(),
        rule_counts: RuleCounts::default(),
    };
    let mut driver = EpochDriver::new(opts.solver, opts.template);
    let (mut fix, mut tokens) = (InitialFix::EMPTY, heapless::Vec::new());
    for raw in streams.rover {
        let mut epoch = raw.clone();
        // An inconsistent epoch fails its step (EpochFailure::InconsistentClock).
        let _ = driver.repair(&mut epoch);
        let result = driver.step_into(&epoch, streams.base_for(epoch.time).as_ref(), &scenario.nav.ephemerides, &streams.klobuchar, &mut fix, &mut tokens);
        match &result {
            Ok(()) => run.rejections.add(&fix.epoch.rejections),
            Err(EpochFailure::Initial(e)) => run.rejections.add(&e.rejections),
            Err(EpochFailure::NoBase | EpochFailure::InconsistentClock) => {}
        }
        let result = result.map(|()| fix.clone());
        let error = result.as_ref().ok().and_then(|fix| error_at(scenario, fix.time, &fix.pvt.pos));
        run.epochs.push(EpochOutcome { tag: epoch.time, result, tokens: tokens.to_vec(), error });
        progress();
    }
    (run.rover_clock_jumps, run.rule_counts) = (driver.clock_jumps(), *driver.rule_counts());
    run
}

/// The table row of a run.
pub fn summarize(scenario: &Scenario, run: &InitialFixRun) -> RunSummary {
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
