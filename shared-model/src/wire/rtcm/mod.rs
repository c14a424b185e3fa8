//! RTCM 3 for the base link: framing (`0xD3`, 10-bit length, CRC-24Q) for the streaming
//! [`crate::wire::framing::FrameDecoder`], and the messages DLE-PVT uses, decoded into and encoded
//! from `shared-model` types: MSM4 to MSM7 observations of the four constellations (main
//! signal only, [`msm`]), 1005/1006 station position, and the broadcast ephemerides
//! 1019 (GPS), 1020 (GLONASS), 1042 (BeiDou), 1046 (Galileo I/NAV). The MSMs are coded here
//! (the common message: a bit reader with bounds checks and a small stack); the other
//! messages' field coding is the `rtcm-rs` crate's, mapped to our types with the ambiguous
//! times resolved against a reference time. Malformed bytes give errors, never panics.

use crate::gnss::ephemeris::{Ephemeris, GlonassEphemeris, KeplerEphemeris};
use crate::gnss::observables::ObsEpoch;
use crate::gnss::satellite::{Constellation, SatId};
use crate::gnss::time::{resolve_week_rollover, GpsTime, SECONDS_PER_WEEK};
use crate::wire::framing::{self, Protocol};
use crate::wire::EncodeError;
use crate::{Vec3, SPEED_OF_LIGHT};
use core::f64::consts::PI;
use rtcm_rs::msg::{Msg1005T, Msg1019T, Msg1020T, Msg1042T, Msg1046T};
use rtcm_rs::{Message, MessageBuilder, MessageFrame};

pub mod msm;
pub use msm::{MsmHeader, MsmKind};

/// Preamble of every frame.
pub const PREAMBLE: u8 = 0xD3;
/// Largest frame: 3 header bytes, 1023 payload bytes, 3 CRC bytes.
pub const MAX_FRAME: usize = 1029;
/// Metres per millisecond of range.
const RANGE_MS: f64 = SPEED_OF_LIGHT / 1000.0;

/// The CRC-24Q generator polynomial, x^24 + ... + 1.
const CRC24Q_POLY: u32 = 0x0186_4CFB;

/// `r · x^8 mod G` for a remainder `r` of 24 bits.
const fn times_x8(mut r: u32) -> u32 {
    let mut k = 0;
    while k < 8 {
        r <<= 1;
        if r & 0x0100_0000 != 0 {
            r ^= CRC24Q_POLY;
        }
        k += 1;
    }
    r
}

/// The CRC after one byte from a zero state, per byte value (the byte-wise CRC's table).
static CRC24Q_TABLE: [u32; 256] = {
    let mut t = [0; 256];
    let mut i = 0;
    while i < 256 {
        #[allow(clippy::indexing_slicing)] // constant evaluation: an index error fails the build
        {
            t[i] = times_x8((i as u32) << 16);
        }
        i += 1;
    }
    t
};

/// `r · x mod G` for a remainder `r` of 24 bits.
const fn times_x(r: u32) -> u32 {
    let r = r << 1;
    if r & 0x0100_0000 != 0 {
        r ^ CRC24Q_POLY
    } else {
        r
    }
}

/// `a · b mod G` bit by bit (carry-less, remainders of 24 bits): the definition, used to build
/// the product tables.
const fn times_mod_bitwise(mut a: u32, mut b: u32) -> u32 {
    let mut r = 0;
    while b != 0 {
        if b & 1 != 0 {
            r ^= a;
        }
        b >>= 1;
        a = times_x(a);
    }
    r
}

/// The product by a constant remainder `p`: entry `[k][d]` is `d · x^(4k) · p mod G`, so
/// that `a · p` is the XOR of one entry per 4-bit digit of `a`.
type ProductTable = [[u32; 16]; 6];

const fn product_table(p: u32) -> ProductTable {
    let mut t = [[0; 16]; 6];
    let mut k = 0;
    while k < 6 {
        let mut d = 0;
        while d < 16 {
            #[allow(clippy::indexing_slicing)] // constant evaluation: an index error fails the build
            {
                t[k][d] = times_mod_bitwise(times_mod_bitwise(d as u32, 1 << (4 * k)), p);
            }
            d += 1;
        }
        k += 1;
    }
    t
}

/// Frame lengths as `n = 32·h + l`: the products by `x^(8l)` for `l` in `0..32` (`LOW`) and by
/// `x^(256h)` for `h` in `0..=MAX_FRAME / 32` (`HIGH`), 25 KiB of flash together.
const LENGTH_DIGIT: usize = 32;

const fn shift_tables<const M: usize>(bytes_per_step: usize) -> [ProductTable; M] {
    let mut t = [[[0; 16]; 6]; M];
    let mut power = 1; // x^(8 · bytes_per_step · m) mod G
    let mut m = 0;
    while m < M {
        #[allow(clippy::indexing_slicing)] // constant evaluation: an index error fails the build
        {
            t[m] = product_table(power);
        }
        let mut b = 0;
        while b < bytes_per_step {
            power = times_x8(power);
            b += 1;
        }
        m += 1;
    }
    t
}

