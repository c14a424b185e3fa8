//! `dlepvt bench`: speed measurements for docs/RESULTS.md.

use clap::Args;
use host_gnss::initial_fix_run::{run_initial_fix, InitialFixOptions};
use host_gnss::scenario::load_scenario;
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `dlepvt bench`.
#[derive(Args)]
pub struct BenchArgs {
    /// Scenario manifests to time (ingest, initial fix, feature extraction).
    manifests: Vec<PathBuf>,
    /// Also time the simulator: one hour of 1 Hz deep-urban drive, generated and written.
    #[arg(long)]
    simulate: bool,
    /// Also time training steps of the default model on the default backend (flex): random
    /// full windows, batch `--batch`, `--steps` steps after 3 warm-up steps.
    #[arg(long)]
    train: bool,
    /// Sequences per training batch for `--train`.
    #[arg(long, default_value_t = 64)]
    batch: usize,
    /// Route of the `--train` steps: `sprvo` (Laplace loss) or `ssl` (JEPA + VICReg).
    #[arg(long, value_enum, default_value = "sprvo")]
    route: crate::train_cmd::RouteArg,
    /// Worker threads per training batch for `--train` (default: config/train.toml's).
    #[arg(long)]
    workers: Option<usize>,
    /// Timed training steps for `--train`.
    #[arg(long, default_value_t = 30)]
    steps: usize,
    /// Also time inference of this weights blob (`dlepvt export`): f32 and integer passes,
    /// `--steps` × 16 full windows.
    #[arg(long)]
    inference: Option<PathBuf>,
    /// Navigation file for `--simulate`.
    #[arg(long, default_value = "data/matrtklib_static_nagoya/base.nav")]
    nav: PathBuf,
    /// Also time the stream decoders (UBX and RTCM 3 framing, checksums included) on the streams
    /// `dlepvt replay` makes of the first manifest (clean) and on adversarial bytes: sync
    /// sequences every few bytes, each announcing the longest frame the decoder holds.
    #[arg(long)]
    decoders: bool,
    /// Write the adversarial decoder inputs of `--decoders` (1 MiB each) into this directory
    /// and stop (the firmware's instruction counts, `bench/decoder_instructions.sh`, read them).
    #[arg(long, value_name = "DIR")]
    write_attacks: Option<PathBuf>,
    /// Repetitions (the best is reported).
    #[arg(long, default_value_t = 3)]
    repeat: usize,
}

#[derive(Clone, Copy)]
struct Sample {
    ingest: f64,
    /// The epoch driver: initial fixes and tokens.
    initial_fix: f64,
    epochs: usize,
    tokens: u64,
}

