//! RTCM 3 for the base link: framing (`0xD3`, 10-bit length, CRC-24Q) for the streaming
//! [`crate::framing::FrameDecoder`], and the messages DLE-PVT uses, decoded into and encoded
//! from `shared-model` types: MSM7 observations (1077 GPS, 1087 GLONASS, 1097 Galileo,
//! 1127 BeiDou; main signal only), 1005/1006 station position, and the broadcast ephemerides
//! 1019 (GPS), 1020 (GLONASS), 1042 (BeiDou), 1046 (Galileo I/NAV). Field coding is the
//! `rtcm-rs` crate's; this module maps it to our types, resolves the ambiguous times against a
//! reference time, and checks what `rtcm-rs` would not (MSM cell counts) before handing a
//! frame over, so that malformed bytes give errors, never panics.

use crate::ephemeris::{Ephemeris, GlonassEphemeris, KeplerEphemeris};
use crate::framing::{self, Protocol};
use crate::observables::{ObsEpoch, Observation};
use crate::satellite::{carrier_frequency, Constellation, SatId};
use crate::time::{resolve_week_rollover, GpsTime, SECONDS_PER_WEEK};
use crate::{Vec3, MAX_SATS, SPEED_OF_LIGHT};
use core::f64::consts::PI;
use rtcm_rs::msg::{Msg1005T, Msg1019T, Msg1020T, Msg1042T, Msg1046T};
use rtcm_rs::{Message, MessageBuilder, MessageFrame};

/// Preamble of every frame.
pub const PREAMBLE: u8 = 0xD3;
/// Largest frame: 3 header bytes, 1023 payload bytes, 3 CRC bytes.
pub const MAX_FRAME: usize = 1029;
/// Metres per millisecond of range.
const RANGE_MS: f64 = SPEED_OF_LIGHT / 1000.0;

/// CRC-24Q (polynomial 0x1864CFB), bitwise.
pub fn crc24q(data: &[u8]) -> u32 {
    let mut crc: u32 = 0;
    for &b in data {
        crc ^= u32::from(b) << 16;
        for _ in 0..8 {
            crc <<= 1;
            if crc & 0x0100_0000 != 0 {
                crc ^= 0x0186_4CFB;
            }
        }
    }
    crc & 0x00FF_FFFF
}

/// The RTCM 3 framing for [`FrameDecoder`].
#[derive(Debug, Clone, Copy, Default)]
pub struct Rtcm3;

impl Protocol for Rtcm3 {
    const SYNC: &'static [u8] = &[PREAMBLE];
    const HEADER: usize = 3;
    fn frame_len(header: &[u8]) -> usize {
        match header {
            // Six reserved bits must be zero.
            [_, b1, b2, ..] if b1 & 0xFC == 0 => 3 + ((usize::from(*b1) << 8) | usize::from(*b2)) + 3,
            _ => 0,
        }
    }
    fn verify(frame: &[u8]) -> bool {
        let n = frame.len();
        match (frame.get(..n.saturating_sub(3)), frame.get(n.saturating_sub(3)..)) {
            (Some(body), Some(&[a, b, c])) if n >= 6 => crc24q(body) == (u32::from(a) << 16 | u32::from(b) << 8 | u32::from(c)),
            _ => false,
        }
    }
}

/// Streaming RTCM 3 frame decoder with an `N`-byte buffer (≥ [`MAX_FRAME`] for every frame).
pub type FrameDecoder<const N: usize> = framing::FrameDecoder<Rtcm3, N>;

/// One constellation's MSM observations of one epoch.
#[derive(Clone, Debug, PartialEq)]
pub struct MsmObservations {
    /// Constellation of the message.
    pub constellation: Constellation,
    /// Epoch time (GPS), resolved against the reference time.
    pub time: GpsTime,
    /// More MSM messages of the same epoch follow.
    pub more: bool,
    /// Main-signal observations (Doppler from the phase-range rate).
    pub observations: heapless::Vec<Observation, MAX_SATS>,
}

/// What a base frame carries.
// No heap to box into: the observation variant is also the common one.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug, PartialEq)]
pub enum BaseMessage {
    /// MSM observations.
    Observations(MsmObservations),
    /// Antenna reference point, ECEF (m).
    StationPosition(Vec3),
    /// A broadcast ephemeris.
    Ephemeris(Ephemeris),
}

