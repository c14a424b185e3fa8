//! Methods compared against the reference fit (the paper's Table 5 for our data): a
//! run's engine over the epochs of one split of each scenario, the paired errors pooled per
//! method and category (seeds and scenarios pooled before the percentiles), and the tables.
//! The tables call the reference fit "baseline", the paper's word for it.

use crate::dle_run::{run_dle, ScenarioEval};
use crate::evaluation::error_stats;
use crate::host_kernels::HostKernels;
use crate::initial_fix_run::{InitialFixOptions, PositionError};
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
    /// The factors on the DLE-PVT fixes' formal covariance the run reports with
    /// ([`crate::calibration`]; 1 when it has none).
    pub covariance_inflation: crate::calibration::Inflation,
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
    let scenarios = scenarios.iter().map(|s| evaluate_scenario(blob, s, setup, progress)).collect();
    RunEvaluation { method, scenarios, covariance_inflation: crate::calibration::Inflation::NONE }
}

/// A fresh engine of `blob` (its own workspace) over one scenario as `setup` says; `progress`
/// is called once per rover epoch.
pub fn evaluate_scenario(blob: Blob<'_>, scenario: &Scenario, setup: Setup<'_>, progress: &mut dyn FnMut()) -> ScenarioEval {
    let Setup { split, which, precision, config } = setup;
    let opts = InitialFixOptions::default();
    match precision {
        Precision::F32 => run_dle(scenario, split, which, Engine::new(blob, &mut Box::new(Workspace::new(F32Network::new())), config), &opts, progress),
        Precision::Integer => {
            let network = IntegerNetwork::<HostKernels>::with_kernel();
            run_dle(scenario, split, which, Engine::new(blob, &mut Box::new(Workspace::new(network)), config), &opts, progress)
        }
    }
}

/// Paired errors (epochs where both the baseline and DLE-PVT have a fix and truth exists)
/// of one scenario evaluation.
pub fn paired(s: &ScenarioEval) -> impl Iterator<Item = (PositionError, PositionError)> + '_ {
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
    /// Horizontal error: p50, p95 and score (m).
    pub horizontal: [f64; 3],
    /// Vertical error (absolute up component): p50, p95 and score (m).
    pub vertical: [f64; 3],
}

/// The row of `errors`; `None` when there are none.
fn row(method: &str, category: Category, runs: usize, tokens: usize, errors: &[PositionError]) -> Option<Row> {
    let of = |component: fn(&PositionError) -> f64| error_stats(&errors.iter().map(component).collect::<Vec<_>>());
    let (d3, h, v) = (of(|e| e.d3)?, of(|e| e.horizontal)?, of(|e| e.vertical)?);
    Some(Row {
        method: method.into(),
        category: category.manifest_name().into(),
        runs,
        epochs: d3.count,
        tokens,
        p50: d3.p50,
        p95: d3.p95,
        score: d3.score,
        horizontal: [h.p50, h.p95, h.score],
        vertical: [v.p50, v.p95, v.score],
    })
}

/// The paired errors per category: the baseline's (from the first run) and each method's,
/// runs and scenarios pooled, with the runs and network tokens behind each method.
pub struct PooledErrors<'a> {
    /// The reference fit's errors per category.
    pub reference_fit: BTreeMap<Category, Vec<PositionError>>,
    /// Per (category, method): errors, runs, network tokens.
    pub methods: BTreeMap<(Category, &'a str), (Vec<PositionError>, usize, usize)>,
}

/// Pools the evaluations' paired errors (see [`PooledErrors`]).
pub fn pool(evaluations: &[RunEvaluation]) -> PooledErrors<'_> {
    let mut methods: BTreeMap<(Category, &str), (Vec<PositionError>, usize, usize)> = BTreeMap::new();
    let mut reference_fit: BTreeMap<Category, Vec<PositionError>> = BTreeMap::new();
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
    rows.extend(pooled.reference_fit.iter().filter_map(|(category, errors)| row("baseline", *category, 1, 0, errors)));
    rows.extend(pooled.methods.iter().filter_map(|((category, method), (errors, n_runs, tokens))| row(method, *category, *n_runs, *tokens, errors)));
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

/// Horizontal and vertical errors of the rows, in Markdown: p50, p95 and score of each, with
/// each method's change of the score against the baseline.
pub fn markdown_components(rows: &[Row]) -> String {
    let mut out = String::from(
        "| method | category | epochs | H p50 (m) | H p95 (m) | H score (m) | vs baseline | V p50 (m) | V p95 (m) | V score (m) | vs baseline |\n|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for r in rows {
        let base = rows.iter().find(|b| b.method == "baseline" && b.category == r.category);
        let change = |score: f64, of: fn(&Row) -> f64| match base {
            Some(b) if r.method != "baseline" => format!("{:+.1} %", 100.0 * (score - of(b)) / of(b)),
            _ => "-".to_string(),
        };
        let ([hp50, hp95, h], [vp50, vp95, v]) = (r.horizontal, r.vertical);
        out += &format!(
            "| {} | {} | {} | {hp50:.2} | {hp95:.2} | {h:.2} | {} | {vp50:.2} | {vp95:.2} | {v:.2} | {} |\n",
            r.method,
            r.category,
            r.epochs,
            change(h, |b| b.horizontal[2]),
            change(v, |b| b.vertical[2])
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
            .map(|m| score(evaluations.iter().filter(|e| e.method == *m).flat_map(|e| paired(&e.scenarios[k]).map(|(_, d)| d.d3)).collect()))
            .collect();
        out += &format!(
            "| {} | {} | {:?} | {} | {} | {} | {} |\n",
            s.name,
            s.category,
            s.mode,
            s.epochs.len(),
            paired(s).count(),
            score(paired(s).map(|(b, _)| b.d3).collect()),
            per_method.join(" | ")
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(method: &str, category: Category, score: f64) -> Row {
        let component = [score / 2.0, score, 0.75 * score];
        Row {
            method: method.into(),
            category: category.manifest_name().into(),
            runs: 1,
            epochs: 10,
            tokens: 0,
            p50: score,
            p95: score,
            score,
            horizontal: component,
            vertical: component.map(|x| x / 2.0),
        }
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
        let components = markdown_components(&rows);
        let lines: Vec<&str> = components.lines().collect();
        assert_eq!(lines[2], "| basis/mixed | heavy_ood | 10 | 7.50 | 15.00 | 11.25 | -25.0 % | 3.75 | 7.50 | 5.62 | -25.0 % |");
        assert_eq!(lines[3], "| baseline | heavy_ood | 10 | 10.00 | 20.00 | 15.00 | - | 5.00 | 10.00 | 7.50 | - |");
    }

    #[test]
    fn rows_give_each_component_its_own_percentiles() {
        let e = |d3: f64, horizontal: f64, vertical: f64| PositionError { d3, horizontal, vertical };
        let errors = [e(5.0, 3.0, 4.0), e(13.0, 12.0, 5.0), e(1.0, 1.0, 0.0)];
        let r = row("SPRVO", Category::HeavyOod, 1, 0, &errors).unwrap();
        assert_eq!((r.epochs, r.p50), (3, 5.0));
        assert_eq!((r.horizontal[0], r.vertical[0]), (3.0, 4.0));
        assert!(r.horizontal[1] > 11.0 && r.vertical[1] > 4.5 && r.vertical[1] <= 5.0);
        assert!(row("SPRVO", Category::HeavyOod, 1, 0, &[]).is_none());
    }
}
