//! `dlepvt eval`: the paper's Table 5 for our data (`host_gnss::comparison`): every run's
//! engine over the epochs of the chosen split of each scenario, with progress bars, several
//! scenario runs at a time; the tables printed and written as JSON.

use crate::prepared::RunDir;
use anyhow::Context;
use clap::{Args, ValueEnum};
use host_gnss::calibration::{coverage, markdown_uncertainty, Inflation};
use host_gnss::comparison::{
    engine_config, evaluate_scenario, markdown_by_category, markdown_components, markdown_per_scenario, markdown_table, methods, paired, pool, rows, Precision,
    RunEvaluation, Setup,
};
use host_gnss::parallel::{cores, map_in_order};
use host_gnss::scenario::{load_scenario, Scenario};
use host_gnss::split::{read_split, Split, SplitName};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use shared_model::engine::EngineConfig;
use shared_model::learned::inference::blob::Blob;
use std::path::PathBuf;

/// Which forward pass the engine runs.
#[derive(Clone, Copy, PartialEq, Eq, ValueEnum, Debug)]
pub enum PrecisionArg {
    /// The f32 reference kernels.
    F32,
    /// The integer kernels (what the firmware runs).
    Integer,
}

impl PrecisionArg {
    /// The precision it names.
    pub fn precision(self) -> Precision {
        match self {
            PrecisionArg::F32 => Precision::F32,
            PrecisionArg::Integer => Precision::Integer,
        }
    }
}

/// Which split's epochs are evaluated.
#[derive(Clone, Copy, ValueEnum)]
pub enum SplitArg {
    /// Validation (for choices).
    Validation,
    /// Test (for reporting only).
    Test,
}

impl SplitArg {
    /// The split it names.
    pub fn split(self) -> SplitName {
        match self {
            SplitArg::Validation => SplitName::Validation,
            SplitArg::Test => SplitName::Test,
        }
    }
}

/// What `dlepvt eval` and `dlepvt audit` run: models, scenarios, split and MAPA mode.
#[derive(Args)]
pub struct Selection {
    /// Finished SPRVO / FNT runs with an exported model.dleb (several seeds per method pool);
    /// `LABEL=DIR` names a run's method (runs of one label pool); put another option or `--`
    /// between this list and the scenarios.
    #[arg(long, num_args = 1.., required = true)]
    pub models: Vec<PathBuf>,
    /// Scenario manifests; only the epochs the split puts in --on are used.
    #[arg(required = true)]
    pub scenarios: Vec<PathBuf>,
    /// Scenario-level split (TOML).
    #[arg(long, default_value = "config/split.toml")]
    pub split: PathBuf,
    /// Split to use (validation for choices, test for reporting).
    #[arg(long, value_enum, default_value = "test")]
    pub on: SplitArg,
    /// MAPA and reference fit as the paper's plain fit, without the Huber M-estimator
    /// (k = 2) chosen on the validation split.
    #[arg(long)]
    pub plain: bool,
    /// Write the table and every number behind it as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Scenario runs evaluated at a time (default: the machine's cores); the results are the
    /// same for any number.
    #[arg(long)]
    pub threads: Option<usize>,
}

impl Selection {
    /// The thread count asked for, else the machine's cores.
    pub fn threads(&self) -> usize {
        self.threads.unwrap_or_else(cores)
    }
}

/// Arguments of `dlepvt eval`.
#[derive(Args)]
pub struct EvalArgs {
    #[command(flatten)]
    selection: Selection,
    /// Network precision.
    #[arg(long, value_enum, default_value = "f32")]
    precision: PrecisionArg,
    /// Also write every evaluated epoch's fix as an RTKLIB `.pos`, for any scorer to check
    /// the tables: DIR/<run folder>/<scenario>.pos (DLE-PVT of each run) and
    /// DIR/baseline/<scenario>.pos (the reference fit).
    #[arg(long, value_name = "DIR")]
    pos: Option<PathBuf>,
    /// With `--on validation`: choose each run's covariance inflation (per mode, the smallest
    /// factor on the formal covariance times each fit's χ²/dof, where above 1, that puts 95 %
    /// of the horizontal errors inside their 95 % ellipse in every category) and store it in
    /// the run folder as uncertainty.json, which later evaluations, `dlepvt solve` and their
    /// `.pos` files use.
    #[arg(long)]
    calibrate_uncertainty: bool,
}

/// Loads the manifests (with a clear error per file).
pub fn load_scenarios(paths: &[PathBuf]) -> anyhow::Result<Vec<Scenario>> {
    paths.iter().map(|p| load_scenario(p).with_context(|| format!("cannot load scenario {}", p.display()))).collect()
}

/// Runs the engine of `run` (its blob, `precision`) over `scenarios` on up to `threads`
/// threads, with a progress bar.
pub fn evaluate_run(
    run: &RunDir,
    scenarios: &[Scenario],
    split: &Split,
    which: SplitName,
    precision: Precision,
    config: EngineConfig,
    threads: usize,
) -> anyhow::Result<RunEvaluation> {
    let mut evaluations = evaluate_runs(std::slice::from_ref(run), scenarios, split, which, precision, config, threads)?;
    evaluations.pop().ok_or_else(|| anyhow::anyhow!("no evaluation of {}", run.dir.display()))
}