/// Why a verified frame gave nothing.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RtcmError {
    /// A message type this decoder does not use.
    Unsupported(u16),
    /// Field contents that cannot be right (cell counts, satellite numbers, encoding errors).
    Malformed,
}

/// MSM message numbers (MSM7) per constellation.
fn msm7_number(c: Constellation) -> u16 {
    match c {
        Constellation::Gps => 1077,
        Constellation::Glonass => 1087,
        Constellation::Galileo => 1097,
        Constellation::BeiDou => 1127,
    }
}

/// The message number of a frame (12 bits after the header).
pub fn message_number(frame: &[u8]) -> Option<u16> {
    let (a, b) = (*frame.get(3)?, *frame.get(4)?);
    Some((u16::from(a) << 4) | (u16::from(b) >> 4))
}

/// Bits `[start, start + len)` of `data` (MSB first), `len ≤ 64`.
fn bits(data: &[u8], start: usize, len: usize) -> Option<u64> {
    let mut v = 0u64;
    for k in start..start + len {
        let byte = data.get(k / 8)?;
        v = (v << 1) | u64::from((byte >> (7 - k % 8)) & 1);
    }
    Some(v)
}

/// MSM cell masks must describe at most 64 cells (rtcm-rs relies on it).
fn msm_cells_fit(frame: &[u8]) -> bool {
    // Header bits after the 24-bit frame header: number 12, station 12, epoch 30, flags
    // 1 + 3 + 7 + 2 + 2 + 1 + 3 = 19, then the satellite mask (64) and signal mask (32).
    let at = 24 + 12 + 12 + 30 + 19;
    match (bits(frame, at, 64), bits(frame, at + 64, 32)) {
        (Some(sat), Some(sig)) => sat.count_ones() * sig.count_ones() <= 64,
        _ => false,
    }
}

/// Decodes a verified frame; `reference` resolves week numbers and GLONASS days (the
/// current time, to within a few days).
// Kept out of line: callers' stack frames stay small on the MCU.
#[inline(never)]
pub fn decode(frame: &[u8], reference: GpsTime) -> Result<BaseMessage, RtcmError> {
    let number = message_number(frame).ok_or(RtcmError::Malformed)?;
    let msm = Constellation::ALL.iter().any(|c| msm7_number(*c) == number);
    if msm && !msm_cells_fit(frame) {
        return Err(RtcmError::Malformed);
    }
    let message = MessageFrame::new(frame).map_err(|_| RtcmError::Malformed)?.get_message();
    match message {
        Message::Msg1005(m) => Ok(BaseMessage::StationPosition(Vec3::new(m.antenna_ref_point_ecef_x_m, m.antenna_ref_point_ecef_y_m, m.antenna_ref_point_ecef_z_m))),
        Message::Msg1006(m) => Ok(BaseMessage::StationPosition(Vec3::new(m.antenna_ref_point_ecef_x_m, m.antenna_ref_point_ecef_y_m, m.antenna_ref_point_ecef_z_m))),
        Message::Msg1019(m) => gps_ephemeris(&m, reference).map(BaseMessage::Ephemeris),
        Message::Msg1020(m) => glonass_ephemeris(&m, reference).map(BaseMessage::Ephemeris),
        Message::Msg1042(m) => beidou_ephemeris(&m, reference).map(BaseMessage::Ephemeris),
        Message::Msg1046(m) => galileo_ephemeris(&m, reference).map(BaseMessage::Ephemeris),
        Message::Msg1077(m) => msm::decode_1077(&m, reference).map(BaseMessage::Observations),
        Message::Msg1087(m) => msm::decode_1087(&m, reference).map(BaseMessage::Observations),
        Message::Msg1097(m) => msm::decode_1097(&m, reference).map(BaseMessage::Observations),
        Message::Msg1127(m) => msm::decode_1127(&m, reference).map(BaseMessage::Observations),
        Message::Corrupt | Message::Empty => Err(RtcmError::Malformed),
        _ => Err(RtcmError::Unsupported(number)),
    }
}

/// Encodes `message` into `out`; returns the frame length.
fn build(message: &Message, out: &mut [u8]) -> Option<usize> {
    let mut builder = MessageBuilder::new();
    let frame = builder.build_message(message).ok()?;
    out.get_mut(..frame.len())?.copy_from_slice(frame);
    Some(frame.len())
}

