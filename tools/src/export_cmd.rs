//! `dlepvt export`: a trained run's weights blob for `shared-model` and the firmware.

use crate::prepared::{read_prepared_folders, RunDir};
use anyhow::Context;
use burn::module::Module;
use clap::Args;
use host_gnss::split::{read_split, SplitName};
use host_trainer::batch::SequenceSet;
use host_trainer::export::export_blob;
use host_trainer::network::DleModel;
use shared_model::learned::inference::blob::BLOB_BYTES;
use std::path::PathBuf;

/// Arguments of `dlepvt export`.
#[derive(Args)]
pub struct ExportArgs {
    /// Finished SPRVO or FNT run folder (model.bpk, train.toml, stats.json, metrics.json).
    #[arg(long)]
    run: PathBuf,
    /// Prepared data whose training split calibrates the integer scales (several folders of
    /// the same statistics are read as one, as `train --data` reads them).
    #[arg(long, num_args = 1.., required = true)]
    data: Vec<PathBuf>,
    /// Scenario-level split (TOML).
    #[arg(long, default_value = "config/split.toml")]
    split: PathBuf,
    /// Calibration windows, taken evenly over the training sequences.
    #[arg(long, default_value_t = 512)]
    calibration_windows: usize,
    /// Output blob (default: <run>/model.dleb).
    #[arg(long)]
    out: Option<PathBuf>,
}

/// Runs the subcommand.
pub fn run(args: &ExportArgs) -> anyhow::Result<()> {
    let run = RunDir::open(&args.run)?;
    let prepared = read_prepared_folders(&args.data)?;
    // The calibration windows are standardized with the run's own statistics; the data only
    // has to be the run's training data, as a preparation by another build leaves it.
    if let Some(why) = run.stats.first_difference(&prepared.stats) {
        anyhow::bail!("{} was prepared with other statistics than the run {} was trained on: {why}", args.data[0].display(), args.run.display());
    }
    let split = read_split(&args.split)?;
    let correction = run.stats.correction.into();
    let train = SequenceSet::build(&prepared.datasets, &split, SplitName::Train, &run.stats.feature_stats(), &correction, false);
    let step = (train.sequences.len() / args.calibration_windows.max(1)).max(1);
    let calibration: Vec<_> = train.sequences.iter().step_by(step).take(args.calibration_windows).map(|s| &s.tensors).collect();
    let device = burn::prelude::Device::flex();
    let model_path = run.dir.join("model.bpk");
    host_trainer::checksum::verify_checksum(&model_path)?;
    let model = DleModel::supervised(&run.config.model, &device).try_load_file(&model_path).map_err(|e| anyhow::anyhow!("{}: {e:?}", model_path.display()))?;
    let blob = export_blob(&model, &run.stats, &calibration)?;
    let out = args.out.clone().unwrap_or_else(|| run.blob_path());
    std::fs::write(&out, &blob).with_context(|| format!("cannot write {}", out.display()))?;
    println!("{}: {BLOB_BYTES} bytes ({} {} run, integer scales from {} training windows)", out.display(), run.method(), args.run.display(), calibration.len());
    Ok(())
}
