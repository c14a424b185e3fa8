//! What the base stream delivered so far: its ephemerides and station position, and its
//! epochs in fixed slots, built in place as the MSM messages arrive (the one being built and
//! the two latest complete ones, the candidates of [`crate::engine::driver::BaseCandidates`]).
//! The base receiver's clock jumps are repaired as each epoch completes. Observations that do
//! not fit an epoch and ephemerides evicted from the full table are counted.

use crate::engine::driver::BaseCandidates;
use crate::gnss::clock_jump::ClockJumpRepair;
use crate::gnss::ephemeris::Ephemeris;
use crate::gnss::observables::ObsEpoch;
use crate::gnss::time::GpsTime;
use crate::wire::rtcm::{self, msm, MsmHeader};
use crate::Vec3;

/// Ephemerides held (one per satellite).
pub const MAX_EPHEMERIDES: usize = 64;
/// Base epochs held: the one being built and the two latest complete ones.
const BASE_SLOTS: usize = 3;

/// What the base stream delivered so far. Base epochs live in fixed slots and are built in
/// place (no epoch is copied on the MCU's stack).
#[derive(Debug)]
pub(super) struct BaseState {
    pub(super) ephemerides: heapless::Vec<Ephemeris, MAX_EPHEMERIDES>,
    pub(super) station: Option<Vec3>,
    pub(super) slots: [ObsEpoch; BASE_SLOTS],
    /// Slot indices: the epoch being built, the latest and the previous complete epoch.
    pub(super) building: Option<usize>,
    pub(super) latest: Option<usize>,
    pub(super) previous: Option<usize>,
    pub(super) ended: bool,
    pub(super) clock: ClockJumpRepair,
    /// Observations of completed base epochs that did not fit.
    pub(super) dropped_observations: u32,
    /// Ephemerides that gave way to newer ones of other satellites (table full).
    pub(super) evicted_ephemerides: u32,
    /// Base epochs refused for an inconsistent clock.
    pub(super) inconsistent_epochs: u32,
}

impl BaseState {
    /// Back to empty, in place.
    pub(super) fn reset(&mut self) {
        self.ephemerides.clear();
        (self.station, self.building, self.latest, self.previous, self.ended) = (None, None, None, None, false);
        (self.dropped_observations, self.evicted_ephemerides, self.inconsistent_epochs) = (0, 0, 0);
        self.clock = ClockJumpRepair::new();
    }

    pub(super) const fn new() -> Self {
        BaseState {
            ephemerides: heapless::Vec::new(),
            station: None,
            slots: [ObsEpoch::EMPTY, ObsEpoch::EMPTY, ObsEpoch::EMPTY],
            building: None,
            latest: None,
            previous: None,
            ended: false,
            clock: ClockJumpRepair::new(),
            dropped_observations: 0,
            evicted_ephemerides: 0,
            inconsistent_epochs: 0,
        }
    }

    pub(super) fn store_ephemeris(&mut self, e: Ephemeris) {
        if let Some(slot) = self.ephemerides.iter_mut().find(|x| x.sat() == e.sat()) {
            *slot = e;
        } else if self.ephemerides.push(e).is_err() {
            // Full: the oldest entry gives way (counted).
            if !self.ephemerides.is_empty() {
                self.ephemerides.remove(0);
                self.evicted_ephemerides = self.evicted_ephemerides.saturating_add(1);
            }
            let _ = self.ephemerides.push(e);
        }
    }

    /// The epoch being built becomes the latest complete one, unless its clock is
    /// inconsistent (damaged data): then its slot is free again and it is counted.
    pub(super) fn complete(&mut self) {
        let Some(b) = self.building.take() else { return };
        let Some(epoch) = self.slots.get_mut(b) else { return };
        self.dropped_observations = self.dropped_observations.saturating_add(u32::from(epoch.dropped));
        if self.clock.repair(epoch).is_err() {
            self.inconsistent_epochs = self.inconsistent_epochs.saturating_add(1);
            return;
        }
        self.previous = self.latest.replace(b);
    }

    /// Places the observations of the MSM in `frame` (its `header` decoded) in the epoch of
    /// its time; the epoch is complete when the message says it is the last one.
    // Kept out of line: callers' stack frames stay small on the MCU.
    #[inline(never)]
    pub(super) fn add_observations(&mut self, header: &MsmHeader, frame: &[u8]) -> Result<(), rtcm::RtcmError> {
        // A new epoch before the old one said "last message": the old one is complete.
        if self.building.and_then(|b| self.slots.get(b)).is_some_and(|e| e.time != header.time) {
            self.complete();
        }
        let b = match self.building {
            Some(b) => b,
            None => {
                let free = (0..BASE_SLOTS).find(|k| Some(*k) != self.latest && Some(*k) != self.previous).unwrap_or(0);
                if let Some(e) = self.slots.get_mut(free) {
                    e.restart(header.time);
                }
                self.building = Some(free);
                free
            }
        };
        let epoch = self.slots.get_mut(b).ok_or(rtcm::RtcmError::Malformed)?;
        msm::read_observations(frame, header, epoch)?;
        if !header.more {
            self.complete();
        }
        Ok(())
    }

    fn epoch(&self, slot: Option<usize>) -> Option<&ObsEpoch> {
        slot.and_then(|k| self.slots.get(k))
    }

    pub(super) fn latest_time(&self) -> Option<GpsTime> {
        self.epoch(self.latest).map(|e| e.time)
    }

    /// What a rover epoch may difference against: the latest two complete epochs, when the
    /// station position is known.
    pub(super) fn candidates(&self) -> Option<BaseCandidates<'_>> {
        self.station.map(|position| BaseCandidates { position, epochs: [self.epoch(self.previous), self.epoch(self.latest)] })
    }
}
