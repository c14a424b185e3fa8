//! u-blox UBX framing and the RXM-RAWX raw-measurement message, for the co-processor's rover
//! link and the host's stream replay.
//!
//! Frame: `0xB5 0x62`, class, id, little-endian payload length, payload, and the 8-bit
//! Fletcher checksum (CK_A, CK_B) over class, id, length and payload; decoded by the streaming
//! [`crate::wire::framing::FrameDecoder`] (resynchronization after garbage, corrupt or truncated
//! frames; never panics).

use crate::gnss::observables::{plausible_code, ObsEpoch, Observation};
use crate::gnss::satellite::{Constellation, SatId};
use crate::gnss::time::GpsTime;
use crate::wire::framing::{self, Protocol};
use crate::wire::EncodeError;

/// UBX sync characters.
pub const SYNC: [u8; 2] = [0xB5, 0x62];
/// RXM class and RAWX id.
pub const RXM_RAWX: (u8, u8) = (0x02, 0x15);
/// RXM class and SFRBX id (broadcast navigation subframes).
pub const RXM_SFRBX: (u8, u8) = (0x02, 0x13);
/// Bytes of the RAWX header and of each measurement block.
const RAWX_HEADER: usize = 16;
const RAWX_MEAS: usize = 32;

/// The Fletcher sums after one more byte: `[a, b]`, `a` the byte sum, `b` the sum of `a`.
const fn fletcher(sums: [u8; 2], byte: u8) -> [u8; 2] {
    let a = sums[0].wrapping_add(byte);
    [a, sums[1].wrapping_add(a)]
}

/// The checksum of class, id, length and payload.
pub fn checksum(bytes: &[u8]) -> [u8; 2] {
    bytes.iter().fold([0, 0], |sums, &b| fletcher(sums, b))
}

/// The UBX framing for [`FrameDecoder`].
#[derive(Debug, Clone, Copy, Default)]
pub struct Ubx;

impl Protocol for Ubx {
    const SYNC: &'static [u8] = &SYNC;
    const HEADER: usize = 6;
    fn frame_len(header: &[u8]) -> usize {
        let length = header.get(4..6).and_then(|b| <[u8; 2]>::try_from(b).ok()).map_or(0, |b| usize::from(u16::from_le_bytes(b)));
        6 + length + 2
    }
    /// The running Fletcher sums of the stream.
    type Digest = [u8; 2];
    const EMPTY: [u8; 2] = [0, 0];
    #[inline(always)]
    fn step([a, b]: [u8; 2], byte: u8) -> [u8; 2] {
        let a = a.wrapping_add(byte);
        [a, b.wrapping_add(a)]
    }
    const CHECKED_FROM: usize = 2;
    const TRAILER: usize = 2;
    /// The checksum over bytes `2..n − 2` from the running sums `s` before and `e` after them:
    /// `a = e.a − s.a` and `b = e.b − s.b − (n − 4)·s.a` (mod 256).
    #[inline(always)]
    fn verify(n: usize, [sa, sb]: [u8; 2], [ea, eb]: [u8; 2], [ck_a, ck_b]: [u8; 2]) -> bool {
        let span = n.wrapping_sub(4) as u8; // mod 256 on purpose
        n >= 8 && ck_a == ea.wrapping_sub(sa) && ck_b == eb.wrapping_sub(sb).wrapping_sub(span.wrapping_mul(sa))
    }
}

/// Streaming UBX frame decoder with an `N`-byte buffer.
pub type FrameDecoder<const N: usize> = framing::FrameDecoder<Ubx, N>;

/// A verified frame: class, id and payload.
#[derive(Debug, PartialEq, Eq)]
pub struct Frame<'a> {
    /// Message class.
    pub class: u8,
    /// Message id.
    pub id: u8,
    /// Payload.
    pub payload: &'a [u8],
}

impl<'a> Frame<'a> {
    /// The fields of a whole verified frame (as [`FrameDecoder::next_frame`] returns it).
    pub fn of(frame: &'a [u8]) -> Frame<'a> {
        let at = |i: usize| frame.get(i).copied().unwrap_or(0);
        Frame { class: at(2), id: at(3), payload: frame.get(6..frame.len().saturating_sub(2)).unwrap_or(&[]) }
    }
}

/// Why a RAWX payload was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RawxError {
    /// Shorter than its header, or than its announced measurements.
    Truncated,
    /// Time fields out of range.
    BadTime,
}

fn f64_at(p: &[u8], at: usize) -> Option<f64> {
    let b: [u8; 8] = p.get(at..at + 8)?.try_into().ok()?;
    Some(f64::from_le_bytes(b))
}

