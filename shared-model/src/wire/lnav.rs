//! GPS LNAV subframes 1-3 and the ionosphere page (subframe 4 page 18: the Klobuchar
//! coefficients; IS-GPS-200, 20.3.3) as u-blox RXM-SFRBX delivers them: ten 30-bit
//! words per subframe, each right-aligned in a 32-bit word, the 24 data bits (already freed of
//! the D30* inversion) above 6 parity bits. u-blox only forwards subframes that passed parity
//! and the UBX checksum protects the link, so parity is not re-checked here; the TLM preamble,
//! the subframe id and the issue-of-data match of the three subframes are.

use crate::gnss::atmosphere::Klobuchar;
use crate::gnss::ephemeris::KeplerEphemeris;
use crate::gnss::satellite::{Constellation, SatId};
use crate::gnss::time::GpsTime;
use core::f64::consts::PI;

/// TLM preamble.
const PREAMBLE: u32 = 0x8B;
/// Satellite id of subframe 4 page 18 (ionosphere and UTC parameters).
const IONOSPHERE_PAGE: u32 = 56;
/// Bit positions (1-based) of α0..α3 and β0..β3 in subframe 4 page 18, 8 bits each, with
/// the power of two of their scale.
const KLOBUCHAR_FIELDS: [(usize, i32); 8] = [(69, -30), (77, -27), (91, -24), (99, -24), (107, 11), (121, 14), (129, 16), (137, 16)];

/// Satellites whose subframes are being collected at once (more than the GPS satellites
/// ever above the horizon together, about 14).
const SLOTS: usize = 16;

/// One subframe: ten words, data bits 29..6, parity 5..0.
pub type Subframe = [u32; 10];

/// `len` bits (≤ 32) of a subframe from bit `start` (1-based, IS-GPS-200 numbering of the 300
/// bits, parity included).
fn field(s: &Subframe, start: usize, len: usize) -> u32 {
    let mut v = 0u32;
    for bit in start..start + len {
        let (word, within) = ((bit - 1) / 30, (bit - 1) % 30);
        let b = s.get(word).map_or(0, |w| (w >> (29 - within)) & 1);
        v = (v << 1) | b;
    }
    v
}

/// The same, sign-extended.
fn signed(s: &Subframe, start: usize, len: usize) -> i32 {
    let v = field(s, start, len);
    let shift = 32 - len as u32;
    ((v << shift) as i32) >> shift
}

/// Two fields glued (MSB part, LSB part), sign-extended when `sign`.
fn joined(s: &Subframe, (a, la): (usize, usize), (b, lb): (usize, usize), sign: bool) -> f64 {
    let v = (u64::from(field(s, a, la)) << lb) | u64::from(field(s, b, lb));
    let n = la + lb;
    if sign && v >> (n - 1) & 1 == 1 {
        (v as i64 - (1i64 << n)) as f64
    } else {
        v as f64
    }
}

fn put(s: &mut Subframe, start: usize, len: usize, value: u32) {
    for k in 0..len {
        let bit = start + k;
        let (word, within) = ((bit - 1) / 30, (bit - 1) % 30);
        let b = (value >> (len - 1 - k)) & 1;
        if let Some(w) = s.get_mut(word) {
            *w = (*w & !(1 << (29 - within))) | (b << (29 - within));
        }
    }
}

fn put_joined(s: &mut Subframe, (a, la): (usize, usize), (b, lb): (usize, usize), value: i64) {
    let v = value as u64;
    put(s, a, la, (v >> lb) as u32);
    put(s, b, lb, v as u32);
}

/// The subframe id (1-5) of a subframe with a valid preamble.
pub fn subframe_id(s: &Subframe) -> Option<u8> {
    (field(s, 1, 8) == PREAMBLE).then(|| field(s, 50, 3) as u8)
}

fn scaled(value: f64, exponent: i32) -> f64 {
    value * libm::pow(2.0, f64::from(exponent))
}

/// Collects subframes 1-3 per satellite; [`Self::take_complete`] decodes the satellites whose
/// three subframes are all there (the week needs a reference time, which the next rover epoch
/// gives).
#[derive(Debug, Default)]
pub struct LnavAssembler {
    slots: heapless::Vec<(u8, [Option<Subframe>; 3]), SLOTS>,
}

impl LnavAssembler {
    /// An empty assembler (`const`).
    pub const fn new() -> Self {
        LnavAssembler { slots: heapless::Vec::new() }
    }

