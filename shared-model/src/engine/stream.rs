//! The co-processor's job on byte streams: the rover's UBX (RXM-RAWX measurements, RXM-SFRBX
//! GPS LNAV ephemerides) and the base's RTCM 3
//! (MSM4-7 observations, station position, ephemerides) in, one result frame and NMEA GGA/RMC
//! per rover epoch out. The host and the firmware run this same code, so their outputs can
//! be compared byte for byte.
//!
//! Order rule (deterministic): before a rover epoch at `t` is solved, the base stream is read
//! until it has delivered a complete epoch at `t` or later (or ended); the base epoch used is
//! the complete one nearest `t` within [`MAX_BASE_AGE_S`] (the epoch driver's choice among the
//! latest two, [`crate::engine::driver::BaseCandidates`]). SD when the station position is
//! known, else UD with the Klobuchar coefficients of the rover's latest GPS ionosphere page
//! (LNAV subframe 4 page 18; RTCM does not carry them), the default set before one arrives.
//! Ephemerides: the latest received per satellite. Both receivers' millisecond clock jumps
//! are repaired as in the host's runs: the rover's by the engine's epoch driver, the base's
//! as each base epoch completes.
//!
//! Result frame (UBX framing, class [`RESULT_CLASS`], id [`RESULT_ID`]), little-endian:
//! week `u16`, tow `f64`, flags `u8` (bit 0 initial WLS fix, 1 reference baseline fix (when
//! configured),
//! 2 DLE fix, 3 single-differenced), tokens `u8`, then three ECEF positions (initial,
//! baseline, DLE) as 3 × `f64` raw bits (NaN when absent), then per token: constellation
//! index `u8`, PRN `u8`, network flag `u8`, 0 `u8`, correction `f32`, sigma `f32` (NaN when the
//! network did not see the token).

use crate::gnss::atmosphere::Klobuchar;
use crate::gnss::clock_jump::ClockJumpRepair;
use crate::engine::driver::BaseCandidates;
use crate::engine::{Engine, EngineError, EpochResult, Network};
use crate::gnss::ephemeris::Ephemeris;
use crate::gnss::geometry::ecef_to_geodetic;
use crate::wire::lnav::LnavAssembler;
use crate::gnss::observables::ObsEpoch;
use crate::wire::rtcm::{self, msm, BaseMessage, MsmHeader};
use crate::gnss::time::GpsTime;
use crate::wire::ubx::{self, Frame};
use crate::{Vec3, MAX_SATS};
use core::fmt::Write as _;
use embedded_io::{Read, Write};

/// Rover decoder buffer (a RAWX frame of 64 measurements is 2 072 bytes).
pub const ROVER_BUFFER: usize = 4096;
/// Base decoder buffer (one RTCM frame is at most 1 029 bytes).
pub const BASE_BUFFER: usize = 2 * rtcm::MAX_FRAME;
/// Ephemerides held (one per satellite).
pub const MAX_EPHEMERIDES: usize = 64;
pub use crate::engine::driver::MAX_BASE_AGE_S;
/// UBX class and id of the result frame.
pub const RESULT_CLASS: u8 = 0x7E;
/// UBX id of the result frame.
pub const RESULT_ID: u8 = 0x01;
/// Bytes per token in the result frame.
const TOKEN_BYTES: usize = 12;
/// Largest result frame.
pub const MAX_RESULT_FRAME: usize = 6 + 12 + 72 + MAX_SATS * TOKEN_BYTES + 2;

/// Base epochs held: the one being built and the two latest complete ones.
const BASE_SLOTS: usize = 3;

/// What the base stream delivered so far. Base epochs live in fixed slots and are built in
/// place (no epoch is copied on the MCU's stack).
#[derive(Debug)]
struct BaseState {
    ephemerides: heapless::Vec<Ephemeris, MAX_EPHEMERIDES>,
    station: Option<Vec3>,
    slots: [ObsEpoch; BASE_SLOTS],
    /// Slot indices: the epoch being built, the latest and the previous complete epoch.
    building: Option<usize>,
    latest: Option<usize>,
    previous: Option<usize>,
    ended: bool,
    clock: ClockJumpRepair,
    /// Observations of completed base epochs that did not fit.
    dropped_observations: u32,
    /// Ephemerides that gave way to newer ones of other satellites (table full).
    evicted_ephemerides: u32,
}

