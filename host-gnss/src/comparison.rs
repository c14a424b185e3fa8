//! Methods compared against the reference fit (the paper's Table 5 for our data): a
//! run's engine over the epochs of one split of each scenario, the paired errors pooled per
//! method and category (seeds and scenarios pooled before the percentiles), and the tables.
//! The tables call the reference fit "baseline", the paper's word for it.

use crate::dle_run::{run_dle, ScenarioEval};
use crate::evaluation::{error_stats, ErrorStats};
use crate::initial_fix_run::InitialFixOptions;
use crate::scenario::{Category, Scenario};
use crate::split::{Split, SplitName};
use shared_model::engine::{Engine, EngineConfig, F32Network, IntegerNetwork, Workspace};
use shared_model::fix::solver::Robust;
use shared_model::learned::inference::blob::Blob;
use std::collections::BTreeMap;

/// Which forward pass the engine runs.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub enum Precision {
    /// The f32 reference kernels.
    F32,
    /// The integer kernels (what the firmware runs).
    Integer,
}

/// The engine configuration: the default, or MAPA without the robust estimator.
pub fn engine_config(plain: bool) -> EngineConfig {
    let mut config = EngineConfig::default();
    if plain {
        config.mapa.robust = Robust::Plain;
    }
    config
}

/// The engine's evaluation of every scenario for one run.
pub struct RunEvaluation {
    /// Method name (SPRVO, SSL+FNT, or the run's label).
    pub method: String,
    /// Per scenario.
    pub scenarios: Vec<ScenarioEval>,
}

/// What an evaluation runs: the epochs `split` puts in `which`, the network's precision and
/// the engine's settings.
#[derive(Clone, Copy)]
pub struct Setup<'a> {
    /// The scenario-level split.
    pub split: &'a Split,
    /// The split evaluated.
    pub which: SplitName,
    /// The forward pass.
    pub precision: Precision,
    /// MAPA and the reference fit.
    pub config: EngineConfig,
}

/// The engine of `blob` over `scenarios` as `setup` says, as `method`; `progress` is called
/// once per rover epoch.
pub fn evaluate(method: String, blob: Blob<'_>, scenarios: &[Scenario], setup: Setup<'_>, progress: &mut dyn FnMut()) -> RunEvaluation {
    let Setup { split, which, precision, config } = setup;
    let opts = InitialFixOptions::default();
    let mut out = Vec::new();
    let (mut f32_work, mut integer_work) = (Box::new(Workspace::new(F32Network::new())), Box::new(Workspace::new(IntegerNetwork::new())));
    for s in scenarios {
        out.push(match precision {
            Precision::F32 => run_dle(s, split, which, Engine::new(blob, &mut f32_work, config), &opts, progress),
            Precision::Integer => run_dle(s, split, which, Engine::new(blob, &mut integer_work, config), &opts, progress),
        });
    }
    RunEvaluation { method, scenarios: out }
}

/// Paired errors (epochs where both the baseline and DLE-PVT have a fix and truth exists)
/// of one scenario evaluation.
pub fn paired(s: &ScenarioEval) -> impl Iterator<Item = (f64, f64)> + '_ {
    s.epochs.iter().filter_map(|e| Some((e.reference_fit?, e.dle?)))
}

/// One row of the table: a method in a category.
#[derive(serde::Serialize)]
pub struct Row {
    /// Method (baseline, SPRVO, SSL+FNT).
    pub method: String,
    /// Category (manifest name).
    pub category: String,
    /// Runs (seeds) pooled.
    pub runs: usize,
    /// Epochs behind the percentiles.
    pub epochs: usize,
    /// Network tokens behind them.
    pub tokens: usize,
    /// Median 3D error (m).
    pub p50: f64,
    /// 95th percentile (m).
    pub p95: f64,
    /// Score, mean of p50 and p95 (m).
    pub score: f64,
}

fn row(method: &str, category: Category, runs: usize, tokens: usize, stats: ErrorStats) -> Row {
    Row {
        method: method.into(),
        category: category.manifest_name().into(),
        runs,
        epochs: stats.count,
        tokens,
        p50: stats.p50,
        p95: stats.p95,
        score: stats.score,
    }
}

/// The paired errors per category: the baseline's (from the first run) and each method's,
/// runs and scenarios pooled, with the runs and network tokens behind each method.
pub struct PooledErrors<'a> {
    /// Baseline errors per category.
    pub reference_fit: BTreeMap<Category, Vec<f64>>,
    /// Per (category, method): errors, runs, network tokens.
    pub methods: BTreeMap<(Category, &'a str), (Vec<f64>, usize, usize)>,
}

/// Pools the evaluations' paired errors (see [`PooledErrors`]).
pub fn pool(evaluations: &[RunEvaluation]) -> PooledErrors<'_> {
    let mut methods: BTreeMap<(Category, &str), (Vec<f64>, usize, usize)> = BTreeMap::new();
    let mut reference_fit: BTreeMap<Category, Vec<f64>> = BTreeMap::new();
    for (k, e) in evaluations.iter().enumerate() {
        for s in &e.scenarios {
            let entry = methods.entry((s.category, e.method.as_str())).or_default();
            entry.0.extend(paired(s).map(|(_, d)| d));
            entry.2 += s.epochs.iter().flat_map(|x| &x.tokens).filter(|t| t.prediction.is_some()).count();
            if k == 0 {
                reference_fit.entry(s.category).or_default().extend(paired(s).map(|(b, _)| b));
            }
        }
    }
    for ((_, method), entry) in methods.iter_mut() {
        entry.1 = evaluations.iter().filter(|e| e.method == *method).count();
    }
    PooledErrors { reference_fit, methods }
}

