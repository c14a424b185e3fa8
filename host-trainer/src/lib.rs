//! Host side of DLE-PVT: reading RINEX, ground truth and scenario manifests into
//! `shared-model` types, running the baseline over whole scenarios, and the error statistics
//! and output files of the evaluation.

pub mod analysis;
pub mod baseline_run;
pub mod dataset;
pub mod dle_run;
pub mod error;
pub mod evaluation;
pub mod labels;
pub mod model;
pub mod orbit_check;
pub mod output;
pub mod prepare;
pub mod realism;
pub mod rng;
pub mod replay;
pub mod rinex;
pub mod scenario;
pub mod split;
pub mod text;
pub mod truth;
