//! RTCM 3 Multiple Signal Messages (RTCM 10403.3, 3.5.12), MSM4 to MSM7 of GPS (107x),
//! GLONASS (108x), Galileo (109x) and BeiDou (112x): decoded from a verified frame straight
//! into [`Observation`]s of the main signal (GPS/GLONASS/Galileo 1C, BeiDou 2I; signal id 2),
//! and encoded (MSM4 or MSM7) for stream replay. Every field is read through a bounds-checked
//! bit reader, so a frame shorter than its masks announce is refused, never a panic; the
//! stack cost is one satellite table of at most 64 entries.
//!
//! Layout: header (number, station, epoch time, flags, satellite mask 64, signal mask 32,
//! cell mask), then the satellite data field by field over all satellites, then the signal
//! data field by field over all cells. MSM5/7 add the extended satellite info and the
//! phase-range rate (Doppler); MSM6/7 use the extended-resolution signal fields.

use super::{frame, glonass_day_start, glonass_time_of_day, RtcmError, RANGE_MS};
use crate::gnss::observables::{ObsEpoch, Observation};
use crate::gnss::satellite::{carrier_frequency, Constellation, SatId};
use crate::gnss::time::GpsTime;
use crate::wire::EncodeError;
use crate::{MAX_SATS, SPEED_OF_LIGHT};

/// Signal id of the main signal in every constellation's signal mask.
const MAIN_SIGNAL: u8 = 2;
/// Bits of the header before the satellite mask, the 24-bit frame header not counted.
const HEADER_BITS: usize = 12 + 12 + 30 + 1 + 3 + 7 + 2 + 2 + 1 + 3;

/// Which MSM: 4 (standard resolution), 5 (+ Doppler), 6 (extended resolution), 7 (both).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MsmKind(u8);

impl MsmKind {
    /// MSM4: code, phase and C/N0 at standard resolution.
    pub const MSM4: MsmKind = MsmKind(4);
    /// MSM7: extended resolution and the phase-range rate.
    pub const MSM7: MsmKind = MsmKind(7);

    /// MSM`k` for `k` in 4..=7.
    pub const fn new(k: u8) -> Option<MsmKind> {
        if k >= 4 && k <= 7 {
            Some(MsmKind(k))
        } else {
            None
        }
    }

    fn doppler(self) -> bool {
        self.0 == 5 || self.0 == 7
    }

    /// Widths (bits) and resolutions of the signal fields.
    fn signals(self) -> SignalFields {
        let rate_bits = if self.doppler() { 15 } else { 0 };
        if self.0 >= 6 {
            SignalFields { code_bits: 20, code_lsb_ms: 1.0 / 536_870_912.0, phase_bits: 24, lock_bits: 10, cn0_bits: 10, cn0_lsb: 1.0 / 16.0, rate_bits }
        } else {
            SignalFields { code_bits: 15, code_lsb_ms: 1.0 / 16_777_216.0, phase_bits: 22, lock_bits: 4, cn0_bits: 6, cn0_lsb: 1.0, rate_bits }
        }
    }
}

/// The signal data of an MSM kind: fine code (2⁻²⁹ or 2⁻²⁴ ms), fine phase (left invalid
/// here), lock time, half-cycle flag, C/N0, fine phase-range rate (0.1 mm/s, MSM5/7), each
/// field over all cells before the next.
struct SignalFields {
    code_bits: usize,
    code_lsb_ms: f64,
    phase_bits: usize,
    lock_bits: usize,
    cn0_bits: usize,
    cn0_lsb: f64,
    rate_bits: usize,
}

impl SignalFields {
    /// Bit offsets per cell of the C/N0 and the rate fields, and the total bits per cell.
    fn offsets(&self) -> (usize, usize, usize) {
        let cn0 = self.code_bits + self.phase_bits + self.lock_bits + 1;
        (cn0, cn0 + self.cn0_bits, cn0 + self.cn0_bits + self.rate_bits)
    }
}

/// First message number of each constellation's MSM family (MSMk is `base + k`).
fn family_base(c: Constellation) -> u16 {
    match c {
        Constellation::Gps => 1070,
        Constellation::Glonass => 1080,
        Constellation::Galileo => 1090,
        Constellation::BeiDou => 1120,
    }
}

