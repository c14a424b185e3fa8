//! `dlepvt solve` as a user runs it: a shipped drive solved with the firmware's weights, every
//! output file read back by a checker we did not write where one exists (NMEA 0183 by the
//! `nmea` crate, GeoJSON by the `geojson` crate and RFC 7946's structure) or a strict reader
//! of the format (RTKLIB `.pos`), the files agreeing with each other; and every error path
//! exits with status 1 and a message that names the file and the problem.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use system_tests::{read_rtklib_pos, repo_root, shipped_manifest};

fn dlepvt(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dlepvt")).args(args).env_remove("RUST_BACKTRACE").output().expect("dlepvt runs")
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("dlepvt-solve-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn firmware_model() -> String {
    repo_root().join("firmware/model.dleb").to_string_lossy().into_owned()
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn a_shipped_drive_solves_into_files_that_independent_readers_accept() {
    let out = scratch("berlin");
    let manifest = shipped_manifest("smartloc_berlin_excerpt");
    let run = dlepvt(&["solve", "--model", &firmware_model(), "--satellites", "--out", out.to_str().unwrap(), manifest.to_str().unwrap()]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let summary = String::from_utf8_lossy(&run.stdout);
    assert!(summary.contains("DLE-PVT − truth"), "{summary}");
    let name = "smartloc_berlin_excerpt";
    let pos = read_rtklib_pos(&read(&out.join(format!("{name}.pos"))));
    assert!(pos.len() > 140, "{} fixes of 150 epochs", pos.len());

    // CSV: one row per epoch, the DLE rows are the .pos fixes.
    let csv = read(&out.join(format!("{name}.csv")));
    let mut rows = csv.lines();
    let header: Vec<&str> = rows.next().unwrap().split(',').collect();
    let column = |n: &str| header.iter().position(|h| *h == n).unwrap_or_else(|| panic!("column {n}"));
    let rows: Vec<Vec<&str>> = rows.map(|r| r.split(',').collect()).collect();
    assert_eq!(rows.len(), 150);
    assert!(rows.iter().all(|r| r.len() == header.len()), "every row has every column");
    let dle_rows: Vec<&Vec<&str>> = rows.iter().filter(|r| r[column("status")] == "dle").collect();
    assert_eq!(dle_rows.len(), pos.len());
    for (r, (_, (_, p, _))) in dle_rows.iter().zip(&pos) {
        let xyz = ["x_m", "y_m", "z_m"].map(|c| r[column(c)].parse::<f64>().unwrap());
        assert!(((xyz[0] - p.x).powi(2) + (xyz[1] - p.y).powi(2) + (xyz[2] - p.z).powi(2)).sqrt() < 0.01);
        assert!(r[column("corrected")].parse::<usize>().unwrap() <= r[column("satellites")].parse::<usize>().unwrap());
    }

    // NMEA: every sentence parses, four per fix, and GGA's position is the .pos position.
    let nmea_text = read(&out.join(format!("{name}.nmea")));
    let (mut gga, mut rmc, mut gsa, mut gst) = (Vec::new(), 0, 0, 0);
    for line in nmea_text.lines() {
        match nmea::parse_str(line).unwrap_or_else(|e| panic!("{line}: {e:?}")) {
            nmea::ParseResult::GGA(g) => gga.push(g),
            nmea::ParseResult::RMC(r) => {
                assert!(r.fix_date.is_some() && r.speed_over_ground.is_some());
                rmc += 1;
            }
            nmea::ParseResult::GSA(g) => {
                assert!(!g.fix_sats_prn.is_empty() && g.pdop.is_some());
                gsa += 1;
            }
            nmea::ParseResult::GST(g) => {
                assert!(g.ellipse_semi_major_sd.unwrap() >= g.ellipse_semi_minor_sd.unwrap());
                gst += 1;
            }
            other => panic!("unexpected sentence {other:?}"),
        }
    }
    assert_eq!((gga.len(), rmc, gst), (pos.len(), pos.len(), pos.len()));
    assert!(gsa >= pos.len(), "one GSA per constellation and fix");
    assert!(nmea_text.starts_with("$GNGGA"), "Berlin's fixes use GPS and GLONASS: talker GN");
    for (g, (_, (_, p, _))) in gga.iter().zip(&pos) {
        let geo = shared_model::gnss::geometry::ecef_to_geodetic(p);
        assert!((g.latitude.unwrap() - geo.lat.to_degrees()).abs() < 1e-6 && (g.longitude.unwrap() - geo.lon.to_degrees()).abs() < 1e-6);
        assert!(
            (f64::from(g.altitude.unwrap()) + f64::from(g.geoid_separation.unwrap()) - geo.height).abs() < 0.01,
            "altitude + separation = ellipsoidal height"
        );
    }

    // GeoJSON: the geojson crate reads it; RFC 7946: a FeatureCollection of Features with a
    // LineString of [longitude, latitude, height] positions; one time per position.
    let text = read(&out.join(format!("{name}.geojson")));
    let parsed: geojson::GeoJson = text.parse().expect("GeoJSON");
    let geojson::GeoJson::FeatureCollection(collection) = parsed else { panic!("not a FeatureCollection") };
    assert_eq!(collection.features.len(), 1);
    let feature = &collection.features[0];
    let Some(geojson::Geometry { value: geojson::GeometryValue::LineString { coordinates }, .. }) = &feature.geometry else { panic!("not a LineString") };
    assert_eq!(coordinates.len(), pos.len());
    let first = coordinates[0].as_slice();
    let geo = shared_model::gnss::geometry::ecef_to_geodetic(&pos.values().next().unwrap().1);
    assert!((first[0] - geo.lon.to_degrees()).abs() < 1e-7 && (first[1] - geo.lat.to_degrees()).abs() < 1e-7, "longitude first: {first:?}");
    let times = feature.property("coordTimes").and_then(|t| t.as_array()).expect("coordTimes");
    assert_eq!(times.len(), coordinates.len());
    assert!(times[0].as_str().unwrap().starts_with("2016-06-06T"), "{:?}", times[0]);

    // KML: a timed track with as many times as coordinates.
    let kml = read(&out.join(format!("{name}.kml")));
    assert_eq!(kml.matches("<when>").count(), pos.len());
    assert_eq!(kml.matches("<gx:coord>").count(), pos.len());

    // Per satellite: one row per token, σ positive where the network saw the token.
    let sats = read(&out.join(format!("{name}-satellites.csv")));
    let seen: Vec<f64> = sats.lines().skip(1).filter_map(|l| l.split(',').nth(6).filter(|s| !s.is_empty()).map(|s| s.parse().unwrap())).collect();
    assert!(!seen.is_empty() && seen.iter().all(|s| *s > 0.0));
    let _ = std::fs::remove_dir_all(&out);
}

/// Runs a failing solve: status 1, and the message names `file` and says `problem`.
fn fails_naming(args: &[&str], file: &str, problem: &str) {
    let run = dlepvt(args);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert_eq!(run.status.code(), Some(1), "{args:?}: {stderr}");
    assert!(stderr.contains(file) && stderr.contains(problem), "{args:?}: expected {file} and '{problem}' in: {stderr}");
}

#[test]
fn every_error_path_exits_1_naming_the_file_and_the_problem() {
    let dir = scratch("errors");
    let data = repo_root().join("data/smartloc_berlin_excerpt");
    let rover = data.join("rover.obs").to_string_lossy().into_owned();
    let model = firmware_model();
    let out = dir.join("out").to_string_lossy().into_owned();
    // Missing navigation: a RINEX rover alone.
    fails_naming(&["solve", "--model", &model, "--out", &out, "--rover", &rover], "command line", "no usable ephemeris");
    // No epochs: an empty u-blox log, and one with only NMEA.
    let empty = dir.join("empty.ubx");
    std::fs::write(&empty, b"").unwrap();
    fails_naming(&["solve", "--model", &model, "--out", &out, "--rover", empty.to_str().unwrap()], "empty.ubx", "no UBX frames");
    // Unknown messages only: NMEA and a UBX frame of a class no reader uses (MON-VER poll).
    let unknown = dir.join("nmea-only.ubx");
    std::fs::write(&unknown, b"$GPGGA,000000.00,,,,,0,00,,,M,,M,,*66\r\n\xb5\x62\x0a\x04\x00\x00\x0e\x34").unwrap();
    fails_naming(&["solve", "--model", &model, "--out", &out, "--rover", unknown.to_str().unwrap()], "nmea-only.ubx", "none of them an RXM-RAWX");
    // A model of other dimensions or damaged: a blob cut short.
    let blob = std::fs::read(&model).unwrap();
    let cut = dir.join("cut.dleb");
    std::fs::write(&cut, &blob[..blob.len() / 2]).unwrap();
    fails_naming(
        &["solve", "--model", cut.to_str().unwrap(), "--out", &out, "--rover", &rover, "--nav", data.join("brdc1580.16n").to_str().unwrap()],
        "cut.dleb",
        "not a usable weights blob",
    );
    // A file that does not exist.
    fails_naming(&["solve", "--model", &model, "--out", &out, "--rover", "no-such-drive.obs"], "no-such-drive.obs", "cannot read");
    let _ = std::fs::remove_dir_all(&dir);
}
