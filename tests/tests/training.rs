//! The transformer and its training routes on tiny configurations and the shipped real data.

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::prelude::{Device, Tensor};
use host_gnss::initial_fix_run::InitialFixOptions;
use host_gnss::labels::ClockGraphConfig;
use host_gnss::prepare::prepare;
use host_gnss::rng::Rng;
use host_gnss::scenario::load_scenario;
use host_gnss::split::{Split, SplitName};
use host_trainer::batch::{Batch, Sequence, SequenceSet};
use host_trainer::config::{ModelConfig, StageConfig, TrainConfig};
use host_trainer::network::{parameter_values, DleModel};
use host_trainer::train::{batch_loss, step_gradients, train, validate, Route, RunFiles, TrainData, TrainProgress};
use shared_model::learned::window::MeanStd;
use std::path::PathBuf;
use system_tests::{repo_root, shipped_manifest};

fn tiny() -> TrainConfig {
    let stage = StageConfig { base_lr: 3e-3, weight_decay: 0.01, warmup_fraction: 0.1, epochs: 2, batch_size: 8 };
    TrainConfig {
        model: ModelConfig { d_model: 16, heads: 2, d_ff: 32, encoder_blocks: 1, decoder_blocks: 1, head_hidden: 16, ..ModelConfig::default() },
        pretraining: stage,
        finetuning: stage,
        supervised: stage,
        samples_per_epoch: Some(16),
        seed: 7,
        ..TrainConfig::paper()
    }
}

/// Sequences of the shipped Nagoya pair (training split) and their correction statistics.
fn data(limit: usize) -> (TrainData, MeanStd) {
    let scenario = load_scenario(&shipped_manifest("matrtklib_static_nagoya")).unwrap();
    let split = Split { train: vec!["matrtklib_static_nagoya".into()], ..Split::default() };
    let (datasets, stats, _) = prepare(&[scenario], &split, &InitialFixOptions::default(), &ClockGraphConfig::default(), 1, &|_| {});
    let correction: MeanStd = stats.correction.into();
    let mut train_set = SequenceSet::build(&datasets, &split, SplitName::Train, &stats.feature_stats(), &correction, true);
    train_set.sequences.truncate(limit);
    let validation = SequenceSet { sequences: train_set.sequences[..limit.min(4)].to_vec(), ..SequenceSet::default() };
    (TrainData { train: train_set, validation }, correction)
}

fn run_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dlepvt-train-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Training device. The backend's random generator (initialisation) is process-wide, so
/// training tests hold this lock to run one at a time.
fn device() -> (Device, std::sync::MutexGuard<'static, ()>) {
    static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let guard = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    (Device::flex().autodiff(), guard)
}

#[test]
fn parameter_counts_of_the_configurations() {
    let d = Device::flex();
    let n = DleModel::supervised(&TrainConfig::paper().model, &d).num_params();
    eprintln!("default model: {n} parameters");
    assert!((80_000..=120_000).contains(&n), "{n}");
    let big: TrainConfig = toml::from_str(&std::fs::read_to_string(repo_root().join("config/train-500k.toml")).unwrap()).unwrap();
    let n = DleModel::supervised(&big.model, &d).num_params();
    assert!((450_000..=550_000).contains(&n), "{n}");
}

/// `config/train-500k-cpu.toml` is `config/train-500k.toml`'s model on `config/train-cpu.toml`'s
/// schedule, so that the two Table 6 experiments differ in the model alone.
#[test]
fn the_scaled_500k_configuration_is_the_500k_model_on_the_scaled_schedule() {
    let read = |name: &str| -> TrainConfig { toml::from_str(&std::fs::read_to_string(repo_root().join(name)).unwrap()).unwrap() };
    let (big, scaled, scaled_big) = (read("config/train-500k.toml"), read("config/train-cpu.toml"), read("config/train-500k-cpu.toml"));
    assert_eq!(scaled_big.model, big.model);
    assert_eq!(TrainConfig { model: scaled.model, ..scaled_big }, scaled);
}

