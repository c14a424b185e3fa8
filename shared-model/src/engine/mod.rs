//! The DLE-PVT engine, fed epoch by epoch: the epoch driver ([`crate::engine::driver`]: clock-jump
//! repair, base epoch, initial WLS, tokens) → window → network → MAPA.
//!
//! MAPA (the paper's section 6): each code observable whose token went through the network
//! gets its correction subtracted and the predicted σ as its noise; every other observable
//! stays in the fit with σ = [`EXCLUDED_SIGMA_M`]. The fit is single-epoch
//! Levenberg-Marquardt from the initial WLS position, Huber-robust like the initial WLS
//! (plain as in the paper when configured). The same fit without the network's
//! outputs (network tokens with the C/N0-elevation model, the others at 500 m) is the
//! *reference fit* the evaluation compares against, as in the paper.

pub mod base_epochs;
pub mod driver;
pub mod frames;
pub mod stream;

use crate::engine::driver::{BaseCandidates, EpochDriver, EpochFailure};
use crate::fix::initial::{InitialFix, InitialFixError, Mode};
use crate::fix::solver::{refit_into, Atmosphere, Pvt, Solution, SolveError, SolverConfig};
use crate::gnss::atmosphere::Klobuchar;
use crate::gnss::clock_jump::InconsistentEpoch;
use crate::gnss::ephemeris::Ephemeris;
use crate::gnss::observables::{Measurement, ObsEpoch};
use crate::learned::inference::blob::{Blob, BlobError};
use crate::learned::inference::integer::{self, IntScratch, LayerProbe, LAYERS};
use crate::learned::inference::kernels::{IntKernels, ReferenceKernels};
use crate::learned::inference::reference::{self, Scratch};
use crate::learned::inference::{HeadOutputs, Prediction, OUTPUTS};
use crate::learned::tokens::{Cn0Template, Token, EXCLUDED_SIGMA_M, TEMPLATE_BINS};
use crate::learned::window::{Window, WindowTensors, WINDOW};
use crate::MAX_SATS;
use core::marker::PhantomData;

/// A forward pass with its working memory.
pub trait Network {
    /// Head outputs of positions `first..` of one window (those of the newest epoch),
    /// telling `probe` each layer's end where the network counts layers (the integer one,
    /// [`integer::LAYERS`]; the f32 one does not).
    fn forward(&mut self, blob: &Blob<'_>, window: &WindowTensors, first: usize, out: &mut HeadOutputs, probe: &mut dyn LayerProbe) -> Result<(), BlobError>;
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
    fn forward(&mut self, blob: &Blob<'_>, window: &WindowTensors, first: usize, out: &mut HeadOutputs, _probe: &mut dyn LayerProbe) -> Result<(), BlobError> {
        reference::forward_from(blob, window, first, &mut self.0, out)
    }
}

/// The integer network (what the MCU runs) on the integer kernels `K`.
#[derive(Clone, Debug, Default)]
pub struct IntegerNetwork<K = ReferenceKernels>(pub IntScratch, PhantomData<K>);

impl IntegerNetwork {
    /// With zeroed scratch and the reference kernel (`const`: firmware can place it in a
    /// `static`).
    pub const fn new() -> Self {
        Self::with_kernel()
    }
}

impl<K> IntegerNetwork<K> {
    /// With zeroed scratch and kernel `K` (`const`).
    pub const fn with_kernel() -> Self {
        IntegerNetwork(IntScratch::new(), PhantomData)
    }
}

impl<K: IntKernels> Network for IntegerNetwork<K> {
    fn forward(&mut self, blob: &Blob<'_>, window: &WindowTensors, first: usize, out: &mut HeadOutputs, probe: &mut dyn LayerProbe) -> Result<(), BlobError> {
        integer::forward_probed::<K, dyn LayerProbe>(blob, window, first, &mut self.0, out, probe)
    }
}

/// Solver settings of the two fits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EngineConfig {
    /// The initial WLS whose residuals become the tokens.
    pub initial: SolverConfig,
    /// MAPA and the reference fit.
    pub mapa: SolverConfig,
    /// Also fit the reference fit (for evaluation; the co-processor does not need it).
    pub reference_fit: bool,
}