impl BaseState {
    const fn new() -> Self {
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
        }
    }

    fn store_ephemeris(&mut self, e: Ephemeris) {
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

    /// The epoch being built becomes the latest complete one.
    fn complete(&mut self) {
        let Some(b) = self.building.take() else { return };
        if let Some(epoch) = self.slots.get_mut(b) {
            self.clock.repair(epoch);
            self.dropped_observations = self.dropped_observations.saturating_add(u32::from(epoch.dropped));
        }
        self.previous = self.latest.replace(b);
    }

    /// Places the observations of the MSM in `frame` (its `header` decoded) in the epoch of
    /// its time; the epoch is complete when the message says it is the last one.
    // Kept out of line: callers' stack frames stay small on the MCU.
    #[inline(never)]
    fn add_observations(&mut self, header: &MsmHeader, frame: &[u8]) -> Result<(), rtcm::RtcmError> {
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

    fn latest_time(&self) -> Option<GpsTime> {
        self.epoch(self.latest).map(|e| e.time)
    }

    /// What a rover epoch may difference against: the latest two complete epochs, when the
    /// station position is known.
    fn candidates(&self) -> Option<BaseCandidates<'_>> {
        self.station.map(|position| BaseCandidates { position, epochs: [self.epoch(self.previous), self.epoch(self.latest)] })
    }
}

/// The decoders, the rover's current epoch and the base state of a run (about 40 KiB:
/// firmware keeps it in a static).
#[derive(Debug)]
pub struct StreamState {
    rover: ubx::FrameDecoder<ROVER_BUFFER>,
    base: rtcm::FrameDecoder<BASE_BUFFER>,
    state: BaseState,
    lnav: LnavAssembler,
    epoch: ObsEpoch,
    /// From the rover's latest ionosphere page.
    klobuchar: Option<Klobuchar>,
}

impl Default for StreamState {
    fn default() -> Self {
        Self::new()
    }
}

impl StreamState {
    /// Empty (`const`, for a firmware `static`).
    pub const fn new() -> Self {
        StreamState {
            rover: ubx::FrameDecoder::new(),
            base: rtcm::FrameDecoder::new(),
            state: BaseState::new(),
            lnav: LnavAssembler::new(),
            epoch: ObsEpoch::EMPTY,
            klobuchar: None,
        }
    }

    /// Back to empty, in place.
    fn reset(&mut self) {
        self.rover.reset();
        self.base.reset();
        self.lnav = LnavAssembler::new();
        let s = &mut self.state;
        s.ephemerides.clear();
        (s.station, s.building, s.latest, s.previous, s.ended) = (None, None, None, None, false);
        (s.dropped_observations, s.evicted_ephemerides) = (0, 0);
        s.clock = ClockJumpRepair::new();
        self.klobuchar = None;
    }
}

/// Counters of a run.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct StreamSummary {
    /// Rover epochs solved or attempted.
    pub epochs: u32,
    /// Epochs with a DLE fix.
    pub dle_fixes: u32,
    /// Rover frames that passed the checksum / failed it.
    pub rover: crate::wire::framing::DecoderStats,
    /// Base frames that passed / failed.
    pub base: crate::wire::framing::DecoderStats,
    /// Verified frames whose content was refused (RAWX or RTCM).
    pub refused: u32,
    /// Observations beyond an epoch's [`MAX_SATS`] satellites, rover and base, not used.
    pub dropped_observations: u32,
    /// Ephemerides evicted from the full table ([`MAX_EPHEMERIDES`]) by other satellites'.
    pub evicted_ephemerides: u32,
}

/// Why a run stopped early.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StreamError {
    /// Reading an input failed.
    Read,
    /// Writing the output failed.
    Write,
}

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
            let sd = e.initial.epoch.mode == crate::fix::baseline::Mode::SingleDifferenced;
            let baseline = e.baseline.as_ref().and_then(|b| b.as_ref().ok());
            let flags = 1 | u8::from(baseline.is_some()) << 1 | u8::from(e.dle.is_ok()) << 2 | u8::from(sd) << 3;
            (flags, e.tokens.len(), [e.initial.pvt.pos, baseline.map_or(nan, |p| p.pos), e.dle.as_ref().map_or(nan, |p| p.pos)])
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

/// NMEA `$GPGGA` and `$GPRMC` sentences of a position at `tag` (UTC from GPS time).
// Kept out of line: callers' stack frames stay small on the MCU.
#[inline(never)]
pub fn nmea(tag: GpsTime, pos: &Vec3, satellites: usize) -> heapless::String<256> {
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
    sentence(&|b| write!(b, "GPGGA,{:02}{:02}{:05.2},{ld:02}{lm:08.5},{ns},{od:03}{om:08.5},{ew},1,{satellites:02},1.0,{:.2},M,0.0,M,,", time.0, time.1, time.2, g.height));
    sentence(&|b| write!(b, "GPRMC,{:02}{:02}{:05.2},A,{ld:02}{lm:08.5},{ns},{od:03}{om:08.5},{ew},0.0,0.0,{:02}{:02}{:02},,,A", time.0, time.1, time.2, utc.day, utc.month, utc.year.rem_euclid(100)));
    s
}

