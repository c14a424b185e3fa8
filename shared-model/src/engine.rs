//! The DLE-PVT engine, fed epoch by epoch: initial WLS ([`crate::baseline`]) → tokens →
//! window → network → MAPA.
//!
//! MAPA (the paper's section 6): each code observable whose token went through the network
//! gets its correction subtracted and the predicted σ as its noise; every other observable
//! stays in the fit with σ = [`EXCLUDED_SIGMA_M`]. The fit is single-epoch
//! Levenberg-Marquardt from the initial WLS position, Huber-robust like the initial WLS
//! (plain as in the paper when configured). The same fit without the network's
//! outputs (network tokens with the C/N0-elevation model, the others at 500 m) is the
//! *reference baseline* the evaluation compares against, as in the paper.

use crate::atmosphere::Klobuchar;
use crate::baseline::{solve_epoch, Base, BaselineError, BaselineFix, Mode};
use crate::ephemeris::Ephemeris;
use crate::inference::blob::{Blob, BlobError};
use crate::inference::integer::{self, IntScratch};
use crate::inference::reference::{self, Scratch};
use crate::inference::{HeadOutputs, Prediction, OUTPUTS};
use crate::observables::{Measurement, ObsEpoch};
use crate::solver::{solve, Atmosphere, Pvt, SolveError, SolverConfig};
use crate::tokens::{Token, Tokenizer, EXCLUDED_SIGMA_M};
use crate::window::{Window, WINDOW};
use crate::MAX_SATS;

/// A forward pass with its working memory.
pub trait Network {
    /// Head outputs of positions `first..` of one window (those of the newest epoch).
    fn forward(&mut self, blob: &Blob<'_>, window: &crate::window::WindowTensors, first: usize, out: &mut HeadOutputs) -> Result<(), BlobError>;
}

/// The f32 reference network.
#[derive(Clone, Debug, Default)]
pub struct F32Network(pub Scratch);

impl F32Network {
    /// With zeroed scratch (`const`: firmware can place it in a `static`).
    pub const fn new() -> Self {
        F32Network(Scratch::new())
    }
}

impl Network for F32Network {
    fn forward(&mut self, blob: &Blob<'_>, window: &crate::window::WindowTensors, first: usize, out: &mut HeadOutputs) -> Result<(), BlobError> {
        reference::forward_from(blob, window, first, &mut self.0, out)
    }
}

/// The integer network (what the MCU runs).
#[derive(Clone, Debug, Default)]
pub struct IntegerNetwork(pub IntScratch);

impl IntegerNetwork {
    /// With zeroed scratch (`const`: firmware can place it in a `static`).
    pub const fn new() -> Self {
        IntegerNetwork(IntScratch::new())
    }
}

impl Network for IntegerNetwork {
    fn forward(&mut self, blob: &Blob<'_>, window: &crate::window::WindowTensors, first: usize, out: &mut HeadOutputs) -> Result<(), BlobError> {
        integer::forward_from(blob, window, first, &mut self.0, out)
    }
}

/// Solver settings of the two fits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EngineConfig {
    /// The initial WLS whose residuals become the tokens.
    pub initial: SolverConfig,
    /// MAPA and the reference baseline.
    pub mapa: SolverConfig,
    /// Also fit the reference baseline (for evaluation; the co-processor does not need it).
    pub reference_baseline: bool,
}

impl Default for EngineConfig {
    fn default() -> Self {
        // MAPA's Huber threshold is the initial WLS's: on the validation split it gave a lower
        // score than the paper's plain fit in every category (docs/RESULTS.md).
        EngineConfig { initial: SolverConfig::default(), mapa: SolverConfig { levenberg_marquardt: true, ..SolverConfig::default() }, reference_baseline: true }
    }
}

impl EngineConfig {
    /// What the co-processor runs: the default without the reference baseline fit.
    pub fn device() -> Self {
        EngineConfig { reference_baseline: false, ..EngineConfig::default() }
    }
}

/// What one epoch gives.
#[derive(Clone, Debug)]
pub struct EpochResult {
    /// The initial WLS fix.
    pub initial: BaselineFix,
    /// One token per measurement of `initial`.
    pub tokens: heapless::Vec<Token, MAX_SATS>,
    /// The network's output per measurement; `None` for tokens it did not see.
    pub predictions: heapless::Vec<Option<Prediction>, MAX_SATS>,
    /// The reference baseline: MAPA's fit without the network's outputs (`None` when the
    /// configuration leaves it out).
    pub baseline: Option<Result<Pvt, SolveError>>,
    /// DLE-PVT: MAPA with corrections and predicted σ.
    pub dle: Result<Pvt, SolveError>,
}

/// Why an epoch gave nothing.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EngineError {
    /// The initial WLS failed.
    Initial(BaselineError),
    /// The weights blob could not be read (cannot happen with a blob that passed
    /// [`Blob::parse`]).
    Blob(BlobError),
    /// Single-differenced receiver without a base epoch close enough in time.
    NoBase,
}

/// The engine's large working memory (network scratch, head outputs, the last result;
/// 61 KiB with the integer network), kept outside the engine so that firmware can place it
/// in a `static` built at compile time.
#[derive(Debug)]
pub struct Workspace<N> {
    network: N,
    head: HeadOutputs,
    result: Option<EpochResult>,
}

impl<N> Workspace<N> {
    /// A workspace for `network`.
    pub const fn new(network: N) -> Self {
        Workspace { network, head: [[0.0; OUTPUTS]; WINDOW], result: None }
    }
}

