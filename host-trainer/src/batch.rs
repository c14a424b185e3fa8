//! Training sequences: windows cut from the prepared datasets at epoch boundaries, built with
//! the very `shared_model::learned::window::Window` the engine uses, and their batching into tensors.

use crate::network::Inputs;
use burn::prelude::*;
use burn::tensor::{Bool, Int, TensorData};
use host_gnss::dataset::Dataset;
use host_gnss::split::{Split, SplitName};
use shared_model::learned::tokens::{Token, MP_INDICATORS};
use shared_model::learned::window::{FeatureStats, MeanStd, Window, WindowTensors, WINDOW};

/// One sequence: the window's tensors, standardized labels, and the raw angles (SSL masking).
#[derive(Debug, Clone)]
pub struct Sequence {
    /// What the model takes.
    pub tensors: WindowTensors,
    /// Standardized label per position (0 where none).
    pub target: [f32; WINDOW],
    /// Whether the position has a label.
    pub labelled: [bool; WINDOW],
    /// Azimuth and elevation (deg) per position.
    pub az_el: [(f32, f32); WINDOW],
}

/// All sequences of a split: for every epoch of a scenario inside the split, the window of
/// the included tokens up to and including that epoch.
#[derive(Debug, Clone, Default)]
pub struct SequenceSet {
    /// The sequences.
    pub sequences: Vec<Sequence>,
    /// Labelled tokens in the newest epoch of each sequence, summed (what one pass teaches).
    pub tokens: usize,
    /// Tokens (labelled or not) in the newest epoch of each sequence, summed.
    pub newest_tokens: usize,
    /// Of those, BeiDou GEO and IGSO satellites (the sky of East Asia).
    pub newest_beidou_geo_igso: usize,
}

fn sequence(tokens: &[(Token, Option<f32>)], stats: &FeatureStats, correction: &MeanStd) -> Sequence {
    let mut window = Window::new();
    for (t, _) in tokens {
        window.push(*t);
    }
    let tensors = window.tensors(stats);
    let mut s = Sequence { tensors, target: [0.0; WINDOW], labelled: [false; WINDOW], az_el: [(0.0, 0.0); WINDOW] };
    let start = tokens.len().saturating_sub(WINDOW);
    for (i, (t, label)) in tokens[start..].iter().enumerate() {
        s.az_el[i] = (t.azimuth, t.elevation);
        if let Some(l) = label {
            s.target[i] = correction.standardize(*l);
            s.labelled[i] = true;
        }
    }
    s
}

impl SequenceSet {
    /// The sequences of `split` in `datasets`; `need_labels` keeps only sequences whose newest
    /// epoch has a label (supervised routes).
    pub fn build(datasets: &[Dataset], split: &Split, which: SplitName, stats: &FeatureStats, correction: &MeanStd, need_labels: bool) -> SequenceSet {
        let mut set = SequenceSet::default();
        for d in datasets {
            let mut included: Vec<(Token, Option<f32>)> = Vec::new();
            let mut k = 0;
            while k < d.tokens.len() {
                let epoch = d.tokens[k].epoch;
                let in_split = split.of(&d.scenario, d.tokens[k].token.time.diff(d.start)) == Some(which);
                let (mut newest_labelled, mut newest, mut newest_geo_igso) = (0, 0, 0);
                while k < d.tokens.len() && d.tokens[k].epoch == epoch {
                    let r = &d.tokens[k];
                    if in_split && r.token.exclusion.included() {
                        included.push((r.token, r.label));
                        newest_labelled += usize::from(r.label.is_some());
                        newest += 1;
                        newest_geo_igso += usize::from(r.token.sat.is_beidou_geo() || r.token.sat.is_beidou_igso());
                    }
                    k += 1;
                }
                if !in_split {
                    // Gaps and other splits end the history: no window spans two blocks.
                    included.clear();
                    continue;
                }
                if included.is_empty() || (need_labels && newest_labelled == 0) {
                    continue;
                }
                let start = included.len().saturating_sub(WINDOW);
                included.drain(..start);
                set.tokens += newest_labelled;
                set.newest_tokens += newest;
                set.newest_beidou_geo_igso += newest_geo_igso;
                set.sequences.push(sequence(&included, stats, correction));
            }
        }
        set
    }
}

/// A batch on a device.
#[derive(Debug, Clone)]
pub struct Batch {
    /// Model inputs.
    pub inputs: Inputs,
    /// Standardized targets `[b, WINDOW]`.
    pub target: Tensor<2>,
    /// 1 where a position has a label, else 0 `[b, WINDOW]`.
    pub labelled: Tensor<2>,
    /// Relative satellite index per position (host copy, for VICReg grouping).
    pub satellite: Vec<[u8; WINDOW]>,
    /// Valid positions (host copy).
    pub valid: Vec<[bool; WINDOW]>,
}

impl Batch {
    /// Stacks `sequences` into tensors on `device`.
    pub fn new(sequences: &[&Sequence], device: &Device) -> Batch {
        let b = sequences.len();
        let mut constellation = Vec::with_capacity(b * WINDOW);
        let mut satellite = Vec::with_capacity(b * WINDOW);
        let mut time = Vec::with_capacity(b * WINDOW);
        let mut velocity = Vec::with_capacity(b * WINDOW * 3);
        let mut angles = Vec::with_capacity(b * WINDOW * 4);
        let mut mp = Vec::with_capacity(b * WINDOW * MP_INDICATORS);
        let mut valid = Vec::with_capacity(b * WINDOW);
        let mut target = Vec::with_capacity(b * WINDOW);
        let mut labelled = Vec::with_capacity(b * WINDOW);
        for s in sequences {
            let t = &s.tensors;
            constellation.extend(t.constellation.iter().map(|&c| i64::from(c)));
            satellite.extend(t.satellite.iter().map(|&c| i64::from(c)));
            time.extend_from_slice(&t.time);
            velocity.extend(t.velocity.iter().flatten());
            angles.extend(t.angles.iter().flatten());
            mp.extend(t.mp.iter().flatten());
            valid.extend_from_slice(&t.valid);
            target.extend_from_slice(&s.target);
            labelled.extend(s.labelled.iter().map(|&l| if l { 1.0f32 } else { 0.0 }));
        }
        let f3 = |v: Vec<f32>, k: usize| Tensor::<3>::from_data(TensorData::new(v, [b, WINDOW, k]), device);
        let inputs = Inputs {
            constellation: Tensor::<2, Int>::from_data(TensorData::new(constellation, [b, WINDOW]), device),
            satellite: Tensor::<2, Int>::from_data(TensorData::new(satellite, [b, WINDOW]), device),
            time: f3(time, 1),
            velocity: f3(velocity, 3),
            angles: f3(angles, 4),
            mp: f3(mp, MP_INDICATORS),
            valid: Tensor::<2, Bool>::from_data(TensorData::new(valid, [b, WINDOW]), device),
        };
        Batch {
            inputs,
            target: Tensor::<2>::from_data(TensorData::new(target, [b, WINDOW]), device),
            labelled: Tensor::<2>::from_data(TensorData::new(labelled, [b, WINDOW]), device),
            satellite: sequences.iter().map(|s| s.tensors.satellite).collect(),
            valid: sequences.iter().map(|s| s.tensors.valid).collect(),
        }
    }
}
