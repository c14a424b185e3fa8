//! The sliding window: the [`WINDOW`] most recent tokens that passed the inclusion rules, and
//! the tensors the model takes, standardized with statistics passed in as data.
//!
//! Positions `0..len` hold tokens from oldest to newest, the rest is padding (`valid` false).
//! Time and satellite identity become relative indices inside the window:
//! - `time`: epochs before the newest epoch of the window (0 for the newest), standardized;
//! - `satellite`: order of first appearance of the satellite, scanning from the oldest token
//!   (0 for the oldest token's satellite), for the satellite embedding table.

use crate::gnss::geometry::sin_cos_f32;
use crate::gnss::satellite::SatId;
use crate::gnss::time::GpsTime;
use crate::learned::tokens::{Token, MP_INDICATORS};

/// Tokens in a window.
pub const WINDOW: usize = 100;

/// Mean and standard deviation of one feature over the training set.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MeanStd {
    /// Mean.
    pub mean: f32,
    /// Standard deviation (> 0).
    pub std: f32,
}

impl MeanStd {
    /// `(x − mean) / std`; a non-positive or non-finite std standardizes to 0.
    pub fn standardize(&self, x: f32) -> f32 {
        if self.std > 0.0 && self.std.is_finite() {
            (x - self.mean) / self.std
        } else {
            0.0
        }
    }
}

/// Standardization statistics of the features, from the training split.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FeatureStats {
    /// Relative time index.
    pub time: MeanStd,
    /// Receiver velocity east, north, up.
    pub velocity: [MeanStd; 3],
    /// The multipath indicators.
    pub mp: [MeanStd; MP_INDICATORS],
}

/// Exactly what the model takes for one window.
#[derive(Clone, Debug, PartialEq)]
pub struct WindowTensors {
    /// Real tokens (the rest is padding).
    pub len: usize,
    /// Padding mask: `true` for real tokens.
    pub valid: [bool; WINDOW],
    /// Constellation index (0..4) for the constellation embedding.
    pub constellation: [u8; WINDOW],
    /// Relative satellite index for the satellite embedding.
    pub satellite: [u8; WINDOW],
    /// Standardized relative time index.
    pub time: [f32; WINDOW],
    /// sin el, cos el, sin az, cos az.
    pub angles: [[f32; 4]; WINDOW],
    /// Standardized receiver velocity (east, north, up).
    pub velocity: [[f32; 3]; WINDOW],
    /// Standardized multipath indicators.
    pub mp: [[f32; MP_INDICATORS]; WINDOW],
}

impl WindowTensors {
    /// All padding (`const`, for a firmware `static`).
    pub const fn new() -> Self {
        WindowTensors {
            len: 0,
            valid: [false; WINDOW],
            constellation: [0; WINDOW],
            satellite: [0; WINDOW],
            time: [0.0; WINDOW],
            angles: [[0.0; 4]; WINDOW],
            velocity: [[0.0; 3]; WINDOW],
            mp: [[0.0; MP_INDICATORS]; WINDOW],
        }
    }
}

impl Default for WindowTensors {
    fn default() -> Self {
        Self::new()
    }
}

/// Ring buffer of the most recent tokens.
#[derive(Clone, Debug, Default)]
pub struct Window {
    tokens: heapless::Deque<Token, WINDOW>,
}

impl Window {
    /// An empty window (`const`, for a firmware `static`).
    pub const fn new() -> Self {
        Window { tokens: heapless::Deque::new() }
    }

    /// Appends a token, evicting the oldest when full. Tokens that failed an inclusion rule
    /// are not taken (they stay in the solver only); returns whether it was taken.
    pub fn push(&mut self, token: Token) -> bool {
        if !token.exclusion.included() {
            return false;
        }
        if self.tokens.is_full() {
            self.tokens.pop_front();
        }
        // Not full any more: cannot fail.
        self.tokens.push_back(token).is_ok()
    }

    /// Number of tokens held.
    pub fn len(&self) -> usize {
        self.tokens.len()
    }

    /// Whether the window holds no token.
    pub fn is_empty(&self) -> bool {
        self.tokens.is_empty()
    }

    /// Tokens from oldest to newest (the order of the tensors).
    pub fn tokens(&self) -> impl Iterator<Item = &Token> {
        self.tokens.iter()
    }

    /// The model's input tensors.
    pub fn tensors(&self, stats: &FeatureStats) -> WindowTensors {
        let mut t = WindowTensors::new();
        self.tensors_into(stats, &mut t);
        t
    }

