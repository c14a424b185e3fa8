//! RINEX 2 (GPS `N`, GLONASS `G`) and RINEX 3 (mixed or single-system) navigation files →
//! [`Ephemeris`] records and the GPS Klobuchar coefficients.
//!
//! Galileo: only I/NAV records are kept (the E1 signal's clock and BGD(E1,E5b)); F/NAV
//! records are counted and left out. Records of other systems (SBAS, QZSS, IRNSS) likewise.

use super::{epoch_calendar, sat_id, TimeScale};
use crate::error::{IngestError, Problem};
use crate::text::{column, parse_real, read_text};
use shared_model::gnss::atmosphere::Klobuchar;
use shared_model::gnss::ephemeris::{Ephemeris, GlonassEphemeris, KeplerEphemeris};
use shared_model::gnss::satellite::{Constellation, SatId};
use shared_model::gnss::time::GpsTime;
use shared_model::Vec3;
use std::path::Path;

/// Everything read from navigation files.
#[derive(Debug, Clone, Default)]
pub struct NavData {
    /// All usable ephemerides.
    pub ephemerides: Vec<Ephemeris>,
    /// GPS Klobuchar coefficients, when a header carries them.
    pub klobuchar: Option<Klobuchar>,
    /// Records left out (other systems, Galileo F/NAV).
    pub skipped_records: usize,
}

impl NavData {
    /// Adds the contents of another file.
    pub fn merge(&mut self, other: NavData) {
        self.ephemerides.extend(other.ephemerides);
        self.klobuchar = self.klobuchar.or(other.klobuchar);
        self.skipped_records += other.skipped_records;
    }
}

struct Layout {
    version: f64,
    /// System of a RINEX 2 file (its records carry only a number).
    v2_system: Constellation,
}

/// Reads a navigation file (plain or gzip).
pub fn read_nav(path: &Path) -> Result<NavData, IngestError> {
    parse_nav(path, &read_text(path)?)
}

/// Parses the `text` of a RINEX navigation file (`path` names it in errors).
pub fn parse_nav(path: &Path, text: &str) -> Result<NavData, IngestError> {
    let lines: Vec<&str> = text.lines().collect();
    let mut layout = None;
    let mut alpha = None;
    let mut beta = None;
    let mut body = None;
    for (i, line) in lines.iter().enumerate() {
        let err = |p: String| IngestError::at(path, i + 1, p);
        let four = |start: usize, width: usize| -> Result<[f64; 4], IngestError> {
            let mut v = [0.0; 4];
            for (k, slot) in v.iter_mut().enumerate() {
                *slot = parse_real(column(line, start + width * k, width)).map_err(err)?.unwrap_or(0.0);
            }
            Ok(v)
        };
        match column(line, 60, 20).trim() {
            "RINEX VERSION / TYPE" => {
                let version = parse_real(column(line, 0, 9)).map_err(err)?.ok_or_else(|| err("no version".into()))?;
                let kind = column(line, 20, 1);
                let v2_system = match (version < 3.0, kind) {
                    (true, "N") | (false, "N") => Constellation::Gps,
                    (true, "G") => Constellation::Glonass,
                    _ => return Err(err(format!("not a navigation file (type '{kind}')"))),
                };
                layout = Some(Layout { version, v2_system });
            }
            "ION ALPHA" => alpha = Some(four(2, 12)?),
            "ION BETA" => beta = Some(four(2, 12)?),
            "IONOSPHERIC CORR" => match column(line, 0, 4) {
                "GPSA" => alpha = Some(four(5, 12)?),
                "GPSB" => beta = Some(four(5, 12)?),
                _ => {}
            },
            "END OF HEADER" => {
                body = Some(i + 1);
                break;
            }
            _ => {}
        }
    }
    let layout = layout.ok_or_else(|| IngestError::file(path, "no RINEX VERSION / TYPE line"))?;
    let start = body.ok_or_else(|| IngestError::file(path, "no END OF HEADER line"))?;
    let mut out = NavData { klobuchar: alpha.zip(beta).map(|(alpha, beta)| Klobuchar { alpha, beta }), ..NavData::default() };
    let v3 = layout.version >= 3.0;
    let is_start = |l: &str| {
        if v3 {
            l.chars().next().is_some_and(|c| c.is_ascii_alphabetic())
        } else {
            l.chars().nth(1).is_some_and(|c| c.is_ascii_digit())
        }
    };
    let mut i = start;
    while i < lines.len() {
        let line = lines[i];
        if line.trim().is_empty() {
            i += 1;
            continue;
        }
        if !is_start(line) {
            return Err(IngestError::at(path, i + 1, "expected the first line of a navigation record"));
        }
        let mut end = i + 1;
        while end < lines.len() && !is_start(lines[end]) && !lines[end].trim().is_empty() {
            end += 1;
        }
        let record = &lines[i..end];
        match parse_record(record, &layout).map_err(|p| IngestError::at(path, i + 1, p))? {
            Some(eph) => out.ephemerides.push(eph),
            None => out.skipped_records += 1,
        }
        i = end;
    }
    Ok(out)
}

