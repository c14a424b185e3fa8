//! Solution files: RTKLIB-style `.pos` (readable by RTKPLOT and RTKLIB tools) and a CSV with
//! every epoch, including the ones without a fix and the error against truth.

use crate::calibration::CovarianceScale;
use crate::dle_run::ScenarioEval;
use crate::initial_fix_run::{EpochOutcome, InitialFixRun};
use shared_model::engine::driver::EpochFailure;
use shared_model::fix::initial::{InitialFix, Mode};
use shared_model::fix::solver::{Solution, SolverConfig};
use shared_model::gnss::geometry::{ecef_to_geodetic, enu_rotation, Geodetic};
use shared_model::gnss::time::GpsTime;
use shared_model::{Mat3, Vec3};
use std::fmt::Write as _;

fn gpst(t: GpsTime) -> String {
    // Round to the millisecond first so that 59.9996 s is written as the next minute.
    let t = GpsTime::new(t.week(), (t.tow() * 1000.0).round() / 1000.0);
    let c = t.to_calendar();
    format!("{:04}/{:02}/{:02} {:02}:{:02}:{:06.3}", c.year, c.month, c.day, c.hour, c.minute, c.second)
}

/// `t` in UTC as ISO 8601 with milliseconds (`2020-07-12T01:36:42.000Z`): GPS time less the
/// leap seconds then in force.
pub fn utc_iso8601(t: GpsTime) -> String {
    let utc = t.add_seconds(-f64::from(t.leap_seconds()));
    let utc = GpsTime::new(utc.week(), (utc.tow() * 1000.0).round() / 1000.0);
    let c = utc.to_calendar();
    format!("{:04}-{:02}-{:02}T{:02}:{:02}:{:06.3}Z", c.year, c.month, c.day, c.hour, c.minute, c.second)
}

/// ENU covariance (m²) from an ECEF covariance at `g`.
pub(crate) fn enu_covariance(cov: &Mat3, g: &Geodetic) -> Mat3 {
    let r = enu_rotation(g);
    r * cov * r.transpose()
}

fn signed_sqrt(v: f64) -> f64 {
    v.signum() * v.abs().sqrt()
}

/// One `.pos` line: a fix's time, ECEF position (m), formal ECEF covariance (m²) and the
/// measurements it used.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PosRecord {
    /// Time of the fix (GPST).
    pub time: GpsTime,
    /// ECEF position (m).
    pub pos: Vec3,
    /// Formal ECEF position covariance (m²).
    pub covariance: Mat3,
    /// Measurements used.
    pub used: usize,
}

impl PosRecord {
    /// The record of a least-squares solution at `time`; its used measurements are its
    /// redundancy plus its states (position and one clock per constellation used).
    pub fn of_solution(time: GpsTime, s: &Solution) -> PosRecord {
        let clocks = s.clocks.iter().filter(|c| c.is_some()).count();
        PosRecord { time, pos: s.pos, covariance: s.pos_covariance, used: usize::from(s.validity.dof) + 3 + clocks }
    }
}

/// What a `.pos` header says: the program (`dlepvt baseline`, `dlepvt eval` with the method),
/// the scenario, the mode and the elevation mask.
pub struct PosHeader<'a> {
    /// The program and method that made the fixes.
    pub program: &'a str,
    /// The scenario's name.
    pub scenario: &'a str,
    /// SD (Q = 4, RTKLIB's DGPS) or UD (Q = 5, single).
    pub mode: Mode,
    /// The elevation mask (deg).
    pub elevation_mask_deg: f64,
}

/// The `.pos` text of `records`: [`pos_header`], then one [`pos_line`] per fix.
pub fn pos_lines(header: &PosHeader<'_>, records: impl IntoIterator<Item = PosRecord>) -> String {
    records.into_iter().fold(pos_header(header), |s, r| s + &pos_line(header.mode, &r))
}

/// The header comments of a `.pos` file, ending with the column names.
pub fn pos_header(header: &PosHeader<'_>) -> String {
    let mode = match header.mode {
        Mode::SingleDifferenced => "dgps (single-differenced code)",
        Mode::Undifferenced => "single",
    };
    let mut s = String::new();
    let _ = writeln!(s, "% program   : {} {}", header.program, env!("CARGO_PKG_VERSION"));
    let _ = writeln!(s, "% scenario  : {}", header.scenario);
    let _ = writeln!(s, "% pos mode  : {mode}");
    let _ = writeln!(s, "% elev mask : {:.1} deg", header.elevation_mask_deg);
    let _ = writeln!(s, "% time sys  : GPST");
    let _ = writeln!(s, "% ellipsoid : WGS84");
    let _ = writeln!(
        s,
        "%  GPST                    latitude(deg) longitude(deg)  height(m)   Q  ns   sdn(m)   sde(m)   sdu(m)  sdne(m)  sdeu(m)  sdun(m) age(s)  ratio"
    );
    s
}

