//! NMEA 0183 (version 4.10) sentences of one fix: GGA, RMC, GSA and GST, as receivers write
//! them. The talker is `GP`, `GL`, `GA` or `GB` when one constellation contributes and `GN`
//! when several do; GSA is written once per constellation with its NMEA 4.10 system id (1 GPS,
//! 2 GLONASS, 3 Galileo, 4 BeiDou; GLONASS slots numbered 65-96), at most 12 satellites per
//! sentence. Times are UTC (GPS time less the leap seconds in force).
//!
//! Heights: GGA's altitude is above the geoid (mean sea level), its geoid separation the
//! EGM2008 undulation from [`crate::gnss::geoid`] (a 3° grid), so altitude + separation is the
//! WGS-84 ellipsoidal height, as NMEA defines it.

use crate::fix::validity::Dops;
use crate::gnss::geometry::{ecef_to_geodetic, enu_rotation};
use crate::gnss::satellite::{Constellation, SatId};
use crate::gnss::time::GpsTime;
use crate::{Mat3, Vec3};
use core::fmt::{self, Write};

/// Knots per m/s.
const KNOTS_PER_MPS: f64 = 3600.0 / 1852.0;

/// What the sentences say about one fix.
#[derive(Debug, Clone, Copy)]
pub struct NmeaFix<'a> {
    /// GPS time of the fix.
    pub time: GpsTime,
    /// ECEF position (m).
    pub pos: Vec3,
    /// ECEF velocity (m/s), when solved.
    pub velocity: Option<Vec3>,
    /// Satellites in the fix.
    pub satellites: &'a [SatId],
    /// DOPs of the fix's geometry.
    pub dops: Option<Dops>,
    /// Single-differenced against a base (GGA quality 2, RMC mode `D`) rather than
    /// standalone (1, `A`).
    pub differential: bool,
    /// ECEF position covariance (m²) the GST sentence reports.
    pub covariance: Option<Mat3>,
}

const SYSTEMS: [Constellation; 4] = [Constellation::Gps, Constellation::Glonass, Constellation::Galileo, Constellation::BeiDou];

fn system_id(c: Constellation) -> u8 {
    match c {
        Constellation::Gps => 1,
        Constellation::Glonass => 2,
        Constellation::Galileo => 3,
        Constellation::BeiDou => 4,
    }
}

/// The satellite number NMEA 4.10 writes (GLONASS slot + 64).
fn nmea_number(s: SatId) -> u8 {
    match s.constellation {
        Constellation::Glonass => s.prn.saturating_add(64),
        _ => s.prn,
    }
}

impl NmeaFix<'_> {
    fn uses(&self, c: Constellation) -> bool {
        self.satellites.iter().any(|s| s.constellation == c)
    }

    /// `GP`, `GL`, `GA`, `GB` for one constellation, `GN` for several (or none).
    fn talker(&self) -> &'static str {
        let mut used = SYSTEMS.iter().filter(|c| self.uses(**c));
        match (used.next(), used.next()) {
            (Some(Constellation::Gps), None) => "GP",
            (Some(Constellation::Glonass), None) => "GL",
            (Some(Constellation::Galileo), None) => "GA",
            (Some(Constellation::BeiDou), None) => "GB",
            _ => "GN",
        }
    }
}

/// `v` into `[0, m)`.
fn wrap(v: f64, m: f64) -> f64 {
    v - m * libm::floor(v / m)
}

/// A DOP or σ field: 1, 2 or 3 decimal places (more are written as 3), empty when unknown or
/// not finite. The precision is spelled out per case: a run-time precision (`{:.*}`) would link
/// core's shortest-representation float formatter (5 KiB) into the firmware beside the fixed one.
struct Field(Option<f64>, usize);

impl fmt::Display for Field {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.0 {
            Some(v) if v.is_finite() => {
                let v = v.clamp(-9.9e8, 9.9e8);
                match self.1 {
                    0 | 1 => write!(f, "{v:.1}"),
                    2 => write!(f, "{v:.2}"),
                    _ => write!(f, "{v:.3}"),
                }
            }
            _ => Ok(()),
        }
    }
}

