//! Stream replay: a scenario's RINEX files turned into the byte streams the co-processor
//! reads, the rover's UBX (one RXM-RAWX frame per epoch) and the base's RTCM 3.
//!
//! Rover stream: first the GPS ionosphere page (LNAV subframe 4 page 18) with the navigation
//! file's Klobuchar coefficients, when it has them.
//!
//! Base stream: the 1005 station position first (SD scenarios), then before each rover
//! epoch the ephemerides it newly needs (the ones `shared_model::gnss::ephemeris::select` picks for
//! its satellites, each sent once) — GPS as LNAV subframes in the rover stream (RXM-SFRBX,
//! before the epoch's RXM-RAWX), the others as RTCM messages — and the base epochs up to and
//! including the first at or after the rover epoch, as MSM4, 5, 6 or 7 (one message per
//! constellation). A UD scenario has no observations: an empty GPS MSM7 at the rover epoch's
//! time then marks the time instead.

use crate::error::IngestError;
use crate::scenario::Scenario;
use shared_model::gnss::ephemeris::{select, Ephemeris};
use shared_model::gnss::observables::ObsEpoch;
use shared_model::gnss::satellite::{Constellation, SatId};
use shared_model::wire::rtcm::{encode_ephemeris, encode_observations, encode_station, encode_time_marker, MsmKind, MAX_FRAME};
use shared_model::wire::ubx::{encode_gps_sfrbx, encode_rawx};
use shared_model::wire::{lnav, EncodeError};
use std::collections::HashMap;

/// Station id written in the RTCM messages.
pub const STATION_ID: u16 = 1;

/// The two streams of a scenario.
#[derive(Debug, Clone, Default)]
pub struct Streams {
    /// Rover UBX bytes.
    pub rover: Vec<u8>,
    /// Base RTCM 3 bytes.
    pub base: Vec<u8>,
    /// Rover epochs written.
    pub epochs: usize,
    /// Ephemeris messages written.
    pub ephemerides: usize,
}

/// Encodes one message with `encode` into `scratch` and appends it to `out`; an encoder's
/// refusal becomes an error about `scenario`'s manifest naming `what`.
fn append(
    out: &mut Vec<u8>,
    encode: impl FnOnce(&mut [u8]) -> Result<usize, EncodeError>,
    scratch: &mut [u8],
    scenario: &Scenario,
    what: impl FnOnce() -> String,
) -> Result<(), IngestError> {
    let n = encode(scratch).map_err(|e| IngestError::file(&scenario.manifest_path, format!("{} cannot be replayed: {e}", what())))?;
    out.extend_from_slice(&scratch[..n]);
    Ok(())
}

/// The streams of `scenario` with the base observations as `msm`; `ud` leaves the base
/// observations out even when it has some. Errors name the manifest and the message that
/// could not be encoded.
pub fn replay(scenario: &Scenario, ud: bool, msm: MsmKind) -> Result<Streams, IngestError> {
    let nav = &scenario.nav.ephemerides;
    let channels: HashMap<SatId, i8> = nav.iter().filter_map(|e| if let Ephemeris::Glonass(g) = e { Some((g.sat, g.channel)) } else { None }).collect();
    let channel = |s: SatId| channels.get(&s).copied().unwrap_or(0);
    let base = scenario.base.as_ref().filter(|_| !ud && !scenario.manifest.undifferenced);
    let mut base_epochs: Vec<&ObsEpoch> = base.map(|b| b.obs.epochs.iter().collect()).unwrap_or_default();
    base_epochs.sort_by(|a, b| a.time.diff(b.time).total_cmp(&0.0));
    let mut out = Streams::default();
    let mut scratch = vec![0u8; 16 * MAX_FRAME];
    if let Some(b) = base {
        append(&mut out.base, |s| encode_station(&b.position, STATION_ID, s), &mut scratch, scenario, || "the base position".into())?;
    }
    if let (Some(k), Some(first)) = (&scenario.nav.klobuchar, scenario.rover.epochs.first()) {
        let page = lnav::encode_ionosphere(k, (first.time.tow() / 6.0) as u32);
        let prn = first.observations.iter().find(|o| o.sat.constellation == Constellation::Gps).map_or(1, |o| o.sat.prn);
        append(&mut out.rover, |s| encode_gps_sfrbx(prn, &page, s), &mut scratch, scenario, || "the ionosphere page".into())?;
    }
    let mut sent: HashMap<SatId, Ephemeris> = HashMap::new();
    let mut next_base = 0;
    for epoch in &scenario.rover.epochs {
        for o in &epoch.observations {
            let Ok(e) = select(nav, o.sat, epoch.time) else { continue };
            if sent.get(&o.sat) != Some(e) {
                match e {
                    // GPS: LNAV subframes 1-3 from the rover itself (RXM-SFRBX).
                    Ephemeris::Kepler(k) if o.sat.constellation == Constellation::Gps => {
                        for subframe in lnav::encode(k) {
                            append(
                                &mut out.rover,
                                |s| encode_gps_sfrbx(o.sat.prn, &subframe, s),
                                &mut scratch,
                                scenario,
                                || format!("the ephemeris of {:?}", o.sat),
                            )?;
                        }
                    }
                    _ => append(&mut out.base, |s| encode_ephemeris(e, s), &mut scratch, scenario, || format!("the ephemeris of {:?}", o.sat))?,
                }
                sent.insert(o.sat, *e);
                out.ephemerides += 1;
            }
        }
        if base.is_some() {
            while let Some(b) = base_epochs.get(next_base) {
                append(
                    &mut out.base,
                    |s| encode_observations(b, msm, STATION_ID, &channel, s),
                    &mut scratch,
                    scenario,
                    || format!("the base epoch at week {} tow {:.3}", b.time.week(), b.time.tow()),
                )?;
                next_base += 1;
                if b.time.diff(epoch.time) >= 0.0 {
                    break;
                }
            }
        } else {
            append(
                &mut out.base,
                |s| encode_time_marker(epoch.time, STATION_ID, s),
                &mut scratch,
                scenario,
                || format!("the time marker at week {} tow {:.3}", epoch.time.week(), epoch.time.tow()),
            )?;
        }
        append(
            &mut out.rover,
            |s| encode_rawx(epoch, &channel, s),
            &mut scratch,
            scenario,
            || format!("the rover epoch at week {} tow {:.3}", epoch.time.week(), epoch.time.tow()),
        )?;
        out.epochs += 1;
    }
    Ok(out)
}