/// [`evaluate_run`] of every run: each run's engine over each scenario, as many at a time as
/// `threads` (a fresh engine each, so the results do not depend on the count); in run order.
pub fn evaluate_runs(
    runs: &[RunDir],
    scenarios: &[Scenario],
    split: &Split,
    which: SplitName,
    precision: Precision,
    config: EngineConfig,
    threads: usize,
) -> anyhow::Result<Vec<RunEvaluation>> {
    let bars = MultiProgress::new();
    let blobs: Vec<Vec<u8>> = runs.iter().map(RunDir::read_blob).collect::<anyhow::Result<_>>()?;
    let mut parsed = Vec::new();
    for (run, bytes) in runs.iter().zip(&blobs) {
        let blob = Blob::parse(bytes).map_err(|e| anyhow::anyhow!("{}: {e}", run.blob_path().display()))?;
        let total: usize = scenarios.iter().map(|s| s.rover.epochs.len()).sum();
        let bar = bars.add(ProgressBar::new(total as u64));
        bar.set_style(ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} epochs {per_sec} eta {eta}").unwrap_or_else(|_| ProgressStyle::default_bar()));
        bar.set_message(format!("{} {:?}", run.dir.display(), precision));
        parsed.push((blob, bar));
    }
    let setup = Setup { split, which, precision, config };
    let pairs: Vec<(usize, &Scenario)> = (0..runs.len()).flat_map(|r| scenarios.iter().map(move |s| (r, s))).collect();
    let mut evaluated = map_in_order(&pairs, threads, |&(r, scenario)| {
        let (blob, bar) = &parsed[r];
        evaluate_scenario(*blob, scenario, setup, &mut || bar.inc(1))
    })
    .into_iter();
    let mut evaluations = Vec::new();
    for (run, (_, bar)) in runs.iter().zip(&parsed) {
        bar.finish_and_clear();
        evaluations.push(RunEvaluation {
            method: run.method(),
            scenarios: evaluated.by_ref().take(scenarios.len()).collect(),
            covariance_inflation: run.uncertainty.as_ref().map_or(Inflation::NONE, |u| u.covariance_inflation),
        });
    }
    Ok(evaluations)
}

/// Runs the subcommand.
pub fn run(eval: &EvalArgs) -> anyhow::Result<()> {
    let args = &eval.selection;
    let split = read_split(&args.split)?;
    let which = args.on.split();
    let scenarios = load_scenarios(&args.scenarios)?;
    let runs: Vec<RunDir> = args.models.iter().map(|m| RunDir::open_named(m)).collect::<anyhow::Result<_>>()?;
    anyhow::ensure!(
        !eval.calibrate_uncertainty || which == SplitName::Validation,
        "--calibrate-uncertainty chooses on validation data only: add --on validation"
    );
    let evaluations = evaluate_runs(&runs, &scenarios, &split, which, eval.precision.precision(), engine_config(args.plain), args.threads())?;
    if eval.calibrate_uncertainty {
        crate::eval_outputs::calibrate(&runs, &evaluations, &args.split)?;
    }
    let rows = rows(&pool(&evaluations));
    print!("{}", markdown_table(&rows));
    println!("\nHorizontal and vertical errors (the same epochs; H in the truth's east-north plane, V = |up|):\n");
    print!("{}", markdown_components(&rows));
    print!("\n{}", markdown_uncertainty(&evaluations));
    let coverage = coverage(&evaluations);
    println!("\nScores per category:\n");
    print!("{}", markdown_by_category(&rows, &methods(&evaluations)));
    println!("\nPer scenario ({which:?} epochs; score in m, runs of a method pooled):\n");
    print!("{}", markdown_per_scenario(&evaluations));
    if let Some(dir) = &eval.pos {
        crate::eval_outputs::write_pos_files(dir, &runs, &evaluations)?;
    }
    if let Some(path) = &args.json {
        let scenario_list: Vec<serde_json::Value> = evaluations.first().map_or(vec![], |e| {
            e.scenarios
                .iter()
                .map(|s| serde_json::json!({"name": s.name, "category": s.category.manifest_name(), "epochs": s.epochs.len(), "paired": paired(s).count()}))
                .collect()
        });
        let json = serde_json::json!({
            "split": format!("{which:?}"),
            "precision": format!("{:?}", eval.precision.precision()),
            "mapa_plain": args.plain,
            "models": args.models.iter().map(|m| m.display().to_string()).collect::<Vec<_>>(),
            "scenarios": scenario_list,
            "rows": rows,
            "coverage": coverage.iter().map(|((category, method), c)| serde_json::json!({"method": method, "category": category.manifest_name(), "coverage": c})).collect::<Vec<_>>(),
        });
        std::fs::write(path, serde_json::to_string_pretty(&json)?).with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(())
}