/// The constellation and kind of an MSM4-7 message number.
pub fn classify(number: u16) -> Option<(Constellation, MsmKind)> {
    Constellation::ALL.iter().find_map(|c| {
        let k = number.checked_sub(family_base(*c))?;
        (4..=7).contains(&k).then_some((*c, MsmKind(k as u8)))
    })
}

/// MSB-first reader over a frame; `None` past its end.
struct BitReader<'a> {
    data: &'a [u8],
    at: usize,
}

impl BitReader<'_> {
    fn unsigned(&mut self, len: usize) -> Option<u64> {
        let mut v = 0u64;
        for k in self.at..self.at + len {
            let byte = self.data.get(k / 8)?;
            v = (v << 1) | u64::from((byte >> (7 - k % 8)) & 1);
        }
        self.at += len;
        Some(v)
    }

    /// Two's complement, `1 ≤ len ≤ 63`.
    fn signed(&mut self, len: usize) -> Option<i64> {
        let v = self.unsigned(len)? as i64;
        Some(if v >> (len - 1) & 1 == 1 { v - (1 << len) } else { v })
    }

    fn skip(&mut self, len: usize) {
        self.at += len;
    }
}

/// MSB-first writer into a buffer; `None` when it is full.
struct BitWriter<'a> {
    data: &'a mut [u8],
    at: usize,
}

impl BitWriter<'_> {
    /// The low `len` bits of `value` (two's complement for negative values).
    fn put(&mut self, len: usize, value: i64) -> Option<()> {
        for k in 0..len {
            let bit = (value >> (len - 1 - k)) & 1;
            let byte = self.data.get_mut((self.at + k) / 8)?;
            let mask = 1u8 << (7 - (self.at + k) % 8);
            *byte = if bit == 1 { *byte | mask } else { *byte & !mask };
        }
        self.at += len;
        Some(())
    }
}

/// Per-satellite fields of one message.
#[derive(Clone, Copy, Default)]
struct SatelliteData {
    prn: u8,
    /// Rough range: whole ms and the 2⁻¹⁰ ms part (ms); `None` when marked invalid.
    rough_ms: Option<f64>,
    /// GLONASS frequency channel from the extended info (MSM5/7).
    channel: Option<i8>,
    /// Rough phase-range rate (m/s), MSM5/7.
    rough_rate: Option<f64>,
}

/// Epoch time of a message in GPS time, from its 30-bit epoch field.
fn epoch_time(c: Constellation, field: u64, reference: GpsTime) -> GpsTime {
    let tow = |ms: u64, offset_s: f64| GpsTime::new(reference.week(), ms as f64 / 1000.0 + offset_s).nearest_to(reference);
    match c {
        Constellation::Gps | Constellation::Galileo => tow(field, 0.0),
        Constellation::BeiDou => tow(field, 14.0),
        // 3 bits day of week (not needed), 27 bits ms of the Moscow day.
        Constellation::Glonass => glonass_time_of_day((field & 0x7FF_FFFF) as f64 / 1000.0, reference),
    }
}

/// What an MSM says about its epoch, read before its observations are placed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MsmHeader {
    /// Constellation of the message.
    pub constellation: Constellation,
    /// MSM4 to MSM7.
    pub kind: MsmKind,
    /// Epoch time (GPS), resolved against the reference time.
    pub time: GpsTime,
    /// More MSM messages of the same epoch follow.
    pub more: bool,
}

/// The header of the MSM in a verified `frame` whose number [`classify`] accepted, after
/// checking that the whole message is there; `reference` resolves the epoch time.
pub fn decode_header(frame: &[u8], c: Constellation, kind: MsmKind, reference: GpsTime) -> Result<MsmHeader, RtcmError> {
    read(frame, c, kind, reference, &mut |_| {}).ok_or(RtcmError::Malformed)
}

/// Adds the main-signal observations of the MSM in `frame` (with its `header`) to `epoch`
/// (an observation of a satellite already there replaces it; beyond capacity they are
/// counted in [`ObsEpoch::dropped`]). A malformed message adds nothing.
pub fn read_observations(frame: &[u8], header: &MsmHeader, epoch: &mut ObsEpoch) -> Result<(), RtcmError> {
    read(frame, header.constellation, header.kind, header.time, &mut |o| {
        // Beyond capacity: counted in `epoch.dropped`.
        let _ = epoch.push(o);
    })
    .map(|_| ())
    .ok_or(RtcmError::Malformed)
}