    /// Takes one subframe of GPS PRN `prn` (subframes 4 and 5 and bad preambles are ignored;
    /// when every slot is taken the oldest satellite gives way).
    pub fn push(&mut self, prn: u8, s: &Subframe) {
        let Some(id) = subframe_id(s).filter(|id| (1..=3).contains(id)) else { return };
        let index = match self.slots.iter().position(|(p, _)| *p == prn) {
            Some(i) => i,
            None => {
                if self.slots.is_full() {
                    self.slots.remove(0);
                }
                if self.slots.push((prn, [None; 3])).is_err() {
                    return;
                }
                self.slots.len() - 1
            }
        };
        if let Some(slot) = self.slots.get_mut(index).and_then(|(_, frames)| frames.get_mut(usize::from(id - 1))) {
            *slot = Some(*s);
        }
    }

    /// Decodes and forgets every satellite with all three subframes; `reference` (the current
    /// time, within 512 weeks) resolves the 10-bit week. Mismatched issues of data wait for
    /// the newer subframes.
    pub fn take_complete(&mut self, reference: GpsTime, mut found: impl FnMut(KeplerEphemeris)) {
        for (prn, frames) in self.slots.iter_mut() {
            if let [Some(f1), Some(f2), Some(f3)] = frames {
                if let Some(e) = decode(*prn, f1, f2, f3, reference) {
                    found(e);
                    *frames = [None; 3];
                }
            }
        }
        self.slots.retain(|(_, frames)| frames.iter().any(Option::is_some));
    }
}

/// The ephemeris of three subframes whose issues of data match.
pub fn decode(prn: u8, f1: &Subframe, f2: &Subframe, f3: &Subframe, reference: GpsTime) -> Option<KeplerEphemeris> {
    let iodc = (field(f1, 83, 2) << 8) | field(f1, 211, 8);
    let (iode2, iode3) = (field(f2, 61, 8), field(f3, 271, 8));
    if iode2 != iode3 || iode2 != iodc & 0xFF {
        return None;
    }
    let week = crate::gnss::time::resolve_week_rollover(field(f1, 61, 10) as u16, 1024, reference.week());
    let toe_sow = f64::from(field(f2, 271, 16)) * 16.0;
    let toe = GpsTime::new(week, toe_sow).nearest_to(reference);
    let toc = GpsTime::new(week, f64::from(field(f1, 219, 16)) * 16.0).nearest_to(toe);
    Some(KeplerEphemeris {
        sat: SatId::new(Constellation::Gps, prn)?,
        toc,
        toe,
        toe_sow,
        af: [scaled(f64::from(signed(f1, 271, 22)), -31), scaled(f64::from(signed(f1, 249, 16)), -43), scaled(f64::from(signed(f1, 241, 8)), -55)],
        iode: iode2 as u16,
        sqrt_a: scaled(joined(f2, (227, 8), (241, 24), false), -19),
        e: scaled(joined(f2, (167, 8), (181, 24), false), -33),
        i0: scaled(joined(f3, (137, 8), (151, 24), true), -31) * PI,
        idot: scaled(f64::from(signed(f3, 279, 14)), -43) * PI,
        omega0: scaled(joined(f3, (77, 8), (91, 24), true), -31) * PI,
        omega_dot: scaled(f64::from(signed(f3, 241, 24)), -43) * PI,
        omega: scaled(joined(f3, (197, 8), (211, 24), true), -31) * PI,
        m0: scaled(joined(f2, (107, 8), (121, 24), true), -31) * PI,
        delta_n: scaled(f64::from(signed(f2, 91, 16)), -43) * PI,
        cuc: scaled(f64::from(signed(f2, 151, 16)), -29),
        cus: scaled(f64::from(signed(f2, 211, 16)), -29),
        crc: scaled(f64::from(signed(f3, 181, 16)), -5),
        crs: scaled(f64::from(signed(f2, 69, 16)), -5),
        cic: scaled(f64::from(signed(f3, 61, 16)), -29),
        cis: scaled(f64::from(signed(f3, 121, 16)), -29),
        group_delay: scaled(f64::from(signed(f1, 197, 8)), -31),
        healthy: field(f1, 77, 6) == 0,
    })
}

/// The broadcast Klobuchar coefficients of a subframe 4 page 18; `None` for every other
/// subframe.
pub fn decode_ionosphere(s: &Subframe) -> Option<Klobuchar> {
    if subframe_id(s) != Some(4) || field(s, 63, 6) != IONOSPHERE_PAGE {
        return None;
    }
    let value = |k: usize| KLOBUCHAR_FIELDS.get(k).map_or(0.0, |&(start, exponent)| scaled(f64::from(signed(s, start, 8)), exponent));
    Some(Klobuchar { alpha: [value(0), value(1), value(2), value(3)], beta: [value(4), value(5), value(6), value(7)] })
}