/// The table's rows, baseline first in each category.
pub fn rows(pooled: &PooledErrors<'_>) -> Vec<Row> {
    let mut rows = Vec::new();
    for (category, errors) in &pooled.reference_fit {
        if let Some(s) = error_stats(errors) {
            rows.push(row("baseline", *category, 1, 0, s));
        }
    }
    for ((category, method), (errors, n_runs, tokens)) in &pooled.methods {
        if let Some(s) = error_stats(errors) {
            rows.push(row(method, *category, *n_runs, *tokens, s));
        }
    }
    rows.sort_by_key(|r| (r.category.clone(), r.method != "baseline", r.method.clone()));
    rows
}

/// The table in Markdown, with each method's change against the baseline.
pub fn markdown_table(rows: &[Row]) -> String {
    let mut out = String::from(
        "| method | category | runs | epochs | network tokens | p50 (m) | p95 (m) | score (m) | vs baseline |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let base = rows.iter().find(|b| b.method == "baseline" && b.category == r.category).map_or(f64::NAN, |b| b.score);
        let change = if r.method == "baseline" { "-".to_string() } else { format!("{:+.1} %", 100.0 * (r.score - base) / base) };
        out += &format!(
            "| {} | {} | {} | {} | {} | {:.2} | {:.2} | {:.2} | {} |\n",
            r.method, r.category, r.runs, r.epochs, r.tokens, r.p50, r.p95, r.score, change
        );
    }
    out
}

/// The scores in the paper's table layout: a row for the baseline, then one per method in
/// the order of `methods`, a column per category, each cell the score (m) and its change
/// against the baseline.
pub fn markdown_by_category(rows: &[Row], methods: &[&str]) -> String {
    let categories: Vec<Category> = [Category::InDistribution, Category::SlightOod, Category::HeavyOod]
        .into_iter()
        .filter(|c| rows.iter().any(|r| r.category == c.manifest_name()))
        .collect();
    let mut out = format!(
        "| method | {} |\n|---|{}\n",
        categories.iter().map(|c| format!("{c} score (m)")).collect::<Vec<_>>().join(" | "),
        "---:|".repeat(categories.len())
    );
    for &m in std::iter::once(&"baseline").chain(methods) {
        let cells: Vec<String> = categories
            .iter()
            .map(|c| {
                let find = |method: &str| rows.iter().find(|r| r.method == method && r.category == c.manifest_name()).map(|r| r.score);
                match (find(m), find("baseline")) {
                    (Some(score), Some(base)) if m != "baseline" => format!("{score:.2} ({:+.1} %)", 100.0 * (score - base) / base),
                    (Some(score), _) => format!("{score:.2}"),
                    (None, _) => "-".to_string(),
                }
            })
            .collect();
        out += &format!("| {m} | {} |\n", cells.join(" | "));
    }
    out
}

/// The methods of the evaluations, in order of first appearance.
pub fn methods(evaluations: &[RunEvaluation]) -> Vec<&str> {
    evaluations.iter().map(|e| e.method.as_str()).fold(Vec::new(), |mut v, m| {
        if !v.contains(&m) {
            v.push(m);
        }
        v
    })
}

/// Per scenario: epochs in the split, paired epochs and the score of the baseline and of
/// each method (its runs pooled), in Markdown.
pub fn markdown_per_scenario(evaluations: &[RunEvaluation]) -> String {
    let methods = methods(evaluations);
    let mut out = format!(
        "| scenario | category | mode | epochs in split | paired | baseline | {} |\n|---|---|---|---|---|---|{}\n",
        methods.join(" | "),
        "---|".repeat(methods.len())
    );
    for (k, s) in evaluations.first().map_or(&[][..], |e| &e.scenarios[..]).iter().enumerate() {
        let score = |v: Vec<f64>| error_stats(&v).map_or("-".to_string(), |x| format!("{:.2}", x.score));
        let per_method: Vec<String> = methods
            .iter()
            .map(|m| score(evaluations.iter().filter(|e| e.method == *m).flat_map(|e| paired(&e.scenarios[k]).map(|(_, d)| d)).collect()))
            .collect();
        out += &format!(
            "| {} | {} | {:?} | {} | {} | {} | {} |\n",
            s.name,
            s.category,
            s.mode,
            s.epochs.len(),
            paired(s).count(),
            score(paired(s).map(|(b, _)| b).collect()),
            per_method.join(" | ")
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(method: &str, category: Category, score: f64) -> Row {
        Row { method: method.into(), category: category.manifest_name().into(), runs: 1, epochs: 10, tokens: 0, p50: score, p95: score, score }
    }

    #[test]
    fn scores_per_category_in_the_papers_layout() {
        let rows = vec![
            at("basis/mixed", Category::HeavyOod, 15.0),
            at("baseline", Category::HeavyOod, 20.0),
            at("baseline", Category::InDistribution, 2.0),
            at("basis/mixed", Category::InDistribution, 2.5),
        ];
        let table = markdown_by_category(&rows, &["basis/mixed"]);
        let lines: Vec<&str> = table.lines().collect();
        assert_eq!(lines[0], format!("| method | {} score (m) | {} score (m) |", Category::InDistribution, Category::HeavyOod));
        assert_eq!(lines[2], "| baseline | 2.00 | 20.00 |");
        assert_eq!(lines[3], "| basis/mixed | 2.50 (+25.0 %) | 15.00 (-25.0 %) |");
        assert_eq!(lines.len(), 4);
    }
}
