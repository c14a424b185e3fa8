//! What the co-processor writes per rover epoch: the result frame and NMEA GGA / RMC.
//!
//! Result frame (UBX framing, class [`RESULT_CLASS`], id [`RESULT_ID`]), little-endian:
//! week `u16`, tow `f64`, flags `u8` (bit 0 initial WLS fix, 1 reference fit (when
//! configured), 2 DLE fix, 3 single-differenced), tokens `u8`, then three ECEF positions
//! (initial, reference fit, DLE) as 3 × `f64` raw bits (NaN when absent), then per token: constellation
//! index `u8`, PRN `u8`, network flag `u8`, 0 `u8`, correction `f32`, sigma `f32` (NaN when the
//! network did not see the token).

use crate::engine::{EngineError, EpochResult};
use crate::gnss::geometry::ecef_to_geodetic;
use crate::gnss::time::GpsTime;
use crate::wire::ubx;
use crate::{Vec3, MAX_SATS};
use core::fmt::Write as _;

/// UBX class and id of the result frame.
pub const RESULT_CLASS: u8 = 0x7E;
/// UBX id of the result frame.
pub const RESULT_ID: u8 = 0x01;
/// Bytes per token in the result frame.
const TOKEN_BYTES: usize = 12;
/// Largest result frame.
pub const MAX_RESULT_FRAME: usize = 6 + 12 + 72 + MAX_SATS * TOKEN_BYTES + 2;

fn put(out: &mut heapless::Vec<u8, MAX_RESULT_FRAME>, bytes: &[u8]) {
    let _ = out.extend_from_slice(bytes);
}

/// The result frame of one epoch.
// Kept out of line: callers' stack frames stay small on the MCU.
#[inline(never)]
pub fn result_frame(tag: GpsTime, r: Result<&EpochResult, &EngineError>) -> heapless::Vec<u8, MAX_RESULT_FRAME> {
    let mut f: heapless::Vec<u8, MAX_RESULT_FRAME> = heapless::Vec::new();
    put(&mut f, &ubx::SYNC);
    put(&mut f, &[RESULT_CLASS, RESULT_ID, 0, 0]);
    put(&mut f, &(tag.week().clamp(0, i32::from(u16::MAX)) as u16).to_le_bytes());
    put(&mut f, &tag.tow().to_le_bytes());
    let nan = Vec3::new(f64::NAN, f64::NAN, f64::NAN);
    let (flags, n, positions) = match r {
        Ok(e) => {
            let sd = e.initial.epoch.mode == crate::fix::initial::Mode::SingleDifferenced;
            let reference = e.reference_fit.as_ref().and_then(|b| b.as_ref().ok());
            let flags = 1 | u8::from(reference.is_some()) << 1 | u8::from(e.dle.is_ok()) << 2 | u8::from(sd) << 3;
            (flags, e.tokens.len(), [e.initial.pvt.pos, reference.map_or(nan, |p| p.pos), e.dle.as_ref().map_or(nan, |p| p.pos)])
        }
        Err(_) => (0, 0, [nan; 3]),
    };
    put(&mut f, &[flags, n as u8]);
    for p in positions {
        for v in [p.x, p.y, p.z] {
            put(&mut f, &v.to_le_bytes());
        }
    }
    if let Ok(e) = r {
        for (t, p) in e.tokens.iter().zip(&e.predictions) {
            put(&mut f, &[t.sat.constellation as u8, t.sat.prn, u8::from(p.is_some()), 0]);
            put(&mut f, &p.map_or(f32::NAN, |p| p.correction_m).to_le_bytes());
            put(&mut f, &p.map_or(f32::NAN, |p| p.sigma_m).to_le_bytes());
        }
    }
    let length = (f.len() - 6) as u16;
    if let Some(len) = f.get_mut(4..6) {
        len.copy_from_slice(&length.to_le_bytes());
    }
    let ck = ubx::checksum(f.get(2..).unwrap_or(&[]));
    put(&mut f, &ck);
    f
}

/// A DOP as NMEA writes it: one decimal, empty when unknown, at most 99.9.
struct Dop(Option<f64>);

impl core::fmt::Display for Dop {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self.0 {
            Some(d) if d.is_finite() => write!(f, "{:.1}", d.clamp(0.0, 99.9)),
            _ => Ok(()),
        }
    }
}

/// NMEA `$GPGGA` and `$GPRMC` sentences of a position at `tag` (UTC from GPS time), with the
/// fix's HDOP (an empty field without one).
// Kept out of line: callers' stack frames stay small on the MCU.
#[inline(never)]
pub fn nmea(tag: GpsTime, pos: &Vec3, satellites: usize, hdop: Option<f64>) -> heapless::String<256> {
    let mut s: heapless::String<256> = heapless::String::new();
    let utc = tag.add_seconds(-f64::from(tag.leap_seconds())).to_calendar();
    let g = ecef_to_geodetic(pos);
    let (lat, lon) = (g.lat.to_degrees(), g.lon.to_degrees());
    let angle = |v: f64, width: usize| {
        let a = libm::fabs(v);
        let deg = libm::floor(a);
        (deg as u32, (a - deg) * 60.0, width)
    };
    let (ld, lm, _) = angle(lat, 2);
    let (od, om, _) = angle(lon, 3);
    let (ns, ew) = (if lat >= 0.0 { 'N' } else { 'S' }, if lon >= 0.0 { 'E' } else { 'W' });
    let time = (utc.hour, utc.minute, utc.second);
    let mut sentence = |body: &dyn Fn(&mut heapless::String<128>) -> core::fmt::Result| {
        let mut b: heapless::String<128> = heapless::String::new();
        if body(&mut b).is_ok() {
            let ck = b.bytes().fold(0u8, |c, x| c ^ x);
            let _ = write!(s, "${b}*{ck:02X}\r\n");
        }
    };
    sentence(&|b| {
        write!(
            b,
            "GPGGA,{:02}{:02}{:05.2},{ld:02}{lm:08.5},{ns},{od:03}{om:08.5},{ew},1,{satellites:02},{},{:.2},M,0.0,M,,",
            time.0,
            time.1,
            time.2,
            Dop(hdop),
            g.height
        )
    });
    sentence(&|b| {
        write!(
            b,
            "GPRMC,{:02}{:02}{:05.2},A,{ld:02}{lm:08.5},{ns},{od:03}{om:08.5},{ew},0.0,0.0,{:02}{:02}{:02},,,A",
            time.0,
            time.1,
            time.2,
            utc.day,
            utc.month,
            utc.year.rem_euclid(100)
        )
    });
    s
}
