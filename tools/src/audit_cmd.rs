//! `dlepvt audit`: the integer network against the f32 reference on the same epochs:
//! per-token correction and σ differences, and the score change per category.

use crate::eval_cmd::{evaluate_run, load_scenarios, Selection};
use crate::prepared::RunDir;
use anyhow::Context;
use clap::Args;
use host_gnss::comparison::{engine_config, paired, Precision, RunEvaluation};
use host_gnss::evaluation::{error_stats, percentile};
use host_gnss::scenario::Category;
use host_gnss::split::read_split;
use std::collections::BTreeMap;

/// Arguments of `dlepvt audit`.
#[derive(Args)]
pub struct AuditArgs {
    #[command(flatten)]
    selection: Selection,
}

/// mean, p99 and max of absolute differences.
fn summary(d: &[f64]) -> serde_json::Value {
    let mean = d.iter().sum::<f64>() / d.len().max(1) as f64;
    serde_json::json!({"mean": mean, "p99": percentile(d, 99.0), "max": d.iter().copied().fold(0.0, f64::max), "tokens": d.len()})
}

fn scores(e: &RunEvaluation) -> BTreeMap<Category, f64> {
    let mut errors: BTreeMap<Category, Vec<f64>> = BTreeMap::new();
    for s in &e.scenarios {
        errors.entry(s.category).or_default().extend(paired(s).map(|(_, d)| d.d3));
    }
    errors.into_iter().filter_map(|(c, v)| Some((c, error_stats(&v)?.score))).collect()
}

/// Runs the subcommand.
pub fn run(audit: &AuditArgs) -> anyhow::Result<()> {
    let args = &audit.selection;
    let split = read_split(&args.split)?;
    let scenarios = load_scenarios(&args.scenarios)?;
    let which = args.on.split();
    let mut report = Vec::new();
    println!("| run | category | tokens | correction difference, mean / p99 / max (m) | σ difference, mean / p99 / max (m) | score f32 (m) | score integer (m) | change |");
    println!("|---|---|---|---|---|---|---|---|");
    for path in &args.models {
        let run = RunDir::open_named(path)?;
        let reference = evaluate_run(&run, &scenarios, &split, which, Precision::F32, engine_config(args.plain), args.threads())?;
        let integer = evaluate_run(&run, &scenarios, &split, which, Precision::Integer, engine_config(args.plain), args.threads())?;
        let mut diffs: BTreeMap<Category, (Vec<f64>, Vec<f64>)> = BTreeMap::new();
        for (a, b) in reference.scenarios.iter().zip(&integer.scenarios) {
            let d = diffs.entry(a.category).or_default();
            for (ea, eb) in a.epochs.iter().zip(&b.epochs) {
                for (ta, tb) in ea.tokens.iter().zip(&eb.tokens) {
                    if let (Some(pa), Some(pb)) = (ta.prediction, tb.prediction) {
                        d.0.push(f64::from((pa.correction_m - pb.correction_m).abs()));
                        d.1.push(f64::from((pa.sigma_m - pb.sigma_m).abs()));
                    }
                }
            }
        }
        let (sf, si) = (scores(&reference), scores(&integer));
        for (category, (dc, ds)) in &diffs {
            let (c, s) = (summary(dc), summary(ds));
            let (a, b) = (sf.get(category).copied().unwrap_or(f64::NAN), si.get(category).copied().unwrap_or(f64::NAN));
            let f = |v: &serde_json::Value, k: &str| v[k].as_f64().map_or("-".into(), |x| format!("{x:.3}"));
            println!(
                "| {} | {} | {} | {} / {} / {} | {} / {} / {} | {a:.3} | {b:.3} | {:+.2} % |",
                path.display(),
                category.manifest_name(),
                dc.len(),
                f(&c, "mean"),
                f(&c, "p99"),
                f(&c, "max"),
                f(&s, "mean"),
                f(&s, "p99"),
                f(&s, "max"),
                100.0 * (b - a) / a
            );
            report.push(serde_json::json!({"run": path.display().to_string(), "category": category.manifest_name(), "correction": c, "sigma": s, "score_f32": a, "score_integer": b}));
        }
    }
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&report)?).with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(())
}