/// Parses the message; `emit` sees the observations only once the whole message is known to
/// be inside the frame.
fn read(frame: &[u8], c: Constellation, kind: MsmKind, reference: GpsTime, emit: &mut dyn FnMut(Observation)) -> Option<MsmHeader> {
    let mut r = BitReader { data: frame, at: 24 + 12 + 12 };
    let time = epoch_time(c, r.unsigned(30)?, reference);
    let more = r.unsigned(1)? == 1;
    r.skip(3 + 7 + 2 + 2 + 1 + 3);
    let sat_mask = r.unsigned(64)?;
    let sig_mask = r.unsigned(32)?;
    let (n_sat, n_sig) = (sat_mask.count_ones() as usize, sig_mask.count_ones() as usize);
    if n_sat * n_sig > 64 {
        return None;
    }
    let mut sats = [SatelliteData::default(); 64];
    let sats = sats.get_mut(..n_sat)?;
    let mut bit = (0..64u8).filter(|k| sat_mask >> (63 - k) & 1 == 1);
    for s in sats.iter_mut() {
        s.prn = bit.next()? + 1;
    }
    // The cell mask: which signals of which satellite; the main signal's cell index per satellite.
    let main_position = (0..32u8).filter(|k| sig_mask >> (31 - k) & 1 == 1).position(|k| k + 1 == MAIN_SIGNAL);
    let mut main_cell = [None; 64];
    let mut cells = 0usize;
    for slot in main_cell.iter_mut().take(n_sat) {
        for j in 0..n_sig {
            if r.unsigned(1)? == 1 {
                if Some(j) == main_position {
                    *slot = Some(cells);
                }
                cells += 1;
            }
        }
    }
    for s in sats.iter_mut() {
        let whole = r.unsigned(8)?;
        s.rough_ms = (whole != 255).then_some(whole as f64);
    }
    if kind.doppler() {
        for s in sats.iter_mut() {
            let info = r.unsigned(4)? as i8;
            s.channel = (c == Constellation::Glonass && info <= 13).then_some(info - 7);
        }
    }
    for s in sats.iter_mut() {
        let part = r.unsigned(10)? as f64 / 1024.0;
        s.rough_ms = s.rough_ms.map(|w| w + part);
    }
    if kind.doppler() {
        for s in sats.iter_mut() {
            let rate = r.signed(14)?;
            s.rough_rate = (rate != -8192).then_some(rate as f64);
        }
    }
    let f = kind.signals();
    let (cn0_at, rate_at, per_cell) = f.offsets();
    let start = r.at;
    let field_at = |offset_bits: usize, width: usize, cell: usize| start + offset_bits * cells + width * cell;
    // The whole signal block must be inside the frame (CRC excluded).
    if field_at(per_cell, 0, 0) > 8 * frame.len().saturating_sub(3) {
        return None;
    }
    for (s, cell) in sats.iter().zip(main_cell) {
        let Some(cell) = cell else { continue };
        let at = |offset: usize, width: usize, signed: bool| {
            let mut field = BitReader { data: frame, at: field_at(offset, width, cell) };
            if signed {
                field.signed(width)
            } else {
                field.unsigned(width).map(|v| v as i64)
            }
        };
        let fine = at(0, f.code_bits, true)?;
        let cn0 = at(cn0_at, f.cn0_bits, false)?;
        let fine_rate = if kind.doppler() { Some(at(rate_at, f.rate_bits, true)?) } else { None };
        let (Some(sat), Some(rough)) = (SatId::new(c, s.prn), s.rough_ms) else { continue };
        if fine == -(1 << (f.code_bits - 1)) {
            continue;
        }
        let rate = s.rough_rate.zip(fine_rate.filter(|f| *f != -16384)).map(|(r, f)| r + f as f64 * 1e-4);
        let channel = if c == Constellation::Glonass { s.channel } else { Some(0) };
        let obs = Observation {
            sat,
            code: (rough + fine as f64 * f.code_lsb_ms) * RANGE_MS,
            doppler: rate.zip(channel).map(|(r, ch)| -r * carrier_frequency(c, ch) / SPEED_OF_LIGHT),
            cn0: (cn0 != 0).then_some(cn0 as f64 * f.cn0_lsb),
        };
        emit(obs);
    }
    Some(MsmHeader { constellation: c, kind, time, more })
}

