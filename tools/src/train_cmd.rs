//! `dlepvt train`: SPRVO, SSL or FNT training on prepared datasets.

use crate::prepared::{read_prepared_folders, Prepared};
use anyhow::{bail, Context};
use clap::{Args, ValueEnum};
use host_gnss::split::{read_split, SplitName};
use host_trainer::batch::SequenceSet;
use host_trainer::config::TrainConfig;
use host_trainer::network::DleModel;
use host_trainer::train::{train, EpochMetrics, Route, TrainData, TrainProgress};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;

/// Training routes.
#[derive(Clone, Copy, ValueEnum)]
pub enum RouteArg {
    /// Supervised from scratch.
    Sprvo,
    /// Self-supervised JEPA + VICReg pretraining.
    Ssl,
    /// Finetuning decoder and head on a frozen SSL encoder (`--encoder`).
    Fnt,
}

impl RouteArg {
    /// The trainer's route.
    pub fn route(self) -> Route {
        match self {
            RouteArg::Sprvo => Route::Sprvo,
            RouteArg::Ssl => Route::Ssl,
            RouteArg::Fnt => Route::Fnt,
        }
    }
}

/// Compute devices.
#[derive(Clone, Copy, ValueEnum)]
pub enum DeviceArg {
    /// Pure-Rust CPU backend (default; one core per worker, `workers` in the config).
    Flex,
    /// CUDA GPU 0 (build with `--features cuda`).
    Cuda,
    /// LibTorch CPU (build with `--features tch`; needs PyTorch's libtorch).
    Tch,
}

/// Arguments of `dlepvt train`.
#[derive(Args)]
pub struct TrainArgs {
    /// Training route.
    #[arg(long, value_enum)]
    route: RouteArg,
    /// Training configuration (TOML; `config/train.toml` is the paper's Table 2).
    #[arg(long, default_value = "config/train.toml")]
    config: PathBuf,
    /// Folders written by `dlepvt prepare` (<scenario>.dleds files and stats.json); several
    /// (same statistics: `prepare --stats`) are read as one.
    #[arg(long, num_args = 1.., required = true)]
    data: Vec<PathBuf>,
    /// Scenario-level split (TOML).
    #[arg(long, default_value = "config/split.toml")]
    split: PathBuf,
    /// Output folder: checkpoint/, model.bpk, stats.json, metrics.json, curve.csv.
    #[arg(long)]
    out: PathBuf,
    /// Continue from the checkpoint in --out.
    #[arg(long)]
    resume: bool,
    /// SSL model (model.bpk) whose encoder the fnt route freezes and finetunes on.
    #[arg(long)]
    encoder: Option<PathBuf>,
    /// Override the stage's epochs (a shorter run; say so next to its numbers).
    #[arg(long)]
    epochs: Option<usize>,
    /// Override the sequences per epoch.
    #[arg(long)]
    samples_per_epoch: Option<usize>,
    /// Override the random seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Compute device.
    #[arg(long, value_enum, default_value = "flex")]
    device: DeviceArg,
}

fn device(d: DeviceArg) -> anyhow::Result<burn::prelude::Device> {
    Ok(match d {
        DeviceArg::Flex => burn::prelude::Device::flex().autodiff(),
        #[cfg(feature = "cuda")]
        DeviceArg::Cuda => burn::prelude::Device::cuda(0).autodiff(),
        #[cfg(not(feature = "cuda"))]
        DeviceArg::Cuda => bail!("this build has no CUDA backend: rebuild with `--features cuda`"),
        #[cfg(feature = "tch")]
        DeviceArg::Tch => burn::prelude::Device::libtorch().autodiff(),
        #[cfg(not(feature = "tch"))]
        DeviceArg::Tch => bail!("this build has no LibTorch backend: rebuild with `--features tch`"),
    })
}

/// Runs the subcommand.
pub fn run(args: &TrainArgs) -> anyhow::Result<()> {
    let mut cfg = TrainConfig::read(&args.config)?;
    let route = args.route.route();
    if let Some(e) = args.epochs {
        match route {
            Route::Sprvo => cfg.supervised.epochs = e,
            Route::Ssl => cfg.pretraining.epochs = e,
            Route::Fnt => cfg.finetuning.epochs = e,
        }
    }
    cfg.samples_per_epoch = args.samples_per_epoch.or(cfg.samples_per_epoch);
    cfg.seed = args.seed.unwrap_or(cfg.seed);
    let Prepared { stats, stats_text, datasets } = read_prepared_folders(&args.data)?;
    let split = read_split(&args.split)?;
    let features = stats.feature_stats();
    let correction = stats.correction.into();
    let need_labels = route != Route::Ssl;
    let data = TrainData {
        train: SequenceSet::build(&datasets, &split, SplitName::Train, &features, &correction, need_labels),
        validation: SequenceSet::build(&datasets, &split, SplitName::Validation, &features, &correction, need_labels),
    };
    if data.train.sequences.is_empty() {
        bail!(
            "no training sequences in {} for split {}",
            args.data.iter().map(|d| d.display().to_string()).collect::<Vec<_>>().join(", "),
            args.split.display()
        );
    }
    let device = device(args.device)?;
    let parameters = burn::module::Module::num_params(&DleModel::supervised(&cfg.model, &device));
    println!(
        "{route:?}: model of {parameters} parameters (supervised head), {} training / {} validation sequences",
        data.train.sequences.len(),
        data.validation.sequences.len()
    );
    let sky = &data.train;
    println!(
        "training sky: {} newest-epoch tokens, {} of BeiDou GEO/IGSO satellites ({:.1} %)",
        sky.newest_tokens,
        sky.newest_beidou_geo_igso,
        100.0 * sky.newest_beidou_geo_igso as f64 / sky.newest_tokens.max(1) as f64
    );
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    std::fs::write(args.out.join("stats.json"), &stats_text)?;
    std::fs::write(args.out.join("train.toml"), toml::to_string(&cfg)?)?;
    let bar = ProgressBar::new(0);
    bar.set_style(ProgressStyle::with_template("epoch {msg} [{bar:30}] {pos}/{len}").unwrap_or_else(|_| ProgressStyle::default_bar()));
    train(route, &cfg, &data, &correction, &args.out, args.resume, args.encoder.as_deref(), None, &device, &mut |p| match p {
        TrainProgress::Step(p) => {
            bar.set_length(p.steps as u64);
            bar.set_position(p.step as u64);
            bar.set_message(format!("{}/{} loss {:.4} lr {:.2e} {:.0} tokens/s", p.epoch, p.epochs, p.loss, p.learning_rate, p.tokens_per_s));
        }
        // Printed as each epoch ends (above the bar, and into logs without a terminal).
        TrainProgress::Epoch(h) => bar.suspend(|| println!("{}", epoch_line(&h))),
    })?;
    bar.finish_and_clear();
    println!("model, metrics.json and curve.csv in {}", args.out.display());
    Ok(())
}

/// One epoch's line of the training log.
fn epoch_line(h: &EpochMetrics) -> String {
    format!(
        "epoch {:>3}: train {:.4}  val {}  MAE {}  ±σ coverage {}  {:.0} tokens/s",
        h.epoch,
        h.train_loss,
        h.val_loss.map_or("-".into(), |v| format!("{v:.4}")),
        h.val_mae_m.map_or("-".into(), |v| format!("{v:.3} m")),
        h.val_sigma_coverage.map_or("-".into(), |v| format!("{:.1} %", 100.0 * v)),
        h.tokens_per_s
    )
}
