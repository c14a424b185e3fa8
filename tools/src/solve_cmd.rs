//! `dlepvt solve`: DLE-PVT positions for a user's own recording. The input is a scenario
//! manifest, or a rover file (RINEX observations or a u-blox log) with optional navigation
//! files and base; the engine is the co-processor's (the same epoch driver, tokens, network
//! and solver, `--precision integer` its integer kernels). Per input it writes `<name>.pos`
//! (RTKLIB), `<name>.csv` (every epoch), `<name>.nmea` (GGA, RMC, GSA, GST), `<name>.geojson`
//! and `<name>.kml` (timed tracks), and with `--satellites` `<name>-satellites.csv`; then a
//! summary, with the differences to the receiver's own fixes (u-blox NAV-PVT / NAV-SOL) and
//! the errors against truth where the input has them.

use crate::eval_cmd::PrecisionArg;
use crate::prepared::RunDir;
use crate::trajectory::{geojson, kml, Track};
use anyhow::{bail, Context};
use clap::Args;
use host_gnss::calibration::{Inflation, Uncertainty, UNCERTAINTY_FILE};
use host_gnss::comparison::{engine_config, evaluate, Setup};
use host_gnss::dle_run::{EpochFixes, ScenarioEval};
use host_gnss::evaluation::error_stats;
use host_gnss::initial_fix_run::PositionError;
use host_gnss::output::evaluation_pos_text;
use host_gnss::scenario::{load_manifest, load_scenario, BaseSpec, Category, Manifest, Scenario};
use host_gnss::solve_output::{epochs_csv_text, nmea_text, receiver_differences, satellites_csv_text};
use host_gnss::split::{Split, SplitName};
use indicatif::{ProgressBar, ProgressStyle};
use shared_model::fix::solver::Solution;
use shared_model::learned::inference::blob::Blob;
use std::path::{Path, PathBuf};

/// Arguments of `dlepvt solve`.
#[derive(Args)]
#[command(after_help = "Examples:\n  \
    dlepvt solve --model runs/sprvo-full data/smartloc_berlin_excerpt/scenario.toml\n  \
    dlepvt solve --model runs/sprvo-full --rover my_drive.ubx\n  \
    dlepvt solve --model runs/sprvo-full --rover rover.obs --nav brdc.nav --base base.obs --base-xyz=-2430697.6,-4704189.1,3544329.1\n  \
    dlepvt solve --model runs/sprvo-full --rover rover.ubx --base base.rtcm3    (base position from its 1005/1006)\n\n\
    A u-blox log needs RXM-RAWX and RXM-SFRBX output enabled on the receiver; its GPS subframes give the\n  \
    GPS ephemerides, other constellations need --nav files (RINEX, or an RTCM 3 log with 1019/1020/1042/1046).\n  \
    The summary compares the fixes with the receiver's own (NAV-PVT / NAV-SOL in the log) and with truth (manifests).")]
pub struct SolveArgs {
    /// Trained run folder (its model.dleb and calibrated uncertainty.json) or a weights blob
    /// file (.dleb; an uncertainty.json beside it is used).
    #[arg(long)]
    model: PathBuf,
    /// Scenario manifests (TOML) to solve; or give --rover instead.
    #[arg(required_unless_present = "rover", conflicts_with = "rover")]
    manifests: Vec<PathBuf>,
    /// Rover observations: RINEX 2/3 (plain or gzip) or a u-blox log (.ubx, .ubx.gz).
    #[arg(long)]
    rover: Option<PathBuf>,
    /// Navigation: RINEX navigation files or RTCM 3 logs (their ephemerides); optional for a
    /// u-blox log, whose GPS subframes give the GPS ephemerides.
    #[arg(long = "nav", requires = "rover")]
    navigation: Vec<PathBuf>,
    /// Base observations for single differencing: RINEX, a u-blox log or an RTCM 3 log
    /// (.rtcm, .rtcm3).
    #[arg(long, requires = "rover")]
    base: Option<PathBuf>,
    /// The base's ECEF position X,Y,Z (m); otherwise the position the base log states (u-blox
    /// NAV-SVIN survey-in, RTCM 1005/1006).
    #[arg(long, requires = "base", value_name = "X,Y,Z", value_delimiter = ',', allow_negative_numbers = true)]
    base_xyz: Option<Vec<f64>>,
    /// Name of the outputs for --rover (default: the rover file's name).
    #[arg(long, requires = "rover")]
    name: Option<String>,
    /// Network precision: the f32 reference or the firmware's integer kernels.
    #[arg(long, value_enum, default_value = "integer")]
    precision: PrecisionArg,
    /// Plain (non-robust) MAPA.
    #[arg(long)]
    plain: bool,
    /// Also write <name>-satellites.csv: each satellite's correction and σ per epoch.
    #[arg(long)]
    satellites: bool,
    /// Output folder.
    #[arg(long, default_value = "out/solve")]
    out: PathBuf,
}

