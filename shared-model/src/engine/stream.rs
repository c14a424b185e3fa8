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
//! The result frame and the NMEA sentences are written by [`crate::engine::frames`]; the
//! base epochs are kept by [`crate::engine::base_epochs`].

use crate::engine::base_epochs::BaseState;
use crate::engine::frames::{nmea, result_frame};
use crate::engine::{Engine, Network};
use crate::gnss::atmosphere::Klobuchar;
use crate::gnss::ephemeris::Ephemeris;
use crate::gnss::observables::ObsEpoch;
use crate::gnss::satellite::SatId;
use crate::wire::framing::{FrameDecoder, Protocol};
use crate::wire::lnav::LnavAssembler;
use crate::wire::nmea::NmeaFix;
use crate::wire::rtcm::{self, BaseMessage};
use crate::wire::ubx::{self, Frame};
use embedded_io::{Read, Write};

/// Rover decoder ring (a RAWX frame of 64 measurements is 2 072 bytes; the decoder takes frames
/// of up to 4 032: the ring less 64 bytes), with a 2-byte digest before each of its bytes.
pub const ROVER_BUFFER: usize = 4096;
/// Base decoder ring (one RTCM frame is at most 1 029 bytes; the decoder takes frames of up
/// to 1 984: the ring less 64 bytes; a power of two, so that ring indices wrap by a mask),
/// with a 4-byte digest before each of its bytes.
pub const BASE_BUFFER: usize = 2048;
/// The engine's rover (UBX) decoder.
pub type RoverDecoder = ubx::FrameDecoder<ROVER_BUFFER>;
/// The engine's base (RTCM 3) decoder.
pub type BaseDecoder = rtcm::FrameDecoder<BASE_BUFFER>;
pub use crate::engine::driver::MAX_BASE_AGE_S;

