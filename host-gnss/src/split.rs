//! The train / validation / test split, at scenario level, from a TOML file.
//!
//! ```toml
//! train = ["matrtklib_static"]
//! validation = []
//! test = ["smartloc_berlin_potsdamer_platz"]
//! # Generated scenarios by name prefix (e.g. `dlepvt simulate --name simtrain_deep_3`).
//! train_prefixes = ["simtrain_"]
//!
//! # A long drive may be cut into time blocks (seconds from its first epoch, [from_s, to_s[)
//! # instead of being listed whole; epochs between blocks (the gaps) belong to no split, so
//! # that windows of neighbouring blocks do not share tokens.
//! [[blocks]]
//! scenario = "ucr_riverside_dgnss_20200712"
//! split = "train"
//! from_s = 0
//! to_s = 2400
//! ```

use crate::error::{IngestError, Problem};
use crate::text::read_text;
use serde::Deserialize;
use std::path::Path;

/// The three splits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SplitName {
    /// Training.
    Train,
    /// Validation (model and hyper-parameter choice).
    Validation,
    /// Test (reported only).
    Test,
}

/// A time block of a scenario.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Block {
    /// Scenario name.
    pub scenario: String,
    /// Split of the block.
    pub split: SplitName,
    /// Start (s from the scenario's first epoch), inclusive.
    pub from_s: f64,
    /// End (s), exclusive.
    pub to_s: f64,
}

/// A split file.
#[derive(Debug, Clone, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct Split {
    /// Whole scenarios for training.
    #[serde(default)]
    pub train: Vec<String>,
    /// Whole scenarios for validation.
    #[serde(default)]
    pub validation: Vec<String>,
    /// Whole scenarios for testing.
    #[serde(default)]
    pub test: Vec<String>,
    /// Scenarios whose name starts with one of these are training scenarios.
    #[serde(default)]
    pub train_prefixes: Vec<String>,
    /// Name prefixes of validation scenarios.
    #[serde(default)]
    pub validation_prefixes: Vec<String>,
    /// Name prefixes of test scenarios.
    #[serde(default)]
    pub test_prefixes: Vec<String>,
    /// Time blocks of scenarios not listed whole.
    #[serde(default)]
    pub blocks: Vec<Block>,
}

impl Split {
    /// The split of an instant `t_s` seconds into `scenario`; `None` for scenarios not in the
    /// file and for gaps between blocks.
    pub fn of(&self, scenario: &str, t_s: f64) -> Option<SplitName> {
        let whole = [(SplitName::Train, &self.train), (SplitName::Validation, &self.validation), (SplitName::Test, &self.test)];
        if let Some((s, _)) = whole.iter().find(|(_, list)| list.iter().any(|n| n == scenario)) {
            return Some(*s);
        }
        if let Some(s) = self.by_prefix(scenario) {
            return Some(s);
        }
        self.blocks.iter().find(|b| b.scenario == scenario && t_s >= b.from_s && t_s < b.to_s).map(|b| b.split)
    }

    fn by_prefix(&self, scenario: &str) -> Option<SplitName> {
        [(SplitName::Train, &self.train_prefixes), (SplitName::Validation, &self.validation_prefixes), (SplitName::Test, &self.test_prefixes)]
            .into_iter()
            .find(|(_, prefixes)| prefixes.iter().any(|p| scenario.starts_with(p.as_str())))
            .map(|(s, _)| s)
    }

    /// Whether any part of `scenario` is in `split`.
    pub fn contains(&self, scenario: &str, split: SplitName) -> bool {
        let list = match split {
            SplitName::Train => &self.train,
            SplitName::Validation => &self.validation,
            SplitName::Test => &self.test,
        };
        list.iter().any(|n| n == scenario) || self.by_prefix(scenario) == Some(split) || self.blocks.iter().any(|b| b.scenario == scenario && b.split == split)
    }

