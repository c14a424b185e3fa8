//! `dlepvt simulate`: a complete simulated scenario (RINEX rover + base, navigation, truth,
//! manifest) from a preset, a seed and real broadcast ephemerides.

use anyhow::{bail, Context};
use clap::{Args, ValueEnum};
use host_gnss::rinex::nav::{read_nav, NavData};
use shared_model::gnss::geometry::Geodetic;
use shared_model::gnss::time::GpsTime;
use simulator::generate::{default_start, simulate, Preset, SimConfig};
use simulator::output::write_scenario;
use std::path::PathBuf;

/// Environment presets.
#[derive(Clone, Copy, ValueEnum)]
pub enum PresetArg {
    /// Open sky / highway (in-distribution).
    Open,
    /// Medium urban (slight OOD).
    Medium,
    /// Deep urban canyon (heavy OOD).
    Deep,
}

/// Arguments of `dlepvt simulate`.
#[derive(Args)]
pub struct SimulateArgs {
    /// Environment preset.
    #[arg(long, value_enum)]
    preset: PresetArg,
    /// Random seed: the same seed gives byte-identical files.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Duration (s).
    #[arg(long, default_value_t = 600.0)]
    duration: f64,
    /// Epoch rate (Hz).
    #[arg(long, default_value_t = 1.0)]
    rate: f64,
    /// Output folder (scenario.toml, rover.obs, base.obs, truth.csv, observations_truth.csv, navigation copies).
    #[arg(long)]
    out: PathBuf,
    /// Broadcast navigation files (RINEX) giving the satellites; every constellation in them is simulated.
    #[arg(long, default_value = "data/matrtklib_static_nagoya/base.nav")]
    nav: Vec<PathBuf>,
    /// Start as GPS seconds of week (in the week of the ephemerides); default: median GPS toe.
    #[arg(long)]
    start_tow: Option<f64>,
    /// Latitude of the city (deg).
    #[arg(long, default_value_t = 35.13)]
    lat: f64,
    /// Longitude of the city (deg).
    #[arg(long, default_value_t = 136.98)]
    lon: f64,
    /// Domain randomisation: draw the city (heights up to 240 m, street widths, blocks, glass
    /// facades, trees), the drive's speed and the receiver (correlator spacing, tracking
    /// threshold, NLOS loss) from the seed, on top of the preset; the overrides below still win.
    #[arg(long)]
    randomize: bool,
    /// Override the preset's building heights: minimum and maximum (m).
    #[arg(long, num_args = 2, value_names = ["MIN", "MAX"])]
    building_height: Option<Vec<f64>>,
    /// Override the preset's street width (m).
    #[arg(long)]
    street_width: Option<f64>,
    /// Override the preset's block side (m).
    #[arg(long)]
    block_size: Option<f64>,
    /// Override the preset's share of lots with a building (0..1).
    #[arg(long)]
    fill: Option<f64>,
    /// Override the preset's share of street sides with a row of trees (0..1).
    #[arg(long)]
    trees: Option<f64>,
    /// Override the preset's cruise speed (m/s).
    #[arg(long)]
    speed: Option<f64>,
    /// Distance of the base station from the city (m).
    #[arg(long)]
    base_distance: Option<f64>,
    /// No multipath, no noise, exact atmosphere and orbits, ideal clocks.
    #[arg(long)]
    ideal: bool,
    /// Mark the scenario for UD processing (the base is still simulated and written).
    #[arg(long)]
    ud: bool,
    /// Scenario name (default sim_<preset>_<seed>).
    #[arg(long)]
    name: Option<String>,
}

/// Runs the subcommand.
pub fn run(args: &SimulateArgs) -> anyhow::Result<()> {
    let preset = match args.preset {
        PresetArg::Open => Preset::Open,
        PresetArg::Medium => Preset::Medium,
        PresetArg::Deep => Preset::Deep,
    };
    if !(args.duration > 0.0 && args.rate > 0.0 && args.rate <= 20.0) {
        bail!("--duration must be positive and --rate within ]0, 20] Hz");
    }
    let mut nav = NavData::default();
    for f in &args.nav {
        nav.merge(read_nav(f)?);
    }
    let start = match args.start_tow {
        Some(tow) => {
            let week = default_start(&nav).context("no ephemeris in the navigation files")?.week();
            GpsTime::new(week, tow)
        }
        None => default_start(&nav).context("no ephemeris in the navigation files")?,
    };
    let mut cfg = SimConfig::preset(preset);
    if args.randomize {
        cfg = cfg.randomized(args.seed);
    }
    cfg.duration_s = args.duration;
    cfg.rate_hz = args.rate;
    cfg.origin = Geodetic { lat: args.lat.to_radians(), lon: args.lon.to_radians(), height: 40.0 };
    if let Some(h) = &args.building_height {
        let [lo, hi] = h[..] else { bail!("--building-height takes MIN MAX") };
        if !(0.0 <= lo && lo <= hi) {
            bail!("--building-height: need 0 <= MIN <= MAX");
        }
        cfg.city.height_m = (lo, hi);
    }
    let share = |v: Option<f64>, what: &str| -> anyhow::Result<Option<f64>> {
        match v {
            Some(x) if !(0.0..=1.0).contains(&x) => bail!("--{what} must lie in [0, 1]"),
            other => Ok(other),
        }
    };
    let positive = |v: Option<f64>, what: &str| -> anyhow::Result<Option<f64>> {
        match v {
            Some(x) if x.is_nan() || x <= 0.0 => bail!("--{what} must be positive"),
            other => Ok(other),
        }
    };
    if let Some(v) = positive(args.street_width, "street-width")? {
        cfg.city.street_m = v;
    }
    if let Some(v) = positive(args.block_size, "block-size")? {
        cfg.city.block_m = v;
    }
    if let Some(v) = share(args.fill, "fill")? {
        cfg.city.fill = v;
    }
    if let Some(v) = share(args.trees, "trees")? {
        cfg.city.tree_probability = v;
    }
    if let Some(v) = positive(args.speed, "speed")? {
        cfg.drive.cruise_mps = v;
    }
    if let Some(v) = positive(args.base_distance, "base-distance")? {
        cfg.base_distance_m = v;
    }
    if args.ideal {
        cfg = cfg.ideal();
    }
    let sim = simulate(&cfg, &nav, start, args.seed);
    let name = args.name.clone().unwrap_or_else(|| format!("sim_{}_{}", preset.name(), args.seed));
    let description = format!(
        "simulated {} preset{}, seed {}, {} s at {} Hz{}",
        preset.name(),
        if args.randomize { " randomized" } else { "" },
        args.seed,
        args.duration,
        args.rate,
        if args.ideal { ", ideal" } else { "" }
    );
    let manifest = write_scenario(&args.out, &name, preset.category(), &description, &sim, &args.nav, args.ud)?;
    let kinds = |k| sim.observations.iter().filter(|o| o.rover && o.kind == k).count();
    use simulator::generate::SignalKind::*;
    println!(
        "{name}: {} epochs, {} rover observations ({} direct, {} direct+reflection, {} reflection only, {} diffracted), {} buildings",
        sim.rover.len(),
        sim.observations.iter().filter(|o| o.rover).count(),
        kinds(Direct),
        kinds(DirectAndReflection),
        kinds(ReflectionOnly),
        kinds(Diffracted),
        sim.city.buildings.len()
    );
    println!("manifest: {}", manifest.display());
    Ok(())
}
