//! RINEX 3.03 observation writer (main-frequency code, Doppler and C/N0), the inverse of
//! [`super::obs::read_obs`]: what it writes reads back to the same epochs (values rounded to
//! the format's 3 decimals).

use shared_model::gnss::observables::ObsEpoch;
use shared_model::gnss::satellite::Constellation;
use shared_model::Vec3;
use std::fmt::Write as _;

/// Observation types written per constellation (code, Doppler, C/N0 of the main signal).
fn types(c: Constellation) -> &'static str {
    match c {
        Constellation::BeiDou => "C2I D2I S2I",
        _ => "C1C D1C S1C",
    }
}

fn header_line(out: &mut String, body: &str, label: &str) {
    let _ = writeln!(out, "{body:<60}{label:<20}");
}

/// The text of a RINEX 3.03 mixed observation file. `program` and `marker` fill the header;
/// `approx` is the header's approximate position.
pub fn obs_text(epochs: &[ObsEpoch], program: &str, marker: &str, approx: &Vec3) -> String {
    let mut s = String::new();
    header_line(&mut s, "     3.03           OBSERVATION DATA    M: Mixed", "RINEX VERSION / TYPE");
    header_line(&mut s, &format!("{:<20}{:<20}{:<20}", program, "dlepvt", ""), "PGM / RUN BY / DATE");
    header_line(&mut s, marker, "MARKER NAME");
    header_line(&mut s, &format!("{:14.4}{:14.4}{:14.4}", approx.x, approx.y, approx.z), "APPROX POSITION XYZ");
    for c in [Constellation::Gps, Constellation::Galileo, Constellation::BeiDou, Constellation::Glonass] {
        header_line(&mut s, &format!("{}    3 {}", c.letter(), types(c)), "SYS / # / OBS TYPES");
    }
    if let Some(first) = epochs.first() {
        let c = first.time.to_calendar();
        header_line(
            &mut s,
            &format!("  {:04}    {:02}    {:02}    {:02}    {:02}   {:10.7}     GPS", c.year, c.month, c.day, c.hour, c.minute, c.second),
            "TIME OF FIRST OBS",
        );
    }
    header_line(&mut s, "", "END OF HEADER");
    for e in epochs {
        // Round to the 0.1 µs of the format before splitting into calendar fields.
        let t = shared_model::gnss::time::GpsTime::new(e.time.week(), (e.time.tow() * 1e7).round() / 1e7);
        let c = t.to_calendar();
        let _ = writeln!(s, "> {:04} {:02} {:02} {:02} {:02} {:10.7}  0{:3}", c.year, c.month, c.day, c.hour, c.minute, c.second, e.observations.len());
        for o in &e.observations {
            let field = |v: Option<f64>| v.map_or_else(|| " ".repeat(16), |x| format!("{x:14.3}  "));
            let _ = writeln!(s, "{}{:02}{}{}{}", o.sat.constellation.letter(), o.sat.prn, field(Some(o.code)), field(o.doppler), field(o.cn0));
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rinex::obs::read_obs;
    use shared_model::gnss::observables::Observation;
    use shared_model::gnss::satellite::SatId;
    use shared_model::gnss::time::GpsTime;

    #[test]
    fn written_files_read_back() {
        let mut e = ObsEpoch::new(GpsTime::new(2114, 5_783.994_5));
        for (c, prn) in [(Constellation::Gps, 7), (Constellation::BeiDou, 30), (Constellation::Glonass, 24), (Constellation::Galileo, 11)] {
            let sat = SatId::new(c, prn).unwrap();
            e.push(Observation { sat, code: 21_234_567.123, doppler: Some(-1234.567), cn0: Some(41.25) }).unwrap();
        }
        e.observations[1].doppler = None;
        let mut second = e.clone();
        second.time = GpsTime::new(2114, 5_784.994_5);
        let text = obs_text(&[e.clone(), second], "dlepvt simulate", "SIM", &Vec3::new(1.0, 2.0, 3.0));
        let path = std::env::temp_dir().join(format!("dlepvt-write-{}.obs", std::process::id()));
        std::fs::write(&path, text).unwrap();
        let back = read_obs(&path).unwrap();
        assert_eq!(back.epochs.len(), 2);
        let r = &back.epochs[0];
        assert!((r.time.diff(e.time)).abs() < 1e-7);
        assert_eq!(r.observations.len(), 4);
        for (a, b) in r.observations.iter().zip(&e.observations) {
            assert_eq!(a.sat, b.sat);
            assert_eq!(a.code, b.code);
            assert_eq!(a.doppler, b.doppler);
            assert_eq!(a.cn0, Some(41.25));
        }
    }
}
