//! The weights blob and the `shared-model` forward passes against the trainer's burn model,
//! on real windows of the shipped data.

use burn::prelude::Device;
use host_gnss::initial_fix_run::InitialFixOptions;
use host_gnss::labels::ClockGraphConfig;
use host_gnss::prepare::{prepare, Stats};
use host_gnss::scenario::load_scenario;
use host_gnss::split::{Split, SplitName};
use host_trainer::batch::{Batch, Sequence, SequenceSet};
use host_trainer::config::ModelConfig;
use host_trainer::export::export_blob;
use host_trainer::network::DleModel;
use shared_model::learned::inference::blob::{Blob, BlobError, BLOB_BYTES, VERSION};
use shared_model::learned::inference::integer::{self, IntScratch};
use shared_model::learned::inference::reference::{self, Scratch};
use shared_model::learned::inference::{HeadOutputs, D_FF, D_MODEL, HEAD_HIDDEN, OUTPUTS};
use shared_model::learned::window::{MeanStd, WINDOW};
use system_tests::shipped_manifest;

/// Windows of the shipped Berlin excerpt (urban, real multipath) and its statistics.
fn windows() -> (Vec<Sequence>, Stats) {
    let name = "smartloc_berlin_excerpt";
    let scenario = load_scenario(&shipped_manifest(name)).unwrap();
    let split = Split { train: vec![name.into()], ..Split::default() };
    let (datasets, stats, _) = prepare(&[scenario], &split, &InitialFixOptions::default(), &ClockGraphConfig::default(), 1, &|_| {});
    let correction: MeanStd = stats.correction.into();
    let set = SequenceSet::build(&datasets, &split, SplitName::Train, &stats.feature_stats(), &correction, false);
    assert!(set.sequences.len() > 100, "{} windows", set.sequences.len());
    (set.sequences, stats)
}

/// A model of this build's dimensions: the firmware's, or with `shared-model/wide-network`
/// the 500k variant.
fn model() -> DleModel {
    let device = Device::flex();
    device.seed(11);
    let config = ModelConfig { d_model: D_MODEL, d_ff: D_FF, head_hidden: HEAD_HIDDEN, ..ModelConfig::default() };
    DleModel::supervised(&config, &device)
}

fn burn_outputs(model: &DleModel, seqs: &[Sequence]) -> Vec<f32> {
    let refs: Vec<&Sequence> = seqs.iter().collect();
    let batch = Batch::new(&refs, &Device::flex());
    model.forward(&batch.inputs, None).output.into_data().try_to_vec::<f32>().unwrap()
}

/// The host's SIMD kernels (what `dlepvt eval`, `audit` and `solve` run at integer precision)
/// give the reference kernels' head outputs bit for bit on every real window of the Berlin
/// excerpt, with a blob of this build's dimensions exported from a fresh model and (in the
/// firmware's dimensions) with the firmware's trained blob.
#[test]
fn the_host_kernels_give_the_reference_kernels_outputs_on_real_windows() {
    use host_gnss::host_kernels::HostKernels;
    let (seqs, stats) = windows();
    let calibration: Vec<_> = seqs.iter().step_by(3).map(|s| &s.tensors).collect();
    let exported = export_blob(&model(), &stats, &calibration).unwrap();
    let firmware = system_tests::firmware_blob();
    let blobs: Vec<Blob<'_>> = [&exported, &firmware].into_iter().filter_map(|b| Blob::parse(b).ok()).collect();
    assert!(!blobs.is_empty());
    let (mut scratch, mut host_scratch) = (Box::new(IntScratch::new()), Box::new(IntScratch::new()));
    let (mut reference_out, mut host_out): (Box<HeadOutputs>, Box<HeadOutputs>) = (Box::new([[0.0; OUTPUTS]; WINDOW]), Box::new([[1.0; OUTPUTS]; WINDOW]));
    let bits = |o: &HeadOutputs| o.iter().flatten().map(|v| v.to_bits()).collect::<Vec<_>>();
    let mut compared = 0;
    for blob in &blobs {
        for seq in &seqs {
            integer::forward(blob, &seq.tensors, &mut scratch, &mut reference_out).unwrap();
            integer::forward_from_with::<HostKernels>(blob, &seq.tensors, 0, &mut host_scratch, &mut host_out).unwrap();
            assert_eq!(bits(&reference_out), bits(&host_out));
            compared += seq.tensors.len;
        }
    }
    assert!(compared > 10_000 * blobs.len(), "{compared} tokens");
}

