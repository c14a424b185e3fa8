//! RTCM 3 logs of a base station (`.rtcm`, `.rtcm3`, plain or gzip), read with the
//! co-processor's own decoders (`shared_model::wire::rtcm`): MSM4-7 observations assembled
//! into one epoch per time (empty ones, time markers, left out; an epoch ends at its message without the multiple-message flag,
//! or when a message of another time arrives), the station position (1005/1006) and the
//! broadcast ephemerides. MSM times carry no week and GLONASS ephemerides no year: a
//! reference time near the log's start (the rover's first epoch) resolves them.

use crate::error::IngestError;
use crate::rinex::nav::NavData;
use crate::rinex::obs::{ObsCounts, ObsFile};
use crate::text::read_bytes;
use shared_model::gnss::observables::ObsEpoch;
use shared_model::gnss::time::GpsTime;
use shared_model::wire::framing::DecoderStats;
use shared_model::wire::rtcm::{self, msm, BaseMessage};
use shared_model::Vec3;
use std::path::Path;

/// Everything read from an RTCM 3 log.
#[derive(Debug, Clone)]
pub struct RtcmLog {
    /// One epoch per observation time, in log order (`version` 0: not RINEX).
    pub obs: ObsFile,
    /// The ephemerides, each issue once per satellite.
    pub nav: NavData,
    /// The last station position (1005/1006), ECEF (m).
    pub station: Option<Vec3>,
    /// What the frame decoder verified and dropped.
    pub frames: DecoderStats,
    /// Verified frames of types this decoder does not use, or with impossible contents.
    pub refused: usize,
}

/// Whether `path` names an RTCM 3 log (`.rtcm`, `.rtcm3`, optionally `.gz`, any case).
pub fn is_rtcm_log(path: &Path) -> bool {
    let name = path.file_name().map(|n| n.to_string_lossy().to_ascii_lowercase()).unwrap_or_default();
    let name = name.trim_end_matches(".gz");
    name.ends_with(".rtcm") || name.ends_with(".rtcm3")
}

/// Keeps a finished epoch that has observations (an MSM without any is a time marker, as an
/// ephemeris-only stream sends).
fn complete(epochs: &mut Vec<ObsEpoch>, epoch: Option<ObsEpoch>) {
    epochs.extend(epoch.filter(|e| !e.observations.is_empty()));
}

/// Reads `bytes` of an RTCM 3 log, times resolved against `reference` (moved along with the
/// epochs read, so logs longer than half a week resolve too).
pub fn parse_rtcm_log(bytes: &[u8], reference: GpsTime) -> RtcmLog {
    let mut decoder = Box::new(shared_model::engine::stream::BaseDecoder::new());
    let mut log = RtcmLog {
        obs: ObsFile { version: 0.0, epochs: Vec::new(), approx_position: None, counts: ObsCounts::default() },
        nav: NavData::default(),
        station: None,
        frames: DecoderStats::default(),
        refused: 0,
    };
    let mut building: Option<ObsEpoch> = None;
    let mut reference = reference;
    decoder.decode_all(bytes, |frame| {
        let used = match rtcm::decode(frame, reference) {
            Ok(BaseMessage::Observations(h)) => {
                if building.as_ref().is_some_and(|e| e.time != h.time) {
                    log.obs.epochs.extend(building.take());
                }
                let epoch = building.get_or_insert_with(|| ObsEpoch::new(h.time));
                let read = msm::read_observations(frame, &h, epoch);
                reference = h.time;
                if !h.more {
                    log.obs.epochs.extend(building.take());
                }
                read
            }
            Ok(BaseMessage::StationPosition(p)) => {
                log.station = Some(p);
                Ok(())
            }
            Ok(BaseMessage::Ephemeris(e)) => {
                if !log.nav.ephemerides.contains(&e) {
                    log.nav.ephemerides.push(e);
                }
                Ok(())
            }
            Err(e) => Err(e),
        };
        log.refused += usize::from(used.is_err());
    });
    complete(&mut log.obs.epochs, building);
    log.frames = decoder.stats();
    log
}

/// Reads an RTCM 3 log ([`parse_rtcm_log`]); an error when it cannot be read or holds no
/// verified frame.
pub fn read_rtcm_log(path: &Path, reference: GpsTime) -> Result<RtcmLog, IngestError> {
    let log = parse_rtcm_log(&read_bytes(path)?, reference);
    if log.frames.frames == 0 {
        return Err(IngestError::file(path, "no RTCM 3 frames"));
    }
    Ok(log)
}
