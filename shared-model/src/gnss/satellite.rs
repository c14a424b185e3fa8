//! Satellite identity: constellation, number, and the main-frequency carrier of each.

/// The four constellations DLE-PVT uses (main frequency only).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Constellation {
    /// GPS, L1 C/A.
    Gps = 0,
    /// Galileo, E1.
    Galileo = 1,
    /// BeiDou, B1I.
    BeiDou = 2,
    /// GLONASS, L1 C/A (FDMA).
    Glonass = 3,
}

/// Number of constellations, i.e. receiver clock biases in the position solution.
pub const CONSTELLATIONS: usize = 4;

/// GPS L1 / Galileo E1 carrier (Hz).
pub const FREQ_L1: f64 = 1_575.42e6;
/// BeiDou B1I carrier (Hz).
pub const FREQ_B1I: f64 = 1_561.098e6;
/// GLONASS L1 base carrier (Hz) and channel spacing (Hz).
pub const FREQ_GLO_L1: f64 = 1_602.0e6;
/// GLONASS L1 channel spacing (Hz).
pub const FREQ_GLO_L1_STEP: f64 = 0.5625e6;

impl Constellation {
    /// All constellations in clock-index order.
    pub const ALL: [Constellation; CONSTELLATIONS] = [Constellation::Gps, Constellation::Galileo, Constellation::BeiDou, Constellation::Glonass];

    /// Index of this constellation's clock bias in the solution state (0..4).
    pub const fn index(self) -> usize {
        self as usize
    }

    /// RINEX system letter.
    pub const fn letter(self) -> char {
        match self {
            Constellation::Gps => 'G',
            Constellation::Galileo => 'E',
            Constellation::BeiDou => 'C',
            Constellation::Glonass => 'R',
        }
    }

    /// Constellation of a RINEX system letter; `None` for systems DLE-PVT does not use
    /// (SBAS, QZSS, IRNSS).
    pub const fn from_letter(c: char) -> Option<Constellation> {
        match c {
            'G' | ' ' => Some(Constellation::Gps),
            'E' => Some(Constellation::Galileo),
            'C' => Some(Constellation::BeiDou),
            'R' => Some(Constellation::Glonass),
            _ => None,
        }
    }

    /// Highest satellite number accepted for this constellation.
    pub const fn max_prn(self) -> u8 {
        match self {
            Constellation::Gps => 32,
            Constellation::Galileo => 36,
            Constellation::BeiDou => 63,
            Constellation::Glonass => 27,
        }
    }
}

/// One satellite: constellation and its number (PRN, or slot for GLONASS).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct SatId {
    /// Constellation.
    pub constellation: Constellation,
    /// PRN / slot number, 1-based.
    pub prn: u8,
}

impl SatId {
    /// A satellite id, `None` when the number is outside `1..=max_prn`.
    pub const fn new(constellation: Constellation, prn: u8) -> Option<SatId> {
        if prn == 0 || prn > constellation.max_prn() {
            None
        } else {
            Some(SatId { constellation, prn })
        }
    }

    /// BeiDou geostationary satellites (PRN 1-5 and 59-63) use a different orbit frame.
    pub const fn is_beidou_geo(self) -> bool {
        matches!(self.constellation, Constellation::BeiDou) && (self.prn <= 5 || self.prn >= 59)
    }

    /// BeiDou inclined geosynchronous satellites (BDS-2 PRN 6-10, 13, 16; BDS-3 PRN 38-40):
    /// with the GEOs, the mid-elevation sky of East Asia.
    pub const fn is_beidou_igso(self) -> bool {
        matches!(self.constellation, Constellation::BeiDou) && matches!(self.prn, 6..=10 | 13 | 16 | 38..=40)
    }
}

/// Main-frequency carrier (Hz) of a satellite; GLONASS needs its FDMA channel number `k`.
pub fn carrier_frequency(constellation: Constellation, glonass_channel: i8) -> f64 {
    match constellation {
        Constellation::Gps | Constellation::Galileo => FREQ_L1,
        Constellation::BeiDou => FREQ_B1I,
        Constellation::Glonass => FREQ_GLO_L1 + f64::from(glonass_channel) * FREQ_GLO_L1_STEP,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_validate_their_number() {
        assert!(SatId::new(Constellation::Gps, 0).is_none());
        assert!(SatId::new(Constellation::Gps, 33).is_none());
        assert!(SatId::new(Constellation::Glonass, 24).is_some());
        let geo = SatId::new(Constellation::BeiDou, 3);
        assert!(geo.is_some_and(|s| s.is_beidou_geo()));
        assert!(SatId::new(Constellation::BeiDou, 30).is_some_and(|s| !s.is_beidou_geo()));
    }

    #[test]
    fn glonass_channels_shift_the_carrier() {
        assert_eq!(carrier_frequency(Constellation::Glonass, -7), 1_598.062_5e6);
        assert_eq!(carrier_frequency(Constellation::Glonass, 6), 1_605.375e6);
        assert_eq!(Constellation::from_letter('S'), None);
    }
}