fn f32_at(p: &[u8], at: usize) -> Option<f32> {
    let b: [u8; 4] = p.get(at..at + 4)?.try_into().ok()?;
    Some(f32::from_le_bytes(b))
}

/// UBX gnssId and the main-signal sigIds DLE-PVT uses.
fn main_signal(gnss_id: u8, sig_id: u8) -> Option<Constellation> {
    match (gnss_id, sig_id) {
        (0, 0) => Some(Constellation::Gps),              // L1 C/A
        (2, 0) | (2, 1) => Some(Constellation::Galileo), // E1 C / E1 B
        (3, 0) | (3, 1) => Some(Constellation::BeiDou),  // B1I D1 / D2
        (6, 0) => Some(Constellation::Glonass),          // L1OF
        _ => None,
    }
}

/// Parses an RXM-RAWX payload into an epoch: main-frequency measurements with a valid
/// pseudorange (trkStat bit 0); Doppler and C/N0 as reported. Other signals are left out.
pub fn parse_rawx(p: &[u8]) -> Result<ObsEpoch, RawxError> {
    let mut epoch = ObsEpoch::EMPTY;
    parse_rawx_into(p, &mut epoch).map(|()| epoch)
}

/// [`parse_rawx`] written into `epoch` (no stack copy on the MCU); `epoch` holds nothing
/// meaningful after an error.
pub fn parse_rawx_into(p: &[u8], epoch: &mut ObsEpoch) -> Result<(), RawxError> {
    let tow = f64_at(p, 0).ok_or(RawxError::Truncated)?;
    let week = u16::from_le_bytes([*p.get(8).ok_or(RawxError::Truncated)?, *p.get(9).ok_or(RawxError::Truncated)?]);
    let n = usize::from(*p.get(11).ok_or(RawxError::Truncated)?);
    if p.len() < RAWX_HEADER + n * RAWX_MEAS {
        return Err(RawxError::Truncated);
    }
    if !(tow.is_finite() && (0.0..604_800.0).contains(&tow)) {
        return Err(RawxError::BadTime);
    }
    epoch.restart(GpsTime::new(i32::from(week), tow));
    for k in 0..n {
        let m = p.get(RAWX_HEADER + k * RAWX_MEAS..RAWX_HEADER + (k + 1) * RAWX_MEAS).ok_or(RawxError::Truncated)?;
        let at = |i: usize| m.get(i).copied().unwrap_or(0);
        let (gnss, sv, sig, cno, trk) = (at(20), at(21), at(22), at(26), at(30));
        let Some(c) = main_signal(gnss, sig) else { continue };
        let Some(sat) = SatId::new(c, sv) else { continue };
        let (Some(code), Some(doppler)) = (f64_at(m, 0), f32_at(m, 16)) else { continue };
        if trk & 1 == 0 {
            continue;
        }
        if !plausible_code(code) {
            // A checksum-valid frame with a physically impossible pseudorange: damaged or
            // hostile data, counted.
            epoch.implausible = epoch.implausible.saturating_add(1);
            continue;
        }
        let doppler = Some(f64::from(doppler)).filter(|d| d.is_finite() && *d != 0.0);
        let cn0 = Some(f64::from(cno)).filter(|c| *c > 0.0);
        // A full epoch is a receiver fault, not a reason to stop: keep what fits (the rest is
        // counted in `epoch.dropped`).
        let _ = epoch.push(Observation { sat, code, doppler, cn0 });
    }
    Ok(())
}

fn gnss_id(c: Constellation) -> u8 {
    match c {
        Constellation::Gps => 0,
        Constellation::Galileo => 2,
        Constellation::BeiDou => 3,
        Constellation::Glonass => 6,
    }
}

/// Copies `bytes` into `out` at `at`; `None` when they do not fit.
fn put(out: &mut [u8], at: usize, bytes: &[u8]) -> Option<()> {
    out.get_mut(at..at + bytes.len())?.copy_from_slice(bytes);
    Some(())
}

/// Writes the UBX RXM-RAWX frame of `epoch` into `out`; returns its length. GLONASS frequency
/// numbers come from `glonass_channel` (−7..6).
pub fn encode_rawx(epoch: &ObsEpoch, glonass_channel: &dyn Fn(SatId) -> i8, out: &mut [u8]) -> Result<usize, EncodeError> {
    let n = u8::try_from(epoch.observations.len()).map_err(|_| EncodeError::Unrepresentable("more than 255 measurements"))?;
    let length = RAWX_HEADER + usize::from(n) * RAWX_MEAS;
    let total = 6 + length + 2;
    write_rawx(epoch, n, length, glonass_channel, out.get_mut(..total).ok_or(EncodeError::BufferTooSmall)?).ok_or(EncodeError::BufferTooSmall)?;
    Ok(total)
}

