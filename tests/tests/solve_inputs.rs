//! `dlepvt solve`'s inputs: a drive gives the same DLE-PVT fixes from its RINEX files as from
//! the u-blox and RTCM 3 logs `dlepvt replay` makes of it (the logs read by the host readers
//! into a scenario), and those are the co-processor stream engine's fixes bit for bit (which
//! `streams.rs` shows equal to the firmware's under QEMU). Real receiver logs in
//! `../shared/data` read with the message counts an independent parser found, and solve end
//! to end against the receiver's own fixes.

use host_gnss::comparison::{engine_config, evaluate, Precision, Setup};
use host_gnss::dle_run::ScenarioEval;
use host_gnss::evaluation::error_stats;
use host_gnss::replay::replay;
use host_gnss::scenario::{load_manifest, load_scenario, BaseSpec, Scenario};
use host_gnss::solve_output::receiver_differences;
use host_gnss::split::{Split, SplitName};
use host_gnss::ubx_log::{read_ubx_log, NAV_PVT, NAV_SOL, NAV_SVIN};
use shared_model::engine::EngineConfig;
use shared_model::learned::inference::blob::Blob;
use shared_model::wire::rtcm::MsmKind;
use shared_model::wire::ubx::{self, Frame};
use std::path::Path;
use system_tests::{as_the_wire_carries_it, firmware_blob, host_stream_run, pool_manifest, result_frames, shared_data_file, shipped_manifest};

fn solve(scenario: &Scenario, config: EngineConfig) -> ScenarioEval {
    let bytes = firmware_blob();
    let split = Split { test: vec![scenario.manifest.name.clone()], ..Split::default() };
    let setup = Setup { split: &split, which: SplitName::Test, precision: Precision::Integer, config };
    evaluate("firmware".into(), Blob::parse(&bytes).unwrap(), std::slice::from_ref(scenario), setup, &mut || {}).scenarios.remove(0)
}

/// The scenario of the replayed logs of `s`: the rover's UBX, and the base's RTCM as the base
/// (SD, its position from the 1005 message) or only as navigation (UD).
fn from_logs(s: &Scenario, dir: &Path, sd: bool) -> (Scenario, Vec<u8>, Vec<u8>) {
    let streams = replay(s, !sd, MsmKind::MSM7).unwrap();
    std::fs::create_dir_all(dir).unwrap();
    let (rover, base) = (dir.join("rover.ubx"), dir.join("base.rtcm3"));
    std::fs::write(&rover, &streams.rover).unwrap();
    std::fs::write(&base, &streams.base).unwrap();
    let mut manifest = s.manifest.clone();
    (manifest.rover, manifest.navigation, manifest.base) = (rover, Vec::new(), None);
    if sd {
        manifest.base = Some(BaseSpec { observations: base, position_ecef: None, position_llh: None, position_file: None });
    } else {
        manifest.navigation = vec![base];
    }
    manifest.truth = None;
    (load_manifest(manifest, Path::new("command line")).unwrap(), streams.rover, streams.base)
}