/// A 1005 frame (station position, GPS/GLONASS/Galileo flags set) into `out`.
pub fn encode_station(position: &Vec3, station: u16, out: &mut [u8]) -> Option<usize> {
    let m = Msg1005T {
        reference_station_id: station,
        gps_flag: 1,
        glonass_flag: 1,
        galileo_flag: 1,
        antenna_ref_point_ecef_x_m: position.x,
        antenna_ref_point_ecef_y_m: position.y,
        antenna_ref_point_ecef_z_m: position.z,
        ..Default::default()
    };
    build(&Message::Msg1005(m), out)
}

/// Any rtcm-rs numeric field as f64.
fn d<T: Into<f64>>(x: T) -> f64 {
    x.into()
}

/// A [`KeplerEphemeris`] from an RTCM ephemeris message `$m` (1019, 1042 and 1046 name
/// their orbital fields alike; angles in semicircles) and the message-specific `$field`s.
macro_rules! kepler_from {
    ($m:expr, { $($field:ident $(: $value:expr)?),* $(,)? }) => {
        KeplerEphemeris {
            sqrt_a: d($m.sqrt_a_sqrt_m),
            e: d($m.eccentricity),
            i0: d($m.i0_sc) * PI,
            idot: d($m.idot_sc_s) * PI,
            omega0: d($m.omega0_sc) * PI,
            omega_dot: d($m.omegadot_sc_s) * PI,
            omega: d($m.omega_sc) * PI,
            m0: d($m.m0_sc) * PI,
            delta_n: d($m.delta_n_sc_s) * PI,
            cuc: d($m.cuc_rad),
            cus: d($m.cus_rad),
            crc: d($m.crc_m),
            crs: d($m.crs_m),
            cic: d($m.cic_rad),
            cis: d($m.cis_rad),
            $($field $(: $value)?),*
        }
    };
}

/// An RTCM ephemeris message `$t` (1019, 1042, 1046) from the orbit of `$k` and the
/// message-specific `$field`s.
macro_rules! kepler_message {
    ($t:ident, $k:expr, { $($field:ident: $value:expr),* $(,)? }) => {
        $t {
            idot_sc_s: ($k.idot / PI) as _,
            crs_m: $k.crs as _,
            delta_n_sc_s: ($k.delta_n / PI) as _,
            m0_sc: ($k.m0 / PI) as _,
            cuc_rad: $k.cuc as _,
            eccentricity: $k.e as _,
            cus_rad: $k.cus as _,
            sqrt_a_sqrt_m: $k.sqrt_a as _,
            toe_s: $k.toe_sow as _,
            cic_rad: $k.cic as _,
            omega0_sc: ($k.omega0 / PI) as _,
            cis_rad: $k.cis as _,
            i0_sc: ($k.i0 / PI) as _,
            crc_m: $k.crc as _,
            omega_sc: ($k.omega / PI) as _,
            omegadot_sc_s: ($k.omega_dot / PI) as _,
            $($field: $value,)*
            ..Default::default()
        }
    };
}

fn gps_ephemeris(m: &Msg1019T, reference: GpsTime) -> Result<Ephemeris, RtcmError> {
    let sat = SatId::new(Constellation::Gps, m.gps_satellite_id).ok_or(RtcmError::Malformed)?;
    let week = resolve_week_rollover(m.gps_week_number, 1024, reference.week());
    let toe = GpsTime::new(week, d(m.toe_s)).nearest_to(reference);
    let toc = GpsTime::new(week, d(m.toc_s)).nearest_to(toe);
    Ok(Ephemeris::Kepler(kepler_from!(m, {
        sat,
        toc,
        toe,
        toe_sow: d(m.toe_s),
        af: [d(m.af0_s), d(m.af1_s_s), d(m.af2_s_s2)],
        iode: u16::from(m.iode),
        group_delay: d(m.tgd_s),
        healthy: m.sv_health_ind == 0,
    })))
}