impl Default for EngineConfig {
    fn default() -> Self {
        // MAPA's Huber threshold is the initial WLS's: on the validation split it gave a lower
        // score than the paper's plain fit in every category (docs/RESULTS.md).
        EngineConfig { initial: SolverConfig::default(), mapa: SolverConfig { levenberg_marquardt: true, ..SolverConfig::default() }, reference_fit: true }
    }
}

impl EngineConfig {
    /// What the co-processor runs: the default without the reference fit.
    pub fn device() -> Self {
        EngineConfig { reference_fit: false, ..EngineConfig::default() }
    }
}

/// What one epoch gives.
#[derive(Clone, Debug)]
pub struct EpochResult {
    /// The initial WLS fix.
    pub initial: InitialFix,
    /// One token per measurement of `initial`.
    pub tokens: heapless::Vec<Token, MAX_SATS>,
    /// The network's output per measurement; `None` for tokens it did not see.
    pub predictions: heapless::Vec<Option<Prediction>, MAX_SATS>,
    /// The reference fit: MAPA's fit without the network's outputs (`None` when the
    /// configuration leaves it out).
    pub reference_fit: Option<Result<Solution, SolveError>>,
    /// DLE-PVT: MAPA with corrections and predicted σ.
    pub dle: Result<Solution, SolveError>,
}

/// Why an epoch gave nothing.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EngineError {
    /// The initial WLS failed.
    Initial(InitialFixError),
    /// The weights blob could not be read (cannot happen with a blob that passed
    /// [`Blob::parse`]).
    Blob(BlobError),
    /// Single-differenced receiver without a base epoch close enough in time.
    NoBase,
    /// The epoch's pseudoranges jumped beyond any receiver clock jump (damaged data).
    InconsistentClock,
}

impl From<EpochFailure> for EngineError {
    fn from(f: EpochFailure) -> Self {
        match f {
            EpochFailure::NoBase => EngineError::NoBase,
            EpochFailure::InconsistentClock => EngineError::InconsistentClock,
            EpochFailure::Initial(e) => EngineError::Initial(e),
        }
    }
}

impl EpochResult {
    /// Nothing yet (`const`, for a firmware `static`).
    const EMPTY: EpochResult = EpochResult {
        initial: InitialFix::EMPTY,
        tokens: heapless::Vec::new(),
        predictions: heapless::Vec::new(),
        reference_fit: None,
        dle: Err(SolveError::NoConvergence),
    };
}

/// Everything large the engine keeps and works in: the epoch driver and window state, the network
/// and its tensors, and the last result (about 75 KiB with the integer
/// network). Kept outside the engine so that firmware can place it in a
/// `static` built at compile time; every epoch is computed in place, so the stack holds
/// no copy of it.
#[derive(Debug)]
pub struct Workspace<N> {
    network: N,
    head: HeadOutputs,
    driver: EpochDriver,
    window: Window,
    tensors: WindowTensors,
    /// The MAPA fits' full output (per-measurement details included).
    mapa: Pvt,
    result: EpochResult,
}

impl<N> Workspace<N> {
    /// A workspace for `network`.
    pub const fn new(network: N) -> Self {
        Workspace {
            network,
            head: [[0.0; OUTPUTS]; WINDOW],
            // Configured by `Engine::new` with the engine's settings and the blob's template.
            driver: EpochDriver::new(SolverConfig::DEFAULT, Cn0Template { cn0: [0.0; TEMPLATE_BINS] }),
            window: Window::new(),
            tensors: WindowTensors::new(),
            mapa: Pvt::EMPTY,
            result: EpochResult::EMPTY,
        }
    }
}

/// Clock ticks charged to each [`Stage`], and the model stage's to each layer of the integer
/// network ([`LAYERS`]).
struct Profile {
    clock: Option<fn() -> u64>,
    last_mark: u64,
    ticks: [u64; STAGES],
    layer_ticks: [u64; LAYERS],
}