/// `hhmmss.ss` of a UTC instant.
struct Clock(crate::gnss::time::Calendar);

impl fmt::Display for Clock {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:02}{:02}{:05.2}", self.0.hour, self.0.minute, self.0.second)
    }
}

/// UTC calendar of a GPS-time instant, rounded to the hundredth of a second NMEA writes.
fn utc(t: GpsTime) -> crate::gnss::time::Calendar {
    let u = t.add_seconds(-f64::from(t.leap_seconds()));
    GpsTime::new(u.week(), libm::round(u.tow() * 100.0) / 100.0).to_calendar()
}

/// `ddmm.mmmmm,N,dddmm.mmmmm,E` of a position.
struct LatLon(f64, f64);

impl fmt::Display for LatLon {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let split = |v: f64| {
            let a = libm::fabs(v);
            // Minutes rounded to the five places written, carried into the degrees.
            let minutes = libm::round(a * 60.0 * 1e5) / 1e5;
            let deg = libm::floor(minutes / 60.0);
            (deg as u32, minutes - deg * 60.0)
        };
        let ((ld, lm), (od, om)) = (split(self.0), split(self.1));
        let (ns, ew) = (if self.0 >= 0.0 { 'N' } else { 'S' }, if self.1 >= 0.0 { 'E' } else { 'W' });
        write!(f, "{ld:02}{lm:08.5},{ns},{od:03}{om:08.5},{ew}")
    }
}

/// Writes `$<body>*<checksum>\r\n`, the body produced by `body` into a bounded buffer.
fn sentence<W: Write>(out: &mut W, body: impl FnOnce(&mut heapless::String<96>) -> fmt::Result) -> fmt::Result {
    let mut b: heapless::String<96> = heapless::String::new();
    body(&mut b)?;
    let ck = b.bytes().fold(0u8, |c, x| c ^ x);
    write!(out, "${b}*{ck:02X}\r\n")
}

/// TXT: one notice (`$GNTXT,01,01,02,<text>`), as receivers announce themselves at boot;
/// `text` is cut to what the sentence's 82 characters hold, and its characters that NMEA
/// reserves (`$ * ! , \ ^ ~`) or cannot carry (control and non-ASCII) are left out.
pub fn txt<W: Write>(text: &str, out: &mut W) -> fmt::Result {
    sentence(out, |b| {
        b.push_str("GNTXT,01,01,02,").map_err(|_| fmt::Error)?;
        let allowed = |c: &char| (c.is_ascii_graphic() || *c == ' ') && !"$*!,\\^~".contains(*c);
        for c in text.chars().filter(allowed).take(61) {
            b.push(c).map_err(|_| fmt::Error)?;
        }
        Ok(())
    })
}

/// GGA: time, position, quality, satellites, HDOP, altitude (module documentation).
pub fn gga<W: Write>(fix: &NmeaFix<'_>, out: &mut W) -> fmt::Result {
    let g = ecef_to_geodetic(&fix.pos);
    let separation = crate::gnss::geoid::undulation_m(g.lat, g.lon);
    let quality = if fix.differential { 2 } else { 1 };
    let n = fix.satellites.len().min(99);
    sentence(out, |b| {
        write!(
            b,
            "{}GGA,{},{},{quality},{n:02},{},{:.3},M,{separation:.3},M,,",
            fix.talker(),
            Clock(utc(fix.time)),
            LatLon(g.lat.to_degrees(), g.lon.to_degrees()),
            Field(fix.dops.map(|d| d.hdop.min(99.9)), 1),
            g.height - separation
        )
    })
}