fn beidou_ephemeris(m: &Msg1042T, reference: GpsTime) -> Result<Ephemeris, RtcmError> {
    let sat = SatId::new(Constellation::BeiDou, m.bds_satellite_id).ok_or(RtcmError::Malformed)?;
    let (bdt_week, _) = reference.to_bdt();
    let week = resolve_week_rollover(m.bds_week_number, 8192, bdt_week);
    let toe = GpsTime::from_bdt(week, d(m.toe_s)).nearest_to(reference);
    let toc = GpsTime::from_bdt(week, d(m.toc_s)).nearest_to(toe);
    Ok(Ephemeris::Kepler(kepler_from!(m, {
        sat,
        toc,
        toe,
        toe_sow: d(m.toe_s),
        af: [d(m.a0_s), d(m.a1_s_s), d(m.a2_s_s2)],
        iode: u16::from(m.aode),
        group_delay: d(m.tgd1_s),
        healthy: m.sv_health_flag == 0,
    })))
}

fn galileo_ephemeris(m: &Msg1046T, reference: GpsTime) -> Result<Ephemeris, RtcmError> {
    let sat = SatId::new(Constellation::Galileo, m.gal_satellite_id).ok_or(RtcmError::Malformed)?;
    let week = resolve_week_rollover(m.gal_week_number, 4096, reference.week() - 1024);
    let toe = GpsTime::from_gst(week, d(m.toe_s)).nearest_to(reference);
    let toc = GpsTime::from_gst(week, d(m.toc_s)).nearest_to(toe);
    Ok(Ephemeris::Kepler(kepler_from!(m, {
        sat,
        toc,
        toe,
        toe_sow: d(m.toe_s),
        af: [d(m.af0_s), d(m.af1_s_s), d(m.af2_s_s2)],
        iode: m.iodnav,
        group_delay: d(m.bgd_e1_e5b_s),
        healthy: m.e1_b_sig_health_ind == 0 && m.e1_b_data_validity_flag == 0,
    })))
}

/// Seconds of the GLONASS day (Moscow time, UTC + 3 h) of `t`.
fn glonass_day_start(t: GpsTime) -> GpsTime {
    let moscow = t.add_seconds(f64::from(-t.leap_seconds()) + 3.0 * 3600.0);
    let tod = moscow.tow() % 86_400.0;
    t.add_seconds(-tod)
}

/// The instant `tod_s` seconds into a GLONASS day: of the day before, of, or after the day of
/// `reference`, whichever is nearest to it.
fn glonass_time_of_day(tod_s: f64, reference: GpsTime) -> GpsTime {
    let day = glonass_day_start(reference);
    [-86_400.0, 0.0, 86_400.0]
        .iter()
        .map(|offset| day.add_seconds(offset + tod_s))
        .min_by(|a, b| libm::fabs(a.diff(reference)).total_cmp(&libm::fabs(b.diff(reference))))
        .unwrap_or(reference)
}

fn glonass_ephemeris(m: &Msg1020T, reference: GpsTime) -> Result<Ephemeris, RtcmError> {
    let sat = SatId::new(Constellation::Glonass, m.glo_satellite_id).ok_or(RtcmError::Malformed)?;
    // tb: minutes of the Moscow day.
    let toe = glonass_time_of_day(60.0 * d(m.tb_min), reference);
    let km = |x: f64| x * 1e3;
    Ok(Ephemeris::Glonass(GlonassEphemeris {
        sat,
        toe,
        clock_bias: -d(m.tau_n_s),
        relative_frequency_bias: d(m.gamma_n),
        pos: Vec3::new(km(m.xn_km), km(m.yn_km), km(m.zn_km)),
        vel: Vec3::new(km(m.xn_first_deriv_km_s), km(m.yn_first_deriv_km_s), km(m.zn_first_deriv_km_s)),
        acc: Vec3::new(km(d(m.xn_second_deriv_km_s2)), km(d(m.yn_second_deriv_km_s2)), km(d(m.zn_second_deriv_km_s2))),
        channel: m.glo_satellite_freq_chan_number,
        healthy: m.glo_eph_health_flag == 0,
    }))
}