impl Profile {
    /// The ticks since the last mark, and a new mark (0 without a clock).
    fn lap(&mut self) -> u64 {
        let Some(clock) = self.clock else { return 0 };
        let now = clock();
        let lap = now.wrapping_sub(self.last_mark);
        self.last_mark = now;
        lap
    }

    fn charge(&mut self, stage: Stage) {
        let lap = self.lap();
        if let Some(t) = self.ticks.get_mut(stage as usize) {
            *t += lap;
        }
    }
}

/// Each layer is charged as it finishes, to itself and to the model stage (the lap restarts
/// the stage's mark, so the stage's total stays the forward pass's time).
impl LayerProbe for Profile {
    fn layer_done(&mut self, layer: usize) {
        let lap = self.lap();
        if let Some(t) = self.layer_ticks.get_mut(layer) {
            *t += lap;
        }
        if let Some(t) = self.ticks.get_mut(Stage::Model as usize) {
            *t += lap;
        }
    }
}

/// Where an epoch's time goes (profiling with [`Engine::set_clock`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// Stream decoding and output formatting (charged by the caller, see [`Engine::charge`]).
    Io = 0,
    /// Measurements, the initial WLS and its tokens (the epoch driver).
    InitialFix = 1,
    /// The window and its tensors.
    Tokens = 2,
    /// The network.
    Model = 3,
    /// The reference fit and MAPA.
    Mapa = 4,
}

/// Number of [`Stage`]s.
pub const STAGES: usize = 5;

/// The engine: its blob and configuration; the state across epochs lives in its
/// [`Workspace`].
pub struct Engine<'a, N: Network> {
    blob: Blob<'a>,
    work: &'a mut Workspace<N>,
    config: EngineConfig,
    profile: Profile,
}

impl<'a, N: Network> Engine<'a, N> {
    /// A fresh engine (no epoch seen, empty window, rule counts zero) working in `work`.
    pub fn new(blob: Blob<'a>, work: &'a mut Workspace<N>, config: EngineConfig) -> Self {
        let mut engine = Engine { blob, work, config, profile: Profile { clock: None, last_mark: 0, ticks: [0; STAGES], layer_ticks: [0; LAYERS] } };
        engine.reset();
        engine
    }

    /// Profiles every step with `clock` (a monotonic counter, e.g. the MCU's SysTick).
    pub fn set_clock(&mut self, clock: fn() -> u64) {
        self.profile.last_mark = clock();
        self.profile.clock = Some(clock);
    }

    /// Charges the clock ticks since the previous mark to `stage` (no-op without a clock).
    pub fn charge(&mut self, stage: Stage) {
        self.profile.charge(stage);
    }

    /// Clock ticks per [`Stage`] so far.
    pub fn stage_ticks(&self) -> [u64; STAGES] {
        self.profile.ticks
    }

    /// Clock ticks per layer of the integer network so far ([`LAYERS`]; zero for the f32
    /// one): the model stage's ticks without those between the last layer and the stage's
    /// end.
    pub fn layer_ticks(&self) -> [u64; LAYERS] {
        self.profile.layer_ticks
    }

    /// A fresh run: forgets every earlier epoch (clock repair, solver seed, tokenizer and its
    /// counts, window).
    pub fn reset(&mut self) {
        self.work.driver.restart(self.config.initial, self.blob.cn0_template());
        self.work.window = Window::new();
    }

    /// Tokens produced so far, by inclusion rule.
    pub fn rule_counts(&self) -> &crate::learned::tokens::RuleCounts {
        self.work.driver.rule_counts()
    }

    /// Removes the rover's clock jumps from `rover` in place ([`EpochDriver::repair`]): call
    /// it for every rover epoch, in arrival order, before [`Engine::step`] or
    /// [`Engine::skip`] and before anything else reads the epoch's time.
    pub fn repair(&mut self, rover: &mut ObsEpoch) -> Result<Option<f64>, InconsistentEpoch> {
        self.work.driver.repair(rover)
    }

    /// Rover clock jumps repaired so far.
    pub fn clock_jumps(&self) -> u32 {
        self.work.driver.clock_jumps()
    }

