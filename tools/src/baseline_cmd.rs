//! `dlepvt baseline`: the initial WLS of every epoch of each scenario, written as `.pos`, CSV,
//! NMEA and timed GeoJSON / KML tracks (the writers of `dlepvt solve`), and a table of
//! availability and errors.

use crate::trajectory::{write_geojson, write_kml, SpilledTrack};
use anyhow::Context;
use clap::Args;
use host_gnss::initial_fix_run::{for_each_initial_fix, InitialFixOptions, RunSummary, RunTally};
use host_gnss::output::{baseline_pos_header, csv_line, initial_fix_record, pos_line, CSV_HEADER};
use host_gnss::scenario::{open_scenario, ObsSource, OpenScenario};
use host_gnss::solve_output::initial_fix_nmea;
use host_gnss::truth::TruthFile;
use indicatif::{ProgressBar, ProgressStyle};
use shared_model::fix::initial::Mode;
use shared_model::fix::solver::{Robust, SolverConfig};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// Arguments of `dlepvt baseline`.
#[derive(Args)]
pub struct BaselineArgs {
    /// Scenario manifests (TOML). SD mode when a manifest has a [base], UD otherwise.
    #[arg(required = true)]
    manifests: Vec<PathBuf>,
    /// Undifferenced mode even for scenarios with a base station.
    #[arg(long)]
    ud: bool,
    /// Plain WLS (the paper's initial WLS) instead of the Huber-robust WLS.
    #[arg(long)]
    plain: bool,
    /// Huber threshold in robust standard deviations.
    #[arg(long, default_value_t = 2.0)]
    huber_k: f64,
    /// Elevation mask (degrees).
    #[arg(long, default_value_t = 15.0)]
    elevation_mask: f64,
    /// Output folder for <scenario>.pos, .csv, .nmea, .geojson and .kml.
    #[arg(long, default_value = "out/baseline")]
    out: PathBuf,
}

impl BaselineArgs {
    /// The solver and run options these arguments select.
    pub fn options(&self) -> InitialFixOptions {
        let robust = if self.plain { Robust::Plain } else { Robust::Huber { k: self.huber_k } };
        InitialFixOptions {
            force_ud: self.ud,
            solver: SolverConfig { robust, elevation_mask: self.elevation_mask.to_radians(), ..SolverConfig::default() },
            ..InitialFixOptions::default()
        }
    }
}

fn fmt_stat(v: Option<f64>) -> String {
    v.map_or_else(|| "-".into(), |x| format!("{x:.2}"))
}

/// Prints the summary table.
pub fn print_table(rows: &[RunSummary]) {
    println!(
        "{:<36} {:<16} {:>4} {:>7} {:>7} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8}",
        "scenario", "category", "mode", "epochs", "avail%", "3D p50", "3D p95", "3D score", "H p50", "H p95", "H score"
    );
    for r in rows {
        let mode = match r.mode {
            Mode::SingleDifferenced => "SD",
            Mode::Undifferenced => "UD",
        };
        println!(
            "{:<36} {:<16} {:>4} {:>7} {:>7.1} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8}",
            r.name,
            r.category.to_string(),
            mode,
            r.epochs,
            100.0 * r.availability(),
            fmt_stat(r.d3.map(|s| s.p50)),
            fmt_stat(r.d3.map(|s| s.p95)),
            fmt_stat(r.d3.map(|s| s.score)),
            fmt_stat(r.horizontal.map(|s| s.p50)),
            fmt_stat(r.horizontal.map(|s| s.p95)),
            fmt_stat(r.horizontal.map(|s| s.score)),
        );
    }
}

/// Runs the subcommand: each scenario streamed epoch by epoch (a RINEX rover and base read as
/// the fixes are made, every output line written as its epoch is done), so memory does not
/// grow with the drive's length but for the errors kept for the table's percentiles (the track
/// for GeoJSON and KML waits in a file beside the outputs).
pub fn run(args: &BaselineArgs) -> anyhow::Result<()> {
    let opts = args.options();
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    let mut rows = Vec::new();
    for path in &args.manifests {
        rows.push(run_scenario(path, args, &opts)?);
    }
    print_table(&rows);
    println!("solutions written to {}", args.out.display());
    Ok(())
}

/// A buffered output file `<out>/<name>.<extension>`.
struct OutputFile {
    path: PathBuf,
    writer: BufWriter<File>,
}

