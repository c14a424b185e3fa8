//! The evaluation's per-epoch solution files hold what its tables say: the `.pos` files of
//! `dlepvt eval --pos`, read back by a strict reader of RTKLIB's solution format (written here
//! from the format, not from our writer), give the table's scores again against the truth.

use host_gnss::calibration::CovarianceScale;
use host_gnss::comparison::{engine_config, evaluate, pool, rows, Precision, Setup};
use host_gnss::evaluation::error_stats;
use host_gnss::output::evaluation_pos_text;
use host_gnss::scenario::load_scenario;
use host_gnss::split::{Split, SplitName};
use shared_model::gnss::time::GpsTime;
use shared_model::learned::inference::blob::Blob;
use shared_model::Vec3;
use system_tests::{firmware_blob, read_rtklib_pos, shipped_manifest};

#[test]
fn pos_files_of_an_evaluation_reproduce_its_scores() {
    let scenario = load_scenario(&shipped_manifest("smartloc_berlin_excerpt")).unwrap();
    let blob_bytes = firmware_blob();
    let split = Split { test: vec![scenario.manifest.name.clone()], ..Split::default() };
    let setup = Setup { split: &split, which: SplitName::Test, precision: Precision::F32, config: engine_config(false) };
    let evaluation = evaluate("SPRVO".into(), Blob::parse(&blob_bytes).unwrap(), std::slice::from_ref(&scenario), setup, &mut || {});
    let table = rows(&pool(std::slice::from_ref(&evaluation)));
    let s = &evaluation.scenarios[0];
    let dle = read_rtklib_pos(&evaluation_pos_text(s, "dlepvt eval (SPRVO)", false, CovarianceScale::FORMAL));
    let reference = read_rtklib_pos(&evaluation_pos_text(s, "dlepvt eval (baseline)", true, CovarianceScale::FORMAL));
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