/// Satellite, epoch text and the record's numbers in order (first line 3, then 4 per line).
fn record_values(record: &[&str], layout: &Layout) -> Result<(Option<SatId>, String, Vec<f64>), Problem> {
    let first = record.first().copied().unwrap_or("");
    let (sat, epoch, first_col, cont_col) = if layout.version >= 3.0 {
        (sat_id(column(first, 0, 3))?, column(first, 4, 19).to_string(), 23, 4)
    } else {
        let prn = column(first, 0, 2).trim().to_string();
        let letter = layout.v2_system.letter();
        (sat_id(&format!("{letter}{prn:>2}"))?, column(first, 3, 19).to_string(), 22, 3)
    };
    let mut values = Vec::with_capacity(31);
    for k in 0..3 {
        values.push(parse_real(column(first, first_col + 19 * k, 19))?.unwrap_or(0.0));
    }
    for line in record.iter().skip(1) {
        for k in 0..4 {
            values.push(parse_real(column(line, cont_col + 19 * k, 19))?.unwrap_or(0.0));
        }
    }
    Ok((sat, epoch, values))
}

fn parse_record(record: &[&str], layout: &Layout) -> Result<Option<Ephemeris>, Problem> {
    let (sat, epoch, v) = record_values(record, layout)?;
    let Some(sat) = sat else { return Ok(None) };
    let need = if sat.constellation == Constellation::Glonass { 15 } else { 27 };
    if v.len() < need {
        return Err(format!("record of {}{:02} has {} values, needs {need}", sat.constellation.letter(), sat.prn, v.len()));
    }
    let g = |k: usize| v.get(k).copied().unwrap_or(0.0);
    if sat.constellation == Constellation::Glonass {
        let toe = epoch_calendar(&epoch, if layout.version >= 3.0 { 4 } else { 2 }, TimeScale::Utc)?;
        let channel = g(10);
        if !(-7.0..=13.0).contains(&channel) {
            return Err(format!("GLONASS frequency number {channel} out of range"));
        }
        return Ok(Some(Ephemeris::Glonass(GlonassEphemeris {
            sat,
            toe,
            clock_bias: g(0),
            relative_frequency_bias: g(1),
            pos: Vec3::new(g(3), g(7), g(11)) * 1e3,
            vel: Vec3::new(g(4), g(8), g(12)) * 1e3,
            acc: Vec3::new(g(5), g(9), g(13)) * 1e3,
            channel: channel as i8,
            healthy: g(6) == 0.0,
        })));
    }
    let scale = if sat.constellation == Constellation::BeiDou { TimeScale::BeiDou } else { TimeScale::Gps };
    let toc = epoch_calendar(&epoch, if layout.version >= 3.0 { 4 } else { 2 }, scale)?;
    let week = g(21) as i32;
    let toe_sow = g(11);
    let toe = match sat.constellation {
        Constellation::BeiDou => GpsTime::from_bdt(week, toe_sow),
        _ => GpsTime::new(week, toe_sow),
    };
    let health = g(24) as i64;
    let (group_delay, healthy) = match sat.constellation {
        Constellation::Galileo => {
            let sources = g(20) as i64;
            if sources != 0 && sources & 0b101 == 0 {
                return Ok(None); // F/NAV: clock and BGD for E5a, not E1.
            }
            (g(26), health & 0b111 == 0)
        }
        _ => (g(25), health == 0),
    };
    Ok(Some(Ephemeris::Kepler(KeplerEphemeris {
        sat,
        toc,
        toe: toe.nearest_to(toc),
        toe_sow,
        af: [g(0), g(1), g(2)],
        iode: g(3).clamp(0.0, 65_535.0) as u16,
        crs: g(4),
        delta_n: g(5),
        m0: g(6),
        cuc: g(7),
        e: g(8),
        cus: g(9),
        sqrt_a: g(10),
        cic: g(12),
        omega0: g(13),
        cis: g(14),
        i0: g(15),
        crc: g(16),
        omega: g(17),
        omega_dot: g(18),
        idot: g(19),
        group_delay,
        healthy,
    })))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(name: &str, body: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("dlepvt-nav-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join(name);
        std::fs::write(&p, body).unwrap();
        p
    }

    const G21: &str = "G21 2020  7 12  2  0  0  .225934199989E-04  .454747350886E-11  .000000000000E+00
      .170000000000E+02  .215625000000E+02  .442982737723E-08 -.231138821332E+01
      .145286321640E-05  .238059719559E-01  .568293035030E-05  .515510982132E+04
      .720000000000E+04  .212341547012E-06  .212462400870E+01  .292435288429E-06
      .953620886389E+00  .257406250000E+03 -.131343587669E+01 -.782532595624E-08
      .367515308488E-09  .100000000000E+01  .211400000000E+04  .000000000000E+00
      .200000000000E+01  .000000000000E+00 -.102445483208E-07  .170000000000E+02
      .579600000000E+04  .400000000000E+01
";

    fn header(version: &str, extra: &str) -> String {
        format!("{:<60}RINEX VERSION / TYPE\n{extra}{:<60}END OF HEADER\n", version, "")
    }

    #[test]
    fn v3_gps_record_matches_the_file() {
        let body = header("     3.03           N: GNSS NAV DATA    M: Mixed", "") + G21;
        let nav = read_nav(&write("a.nav", &body)).unwrap();
        let [Ephemeris::Kepler(k)] = nav.ephemerides[..] else { panic!("one Kepler record") };
        assert_eq!(k.sat, SatId::new(Constellation::Gps, 21).unwrap());
        assert_eq!((k.toe.week(), k.toe.tow()), (2114, 7200.0));
        assert_eq!(k.toc, k.toe);
        assert_eq!(k.sqrt_a, 0.515510982132e4);
        assert_eq!(k.group_delay, -0.102445483208e-7);
        assert!(k.healthy && nav.klobuchar.is_none());
    }

    #[test]
    fn v2_glonass_record_and_klobuchar_header() {
        let body = header("     2.01           GLONASS NAV DATA", "")
            + " 1 16  6  6  0 15  0.0-0.142809003591D-03 0.000000000000D+00 0.300000000000D+02
   -0.655342626953D+04-0.518354415894D+00-0.931322574616D-09 0.000000000000D+00
    0.226091289062D+05 0.124916648865D+01-0.279396772385D-08 0.100000000000D+01
    0.985101660156D+04-0.321309471130D+01 0.000000000000D+00 0.000000000000D+00
";
        let nav = read_nav(&write("b.g", &body)).unwrap();
        let [Ephemeris::Glonass(r)] = nav.ephemerides[..] else { panic!("one GLONASS record") };
        assert_eq!(r.channel, 1);
        assert_eq!(r.pos.x, -0.655342626953e7);
        // 00:15:00 UTC + 17 leap seconds.
        assert_eq!((r.toe.week(), r.toe.tow()), (1900, 86_400.0 + 900.0 + 17.0));
        let ion =
            "    0.6519D-08  0.2235D-07 -0.5960D-07 -0.1192D-06          ION ALPHA\n    0.8602D+05  0.9830D+05 -0.6554D+05 -0.5243D+06          ION BETA\n";
        let body = header("     2              NAVIGATION DATA", ion);
        let k = read_nav(&write("c.n", &body)).unwrap().klobuchar.unwrap();
        assert_eq!(k.alpha[0], 0.6519e-8);
        assert_eq!(k.beta[3], -0.5243e6);
    }

    #[test]
    fn broken_records_name_their_line() {
        let broken = G21.replace(".515510982132E+04", ".5155109x2132E+04");
        let body = header("     3.03           N: GNSS NAV DATA    M: Mixed", "") + &broken;
        let e = read_nav(&write("d.nav", &body)).unwrap_err();
        assert_eq!(e.line, Some(3));
        assert!(e.problem.contains("not a number"));
        let short: String = G21.lines().take(3).map(|l| format!("{l}\n")).collect();
        let body = header("     3.03           N: GNSS NAV DATA    M: Mixed", "") + &short;
        assert!(read_nav(&write("e.nav", &body)).unwrap_err().problem.contains("needs 27"));
        let body = header("     3.03           OBSERVATION DATA    M: Mixed", "");
        assert!(read_nav(&write("f.nav", &body)).unwrap_err().problem.contains("not a navigation file"));
    }
}
