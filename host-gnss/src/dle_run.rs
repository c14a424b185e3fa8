//! DLE-PVT over a whole scenario: the `shared-model` engine fed every rover epoch in order,
//! evaluated on the epochs of one split. Epochs of other splits go through the engine's epoch
//! driver only ([`Engine::skip`]): clock repair, fixes and tokens are those of `prepare` and
//! of the co-processor, and the window's history ends at every block boundary, as training
//! windows do. Gives the errors (3D, horizontal, vertical) of the reference fit and of DLE-PVT against truth.

use crate::initial_fix_run::{error_against, InitialFixOptions, PositionError, ReceiverStreams};
use crate::scenario::{Category, Scenario};
use crate::split::{Split, SplitName};
use shared_model::engine::{Engine, Network};
use shared_model::fix::initial::Mode;
use shared_model::fix::solver::Solution;
use shared_model::gnss::time::GpsTime;
use shared_model::learned::inference::Prediction;
use shared_model::learned::tokens::Token;
use shared_model::Vec3;

/// The network's output for one token of an epoch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TokenOutput {
    /// The token (satellite, angles, velocity, multipath indicators).
    pub token: Token,
    /// Correction and σ, for tokens the network saw.
    pub prediction: Option<Prediction>,
}

/// One evaluated epoch.
#[derive(Debug, Clone, PartialEq)]
pub struct DleEpoch {
    /// Rover time tag.
    pub tag: GpsTime,
    /// Error of the reference fit, when it has a fix and truth exists.
    pub reference_fit: Option<PositionError>,
    /// Error of DLE-PVT.
    pub dle: Option<PositionError>,
    /// The initial fix, the reference fit, DLE-PVT and the ground truth, where each exists.
    pub fixes: EpochFixes,
    /// Per measurement of the initial fix.
    pub tokens: Vec<TokenOutput>,
}

/// The fixes of one evaluated epoch (trajectories, solution files).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EpochFixes {
    /// The initial WLS fix the tokens and both fits start from.
    pub initial: Option<Solution>,
    /// The reference fit.
    pub reference_fit: Option<Solution>,
    /// DLE-PVT.
    pub dle: Option<Solution>,
    /// Ground truth (ECEF, m) at the epoch.
    pub truth: Option<Vec3>,
}

/// A scenario's evaluation.
#[derive(Debug, Clone)]
pub struct ScenarioEval {
    /// Scenario name.
    pub name: String,
    /// Category.
    pub category: Category,
    /// SD or UD.
    pub mode: Mode,
    /// Epochs of the split (with or without a fix).
    pub epochs: Vec<DleEpoch>,
}

/// Runs a fresh `engine` over the epochs of `scenario` that `split` puts in `which`
/// (`opts`: UD forcing and base epoch matching).
pub fn run_dle<N: Network>(
    scenario: &Scenario,
    split: &Split,
    which: SplitName,
    mut engine: Engine<'_, N>,
    opts: &InitialFixOptions,
    progress: &mut dyn FnMut(),
) -> ScenarioEval {
    let streams = ReceiverStreams::new(scenario, opts);
    let name = &scenario.manifest.name;
    let start = scenario.rover.epochs.first().map_or(GpsTime::new(0, 0.0), |e| e.time);
    let mut eval = ScenarioEval { name: name.clone(), category: scenario.manifest.category, mode: streams.mode(), epochs: Vec::new() };
    let nav = &scenario.nav.ephemerides;
    let (mut base_window, klobuchar) = (streams.base, streams.klobuchar);
    for raw in &scenario.rover.epochs {
        progress();
        let mut epoch = raw.clone();
        // An inconsistent epoch fails its step.
        let _ = engine.repair(&mut epoch);
        // Base epochs in memory cannot fail to read.
        let base = base_window.as_mut().and_then(|b| b.candidates(epoch.time).ok());
        if split.of(name, epoch.time.diff(start)) != Some(which) {
            engine.skip(&epoch, base.as_ref(), nav, &klobuchar);
            continue;
        }
        let mut out = DleEpoch { tag: epoch.time, reference_fit: None, dle: None, fixes: EpochFixes::default(), tokens: Vec::new() };
        if let Ok(r) = engine.step(&epoch, base.as_ref(), nav, &klobuchar) {
            let t = r.initial.time;
            out.fixes = EpochFixes {
                initial: Some(r.initial.pvt.solution()),
                reference_fit: r.reference_fit.as_ref().and_then(|b| b.as_ref().ok()).copied(),
                dle: r.dle.as_ref().ok().copied(),
                truth: scenario.truth.as_ref().and_then(|truth| truth.at(t)),
            };
            let error = |fix: Option<Solution>| Some(error_against(&fix?.pos, &out.fixes.truth?));
            (out.reference_fit, out.dle) = (error(out.fixes.reference_fit), error(out.fixes.dle));
            out.tokens = r.tokens.iter().zip(&r.predictions).map(|(t, p)| TokenOutput { token: *t, prediction: *p }).collect();
        }
        eval.epochs.push(out);
    }
    eval
}