#[test]
fn the_model_overfits_a_small_batch() {
    let (dev, _serial) = device();
    let (data, correction) = data(8);
    let mut cfg = tiny();
    cfg.supervised = StageConfig { base_lr: 5e-3, weight_decay: 0.0, warmup_fraction: 0.05, epochs: 80, batch_size: 8 };
    cfg.samples_per_epoch = Some(8);
    cfg.model.encoder_dropout = 0.0;
    cfg.model.decoder_dropout_finetune = 0.0;
    let out = train(Route::Sprvo, &cfg, &data, &correction, &run_dir("overfit"), false, None, None, &dev, &mut |_| {}).unwrap();
    let (first, last) = (out.history[0].train_loss, out.history.last().unwrap().train_loss);
    assert!(last < first - 1.0, "loss {first} → {last}");
}

/// The gradients in `grads` of `model`'s float parameters, flattened in visiting order (NaN
/// for a parameter without one, such as the MASK embedding outside SSL).
fn gradient_values(model: &DleModel, grads: &GradientsParams) -> Vec<f32> {
    struct Collect<'a>(&'a GradientsParams, Vec<f32>);
    impl ModuleVisitor for Collect<'_> {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            match self.0.get::<D>(param.id) {
                Some(grad) => self.1.extend(grad.into_data().try_to_vec::<f32>().unwrap_or_default()),
                None => self.1.push(f32::NAN),
            }
        }
    }
    let mut c = Collect(grads, Vec::new());
    model.visit(&mut c);
    c.1
}

/// Both gradients agree within 1e-5 of the largest (and the same parameters have one).
fn assert_same_gradients(what: &str, reference: &[f32], got: &[f32]) {
    assert_eq!(reference.len(), got.len());
    assert!(reference.iter().zip(got).all(|(a, b)| a.is_nan() == b.is_nan()), "{what}: the same parameters have gradients");
    assert!(reference.iter().filter(|g| !g.is_nan()).count() > reference.len() / 2, "{what}");
    let scale = reference.iter().filter(|g| !g.is_nan()).fold(0.0f32, |m, g| m.max(g.abs()));
    assert!(scale > 0.0, "{what}");
    let worst = reference.iter().zip(got).filter(|(a, _)| !a.is_nan()).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
    assert!(worst < 1e-5 * scale, "{what}: largest gradient difference {worst} (largest gradient {scale})");
}

#[test]
fn data_parallel_steps_give_the_whole_batch_gradients() {
    let (dev, _serial) = device();
    let (data, _) = data(16);
    let mut cfg = tiny();
    cfg.model.encoder_dropout = 0.0;
    cfg.model.decoder_dropout_finetune = 0.0;
    let picks: Vec<&Sequence> = data.train.sequences.iter().collect();
    let batch = Batch::new(&picks, &dev);
    let az_el: Vec<_> = picks.iter().map(|s| &s.az_el).collect();
    for route in [Route::Sprvo, Route::Ssl] {
        let model = match route {
            Route::Ssl => DleModel::self_supervised(&cfg.model, &dev),
            _ => DleModel::supervised(&cfg.model, &dev),
        };
        // The reference: the batch in one graph (the same masks: the same generator state).
        let loss = batch_loss(route, &cfg, &model, &batch, &az_el, &mut Rng::new(1));
        let reference_loss = f64::from(loss.clone().into_data().try_to_vec::<f32>().unwrap()[0]);
        let reference = gradient_values(&model, &GradientsParams::from_grads(loss.backward(), &model));
        for workers in [1, 2, 3] {
            cfg.workers = workers;
            let (loss, grads) = step_gradients(route, &cfg, &model, &picks, &mut Rng::new(1), 5, &dev).unwrap();
            let what = format!("{route:?}, {workers} workers");
            assert!((loss - reference_loss).abs() < 1e-5 * reference_loss.abs().max(1.0), "{what}: loss {loss} vs {reference_loss}");
            assert_same_gradients(&what, &reference, &gradient_values(&model, &grads));
        }
    }
}