/// The MSM frame (`kind`) of `epoch`'s observations of constellation `c` into `out`, the
/// multiple-message flag set when `more`; `glonass_channel` gives the GLONASS channels.
/// Returns the frame length.
pub fn encode(
    c: Constellation,
    kind: MsmKind,
    epoch: &ObsEpoch,
    station: u16,
    more: bool,
    glonass_channel: &dyn Fn(SatId) -> i8,
    out: &mut [u8],
) -> Result<usize, EncodeError> {
    let mut obs: heapless::Vec<&Observation, MAX_SATS> = epoch.observations.iter().filter(|o| o.sat.constellation == c).collect();
    // Satellite data in mask order (an epoch holds each satellite once).
    obs.sort_unstable_by_key(|o| o.sat.prn);
    let payload = out.get_mut(3..).ok_or(EncodeError::BufferTooSmall)?;
    // The payload, zeroed first; its length in bits, `None` when `out` is too short.
    let payload_bits = (|| -> Option<usize> {
        payload.iter_mut().for_each(|b| *b = 0);
        let mut w = BitWriter { data: payload, at: 0 };
        let t = epoch.time;
        let ms = |seconds: f64| libm::round(seconds * 1000.0) as i64;
        let time = match c {
            Constellation::Gps | Constellation::Galileo => ms(t.tow()),
            Constellation::BeiDou => ms(t.to_bdt().1),
            Constellation::Glonass => {
                let start = glonass_day_start(t);
                let weekday = libm::floor(start.add_seconds(f64::from(-start.leap_seconds()) + 3.0 * 3600.0).tow() / 86_400.0) as i64;
                (weekday.rem_euclid(7) << 27) | ms(t.diff(start))
            }
        };
        w.put(12, i64::from(family_base(c)) + i64::from(kind.0))?;
        w.put(12, i64::from(station))?;
        w.put(30, time)?;
        w.put(1, i64::from(more))?;
        w.put(HEADER_BITS - 12 - 12 - 30 - 1, 0)?;
        let sat_mask = obs.iter().fold(0u64, |m, o| m | 1 << (64 - u32::from(o.sat.prn)));
        w.put(64, sat_mask as i64)?;
        w.put(32, 1 << (32 - u32::from(MAIN_SIGNAL)))?;
        for _ in &obs {
            w.put(1, 1)?;
        }
        // Code split into rough (whole ms + 2⁻¹⁰ ms) and fine parts; range rate into whole m/s + fine.
        let rough = |o: &Observation| libm::round(o.code / RANGE_MS * 1024.0);
        let rate = |o: &Observation| o.doppler.map(|d| -d * SPEED_OF_LIGHT / carrier_frequency(c, glonass_channel(o.sat)));
        for o in &obs {
            w.put(8, (libm::floor(rough(o) / 1024.0)).clamp(0.0, 254.0) as i64)?;
        }
        if kind.doppler() {
            for o in &obs {
                w.put(4, if c == Constellation::Glonass { i64::from(glonass_channel(o.sat)) + 7 } else { 0 })?;
            }
        }
        for o in &obs {
            w.put(10, (rough(o) as i64).rem_euclid(1024))?;
        }
        if kind.doppler() {
            for o in &obs {
                w.put(14, rate(o).map_or(-8192, |r| libm::round(r).clamp(-8191.0, 8191.0) as i64))?;
            }
        }
        let f = kind.signals();
        for o in &obs {
            let fine_ms = o.code / RANGE_MS - rough(o) / 1024.0;
            w.put(f.code_bits, libm::round(fine_ms / f.code_lsb_ms) as i64)?;
        }
        for _ in &obs {
            w.put(f.phase_bits, -(1 << (f.phase_bits - 1)))?;
        }
        for width in [f.lock_bits, 1] {
            for _ in &obs {
                w.put(width, 0)?;
            }
        }
        for o in &obs {
            w.put(f.cn0_bits, o.cn0.map_or(0, |v| libm::round(v / f.cn0_lsb).clamp(1.0, ((1 << f.cn0_bits) - 1) as f64) as i64))?;
        }
        if kind.doppler() {
            for o in &obs {
                let fine = rate(o).map(|r| r - libm::round(r).clamp(-8191.0, 8191.0));
                w.put(f.rate_bits, fine.map_or(-16384, |v| libm::round(v * 1e4).clamp(-16383.0, 16383.0) as i64))?;
            }
        }
        Some(w.at)
    })()
    .ok_or(EncodeError::BufferTooSmall)?;
    frame(payload_bits.div_ceil(8), out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn epoch() -> ObsEpoch {
        let mut e = ObsEpoch::new(GpsTime::new(2200, 345_600.5));
        for (prn, code, doppler) in [(3, 2.1e7, Some(-1234.5)), (17, 2.35e7, None), (32, 2.0e7, Some(4000.25))] {
            let sat = SatId::new(Constellation::Galileo, prn).unwrap();
            e.push(Observation { sat, code, doppler, cn0: Some(41.3) }).unwrap();
        }
        e
    }

    fn encoded(kind: MsmKind) -> std::vec::Vec<u8> {
        let mut buf = [0u8; super::super::MAX_FRAME];
        let n = encode(Constellation::Galileo, kind, &epoch(), 1, false, &|_| 0, &mut buf).unwrap();
        buf[..n].to_vec()
    }

    #[test]
    fn every_kind_round_trips_at_its_resolution() {
        for k in 4..=7 {
            let kind = MsmKind::new(k).unwrap();
            let f = encoded(kind);
            assert_eq!(classify(super::super::message_number(&f).unwrap()), Some((Constellation::Galileo, kind)));
            let header = decode_header(&f, Constellation::Galileo, kind, GpsTime::new(2200, 345_000.0)).unwrap();
            assert_eq!((header.time, header.more), (epoch().time, false));
            let mut back = ObsEpoch::EMPTY;
            read_observations(&f, &header, &mut back).unwrap();
            assert_eq!(back.observations.len(), 3);
            for (a, b) in epoch().observations.iter().zip(&back.observations) {
                assert_eq!(a.sat, b.sat);
                let step = kind.signals().code_lsb_ms * RANGE_MS;
                assert!((a.code - b.code).abs() <= step / 2.0 + 1e-9, "MSM{k}: {} vs {}", a.code, b.code);
                assert_eq!(b.doppler.is_some(), a.doppler.is_some() && kind.doppler());
            }
        }
        assert_eq!(MsmKind::new(3), None);
        assert_eq!(classify(1077), Some((Constellation::Gps, MsmKind::MSM7)));
        assert_eq!(classify(1124), Some((Constellation::BeiDou, MsmKind::MSM4)));
        assert_eq!(classify(1073), None);
    }

    #[test]
    fn truncated_or_overfull_messages_are_refused() {
        let f = encoded(MsmKind::MSM7);
        for cut in 3..f.len() - 3 {
            // The payload cut short (CRC bytes kept at the end): never a panic, never a result.
            let mut short = f[..cut].to_vec();
            short.extend_from_slice(&[0, 0, 0]);
            assert_eq!(decode_header(&short, Constellation::Galileo, MsmKind::MSM7, epoch().time), Err(RtcmError::Malformed), "cut at {cut}");
            let (mut e, header) = (ObsEpoch::EMPTY, decode_header(&f, Constellation::Galileo, MsmKind::MSM7, epoch().time).unwrap());
            assert_eq!(read_observations(&short, &header, &mut e), Err(RtcmError::Malformed));
            assert!(e.observations.is_empty(), "a malformed message adds nothing");
        }
        // 9 satellites × 8 signals = 72 cells: more than the standard allows.
        let mut wide = f.clone();
        let mask_at = 3 + (12 + 12 + 30 + 1 + 3 + 7 + 2 + 2 + 1 + 3) / 8;
        for b in &mut wide[mask_at..mask_at + 12] {
            *b = 0xFF;
        }
        assert_eq!(decode_header(&wide, Constellation::Galileo, MsmKind::MSM7, epoch().time), Err(RtcmError::Malformed));
    }

    proptest! {
        #[test]
        fn random_payloads_never_panic(body in proptest::collection::vec(any::<u8>(), 0..400), k in 4u8..=7) {
            let mut f = std::vec![0xD3, 0, 0, 0x43, 0x50];
            f.extend_from_slice(&body);
            let kind = MsmKind::new(k).unwrap();
            if let Ok(h) = decode_header(&f, Constellation::Galileo, kind, GpsTime::new(2200, 0.0)) {
                let mut e = ObsEpoch::EMPTY;
                prop_assert!(read_observations(&f, &h, &mut e).is_ok());
            }
        }
    }
}