impl OutputFile {
    fn create(out: &Path, name: &str, extension: &str) -> anyhow::Result<Self> {
        let path = out.join(format!("{name}.{extension}"));
        let file = File::create(&path).with_context(|| format!("cannot write {}", path.display()))?;
        Ok(OutputFile { path, writer: BufWriter::new(file) })
    }

    fn write(&mut self, text: &str) -> anyhow::Result<()> {
        self.writer.write_all(text.as_bytes()).with_context(|| format!("cannot write {}", self.path.display()))
    }

    fn finish(mut self) -> anyhow::Result<()> {
        self.writer.flush().with_context(|| format!("cannot write {}", self.path.display()))
    }
}

/// Streams one scenario: its fixes into `.pos`, `.csv`, `.nmea`, `.geojson` and `.kml`, and
/// its table row.
fn run_scenario(path: &Path, args: &BaselineArgs, opts: &InitialFixOptions) -> anyhow::Result<RunSummary> {
    let mut scenario = open_scenario(path)?;
    let name = scenario.manifest.name.clone();
    let bar = progress_bar(&scenario);
    let bytes = scenario.rover.bytes_read();
    let streams = scenario.streams(opts);
    let mode = streams.mode();
    let mut pos = OutputFile::create(&args.out, &name, "pos")?;
    let mut csv = OutputFile::create(&args.out, &name, "csv")?;
    let mut nmea = OutputFile::create(&args.out, &name, "nmea")?;
    pos.write(&baseline_pos_header(&name, mode, args.elevation_mask))?;
    csv.write(CSV_HEADER)?;
    let spill = args.out.join(format!("{name}.track.tmp"));
    let mut track = SpilledTrack::create(&spill, format!("initial WLS {name}")).with_context(|| format!("cannot write {}", spill.display()))?;
    let mut tally = RunTally::default();
    let mut truth = scenario.truth.as_ref().map(TruthFile::open).transpose()?;
    let truth_at = |t| truth.as_mut().map_or(Ok(None), |truth| truth.at(t));
    let counts = for_each_initial_fix(streams, &scenario.nav, truth_at, opts, |e| -> anyhow::Result<()> {
        if let Ok(fix) = &e.result {
            pos.write(&pos_line(mode, &initial_fix_record(fix)))?;
            track.push(e.tag, &fix.pvt.pos).with_context(|| format!("cannot write {}", spill.display()))?;
        }
        csv.write(&csv_line(&e))?;
        nmea.write(&initial_fix_nmea(&e, mode))?;
        tally.add(&e);
        match &bytes {
            Some(b) => bar.set_position(b.get()),
            None => bar.inc(1),
        }
        Ok(())
    })?;
    bar.finish_and_clear();
    for file in [pos, csv, nmea] {
        file.finish()?;
    }
    track.finish().with_context(|| format!("cannot write {}", spill.display()))?;
    let mut file = OutputFile::create(&args.out, &name, "geojson")?;
    write_geojson(&mut file.writer, &[&track]).with_context(|| format!("cannot write {}", file.path.display()))?;
    file.finish()?;
    let mut file = OutputFile::create(&args.out, &name, "kml")?;
    write_kml(&mut file.writer, &name, &[&track]).with_context(|| format!("cannot write {}", file.path.display()))?;
    file.finish()?;
    if counts.rover_clock_jumps + counts.base_clock_jumps > 0 {
        eprintln!("{name}: repaired {} rover and {} base receiver-clock jumps", counts.rover_clock_jumps, counts.base_clock_jumps);
    }
    Ok(tally.summary(&scenario.manifest, mode))
}

