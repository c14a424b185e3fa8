//! What the co-processor writes per rover epoch: the result frame and NMEA GGA / RMC.
//!
//! Result frame (UBX framing, class [`RESULT_CLASS`], id [`RESULT_ID`]), little-endian:
//! week `u16`, tow `f64`, flags `u8` (bit 0 initial WLS fix, 1 reference fit (when
//! configured), 2 DLE fix, 3 single-differenced), tokens `u8`, then three ECEF positions
//! (initial, reference fit, DLE) as 3 × `f64` raw bits (NaN when absent), then per token: constellation
//! index `u8`, PRN `u8`, network flag `u8`, 0 `u8`, correction `f32`, sigma `f32` (NaN when the
//! network did not see the token).

use crate::engine::{EngineError, EpochResult};
use crate::gnss::time::GpsTime;
use crate::wire::nmea::{gga, rmc, NmeaFix};
use crate::wire::ubx;
use crate::{Vec3, MAX_SATS};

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

/// NMEA GGA and RMC of `fix` ([`crate::wire::nmea`]).
// Kept out of line: callers' stack frames stay small on the MCU.
#[inline(never)]
pub fn nmea(fix: &NmeaFix<'_>) -> heapless::String<256> {
    let mut s: heapless::String<256> = heapless::String::new();
    // Two sentences of at most 82 characters each always fit.
    let _ = gga(fix, &mut s).and_then(|()| rmc(fix, &mut s));
    s
}