static LOW_SHIFTS: [ProductTable; LENGTH_DIGIT] = shift_tables(1);
static HIGH_SHIFTS: [ProductTable; MAX_FRAME / LENGTH_DIGIT + 1] = shift_tables(LENGTH_DIGIT);

/// `a · p mod G` from the table of `p`.
fn times(a: u32, table: &ProductTable) -> u32 {
    table.iter().enumerate().fold(0, |r, (k, digits)| r ^ digits.get(((a >> (4 * k)) & 0xF) as usize).copied().unwrap_or(0))
}

/// `a · x^(8n) mod G`: what `n` more bytes do to a CRC state `a` (two table products; `None`
/// for `n` past [`MAX_FRAME`]).
fn shifted_by_bytes(a: u32, n: usize) -> Option<u32> {
    if n > MAX_FRAME {
        return None;
    }
    let (low, high) = (LOW_SHIFTS.get(n % LENGTH_DIGIT)?, HIGH_SHIFTS.get(n / LENGTH_DIGIT)?);
    Some(times(times(a, low), high))
}

/// The CRC-24Q state after one more byte (table-driven).
fn crc24q_advance(crc: u32, byte: u8) -> u32 {
    let index = ((crc >> 16) as u8 ^ byte) as usize;
    ((crc << 8) & 0x00FF_FFFF) ^ CRC24Q_TABLE.get(index).copied().unwrap_or(0)
}

/// CRC-24Q (polynomial 0x1864CFB, zero initial state, no final XOR).
pub fn crc24q(data: &[u8]) -> u32 {
    data.iter().fold(0, |crc, &b| crc24q_advance(crc, b))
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
    /// The running CRC-24Q state of the stream, shifted into the word's top 24 bits: a byte
    /// step is then `(s ^ T[(s >> 24) ^ byte]) << 8`, with no masking.
    type Digest = u32;
    const EMPTY: u32 = 0;
    #[inline(always)]
    fn step(shifted: u32, byte: u8) -> u32 {
        (shifted ^ CRC24Q_TABLE.get(((shifted >> 24) ^ u32::from(byte)) as usize).copied().unwrap_or(0)) << 8
    }
    const CHECKED_FROM: usize = 0;
    const TRAILER: usize = 0;
    /// A frame with its CRC appended leaves a zero CRC: the state after it equals the state
    /// `s` before it times `x^(8n) mod G` (the CRC is linear in the bytes).
    #[inline(always)]
    fn verify(n: usize, start: u32, end: u32, _last: [u8; 2]) -> bool {
        match shifted_by_bytes(start >> 8, n) {
            Some(shifted) if n >= 6 => end >> 8 == shifted,
            _ => false,
        }
    }
}

/// Streaming RTCM 3 frame decoder with an `N`-byte buffer (every frame, [`MAX_FRAME`] bytes,
/// from `N` = 1 093 on: see [`framing::FrameDecoder::MAX_FRAME`]).
pub type FrameDecoder<const N: usize> = framing::FrameDecoder<Rtcm3, N>;