    /// Checks that no scenario is listed twice and that blocks do not overlap.
    fn validate(&self) -> Result<(), Problem> {
        let prefixes: Vec<&String> = self.train_prefixes.iter().chain(&self.validation_prefixes).chain(&self.test_prefixes).collect();
        if let Some((a, b)) = prefixes
            .iter()
            .enumerate()
            .find_map(|(i, a)| prefixes[i + 1..].iter().find(|b| a.starts_with(b.as_str()) || b.starts_with(a.as_str())).map(|b| (a, b)))
        {
            return Err(format!("name prefixes '{a}' and '{b}' overlap"));
        }
        let mut names: Vec<&String> = self.train.iter().chain(&self.validation).chain(&self.test).collect();
        names.sort();
        if let Some(w) = names.windows(2).find(|w| w[0] == w[1]) {
            return Err(format!("scenario '{}' is listed in two splits", w[0]));
        }
        for (i, a) in self.blocks.iter().enumerate() {
            if names.contains(&&a.scenario) {
                return Err(format!("scenario '{}' is listed whole and in blocks", a.scenario));
            }
            if a.to_s <= a.from_s {
                return Err(format!("block of '{}' ends before it starts", a.scenario));
            }
            if let Some(b) = self.blocks[i + 1..].iter().find(|b| b.scenario == a.scenario && b.from_s < a.to_s && a.from_s < b.to_s) {
                return Err(format!("blocks of '{}' overlap: [{}, {}[ and [{}, {}[", a.scenario, a.from_s, a.to_s, b.from_s, b.to_s));
            }
        }
        Ok(())
    }
}

/// Reads and checks a split file.
pub fn read_split(path: &Path) -> Result<Split, IngestError> {
    let text = read_text(path)?;
    let split: Split = toml::from_str(&text).map_err(|e| IngestError::file(path, e.message().to_string()))?;
    split.validate().map_err(|p| IngestError::file(path, p))?;
    Ok(split)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn whole_scenarios_blocks_and_gaps() {
        let s: Split = toml::from_str(
            "train = [\"a\"]\ntest = [\"b\"]\n[[blocks]]\nscenario = \"c\"\nsplit = \"train\"\nfrom_s = 0\nto_s = 100\n[[blocks]]\nscenario = \"c\"\nsplit = \"test\"\nfrom_s = 160\nto_s = 300\n",
        )
        .unwrap();
        s.validate().unwrap();
        assert_eq!(s.of("a", 1e6), Some(SplitName::Train));
        assert_eq!(s.of("c", 99.0), Some(SplitName::Train));
        assert_eq!(s.of("c", 120.0), None);
        assert_eq!(s.of("c", 160.0), Some(SplitName::Test));
        assert_eq!(s.of("zzz", 0.0), None);
        assert!(s.contains("c", SplitName::Test) && !s.contains("a", SplitName::Test));
        let p: Split = toml::from_str("train_prefixes = [\"simtrain_\"]\ntest_prefixes = [\"simtest_\"]\n").unwrap();
        p.validate().unwrap();
        assert_eq!(p.of("simtrain_deep_4", 0.0), Some(SplitName::Train));
        assert_eq!(p.of("simtest_open_1", 0.0), Some(SplitName::Test));
        assert_eq!(p.of("sim_open_1", 0.0), None);
        let clash: Split = toml::from_str("train_prefixes = [\"sim\"]\ntest_prefixes = [\"simtest_\"]\n").unwrap();
        assert!(clash.validate().unwrap_err().contains("overlap"));
    }

    #[test]
    fn inconsistent_splits_are_refused() {
        let twice: Split = toml::from_str("train = [\"a\"]\ntest = [\"a\"]\n").unwrap();
        assert!(twice.validate().unwrap_err().contains("two splits"));
        let overlap: Split = toml::from_str("[[blocks]]\nscenario = \"c\"\nsplit = \"train\"\nfrom_s = 0\nto_s = 100\n[[blocks]]\nscenario = \"c\"\nsplit = \"test\"\nfrom_s = 50\nto_s = 300\n").unwrap();
        assert!(overlap.validate().unwrap_err().contains("overlap"));
    }
}
