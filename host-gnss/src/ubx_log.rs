//! u-blox logs as a receiver writes them (`.ubx`, plain or gzip): UBX frames interleaved with
//! NMEA sentences and vendor messages. Read with the co-processor's own decoders
//! (`shared_model::wire`): RXM-RAWX epochs, GPS LNAV ephemerides and the ionosphere from
//! RXM-SFRBX (each ephemeris decoded when its three subframes are in, as the stream engine
//! does), plus what only the host needs: the receiver's own fixes (NAV-PVT, or NAV-SOL where
//! the receiver sends no NAV-PVT) and a base's survey-in (NAV-SVIN).
//!
//! Broadcast navigation of GLONASS, Galileo and BeiDou in RXM-SFRBX is not decoded: their
//! satellites need RINEX navigation files beside the log (they are merged), else they are
//! left out of the fix for want of an ephemeris.

use crate::error::IngestError;
use crate::rinex::nav::NavData;
use crate::rinex::obs::{ObsCounts, ObsFile};
use crate::text::read_bytes;
use shared_model::gnss::ephemeris::Ephemeris;
use shared_model::gnss::geometry::{geodetic_to_ecef, Geodetic};
use shared_model::gnss::time::GpsTime;
use shared_model::wire::framing::DecoderStats;
use shared_model::wire::lnav::{self, LnavAssembler};
use shared_model::wire::ubx::{self, Frame, FrameDecoder};
use shared_model::Vec3;
use std::collections::BTreeMap;
use std::path::Path;

/// UBX NAV-PVT: the receiver's navigation solution (geodetic).
pub const NAV_PVT: (u8, u8) = (0x01, 0x07);
/// UBX NAV-SOL: the receiver's navigation solution (ECEF, older receivers).
pub const NAV_SOL: (u8, u8) = (0x01, 0x06);
/// UBX NAV-SVIN: a base's survey-in (mean position).
pub const NAV_SVIN: (u8, u8) = (0x01, 0x3B);

/// Decoder buffer: twice the largest RAWX frame of 255 measurements.
const BUFFER: usize = 16_384;

/// The receiver's own fix of one epoch (NAV-PVT or NAV-SOL with a 3D fix flagged valid).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReceiverFix {
    /// Time of the fix (GPST; NAV-PVT's week from the nearest RAWX epoch).
    pub time: GpsTime,
    /// ECEF position (m).
    pub pos: Vec3,
    /// Satellites the receiver used.
    pub satellites: u8,
}

/// Everything read from a u-blox log.
#[derive(Debug, Clone)]
pub struct UbxLog {
    /// One epoch per RXM-RAWX frame, in log order (`version` 0: not RINEX).
    pub obs: ObsFile,
    /// GPS LNAV ephemerides (each issue once per satellite) and the latest ionosphere page.
    pub nav: NavData,
    /// The receiver's own fixes, in log order: NAV-PVT, or NAV-SOL when the log has no NAV-PVT.
    pub receiver_fixes: Vec<ReceiverFix>,
    /// The mean position of the last valid NAV-SVIN (else the last with observations).
    pub survey_in: Option<Vec3>,
    /// What the frame decoder verified and dropped (NMEA and vendor bytes count as skipped).
    pub frames: DecoderStats,
    /// Verified RXM-RAWX frames whose content was refused (truncated, time out of range).
    pub refused_rawx: usize,
    /// Verified frames per (class, id).
    pub messages: BTreeMap<(u8, u8), usize>,
}

/// Whether `path` names a u-blox log (`.ubx` or `.ubx.gz`, any case).
pub fn is_ubx_log(path: &Path) -> bool {
    let name = path.file_name().map(|n| n.to_string_lossy().to_ascii_lowercase()).unwrap_or_default();
    name.ends_with(".ubx") || name.ends_with(".ubx.gz")
}

fn u32_at(p: &[u8], at: usize) -> Option<u32> {
    Some(u32::from_le_bytes(p.get(at..at + 4)?.try_into().ok()?))
}

fn i32_at(p: &[u8], at: usize) -> Option<i32> {
    Some(i32::from_le_bytes(p.get(at..at + 4)?.try_into().ok()?))
}

/// NAV-PVT (92 bytes, protocol 15 on): iTOW (ms), fix type 3 (3D) or 4 (GNSS + dead
/// reckoning) with gnssFixOK → (iTOW, ECEF, satellites).
fn nav_pvt(p: &[u8]) -> Option<(u32, Vec3, u8)> {
    if p.len() != 92 || !matches!(p[20], 3 | 4) || p[21] & 1 == 0 {
        return None;
    }
    let deg = |at: usize| i32_at(p, at).map(|v| (f64::from(v) * 1e-7).to_radians());
    let g = Geodetic { lon: deg(24)?, lat: deg(28)?, height: f64::from(i32_at(p, 32)?) * 1e-3 };
    Some((u32_at(p, 0)?, geodetic_to_ecef(&g), p[23]))
}

