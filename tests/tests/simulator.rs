//! The simulator end to end: its files go through the ordinary readers, initial fix and labels.

use host_gnss::initial_fix_run::{run_initial_fix, summarize, InitialFixOptions};
use host_gnss::labels::{label_run, ClockGraphConfig};
use host_gnss::rinex::nav::read_nav;
use host_gnss::scenario::{load_scenario, Scenario};
use shared_model::fix::initial::Mode;
use simulator::generate::{default_start, simulate, Preset, SimConfig, Simulated};
use simulator::output::write_scenario;
use std::path::PathBuf;
use system_tests::repo_root;

fn nav_file() -> PathBuf {
    repo_root().join("data/matrtklib_static_nagoya/base.nav")
}

fn run_sim(cfg: &SimConfig, seed: u64, dir_name: &str) -> (Simulated, Scenario, PathBuf) {
    let nav = read_nav(&nav_file()).unwrap();
    let sim = simulate(cfg, &nav, default_start(&nav).unwrap(), seed);
    let dir = std::env::temp_dir().join(format!("dlepvt-sim-{}-{dir_name}", std::process::id()));
    let manifest = write_scenario(&dir, dir_name, Preset::Medium.category(), "test", &sim, &[nav_file()], false).unwrap();
    let scenario = load_scenario(&manifest).unwrap();
    (sim, scenario, dir)
}

fn files(dir: &PathBuf) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .map(|p| (p.file_name().unwrap().to_string_lossy().into_owned(), std::fs::read(&p).unwrap()))
        .collect();
    v.sort();
    v
}

#[test]
fn the_same_seed_gives_byte_identical_files() {
    let cfg = SimConfig { duration_s: 60.0, ..SimConfig::preset(Preset::Deep) };
    let (_, _, a) = run_sim(&cfg, 5, "same-a");
    let (_, _, b) = run_sim(&cfg, 5, "same-b");
    let (_, _, c) = run_sim(&cfg, 6, "same-c");
    let (fa, fb, fc) = (files(&a), files(&b), files(&c));
    assert_eq!(fa.len(), 6);
    // Identical apart from the scenario name inside the manifest.
    for ((na, da), (nb, db)) in fa.iter().zip(&fb) {
        assert_eq!(na, nb);
        if na != "scenario.toml" {
            assert!(da == db, "{na} differs");
        }
    }
    assert!(fa.iter().zip(&fc).any(|((n, x), (_, y))| n == "rover.obs" && x != y));
}

#[test]
fn readers_and_initial_fix_take_simulated_scenarios_in_both_modes() {
    for (preset, limit) in [(Preset::Open, 3.0), (Preset::Medium, 8.0)] {
        let cfg = SimConfig { duration_s: 120.0, ..SimConfig::preset(preset) };
        let (sim, scenario, _) = run_sim(&cfg, 2, &format!("modes-{}", preset.name()));
        assert_eq!(scenario.rover.epochs.len(), sim.rover.len());
        assert_eq!(scenario.base.as_ref().unwrap().obs.epochs.len(), 120);
        for force_ud in [false, true] {
            let run = run_initial_fix(&scenario, &InitialFixOptions { force_ud, ..Default::default() }, &mut || {});
            let s = summarize(&scenario, &run);
            assert_eq!(s.mode, if force_ud { Mode::Undifferenced } else { Mode::SingleDifferenced });
            assert!(s.availability() > 0.95, "{} {force_ud}", preset.name());
            assert!(s.d3.unwrap().p50 < limit, "{} ud={force_ud}: {:?}", preset.name(), s.d3);
        }
        // All four constellations of the navigation file are simulated.
        let first = &scenario.rover.epochs[0];
        for c in shared_model::gnss::satellite::Constellation::ALL {
            assert!(first.observations.iter().any(|o| o.sat.constellation == c), "{c:?}");
        }
    }
}

/// Per measurement of every labelled epoch: (label, what the simulation says it should be,
/// the true multipath, the thermal noise in it).
fn labels_against_truth(sim: &Simulated, scenario: &Scenario, force_ud: bool) -> Vec<(f64, f64, f64, f64)> {
    let run = run_initial_fix(scenario, &InitialFixOptions { force_ud, ..Default::default() }, &mut || {});
    let labels = label_run(&run, scenario.truth.as_ref().unwrap(), &ClockGraphConfig::default());
    let truth_of = |rover: bool, k: usize, sat| {
        let tag = if rover { sim.rover[k].time } else { sim.base[k].time };
        sim.observations.iter().find(|o| o.rover == rover && o.sat == sat && o.tag == tag).copied()
    };
    let mut out = Vec::new();
    for (k, (e, l)) in run.epochs.iter().zip(&labels).enumerate() {
        let (Ok(fix), Some(l)) = (&e.result, l) else { continue };
        for (m, label) in fix.epoch.measurements.iter().zip(l) {
            let Some(r) = truth_of(true, k, m.sat) else { continue };
            // UD: multipath + noise + what the broadcast models miss. SD: rover multipath and
            // noise minus base noise, plus the rover−base atmosphere difference.
            let (expected, noise) = if force_ud {
                (r.multipath_m + r.noise_m + r.model_error_m, r.noise_m)
            } else {
                let Some(b) = truth_of(false, k, m.sat) else { continue };
                (r.multipath_m + r.noise_m - b.noise_m + r.atmosphere_m - b.atmosphere_m, r.noise_m - b.noise_m)
            };
            out.push((*label, expected, r.multipath_m, noise));
        }
    }
    out
}

