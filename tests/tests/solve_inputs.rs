//! `dlepvt solve`'s inputs: a drive gives the same DLE-PVT fixes from its RINEX files as from
//! the u-blox and RTCM 3 logs `dlepvt replay` makes of it (the logs read by the host readers
//! into a scenario), and those are the co-processor stream engine's fixes bit for bit (which
//! `streams.rs` shows equal to the firmware's under QEMU). Real receiver logs in
//! `../shared/data` read with every frame an independent scan finds
//! (`scripts/ubx_frame_count.py`), and solve end to end against the receiver's own fixes.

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
        // The same bytes as the replay of the file as read (what the wire rounds, the replay
        // rounds the same): for Nagoya the very streams `firmware_qemu.rs` runs on the firmware.
        let plain = replay(&load_scenario(&shipped_manifest(name)).unwrap(), !sd, MsmKind::MSM7).unwrap();
        assert!(plain.rover == rover_bytes && plain.base == base_bytes, "{name}: the wire-rounded drive replays to the same bytes");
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

/// `scripts/ubx_frame_count.py`'s count of the checksum-valid frames per "CC-II" class and id
/// (and "total") of each log; `None` without python3 (said on stderr).
fn independent_frame_counts(logs: &[std::path::PathBuf]) -> Option<serde_json::Value> {
    let script = system_tests::repo_root().join("scripts/ubx_frame_count.py");
    match std::process::Command::new("python3").arg(script).args(logs).output() {
        Ok(out) if out.status.success() => Some(serde_json::from_slice(&out.stdout).unwrap()),
        Ok(out) => panic!("ubx_frame_count.py: {}", String::from_utf8_lossy(&out.stderr)),
        Err(e) => {
            eprintln!("skipping the independent count: python3 does not run ({e})");
            None
        }
    }
}

#[test]
fn real_receiver_logs_recover_every_intact_frame() {
    let files = [
        ("polyu_campus_ubx_logs", "COM18___9600_240925_072456.ubx"),
        ("polyu_campus_ubx_logs", "COM6___9600_250916_020025_blockz.ubx"),
        ("galway_m8p_base_rover_ubx", "rover-20181004-1532.ubx.gz"),
        ("galway_m8p_base_rover_ubx", "base-20181004-1452.ubx.gz"),
        ("galway_m8p_base_rover_ubx", "rover-20181009-1221.ubx.gz"),
        ("galway_m8p_base_rover_ubx", "base-20181009-1220.ubx.gz"),
    ];
    let Some(paths) = files.iter().map(|(folder, file)| shared_data_file(folder, file)).collect::<Option<Vec<_>>>() else { return };
    let Some(counts) = independent_frame_counts(&paths) else { return };
    for path in &paths {
        let log = read_ubx_log(path).unwrap();
        let theirs = &counts[path.to_str().unwrap()];
        let name = path.file_name().unwrap().to_string_lossy();
        assert_eq!(u64::from(log.frames.frames), theirs["total"].as_u64().unwrap(), "{name}: every intact frame");
        for ((class, id), n) in &log.messages {
            assert_eq!(Some(*n as u64), theirs[format!("{class:02X}-{id:02X}")].as_u64(), "{name}: {class:02X}-{id:02X}");
        }
        assert_eq!(log.obs.epochs.len() + log.refused_rawx, log.messages.get(&ubx::RXM_RAWX).copied().unwrap_or(0), "{name}: every RAWX an epoch or refused");
        assert_eq!(log.refused_rawx, 0, "{name}");
        // The data sets' SOURCE.md: every checksum valid but in the Galway bases.
        assert_eq!(log.frames.bad_checksum == 0, !name.starts_with("base"), "{name}: {:?}", log.frames);
    }
    // What the readers take from them.
    let polyu = read_ubx_log(&paths[0]).unwrap();
    assert_eq!(polyu.receiver_fixes.len(), 196, "COM18: a NAV-PVT fix per epoch");
    assert!(polyu.nav.ephemerides.len() >= 6 && polyu.messages.contains_key(&NAV_PVT));
    let block_z = read_ubx_log(&paths[1]).unwrap();
    // Block Z is half blocked: 5 GPS satellites sent their three subframes in its 186 s.
    assert_eq!(block_z.nav.ephemerides.len(), 5);
    let rover = read_ubx_log(&paths[4]).unwrap();
    assert_eq!(rover.receiver_fixes.len(), 2072, "the Galway rover: NAV-SOL, no NAV-PVT");
    assert!(rover.messages.contains_key(&NAV_SOL));
    let base = read_ubx_log(&paths[5]).unwrap();
    assert!((1000..1100).contains(&base.frames.bad_checksum), "the damaged base: {:?}", base.frames);
    assert!(base.messages.contains_key(&NAV_SVIN) && base.survey_in.is_some_and(|p| (p.norm() - 6.36e6).abs() < 2e4), "its survey-in on the Earth's surface");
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
