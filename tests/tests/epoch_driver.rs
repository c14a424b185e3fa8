//! One epoch driver: the same real drive through `prepare`, the host's DLE run and the
//! co-processor's stream engine gives the same epochs, fixes and tokens. The drive gets the
//! hard cases of real recordings injected: a gap, epochs without a fix and a receiver clock
//! jump; the DLE run is cut into adjacent split blocks so that epochs it does not evaluate
//! are driven too.

use host_gnss::dataset::Dataset;
use host_gnss::dle_run::{run_dle, DleEpoch};
use host_gnss::initial_fix_run::InitialFixOptions;
use host_gnss::labels::ClockGraphConfig;
use host_gnss::prepare::{prepare_with_stats, Moments, Stats, STATS_VERSION};
use host_gnss::replay::replay;
use host_gnss::scenario::{load_scenario, Scenario};
use host_gnss::split::{Block, Split, SplitName};
use shared_model::engine::{Engine, EngineConfig, F32Network, IntegerNetwork, Network, Workspace};
use shared_model::gnss::clock_jump::MILLISECOND_RANGE;
use shared_model::learned::inference::blob::{Blob, BlobError};
use shared_model::learned::inference::integer::LayerProbe;
use shared_model::learned::inference::{HeadOutputs, OUTPUTS};
use shared_model::learned::tokens::Token;
use shared_model::learned::window::{WindowTensors, WINDOW};
use shared_model::wire::rtcm::MsmKind;
use shared_model::wire::ubx::Frame;
use system_tests::{as_the_wire_carries_it, firmware_blob, host_stream_run, pool_manifest, result_frames, shared_manifest, shipped_manifest};

/// The Berlin excerpt (dense urban, 5 Hz, UD) with epochs 40-44 removed (a 1.2 s gap),
/// epochs 60-61 cut to two observations (no fix) and a 1 ms receiver clock jump from epoch 90
/// on (every code +c·1 ms, the tag +1 ms, as u-blox receivers jump).
fn hard_drive() -> Scenario {
    let mut s = load_scenario(&shipped_manifest("smartloc_berlin_excerpt")).unwrap();
    let epochs = &mut s.rover.epochs;
    for e in epochs.iter_mut().skip(90) {
        e.time = e.time.add_seconds(1e-3);
        for o in e.observations.iter_mut() {
            o.code += MILLISECOND_RANGE;
        }
    }
    for e in &mut epochs[60..62] {
        e.observations.truncate(2);
    }
    epochs.drain(40..45);
    s
}

/// Statistics that carry only `blob`'s C/N0 template (all `prepare_with_stats` uses).
fn stats_with_template_of(blob: &Blob<'_>) -> Stats {
    let unit = Moments { mean: 0.0, std: 1.0 };
    Stats {
        version: STATS_VERSION,
        train_scenarios: Vec::new(),
        train_tokens: 0,
        time: unit,
        velocity: [unit; 3],
        mp: [unit; 5],
        correction: unit,
        cn0_template: blob.cn0_template().cn0,
    }
}

/// A token's every field, NaN included, as comparable text.
fn key(t: &Token) -> String {
    format!("{t:?}")
}

/// Tokens of each epoch of a prepared dataset.
fn prepared_tokens(d: &Dataset) -> Vec<Vec<String>> {
    let mut per_epoch = vec![Vec::new(); d.epochs as usize];
    for r in &d.tokens {
        per_epoch[r.epoch as usize].push(key(&r.token));
    }
    per_epoch
}

/// Adjacent blocks over the whole drive: 0-8 s train, 8-16 s test, then validation.
fn three_blocks(name: &str) -> Split {
    let block = |split, from_s, to_s| Block { scenario: name.into(), split, from_s, to_s };
    Split { blocks: vec![block(SplitName::Train, 0.0, 8.0), block(SplitName::Test, 8.0, 16.0), block(SplitName::Validation, 16.0, 1e9)], ..Split::default() }
}

#[test]
fn prepare_and_the_dle_run_give_the_same_fixes_and_tokens_through_gaps_failures_and_clock_jumps() {
    let s = hard_drive();
    let bytes = firmware_blob();
    let blob = Blob::parse(&bytes).unwrap();
    let opts = InitialFixOptions::default();
    let (datasets, _) = prepare_with_stats(std::slice::from_ref(&s), &stats_with_template_of(&blob), &opts, &ClockGraphConfig::default(), 1, &|_| {});
    let prepared = prepared_tokens(&datasets[0]);
    let split = three_blocks(&s.manifest.name);
    let mut work = Box::new(Workspace::new(F32Network::new()));
    let mut evaluated: Vec<DleEpoch> = Vec::new();
    for which in [SplitName::Train, SplitName::Test, SplitName::Validation] {
        let engine = Engine::new(blob, &mut work, EngineConfig::default());
        evaluated.extend(run_dle(&s, &split, which, engine, &opts, &mut || {}).epochs);
    }
    evaluated.sort_by(|a, b| a.tag.diff(b.tag).total_cmp(&0.0));
    assert_eq!(evaluated.len(), s.rover.epochs.len(), "every epoch evaluated once");
    assert_eq!(prepared.len(), evaluated.len());
    let mut compared = 0;
    for (k, (p, e)) in prepared.iter().zip(&evaluated).enumerate() {
        let dle: Vec<String> = e.tokens.iter().map(|t| key(&t.token)).collect();
        assert_eq!(p, &dle, "epoch {k} at {:?}", e.tag);
        compared += dle.len();
    }
    // The injected failures give no tokens; the epoch after them has no range-rate
    // consistency (the tokenizer forgot), the one after the gap has it (1.2 s ≤ 2 s).
    assert!(prepared[55].is_empty() && prepared[56].is_empty(), "epochs without a fix");
    let consistency_missing = |k: usize| evaluated[k].tokens.iter().all(|t| t.token.mp[2].is_nan());
    assert!(consistency_missing(57), "after the failures");
    assert!(!consistency_missing(40), "across the 1.2 s gap");
    // The clock jump is repaired: the fixes on either side of it are metres apart, not 300 km.
    let jump = evaluated[85].fixes.dle.unwrap().pos - evaluated[84].fixes.dle.unwrap().pos;
    assert!(jump.norm() < 1000.0, "{jump:?}");
    assert!(compared > 1000, "{compared} tokens compared");
}