#[test]
fn no_reflections_and_no_noise_give_zero_labels() {
    let cfg = SimConfig { duration_s: 60.0, ..SimConfig::preset(Preset::Medium) }.ideal();
    let (sim, scenario, _) = run_sim(&cfg, 3, "ideal");
    // UD: the receiver's models are the simulation's: every label is zero.
    let ud = labels_against_truth(&sim, &scenario, true);
    assert!(ud.len() > 1000, "{} labels", ud.len());
    let worst = ud.iter().fold(0.0f64, |m, (l, ..)| m.max(l.abs()));
    assert!(worst < 0.01, "UD worst label {worst} m");
    // SD: only the atmosphere difference between rover and base remains, exactly.
    let sd = labels_against_truth(&sim, &scenario, false);
    let worst = sd.iter().fold(0.0f64, |m, (l, e, ..)| m.max((l - e).abs()));
    assert!(worst < 0.01, "SD worst |label − atmosphere difference| {worst} m");
}

#[test]
fn labels_recover_the_simulated_multipath_within_the_noise() {
    let cfg = SimConfig { duration_s: 120.0, ..SimConfig::preset(Preset::Medium) };
    let (sim, scenario, _) = run_sim(&cfg, 4, "labels");
    for force_ud in [false, true] {
        let pairs = labels_against_truth(&sim, &scenario, force_ud);
        let errors: Vec<f64> = pairs.iter().map(|(l, e, ..)| (l - e).abs()).collect();
        let noise: Vec<f64> = pairs.iter().map(|p| p.3.abs()).collect();
        let big = pairs.iter().filter(|p| p.2.abs() > 5.0).count();
        let pct = |v: &[f64]| host_gnss::evaluation::percentile(v, 95.0).unwrap();
        assert!(errors.len() > 2000 && big > 20, "{} labels, {big} with > 5 m multipath", errors.len());
        // What remains is the clock estimate's error, smaller than the injected noise itself.
        assert!(pct(&errors) < pct(&noise), "ud={force_ud}: p95 |label − injected| {} vs p95 |noise| {}", pct(&errors), pct(&noise));
    }
}

#[test]
fn domain_randomisation_is_the_seeds_and_stays_in_its_ranges() {
    let deep = SimConfig::preset(Preset::Deep);
    assert_eq!(deep.randomized(7), deep.randomized(7));
    assert_ne!(deep.randomized(7).city, deep.randomized(8).city);
    let mut tallest: f64 = 0.0;
    for seed in 0..200 {
        let c = deep.randomized(seed);
        let (lo, hi) = c.city.height_m;
        assert!((5.0..40.0).contains(&lo) && (lo + 20.0..lo + 200.0).contains(&hi), "{seed}: {lo} {hi}");
        assert!((12.0..45.0).contains(&c.city.street_m) && (40.0..140.0).contains(&c.city.block_m));
        assert!((0.0..0.6).contains(&c.city.glass_share) && (0.1..0.5).contains(&c.correlator_spacing));
        assert!((15.0..22.0).contains(&c.tracking_threshold_dbhz) && (0.0..6.0).contains(&c.nlos_extra_loss_db));
        assert!(c.drive.turn_mps <= c.drive.cruise_mps && (5.0..15.0).contains(&c.drive.cruise_mps));
        // What the preset fixes and randomisation does not touch.
        assert_eq!((c.city.blocks, c.duration_s, c.receiver_clock), (deep.city.blocks, deep.duration_s, deep.receiver_clock));
        tallest = tallest.max(hi);
    }
    assert!(tallest > 200.0, "heights reach beyond 200 m: {tallest}");
}

#[test]
fn a_randomised_drive_at_a_real_site_sees_that_sites_sky() {
    // Berlin's own broadcast files (GPS + GLONASS, 2016), shipped with the excerpt.
    let dir = repo_root().join("data/smartloc_berlin_excerpt");
    let navs = [dir.join("brdc1580.16n"), dir.join("brdc1580.16g")];
    let mut nav = read_nav(&navs[0]).unwrap();
    nav.merge(read_nav(&navs[1]).unwrap());
    let origin = shared_model::gnss::geometry::Geodetic { lat: 52.5096f64.to_radians(), lon: 13.3759f64.to_radians(), height: 40.0 };
    let cfg = SimConfig { duration_s: 120.0, origin, ..SimConfig::preset(Preset::Deep).randomized(3) };
    let sim = simulate(&cfg, &nav, default_start(&nav).unwrap(), 3);
    let out = std::env::temp_dir().join(format!("dlepvt-sim-{}-berlin-twin", std::process::id()));
    let manifest = write_scenario(&out, "berlin_twin", Preset::Deep.category(), "test", &sim, &navs, true).unwrap();
    let scenario = load_scenario(&manifest).unwrap();
    use shared_model::gnss::satellite::Constellation;
    let seen: std::collections::BTreeSet<_> = scenario.rover.epochs.iter().flat_map(|e| e.observations.iter().map(|o| o.sat.constellation)).collect();
    assert_eq!(seen, [Constellation::Gps, Constellation::Glonass].into_iter().collect());
    assert!(sim.city.max_height > cfg.city.height_m.0 && sim.city.buildings.iter().any(|b| b.reflection_loss_db < 2.0), "glass facades");
    let run = run_initial_fix(&scenario, &InitialFixOptions::default(), &mut || {});
    let s = summarize(&scenario, &run);
    assert_eq!(s.mode, Mode::Undifferenced);
    assert!(s.availability() > 0.8 && s.d3.is_some(), "{:?}", s.d3);
}