#[test]
fn f32_and_integer_passes_follow_the_burn_model_on_real_windows() {
    let (seqs, stats) = windows();
    let model = model();
    let calibration: Vec<_> = seqs.iter().step_by(3).map(|s| &s.tensors).collect();
    let bytes = export_blob(&model, &stats, &calibration).unwrap();
    assert_eq!(bytes.len(), BLOB_BYTES);
    let blob = Blob::parse(&bytes).unwrap();
    assert_eq!(blob.correction(), stats.correction.into());
    assert_eq!(blob.feature_stats(), stats.feature_stats());
    let probe: Vec<Sequence> = seqs.iter().skip(1).step_by(7).cloned().collect();
    let expected = burn_outputs(&model, &probe);
    let (mut scratch, mut int_scratch) = (Box::new(Scratch::new()), Box::new(IntScratch::new()));
    let (mut out, mut int_out): (Box<HeadOutputs>, Box<HeadOutputs>) = (Box::new([[0.0; OUTPUTS]; WINDOW]), Box::new([[0.0; OUTPUTS]; WINDOW]));
    let (mut worst, mut compared) = (0.0f32, 0usize);
    let (mut int_err, mut spread) = (0.0f64, 0.0f64);
    for (s, seq) in probe.iter().enumerate() {
        reference::forward(&blob, &seq.tensors, &mut scratch, &mut out).unwrap();
        integer::forward(&blob, &seq.tensors, &mut int_scratch, &mut int_out).unwrap();
        for i in 0..seq.tensors.len {
            for k in 0..OUTPUTS {
                let (ours, theirs) = (out[i][k], expected[(s * WINDOW + i) * OUTPUTS + k]);
                worst = worst.max((ours - theirs).abs() / theirs.abs().max(1.0));
                int_err += f64::from((int_out[i][k] - ours).abs());
                spread += f64::from(ours.abs());
                compared += 1;
            }
        }
        for i in seq.tensors.len..WINDOW {
            assert_eq!(out[i], [0.0; OUTPUTS]);
        }
    }
    eprintln!(
        "{compared} outputs: worst relative f32 difference {worst:e}; integer mean |error| {:.4} vs mean |output| {:.4}",
        int_err / compared as f64,
        spread / compared as f64
    );
    assert!(compared > 1000);
    assert!(worst <= 1e-5, "f32 pass differs from burn by {worst:e} (relative)");
    assert!(int_err < 0.1 * spread, "integer pass error {int_err} vs output magnitude {spread}");
}

#[test]
fn every_damaged_or_foreign_blob_is_refused() {
    let (seqs, stats) = windows();
    let calibration: Vec<_> = seqs.iter().take(20).map(|s| &s.tensors).collect();
    let good = export_blob(&model(), &stats, &calibration).unwrap();
    assert!(Blob::parse(&good).is_ok());
    let with = |edit: &dyn Fn(&mut Vec<u8>)| {
        let mut b = good.clone();
        edit(&mut b);
        Blob::parse(&b).err()
    };
    let reseal = |b: &mut Vec<u8>| {
        let n = b.len() - 4;
        let crc = shared_model::wire::crc32::crc32(&b[..n]);
        b[n..].copy_from_slice(&crc.to_le_bytes());
    };
    assert_eq!(with(&|b| b.truncate(10)), Some(BlobError::Truncated { found: 10 }));
    assert_eq!(with(&|b| b[0] = b'X'), Some(BlobError::BadMagic));
    assert_eq!(with(&|b| b[8] = VERSION as u8 + 1), Some(BlobError::Version { found: VERSION + 1 }));
    assert!(matches!(with(&|b| b[16] += 1), Some(BlobError::Dimensions { found }) if found[0] as usize == D_MODEL + 1));
    assert_eq!(with(&|b| b.truncate(BLOB_BYTES - 1)), Some(BlobError::Length { expected: BLOB_BYTES, found: BLOB_BYTES - 1 }));
    assert_eq!(with(&|b| b[12] ^= 1), Some(BlobError::Length { expected: BLOB_BYTES, found: BLOB_BYTES ^ 1 }));
    assert!(matches!(with(&|b| b[5000] ^= 0x10), Some(BlobError::Checksum { .. })));
    // A negative input scale in the first integer record, correctly sealed.
    let int8_start = BLOB_BYTES - 4 - shared_model::learned::inference::blob::INT8_BYTES;
    assert_eq!(
        with(&|b| {
            b[int8_start..int8_start + 4].copy_from_slice(&(-1.0f32).to_le_bytes());
            reseal(b)
        }),
        Some(BlobError::Quantization { record: 0 })
    );
    // A NaN standardization statistic and an infinite f32 parameter, correctly sealed.
    let first_f32 = 44 + 4 * shared_model::learned::inference::blob::STATS_FLOATS;
    assert_eq!(
        with(&|b| {
            b[44..48].copy_from_slice(&f32::NAN.to_le_bytes());
            reseal(b)
        }),
        Some(BlobError::NonFinite { index: 0 })
    );
    assert_eq!(
        with(&|b| {
            b[first_f32 + 8..first_f32 + 12].copy_from_slice(&f32::INFINITY.to_le_bytes());
            reseal(b)
        }),
        Some(BlobError::NonFinite { index: shared_model::learned::inference::blob::STATS_FLOATS + 2 })
    );
    // Every error explains itself.
    for e in [BlobError::BadMagic, BlobError::Version { found: 2 }, BlobError::Checksum { stored: 1, computed: 2 }] {
        assert!(e.to_string().contains("blob"));
    }
}

