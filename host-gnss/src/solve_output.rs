//! What `dlepvt solve` writes per epoch of a scenario's DLE-PVT run (and `dlepvt baseline`'s NMEA
//! of its initial fixes), besides the `.pos` file
//! ([`crate::output::evaluation_pos_text`]): a CSV of every epoch, a CSV per satellite of the
//! network's corrections, NMEA 0183 (GGA, RMC, GSA, GST; `shared_model::wire::nmea`), and the
//! differences of the fixes to the receiver's own (NAV-PVT). Every covariance is the fix's
//! formal one times the run's calibrated factor ([`crate::calibration`]).

use crate::calibration::CovarianceScale;
use crate::dle_run::{DleEpoch, EpochFixes, ScenarioEval};
use crate::initial_fix_run::{error_against, EpochOutcome, InitialFixRun, PositionError};
use crate::output::{enu_covariance, utc_iso8601};
use crate::ubx_log::ReceiverFix;
use shared_model::fix::initial::Mode;
use shared_model::fix::solver::Solution;
use shared_model::gnss::geometry::ecef_to_geodetic;
use shared_model::gnss::satellite::SatId;
use shared_model::gnss::time::GpsTime;
use shared_model::wire::nmea::{gga, gsa, gst, rmc, NmeaFix};
use std::fmt::Write as _;

/// Header of [`epochs_csv_text`].
pub const EPOCHS_CSV_HEADER: &str = "gps_week,tow_s,utc,status,lat_deg,lon_deg,height_m,x_m,y_m,z_m,vx_mps,vy_mps,vz_mps,sdn_m,sde_m,sdu_m,sdne_m,sdeu_m,sdun_m,satellites,corrected,initial_lat_deg,initial_lon_deg,initial_height_m,err_3d_m,err_h_m,err_v_m";

/// The satellites of an epoch's tokens (those of its initial fix).
fn satellites(e: &DleEpoch) -> Vec<SatId> {
    e.tokens.iter().map(|t| t.token.sat).collect()
}

fn geodetic_columns(fix: Option<&Solution>) -> String {
    fix.map_or_else(
        || ",,".into(),
        |f| {
            let g = ecef_to_geodetic(&f.pos);
            format!("{:.9},{:.9},{:.4}", g.lat.to_degrees(), g.lon.to_degrees(), g.height)
        },
    )
}

/// One row per epoch: time (GPS week and seconds, UTC), status (`dle`: a DLE-PVT fix;
/// `initial_only`: only the initial WLS fixed; `no_fix`), the DLE fix (geodetic, ECEF,
/// velocity, the covariance scaled by `scale` as RTKLIB's sdn … sdun), the satellites of the
/// initial fix and how many of them the network corrected, the initial fix beside it, and
/// the errors against truth where it exists ([`EPOCHS_CSV_HEADER`]).
pub fn epochs_csv_text(s: &ScenarioEval, scale: CovarianceScale) -> String {
    let mut out = format!("{EPOCHS_CSV_HEADER}\n");
    for e in &s.epochs {
        let f = &e.fixes;
        let status = match (f.dle, f.initial) {
            (Some(_), _) => "dle",
            (None, Some(_)) => "initial_only",
            (None, None) => "no_fix",
        };
        let fix = f.dle.map(|d| {
            let p = d.pos;
            let v = d.velocity.map_or_else(|| ",,".into(), |(v, _)| format!("{:.4},{:.4},{:.4}", v.x, v.y, v.z));
            let c = enu_covariance(&scale.covariance(&d), &ecef_to_geodetic(&p));
            let signed = |x: f64| x.signum() * x.abs().sqrt();
            format!(
                "{},{:.4},{:.4},{:.4},{v},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4}",
                geodetic_columns(Some(&d)),
                p.x,
                p.y,
                p.z,
                c.m22.max(0.0).sqrt(),
                c.m11.max(0.0).sqrt(),
                c.m33.max(0.0).sqrt(),
                signed(c.m21),
                signed(c.m13),
                signed(c.m32)
            )
        });
        let corrected = e.tokens.iter().filter(|t| t.prediction.is_some()).count();
        let err = e.dle.map_or_else(|| ",,".into(), |x| format!("{:.4},{:.4},{:.4}", x.d3, x.horizontal, x.vertical));
        let _ = writeln!(
            out,
            "{},{:.4},{},{status},{},{},{corrected},{},{err}",
            e.tag.week(),
            e.tag.tow(),
            utc_iso8601(e.tag),
            fix.unwrap_or_else(|| ",".repeat(14)),
            e.tokens.len(),
            geodetic_columns(f.initial.as_ref())
        );
    }
    out
}