#[test]
fn resume_after_an_interruption_gives_the_same_weights() {
    let (dev, _serial) = device();
    let (data, correction) = data(32);
    let cfg = tiny();
    let (a, b) = (run_dir("resume-a"), run_dir("resume-b"));
    train(Route::Sprvo, &cfg, &data, &correction, &a, false, None, None, &dev, &mut |_| {}).unwrap();
    let mut reported = Vec::new();
    let mut report = |p: TrainProgress| {
        if let TrainProgress::Epoch(m) = p {
            reported.push(m);
        }
    };
    let partial = train(Route::Sprvo, &cfg, &data, &correction, &b, false, None, Some(1), &dev, &mut report).unwrap();
    assert_eq!(partial.history.len(), 1);
    assert!(!RunFiles::new(&b).model().exists(), "an interrupted run writes no final model");
    // A checkpoint damaged on disk is refused, naming the file; restored, it resumes.
    let checkpoint = b.join("checkpoint/model.bpk");
    let intact = std::fs::read(&checkpoint).unwrap();
    let mut damaged = intact.clone();
    damaged[intact.len() / 2] ^= 0x04;
    std::fs::write(&checkpoint, &damaged).unwrap();
    let refused = train(Route::Sprvo, &cfg, &data, &correction, &b, true, None, None, &dev, &mut |_| {}).unwrap_err().to_string();
    assert!(refused.contains("checkpoint/model.bpk") && refused.contains("damaged"), "{refused}");
    std::fs::write(&checkpoint, &intact).unwrap();
    let resumed = train(Route::Sprvo, &cfg, &data, &correction, &b, true, None, None, &dev, &mut report).unwrap();
    assert!(
        host_trainer::checksum::verify_checksum(&RunFiles::new(&b).model()).is_ok() && host_trainer::checksum::sidecar(&RunFiles::new(&b).model()).exists()
    );
    assert_eq!(resumed.history.len(), 2);
    assert_eq!(reported, resumed.history, "each epoch is reported once, as it ends, also across the resume");
    let load = |dir: &PathBuf| parameter_values(&DleModel::supervised(&cfg.model, &Device::flex()).load_file(RunFiles::new(dir).model()));
    let (wa, wb) = (load(&a), load(&b));
    let differing = wa.iter().zip(&wb).filter(|(x, y)| x != y).count();
    assert_eq!(differing, 0, "{differing} of {} weights differ", wa.len());
}

#[test]
fn finetuning_keeps_the_ssl_encoder_bit_identical() {
    let (dev, _serial) = device();
    let (data, correction) = data(16);
    let cfg = tiny();
    let ssl_dir = run_dir("ssl");
    let ssl = train(Route::Ssl, &cfg, &data, &correction, &ssl_dir, false, None, None, &dev, &mut |_| {}).unwrap();
    assert!(ssl.history.iter().all(|h| h.train_loss.is_finite()));
    let fnt_dir = run_dir("fnt");
    let ssl_model = RunFiles::new(&ssl_dir).model();
    train(Route::Fnt, &cfg, &data, &correction, &fnt_dir, false, Some(&ssl_model), None, &dev, &mut |_| {}).unwrap();
    let d = Device::flex();
    let pre = DleModel::self_supervised(&cfg.model, &d).load_file(&ssl_model);
    let post = DleModel::supervised(&cfg.model, &d).load_file(RunFiles::new(&fnt_dir).model());
    let (before, after) = (parameter_values(&pre.encoder), parameter_values(&post.encoder));
    assert!(!before.is_empty());
    assert_eq!(before, after, "the frozen encoder changed during finetuning");
    // The decoder did learn: it is not the SSL decoder (different head) and not all-zero.
    assert!(parameter_values(&post.decoder).iter().any(|v| *v != 0.0));
}