    /// Advances over a repaired rover epoch that is not evaluated (outside the split being
    /// run): the epoch driver sees it as every other path does, and the window's history
    /// ends, as training windows end at a block boundary.
    pub fn skip(&mut self, rover: &ObsEpoch, base: Option<&BaseCandidates<'_>>, ephemerides: &[Ephemeris], klobuchar: &Klobuchar) {
        let Workspace { driver, window, result, .. } = &mut *self.work;
        // The outcome is not evaluated; a failure has already cleared what it must.
        let _ = driver.step_into(rover, base, ephemerides, klobuchar, &mut result.initial, &mut result.tokens);
        *window = Window::new();
    }

    /// Runs one repaired rover epoch (SD against the nearest of `base`'s epochs when given,
    /// UD otherwise); the result stays borrowed from the engine until the next step.
    /// Computed in place in the workspace.
    // Kept out of line: callers' stack frames stay small on the MCU.
    #[inline(never)]
    pub fn step(
        &mut self,
        rover: &ObsEpoch,
        base: Option<&BaseCandidates<'_>>,
        ephemerides: &[Ephemeris],
        klobuchar: &Klobuchar,
    ) -> Result<&EpochResult, EngineError> {
        let Workspace { network, head, driver, window, tensors, mapa: fit_output, result } = &mut *self.work;
        driver.step_into(rover, base, ephemerides, klobuchar, &mut result.initial, &mut result.tokens)?;
        let initial = &result.initial;
        self.profile.charge(Stage::InitialFix);
        let taken = result.tokens.iter().filter(|t| window.push(**t)).count();
        if taken > 0 {
            window.tensors_into(&self.blob.feature_stats(), tensors);
            self.profile.charge(Stage::Tokens);
            let newest = window.len() - taken;
            network.forward(&self.blob, tensors, newest, head, &mut self.profile).map_err(EngineError::Blob)?;
            self.profile.charge(Stage::Model);
        }
        // The epoch's network tokens are the last `taken` positions of the window, in order.
        let mut position = window.len() - taken;
        let correction = self.blob.correction();
        result.predictions.clear();
        for t in &result.tokens {
            let p = t.exclusion.included().then(|| {
                let out = head.get(position).copied().unwrap_or([0.0; OUTPUTS]);
                position += 1;
                Prediction::from_head(out, &correction)
            });
            // One per measurement (≤ MAX_SATS): cannot fail.
            let _ = result.predictions.push(p);
        }
        let atmosphere = Atmosphere { klobuchar: *klobuchar, tow: rover.time.tow() };
        let atmosphere = (initial.epoch.mode == Mode::Undifferenced).then_some(&atmosphere);
        let mapa = &self.config.mapa;
        // MAPA works on the initial measurements in place (no copy of them on the MCU's
        // stack) and restores their codes afterwards, bit for bit (their σ is the modelled one,
        // `None`, as the observables give it).
        let mut codes = [0.0; MAX_SATS];
        for (c, m) in codes.iter_mut().zip(&initial.epoch.measurements) {
            *c = m.code;
        }
        // With the network's corrections and σ, or (reference fit) without them; tokens
        // the network did not see at EXCLUDED_SIGMA_M.
        let mut fit = |use_network: bool, meas: &mut heapless::Vec<Measurement, MAX_SATS>| {
            for ((m, p), code) in meas.iter_mut().zip(&result.predictions).zip(&codes) {
                m.code = *code;
                match p {
                    Some(p) if use_network => {
                        m.code = code - f64::from(p.correction_m);
                        m.code_sigma = Some(f64::from(p.sigma_m));
                    }
                    Some(_) => m.code_sigma = None,
                    None => m.code_sigma = Some(EXCLUDED_SIGMA_M),
                }
            }
            refit_into(meas, atmosphere, mapa, &result.initial.pvt, fit_output).map(|()| fit_output.solution())
        };
        let meas = &mut result.initial.epoch.measurements;
        result.reference_fit = if self.config.reference_fit { Some(fit(false, meas)) } else { None };
        result.dle = fit(true, meas);
        for (m, code) in meas.iter_mut().zip(codes) {
            (m.code, m.code_sigma) = (code, None);
        }
        self.profile.charge(Stage::Mapa);
        Ok(result)
    }
}