/// Times one hour of 1 Hz deep-urban simulation, generation and file writing (best of `repeat`).
fn bench_simulator(args: &BenchArgs) -> anyhow::Result<()> {
    use simulator::generate::{default_start, simulate, Preset, SimConfig};
    let nav = host_gnss::rinex::nav::read_nav(&args.nav)?;
    let start = default_start(&nav).ok_or_else(|| anyhow::anyhow!("no ephemeris in {}", args.nav.display()))?;
    let cfg = SimConfig { duration_s: 3600.0, ..SimConfig::preset(Preset::Deep) };
    let dir = std::env::temp_dir().join(format!("dlepvt-bench-sim-{}", std::process::id()));
    let mut best = (f64::INFINITY, f64::INFINITY, 0usize);
    for seed in 0..args.repeat.max(1) as u64 {
        let t0 = Instant::now();
        let sim = simulate(&cfg, &nav, start, seed);
        let t1 = Instant::now();
        simulator::output::write_scenario(&dir, "bench", Preset::Deep.category(), "benchmark", &sim, std::slice::from_ref(&args.nav), false)?;
        let t2 = Instant::now();
        let (g, w) = ((t1 - t0).as_secs_f64(), (t2 - t1).as_secs_f64());
        if g + w < best.0 + best.1 {
            best = (g, w, sim.observations.len());
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    println!("| simulator: 1 h deep urban at 1 Hz | generation (s) | writing files (s) | total (s) | observations |");
    println!("|---|---:|---:|---:|---:|");
    println!("| seed best of {} | {:.2} | {:.2} | {:.2} | {} |", args.repeat.max(1), best.0, best.1, best.0 + best.1, best.2);
    Ok(())
}

/// A full window of deterministic pseudo-random standardized features (seed `k`).
fn random_window(k: usize) -> shared_model::learned::window::WindowTensors {
    use shared_model::learned::window::{WindowTensors, WINDOW};
    let mut rng = host_gnss::rng::Rng::new(k as u64 + 1);
    let mut r = || rng.gauss() as f32;
    WindowTensors {
        len: WINDOW,
        valid: [true; WINDOW],
        constellation: std::array::from_fn(|i| ((i + k) % 4) as u8),
        satellite: std::array::from_fn(|i| ((i * 7 + k) % WINDOW) as u8),
        time: std::array::from_fn(|_| r()),
        angles: std::array::from_fn(|_| [r(), r(), r(), r()]),
        velocity: std::array::from_fn(|_| [r(), r(), r()]),
        mp: std::array::from_fn(|_| [r(), r(), r(), r(), r()]),
    }
}

/// Windows per second of the f32 and integer passes of `shared-model` on full windows, one core.
fn bench_inference(args: &BenchArgs, path: &std::path::Path) -> anyhow::Result<()> {
    use host_gnss::host_kernels::HostKernels;
    use shared_model::learned::inference::blob::Blob;
    use shared_model::learned::inference::{integer, reference, HeadOutputs, OUTPUTS};
    let bytes = std::fs::read(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let blob = Blob::parse(&bytes).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let windows: Vec<_> = (0..16).map(random_window).collect();
    let mut out: Box<HeadOutputs> = Box::new([[0.0; OUTPUTS]; shared_model::learned::window::WINDOW]);
    let (mut f32_scratch, mut int_scratch) = (Box::new(reference::Scratch::new()), Box::new(integer::IntScratch::new()));
    let n = args.steps.max(1) * windows.len();
    let mut time = |f: &mut dyn FnMut(&shared_model::learned::window::WindowTensors, &mut HeadOutputs)| {
        let mut best = f64::INFINITY;
        for _ in 0..args.repeat.max(1) {
            let t0 = Instant::now();
            for w in windows.iter().cycle().take(n) {
                f(w, &mut out);
            }
            best = best.min(t0.elapsed().as_secs_f64());
        }
        n as f64 / best
    };
    let f32_rate = time(&mut |w, o| {
        let _ = reference::forward(&blob, w, &mut f32_scratch, o);
    });
    let int_rate = time(&mut |w, o| {
        let _ = integer::forward(&blob, w, &mut int_scratch, o);
    });
    let host_rate = time(&mut |w, o| {
        let _ = integer::forward_from_with::<HostKernels>(&blob, w, 0, &mut int_scratch, o);
    });
    let window = shared_model::learned::window::WINDOW;
    println!("shared-model f32 reference, full {window}-token windows, one core: {f32_rate:.1} windows/s");
    println!("shared-model integer, reference dot kernel, full {window}-token windows, one core: {int_rate:.1} windows/s");
    println!("shared-model integer, host kernels (host_gnss::host_kernels), full {window}-token windows, one core: {host_rate:.1} windows/s");
    Ok(())
}

/// Training tokens per second of the default model and training step (`--route`, AdamW, the
/// default configuration's workers) on random full windows (SSL: the sky spread over
/// azimuth and elevation, so that the sector masks take about a fifth of the tokens).
fn bench_training(args: &BenchArgs) -> anyhow::Result<()> {
    use host_trainer::batch::Sequence;
    use host_trainer::config::TrainConfig;
    use host_trainer::network::DleModel;
    use host_trainer::train::{step_gradients, Route};
    use shared_model::learned::window::WINDOW;
    let device = burn::prelude::Device::flex().autodiff();
    let mut cfg = TrainConfig::paper();
    cfg.workers = args.workers.unwrap_or(cfg.workers);
    let route = args.route.route();
    let mut model = match route {
        Route::Ssl => DleModel::self_supervised(&cfg.model, &device),
        _ => DleModel::supervised(&cfg.model, &device),
    };
    let mut optim = burn::optim::AdamWConfig::new().with_weight_decay(0.01).init();
    let sky = |k: usize, i: usize| (((k * 37 + i * 101) % 360) as f32, ((k * 13 + i * 7) % 90) as f32);
    let sequences: Vec<Sequence> = (0..args.batch)
        .map(|k| Sequence {
            tensors: random_window(k),
            target: std::array::from_fn(|i| random_window(k + 1).time[i]),
            labelled: [true; WINDOW],
            az_el: std::array::from_fn(|i| sky(k, i)),
        })
        .collect();
    let refs: Vec<&Sequence> = sequences.iter().collect();
    let mut rng = host_gnss::rng::Rng::new(1);
    let mut step = |model: DleModel| -> anyhow::Result<DleModel> {
        let (_, grads) = step_gradients(route, &cfg, &model, &refs, &mut rng, 1, &device)?;
        Ok(optim.step(3e-4, model, grads))
    };
    for _ in 0..3 {
        model = step(model)?;
    }
    let t0 = Instant::now();
    for _ in 0..args.steps {
        model = step(model)?;
    }
    let elapsed = t0.elapsed().as_secs_f64();
    let params = burn::module::Module::num_params(&model);
    println!(
        "burn 0.22 flex, {:?}, {params} parameters, batch {} x {WINDOW}, {} workers: {:.0} tokens/s",
        route,
        args.batch,
        cfg.workers,
        (args.steps * args.batch * WINDOW) as f64 / elapsed
    );
    Ok(())
}

/// Runs the subcommand on one thread: ingest (reading every file of the manifest) and the
/// epoch driver over every rover epoch (initial fixes and their tokens), best of `repeat`;
/// and the simulator with `--simulate`.
pub fn run(args: &BenchArgs) -> anyhow::Result<()> {
    if args.simulate {
        bench_simulator(args)?;
    }
    if args.train {
        bench_training(args)?;
    }
    if let Some(blob) = &args.inference {
        bench_inference(args, blob)?;
    }
    if let Some(dir) = &args.write_attacks {
        return crate::decoder_bench::write_adversarial_inputs(dir);
    }
    if args.decoders {
        return crate::decoder_bench::run(args.manifests.first().map(PathBuf::as_path), args.repeat);
    }
    if args.manifests.is_empty() {
        return Ok(());
    }
    println!("| scenario | epochs | ingest (s) | initial fixes + tokens (s) | ingest + fixes + tokens (epochs/s) | tokens |");
    println!("|---|---:|---:|---:|---:|---:|");
    for path in &args.manifests {
        let mut best: Option<Sample> = None;
        for _ in 0..args.repeat.max(1) {
            let t0 = Instant::now();
            let scenario = load_scenario(path)?;
            let t1 = Instant::now();
            let run = run_initial_fix(&scenario, &InitialFixOptions::default(), &mut || {});
            let t2 = Instant::now();
            let s = Sample { ingest: (t1 - t0).as_secs_f64(), initial_fix: (t2 - t1).as_secs_f64(), epochs: run.epochs.len(), tokens: run.rule_counts.tokens };
            let better = |b: &Sample| s.ingest + s.initial_fix < b.ingest + b.initial_fix;
            if best.as_ref().is_none_or(better) {
                best = Some(s);
            }
        }
        if let Some(s) = best {
            let name = path.file_stem().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            println!("| {name} | {} | {:.3} | {:.3} | {:.0} | {} |", s.epochs, s.ingest, s.initial_fix, s.epochs as f64 / (s.ingest + s.initial_fix), s.tokens);
        }
    }
    Ok(())
}