fn write_all<W: Write>(out: &mut W, bytes: &[u8]) -> Result<(), StreamError> {
    out.write_all(bytes).map_err(|_| StreamError::Write)
}

/// Runs the engine over a rover stream and an optional base stream; writes one result frame
/// and (for epochs with a fix) the NMEA sentences per rover epoch. Returns the counters.
/// `streams` and `engine` are reset first (a fresh run).
pub fn run<R: Read, B: Read, W: Write, N: Network>(streams: &mut StreamState, rover_in: &mut R, mut base_in: Option<&mut B>, engine: &mut Engine<'_, N>, out: &mut W) -> Result<StreamSummary, StreamError> {
    streams.reset();
    engine.reset();
    let StreamState { rover, base, state, lnav, epoch, klobuchar } = streams;
    state.ended = base_in.is_none();
    let mut summary = StreamSummary::default();
    let mut chunk = [0u8; 256];
    let mut rover_buf = [0u8; 256];
    let (mut rover_len, mut rover_offset) = (0usize, 0usize);
    let mut rover_ended = false;
    let mut base_pending_len = 0usize;
    let mut base_offset = 0usize;
    loop {
        // The next rover epoch.
        let found = loop {
            if let Some(frame) = rover.next_frame() {
                let f = Frame::of(frame);
                if (f.class, f.id) == ubx::RXM_RAWX {
                    match ubx::parse_rawx_into(f.payload, epoch) {
                        Ok(()) => {
                            summary.dropped_observations = summary.dropped_observations.saturating_add(u32::from(epoch.dropped));
                            break true;
                        }
                        Err(_) => summary.refused += 1,
                    }
                } else if (f.class, f.id) == ubx::RXM_SFRBX {
                    // From the rover itself (no correction stream needed): the ionosphere page,
                    // and GPS LNAV ephemerides, decoded once the next epoch gives the week.
                    if let Some((prn, words)) = ubx::parse_gps_sfrbx(f.payload) {
                        match crate::wire::lnav::decode_ionosphere(&words) {
                            Some(k) => *klobuchar = Some(k),
                            None => lnav.push(prn, &words),
                        }
                    }
                }
                continue;
            }
            if rover_offset >= rover_len {
                if rover_ended {
                    break false;
                }
                rover_len = rover_in.read(&mut rover_buf).map_err(|_| StreamError::Read)?;
                rover_offset = 0;
                if rover_len == 0 {
                    rover_ended = true;
                    continue;
                }
            }
            rover_offset += rover.push(rover_buf.get(rover_offset..rover_len).unwrap_or(&[]));
        };
        if !found {
            break;
        }
        lnav.take_complete(epoch.time, |e| state.store_ephemeris(Ephemeris::Kepler(e)));
        engine.repair(epoch);
        // The base stream up to this epoch.
        while !state.ended && state.latest_time().is_none_or(|t| t.diff(epoch.time) < 0.0) {
            if let Some(frame) = base.next_frame() {
                let used = match rtcm::decode(frame, epoch.time) {
                    Ok(BaseMessage::Observations(h)) => state.add_observations(&h, frame),
                    Ok(BaseMessage::StationPosition(p)) => {
                        state.station = Some(p);
                        Ok(())
                    }
                    Ok(BaseMessage::Ephemeris(e)) => {
                        state.store_ephemeris(e);
                        Ok(())
                    }
                    Err(e) => Err(e),
                };
                summary.refused += u32::from(used.is_err());
                continue;
            }
            if base_offset >= base_pending_len {
                let Some(input) = base_in.as_deref_mut() else { break };
                base_pending_len = input.read(&mut chunk).map_err(|_| StreamError::Read)?;
                base_offset = 0;
                if base_pending_len == 0 {
                    state.ended = true;
                    state.complete();
                    break;
                }
            }
            base_offset += base.push(chunk.get(base_offset..base_pending_len).unwrap_or(&[]));
        }
        engine.charge(crate::engine::Stage::Io);
        let result = engine.step(epoch, state.candidates().as_ref(), &state.ephemerides, &klobuchar.unwrap_or(Klobuchar::DEFAULT));
        summary.epochs += 1;
        write_all(out, &result_frame(epoch.time, result.as_ref().copied()))?;
        if let Ok(r) = &result {
            let pos = r.dle.as_ref().map_or(r.initial.pvt.pos, |p| p.pos);
            summary.dle_fixes += u32::from(r.dle.is_ok());
            write_all(out, nmea(epoch.time, &pos, r.tokens.len()).as_bytes())?;
        }
    }
    summary.rover = rover.stats();
    summary.base = base.stats();
    summary.dropped_observations = summary.dropped_observations.saturating_add(state.dropped_observations);
    summary.evicted_ephemerides = state.evicted_ephemerides;
    Ok(summary)
}
