//! The one epoch driver: what every path does to a rover epoch before the network — the
//! co-processor's stream engine, the host's initial-fix runs, its DLE runs and `prepare`
//! alike — so that training data, evaluation and firmware see the same epochs, fixes and
//! tokens by construction.
//!
//! Per rover epoch, in arrival order:
//! 1. [`EpochDriver::repair`]: the receiver's millisecond clock jumps are removed, before
//!    anything reads the epoch's time;
//! 2. [`EpochDriver::step_into`]: in SD mode the complete base epoch nearest in time within
//!    [`MAX_BASE_AGE_S`] ([`BaseCandidates::nearest`]), then the initial WLS fix seeded with
//!    the previous epoch's fix, then its tokens.
//!
//! Reset policy: an epoch without a fix (no base epoch close enough, or the fit failed)
//! clears the solver seed and the tokenizer's memory of the previous epoch, so the next
//! epoch's range-rate consistency is missing and its solver starts cold. Nothing else resets
//! the driver within a run.

use crate::fix::initial::{solve_epoch_into, Base, InitialFix, InitialFixError};
use crate::fix::solver::SolverConfig;
use crate::gnss::atmosphere::Klobuchar;
use crate::gnss::clock_jump::{ClockJumpRepair, InconsistentEpoch};
use crate::gnss::ephemeris::{Ephemeris, GlonassSteps};
use crate::gnss::observables::ObsEpoch;
use crate::gnss::time::GpsTime;
use crate::learned::tokens::{Cn0Template, RuleCounts, Token, Tokenizer};
use crate::{Vec3, MAX_SATS};

/// Largest rover−base epoch time difference (s) for single differencing.
pub const MAX_BASE_AGE_S: f64 = 1.5;

/// Why a rover epoch has no initial fix.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EpochFailure {
    /// Its pseudoranges jumped beyond any receiver clock jump since the previous epoch
    /// ([`crate::gnss::clock_jump::InconsistentEpoch`]): damaged data.
    InconsistentClock,
    /// Single-differenced receiver without a base epoch within [`MAX_BASE_AGE_S`].
    NoBase,
    /// The initial WLS failed.
    Initial(InitialFixError),
}

/// What a single-differenced rover epoch may difference against: the station's surveyed
/// position and the complete base epochs on either side of the rover epoch in time (the
/// stream's previous and latest, the host's neighbours in the time-sorted base file), either
/// possibly absent.
#[derive(Clone, Copy, Debug)]
pub struct BaseCandidates<'a> {
    /// Surveyed ECEF position of the base station (m).
    pub position: Vec3,
    /// The base epoch before and the one at or after the rover epoch.
    pub epochs: [Option<&'a ObsEpoch>; 2],
}

impl<'a> BaseCandidates<'a> {
    /// The candidate nearest `t` within [`MAX_BASE_AGE_S`], the earlier one on a tie.
    pub fn nearest(&self, t: GpsTime) -> Option<Base<'a>> {
        self.epochs
            .into_iter()
            .flatten()
            .min_by(|a, b| libm::fabs(a.time.diff(t)).total_cmp(&libm::fabs(b.time.diff(t))))
            .filter(|e| libm::fabs(e.time.diff(t)) <= MAX_BASE_AGE_S)
            .map(|epoch| Base { epoch, position: self.position })
    }
}

/// The state one receiver's run carries from epoch to epoch ahead of the network: clock-jump
/// repair, solver seed, the GLONASS orbits' last whole integration steps (which change no
/// result, only how many steps an epoch takes) and tokenizer, with the initial fit's settings
/// and the UD C/N0 template.
#[derive(Clone, Debug)]
pub struct EpochDriver {
    solver: SolverConfig,
    template: Cn0Template,
    clock: ClockJumpRepair,
    /// The latest repaired epoch was inconsistent: its step fails.
    inconsistent: bool,
    seed: Option<Vec3>,
    orbits: GlonassSteps,
    tokenizer: Tokenizer,
}

impl EpochDriver {
    /// A driver that has seen no epoch (`const`, for a firmware `static`).
    pub const fn new(solver: SolverConfig, template: Cn0Template) -> Self {
        EpochDriver {
            solver,
            template,
            clock: ClockJumpRepair::new(),
            inconsistent: false,
            seed: None,
            orbits: GlonassSteps::new(),
            tokenizer: Tokenizer::new(),
        }
    }

    /// Starts over in place with `solver` and `template`: no epoch seen, counts zero.
    pub fn restart(&mut self, solver: SolverConfig, template: Cn0Template) {
        (self.solver, self.template, self.seed, self.inconsistent) = (solver, template, None, false);
        self.clock = ClockJumpRepair::new();
        self.orbits = GlonassSteps::new();
        self.tokenizer = Tokenizer::new();
    }