/// Where an epoch's time goes (profiling with [`Engine::set_clock`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// Stream decoding and output formatting (charged by the caller, see [`Engine::charge`]).
    Io = 0,
    /// Measurements and the initial WLS.
    Baseline = 1,
    /// Tokens, window and its tensors.
    Tokens = 2,
    /// The network.
    Model = 3,
    /// The reference baseline fit and MAPA.
    Mapa = 4,
}

/// Number of [`Stage`]s.
pub const STAGES: usize = 5;

/// The engine: tokenizer and window state across epochs, the network and its blob.
pub struct Engine<'a, N: Network> {
    blob: Blob<'a>,
    work: &'a mut Workspace<N>,
    config: EngineConfig,
    tokenizer: Tokenizer,
    window: Window,
    previous: Option<crate::Vec3>,
    clock: Option<fn() -> u64>,
    last_mark: u64,
    ticks: [u64; STAGES],
}

impl<'a, N: Network> Engine<'a, N> {
    /// A fresh engine (empty window) working in `work`.
    pub fn new(blob: Blob<'a>, work: &'a mut Workspace<N>, config: EngineConfig) -> Self {
        Engine { blob, work, config, tokenizer: Tokenizer::new(), window: Window::new(), previous: None, clock: None, last_mark: 0, ticks: [0; STAGES] }
    }

    /// Profiles every step with `clock` (a monotonic counter, e.g. the MCU's SysTick).
    pub fn set_clock(&mut self, clock: fn() -> u64) {
        self.last_mark = clock();
        self.clock = Some(clock);
    }

    /// Charges the clock ticks since the previous mark to `stage` (no-op without a clock).
    pub fn charge(&mut self, stage: Stage) {
        if let Some(clock) = self.clock {
            let now = clock();
            if let Some(t) = self.ticks.get_mut(stage as usize) {
                *t += now.wrapping_sub(self.last_mark);
            }
            self.last_mark = now;
        }
    }

    /// Clock ticks per [`Stage`] so far.
    pub fn stage_ticks(&self) -> [u64; STAGES] {
        self.ticks
    }

    /// Forgets every earlier epoch (window, tokenizer, solver seed).
    pub fn reset(&mut self) {
        self.tokenizer.reset();
        self.window = Window::new();
        self.previous = None;
    }

    /// Tokens produced so far, by inclusion rule.
    pub fn rule_counts(&self) -> &crate::tokens::RuleCounts {
        self.tokenizer.counts()
    }

    /// Runs one rover epoch (SD against `base` when given, UD otherwise); the result stays
    /// borrowed from the engine until the next step.
    // Kept out of line: callers' stack frames stay small on the MCU.
    #[inline(never)]
    pub fn step(&mut self, rover: &ObsEpoch, base: Option<&Base<'_>>, ephemerides: &[Ephemeris], klobuchar: &Klobuchar) -> Result<&EpochResult, EngineError> {
        self.work.result = None;
        let initial = match solve_epoch(rover, base, ephemerides, klobuchar, &self.config.initial, self.previous) {
            Ok(f) => f,
            Err(e) => {
                self.previous = None;
                return Err(EngineError::Initial(e));
            }
        };
        self.previous = Some(initial.pvt.pos);
        self.charge(Stage::Baseline);
        let tokens = self.tokenizer.tokens(&initial, &self.blob.cn0_template());
        let taken = tokens.iter().filter(|t| self.window.push(**t)).count();
        let mut predictions: heapless::Vec<Option<Prediction>, MAX_SATS> = heapless::Vec::new();
        if taken > 0 {
            let tensors = self.window.tensors(&self.blob.feature_stats());
            self.charge(Stage::Tokens);
            let newest = self.window.len() - taken;
            self.work.network.forward(&self.blob, &tensors, newest, &mut self.work.head).map_err(EngineError::Blob)?;
            self.charge(Stage::Model);
        }
        // The epoch's network tokens are the last `taken` positions of the window, in order.
        let mut position = self.window.len() - taken;
        let correction = self.blob.correction();
        for t in &tokens {
            let p = t.exclusion.included().then(|| {
                let out = self.work.head.get(position).copied().unwrap_or([0.0; OUTPUTS]);
                position += 1;
                Prediction::from_head(out, &correction)
            });
            // One per measurement (≤ MAX_SATS): cannot fail.
            let _ = predictions.push(p);
        }
        let atmosphere = Atmosphere { klobuchar: *klobuchar, tow: rover.time.tow() };
        let atmosphere = (initial.epoch.mode == Mode::Undifferenced).then_some(&atmosphere);
        let start = Some(initial.pvt.pos);
        let fit = |use_network: bool| {
            let mut meas: heapless::Vec<Measurement, MAX_SATS> = initial.epoch.measurements.clone();
            for (m, p) in meas.iter_mut().zip(&predictions) {
                match p {
                    Some(p) if use_network => {
                        m.code -= f64::from(p.correction_m);
                        m.code_sigma = Some(f64::from(p.sigma_m));
                    }
                    Some(_) => m.code_sigma = None,
                    None => m.code_sigma = Some(EXCLUDED_SIGMA_M),
                }
            }
            solve(&meas, atmosphere, &self.config.mapa, start)
        };
        let baseline = self.config.reference_baseline.then(|| fit(false));
        let dle = fit(true);
        self.charge(Stage::Mapa);
        Ok(self.work.result.insert(EpochResult { initial, tokens, predictions, baseline, dle }))
    }
}
