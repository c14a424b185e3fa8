//! The initial fix on the real data shipped in `data/` (works on a fresh clone).

use host_gnss::initial_fix_run::{run_initial_fix, summarize, InitialFixOptions};
use host_gnss::output::{csv_text, pos_text};
use host_gnss::scenario::load_scenario;
use shared_model::fix::initial::Mode;
use system_tests::shipped_manifest;

#[test]
fn nagoya_short_baseline_sd_is_sub_metre_and_ud_is_metre_level() {
    let scenario = load_scenario(&shipped_manifest("matrtklib_static_nagoya")).unwrap();
    assert_eq!(scenario.rover.version, 3.04);
    assert_eq!(scenario.rover.epochs.len(), 301);
    let sd = run_initial_fix(&scenario, &InitialFixOptions::default(), &mut || {});
    let s = summarize(&scenario, &sd);
    assert_eq!((s.mode, s.solved), (Mode::SingleDifferenced, 301));
    let d3 = s.d3.unwrap();
    assert!(d3.p50 < 1.5, "SD p50 {}", d3.p50);
    let ud = run_initial_fix(&scenario, &InitialFixOptions { force_ud: true, ..Default::default() }, &mut || {});
    let u = summarize(&scenario, &ud);
    assert_eq!(u.mode, Mode::Undifferenced);
    // SD removes the atmosphere and orbit errors that UD models only in part.
    assert!(u.d3.unwrap().p50 > d3.p50 && u.d3.unwrap().p50 < 8.0);
    // Output files: one .pos line per fix after the header, one CSV row per epoch.
    let pos = pos_text(&sd, "nagoya", 15.0);
    assert_eq!(pos.lines().filter(|l| !l.starts_with('%')).count(), 301);
    assert!(pos.lines().nth(7).unwrap().starts_with("2024/06/24 08:20:00.000"));
    assert_eq!(csv_text(&sd).lines().count(), 302);
}

#[test]
fn berlin_excerpt_rinex2_dense_urban_is_solved_every_epoch() {
    let scenario = load_scenario(&shipped_manifest("smartloc_berlin_excerpt")).unwrap();
    assert_eq!(scenario.rover.version, 2.11);
    assert_eq!(scenario.rover.epochs.len(), 150);
    // SBAS records are counted and left out.
    assert!(scenario.rover.counts.other_system_records > 0);
    let run = run_initial_fix(&scenario, &InitialFixOptions::default(), &mut || {});
    let s = summarize(&scenario, &run);
    assert_eq!((s.mode, s.solved), (Mode::Undifferenced, 150));
    assert_eq!(s.d3.unwrap().count, 150);
    // Dense urban: tens of metres, not kilometres.
    assert!(s.horizontal.unwrap().p50 < 50.0, "{:?}", s.horizontal);
    let fix = run.epochs[0].result.as_ref().unwrap();
    assert!(fix.pvt.clocks[3].is_some(), "GLONASS clock solved");
    assert!(fix.pvt.velocity.is_some());
}

#[test]
fn beidou_geo_satellites_stay_over_one_longitude() {
    use shared_model::gnss::ephemeris::{Ephemeris, KeplerEphemeris};
    use shared_model::gnss::satellite::{Constellation, SatId};
    let scenario = load_scenario(&shipped_manifest("matrtklib_static_nagoya")).unwrap();
    let mut checked = 0;
    for eph in scenario.nav.ephemerides.iter().filter(|e| e.sat().is_beidou_geo()) {
        let Ephemeris::Kepler(k) = eph else { continue };
        let a = eph.state_at(k.toe).unwrap();
        let b = eph.state_at(k.toe.add_seconds(3600.0)).unwrap();
        let g = shared_model::gnss::geometry::ecef_to_geodetic(&a.pos);
        // Geostationary: radius 42 164 km, near the equator, slow in the Earth-fixed frame
        // (an MEO moves ~3.5 km/s there; old GEOs drift at up to ~0.1 km/s).
        assert!((a.pos.norm() - 42_164e3).abs() < 100e3, "{:?}", k.sat);
        assert!(g.lat.to_degrees().abs() < 5.0 && a.vel.norm() < 300.0, "{:?}", k.sat);
        assert!((a.pos - b.pos).norm() < 1000e3, "{:?}", k.sat);
        // The GEO frame matters: the MEO/IGSO formula puts the same elements elsewhere.
        let as_meo = Ephemeris::Kepler(KeplerEphemeris { sat: SatId::new(Constellation::BeiDou, 30).unwrap(), ..*k });
        assert!((as_meo.state_at(k.toe).unwrap().pos - a.pos).norm() > 100e3);
        checked += 1;
    }
    assert!(checked >= 3, "{checked} GEO records");
}