    /// Removes the receiver's clock jumps from `rover` in place (call it for every rover
    /// epoch, in arrival order, before its time is used); returns the jump found here (m). An
    /// inconsistent epoch is left as it is, and its step fails.
    pub fn repair(&mut self, rover: &mut ObsEpoch) -> Result<Option<f64>, InconsistentEpoch> {
        let repaired = self.clock.repair(rover);
        self.inconsistent = repaired.is_err();
        repaired
    }

    /// Clock jumps repaired so far.
    pub fn clock_jumps(&self) -> u32 {
        self.clock.jumps()
    }

    /// Tokens produced so far, by inclusion rule.
    pub fn rule_counts(&self) -> &RuleCounts {
        self.tokenizer.counts()
    }

    /// The initial fix of the repaired epoch `rover` into `fix` and its tokens into `tokens`
    /// (cleared first), SD when `base` is given. On failure `tokens` is empty, `fix` holds no
    /// meaningful solution and the seed and the tokenizer's memory are cleared (module
    /// documentation).
    pub fn step_into(
        &mut self,
        rover: &ObsEpoch,
        base: Option<&BaseCandidates<'_>>,
        ephemerides: &[Ephemeris],
        klobuchar: &Klobuchar,
        fix: &mut InitialFix,
        tokens: &mut heapless::Vec<Token, MAX_SATS>,
    ) -> Result<(), EpochFailure> {
        tokens.clear();
        let result = if self.inconsistent {
            Err(EpochFailure::InconsistentClock)
        } else {
            match base.map(|c| c.nearest(rover.time)) {
                Some(None) => Err(EpochFailure::NoBase),
                chosen => solve_epoch_into(rover, chosen.flatten().as_ref(), ephemerides, klobuchar, &self.solver, self.seed, &mut self.orbits, fix)
                    .map_err(EpochFailure::Initial),
            }
        };
        match result {
            Ok(()) => {
                self.seed = Some(fix.pvt.pos);
                self.tokenizer.tokens_into(fix, &self.template, tokens);
            }
            Err(_) => {
                self.seed = None;
                self.tokenizer.reset();
            }
        }
        result
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn epoch_at(tow: f64) -> ObsEpoch {
        ObsEpoch::new(GpsTime::new(2114, tow))
    }

    #[test]
    fn the_nearest_base_epoch_within_the_age_limit_is_chosen() {
        let (before, after) = (epoch_at(100.0), epoch_at(101.0));
        let c = BaseCandidates { position: Vec3::zeros(), epochs: [Some(&before), Some(&after)] };
        let pick = |tow: f64| c.nearest(GpsTime::new(2114, tow)).map(|b| b.epoch.time.tow());
        assert_eq!(pick(100.2), Some(100.0));
        assert_eq!(pick(100.7), Some(101.0));
        // A tie goes to the earlier epoch.
        assert_eq!(pick(100.5), Some(100.0));
        assert_eq!(pick(102.5), Some(101.0));
        assert_eq!(pick(102.6), None);
        assert_eq!(pick(98.4), None);
        let only_later = BaseCandidates { epochs: [None, Some(&after)], ..c };
        assert_eq!(only_later.nearest(GpsTime::new(2114, 99.6)).map(|b| b.epoch.time.tow()), Some(101.0));
    }

    #[test]
    fn an_epoch_without_a_fix_clears_the_solver_seed() {
        let mut d = EpochDriver::new(SolverConfig::default(), Cn0Template { cn0: [40.0; crate::learned::tokens::TEMPLATE_BINS] });
        let (mut fix, mut tokens) = (InitialFix::EMPTY, heapless::Vec::new());
        d.seed = Some(Vec3::new(1.0, 2.0, 3.0));
        // SD with no base epoch near: no fix, the seed is gone.
        let far = epoch_at(50.0);
        let c = BaseCandidates { position: Vec3::zeros(), epochs: [Some(&far), None] };
        assert_eq!(d.step_into(&epoch_at(100.0), Some(&c), &[], &Klobuchar::DEFAULT, &mut fix, &mut tokens), Err(EpochFailure::NoBase));
        assert_eq!(d.seed, None);
        // UD without ephemerides: the fit fails.
        d.seed = Some(Vec3::new(1.0, 2.0, 3.0));
        assert!(matches!(d.step_into(&epoch_at(101.0), None, &[], &Klobuchar::DEFAULT, &mut fix, &mut tokens), Err(EpochFailure::Initial(_))));
        assert!(tokens.is_empty());
        assert_eq!(d.seed, None);
    }
}