/// One row per token: time, satellite (RINEX system letter and number), azimuth and
/// elevation (deg), and the network's correction and σ (m; empty for tokens it did not see).
pub fn satellites_csv_text(s: &ScenarioEval) -> String {
    let mut out = String::from("gps_week,tow_s,satellite,azimuth_deg,elevation_deg,correction_m,sigma_m\n");
    for e in &s.epochs {
        for t in &e.tokens {
            let p = t.prediction.map_or_else(|| ",".into(), |p| format!("{:.4},{:.4}", p.correction_m, p.sigma_m));
            let sat = t.token.sat;
            let _ = writeln!(
                out,
                "{},{:.4},{}{:02},{:.2},{:.2},{p}",
                e.tag.week(),
                e.tag.tow(),
                sat.constellation.letter(),
                sat.prn,
                t.token.azimuth,
                t.token.elevation
            );
        }
    }
    out
}

/// Appends GGA, RMC, GSA and GST of `fix` at `tag` (its satellites, its covariance scaled by
/// `scale`).
fn push_solution(out: &mut String, tag: GpsTime, fix: &Solution, satellites: &[SatId], mode: Mode, scale: CovarianceScale) {
    let nmea = NmeaFix {
        time: tag,
        pos: fix.pos,
        velocity: fix.velocity.map(|(v, _)| v),
        satellites,
        dops: fix.validity.dops,
        differential: mode == Mode::SingleDifferenced,
        covariance: Some(scale.covariance(fix)),
    };
    let _ = gga(&nmea, out).and_then(|()| rmc(&nmea, out)).and_then(|()| gsa(&nmea, out)).and_then(|()| gst(&nmea, out));
}

/// GGA, RMC, GSA and GST of every epoch with a DLE-PVT fix (its covariance scaled by `scale`
/// in GST), at the fix's rover time tag.
pub fn nmea_text(s: &ScenarioEval, scale: CovarianceScale) -> String {
    let mut out = String::new();
    for e in &s.epochs {
        if let Some(d) = &e.fixes.dle {
            push_solution(&mut out, e.tag, d, &satellites(e), s.mode, scale);
        }
    }
    out
}

/// The same sentences for every fix of an initial-fix run (`dlepvt baseline`), with its
/// formal covariance.
pub fn initial_fix_nmea_text(run: &InitialFixRun) -> String {
    run.epochs.iter().fold(String::new(), |s, e| s + &initial_fix_nmea(e, run.mode))
}

/// The sentences of one rover epoch of an initial-fix run made in `mode` (empty without a fix).
pub fn initial_fix_nmea(e: &EpochOutcome, mode: Mode) -> String {
    let mut out = String::new();
    if let Ok(fix) = &e.result {
        let sats: Vec<SatId> = e.tokens.iter().map(|t| t.sat).collect();
        push_solution(&mut out, e.tag, &fix.pvt.solution(), &sats, mode, CovarianceScale::FORMAL);
    }
    out
}

/// The largest time difference (s) at which a receiver fix is paired with an epoch.
pub const PAIRING_TOLERANCE_S: f64 = 0.05;

/// Per epoch where both exist, the difference of the fix `which` picks (DLE-PVT, the
/// reference fit, the initial fix) to the receiver's own fix of the same time (within
/// [`PAIRING_TOLERANCE_S`]), in the receiver fix's local frame.
pub fn receiver_differences(s: &ScenarioEval, receiver: &[ReceiverFix], which: impl Fn(&EpochFixes) -> Option<Solution>) -> Vec<PositionError> {
    let mut sorted: Vec<&ReceiverFix> = receiver.iter().collect();
    sorted.sort_by(|a, b| a.time.diff(b.time).total_cmp(&0.0));
    s.epochs
        .iter()
        .filter_map(|e| {
            let fix = which(&e.fixes)?;
            let k = sorted.partition_point(|r| r.time.diff(e.tag) < -PAIRING_TOLERANCE_S);
            let peer = sorted.get(k).filter(|r| r.time.diff(e.tag).abs() <= PAIRING_TOLERANCE_S)?;
            Some(error_against(&fix.pos, &peer.pos))
        })
        .collect()
}