/// NAV-SOL (52 bytes): a valid 3D fix with its GPS week → (time, ECEF, satellites).
fn nav_sol(p: &[u8]) -> Option<(GpsTime, Vec3, u8)> {
    if p.len() != 52 || !matches!(p[10], 3 | 4) || p[11] & 1 == 0 {
        return None;
    }
    let tow = f64::from(u32_at(p, 0)?) * 1e-3 + f64::from(i32_at(p, 4)?) * 1e-9;
    let week = i16::from_le_bytes([p[8], p[9]]);
    let cm = |at: usize| i32_at(p, at).map(|v| f64::from(v) * 1e-2);
    Some((GpsTime::new(i32::from(week), tow), Vec3::new(cm(12)?, cm(16)?, cm(20)?), p[47]))
}

/// NAV-SVIN (40 bytes) → (mean ECEF with its 0.1 mm parts, valid flag, observations used).
fn nav_svin(p: &[u8]) -> Option<(Vec3, bool, u32)> {
    if p.len() != 40 {
        return None;
    }
    let axis = |at: usize, hp: usize| Some(f64::from(i32_at(p, at)?) * 1e-2 + f64::from(p[hp] as i8) * 1e-4);
    Some((Vec3::new(axis(12, 24)?, axis(16, 25)?, axis(20, 26)?), p[36] == 1, u32_at(p, 32)?))
}

/// Reads `bytes` of a u-blox log (the decoding of [`read_ubx_log`], which adds the file).
pub fn parse_ubx_log(bytes: &[u8]) -> UbxLog {
    let mut decoder: Box<FrameDecoder<BUFFER>> = Box::new(FrameDecoder::new());
    let mut assembler = LnavAssembler::new();
    let mut log = UbxLog {
        obs: ObsFile { version: 0.0, epochs: Vec::new(), approx_position: None, counts: ObsCounts::default() },
        nav: NavData::default(),
        receiver_fixes: Vec::new(),
        survey_in: None,
        frames: DecoderStats::default(),
        refused_rawx: 0,
        messages: BTreeMap::new(),
    };
    // NAV-PVT gives a time of week only: its week comes from the nearest RAWX epoch.
    let mut pvt: Vec<(usize, u32, Vec3, u8)> = Vec::new();
    let mut sol: Vec<ReceiverFix> = Vec::new();
    let mut survey: Option<(Vec3, bool)> = None;
    decoder.decode_all(bytes, |frame| {
        let f = Frame::of(frame);
        *log.messages.entry((f.class, f.id)).or_default() += 1;
        match (f.class, f.id) {
            ubx::RXM_RAWX => match ubx::parse_rawx(f.payload) {
                Ok(epoch) => {
                    assembler.take_complete(epoch.time, |k| {
                        let e = Ephemeris::Kepler(k);
                        if !log.nav.ephemerides.contains(&e) {
                            log.nav.ephemerides.push(e);
                        }
                    });
                    log.obs.epochs.push(epoch);
                }
                Err(_) => log.refused_rawx += 1,
            },
            ubx::RXM_SFRBX => {
                if let Some((prn, words)) = ubx::parse_gps_sfrbx(f.payload) {
                    match lnav::decode_ionosphere(&words) {
                        Some(k) => log.nav.klobuchar = Some(k),
                        None => assembler.push(prn, &words),
                    }
                }
            }
            NAV_PVT => pvt.extend(nav_pvt(f.payload).map(|(itow, pos, n)| (log.obs.epochs.len(), itow, pos, n))),
            NAV_SOL => sol.extend(nav_sol(f.payload).map(|(time, pos, satellites)| ReceiverFix { time, pos, satellites })),
            NAV_SVIN => {
                if let Some((pos, valid, _)) = nav_svin(f.payload).filter(|(_, _, observations)| *observations > 0) {
                    if valid || !survey.is_some_and(|(_, v)| v) {
                        survey = Some((pos, valid));
                    }
                }
            }
            _ => {}
        }
    });
    log.frames = decoder.stats();
    log.survey_in = survey.map(|(p, _)| p);
    let epochs = &log.obs.epochs;
    log.receiver_fixes = if pvt.is_empty() {
        sol
    } else {
        pvt.into_iter()
            .filter_map(|(after, itow, pos, satellites)| {
                let reference = epochs.get(after.saturating_sub(1)).or(epochs.first())?.time;
                Some(ReceiverFix { time: GpsTime::new(reference.week(), f64::from(itow) * 1e-3).nearest_to(reference), pos, satellites })
            })
            .collect()
    };
    log
}

/// Reads a u-blox log; an error when it cannot be read or holds no RXM-RAWX epoch (the
/// receiver was not configured to output raw measurements).
pub fn read_ubx_log(path: &Path) -> Result<UbxLog, IngestError> {
    let log = parse_ubx_log(&read_bytes(path)?);
    if log.obs.epochs.is_empty() {
        let what = if log.frames.frames == 0 {
            "no UBX frames".to_string()
        } else {
            format!("{} UBX frames, none of them an RXM-RAWX measurement epoch (enable RXM-RAWX output on the receiver)", log.frames.frames)
        };
        return Err(IngestError::file(path, what));
    }
    Ok(log)
}