/// The decoders, the rover's current epoch and the base state of a run (about 52 KiB, 22 KiB of
/// it the decoders' rings and digests: the firmware keeps it in a static in the CCM).
#[derive(Debug)]
pub struct StreamState {
    rover: RoverDecoder,
    base: BaseDecoder,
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
        self.state.reset();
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
    /// Observations beyond an epoch's [`crate::MAX_SATS`] satellites, rover and base, not used.
    pub dropped_observations: u32,
    /// Rover observations refused for a physically impossible pseudorange.
    pub implausible_observations: u32,
    /// Base epochs refused because their pseudoranges jumped beyond any clock jump.
    pub inconsistent_base_epochs: u32,
    /// Ephemerides evicted from the full table
    /// ([`crate::engine::base_epochs::MAX_EPHEMERIDES`]) by other satellites'.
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

/// Reads `input` straight into `decoder`'s ring, and tells it when the input has ended;
/// `Ok(false)` once it has been told (`ended`).
fn feed<R: Read, P: Protocol, const N: usize>(input: &mut R, decoder: &mut FrameDecoder<P, N>, ended: &mut bool) -> Result<bool, StreamError> {
    if *ended {
        return Ok(false);
    }
    let space = decoder.free_space();
    if space.is_empty() {
        // A full ring: the decoder's next frame makes room.
        return Ok(true);
    }
    let n = input.read(space).map_err(|_| StreamError::Read)?;
    if n == 0 {
        *ended = true;
        decoder.finish();
    } else {
        decoder.commit(n);
    }
    Ok(true)
}

fn write_all<W: Write>(out: &mut W, bytes: &[u8]) -> Result<(), StreamError> {
    out.write_all(bytes).map_err(|_| StreamError::Write)
}

/// Epochs between two counter reports ([`write_counters`]).
pub const REPORT_EPOCHS: u32 = 20;

/// Whether `summary` ends a report period: every [`REPORT_EPOCHS`]th epoch.
pub fn report_due(summary: &StreamSummary) -> bool {
    summary.epochs > 0 && summary.epochs.is_multiple_of(REPORT_EPOCHS)
}

/// When a report is due ([`report_due`]), the run's counters as a `$GNTXT`
/// sentence into `out`: what a run that never ends (a serial line) reports instead of its
/// final summary. Epochs, DLE fixes, and of the rover stream: frames, bad checksums, oversize
/// lengths, bytes skipped, and `lost` bytes of the line (counted by the caller).
pub fn write_counters<W: Write>(summary: &StreamSummary, lost: u32, out: &mut W) -> Result<(), StreamError> {
    use core::fmt::Write as _;
    if !report_due(summary) {
        return Ok(());
    }
    let r = &summary.rover;
    let mut text: heapless::String<64> = heapless::String::new();
    let mut sentence: heapless::String<96> = heapless::String::new();
    write!(
        text,
        "ep {} fix {} frames {} bad {} over {} skip {} lost {}",
        summary.epochs, summary.dle_fixes, r.frames, r.bad_checksum, r.oversize, r.skipped_bytes, lost
    )
    .and_then(|()| crate::wire::nmea::txt(&text, &mut sentence))
    .map_err(|_| StreamError::Write)?;
    write_all(out, sentence.as_bytes())
}

/// Runs the engine over a rover stream and an optional base stream; writes one result frame
/// and (for epochs with a fix) the NMEA sentences per rover epoch. Returns the counters.
/// `streams` and `engine` are reset first (a fresh run).
pub fn run<R: Read, B: Read, W: Write, N: Network>(
    streams: &mut StreamState,
    rover_in: &mut R,
    base_in: Option<&mut B>,
    engine: &mut Engine<'_, N>,
    out: &mut W,
) -> Result<StreamSummary, StreamError> {
    run_reporting(streams, rover_in, base_in, engine, out, |_, _| Ok(()))
}

/// [`run`], calling `report` with the counters so far and `out` after each epoch's output.
pub fn run_reporting<R: Read, B: Read, W: Write, N: Network>(
    streams: &mut StreamState,
    rover_in: &mut R,
    mut base_in: Option<&mut B>,
    engine: &mut Engine<'_, N>,
    out: &mut W,
    mut report: impl FnMut(&StreamSummary, &mut W) -> Result<(), StreamError>,
) -> Result<StreamSummary, StreamError> {
    streams.reset();
    engine.reset();
    let StreamState { rover, base, state, lnav, epoch, klobuchar } = streams;
    state.ended = base_in.is_none();
    let mut summary = StreamSummary::default();
    let (mut rover_ended, mut base_ended) = (false, false);
    loop {
        // The next rover epoch.
        let found = loop {
            if let Some(frame) = rover.next_frame() {
                let f = Frame::of(frame);
                if (f.class, f.id) == ubx::RXM_RAWX {
                    match ubx::parse_rawx_into(f.payload, epoch) {
                        Ok(()) => {
                            summary.dropped_observations = summary.dropped_observations.saturating_add(u32::from(epoch.dropped));
                            summary.implausible_observations = summary.implausible_observations.saturating_add(u32::from(epoch.implausible));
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
            if !feed(rover_in, rover, &mut rover_ended)? {
                break false;
            }
        };
        if !found {
            break;
        }
        lnav.take_complete(epoch.time, |e| state.store_ephemeris(Ephemeris::Kepler(e)));
        // An inconsistent epoch is refused by the engine's step (and counted there).
        let _ = engine.repair(epoch);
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
            let Some(input) = base_in.as_deref_mut() else { break };
            if !feed(input, base, &mut base_ended)? {
                state.ended = true;
                state.complete();
                break;
            }
        }
        engine.charge(crate::engine::Stage::Io);
        let result = engine.step(epoch, state.candidates().as_ref(), &state.ephemerides, &klobuchar.unwrap_or(Klobuchar::DEFAULT));
        summary.epochs += 1;
        write_all(out, &result_frame(epoch.time, result.as_ref().copied()))?;
        if let Ok(r) = &result {
            let (pos, velocity, validity) =
                r.dle.as_ref().map_or((r.initial.pvt.pos, r.initial.pvt.velocity, r.initial.pvt.validity), |p| (p.pos, p.velocity, p.validity));
            summary.dle_fixes += u32::from(r.dle.is_ok());
            let satellites: heapless::Vec<SatId, { crate::MAX_SATS }> = r.tokens.iter().map(|t| t.sat).collect();
            let fix = NmeaFix {
                time: epoch.time,
                pos,
                velocity: velocity.map(|(v, _)| v),
                satellites: &satellites,
                dops: validity.dops,
                differential: r.initial.epoch.mode == crate::fix::initial::Mode::SingleDifferenced,
                covariance: None,
            };
            write_all(out, nmea(&fix).as_bytes())?;
        }
        report(&counters(&summary, rover, base, state), out)?;
    }
    Ok(counters(&summary, rover, base, state))
}

/// `summary` with the decoders' and the base state's counters.
fn counters<P: Protocol, Q: Protocol, const N: usize, const M: usize>(
    summary: &StreamSummary,
    rover: &FrameDecoder<P, N>,
    base: &FrameDecoder<Q, M>,
    state: &BaseState,
) -> StreamSummary {
    StreamSummary {
        rover: rover.stats(),
        base: base.stats(),
        dropped_observations: summary.dropped_observations.saturating_add(state.dropped_observations),
        evicted_ephemerides: state.evicted_ephemerides,
        inconsistent_base_epochs: state.inconsistent_epochs,
        ..*summary
    }
}