#[test]
fn a_drive_solves_the_same_from_rinex_and_from_its_replayed_logs() {
    for (name, sd) in [("matrtklib_static_nagoya", true), ("smartloc_berlin_excerpt", false)] {
        let rinex = as_the_wire_carries_it(load_scenario(&shipped_manifest(name)).unwrap());
        let dir = std::env::temp_dir().join(format!("dlepvt-solve-inputs-{}-{name}", std::process::id()));
        let (logs, rover_bytes, base_bytes) = from_logs(&rinex, &dir, sd);
        assert_eq!(logs.rover.epochs.len(), rinex.rover.epochs.len(), "{name}: rover epochs");
        let first_difference = logs.rover.epochs.iter().zip(&rinex.rover.epochs).position(|(a, b)| a != b);
        assert_eq!(first_difference, None, "{name}: the UBX log's epochs are the RINEX epochs");
        assert_eq!(logs.base.is_some(), sd, "{name}");
        if let (Some(a), Some(b)) = (&logs.base, &rinex.base) {
            assert!((a.position - b.position).norm() < 1e-3, "{name}: the station position from RTCM 1005");
            assert_eq!(a.obs.epochs.len(), b.obs.epochs.len(), "{name}: base epochs");
        }
        let (from_rinex, from_logs) = (solve(&rinex, EngineConfig::device()), solve(&logs, EngineConfig::device()));
        assert_eq!(from_rinex.mode, from_logs.mode);
        let fixes = |s: &ScenarioEval| s.epochs.iter().map(|e| (e.tag, e.fixes.dle.map(|d| d.pos))).collect::<Vec<_>>();
        let (dle, reference) = (fixes(&from_logs), fixes(&from_rinex));
        assert_eq!(
            dle.iter().map(|(t, d)| (*t, d.is_some())).collect::<Vec<_>>(),
            reference.iter().map(|(t, d)| (*t, d.is_some())).collect::<Vec<_>>(),
            "{name}: the same epochs fix"
        );
        if sd {
            // The base's RTCM sends its observations one constellation after the other (MSM7
            // per constellation), C/N0 in 1/16 dB-Hz and ranges in 2^-29 ms; RINEX in file
            // order and its decimals: the SD tokens come in another order, the weights and
            // ranges differ in their last digits.
            let largest = dle.iter().zip(&reference).filter_map(|((_, a), (_, b))| Some((a.as_ref()? - b.as_ref()?).norm())).fold(0.0, f64::max);
            assert!(largest < 0.5, "{name}: DLE-PVT fixes from RINEX and from the logs {largest} m apart");
        } else {
            assert_eq!(dle, reference, "{name}: the same DLE-PVT fixes from RINEX and from the logs, bit for bit");
        }
        assert!(dle.iter().filter(|(_, d)| d.is_some()).count() * 10 > dle.len() * 9, "{name}: most epochs fix");
        // The stream engine (the firmware's code) over the same bytes.
        let (out, _) = host_stream_run(&rover_bytes, &base_bytes);
        let frames = result_frames(&out);
        assert_eq!(frames.len(), dle.len(), "{name}: one result frame per epoch");
        for (k, (f, (_, d))) in frames.iter().zip(&dle).enumerate() {
            let p = Frame::of(f).payload;
            let stream = (p[10] & 4 != 0).then(|| [0, 1, 2].map(|i| f64::from_le_bytes(p[60 + 8 * i..68 + 8 * i].try_into().unwrap())));
            assert_eq!(stream, d.map(|d| [d.x, d.y, d.z]), "{name} epoch {k}: the stream engine's DLE fix bit for bit");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[test]
fn real_receiver_logs_read_with_the_counts_an_independent_parser_found() {
    // The counts of the data sets' SOURCE.md (an independent UBX parser; every checksum valid
    // in these three logs, about 1060 bad frames in the Galway base of 2018-10-09).
    let expected = [
        ("polyu_campus_ubx_logs", "COM18___9600_240925_072456.ubx", [196, 2381, 196], NAV_PVT),
        ("polyu_campus_ubx_logs", "COM6___9600_250916_020025_blockz.ubx", [186, 1880, 186], NAV_PVT),
        ("galway_m8p_base_rover_ubx", "rover-20181009-1221.ubx.gz", [2072, 11488, 2072], NAV_SOL),
    ];
    for (folder, file, [rawx, sfrbx, nav], fix_message) in expected {
        let Some(path) = shared_data_file(folder, file) else { return };
        let log = read_ubx_log(&path).unwrap();
        let count = |id: (u8, u8)| log.messages.get(&id).copied().unwrap_or(0);
        assert_eq!([count(ubx::RXM_RAWX), count(ubx::RXM_SFRBX), count(fix_message)], [rawx, sfrbx, nav], "{file}");
        assert_eq!(log.frames.bad_checksum, 0, "{file}");
        assert_eq!(log.obs.epochs.len(), rawx, "{file}: every RAWX an epoch");
        assert!(log.receiver_fixes.len() * 10 >= nav * 9, "{file}: {} receiver fixes", log.receiver_fixes.len());
        // Block Z is half blocked: 5 GPS satellites sent their three subframes in its 186 s.
        assert!(log.nav.ephemerides.len() >= 5, "{file}: {} GPS ephemerides from the subframes", log.nav.ephemerides.len());
    }
    let Some(base) = shared_data_file("galway_m8p_base_rover_ubx", "base-20181009-1220.ubx.gz") else { return };
    let log = read_ubx_log(&base).unwrap();
    assert_eq!(log.messages.get(&ubx::RXM_RAWX).copied(), Some(529), "the damaged base's RAWX frames");
    assert!((1000..1100).contains(&log.frames.bad_checksum), "the damaged base: {:?}", log.frames);
    assert!(log.messages.contains_key(&NAV_SVIN) && log.survey_in.is_some_and(|p| (p.norm() - 6.36e6).abs() < 2e4), "its survey-in on the Earth's surface");
}

#[test]
fn real_receiver_logs_solve_near_the_receivers_own_fixes() {
    for name in ["polyu_campus_20240925", "galway_m8p_20181009"] {
        let folder = if name.starts_with("polyu") { "polyu_campus_ubx_logs" } else { "galway_m8p_base_rover_ubx" };
        let Some(manifest) = pool_manifest(folder, name) else { return };
        let scenario = load_scenario(&manifest).unwrap();
        let s = solve(&scenario, engine_config(false));
        let differences = receiver_differences(&s, &scenario.receiver_fixes, |f| f.dle);
        assert!(differences.len() * 3 > s.epochs.len(), "{name}: {} of {} epochs compared", differences.len(), s.epochs.len());
        let horizontal = error_stats(&differences.iter().map(|d| d.horizontal).collect::<Vec<_>>()).unwrap();
        // GPS-only fixes against the receiver's multi-constellation ones: metres, not tens.
        assert!(horizontal.p50 < 5.0, "{name}: {horizontal:?}");
    }
}
