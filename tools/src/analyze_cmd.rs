//! `dlepvt analyze`: what the network's outputs follow. For now the correlation of the
//! predicted correction and log σ with every input feature, per method (the analyses issue's
//! part (b)), over the epochs of the chosen split.

use crate::eval_cmd::{engine_config, evaluate_run, load_scenarios, Precision, Selection};
use crate::prepared::RunDir;
use anyhow::Context;
use clap::Args;
use host_trainer::analysis::feature_correlations;
use host_trainer::split::read_split;
use std::collections::BTreeMap;

/// Arguments of `dlepvt analyze`.
#[derive(Args)]
pub struct AnalyzeArgs {
    #[command(flatten)]
    selection: Selection,
}

/// Runs the subcommand.
pub fn run(analyze: &AnalyzeArgs) -> anyhow::Result<()> {
    let args = &analyze.selection;
    let split = read_split(&args.split)?;
    let scenarios = load_scenarios(&args.scenarios)?;
    let mut samples: BTreeMap<&'static str, Vec<_>> = BTreeMap::new();
    for path in &args.models {
        let run = RunDir::open(path)?;
        let e = evaluate_run(&run, &scenarios, &split, args.on.split(), Precision::F32, engine_config(args.plain))?;
        let pooled = samples.entry(e.method).or_default();
        for s in &e.scenarios {
            pooled.extend(s.epochs.iter().flat_map(|x| &x.tokens).filter_map(|t| Some((t.token, t.prediction?))));
        }
    }
    let mut json = serde_json::Map::new();
    for (method, pooled) in &samples {
        println!("\n{method}: Pearson correlation over {} network tokens\n", pooled.len());
        println!("| feature | with correction | with log σ |");
        println!("|---|---:|---:|");
        let rows = feature_correlations(pooled);
        let f = |v: Option<f64>| v.map_or("-".into(), |x| format!("{x:+.3}"));
        for (name, c, s) in &rows {
            println!("| {name} | {} | {} |", f(*c), f(*s));
        }
        json.insert((*method).into(), serde_json::json!({"tokens": pooled.len(), "rows": rows.iter().map(|(n, c, s)| serde_json::json!({"feature": n, "correction": c, "log_sigma": s})).collect::<Vec<_>>()}));
    }
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&json)?).with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(())
}