/// The ephemeris message of `eph` into `out`; returns the frame length.
pub fn encode_ephemeris(eph: &Ephemeris, out: &mut [u8]) -> Option<usize> {
    let message = match eph {
        Ephemeris::Glonass(g) => {
            let tb = g.toe.diff(glonass_day_start(g.toe));
            Message::Msg1020(Msg1020T {
                glo_satellite_id: g.sat.prn,
                glo_satellite_freq_chan_number: g.channel,
                glo_eph_health_flag: u8::from(!g.healthy),
                tb_min: (libm::round(tb / 60.0) as u16).min(1425),
                xn_km: (g.pos.x / 1e3) as _,
                yn_km: (g.pos.y / 1e3) as _,
                zn_km: (g.pos.z / 1e3) as _,
                xn_first_deriv_km_s: (g.vel.x / 1e3) as _,
                yn_first_deriv_km_s: (g.vel.y / 1e3) as _,
                zn_first_deriv_km_s: (g.vel.z / 1e3) as _,
                xn_second_deriv_km_s2: (g.acc.x / 1e3) as _,
                yn_second_deriv_km_s2: (g.acc.y / 1e3) as _,
                zn_second_deriv_km_s2: (g.acc.z / 1e3) as _,
                gamma_n: (g.relative_frequency_bias) as _,
                tau_n_s: (-g.clock_bias) as _,
                // Four-year interval of the reference time (coded as 1992 + 4·N4).
                glo_m_n4_year: (1996 + 4 * (g.toe.to_calendar().year - 1996).div_euclid(4)).clamp(1996, 2116) as u16,
                ..Default::default()
            })
        }
        Ephemeris::Kepler(k) => match k.sat.constellation {
            Constellation::Gps => Message::Msg1019(kepler_message!(Msg1019T, k, {
                gps_satellite_id: k.sat.prn,
                gps_week_number: (k.toe.week().rem_euclid(1024)) as u16,
                iode: k.iode.min(255) as u8,
                toc_s: (k.toc.nearest_to(k.toe).diff(GpsTime::new(k.toe.week(), 0.0))) as _,
                af2_s_s2: (k.af[2]) as _,
                af1_s_s: (k.af[1]) as _,
                af0_s: (k.af[0]) as _,
                iodc: k.iode,
                tgd_s: (k.group_delay) as _,
                sv_health_ind: u8::from(!k.healthy),
            })),
            Constellation::BeiDou => {
                let (week, _) = k.toe.to_bdt();
                let toc_sow = k.toc.diff(GpsTime::from_bdt(week, 0.0));
                Message::Msg1042(kepler_message!(Msg1042T, k, {
                    bds_satellite_id: k.sat.prn,
                    bds_week_number: week.rem_euclid(8192) as u16,
                    aode: k.iode.min(31) as u8,
                    toc_s: (toc_sow - SECONDS_PER_WEEK * libm::floor(toc_sow / SECONDS_PER_WEEK)) as _,
                    a2_s_s2: (k.af[2]) as _,
                    a1_s_s: (k.af[1]) as _,
                    a0_s: (k.af[0]) as _,
                    tgd1_s: (k.group_delay) as _,
                    sv_health_flag: u8::from(!k.healthy),
                }))
            }
            Constellation::Galileo => Message::Msg1046(kepler_message!(Msg1046T, k, {
                gal_satellite_id: k.sat.prn,
                gal_week_number: (k.toe.week() - 1024).rem_euclid(4096) as u16,
                iodnav: k.iode.min(1023),
                toc_s: (k.toc.nearest_to(k.toe).diff(GpsTime::new(k.toe.week(), 0.0))) as _,
                af2_s_s2: (k.af[2]) as _,
                af1_s_s: (k.af[1]) as _,
                af0_s: (k.af[0]) as _,
                bgd_e1_e5b_s: (k.group_delay) as _,
                e1_b_sig_health_ind: u8::from(!k.healthy),
            })),
            Constellation::Glonass => return None,
        },
    };
    build(&message, out)
}

/// The MSM7 frames of `epoch` into `out`, one per constellation present, the last with the
/// multiple-message flag clear; `glonass_channel` gives the GLONASS frequency channels.
/// Returns the bytes written.
pub fn encode_observations(epoch: &ObsEpoch, station: u16, glonass_channel: &dyn Fn(SatId) -> i8, out: &mut [u8]) -> Option<usize> {
    let present: heapless::Vec<Constellation, 4> = Constellation::ALL.iter().copied().filter(|c| epoch.observations.iter().any(|o| o.sat.constellation == *c)).collect();
    let mut written = 0;
    for (k, c) in present.iter().enumerate() {
        let more = k + 1 < present.len();
        let message = msm::encode(*c, epoch, station, more, glonass_channel)?;
        written += build(&message, out.get_mut(written..)?)?;
    }
    Some(written)
}

