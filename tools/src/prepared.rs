//! Reading what `dlepvt prepare` wrote and what `dlepvt train` wrote, shared by the
//! subcommands that need it.

use anyhow::{bail, Context};
use host_gnss::calibration::{Uncertainty, UNCERTAINTY_FILE};
use host_gnss::dataset::{read_dataset, Dataset};
use host_gnss::prepare::Stats;
use host_trainer::config::TrainConfig;
use host_trainer::train::{Route, TrainOutcome};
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

/// Reads several prepared folders as one (`dlepvt train --data A B`): they must hold the same
/// statistics (prepare the later ones with `--stats A/stats.json`) and no scenario twice.
pub fn read_prepared_folders(dirs: &[PathBuf]) -> anyhow::Result<Prepared> {
    let Some((first, rest)) = dirs.split_first() else { bail!("no prepared folder given") };
    let mut all = read_prepared(first)?;
    for dir in rest {
        let more = read_prepared(dir)?;
        if more.stats != all.stats {
            bail!(
                "{} and {} were prepared with different statistics: prepare {} with `--stats {}`",
                first.display(),
                dir.display(),
                dir.display(),
                first.join("stats.json").display()
            );
        }
        all.datasets.extend(more.datasets);
    }
    all.datasets.sort_by(|a, b| a.scenario.cmp(&b.scenario));
    if let Some(w) = all.datasets.windows(2).find(|w| w[0].scenario == w[1].scenario) {
        bail!("scenario {} is in more than one of the prepared folders", w[0].scenario);
    }
    Ok(all)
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
    /// The method name given on the command line (`LABEL=DIR`), if any.
    pub label: Option<String>,
    /// Its uncertainty calibration (`uncertainty.json`), if it has one.
    pub uncertainty: Option<Uncertainty>,
}

impl RunDir {
    /// Opens a run named on the command line: `DIR`, or `LABEL=DIR` to give its method a name
    /// of its own in tables (runs of one label pool, like seeds of one method).
    pub fn open_named(arg: &Path) -> anyhow::Result<RunDir> {
        let text = arg.to_string_lossy();
        match text.split_once('=') {
            Some((label, dir)) if !label.is_empty() => Ok(RunDir { label: Some(label.to_string()), ..RunDir::open(Path::new(dir))? }),
            _ => RunDir::open(arg),
        }
    }

    /// Reads `metrics.json`, `train.toml` and `stats.json` of a finished run.
    pub fn open(dir: &Path) -> anyhow::Result<RunDir> {
        let read = |name: &str| {
            std::fs::read_to_string(dir.join(name))
                .with_context(|| format!("cannot read {} (is {} a finished training run?)", dir.join(name).display(), dir.display()))
        };
        let outcome: TrainOutcome = serde_json::from_str(&read("metrics.json")?).with_context(|| format!("{}/metrics.json", dir.display()))?;
        let config: TrainConfig = toml::from_str(&read("train.toml")?).with_context(|| format!("{}/train.toml", dir.display()))?;
        let stats: Stats = serde_json::from_str(&read("stats.json")?).with_context(|| format!("{}/stats.json", dir.display()))?;
        if outcome.route == Route::Ssl {
            bail!("{} is an SSL pretraining run: it has no correction head (finetune it with --route fnt)", dir.display());
        }
        let uncertainty_path = dir.join(UNCERTAINTY_FILE);
        let uncertainty = match std::fs::read_to_string(&uncertainty_path) {
            Ok(text) => Some(serde_json::from_str(&text).with_context(|| format!("{}", uncertainty_path.display()))?),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
            Err(e) => return Err(e).with_context(|| format!("cannot read {}", uncertainty_path.display())),
        };
        Ok(RunDir { dir: dir.to_path_buf(), route: outcome.route, config, stats, label: None, uncertainty })
    }

    /// The exported weights blob.
    pub fn blob_path(&self) -> PathBuf {
        self.dir.join("model.dleb")
    }

    /// The method name used in tables: the label, else SPRVO or SSL+FNT.
    pub fn method(&self) -> String {
        let route = match self.route {
            Route::Sprvo => "SPRVO",
            Route::Ssl | Route::Fnt => "SSL+FNT",
        };
        self.label.clone().unwrap_or_else(|| route.to_string())
    }

    /// The run's weights blob bytes.
    pub fn read_blob(&self) -> anyhow::Result<Vec<u8>> {
        std::fs::read(self.blob_path())
            .with_context(|| format!("cannot read {} (run `dlepvt export --run {}` first)", self.blob_path().display(), self.dir.display()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use host_gnss::dataset::write_dataset;
    use host_gnss::scenario::Category;
    use shared_model::fix::initial::Mode;
    use shared_model::gnss::time::GpsTime;

    fn folder(name: &str, stats: &str, scenarios: &[&str]) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("dlepvt-prepared-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("stats.json"), stats).unwrap();
        for s in scenarios {
            let d = Dataset {
                scenario: s.to_string(),
                category: Category::InDistribution,
                mode: Mode::Undifferenced,
                epochs: 0,
                start: GpsTime::new(2000, 0.0),
                tokens: Vec::new(),
            };
            write_dataset(&dir.join(format!("{s}.dleds")), &d).unwrap();
        }
        dir
    }

    #[test]
    fn several_prepared_folders_read_as_one_only_with_the_same_statistics() {
        let stats = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../runs/sprvo-full/stats.json")).unwrap();
        let a = folder("a", &stats, &["b_scenario", "z_scenario"]);
        let b = folder("b", &stats, &["a_scenario"]);
        let all = read_prepared_folders(&[a.clone(), b.clone()]).unwrap();
        let names: Vec<&str> = all.datasets.iter().map(|d| d.scenario.as_str()).collect();
        assert_eq!(names, ["a_scenario", "b_scenario", "z_scenario"]);
        let twice = folder("twice", &stats, &["z_scenario"]);
        assert!(read_prepared_folders(&[a.clone(), twice.clone()]).err().unwrap().to_string().contains("z_scenario"));
        let other = folder("other", &stats.replacen("\"train_tokens\": ", "\"train_tokens\": 1", 1), &["c_scenario"]);
        assert!(read_prepared_folders(&[a.clone(), other.clone()]).err().unwrap().to_string().contains("--stats"));
        assert!(read_prepared_folders(&[]).is_err());
        for d in [a, b, twice, other] {
            let _ = std::fs::remove_dir_all(d);
        }
    }

    #[test]
    fn a_run_named_on_the_command_line_takes_its_label_as_method() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../runs");
        let plain = RunDir::open_named(&root.join("sprvo-full")).unwrap();
        assert_eq!(plain.method(), "SPRVO");
        let named = RunDir::open_named(Path::new(&format!("basis/mixed={}", root.join("fnt").display()))).unwrap();
        assert_eq!((named.method().as_str(), named.dir.as_path()), ("basis/mixed", root.join("fnt").as_path()));
        assert!(RunDir::open_named(Path::new("label=/nonexistent/run")).is_err());
    }
}