#[test]
fn the_newest_rows_alone_are_computed_bit_for_bit() {
    let (seqs, stats) = windows();
    let calibration: Vec<_> = seqs.iter().step_by(5).map(|s| &s.tensors).collect();
    let bytes = export_blob(&model(), &stats, &calibration).unwrap();
    let blob = Blob::parse(&bytes).unwrap();
    let (mut f, mut i) = (Box::new(Scratch::new()), Box::new(IntScratch::new()));
    let mut all: Box<HeadOutputs> = Box::new([[0.0; OUTPUTS]; WINDOW]);
    let mut part: Box<HeadOutputs> = Box::new([[0.0; OUTPUTS]; WINDOW]);
    let mut compared = 0;
    for seq in seqs.iter().step_by(11).filter(|s| s.tensors.len > 20) {
        let first = seq.tensors.len - 9;
        reference::forward(&blob, &seq.tensors, &mut f, &mut all).unwrap();
        reference::forward_from(&blob, &seq.tensors, first, &mut f, &mut part).unwrap();
        assert_eq!(all[first..], part[first..]);
        assert!(part[..first].iter().all(|o| *o == [0.0; OUTPUTS]));
        integer::forward(&blob, &seq.tensors, &mut i, &mut all).unwrap();
        integer::forward_from(&blob, &seq.tensors, first, &mut i, &mut part).unwrap();
        assert_eq!(all[first..], part[first..]);
        compared += 1;
    }
    assert!(compared > 5);
}

/// The integer pass tells its probe every layer once, in compute order, and computes the same
/// outputs as without it (the firmware's per-layer profile).
#[test]
fn the_layer_probe_sees_every_layer_in_order() {
    struct Record(Vec<usize>);
    impl integer::LayerProbe for Record {
        fn layer_done(&mut self, layer: usize) {
            self.0.push(layer);
        }
    }
    let (seqs, stats) = windows();
    let calibration: Vec<_> = seqs.iter().step_by(5).map(|s| &s.tensors).collect();
    let bytes = export_blob(&model(), &stats, &calibration).unwrap();
    let blob = Blob::parse(&bytes).unwrap();
    let mut scratch = Box::new(IntScratch::new());
    let (mut plain, mut probed): (Box<HeadOutputs>, Box<HeadOutputs>) = (Box::new([[0.0; OUTPUTS]; WINDOW]), Box::new([[0.0; OUTPUTS]; WINDOW]));
    let seq = seqs.iter().find(|s| s.tensors.len > 20).unwrap();
    let first = seq.tensors.len - 9;
    integer::forward_from(&blob, &seq.tensors, first, &mut scratch, &mut plain).unwrap();
    let mut record = Record(Vec::new());
    integer::forward_probed::<shared_model::learned::inference::kernels::ReferenceKernels, _>(
        &blob,
        &seq.tensors,
        first,
        &mut scratch,
        &mut probed,
        &mut record,
    )
    .unwrap();
    assert_eq!(record.0, (0..integer::LAYERS).collect::<Vec<_>>());
    assert_eq!(plain, probed);
}