/// Progress through the rover file's bytes when it is streamed, else through its epochs.
fn progress_bar(scenario: &OpenScenario) -> ProgressBar {
    let (length, unit) = match &scenario.rover {
        ObsSource::Rinex { .. } => (scenario.rover_file_size, "{bytes}/{total_bytes} {bytes_per_sec}"),
        ObsSource::Decoded(f) => (f.epochs.len() as u64, "{pos}/{len} epochs {per_sec}"),
    };
    let bar = ProgressBar::new(length);
    let template = format!("{{msg:30}} [{{bar:40}}] {unit}");
    bar.set_style(ProgressStyle::with_template(&template).unwrap_or_else(|_| ProgressStyle::default_bar()));
    bar.set_message(scenario.manifest.name.clone());
    bar
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trajectory::{geojson, kml, Track};
    use host_gnss::initial_fix_run::{run_initial_fix, summarize};
    use host_gnss::output::{csv_text, pos_text};
    use host_gnss::scenario::load_scenario;
    use host_gnss::solve_output::initial_fix_nmea_text;
    use shared_model::wire::crc32::crc32;
    use std::collections::HashMap;

    /// The shipped scenarios, and the shared real sets (`scenarios/shared`, `scenarios/pool`)
    /// when `../shared/data` is there.
    fn real_manifests() -> Vec<PathBuf> {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let mut manifests: Vec<PathBuf> =
            ["matrtklib_static_nagoya", "smartloc_berlin_excerpt"].iter().map(|d| root.join("data").join(d).join("scenario.toml")).collect();
        if root.join("../shared/data").is_dir() {
            for folder in ["scenarios/shared", "scenarios/pool"] {
                let files = std::fs::read_dir(root.join(folder)).unwrap().map(|e| e.unwrap().path());
                manifests.extend(files.filter(|p| p.extension().is_some_and(|x| x == "toml")));
            }
        } else {
            eprintln!("../shared/data not present: the shipped scenarios only");
        }
        manifests.sort();
        manifests
    }

    /// `tests/golden/baseline-outputs.txt`: (mode, file) → (CRC-32, bytes).
    fn outputs_before_streaming() -> HashMap<(String, String), (u32, usize)> {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/golden/baseline-outputs.txt");
        let text = std::fs::read_to_string(path).unwrap();
        let rows = text.lines().filter(|l| !l.starts_with('#')).map(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            ((f[0].to_string(), f[1].to_string()), (u32::from_str_radix(f[2], 16).unwrap(), f[3].parse().unwrap()))
        });
        rows.collect()
    }

    /// The streamed command writes, byte for byte, what the whole-file reader wrote before
    /// streaming (CRC-32 and length, `tests/golden/baseline-outputs.txt`) and what the
    /// whole-file path gives now (every epoch read first, `run_initial_fix`), on every real set
    /// in both modes; the spilled track is removed.
    #[test]
    fn streamed_baseline_writes_what_the_whole_file_path_wrote() {
        let before = outputs_before_streaming();
        let out = std::env::temp_dir().join(format!("dlepvt-baseline-{}", std::process::id()));
        std::fs::create_dir_all(&out).unwrap();
        let mut checked = 0;
        for manifest in real_manifests() {
            for ud in [false, true] {
                let args = BaselineArgs { manifests: Vec::new(), ud, plain: false, huber_k: 2.0, elevation_mask: 15.0, out: out.clone() };
                let row = run_scenario(&manifest, &args, &args.options()).unwrap();
                let scenario = load_scenario(&manifest).unwrap();
                let run = run_initial_fix(&scenario, &args.options(), &mut || {});
                let name = &scenario.manifest.name;
                let what = format!("{name}, UD {ud}");
                let track = Track {
                    name: format!("initial WLS {name}"),
                    points: run.epochs.iter().filter_map(|e| Some((e.tag, e.result.as_ref().ok()?.pvt.pos))).collect(),
                };
                let whole = [
                    ("pos", pos_text(&run, name, 15.0)),
                    ("csv", csv_text(&run)),
                    ("nmea", initial_fix_nmea_text(&run)),
                    ("geojson", geojson(std::slice::from_ref(&track))),
                    ("kml", kml(name, std::slice::from_ref(&track))),
                ];
                for (extension, text) in whole {
                    let file = format!("{name}.{extension}");
                    let streamed = std::fs::read(out.join(&file)).unwrap();
                    assert_eq!(String::from_utf8_lossy(&streamed), text, "{what}: {file} against the whole-file path");
                    let mode = if ud { "ud" } else { "sd" };
                    let expected = before.get(&(mode.to_string(), file.clone())).unwrap_or_else(|| panic!("{mode} {file} is not in the golden list"));
                    assert_eq!(
                        (crc32(&streamed), streamed.len()),
                        *expected,
                        "{what}: {file} against the output before streaming (scripts/baseline_golden.sh rewrites the list after an intended change)"
                    );
                    checked += 1;
                }
                assert_eq!(format!("{row:?}"), format!("{:?}", summarize(&scenario, &run)), "{what}");
                assert!(!out.join(format!("{name}.track.tmp")).exists(), "{what}: the spilled track is left behind");
            }
        }
        assert!(checked >= 20, "{checked} files checked");
    }
}