/// The RAWX frame of `epoch`'s `n` measurements (payload `length` bytes) into `frame`, which
/// is exactly the frame's size.
fn write_rawx(epoch: &ObsEpoch, n: u8, length: usize, glonass_channel: &dyn Fn(SatId) -> i8, frame: &mut [u8]) -> Option<()> {
    frame.fill(0);
    put(frame, 0, &SYNC)?;
    put(frame, 2, &[RXM_RAWX.0, RXM_RAWX.1])?;
    put(frame, 4, &(length as u16).to_le_bytes())?;
    put(frame, 6, &epoch.time.tow().to_le_bytes())?;
    put(frame, 14, &(epoch.time.week().clamp(0, i32::from(u16::MAX)) as u16).to_le_bytes())?;
    // leapS, numMeas, recStat (leap seconds valid), version.
    put(frame, 16, &[epoch.time.leap_seconds() as u8, n, 0x01, 0x01])?;
    for (k, o) in epoch.observations.iter().enumerate() {
        let m = 6 + RAWX_HEADER + k * RAWX_MEAS;
        put(frame, m, &o.code.to_le_bytes())?;
        put(frame, m + 16, &(o.doppler.unwrap_or(0.0) as f32).to_le_bytes())?;
        let freq = (glonass_channel(o.sat) + 7) as u8;
        put(frame, m + 20, &[gnss_id(o.sat.constellation), o.sat.prn, 0, freq])?;
        put(frame, m + 26, &[o.cn0.map_or(0.0, |c| libm::round(c).clamp(0.0, 255.0)) as u8])?;
        put(frame, m + 30, &[0x01])?; // trkStat: pseudorange valid
    }
    let ck = checksum(frame.get(2..6 + length)?);
    put(frame, 6 + length, &ck)
}

/// A GPS L1 C/A subframe from an RXM-SFRBX payload: PRN and the ten words; `None` for other
/// signals or a payload of another length.
pub fn parse_gps_sfrbx(p: &[u8]) -> Option<(u8, crate::wire::lnav::Subframe)> {
    let (gnss, sv, words) = (*p.first()?, *p.get(1)?, *p.get(4)?);
    if gnss != 0 || words != 10 || p.len() != 8 + 40 {
        return None;
    }
    let mut s = [0u32; 10];
    for (k, w) in s.iter_mut().enumerate() {
        *w = u32::from_le_bytes(p.get(8 + 4 * k..12 + 4 * k)?.try_into().ok()?);
    }
    Some((sv, s))
}

