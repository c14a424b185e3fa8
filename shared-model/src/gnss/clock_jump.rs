//! Repair of receiver-clock millisecond jumps.
//!
//! Some u-blox receivers keep their clock within ±1 ms of GPS time by jumping it a whole
//! millisecond: every pseudorange of the epoch then jumps by c·1 ms ≈ 299.8 km at once.
//! [`ClockJumpRepair`] detects this from the median change of the pseudoranges between two
//! epochs (minus the Doppler-predicted change where available), accumulates the jumps, and
//! removes them from every later epoch: pseudoranges by the accumulated offset and the epoch
//! tag by the same amount divided by c, so that `tag − P/c` (the transmission time) is kept
//! exactly and the clock estimate becomes continuous for everything that differences epochs.

use crate::gnss::observables::ObsEpoch;
use crate::gnss::satellite::{SatId, FREQ_L1};
use crate::gnss::time::GpsTime;
use crate::{MAX_SATS, SPEED_OF_LIGHT};

/// One millisecond of range (m).
pub const MILLISECOND_RANGE: f64 = SPEED_OF_LIGHT * 1e-3;
/// Gaps longer than this (s) between epochs reset the detector.
const MAX_GAP_S: f64 = 30.0;
/// A median change above this fraction of a millisecond counts as a jump.
const DETECTION_FRACTION: f64 = 0.5;
/// Largest jump repaired (ms): receivers steer their clock within ±1 ms of GPS time; a larger
/// median change between two epochs is damaged data, not a clock jump.
pub const MAX_JUMP_MS: f64 = 5.0;

/// An epoch whose pseudoranges changed by more than [`MAX_JUMP_MS`] since the previous one
/// (median), or by a change that is not a number: left as it is and not remembered.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct InconsistentEpoch;

/// Satellite, raw pseudorange and Doppler of the previous epoch.
type RawEpoch = heapless::Vec<(SatId, f64, Option<f64>), MAX_SATS>;

/// Whether `|v| ≤ limit` (false for NaN).
fn within(v: f64, limit: f64) -> bool {
    libm::fabs(v) <= limit
}

/// Stateful detector / repairer; feed it every epoch of one receiver in time order.
#[derive(Clone, Debug, Default)]
pub struct ClockJumpRepair {
    /// Time of the previous epoch, `None` before the first.
    previous_time: Option<GpsTime>,
    previous: RawEpoch,
    offset: f64,
    jumps: u32,
}

impl ClockJumpRepair {
    /// A repairer that has seen no epoch (`const`).
    pub const fn new() -> Self {
        ClockJumpRepair { previous_time: None, previous: heapless::Vec::new(), offset: 0.0, jumps: 0 }
    }

    /// Accumulated offset (m) currently removed from pseudoranges.
    pub fn offset(&self) -> f64 {
        self.offset
    }

    /// Number of jumps detected so far.
    pub fn jumps(&self) -> u32 {
        self.jumps
    }

