//! Labels, tokens and datasets on the shipped real data.

use host_gnss::dataset::{encode, read_dataset, write_dataset};
use host_gnss::initial_fix_run::{run_initial_fix, InitialFixOptions};
use host_gnss::labels::{label_run, ClockGraphConfig};
use host_gnss::prepare::{prepare, prepare_with_stats};
use host_gnss::scenario::load_scenario;
use host_gnss::split::Split;
use shared_model::gnss::satellite::{Constellation, SatId};
use system_tests::shipped_manifest;

#[test]
fn labels_recover_multipath_injected_into_real_data() {
    let clean = load_scenario(&shipped_manifest("matrtklib_static_nagoya")).unwrap();
    let target = SatId::new(Constellation::Gps, 14).unwrap();
    let mut dirty = clean.clone();
    // Known multipath: a 25 m NLOS-like delay on one satellite for 100 epochs.
    for e in &mut dirty.rover.epochs[100..200] {
        for o in e.observations.iter_mut().filter(|o| o.sat == target) {
            o.code += 25.0;
        }
    }
    let opts = InitialFixOptions::default();
    let truth = clean.truth.as_ref().unwrap();
    let label_of = |sc: &host_gnss::scenario::Scenario| {
        let run = run_initial_fix(sc, &opts, &mut || {});
        let labels = label_run(&run, truth, &ClockGraphConfig::default());
        run.epochs
            .iter()
            .zip(labels)
            .map(|(e, l)| {
                let fix = e.result.as_ref().ok()?;
                let i = fix.epoch.measurements.iter().position(|m| m.sat == target)?;
                l.map(|l| l[i])
            })
            .collect::<Vec<_>>()
    };
    let (a, b) = (label_of(&clean), label_of(&dirty));
    let mut checked = 0;
    for (k, (x, y)) in a.iter().zip(&b).enumerate() {
        let (Some(x), Some(y)) = (x, y) else { continue };
        let injected = if (100..200).contains(&k) { 25.0 } else { 0.0 };
        assert!((y - x - injected).abs() < 0.3, "epoch {k}: {x} → {y}");
        checked += 1;
    }
    assert!(checked > 250, "{checked}");
}

#[test]
fn prepared_shipped_data_has_small_static_labels_and_heavy_urban_tails() {
    let scenarios: Vec<_> = ["matrtklib_static_nagoya", "smartloc_berlin_excerpt"].iter().map(|n| load_scenario(&shipped_manifest(n)).unwrap()).collect();
    let split = Split { train: vec!["matrtklib_static_nagoya".into()], test: vec!["smartloc_berlin_excerpt".into()], ..Split::default() };
    let (datasets, stats, summaries) = prepare(&scenarios, &split, &InitialFixOptions::default(), &ClockGraphConfig::default(), 1, &|_| {});
    // Two threads give the same datasets, statistics and summaries, in the same order.
    let (parallel, parallel_stats, parallel_summaries) = prepare(&scenarios, &split, &InitialFixOptions::default(), &ClockGraphConfig::default(), 2, &|_| {});
    assert!(parallel.iter().map(encode).eq(datasets.iter().map(encode)));
    assert_eq!(format!("{parallel_stats:?}{parallel_summaries:?}"), format!("{stats:?}{summaries:?}"));
    let (nagoya, berlin) = (summaries[0].labels.unwrap(), summaries[1].labels.unwrap());
    assert!(nagoya.std < 1.0 && nagoya.p95 < 1.5, "{nagoya:?}");
    assert!(berlin.p95 > 10.0 && berlin.p95 - berlin.p50 > 5.0 * (nagoya.p95 - nagoya.p50), "{berlin:?}");
    // Statistics come from the training scenario only.
    assert_eq!(stats.train_scenarios, vec!["matrtklib_static_nagoya".to_string()]);
    assert_eq!(stats.train_tokens as u64, summaries[0].counts.included);
    assert!((stats.mp[0].mean - 45.0).abs() < 6.0 && stats.cn0_template[8] > stats.cn0_template[0]);
    let file = std::env::temp_dir().join(format!("dlepvt-dataset-{}.dleds", std::process::id()));
    for (d, s) in datasets.iter().zip(&summaries) {
        assert_eq!(d.tokens.len() as u64, s.counts.tokens);
        assert_eq!(d.tokens.iter().filter(|t| t.token.exclusion.included()).count() as u64, s.counts.included);
        write_dataset(&file, d).unwrap();
        assert_eq!(encode(&read_dataset(&file).unwrap()), encode(d));
    }
    std::fs::remove_file(&file).unwrap();
}

#[test]
fn further_data_prepared_with_earlier_statistics_tokenizes_like_that_preparation() {
    let berlin = load_scenario(&shipped_manifest("smartloc_berlin_excerpt")).unwrap();
    let scenarios = std::slice::from_ref(&berlin);
    let split = Split { train: vec!["smartloc_berlin_excerpt".into()], ..Split::default() };
    let (opts, clock) = (InitialFixOptions::default(), ClockGraphConfig::default());
    let (datasets, stats, _) = prepare(scenarios, &split, &opts, &clock, 1, &|_| {});
    let (again, summaries) = prepare_with_stats(scenarios, &stats, &opts, &clock, 1, &|_| {});
    assert_eq!(summaries.len(), 1);
    assert_eq!(encode(&again[0]), encode(&datasets[0]), "the same template gives the same tokens");
    // The UD C/N0 indicator follows the template: another template, other tokens.
    let mut other = stats.clone();
    other.cn0_template.iter_mut().for_each(|c| *c += 6.0);
    let (shifted, _) = prepare_with_stats(scenarios, &other, &opts, &clock, 1, &|_| {});
    assert_eq!(shifted[0].tokens.len(), datasets[0].tokens.len());
    assert_ne!(encode(&shifted[0]), encode(&datasets[0]));
}
