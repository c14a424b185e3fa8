//! Acceptance on the larger real sets in `../shared/data` (run whenever it is there).
//! RTKLIB reference scores are rtklibexplorer demo5 2.5.1, L1, broadcast ephemeris,
//! Klobuchar, Saastamoinen, 15° mask, forward.

use host_gnss::initial_fix_run::{run_initial_fix, summarize, InitialFixOptions, RunSummary};
use host_gnss::orbit_check::compare_librsf;
use host_gnss::rinex::nav::read_nav;
use host_gnss::scenario::load_scenario;
use shared_model::gnss::satellite::Constellation;
use system_tests::{repo_root, shared_manifest};

fn initial_fix(name: &str, force_ud: bool) -> Option<RunSummary> {
    let scenario = load_scenario(&shared_manifest(name)?).unwrap();
    let run = run_initial_fix(&scenario, &InitialFixOptions { force_ud, ..Default::default() }, &mut || {});
    Some(summarize(&scenario, &run))
}

fn assert_no_worse(s: &RunSummary, score_3d: f64, score_h: f64) {
    let (d3, h) = (s.d3.unwrap().score, s.horizontal.unwrap().score);
    assert!(d3 <= score_3d && h <= score_h, "{}: {d3:.2} / {h:.2} vs RTKLIB {score_3d} / {score_h}", s.name);
}

#[test]
fn ucr_sd_beats_rtklib_code_differential_and_ud_beats_single_point() {
    let Some(sd) = initial_fix("ucr_riverside_dgnss_20200712", false) else { return };
    assert!(sd.availability() > 0.99);
    assert_no_worse(&sd, 1.17, 0.62);
    let ud = initial_fix("ucr_riverside_dgnss_20200712", true).unwrap();
    assert_no_worse(&ud, 2.13, 1.40);
}

#[test]
fn berlin_ud_beats_rtklib_single_point() {
    let Some(s) = initial_fix("smartloc_berlin_potsdamer_platz", false) else { return };
    assert_eq!(s.availability(), 1.0);
    assert_no_worse(&s, 96.3, 48.4);
}

#[test]
fn static_sets_are_solved() {
    let Some(sd) = initial_fix("matrtklib_static", false) else { return };
    assert!(sd.d3.unwrap().p50 < 1.5);
    for (name, ud) in
        [("matrtklib_static", true), ("matrtklib_static_2018", false), ("matrtklib_static_2018", true), ("urbannav_hk_tst_static_20200603", false)]
    {
        let s = initial_fix(name, ud).unwrap();
        assert!(s.availability() > 0.99, "{name}");
        assert!(s.d3.unwrap().p50 < 10.0, "{name} {:?}", s.d3);
    }
}

#[test]
fn satellite_positions_match_the_smartloc_reference() {
    let Some(manifest) = shared_manifest("smartloc_berlin_potsdamer_platz") else { return };
    let scenario = load_scenario(&manifest).unwrap();
    let input = repo_root().join("../shared/data/smartloc_berlin_potsdamer_platz/Berlin_Potsdamer_Platz_Input.txt");
    let rows = compare_librsf(&input, &scenario, 126_641.7).unwrap();
    for r in &rows {
        assert_eq!(r.unmatched, 0);
        let limit = if r.constellation == Constellation::Glonass { 3.0 } else { 2.0 };
        assert!(r.plain.0 < limit && r.plain.1 < 2.5 * limit, "{r:?}");
        // The reference is at transmission: rotating ours into the reception frame is wrong by ~100 m.
        assert!(r.rotated.0 > 50.0);
    }
    assert_eq!(rows.len(), 2);
}

#[test]
fn every_shared_rinex_variant_parses() {
    let Some(_) = shared_manifest("urbannav_hk_tst_static_20200603") else { return };
    let d = repo_root().join("../shared/data");
    // RINEX 3.02 single-system navigation files of all four constellations.
    for ext in ["20n", "20g", "20l", "20b"] {
        let nav = read_nav(&d.join(format!("urbannav_hk_tst_static_20200603/hksc155d.{ext}"))).unwrap();
        assert!(!nav.ephemerides.is_empty(), "{ext}");
    }
    // 3.02 mixed with F/NAV records, 3.03 u-blox (gzip), 3.04 mixed.
    let mixed = read_nav(&d.join("matrtklib_static_2018/base.nav")).unwrap();
    assert!(mixed.klobuchar.is_some());
    let ucr = read_nav(&d.join("ucr_riverside_dgnss_20200712/unpacked_gz/COM3_200712.nav.gz")).unwrap();
    assert_eq!(ucr.ephemerides.len(), 25 + 39 + 12);
    for name in
        ["matrtklib_static", "matrtklib_static_2018", "urbannav_hk_tst_static_20200603", "ucr_riverside_dgnss_20200712", "smartloc_berlin_potsdamer_platz"]
    {
        let s = load_scenario(&shared_manifest(name).unwrap()).unwrap();
        let per_constellation = |c: Constellation| s.rover.epochs.iter().flat_map(|e| e.observations.iter()).filter(|o| o.sat.constellation == c).count();
        assert!(per_constellation(Constellation::Gps) > 0, "{name}");
        if name.starts_with("ucr") {
            // Record counts of SOURCE.md: 42841 GPS, 26668 Galileo, 20668 BeiDou.
            assert_eq!(s.rover.epochs.len(), 3810);
            assert!(per_constellation(Constellation::Galileo) > 26_000 && per_constellation(Constellation::BeiDou) > 20_000);
        }
    }
}

#[test]
fn gsdc_ground_truth_formats_are_read() {
    use host_gnss::truth::{read_truth, Truth, TruthFormat};
    let Some(_) = shared_manifest("gsdc_smartphone_excerpts_gnss_lib_py") else { return };
    let d = repo_root().join("../shared/data/gsdc_smartphone_excerpts_gnss_lib_py");
    for (file, format, rows) in [
        ("gsdc2021_pixel4/Pixel4_ground_truth.csv", TruthFormat::Gsdc2021, 199),
        ("gsdc2022/ground_truth.csv", TruthFormat::Gsdc2022, 200),
        ("gsdc2023_pixel7pro/ground_truth.csv", TruthFormat::Gsdc2022, 5),
    ] {
        let Truth::Track(s) = read_truth(&d.join(file), format, None, 0.0, false).unwrap() else { panic!("{file}") };
        assert_eq!(s.len(), rows, "{file}");
        // Mountain View / San Francisco Bay Area, near the surface.
        let g = shared_model::gnss::geometry::ecef_to_geodetic(&s[0].pos);
        assert!((g.lat.to_degrees() - 37.5).abs() < 0.5 && g.height.abs() < 100.0, "{file}");
    }
}