/// Subframe 4 page 18 carrying `k` (each coefficient rounded to its 8-bit field; the UTC
/// parameters zero) with TOW count `tow_count` in its handover word.
pub fn encode_ionosphere(k: &Klobuchar, tow_count: u32) -> Subframe {
    let mut f = [0u32; 10];
    put(&mut f, 1, 8, PREAMBLE);
    put(&mut f, 31, 17, tow_count & 0x1FFFF);
    put(&mut f, 50, 3, 4);
    put(&mut f, 61, 2, 1);
    put(&mut f, 63, 6, IONOSPHERE_PAGE);
    for (&(start, exponent), value) in KLOBUCHAR_FIELDS.iter().zip(k.alpha.iter().chain(&k.beta)) {
        put(&mut f, start, 8, q(*value, exponent).clamp(-128, 127) as u32);
    }
    f
}

/// `x / 2^exponent` rounded to an integer.
fn q(x: f64, exponent: i32) -> i64 {
    libm::round(x * libm::pow(2.0, f64::from(-exponent))) as i64
}

/// Subframes 1-3 of a GPS ephemeris (parity bits zero; TOW count of `toe`).
pub fn encode(k: &KeplerEphemeris) -> [Subframe; 3] {
    let mut frames = [[0u32; 10]; 3];
    let tow_count = ((k.toe_sow / 6.0) as u32) & 0x1FFFF;
    for (i, f) in frames.iter_mut().enumerate() {
        put(f, 1, 8, PREAMBLE);
        put(f, 31, 17, tow_count);
        put(f, 50, 3, i as u32 + 1);
    }
    let iode = u32::from(k.iode & 0xFF);
    let toc_sow = k.toc.nearest_to(k.toe).diff(GpsTime::new(k.toe.week(), 0.0));
    let [f1, f2, f3] = &mut frames;
    put(f1, 61, 10, k.toe.week().rem_euclid(1024) as u32);
    put(f1, 77, 6, u32::from(!k.healthy));
    put(f1, 83, 2, 0);
    put(f1, 197, 8, q(k.group_delay, -31) as u32);
    put(f1, 211, 8, iode);
    put(f1, 219, 16, libm::round(toc_sow / 16.0) as u32);
    put(f1, 241, 8, q(k.af[2], -55) as u32);
    put(f1, 249, 16, q(k.af[1], -43) as u32);
    put(f1, 271, 22, q(k.af[0], -31) as u32);
    put(f2, 61, 8, iode);
    put(f2, 69, 16, q(k.crs, -5) as u32);
    put(f2, 91, 16, q(k.delta_n / PI, -43) as u32);
    put_joined(f2, (107, 8), (121, 24), q(k.m0 / PI, -31));
    put(f2, 151, 16, q(k.cuc, -29) as u32);
    put_joined(f2, (167, 8), (181, 24), q(k.e, -33));
    put(f2, 211, 16, q(k.cus, -29) as u32);
    put_joined(f2, (227, 8), (241, 24), q(k.sqrt_a, -19));
    put(f2, 271, 16, libm::round(k.toe_sow / 16.0) as u32);
    put(f3, 61, 16, q(k.cic, -29) as u32);
    put_joined(f3, (77, 8), (91, 24), q(k.omega0 / PI, -31));
    put(f3, 121, 16, q(k.cis, -29) as u32);
    put_joined(f3, (137, 8), (151, 24), q(k.i0 / PI, -31));
    put(f3, 181, 16, q(k.crc, -5) as u32);
    put_joined(f3, (197, 8), (211, 24), q(k.omega / PI, -31));
    put(f3, 241, 24, q(k.omega_dot / PI, -43) as u32);
    put(f3, 271, 8, iode);
    put(f3, 279, 14, q(k.idot / PI, -43) as u32);
    frames
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ionosphere_page_round_trips_to_its_field_resolution() {
        let k = Klobuchar::DEFAULT;
        let page = encode_ionosphere(&k, 1234);
        let back = decode_ionosphere(&page).unwrap();
        for ((a, b), (_, exponent)) in k.alpha.iter().chain(&k.beta).zip(back.alpha.iter().chain(&back.beta)).zip(KLOBUCHAR_FIELDS) {
            assert!((a - b).abs() <= 0.5 * 2f64.powi(exponent), "{a} vs {b}");
        }
        assert_eq!(decode_ionosphere(&encode_ionosphere(&back, 0)), Some(back), "coefficients on the grid are exact");
        // Another page of subframe 4, or another subframe: not the ionosphere.
        let mut other = page;
        put(&mut other, 63, 6, 57);
        assert_eq!(decode_ionosphere(&other), None);
        let mut subframe5 = page;
        put(&mut subframe5, 50, 3, 5);
        assert_eq!(decode_ionosphere(&subframe5), None);
        assert_eq!(decode_ionosphere(&[0; 10]), None);
    }
}
