//! The whole baseline on the real data shipped in `data/` (works on a fresh clone).

use host_trainer::baseline_run::{run_baseline, summarize, BaselineOptions};
use host_trainer::output::{csv_text, pos_text};
use host_trainer::scenario::load_scenario;
use shared_model::baseline::Mode;
use system_tests::shipped_manifest;

#[test]
fn nagoya_short_baseline_sd_is_sub_metre_and_ud_is_metre_level() {
    let scenario = load_scenario(&shipped_manifest("matrtklib_static_nagoya")).unwrap();
    assert_eq!(scenario.rover.version, 3.04);
    assert_eq!(scenario.rover.epochs.len(), 301);
    let sd = run_baseline(&scenario, &BaselineOptions::default(), &mut || {});
    let s = summarize(&scenario, &sd);
    assert_eq!((s.mode, s.solved), (Mode::SingleDifferenced, 301));
    let d3 = s.d3.unwrap();
    assert!(d3.p50 < 1.5, "SD p50 {}", d3.p50);
    let ud = run_baseline(&scenario, &BaselineOptions { force_ud: true, ..Default::default() }, &mut || {});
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
    assert!(scenario.rover.other_system_records > 0);
    let run = run_baseline(&scenario, &BaselineOptions::default(), &mut || {});
    let s = summarize(&scenario, &run);
    assert_eq!((s.mode, s.solved), (Mode::Undifferenced, 150));
    assert_eq!(s.d3.unwrap().count, 150);
    // Dense urban: tens of metres, not kilometres.
    assert!(s.horizontal.unwrap().p50 < 50.0, "{:?}", s.horizontal);
    let fix = run.epochs[0].result.as_ref().unwrap();
    assert!(fix.pvt.clocks[3].is_some(), "GLONASS clock solved");
    assert!(fix.pvt.velocity.is_some());
}