#[test]
fn beidou_geo_residuals_are_as_small_as_the_others() {
    use shared_model::gnss::satellite::Constellation;
    let scenario = load_scenario(&shipped_manifest("matrtklib_static_nagoya")).unwrap();
    for force_ud in [false, true] {
        let run = run_initial_fix(&scenario, &InitialFixOptions { force_ud, ..Default::default() }, &mut || {});
        let (mut geo, mut other) = (Vec::new(), Vec::new());
        for fix in run.epochs.iter().filter_map(|e| e.result.as_ref().ok()) {
            for (m, s) in fix.epoch.measurements.iter().zip(&fix.pvt.sats) {
                if s.used && m.sat.constellation == Constellation::BeiDou {
                    if m.sat.is_beidou_geo() {
                        geo.push(s.code_residual.abs())
                    } else {
                        other.push(s.code_residual.abs())
                    }
                }
            }
        }
        let median = |v: &[f64]| host_gnss::evaluation::percentile(v, 50.0).unwrap();
        assert!(geo.len() > 500, "{} GEO residuals", geo.len());
        assert!(median(&geo) < 2.0 * median(&other) + 0.5);
    }
}

#[test]
fn satellite_positions_match_the_smartloc_reference_on_the_excerpt() {
    use host_gnss::orbit_check::compare_librsf;
    use shared_model::gnss::satellite::Constellation;
    let scenario = load_scenario(&shipped_manifest("smartloc_berlin_excerpt")).unwrap();
    let input = system_tests::repo_root().join("data/smartloc_berlin_excerpt/satellites.txt");
    let rows = compare_librsf(&input, &scenario, 126_641.7).unwrap();
    assert_eq!(rows.len(), 2);
    for r in &rows {
        assert!(r.count > 500 && r.unmatched == 0, "{r:?}");
        let limit = if r.constellation == Constellation::Glonass { 3.0 } else { 2.0 };
        assert!(r.plain.0 < limit && r.plain.1 < 2.5 * limit, "{r:?}");
        assert!(r.rotated.0 > 50.0);
    }
}

/// Share of fixes that pass the validity check, and the median HDOP.
fn validity_of(name: &str, force_ud: bool) -> (f64, f64) {
    let scenario = load_scenario(&shipped_manifest(name)).unwrap();
    let run = run_initial_fix(&scenario, &InitialFixOptions { force_ud, ..Default::default() }, &mut || {});
    let fixes: Vec<_> = run.epochs.iter().filter_map(|e| e.result.as_ref().ok()).map(|f| f.pvt.validity).collect();
    let valid = fixes.iter().filter(|v| v.valid).count() as f64 / fixes.len() as f64;
    let mut hdop: Vec<f64> = fixes.iter().filter_map(|v| v.dops.map(|d| d.hdop)).collect();
    hdop.sort_by(f64::total_cmp);
    eprintln!("{name} (UD {force_ud}): {:.1} % of {} fixes valid, median HDOP {:.2}", 100.0 * valid, fixes.len(), hdop[hdop.len() / 2]);
    (valid, hdop[hdop.len() / 2])
}

#[test]
fn fixes_carry_dops_and_the_chi_square_test_flags_the_city() {
    // Open sky, short baseline: the noise model holds, the geometry is good.
    let (open_valid, open_hdop) = validity_of("matrtklib_static_nagoya", false);
    assert!(open_valid > 0.9 && (0.3..2.0).contains(&open_hdop), "{open_valid} {open_hdop}");
    // Dense urban: multipath far beyond the noise model on many epochs, a narrower sky.
    let (city_valid, city_hdop) = validity_of("smartloc_berlin_excerpt", false);
    assert!(city_valid < open_valid && city_hdop > open_hdop, "{city_valid} {city_hdop}");
}