/// RMC: time, status, position, speed over ground (knots), course (degrees true), date, mode.
pub fn rmc<W: Write>(fix: &NmeaFix<'_>, out: &mut W) -> fmt::Result {
    let g = ecef_to_geodetic(&fix.pos);
    let enu = fix.velocity.map(|v| enu_rotation(&g) * v);
    let speed = enu.map(|v| libm::sqrt(v.x * v.x + v.y * v.y));
    let course = enu.map(|v| wrap(libm::atan2(v.x, v.y).to_degrees(), 360.0));
    let c = utc(fix.time);
    let mode = if fix.differential { 'D' } else { 'A' };
    sentence(out, |b| {
        write!(
            b,
            "{}RMC,{},A,{},{},{},{:02}{:02}{:02},,,{mode},V",
            fix.talker(),
            Clock(c),
            LatLon(g.lat.to_degrees(), g.lon.to_degrees()),
            Field(speed.map(|s| s * KNOTS_PER_MPS), 2),
            Field(course, 1),
            c.day,
            c.month,
            c.year.rem_euclid(100)
        )
    })
}

/// GSA, one sentence per constellation and 12 satellites: automatic mode, 3D fix, the
/// satellites' numbers, PDOP, HDOP, VDOP and the system id.
pub fn gsa<W: Write>(fix: &NmeaFix<'_>, out: &mut W) -> fmt::Result {
    let talker = fix.talker();
    for c in SYSTEMS {
        let mut numbers = fix.satellites.iter().filter(|s| s.constellation == c).map(|s| nmea_number(*s)).peekable();
        while numbers.peek().is_some() {
            let chunk: heapless::Vec<u8, 12> = numbers.by_ref().take(12).collect();
            sentence(out, |b| {
                write!(b, "{talker}GSA,A,3")?;
                for k in 0..12 {
                    match chunk.get(k) {
                        Some(n) => write!(b, ",{n:02}")?,
                        None => b.write_char(',')?,
                    }
                }
                let d = fix.dops;
                write!(
                    b,
                    ",{},{},{},{}",
                    Field(d.map(|d| d.pdop.min(99.9)), 1),
                    Field(d.map(|d| d.hdop.min(99.9)), 1),
                    Field(d.map(|d| d.vdop.min(99.9)), 1),
                    system_id(c)
                )
            })?;
        }
    }
    Ok(())
}

