//! `runs/released.toml` and `dlepvt released`: the released run of each method (the ones the
//! README, `scripts/eval.sh` and `firmware/model.dleb` use) and the rule that chose them.
//!
//! ```toml
//! SPRVO = "runs/sprvo-full"
//! FNT = "runs/fnt-full"
//! [candidates]                 # every run of the method that was considered
//! SPRVO = ["runs/sprvo", "runs/sprvo-full"]
//! FNT = ["runs/fnt", "runs/fnt-full"]
//! ```
//!
//! The rule, on validation data only: of each method's candidates (all trained with the same
//! validation split), the one with the lowest final validation loss (Laplace NLL) is released;
//! the firmware flies the released run of lower validation loss of the two. Paths are relative
//! to the repository root (the folder holding `runs/`).

use crate::prepared::RunDir;
use anyhow::{bail, Context};
use clap::Args;
use host_trainer::train::TrainOutcome;
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// Candidate runs per method.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Candidates {
    /// Supervised runs.
    #[serde(rename = "SPRVO")]
    pub sprvo: Vec<PathBuf>,
    /// SSL+FNT runs (the FNT stage).
    #[serde(rename = "FNT")]
    pub fnt: Vec<PathBuf>,
}

/// `runs/released.toml`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Released {
    /// The released supervised run.
    #[serde(rename = "SPRVO")]
    pub sprvo: PathBuf,
    /// The released SSL+FNT run.
    #[serde(rename = "FNT")]
    pub fnt: PathBuf,
    /// What was considered.
    pub candidates: Candidates,
}

/// Final validation loss and validation set size of a finished run (from its metrics.json).
fn final_validation(root: &Path, run: &Path) -> anyhow::Result<(f64, usize)> {
    let path = root.join(run).join("metrics.json");
    let text = std::fs::read_to_string(&path).with_context(|| format!("cannot read {}", path.display()))?;
    let outcome: TrainOutcome = serde_json::from_str(&text).with_context(|| path.display().to_string())?;
    let loss = outcome.history.last().and_then(|h| h.val_loss).with_context(|| format!("{} has no validation loss", path.display()))?;
    Ok((loss, outcome.validation_sequences))
}

/// The candidate of lowest final validation loss; an error when the candidates were validated
/// on different validation sets (their losses would not compare).
fn best_on_validation<'a>(root: &Path, runs: &'a [PathBuf]) -> anyhow::Result<&'a PathBuf> {
    let mut best: Option<(&PathBuf, f64, usize)> = None;
    for run in runs {
        let (loss, sequences) = final_validation(root, run)?;
        if let Some((other, _, n)) = best {
            if n != sequences {
                bail!("{} and {} were validated on different sets ({n} and {sequences} sequences)", other.display(), run.display());
            }
        }
        if best.is_none_or(|(_, l, _)| loss < l) {
            best = Some((run, loss, sequences));
        }
    }
    best.map(|(r, _, _)| r).context("a method has no candidate runs")
}

impl Released {
    /// Reads `root/runs/released.toml`.
    pub fn read(root: &Path) -> anyhow::Result<Released> {
        let path = root.join("runs/released.toml");
        let text = std::fs::read_to_string(&path).with_context(|| format!("cannot read {}", path.display()))?;
        toml::from_str(&text).with_context(|| path.display().to_string())
    }

    /// The released run the firmware's blob comes from: the one of lower validation loss.
    pub fn firmware_run(&self, root: &Path) -> anyhow::Result<&PathBuf> {
        let (sprvo, _) = final_validation(root, &self.sprvo)?;
        let (fnt, _) = final_validation(root, &self.fnt)?;
        Ok(if fnt < sprvo { &self.fnt } else { &self.sprvo })
    }

    /// Checks the file against its rule: each released run is its method's best candidate on
    /// validation, is a finished run of that method, and `firmware/model.dleb` is the exported
    /// blob of the firmware's run.
    pub fn check(&self, root: &Path) -> anyhow::Result<()> {
        for (name, released, candidates) in [("SPRVO", &self.sprvo, &self.candidates.sprvo), ("FNT", &self.fnt, &self.candidates.fnt)] {
            let best = best_on_validation(root, candidates)?;
            if best != released {
                bail!("{name} = {} is released, but {} has the lower validation loss", released.display(), best.display());
            }
            let run = RunDir::open(&root.join(released))?;
            let method = if name == "SPRVO" { "SPRVO" } else { "SSL+FNT" };
            if run.method() != method {
                bail!("{name} = {} is a {} run", released.display(), run.method());
            }
        }
        let firmware = RunDir::open(&root.join(self.firmware_run(root)?))?;
        let flown = std::fs::read(root.join("firmware/model.dleb")).context("cannot read firmware/model.dleb")?;
        if firmware.read_blob()? != flown {
            bail!(
                "firmware/model.dleb is not the blob of {}: `dlepvt export --run {0} --data out/prepared-all --out firmware/model.dleb`",
                firmware.dir.display()
            );
        }
        Ok(())
    }
}

/// Arguments of `dlepvt released`.
#[derive(Args)]
pub struct ReleasedArgs {
    /// Repository root (holds runs/released.toml and firmware/).
    #[arg(long, default_value = ".")]
    root: PathBuf,
    /// Check the file against its rule (validation losses, run kinds, the firmware's blob).
    #[arg(long)]
    check: bool,
    /// Print only the run the firmware's blob comes from.
    #[arg(long)]
    firmware: bool,
}

/// Runs the subcommand: prints `SPRVO=<run> SSL+FNT=<run>` (arguments for `eval --models`).
pub fn run(args: &ReleasedArgs) -> anyhow::Result<()> {
    let released = Released::read(&args.root)?;
    if args.check {
        released.check(&args.root)?;
    }
    if args.firmware {
        println!("{}", released.firmware_run(&args.root)?.display());
    } else {
        println!("SPRVO={} SSL+FNT={}", released.sprvo.display(), released.fnt.display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn repo_root() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
    }

    #[test]
    fn the_released_runs_are_the_best_on_validation_and_the_firmware_flies_one() {
        let root = repo_root();
        let released = Released::read(&root).unwrap();
        released.check(&root).unwrap();
        assert!(released.candidates.sprvo.contains(&released.sprvo) && released.candidates.fnt.contains(&released.fnt));
    }

    #[test]
    fn releasing_a_run_that_is_worse_on_validation_is_refused() {
        let root = repo_root();
        let mut released = Released::read(&root).unwrap();
        let worse = released.candidates.sprvo.iter().find(|r| **r != released.sprvo).unwrap().clone();
        released.sprvo = worse;
        let why = released.check(&root).unwrap_err().to_string();
        assert!(why.contains("has the lower validation loss"), "{why}");
    }
}
