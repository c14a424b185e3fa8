//! What `dlepvt eval` writes beside its tables: every run's fixes as RTKLIB `.pos` (`--pos`),
//! and each run's covariance inflation chosen on validation data (`--calibrate-uncertainty`).

use crate::prepared::RunDir;
use anyhow::Context;
use host_gnss::calibration::{inflation_for_95_everywhere, CovarianceScale, Uncertainty, INFLATION_RULE, UNCERTAINTY_FILE};
use host_gnss::comparison::RunEvaluation;
use host_gnss::output::evaluation_pos_text;
use std::path::{Path, PathBuf};

/// Writes the `.pos` files of `--pos` into `dir`.
pub fn write_pos_files(dir: &Path, runs: &[RunDir], evaluations: &[RunEvaluation]) -> anyhow::Result<()> {
    let write = |folder: PathBuf, name: &str, text: String| -> anyhow::Result<()> {
        std::fs::create_dir_all(&folder).with_context(|| format!("cannot create {}", folder.display()))?;
        let path = folder.join(format!("{name}.pos"));
        std::fs::write(&path, text).with_context(|| format!("cannot write {}", path.display()))
    };
    for (run, evaluation) in runs.iter().zip(evaluations) {
        let folder = dir.join(run.dir.file_name().unwrap_or(run.dir.as_os_str()));
        for s in &evaluation.scenarios {
            write(
                folder.clone(),
                &s.name,
                evaluation_pos_text(s, &format!("dlepvt eval ({})", evaluation.method), false, evaluation.covariance_inflation.of(s.mode)),
            )?;
        }
    }
    for s in evaluations.first().map_or(&[][..], |e| &e.scenarios[..]) {
        write(dir.join("baseline"), &s.name, evaluation_pos_text(s, "dlepvt eval (baseline: the reference fit)", true, CovarianceScale::FORMAL))?;
    }
    Ok(())
}

/// Chooses and stores each run's covariance inflation ([`inflation_for_95_everywhere`]).
pub fn calibrate(runs: &[RunDir], evaluations: &[RunEvaluation], split: &Path) -> anyhow::Result<()> {
    for (run, evaluation) in runs.iter().zip(evaluations) {
        let k = inflation_for_95_everywhere(evaluation).with_context(|| format!("{}: no validation epoch with a fix and truth", run.dir.display()))?;
        let uncertainty = Uncertainty { covariance_inflation: k, rule: INFLATION_RULE.into(), split: format!("{} (validation)", split.display()) };
        let path = run.dir.join(UNCERTAINTY_FILE);
        std::fs::write(&path, serde_json::to_string_pretty(&uncertainty)?).with_context(|| format!("cannot write {}", path.display()))?;
        eprintln!("{}: covariance inflation {k} written to {}", run.dir.display(), path.display());
    }
    Ok(())
}
