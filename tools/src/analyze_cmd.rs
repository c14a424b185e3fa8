//! `dlepvt analyze`: what the network's outputs follow, per method, over the epochs of the
//! chosen split: the correlation of the predicted correction and log σ with every input
//! feature, with `--data` (prepared datasets, whose labels are the reference multipath) the
//! weighted range residual error per multipath bin, and with `--attention` the mean attention
//! per layer in a relative sky plot.

use crate::eval_cmd::{evaluate_run, load_scenarios, Selection};
use crate::prepared::{read_prepared, RunDir};
use anyhow::Context;
use clap::Args;
use host_gnss::analysis::{feature_correlations, weighted_residuals, AttentionSky, ATTENTION_LAYERS, SKY_AZIMUTH_BINS};
use host_gnss::comparison::{engine_config, Precision};
use host_gnss::dle_run::ScenarioEval;
use host_gnss::split::read_split;
use shared_model::learned::inference::blob::Blob;
use shared_model::learned::inference::reference::{forward_observed, Scratch};
use shared_model::learned::inference::OUTPUTS;
use shared_model::learned::window::{Window, WINDOW};
use std::collections::{BTreeMap, HashMap};

/// Arguments of `dlepvt analyze`.
#[derive(Args)]
pub struct AnalyzeArgs {
    #[command(flatten)]
    selection: Selection,
    /// Prepared data (`dlepvt prepare`) of the scenarios: adds the weighted residual error per
    /// reference-multipath bin.
    #[arg(long)]
    data: Option<std::path::PathBuf>,
    /// Also the mean attention per layer (heads averaged, f32 network) by elevation of the
    /// attending token and azimuth between attending and attended token, over the windows of
    /// the evaluated epochs.
    #[arg(long)]
    attention: bool,
}

/// The attention sky of one run over the windows its evaluation saw (the epochs' tokens
/// pushed in order, as the engine's window takes them).
fn attention_sky(blob: &Blob<'_>, scenarios: &[ScenarioEval]) -> anyhow::Result<AttentionSky> {
    let mut sky = AttentionSky::default();
    let (mut scratch, mut head) = (Box::new(Scratch::new()), Box::new([[0.0f32; OUTPUTS]; WINDOW]));
    let stats = blob.feature_stats();
    for s in scenarios {
        let mut window = Window::new();
        for epoch in &s.epochs {
            let taken = epoch.tokens.iter().filter(|t| window.push(t.token)).count();
            if taken == 0 {
                continue;
            }
            sky.set_window(window.tokens());
            forward_observed(blob, &window.tensors(&stats), 0, &mut scratch, &mut head, &mut sky).map_err(|e| anyhow::anyhow!("{e}"))?;
        }
    }
    Ok(sky)
}

/// Names of the attention layers in compute order.
const LAYER_NAMES: [&str; ATTENTION_LAYERS] =
    ["encoder 1", "encoder 2", "encoder 3", "encoder 4", "decoder 1 self", "decoder 1 cross", "decoder 2 self", "decoder 2 cross"];

/// Key of a token: scenario, rover time tag (raw bits), satellite.
type TokenKey = (String, i32, u64, shared_model::gnss::satellite::SatId);