/// An MSM7 (GPS) without observations at `t`: marks the time in a stream without a base.
pub fn encode_time_marker(t: GpsTime, station: u16, out: &mut [u8]) -> Option<usize> {
    build(&msm::encode(Constellation::Gps, &ObsEpoch::new(t), station, false, &|_| 0)?, out)
}

/// MSM7 field mapping, one set of functions per constellation (the rtcm-rs types differ).
mod msm {
    use super::*;

    /// Epoch time of a GPS-like MSM (tow in ms of the constellation's week) in GPS time.
    fn tow_time(tow_ms: u32, offset_s: f64, reference: GpsTime) -> GpsTime {
        GpsTime::new(reference.week(), f64::from(tow_ms) / 1000.0 + offset_s).nearest_to(reference)
    }

    /// Code (m) from rough integer ms, rough mod-1-ms and fine ms.
    fn code(integer_ms: Option<u8>, mod1: f64, fine: Option<f64>) -> Option<f64> {
        Some((f64::from(integer_ms?) + mod1 + fine?) * RANGE_MS)
    }

    /// Rough (integer ms, mod-1-ms) and fine (ms) parts of a code (m).
    fn split_code(code_m: f64) -> (u8, f64, f64) {
        let ms = code_m / RANGE_MS;
        let rough = libm::round(ms * 1024.0) / 1024.0;
        let integer = libm::floor(rough);
        (integer.clamp(0.0, 254.0) as u8, rough - integer, ms - rough)
    }

    /// Range rate (m/s) ↔ Doppler (Hz) of the main signal.
    fn doppler(rate: f64, c: Constellation, channel: i8) -> f64 {
        -rate * carrier_frequency(c, channel) / SPEED_OF_LIGHT
    }

    macro_rules! msm7 {
        ($decode:ident, $t:ident, $sig_id:expr, $c:expr, $channel:expr, $time:expr) => {
            pub fn $decode(m: &rtcm_rs::msg::$t, reference: GpsTime) -> Result<MsmObservations, RtcmError> {
                let c: Constellation = $c;
                let time = ($time)(m, reference);
                let mut out = MsmObservations { constellation: c, time, more: m.msm_multiple_message_flag != 0, observations: heapless::Vec::new() };
                for s in m.data_segment.signal_data.iter() {
                    if s.signal_id != $sig_id {
                        continue;
                    }
                    let Some(sat_data) = m.data_segment.satellite_data.iter().find(|d| d.satellite_id == s.satellite_id) else { continue };
                    let Some(sat) = SatId::new(c, s.satellite_id) else { continue };
                    let Some(code) = code(sat_data.gnss_satellite_rough_range_integer_ms, sat_data.gnss_satellite_rough_range_mod1ms_ms, s.gnss_signal_fine_pseudorange_ext_ms) else { continue };
                    let channel: i8 = ($channel)(sat_data);
                    let rate = sat_data.gnss_satellite_rough_phaserange_rates_m_s.zip(s.gnss_signal_fine_phaserange_rate_m_s).map(|(r, f)| f64::from(r) + f);
                    let obs = Observation { sat, code, doppler: rate.map(|r| doppler(r, c, channel)), cn0: s.gnss_signal_cnr_ext_dbhz };
                    if out.observations.push(obs).is_err() {
                        break;
                    }
                }
                Ok(out)
            }
        };
    }

    use rtcm_rs::msg::{BdsSigId, GalSigId, GloSigId, GpsSigId, Msg1077T, Msg1087T, Msg1097T, Msg1127T, Msm57GloSat, Msm57Sat};
    const NO_CHANNEL: fn(&Msm57Sat) -> i8 = |_| 0;
    msm7!(decode_1077, Msg1077T, GpsSigId::new(1, 'C'), Constellation::Gps, NO_CHANNEL, |m: &Msg1077T, r| tow_time(m.gps_epoch_time_ms, 0.0, r));
    msm7!(decode_1097, Msg1097T, GalSigId::new(1, 'C'), Constellation::Galileo, NO_CHANNEL, |m: &Msg1097T, r| tow_time(m.gal_epoch_time_ms, 0.0, r));
    msm7!(decode_1127, Msg1127T, BdsSigId::new(2, 'I'), Constellation::BeiDou, NO_CHANNEL, |m: &Msg1127T, r| tow_time(m.bds_epoch_time_ms, 14.0, r));
    msm7!(decode_1087, Msg1087T, GloSigId::new(1, 'C'), Constellation::Glonass, |d: &Msm57GloSat| d.glonass_satellite_frequency_channel_number.unwrap_or(0), |m: &Msg1087T, r| glonass_time_of_day(f64::from(m.glo_epoch_time_ms) / 1000.0, r));