/// What a base frame carries.
#[derive(Clone, Debug, PartialEq)]
pub enum BaseMessage {
    /// MSM observations: the header; [`msm::read_observations`] places them.
    Observations(MsmHeader),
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

/// The message number of a frame (12 bits after the header).
pub fn message_number(frame: &[u8]) -> Option<u16> {
    let (a, b) = (*frame.get(3)?, *frame.get(4)?);
    Some((u16::from(a) << 4) | (u16::from(b) >> 4))
}

/// Frames the `payload_len` payload bytes already at `out[3..]`: preamble, length, CRC-24Q.
/// Returns the frame length.
fn frame(payload_len: usize, out: &mut [u8]) -> Result<usize, EncodeError> {
    let length = u16::try_from(payload_len).ok().filter(|n| *n <= 1023).ok_or(EncodeError::Unrepresentable("a payload over 1023 bytes"))?;
    let (framed, crc_bytes) = out.get_mut(..6 + payload_len).and_then(|o| o.split_at_mut_checked(3 + payload_len)).ok_or(EncodeError::BufferTooSmall)?;
    framed.get_mut(..3).ok_or(EncodeError::BufferTooSmall)?.copy_from_slice(&[PREAMBLE, (length >> 8) as u8, length as u8]);
    let crc = crc24q(framed);
    crc_bytes.copy_from_slice(&crc.to_be_bytes()[1..]);
    Ok(6 + payload_len)
}

/// Decodes a verified frame; `reference` resolves week numbers and GLONASS days (the
/// current time, to within a few days).
// Kept out of line: callers' stack frames stay small on the MCU.
#[inline(never)]
pub fn decode(frame: &[u8], reference: GpsTime) -> Result<BaseMessage, RtcmError> {
    let number = message_number(frame).ok_or(RtcmError::Malformed)?;
    if let Some((c, kind)) = msm::classify(number) {
        return msm::decode_header(frame, c, kind, reference).map(BaseMessage::Observations);
    }
    let message = MessageFrame::new(frame).map_err(|_| RtcmError::Malformed)?.get_message();
    match message {
        Message::Msg1005(m) => {
            Ok(BaseMessage::StationPosition(Vec3::new(m.antenna_ref_point_ecef_x_m, m.antenna_ref_point_ecef_y_m, m.antenna_ref_point_ecef_z_m)))
        }
        Message::Msg1006(m) => {
            Ok(BaseMessage::StationPosition(Vec3::new(m.antenna_ref_point_ecef_x_m, m.antenna_ref_point_ecef_y_m, m.antenna_ref_point_ecef_z_m)))
        }
        Message::Msg1019(m) => gps_ephemeris(&m, reference).map(BaseMessage::Ephemeris),
        Message::Msg1020(m) => glonass_ephemeris(&m, reference).map(BaseMessage::Ephemeris),
        Message::Msg1042(m) => beidou_ephemeris(&m, reference).map(BaseMessage::Ephemeris),
        Message::Msg1046(m) => galileo_ephemeris(&m, reference).map(BaseMessage::Ephemeris),
        Message::Corrupt | Message::Empty => Err(RtcmError::Malformed),
        _ => Err(RtcmError::Unsupported(number)),
    }
}

/// Encodes `message` into `out`; returns the frame length.
fn build(message: &Message, out: &mut [u8]) -> Result<usize, EncodeError> {
    let mut builder = MessageBuilder::new();
    let frame = builder.build_message(message).map_err(|_| EncodeError::Unrepresentable("a field outside its RTCM range"))?;
    out.get_mut(..frame.len()).ok_or(EncodeError::BufferTooSmall)?.copy_from_slice(frame);
    Ok(frame.len())
}

/// A 1005 frame (station position, GPS/GLONASS/Galileo flags set) into `out`.
pub fn encode_station(position: &Vec3, station: u16, out: &mut [u8]) -> Result<usize, EncodeError> {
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
    let week = resolve_week_rollover(m.gal_week_number, 4096, reference.week().saturating_sub(1024));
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
pub fn encode_ephemeris(eph: &Ephemeris, out: &mut [u8]) -> Result<usize, EncodeError> {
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
                gal_week_number: k.toe.week().saturating_sub(1024).rem_euclid(4096) as u16,
                iodnav: k.iode.min(1023),
                toc_s: (k.toc.nearest_to(k.toe).diff(GpsTime::new(k.toe.week(), 0.0))) as _,
                af2_s_s2: (k.af[2]) as _,
                af1_s_s: (k.af[1]) as _,
                af0_s: (k.af[0]) as _,
                bgd_e1_e5b_s: (k.group_delay) as _,
                e1_b_sig_health_ind: u8::from(!k.healthy),
            })),
            Constellation::Glonass => return Err(EncodeError::Unrepresentable("a GLONASS satellite in a Keplerian ephemeris")),
        },
    };
    build(&message, out)
}

/// The MSM frames (`kind`) of `epoch` into `out`, one per constellation present, the last
/// with the multiple-message flag clear; `glonass_channel` gives the GLONASS frequency
/// channels. Returns the bytes written.
pub fn encode_observations(epoch: &ObsEpoch, kind: MsmKind, station: u16, glonass_channel: &dyn Fn(SatId) -> i8, out: &mut [u8]) -> Result<usize, EncodeError> {
    let present: heapless::Vec<Constellation, 4> =
        Constellation::ALL.iter().copied().filter(|c| epoch.observations.iter().any(|o| o.sat.constellation == *c)).collect();
    let mut written = 0;
    for (k, c) in present.iter().enumerate() {
        let more = k + 1 < present.len();
        written += msm::encode(*c, kind, epoch, station, more, glonass_channel, out.get_mut(written..).ok_or(EncodeError::BufferTooSmall)?)?;
    }
    Ok(written)
}

/// A GPS MSM7 without observations at `t`: marks the time in a stream without a base.
pub fn encode_time_marker(t: GpsTime, station: u16, out: &mut [u8]) -> Result<usize, EncodeError> {
    msm::encode(Constellation::Gps, MsmKind::MSM7, &ObsEpoch::new(t), station, false, &|_| 0, out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn the_table_products_equal_zero_bytes_through_the_crc(a in 0u32..1 << 24, n in 0usize..=MAX_FRAME) {
            let zeros = (0..n).fold(a, |d, _| crc24q_advance(d, 0));
            prop_assert_eq!(shifted_by_bytes(a, n), Some(zeros));
        }
    }

    #[test]
    fn a_frame_verifies_from_the_digests_at_its_ends() {
        // x^(8n) mod G shifts the state before a frame to the state after it when its CRC holds.
        let mut frame = vec![PREAMBLE, 0, 4, 1, 2, 3, 4];
        let crc = crc24q(&frame);
        frame.extend_from_slice(&crc.to_be_bytes()[1..]);
        let before = 0x00AB_CDEF;
        let after = frame.iter().fold(before, |d, &b| crc24q_advance(d, b));
        assert_eq!(Some(after), shifted_by_bytes(before, frame.len()));
    }
}
