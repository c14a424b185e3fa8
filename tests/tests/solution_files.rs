//! The evaluation's per-epoch solution files hold what its tables say: the `.pos` files of
//! `dlepvt eval --pos`, read back by a strict reader of RTKLIB's solution format (written here
//! from the format, not from our writer), give the table's scores again against the truth.

use host_gnss::comparison::{engine_config, evaluate, pool, rows, Precision, Setup};
use host_gnss::evaluation::error_stats;
use host_gnss::output::evaluation_pos_text;
use host_gnss::scenario::load_scenario;
use host_gnss::split::{Split, SplitName};
use shared_model::gnss::geometry::{geodetic_to_ecef, Geodetic};
use shared_model::gnss::time::{Calendar, GpsTime};
use shared_model::learned::inference::blob::Blob;
use shared_model::Vec3;
use std::collections::BTreeMap;
use system_tests::{firmware_blob, shipped_manifest};

/// A `.pos` file in RTKLIB's llh form, strictly: `%` header lines including the column line,
/// then lines of exactly 15 fields: `yyyy/mm/dd hh:mm:ss.sss`, latitude and longitude (deg)
/// in range, height (m), Q in 1..=6, satellites, sdn/sde/sdu ≥ 0, sdne/sdeu/sdun, age, ratio.
/// Returns GPST and ECEF position per line; panics naming the line on anything else.
fn read_pos(text: &str) -> BTreeMap<String, (GpsTime, Vec3, u8)> {
    let mut lines = text.lines().enumerate();
    let mut columns = false;
    let mut out = BTreeMap::new();
    for (k, line) in &mut lines {
        if let Some(header) = line.strip_prefix('%') {
            columns |= header.split_whitespace().collect::<Vec<_>>()
                == [
                    "GPST",
                    "latitude(deg)",
                    "longitude(deg)",
                    "height(m)",
                    "Q",
                    "ns",
                    "sdn(m)",
                    "sde(m)",
                    "sdu(m)",
                    "sdne(m)",
                    "sdeu(m)",
                    "sdun(m)",
                    "age(s)",
                    "ratio",
                ];
            continue;
        }
        assert!(columns, "line {}: data before the column header", k + 1);
        let f: Vec<&str> = line.split_whitespace().collect();
        assert_eq!(f.len(), 15, "line {}: {line}", k + 1);
        let date: Vec<u32> = f[0].split('/').map(|v| v.parse().unwrap()).collect();
        let time: Vec<&str> = f[1].split(':').collect();
        assert!(date.len() == 3 && time.len() == 3 && f[1].len() == 12, "line {}: time {} {}", k + 1, f[0], f[1]);
        let number = |i: usize| -> f64 { f[i].parse().unwrap_or_else(|_| panic!("line {}: field {} '{}'", k + 1, i + 1, f[i])) };
        let (lat, lon, height) = (number(2), number(3), number(4));
        assert!(lat.abs() <= 90.0 && lon.abs() <= 180.0, "line {}", k + 1);
        let q: u8 = f[5].parse().unwrap();
        assert!((1..=6).contains(&q) && f[6].parse::<u32>().is_ok(), "line {}", k + 1);
        assert!((7..=9).all(|i| number(i) >= 0.0) && (10..15).all(|i| number(i).is_finite()), "line {}", k + 1);
        let calendar = Calendar {
            year: date[0] as i32,
            month: date[1] as u8,
            day: date[2] as u8,
            hour: time[0].parse().unwrap(),
            minute: time[1].parse().unwrap(),
            second: time[2].parse().unwrap(),
        };
        let pos = geodetic_to_ecef(&Geodetic { lat: lat.to_radians(), lon: lon.to_radians(), height });
        out.insert(format!("{} {}", f[0], f[1]), (GpsTime::from_calendar(calendar).unwrap(), pos, q));
    }
    out
}

#[test]
fn pos_files_of_an_evaluation_reproduce_its_scores() {
    let scenario = load_scenario(&shipped_manifest("smartloc_berlin_excerpt")).unwrap();
    let blob_bytes = firmware_blob();
    let split = Split { test: vec![scenario.manifest.name.clone()], ..Split::default() };
    let setup = Setup { split: &split, which: SplitName::Test, precision: Precision::F32, config: engine_config(false) };
    let evaluation = evaluate("SPRVO".into(), Blob::parse(&blob_bytes).unwrap(), std::slice::from_ref(&scenario), setup, &mut || {});
    let table = rows(&pool(std::slice::from_ref(&evaluation)));
    let s = &evaluation.scenarios[0];
    let dle = read_pos(&evaluation_pos_text(s, "dlepvt eval (SPRVO)", false, 1.0));
    let reference = read_pos(&evaluation_pos_text(s, "dlepvt eval (baseline)", true, 1.0));
    assert!(dle.len() > 140 && reference.len() > 140, "{} / {} fixes of 150 epochs", dle.len(), reference.len());
    assert!(dle.values().all(|(_, _, q)| *q == 5), "UD fixes are RTKLIB's single (Q = 5)");
    let truth = scenario.truth.as_ref().unwrap();
    let error = |(t, pos, _): &(GpsTime, Vec3, u8)| (pos - truth.at(*t).unwrap()).norm();
    let paired: Vec<(f64, f64)> = dle.iter().filter_map(|(time, d)| Some((error(reference.get(time)?), error(d)))).collect();
    for (method, errors) in [("baseline", paired.iter().map(|p| p.0).collect::<Vec<_>>()), ("SPRVO", paired.iter().map(|p| p.1).collect())] {
        let row = table.iter().find(|r| r.method == method).unwrap();
        let from_file = error_stats(&errors).unwrap();
        assert_eq!(from_file.count, row.epochs, "{method}");
        assert!(
            (from_file.score - row.score).abs() < 0.01 && (from_file.p95 - row.p95).abs() < 0.01,
            "{method}: {from_file:?} against the table's {}",
            row.score
        );
    }
}