/// The weights, the covariance factor and the method's name of `--model`.
struct Model {
    blob: Vec<u8>,
    path: PathBuf,
    inflation: Inflation,
    method: String,
}

fn load_model(path: &Path) -> anyhow::Result<Model> {
    if path.is_dir() {
        let run = RunDir::open(path)?;
        return Ok(Model {
            blob: run.read_blob()?,
            path: run.blob_path(),
            inflation: run.uncertainty.as_ref().map_or(Inflation::NONE, |u| u.covariance_inflation),
            method: run.method(),
        });
    }
    let blob = std::fs::read(path).with_context(|| format!("cannot read the model {}", path.display()))?;
    let beside = path.with_file_name(UNCERTAINTY_FILE);
    let inflation = match std::fs::read_to_string(&beside) {
        Ok(text) => serde_json::from_str::<Uncertainty>(&text).with_context(|| beside.display().to_string())?.covariance_inflation,
        Err(_) => Inflation::NONE,
    };
    Ok(Model { blob, path: path.to_path_buf(), inflation, method: "DLE-PVT".into() })
}

impl SolveArgs {
    /// The scenarios to solve: the manifests, or the one the --rover arguments describe.
    fn scenarios(&self) -> anyhow::Result<Vec<Scenario>> {
        let Some(rover) = &self.rover else {
            return self.manifests.iter().map(|p| load_scenario(p).with_context(|| format!("cannot load scenario {}", p.display()))).collect();
        };
        let name = self.name.clone().unwrap_or_else(|| {
            let file = rover.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "solve".into());
            file.trim_end_matches(".gz").rsplit_once('.').map_or(file.clone(), |(stem, _)| stem.to_string())
        });
        if let Some(xyz) = self.base_xyz.as_ref().filter(|v| v.len() != 3) {
            bail!("--base-xyz needs three coordinates X,Y,Z (m), got {}", xyz.len());
        }
        let manifest = Manifest {
            name,
            category: Category::InDistribution,
            description: String::new(),
            rover: rover.clone(),
            navigation: self.navigation.clone(),
            base: self.base.as_ref().map(|b| BaseSpec {
                observations: b.clone(),
                position_ecef: self.base_xyz.as_ref().map(|v| [v[0], v[1], v[2]]),
                position_llh: None,
                position_file: None,
            }),
            truth: None,
            undifferenced: false,
        };
        // Paths are taken as given (relative to the working folder).
        Ok(vec![load_manifest(manifest, Path::new("command line"))?])
    }
}

fn stats_text(label: &str, errors: &[PositionError]) -> String {
    let of = |component: fn(&PositionError) -> f64| error_stats(&errors.iter().map(component).collect::<Vec<_>>());
    match (of(|e| e.horizontal), of(|e| e.vertical)) {
        (Some(h), Some(v)) => {
            format!("{label}: {} epochs, horizontal p50 {:.2} m p95 {:.2} m, vertical p50 {:.2} m p95 {:.2} m", errors.len(), h.p50, h.p95, v.p50, v.p95)
        }
        _ => format!("{label}: no epoch to compare"),
    }
}

/// Picks one of an epoch's fixes.
type Pick = fn(&EpochFixes) -> Option<Solution>;

fn pick_dle(f: &EpochFixes) -> Option<Solution> {
    f.dle
}