/// Runs the subcommand.
pub fn run(analyze: &AnalyzeArgs) -> anyhow::Result<()> {
    let args = &analyze.selection;
    let split = read_split(&args.split)?;
    let scenarios = load_scenarios(&args.scenarios)?;
    let labels: HashMap<TokenKey, f32> = match &analyze.data {
        None => HashMap::new(),
        Some(dir) => read_prepared(dir)?
            .datasets
            .iter()
            .flat_map(|d| {
                d.tokens.iter().filter_map(|r| Some(((d.scenario.clone(), r.token.time.week(), r.token.time.tow().to_bits(), r.token.sat), r.label?)))
            })
            .collect(),
    };
    let mut json = serde_json::Map::new();
    let mut samples: BTreeMap<String, Vec<_>> = BTreeMap::new();
    let mut labelled: BTreeMap<String, Vec<_>> = BTreeMap::new();
    for path in &args.models {
        let run = RunDir::open_named(path)?;
        let e = evaluate_run(&run, &scenarios, &split, args.on.split(), Precision::F32, engine_config(args.plain), args.threads())?;
        if analyze.attention {
            let bytes = run.read_blob()?;
            let blob = Blob::parse(&bytes).map_err(|err| anyhow::anyhow!("{}: {err}", run.blob_path().display()))?;
            let sky = attention_sky(&blob, &e.scenarios)?;
            println!("\n{}: mean attention relative to uniform (1 = every token alike), heads averaged", e.method);
            let mut layers = Vec::new();
            for (name, cells) in LAYER_NAMES.iter().zip(sky.means()) {
                println!("\n{name}\n");
                println!(
                    "| elevation of the attending token | {} |",
                    (0..SKY_AZIMUTH_BINS).map(|k| format!("Δaz {}–{}°", 30 * k, 30 * k + 30)).collect::<Vec<_>>().join(" | ")
                );
                println!("|---|{}", "---:|".repeat(SKY_AZIMUTH_BINS));
                for (k, row) in cells.iter().enumerate() {
                    println!(
                        "| {}–{}° | {} |",
                        15 * k,
                        15 * k + 15,
                        row.iter().map(|v| v.map_or("-".into(), |x| format!("{x:.2}"))).collect::<Vec<_>>().join(" | ")
                    );
                }
                layers.push(serde_json::json!({"layer": name, "elevation_bins_deg": 15, "azimuth_bins_deg": 30, "mean_relative_attention": cells}));
            }
            json.insert(format!("{} attention sky", e.method), serde_json::Value::Array(layers));
        }
        for s in &e.scenarios {
            let outputs = s.epochs.iter().flat_map(|x| &x.tokens).filter_map(|t| Some((t.token, t.prediction?)));
            for (token, p) in outputs {
                samples.entry(e.method.clone()).or_default().push((token, p));
                if let Some(label) = labels.get(&(s.name.clone(), token.time.week(), token.time.tow().to_bits(), token.sat)) {
                    labelled.entry(e.method.clone()).or_default().push((*label, p));
                }
            }
        }
    }
    for (method, pooled) in &samples {
        println!("\n{method}: Pearson correlation over {} network tokens\n", pooled.len());
        println!("| feature | with correction | with log σ |");
        println!("|---|---:|---:|");
        let rows = feature_correlations(pooled);
        let f = |v: Option<f64>| v.map_or("-".into(), |x| format!("{x:+.3}"));
        for (name, c, s) in &rows {
            println!("| {name} | {} | {} |", f(*c), f(*s));
        }
        json.insert(method.clone(), serde_json::json!({"tokens": pooled.len(), "rows": rows.iter().map(|(n, c, s)| serde_json::json!({"feature": n, "correction": c, "log_sigma": s})).collect::<Vec<_>>()}));
    }
    for (method, pooled) in &labelled {
        println!("\n{method}: weighted residual error (label − correction) / σ over {} labelled network tokens\n", pooled.len());
        println!("| reference multipath, absolute (m) | tokens | p5 | p25 | p50 | p75 | p95 |");
        println!("|---|---:|---:|---:|---:|---:|---:|");
        let mut low = 0.0;
        let mut bins = Vec::new();
        for b in weighted_residuals(pooled) {
            let [a, q1, m, q3, z] = b.percentiles;
            println!(
                "| {low}–{} | {} | {a:+.2} | {q1:+.2} | {m:+.2} | {q3:+.2} | {z:+.2} |",
                if b.up_to_m.is_finite() { b.up_to_m.to_string() } else { "∞".into() },
                b.tokens
            );
            bins.push(
                serde_json::json!({"from_m": low, "to_m": b.up_to_m.is_finite().then_some(b.up_to_m), "tokens": b.tokens, "p5_p25_p50_p75_p95": b.percentiles}),
            );
            low = b.up_to_m;
        }
        json.insert(format!("{method} weighted residuals"), serde_json::Value::Array(bins));
    }
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&json)?).with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(())
}