/// GST: time, range residual RMS (empty: not reported), the horizontal error ellipse's
/// semi-major and semi-minor 1σ axes (m) and the semi-major axis' orientation (degrees from
/// true north), then the latitude, longitude and height 1σ (m), all from the covariance.
pub fn gst<W: Write>(fix: &NmeaFix<'_>, out: &mut W) -> fmt::Result {
    let Some(cov) = fix.covariance else { return Ok(()) };
    let g = ecef_to_geodetic(&fix.pos);
    let r = enu_rotation(&g);
    let c = r * cov * r.transpose();
    let (ee, nn, en, uu) = (c.m11.max(0.0), c.m22.max(0.0), c.m12, c.m33.max(0.0));
    // Eigenvalues of the east-north block and the major axis' bearing from north.
    let mean = 0.5 * (ee + nn);
    let spread = libm::sqrt(0.25 * (ee - nn) * (ee - nn) + en * en);
    let (major, minor) = (libm::sqrt(mean + spread), libm::sqrt((mean - spread).max(0.0)));
    let orientation = wrap((0.5 * libm::atan2(2.0 * en, nn - ee)).to_degrees(), 180.0);
    sentence(out, |b| {
        write!(
            b,
            "{}GST,{},,{},{},{},{},{},{}",
            fix.talker(),
            Clock(utc(fix.time)),
            Field(Some(major), 3),
            Field(Some(minor), 3),
            Field(Some(orientation), 1),
            Field(Some(libm::sqrt(nn)), 3),
            Field(Some(libm::sqrt(ee)), 3),
            Field(Some(libm::sqrt(uu)), 3)
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gnss::geometry::{geodetic_to_ecef, Geodetic};

    #[test]
    fn a_notice_is_one_checksummed_txt_sentence_cut_to_length() {
        let mut out: heapless::String<128> = heapless::String::new();
        txt("DLE-PVT ready", &mut out).unwrap();
        assert_eq!(out.as_str(), "$GNTXT,01,01,02,DLE-PVT ready*2A\r\n");
        let mut long: heapless::String<128> = heapless::String::new();
        txt(&"x*$,".repeat(40), &mut long).unwrap();
        assert!(long.len() <= 82 && !long[1..long.len() - 5].contains(['*', '$']) && long.matches(',').count() == 4, "{long}");
    }

    fn sat(c: Constellation, prn: u8) -> SatId {
        SatId::new(c, prn).unwrap()
    }

    fn fix<'a>(satellites: &'a [SatId]) -> NmeaFix<'a> {
        let g = Geodetic { lat: 22.30_f64.to_radians(), lon: 114.18_f64.to_radians(), height: 12.5 };
        let r = enu_rotation(&g);
        // 3 m east, 1 m north 1σ, uncorrelated; 5 m up.
        let enu = Mat3::from_diagonal(&Vec3::new(9.0, 1.0, 25.0));
        NmeaFix {
            time: GpsTime::new(2100, 90_018.0),
            pos: geodetic_to_ecef(&g),
            velocity: Some(r.transpose() * Vec3::new(1.0, 1.0, 0.0)),
            satellites,
            dops: Some(Dops { gdop: 2.5, pdop: 2.0, hdop: 1.2, vdop: 1.6 }),
            differential: false,
            covariance: Some(r.transpose() * enu * r),
        }
    }

    fn text(write: impl Fn(&mut heapless::String<1024>) -> fmt::Result) -> heapless::String<1024> {
        let mut s = heapless::String::new();
        write(&mut s).unwrap();
        s
    }

    #[test]
    fn one_system_gets_its_talker_and_several_get_gn() {
        let gps = [sat(Constellation::Gps, 3), sat(Constellation::Gps, 17)];
        // Altitude above the geoid and the separation, summing to the 12.5 m ellipsoidal height.
        let n = crate::gnss::geoid::undulation_m(22.30_f64.to_radians(), 114.18_f64.to_radians());
        let heights = format!("{:.3},M,{n:.3},M,,*", 12.5 - n);
        assert!(n.abs() > 0.5, "Hong Kong's geoid is not the ellipsoid: {n}");
        let gga_text = text(|s| gga(&fix(&gps), s));
        assert!(gga_text.starts_with(&format!("$GPGGA,010000.00,2218.00000,N,11410.80000,E,1,02,1.2,{heights}")), "{gga_text}");
        let mixed = [sat(Constellation::Gps, 3), sat(Constellation::Glonass, 5), sat(Constellation::BeiDou, 14)];
        let gsa_text = text(|s| gsa(&fix(&mixed), s));
        let lines: heapless::Vec<&str, 8> = gsa_text.lines().collect();
        assert_eq!(lines.len(), 3, "{gsa_text}");
        assert!(lines[0].starts_with("$GNGSA,A,3,03,,,,,,,,,,,,2.0,1.2,1.6,1*"), "{gsa_text}");
        assert!(lines[1].starts_with("$GNGSA,A,3,69,"), "GLONASS slot 5 is 69: {gsa_text}");
        assert!(lines[2].contains(",14,") && lines[2].contains(",4*"));
    }

    #[test]
    fn rmc_has_speed_course_and_date_and_gst_the_ellipse() {
        let gps = [sat(Constellation::Gps, 3)];
        let r = text(|s| rmc(&fix(&gps), s));
        // √2 m/s = 2.75 kn towards the north-east, 2020-04-06 (GPS week 2100, Monday).
        assert!(r.starts_with("$GPRMC,010000.00,A,2218.00000,N,11410.80000,E,2.75,45.0,060420,,,A,V*"), "{r}");
        let g = text(|s| gst(&fix(&gps), s));
        assert!(g.starts_with("$GPGST,010000.00,,3.000,1.000,90.0,1.000,3.000,5.000*"), "{g}");
    }

    #[test]
    fn every_sentence_checksum_is_the_xor_of_its_body() {
        let gps = [sat(Constellation::Gps, 3)];
        let all = text(|s| {
            let f = fix(&gps);
            gga(&f, s)?;
            rmc(&f, s)?;
            gsa(&f, s)?;
            gst(&f, s)
        });
        for line in all.lines() {
            let (body, ck) = line[1..].split_once('*').unwrap();
            assert_eq!(u8::from_str_radix(ck, 16).unwrap(), body.bytes().fold(0, |c, x| c ^ x), "{line}");
        }
    }
}