/// Per token of a result frame: constellation, PRN, network flag.
fn frame_tokens(frame: &[u8]) -> Vec<[u8; 3]> {
    let p = Frame::of(frame).payload;
    p[84..].chunks(12).map(|t| [t[0], t[1], t[2]]).collect()
}

#[test]
fn the_stream_engine_gives_the_host_runs_epochs_fixes_and_tokens() {
    let s = as_the_wire_carries_it(hard_drive());
    let streams = replay(&s, true, MsmKind::MSM7).unwrap();
    let (out, summary) = host_stream_run(&streams.rover, &streams.base);
    let frames = result_frames(&out);
    let bytes = firmware_blob();
    let blob = Blob::parse(&bytes).unwrap();
    let mut work = Box::new(Workspace::new(IntegerNetwork::new()));
    let split = Split { test: vec![s.manifest.name.clone()], ..Split::default() };
    let host = run_dle(&s, &split, SplitName::Test, Engine::new(blob, &mut work, EngineConfig::device()), &InitialFixOptions::default(), &mut || {});
    assert_eq!(summary.epochs as usize, host.epochs.len());
    assert_eq!(frames.len(), host.epochs.len());
    let mut largest = 0.0f64;
    for (k, (f, h)) in frames.iter().zip(&host.epochs).enumerate() {
        let p = Frame::of(f).payload;
        let tow = f64::from_le_bytes(p[2..10].try_into().unwrap());
        assert_eq!(tow, h.tag.tow(), "epoch {k}: the repaired time tag");
        let dle = (p[10] & 4 != 0).then(|| [0, 1, 2].map(|i| f64::from_le_bytes(p[60 + 8 * i..68 + 8 * i].try_into().unwrap())));
        assert_eq!(dle.is_some(), h.fixes.dle.is_some(), "epoch {k}: DLE fix");
        let host_tokens: Vec<[u8; 3]> = h.tokens.iter().map(|t| [t.token.sat.constellation as u8, t.token.sat.prn, u8::from(t.prediction.is_some())]).collect();
        assert_eq!(frame_tokens(f), host_tokens, "epoch {k}: satellites and network tokens");
        if let (Some(d), Some(hd)) = (dle, h.fixes.dle.map(|s| s.pos)) {
            largest = largest.max(((d[0] - hd.x).powi(2) + (d[1] - hd.y).powi(2) + (d[2] - hd.z).powi(2)).sqrt());
        }
    }
    assert_eq!(largest, 0.0, "DLE fixes bit for bit");
}

/// A network that outputs zeros: the tokens do not depend on it, and the shared sets' hours
/// of epochs run in seconds.
struct ZeroNetwork;

impl Network for ZeroNetwork {
    fn forward(&mut self, _: &Blob<'_>, _: &WindowTensors, _: usize, out: &mut HeadOutputs, _: &mut dyn LayerProbe) -> Result<(), BlobError> {
        *out = [[0.0; OUTPUTS]; WINDOW];
        Ok(())
    }
}

#[test]
fn the_engine_tokenizes_every_shared_real_set_as_prepare_does() {
    let bytes = firmware_blob();
    let blob = Blob::parse(&bytes).unwrap();
    let opts = InitialFixOptions::default();
    let stats = stats_with_template_of(&blob);
    let shared =
        ["matrtklib_static", "matrtklib_static_2018", "smartloc_berlin_potsdamer_platz", "ucr_riverside_dgnss_20200712", "urbannav_hk_tst_static_20200603"]
            .map(shared_manifest);
    // The pool's Hong Kong sets (F9P drive with and without its base, the HKSC station).
    let klt1 = "klt1_hk_f9p_base_20210610";
    let pool = [klt1, "klt1_hk_f9p_base_20210610_ud", "hksc_base_20210610"].map(|name| pool_manifest(klt1, name));
    for manifest in shared.into_iter().chain(pool).flatten() {
        let s = load_scenario(&manifest).unwrap();
        let name = s.manifest.name.as_str();
        let (datasets, _) = prepare_with_stats(std::slice::from_ref(&s), &stats, &opts, &ClockGraphConfig::default(), 1, &|_| {});
        let prepared = prepared_tokens(&datasets[0]);
        let split = Split { test: vec![s.manifest.name.clone()], ..Split::default() };
        let mut work = Box::new(Workspace::new(ZeroNetwork));
        let run = run_dle(&s, &split, SplitName::Test, Engine::new(blob, &mut work, EngineConfig::default()), &opts, &mut || {});
        assert_eq!(prepared.len(), run.epochs.len(), "{name}");
        let mut tokens = 0;
        for (k, (p, e)) in prepared.iter().zip(&run.epochs).enumerate() {
            let engine: Vec<String> = e.tokens.iter().map(|t| key(&t.token)).collect();
            assert_eq!(p, &engine, "{name} epoch {k}");
            tokens += engine.len();
        }
        eprintln!("{name}: {} epochs, {tokens} tokens alike", run.epochs.len());
        assert!(tokens > 0, "{name}");
    }
}
