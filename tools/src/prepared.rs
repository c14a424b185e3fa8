//! Reading what `dlepvt prepare` wrote and what `dlepvt train` wrote, shared by the
//! subcommands that need it.

use anyhow::{bail, Context};
use host_trainer::dataset::{read_dataset, Dataset};
use host_trainer::model::config::TrainConfig;
use host_trainer::model::train::{Route, TrainOutcome};
use host_trainer::prepare::Stats;
use std::path::{Path, PathBuf};

/// A prepared-data folder: the statistics (and their JSON text) and every dataset, by name.
pub struct Prepared {
    /// Standardization statistics.
    pub stats: Stats,
    /// `stats.json` as written.
    pub stats_text: String,
    /// Datasets sorted by scenario name.
    pub datasets: Vec<Dataset>,
}

/// Reads `dir/stats.json` and every `dir/*.dleds`.
pub fn read_prepared(dir: &Path) -> anyhow::Result<Prepared> {
    let stats_path = dir.join("stats.json");
    let stats_text = std::fs::read_to_string(&stats_path).with_context(|| format!("cannot read {}", stats_path.display()))?;
    let stats: Stats = serde_json::from_str(&stats_text).with_context(|| format!("{}", stats_path.display()))?;
    let mut datasets = Vec::new();
    for entry in std::fs::read_dir(dir).with_context(|| format!("cannot list {}", dir.display()))? {
        let path = entry?.path();
        if path.extension().is_some_and(|e| e == "dleds") {
            datasets.push(read_dataset(&path)?);
        }
    }
    datasets.sort_by(|a, b| a.scenario.cmp(&b.scenario));
    Ok(Prepared { stats, stats_text, datasets })
}

/// A finished training run folder.
pub struct RunDir {
    /// The folder.
    pub dir: PathBuf,
    /// Its route.
    pub route: Route,
    /// Its configuration (seed, model dimensions).
    pub config: TrainConfig,
    /// Its standardization statistics.
    pub stats: Stats,
}

impl RunDir {
    /// Reads `metrics.json`, `train.toml` and `stats.json` of a finished run.
    pub fn open(dir: &Path) -> anyhow::Result<RunDir> {
        let read = |name: &str| std::fs::read_to_string(dir.join(name)).with_context(|| format!("cannot read {} (is {} a finished training run?)", dir.join(name).display(), dir.display()));
        let outcome: TrainOutcome = serde_json::from_str(&read("metrics.json")?).with_context(|| format!("{}/metrics.json", dir.display()))?;
        let config: TrainConfig = toml::from_str(&read("train.toml")?).with_context(|| format!("{}/train.toml", dir.display()))?;
        let stats: Stats = serde_json::from_str(&read("stats.json")?).with_context(|| format!("{}/stats.json", dir.display()))?;
        if outcome.route == Route::Ssl {
            bail!("{} is an SSL pretraining run: it has no correction head (finetune it with --route fnt)", dir.display());
        }
        Ok(RunDir { dir: dir.to_path_buf(), route: outcome.route, config, stats })
    }

    /// The exported weights blob.
    pub fn blob_path(&self) -> PathBuf {
        self.dir.join("model.dleb")
    }

    /// The method name used in tables: SPRVO or SSL+FNT.
    pub fn method(&self) -> &'static str {
        match self.route {
            Route::Sprvo => "SPRVO",
            Route::Ssl | Route::Fnt => "SSL+FNT",
        }
    }

    /// The run's weights blob bytes.
    pub fn read_blob(&self) -> anyhow::Result<Vec<u8>> {
        std::fs::read(self.blob_path()).with_context(|| format!("cannot read {} (run `dlepvt export --run {}` first)", self.blob_path().display(), self.dir.display()))
    }
}
