//! The host's GNSS side of DLE-PVT, without the trainer: RINEX, ground truth and scenario
//! manifests read into `shared-model` types, splits, the initial-fix and DLE runs over whole
//! scenarios (both on `shared_model::engine::driver`), reference-multipath labels, dataset
//! files and their preparation, stream replay, evaluation statistics and output files. The
//! simulator and every `dlepvt` command but training and export need nothing else; burn lives
//! in `host-trainer` only.

pub mod analysis;
pub mod calibration;
pub mod comparison;
pub mod dataset;
pub mod dle_run;
pub mod error;
pub mod evaluation;
pub mod host_kernels;
pub mod initial_fix_run;
pub mod labels;
pub mod orbit_check;
pub mod output;
pub mod parallel;
pub mod prepare;
pub mod realism;
pub mod replay;
pub mod rinex;
pub mod rng;
pub mod rtcm_log;
pub mod scenario;
pub mod solve_output;
pub mod split;
pub mod text;
pub mod time_window;
pub mod truth;
pub mod ubx_log;