/// The RXM-SFRBX frame of a GPS subframe into `out`; returns its length.
pub fn encode_gps_sfrbx(prn: u8, s: &crate::wire::lnav::Subframe, out: &mut [u8]) -> Result<usize, EncodeError> {
    let length = 8 + 40;
    let frame = out.get_mut(..6 + length + 2).ok_or(EncodeError::BufferTooSmall)?;
    frame.fill(0);
    let written = (|| {
        put(frame, 0, &SYNC)?;
        put(frame, 2, &[RXM_SFRBX.0, RXM_SFRBX.1])?;
        put(frame, 4, &(length as u16).to_le_bytes())?;
        put(frame, 6, &[0, prn, 0, 0, 10, 0, 0x02, 0])?;
        for (k, w) in s.iter().enumerate() {
            put(frame, 14 + 4 * k, &w.to_le_bytes())?;
        }
        let ck = checksum(frame.get(2..6 + length)?);
        put(frame, 6 + length, &ck)
    })();
    written.map(|()| 6 + length + 2).ok_or(EncodeError::BufferTooSmall)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn epoch() -> ObsEpoch {
        let mut e = ObsEpoch::new(GpsTime::new(2114, 5783.994));
        for (c, prn, cn0) in
            [(Constellation::Gps, 24, 40.0), (Constellation::BeiDou, 20, 50.0), (Constellation::Glonass, 7, 33.0), (Constellation::Galileo, 3, 45.0)]
        {
            let sat = SatId::new(c, prn).unwrap();
            e.push(Observation { sat, code: 21_710_986.981 + f64::from(prn), doppler: Some(-1528.782), cn0: Some(cn0) }).unwrap();
        }
        e
    }

    fn frame_of(e: &ObsEpoch) -> std::vec::Vec<u8> {
        let mut buf = [0u8; 2048];
        let n = encode_rawx(e, &|_| 1, &mut buf).unwrap();
        buf[..n].to_vec()
    }

    #[test]
    fn checksum_of_a_known_frame() {
        // UBX-MON-VER poll: B5 62 0A 04 00 00 → CK 0E 34.
        assert_eq!(checksum(&[0x0A, 0x04, 0x00, 0x00]), [0x0E, 0x34]);
    }

    #[test]
    fn rawx_round_trip_through_the_decoder() {
        let e = epoch();
        let bytes = frame_of(&e);
        let mut d = FrameDecoder::<1024>::new();
        assert_eq!(d.push(&bytes), bytes.len());
        let f = Frame::of(d.next_frame().unwrap());
        assert_eq!((f.class, f.id), RXM_RAWX);
        let back = parse_rawx(f.payload).unwrap();
        assert_eq!(back.time, e.time);
        assert_eq!(back.observations.len(), 4);
        for (a, b) in back.observations.iter().zip(&e.observations) {
            assert_eq!((a.sat, a.code, a.cn0), (b.sat, b.code, b.cn0));
            assert_eq!(a.doppler, Some(f64::from(-1528.782f32)));
        }
        assert!(d.next_frame().is_none());
    }

    #[test]
    fn encoders_say_why_they_wrote_nothing() {
        let e = epoch();
        let n = frame_of(&e).len();
        let mut buf = [0u8; 2048];
        assert_eq!(encode_rawx(&e, &|_| 1, &mut buf[..n - 1]), Err(EncodeError::BufferTooSmall));
        assert_eq!(encode_rawx(&e, &|_| 1, &mut buf[..n]), Ok(n));
        assert_eq!(encode_gps_sfrbx(1, &[0; 10], &mut buf[..55]), Err(EncodeError::BufferTooSmall));
        assert_eq!(encode_gps_sfrbx(1, &[0; 10], &mut buf), Ok(56));
    }

    #[test]
    fn measurements_beyond_capacity_are_counted_not_kept() {
        let mut e = ObsEpoch::new(GpsTime::new(2114, 100.0));
        for prn in 1..=32 {
            for c in [Constellation::Gps, Constellation::BeiDou] {
                e.push(Observation { sat: SatId::new(c, prn).unwrap(), code: 2.2e7, doppler: Some(-100.0), cn0: Some(40.0) }).unwrap();
            }
        }
        let mut buf = [0u8; 4096];
        let n = encode_rawx(&e, &|_| 1, &mut buf).unwrap();
        let bytes = &buf[..n];
        let mut payload = bytes[6..bytes.len() - 2].to_vec();
        let block = payload[RAWX_HEADER..RAWX_HEADER + RAWX_MEAS].to_vec();
        for prn in 1..=6 {
            let mut b = block.clone();
            (b[20], b[21]) = (gnss_id(Constellation::Galileo), prn);
            payload.extend_from_slice(&b);
        }
        payload[11] = 70;
        let back = parse_rawx(&payload).unwrap();
        assert_eq!((back.observations.len(), back.dropped), (64, 6));
        assert_eq!(parse_rawx(&bytes[6..bytes.len() - 2]).unwrap().dropped, 0);
    }

    #[test]
    fn garbage_flipped_bits_and_truncation_are_survived() {
        let good = frame_of(&epoch());
        let mut corrupt = good.clone();
        corrupt[40] ^= 0x04;
        let mut stream = std::vec::Vec::new();
        stream.extend_from_slice(&[0x00, 0xB5, 0x13, 0xB5]);
        stream.extend_from_slice(&corrupt);
        stream.extend_from_slice(&good[..30]); // truncated frame
        stream.extend_from_slice(&[0xFF; 7]);
        stream.extend_from_slice(&good);
        let mut d = FrameDecoder::<1024>::new();
        let mut found = 0;
        let mut rest: &[u8] = &stream;
        while !rest.is_empty() {
            let n = d.push(&rest[..rest.len().min(37)]);
            rest = &rest[n..];
            while let Some(f) = d.next_frame() {
                assert_eq!(parse_rawx(Frame::of(f).payload).unwrap().observations.len(), 4);
                found += 1;
            }
        }
        assert_eq!(found, 1, "only the intact frame comes out");
        assert!(d.stats().bad_checksum >= 1 && d.stats().skipped_bytes > 0);
        assert_eq!(parse_rawx(&[0u8; 10]), Err(RawxError::Truncated));
    }

    proptest! {
        #[test]
        fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..3000)) {
            let mut d = FrameDecoder::<512>::new();
            let mut rest: &[u8] = &bytes;
            while !rest.is_empty() {
                let n = d.push(rest);
                rest = &rest[n..];
                while let Some(f) = d.next_frame() {
                    let _ = parse_rawx(Frame::of(f).payload);
                }
                if n == 0 && d.next_frame().is_none() {
                    break;
                }
            }
        }
    }
}