fn pick_reference(f: &EpochFixes) -> Option<Solution> {
    f.reference_fit
}

fn pick_initial(f: &EpochFixes) -> Option<Solution> {
    f.initial
}

fn write(path: PathBuf, text: &str) -> anyhow::Result<()> {
    std::fs::write(&path, text).with_context(|| format!("cannot write {}", path.display()))
}

/// Writes every output file of one solved scenario.
fn write_outputs(out: &Path, s: &ScenarioEval, model: &Model, satellites: bool) -> anyhow::Result<()> {
    let name = &s.name;
    let inflation = model.inflation.of(s.mode);
    write(out.join(format!("{name}.pos")), &evaluation_pos_text(s, &format!("dlepvt solve ({})", model.method), false, inflation))?;
    write(out.join(format!("{name}.csv")), &epochs_csv_text(s, inflation))?;
    write(out.join(format!("{name}.nmea")), &nmea_text(s, inflation))?;
    let track = Track { name: format!("{} {name}", model.method), points: s.epochs.iter().filter_map(|e| Some((e.tag, e.fixes.dle?.pos))).collect() };
    write(out.join(format!("{name}.geojson")), &geojson(std::slice::from_ref(&track)))?;
    write(out.join(format!("{name}.kml")), &kml(name, &[track]))?;
    if satellites {
        write(out.join(format!("{name}-satellites.csv")), &satellites_csv_text(s))?;
    }
    Ok(())
}

/// Runs the subcommand.
pub fn run(args: &SolveArgs) -> anyhow::Result<()> {
    let model = load_model(&args.model)?;
    let blob = Blob::parse(&model.blob).map_err(|e| anyhow::anyhow!("{}: not a usable weights blob: {e}", model.path.display()))?;
    let scenarios = args.scenarios()?;
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    // Every epoch of every input is solved: one test block over all of them.
    let split = Split { test: scenarios.iter().map(|s| s.manifest.name.clone()).collect(), ..Split::default() };
    let total: usize = scenarios.iter().map(|s| s.rover.epochs.len()).sum();
    let bar = ProgressBar::new(total as u64);
    bar.set_style(ProgressStyle::with_template("solving [{bar:40}] {pos}/{len} epochs {per_sec} eta {eta}").unwrap_or_else(|_| ProgressStyle::default_bar()));
    let setup = Setup { split: &split, which: SplitName::Test, precision: args.precision.precision(), config: engine_config(args.plain) };
    let evaluation = evaluate(model.method.clone(), blob, &scenarios, setup, &mut || bar.inc(1));
    bar.finish_and_clear();
    for (scenario, s) in scenarios.iter().zip(&evaluation.scenarios) {
        let fixes = s.epochs.iter().filter(|e| e.fixes.dle.is_some()).count();
        if s.epochs.is_empty() {
            bail!("{}: no epoch to solve", scenario.manifest_path.display());
        }
        write_outputs(&args.out, s, &model, args.satellites)?;
        let mode = if s.mode == shared_model::fix::initial::Mode::SingleDifferenced { "SD" } else { "UD" };
        println!(
            "{}: {mode}, {} epochs, {fixes} DLE-PVT fixes ({:.1} %), covariance × {}",
            s.name,
            s.epochs.len(),
            100.0 * fixes as f64 / s.epochs.len() as f64,
            model.inflation.of(s.mode)
        );
        if !scenario.receiver_fixes.is_empty() {
            for (label, which) in [("DLE-PVT", pick_dle as Pick), ("reference fit (MAPA without the network)", pick_reference), ("initial WLS", pick_initial)] {
                println!("  {}", stats_text(&format!("{label} − receiver's own fix"), &receiver_differences(s, &scenario.receiver_fixes, which)));
            }
        }
        let errors: Vec<PositionError> = s.epochs.iter().filter_map(|e| e.dle).collect();
        if !errors.is_empty() {
            println!("  {}", stats_text("DLE-PVT − truth", &errors));
        }
    }
    println!("solutions written to {} (.pos, .csv, .nmea, .geojson, .kml)", args.out.display());
    Ok(())
}