    /// Detects a jump between the previous raw epoch and `epoch`, then applies the accumulated
    /// repair to `epoch` in place. Returns the jump (m, a multiple of c·1 ms) found at this
    /// epoch, if any; an [`InconsistentEpoch`] changes neither the epoch nor the repairer.
    pub fn repair(&mut self, epoch: &mut ObsEpoch) -> Result<Option<f64>, InconsistentEpoch> {
        let prev = &self.previous;
        let jump = self.previous_time.and_then(|t| {
            let dt = epoch.time.diff(t);
            if !(dt > 0.0 && dt <= MAX_GAP_S) {
                return None;
            }
            let mut changes = [0.0; MAX_SATS];
            let mut n = 0;
            for o in &epoch.observations {
                let Some((_, p_code, p_doppler)) = prev.iter().find(|(s, _, _)| *s == o.sat) else {
                    continue;
                };
                let predicted = match (o.doppler, p_doppler) {
                    (Some(d), Some(pd)) => -(d + pd) / 2.0 * SPEED_OF_LIGHT / FREQ_L1 * dt,
                    _ => 0.0,
                };
                if let Some(slot) = changes.get_mut(n) {
                    *slot = o.code - p_code - predicted;
                    n += 1;
                }
            }
            if n < 3 {
                return None;
            }
            let changes = changes.get_mut(..n)?;
            changes.sort_unstable_by(|a, b| a.total_cmp(b));
            let median = changes.get(n / 2).copied()?;
            let ms = libm::round(median / MILLISECOND_RANGE);
            (!within(median, DETECTION_FRACTION * MILLISECOND_RANGE)).then_some(ms * MILLISECOND_RANGE)
        });
        if jump.is_some_and(|j| !within(j, MAX_JUMP_MS * MILLISECOND_RANGE)) {
            return Err(InconsistentEpoch);
        }
        if let Some(j) = jump {
            self.offset += j;
            self.jumps = self.jumps.saturating_add(1);
        }
        self.previous.clear();
        for o in &epoch.observations {
            // Same capacity as the epoch: cannot fail.
            let _ = self.previous.push((o.sat, o.code, o.doppler));
        }
        self.previous_time = Some(epoch.time);
        if self.offset != 0.0 {
            for o in epoch.observations.iter_mut() {
                o.code -= self.offset;
            }
            epoch.time = epoch.time.add_seconds(-self.offset / SPEED_OF_LIGHT);
        }
        Ok(jump)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gnss::observables::Observation;
    use crate::gnss::satellite::Constellation;

    /// Epoch `k` of a constructed stream: satellite ranges changing at their Doppler rates,
    /// receiver clock drifting, and a clock jump of `jump_ms` from epoch `jump_at` on.
    fn epoch(k: u32, jump_at: u32, jump_ms: f64) -> ObsEpoch {
        let jumped = k >= jump_at;
        let tag_shift = if jumped { jump_ms * 1e-3 } else { 0.0 };
        let mut e = ObsEpoch::new(GpsTime::new(2114, 100.0 + f64::from(k) + tag_shift));
        for prn in 1..=8u8 {
            let rate = (f64::from(prn) - 4.5) * 150.0; // m/s
            let doppler = -rate * FREQ_L1 / SPEED_OF_LIGHT;
            let mut code = 2.0e7 + f64::from(prn) * 1e5 + rate * f64::from(k) + 3.0 * f64::from(k);
            if jumped {
                code += jump_ms * MILLISECOND_RANGE;
            }
            let sat = SatId { constellation: Constellation::Gps, prn };
            let _ = e.push(Observation { sat, code, doppler: Some(doppler), cn0: Some(40.0) });
        }
        e
    }

    #[test]
    fn a_millisecond_jump_is_found_and_removed() {
        let mut repair = ClockJumpRepair::new();
        let mut found = heapless::Vec::<(u32, f64), 4>::new();
        let mut codes = heapless::Vec::<f64, 16>::new();
        let mut times = heapless::Vec::<GpsTime, 16>::new();
        for k in 0..10 {
            let mut e = epoch(k, 6, 1.0);
            let raw_tx = e.time.add_seconds(-e.observations[0].code / SPEED_OF_LIGHT);
            if let Ok(Some(j)) = repair.repair(&mut e) {
                let _ = found.push((k, j));
            }
            // The transmission time tag − P/c is unchanged by the repair.
            let tx = e.time.add_seconds(-e.observations[0].code / SPEED_OF_LIGHT);
            assert!(tx.diff(raw_tx).abs() < 1e-12);
            let _ = codes.push(e.observations[0].code);
            let _ = times.push(e.time);
        }
        assert_eq!(found.as_slice(), &[(6, MILLISECOND_RANGE)]);
        assert_eq!(repair.jumps(), 1);
        // After repair the pseudorange series is smooth (constant step) through the jump.
        for w in codes.windows(2) {
            assert!((w[1] - w[0] - (-3.5 * 150.0 + 3.0)).abs() < 1e-6, "{:?}", w);
        }
        assert!((times[6].diff(times[5]) - 1.0).abs() < 1e-9);
    }

    #[test]
    fn negative_and_multiple_jumps_and_gaps() {
        let mut repair = ClockJumpRepair::new();
        for k in 0..5 {
            repair.repair(&mut epoch(k, 3, -2.0)).unwrap();
        }
        assert_eq!(repair.offset(), -2.0 * MILLISECOND_RANGE);
        // A long gap resets detection: no false jump from the geometry change.
        let mut later = epoch(200, 3, -2.0);
        assert_eq!(repair.repair(&mut later), Ok(None));
        // Normal epochs give no jump.
        let mut clean = ClockJumpRepair::new();
        assert!((0..20).all(|k| clean.repair(&mut epoch(k, 100, 0.0)) == Ok(None)));
    }

    #[test]
    fn damaged_epochs_are_refused_without_touching_the_state() {
        let mut repair = ClockJumpRepair::new();
        for k in 0..3 {
            repair.repair(&mut epoch(k, 100, 0.0)).unwrap();
        }
        // Pseudoranges 1 s of range away, then not numbers: refused, left as they are.
        for bad in [SPEED_OF_LIGHT, f64::NAN, f64::INFINITY] {
            let mut e = epoch(3, 100, 0.0);
            for o in e.observations.iter_mut() {
                o.code += bad;
            }
            let before = e.clone();
            assert_eq!(repair.repair(&mut e), Err(InconsistentEpoch));
            assert_eq!(format!("{e:?}"), format!("{before:?}"));
        }
        assert_eq!((repair.offset(), repair.jumps()), (0.0, 0));
        // The next clean epoch compares with the last good one: no jump, nothing to repair.
        let mut next = epoch(4, 100, 0.0);
        let clean = next.clone();
        assert_eq!(repair.repair(&mut next), Ok(None));
        assert_eq!(next, clean);
    }
}