#[test]
fn validation_spreads_its_batches_over_workers_without_changing_the_metrics() {
    let (dev, _serial) = device();
    let (data, correction) = data(usize::MAX);
    let set = &data.train;
    // Two validation batches of 256: with three workers, one has none.
    assert!(set.sequences.len() > 256, "{}", set.sequences.len());
    let cfg = |workers: usize| TrainConfig { workers, ..tiny() };
    let supervised = DleModel::supervised(&tiny().model, &dev);
    let one = validate(Route::Sprvo, &cfg(1), &supervised, set, &correction, &dev).unwrap();
    let (mae, coverage, loss) = (one.mae_m.unwrap(), one.sigma_coverage.unwrap(), one.loss.unwrap());
    // The MAE of every labelled position, from one forward pass over the whole set.
    let refs: Vec<&Sequence> = set.sequences.iter().collect();
    let out = supervised.valid().forward(&Batch::new(&refs, &dev).inputs, None).output.into_data().try_to_vec::<f32>().unwrap();
    let (mut sum, mut n) = (0.0, 0usize);
    for (s, seq) in set.sequences.iter().enumerate() {
        for i in (0..shared_model::learned::window::WINDOW).filter(|&i| seq.labelled[i]) {
            sum += f64::from((seq.target[i] - out[(s * shared_model::learned::window::WINDOW + i) * 2]).abs() * correction.std);
            n += 1;
        }
    }
    assert!((mae - sum / n as f64).abs() < 1e-4 * (sum / n as f64), "{mae} against {}", sum / n as f64);
    assert!(coverage > 0.0 && coverage < 1.0 && loss.is_finite());
    let ssl = DleModel::self_supervised(&tiny().model, &dev);
    let ssl_one = validate(Route::Ssl, &cfg(1), &ssl, set, &correction, &dev).unwrap();
    for workers in [2, 3] {
        let v = validate(Route::Sprvo, &cfg(workers), &supervised, set, &correction, &dev).unwrap();
        assert!((v.loss.unwrap() - loss).abs() < 1e-9 && (v.mae_m.unwrap() - mae).abs() < 1e-9 && v.sigma_coverage == one.sigma_coverage, "{workers} workers");
        let s = validate(Route::Ssl, &cfg(workers), &ssl, set, &correction, &dev).unwrap();
        assert!((s.loss.unwrap() - ssl_one.loss.unwrap()).abs() < 1e-9 && s.mae_m.is_none(), "{workers} workers, SSL");
    }
}

/// Every experiment split (`config/experiments/`) reads, and each fold keeps its held-out real site —
/// its sets and their simulated twins — out of training and validation (the folds of the
/// leave-one-site-out study, and the test split with the new training data).
#[test]
fn every_experiment_split_keeps_its_held_out_sites_out_of_training() {
    use host_gnss::split::read_split;
    let berlin = (["smartloc_berlin_potsdamer_platz", "smartloc_berlin_excerpt"].as_slice(), "simsite_berlin_deep_1_ud");
    let tst = (["urbannav_hk_tst_static_20200603"].as_slice(), "simsite_hk2020_deep_11_ud");
    let folds = [
        ("loso-berlin.toml", vec![berlin]),
        ("loso-twins-berlin.toml", vec![berlin]),
        ("loso-tst.toml", vec![tst]),
        ("loso-twins-tst.toml", vec![tst]),
        ("split-twins.toml", vec![berlin, tst]),
    ];
    let dir = repo_root().join("config/experiments");
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        read_split(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    }
    for (file, held_out) in &folds {
        let split = read_split(&dir.join(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
        for (sets, twin) in held_out {
            for set in *sets {
                assert!(split.contains(set, SplitName::Test), "{file}: {set} is tested");
                assert!(!split.contains(set, SplitName::Train) && !split.contains(set, SplitName::Validation), "{file}: {set} trains");
            }
            assert_eq!(split.of(twin, 0.0), None, "{file}: the held-out site's twin {twin} is used");
        }
        // UCR keeps its time blocks: its test block is never trained on.
        assert_eq!(split.of("ucr_riverside_dgnss_20200712", 3500.0), Some(SplitName::Test), "{file}");
    }
}