    /// The model's input tensors, written into `t` (no stack copy on the MCU).
    pub fn tensors_into(&self, stats: &FeatureStats, t: &mut WindowTensors) {
        *t = WindowTensors::new();
        t.len = self.tokens.len();
        let mut seen_sats: heapless::Vec<SatId, WINDOW> = heapless::Vec::new();
        let mut epochs_after = [0u8; WINDOW];
        // Epoch rank counted from the newest: walk backwards, counting time changes.
        let mut rank = 0u8;
        let mut last: Option<GpsTime> = None;
        for (i, tok) in self.tokens.iter().enumerate().rev() {
            if last.is_some_and(|l| l != tok.time) {
                rank = rank.saturating_add(1);
            }
            last = Some(tok.time);
            if let Some(slot) = epochs_after.get_mut(i) {
                *slot = rank;
            }
        }
        for (i, tok) in self.tokens.iter().enumerate() {
            let sat_index = match seen_sats.iter().position(|s| *s == tok.sat) {
                Some(k) => k,
                None => {
                    let _ = seen_sats.push(tok.sat);
                    seen_sats.len() - 1
                }
            };
            let (el, az) = (tok.elevation.to_radians(), tok.azimuth.to_radians());
            let (Some(valid), Some(c), Some(s), Some(time), Some(angles), Some(vel), Some(mp)) = (
                t.valid.get_mut(i),
                t.constellation.get_mut(i),
                t.satellite.get_mut(i),
                t.time.get_mut(i),
                t.angles.get_mut(i),
                t.velocity.get_mut(i),
                t.mp.get_mut(i),
            ) else {
                continue;
            };
            *valid = true;
            *c = tok.sat.constellation as u8;
            *s = sat_index as u8;
            *time = stats.time.standardize(f32::from(epochs_after.get(i).copied().unwrap_or(0)));
            let ((sin_el, cos_el), (sin_az, cos_az)) = (sin_cos_f32(el), sin_cos_f32(az));
            *angles = [sin_el, cos_el, sin_az, cos_az];
            for ((out, x), st) in vel.iter_mut().zip(tok.velocity_enu.iter()).zip(stats.velocity.iter()) {
                *out = st.standardize(*x);
            }
            for ((out, x), st) in mp.iter_mut().zip(tok.mp.iter()).zip(stats.mp.iter()) {
                *out = st.standardize(*x);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gnss::satellite::Constellation;
    use crate::learned::tokens::Exclusion;
    use proptest::prelude::*;

    const UNIT: MeanStd = MeanStd { mean: 0.0, std: 1.0 };
    const STATS: FeatureStats = FeatureStats { time: UNIT, velocity: [UNIT; 3], mp: [UNIT; MP_INDICATORS] };

    fn token(epoch: u32, constellation: usize, prn: u8, excluded: bool) -> Token {
        Token {
            sat: SatId { constellation: Constellation::ALL[constellation % 4], prn },
            time: GpsTime::new(2114, f64::from(epoch)),
            azimuth: 90.0,
            elevation: 30.0,
            velocity_enu: [1.0, 2.0, 3.0],
            mp: [40.0, 1.0, 0.5, 0.1, f32::from(prn)],
            exclusion: Exclusion(if excluded { Exclusion::CN0 } else { 0 }),
        }
    }

    #[test]
    fn excluded_tokens_stay_out_and_values_are_standardized() {
        let mut w = Window::new();
        assert!(!w.push(token(0, 0, 1, true)));
        assert!(w.push(token(0, 0, 1, false)));
        assert!(w.push(token(1, 1, 2, false)));
        let stats = FeatureStats { mp: [MeanStd { mean: 40.0, std: 2.0 }; MP_INDICATORS], ..STATS };
        let t = w.tensors(&stats);
        assert_eq!((t.len, t.valid[1], t.valid[2]), (2, true, false));
        assert_eq!(t.mp[0][0], 0.0);
        assert_eq!(t.mp[1][4], (2.0 - 40.0) / 2.0);
        assert_eq!((t.time[0], t.time[1]), (1.0, 0.0));
        assert_eq!((t.constellation[1], t.satellite[1]), (1, 1));
        assert!((t.angles[0][0] - 0.5).abs() < 1e-6 && t.angles[0][3].abs() < 1e-6);
        assert_eq!(MeanStd { mean: 1.0, std: 0.0 }.standardize(5.0), 0.0);
    }

    proptest! {
        #[test]
        fn indices_and_mask_are_consistent(epochs in proptest::collection::vec(proptest::collection::vec((0usize..4, 1u8..25, any::<bool>()), 0..30), 0..40)) {
            let mut w = Window::new();
            let mut taken: Vec<Token> = Vec::new();
            for (k, sats) in epochs.iter().enumerate() {
                let mut seen = std::collections::HashSet::new();
                for &(c, prn, excluded) in sats {
                    if !seen.insert((c, prn)) { continue; }
                    let tok = token(k as u32, c, prn, excluded);
                    if w.push(tok) { taken.push(tok); }
                }
            }
            let expected: Vec<Token> = taken.iter().rev().take(WINDOW).rev().copied().collect();
            prop_assert_eq!(w.tokens().copied().collect::<Vec<_>>(), expected.clone());
            let t = w.tensors(&STATS);
            prop_assert_eq!(t.len, expected.len());
            for i in 0..WINDOW {
                prop_assert_eq!(t.valid[i], i < t.len);
            }
            let distinct_epochs = expected.iter().map(|x| x.time.tow() as u32).collect::<std::collections::BTreeSet<_>>().len();
            for i in 0..t.len {
                // Relative time: epochs before the newest one.
                let newer = expected.iter().map(|x| x.time.tow() as u32).filter(|e| *e > expected[i].time.tow() as u32).collect::<std::collections::BTreeSet<_>>().len();
                prop_assert_eq!(t.time[i], newer as f32);
                prop_assert!((t.time[i] as usize) < distinct_epochs);
                // Same satellite, same index; index = order of first appearance.
                let first = expected.iter().position(|x| x.sat == expected[i].sat).unwrap();
                let order = expected[..first].iter().map(|x| x.sat).collect::<std::collections::BTreeSet<_>>().len();
                prop_assert_eq!(t.satellite[i] as usize, order);
                prop_assert_eq!(t.constellation[i], expected[i].sat.constellation as u8);
            }
            if t.len > 0 {
                prop_assert_eq!(t.satellite[0], 0);
                prop_assert_eq!(t.time[t.len - 1], 0.0);
            }
        }
    }
}