    /// The MSM7 message of `epoch`'s observations of constellation `c`.
    pub fn encode(c: Constellation, epoch: &ObsEpoch, station: u16, more: bool, glonass_channel: &dyn Fn(SatId) -> i8) -> Option<Message> {
        let obs = epoch.observations.iter().filter(|o| o.sat.constellation == c);
        let t = epoch.time;
        macro_rules! build_msm {
            ($t:ident, $data:ident, $sigt:ident, $sig_id:expr, $variant:ident, $sat:expr, $time:expr) => {{
                let mut data = rtcm_rs::msg::$data::default();
                for o in obs {
                    let (integer, mod1, fine) = split_code(o.code);
                    let channel = glonass_channel(o.sat);
                    let rate = o.doppler.map(|d| -d * SPEED_OF_LIGHT / carrier_frequency(c, channel));
                    let rough_rate = rate.map(|r| libm::round(r).clamp(-8191.0, 8191.0));
                    data.satellite_data.push(($sat)(o.sat.prn, integer, mod1, rough_rate.map(|r| r as i16), channel));
                    data.signal_data.push(rtcm_rs::msg::$sigt {
                        satellite_id: o.sat.prn,
                        signal_id: $sig_id,
                        gnss_signal_fine_pseudorange_ext_ms: Some(fine),
                        gnss_signal_fine_phaserange_ext_ms: None,
                        gnss_phaserange_lock_time_ext_ind: 0,
                        half_cycle_ambiguity_ind: 0,
                        gnss_signal_cnr_ext_dbhz: o.cn0,
                        gnss_signal_fine_phaserange_rate_m_s: rate.zip(rough_rate).map(|(r, rr)| r - rr),
                    });
                }
                let mut m = rtcm_rs::msg::$t { reference_station_id: station, msm_multiple_message_flag: u8::from(more), data_segment: data, ..Default::default() };
                ($time)(&mut m);
                Message::$variant(m)
            }};
        }
        let sat = |id: u8, integer: u8, mod1: f64, rate: Option<i16>, _: i8| Msm57Sat {
            satellite_id: id,
            gnss_satellite_rough_range_integer_ms: Some(integer),
            reserved_8_4: 0,
            gnss_satellite_rough_range_mod1ms_ms: mod1,
            gnss_satellite_rough_phaserange_rates_m_s: rate,
        };
        let glo_sat = |id: u8, integer: u8, mod1: f64, rate: Option<i16>, channel: i8| Msm57GloSat {
            satellite_id: id,
            gnss_satellite_rough_range_integer_ms: Some(integer),
            glonass_satellite_frequency_channel_number: Some(channel),
            gnss_satellite_rough_range_mod1ms_ms: mod1,
            gnss_satellite_rough_phaserange_rates_m_s: rate,
        };
        let ms = |seconds: f64| libm::round(seconds * 1000.0) as u32;
        Some(match c {
            Constellation::Gps => build_msm!(Msg1077T, Msg1077Data, Msg1077Sig, GpsSigId::new(1, 'C'), Msg1077, sat, |m: &mut Msg1077T| m.gps_epoch_time_ms = ms(t.tow())),
            Constellation::Galileo => build_msm!(Msg1097T, Msg1097Data, Msg1097Sig, GalSigId::new(1, 'C'), Msg1097, sat, |m: &mut Msg1097T| m.gal_epoch_time_ms = ms(t.tow())),
            Constellation::BeiDou => build_msm!(Msg1127T, Msg1127Data, Msg1127Sig, BdsSigId::new(2, 'I'), Msg1127, sat, |m: &mut Msg1127T| m.bds_epoch_time_ms = ms(t.to_bdt().1)),
            Constellation::Glonass => build_msm!(Msg1087T, Msg1087Data, Msg1087Sig, GloSigId::new(1, 'C'), Msg1087, glo_sat, |m: &mut Msg1087T| m.glo_epoch_time_ms = ms(t.diff(glonass_day_start(t)))),
        })
    }
}
