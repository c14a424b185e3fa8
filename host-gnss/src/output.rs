//! Solution files: RTKLIB-style `.pos` (readable by RTKPLOT and RTKLIB tools) and a CSV with
//! every epoch, including the ones without a fix and the error against truth.

use crate::initial_fix_run::InitialFixRun;
use shared_model::engine::driver::EpochFailure;
use shared_model::fix::initial::Mode;
use shared_model::gnss::geometry::{ecef_to_geodetic, enu_rotation, Geodetic};
use shared_model::gnss::time::GpsTime;
use shared_model::Mat3;
use std::fmt::Write as _;

fn gpst(t: GpsTime) -> String {
    // Round to the millisecond first so that 59.9996 s is written as the next minute.
    let t = GpsTime::new(t.week(), (t.tow() * 1000.0).round() / 1000.0);
    let c = t.to_calendar();
    format!("{:04}/{:02}/{:02} {:02}:{:02}:{:06.3}", c.year, c.month, c.day, c.hour, c.minute, c.second)
}

/// ENU covariance (m²) from an ECEF covariance at `g`.
fn enu_covariance(cov: &Mat3, g: &Geodetic) -> Mat3 {
    let r = enu_rotation(g);
    r * cov * r.transpose()
}

fn signed_sqrt(v: f64) -> f64 {
    v.signum() * v.abs().sqrt()
}

/// The `.pos` text of a run: header comments, then one line per epoch with a fix: GPST,
/// latitude/longitude (deg), ellipsoidal height (m), Q (5 single, 4 DGPS), satellites used,
/// formal standard deviations and covariances (m) in RTKLIB's sdn/sde/sdu/sdne/sdeu/sdun form.
pub fn pos_text(run: &InitialFixRun, scenario_name: &str, elevation_mask_deg: f64) -> String {
    let (mode, q) = match run.mode {
        Mode::SingleDifferenced => ("dgps (single-differenced code)", 4),
        Mode::Undifferenced => ("single", 5),
    };
    let mut s = String::new();
    let _ = writeln!(s, "% program   : dlepvt baseline {}", env!("CARGO_PKG_VERSION"));
    let _ = writeln!(s, "% scenario  : {scenario_name}");
    let _ = writeln!(s, "% pos mode  : {mode}");
    let _ = writeln!(s, "% elev mask : {elevation_mask_deg:.1} deg");
    let _ = writeln!(s, "% time sys  : GPST");
    let _ = writeln!(s, "% ellipsoid : WGS84");
    let _ = writeln!(
        s,
        "%  GPST                    latitude(deg) longitude(deg)  height(m)   Q  ns   sdn(m)   sde(m)   sdu(m)  sdne(m)  sdeu(m)  sdun(m) age(s)  ratio"
    );
    for e in &run.epochs {
        let Ok(fix) = &e.result else { continue };
        let g = ecef_to_geodetic(&fix.pvt.pos);
        let c = enu_covariance(&fix.pvt.pos_covariance, &g);
        let used = fix.pvt.sats.iter().filter(|s| s.used).count();
        let _ = writeln!(
            s,
            "{}   {:13.9} {:14.9} {:10.4} {:3} {:3} {:8.4} {:8.4} {:8.4} {:8.4} {:8.4} {:8.4} {:6.2} {:6.1}",
            gpst(fix.time),
            g.lat.to_degrees(),
            g.lon.to_degrees(),
            g.height,
            q,
            used,
            c[(1, 1)].max(0.0).sqrt(),
            c[(0, 0)].max(0.0).sqrt(),
            c[(2, 2)].max(0.0).sqrt(),
            signed_sqrt(c[(1, 0)]),
            signed_sqrt(c[(0, 2)]),
            signed_sqrt(c[(2, 1)]),
            0.0,
            0.0
        );
    }
    s
}

/// The CSV text of a run: one row per rover epoch, with the failure reason where there is
/// no fix. Columns: `gps_week,tow,status,lat_deg,lon_deg,height_m,x_m,y_m,z_m,vx_mps,vy_mps,
/// vz_mps,sats_used,err_3d_m,err_h_m`.
pub fn csv_text(run: &InitialFixRun) -> String {
    let mut s = String::from("gps_week,tow,status,lat_deg,lon_deg,height_m,x_m,y_m,z_m,vx_mps,vy_mps,vz_mps,sats_used,err_3d_m,err_h_m\n");
    for e in &run.epochs {
        match &e.result {
            Ok(fix) => {
                let g = ecef_to_geodetic(&fix.pvt.pos);
                let p = fix.pvt.pos;
                let v = fix.pvt.velocity.map(|(v, _)| format!("{:.4},{:.4},{:.4}", v.x, v.y, v.z)).unwrap_or_else(|| ",,".into());
                let err = e.error.map(|x| format!("{:.4},{:.4}", x.d3, x.horizontal)).unwrap_or_else(|| ",".into());
                let used = fix.pvt.sats.iter().filter(|s| s.used).count();
                let _ = writeln!(
                    s,
                    "{},{:.4},ok,{:.9},{:.9},{:.4},{:.4},{:.4},{:.4},{v},{used},{err}",
                    fix.time.week(),
                    fix.time.tow(),
                    g.lat.to_degrees(),
                    g.lon.to_degrees(),
                    g.height,
                    p.x,
                    p.y,
                    p.z
                );
            }
            Err(f) => {
                let why = match f {
                    EpochFailure::NoBase => "no_base_epoch".to_string(),
                    EpochFailure::InconsistentClock => "inconsistent_clock".to_string(),
                    EpochFailure::Initial(b) => format!("{:?}", b.solve).replace([' ', ',', '{', '}', ':'], ""),
                };
                let _ = writeln!(s, "{},{:.4},{why},,,,,,,,,,,,", e.tag.week(), e.tag.tow());
            }
        }
    }
    s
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