/// One `.pos` line of a fix made in `mode`: GPST, latitude/longitude (deg), ellipsoidal height
/// (m), Q (5 single, 4 DGPS), satellites used, formal standard deviations and covariances (m)
/// in RTKLIB's sdn/sde/sdu/sdne/sdeu/sdun form.
pub fn pos_line(mode: Mode, r: &PosRecord) -> String {
    let q = match mode {
        Mode::SingleDifferenced => 4,
        Mode::Undifferenced => 5,
    };
    let g = ecef_to_geodetic(&r.pos);
    let c = enu_covariance(&r.covariance, &g);
    format!(
        "{}   {:13.9} {:14.9} {:10.4} {:3} {:3} {:8.4} {:8.4} {:8.4} {:8.4} {:8.4} {:8.4} {:6.2} {:6.1}\n",
        gpst(r.time),
        g.lat.to_degrees(),
        g.lon.to_degrees(),
        g.height,
        q,
        r.used,
        c[(1, 1)].max(0.0).sqrt(),
        c[(0, 0)].max(0.0).sqrt(),
        c[(2, 2)].max(0.0).sqrt(),
        signed_sqrt(c[(1, 0)]),
        signed_sqrt(c[(0, 2)]),
        signed_sqrt(c[(2, 1)]),
        0.0,
        0.0
    )
}

/// The `.pos` header of `dlepvt baseline`'s fixes of `scenario_name`.
pub fn baseline_pos_header(scenario_name: &str, mode: Mode, elevation_mask_deg: f64) -> String {
    pos_header(&PosHeader { program: "dlepvt baseline", scenario: scenario_name, mode, elevation_mask_deg })
}

/// The `.pos` record of an initial fix.
pub fn initial_fix_record(fix: &InitialFix) -> PosRecord {
    PosRecord { time: fix.time, pos: fix.pvt.pos, covariance: fix.pvt.pos_covariance, used: fix.pvt.sats.iter().filter(|s| s.used).count() }
}

/// The `.pos` text of an initial-fix run (`dlepvt baseline`).
pub fn pos_text(run: &InitialFixRun, scenario_name: &str, elevation_mask_deg: f64) -> String {
    let lines = run.epochs.iter().filter_map(|e| e.result.as_ref().ok()).map(|fix| pos_line(run.mode, &initial_fix_record(fix)));
    lines.fold(baseline_pos_header(scenario_name, run.mode, elevation_mask_deg), |s, l| s + &l)
}

/// The `.pos` text of one evaluated scenario's fixes: DLE-PVT's, or the reference fit's when
/// `reference_fit` (the engine's default mask, `program` naming the method), each covariance
/// scaled by `scale` (the run's, [`crate::calibration`]).
pub fn evaluation_pos_text(s: &ScenarioEval, program: &str, reference_fit: bool, scale: CovarianceScale) -> String {
    let header = PosHeader { program, scenario: &s.name, mode: s.mode, elevation_mask_deg: SolverConfig::default().elevation_mask.to_degrees() };
    let records = s.epochs.iter().filter_map(|e| {
        let fix = if reference_fit { e.fixes.reference_fit } else { e.fixes.dle };
        fix.map(|f| PosRecord { covariance: scale.covariance(&f), ..PosRecord::of_solution(e.tag, &f) })
    });
    pos_lines(&header, records)
}

/// The header of [`csv_text`]: one row per rover epoch, with the failure reason where there is
/// no fix.
pub const CSV_HEADER: &str = "gps_week,tow,status,lat_deg,lon_deg,height_m,x_m,y_m,z_m,vx_mps,vy_mps,vz_mps,sats_used,err_3d_m,err_h_m\n";

/// The CSV text of a run: [`CSV_HEADER`], then one [`csv_line`] per rover epoch.
pub fn csv_text(run: &InitialFixRun) -> String {
    run.epochs.iter().fold(CSV_HEADER.to_string(), |s, e| s + &csv_line(e))
}

/// The CSV row of one rover epoch (columns of [`CSV_HEADER`]).
pub fn csv_line(e: &EpochOutcome) -> String {
    match &e.result {
        Ok(fix) => {
            let g = ecef_to_geodetic(&fix.pvt.pos);
            let p = fix.pvt.pos;
            let v = fix.pvt.velocity.map(|(v, _)| format!("{:.4},{:.4},{:.4}", v.x, v.y, v.z)).unwrap_or_else(|| ",,".into());
            let err = e.error.map(|x| format!("{:.4},{:.4}", x.d3, x.horizontal)).unwrap_or_else(|| ",".into());
            let used = fix.pvt.sats.iter().filter(|s| s.used).count();
            format!(
                "{},{:.4},ok,{:.9},{:.9},{:.4},{:.4},{:.4},{:.4},{v},{used},{err}\n",
                fix.time.week(),
                fix.time.tow(),
                g.lat.to_degrees(),
                g.lon.to_degrees(),
                g.height,
                p.x,
                p.y,
                p.z
            )
        }
        Err(f) => {
            let why = match f {
                EpochFailure::NoBase => "no_base_epoch".to_string(),
                EpochFailure::InconsistentClock => "inconsistent_clock".to_string(),
                EpochFailure::Initial(b) => format!("{:?}", b.solve).replace([' ', ',', '{', '}', ':'], ""),
            };
            format!("{},{:.4},{why},,,,,,,,,,,,\n", e.tag.week(), e.tag.tow())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gpst_text_rounds_into_the_next_minute() {
        let t = GpsTime::from_calendar(shared_model::gnss::time::Calendar { year: 2020, month: 7, day: 12, hour: 1, minute: 36, second: 59.999_6 }).unwrap();
        assert_eq!(gpst(t), "2020/07/12 01:37:00.000");
    }
}
