//! Writing a simulated scenario: RINEX 3 observation files for rover and base, copies of the
//! navigation files, ground truth as a generic CSV, the true error content of every
//! observation, and a scenario manifest.

use crate::generate::{SignalKind, Simulated};
use host_gnss::rinex::write::obs_text;
use host_gnss::scenario::Category;
use std::fmt::Write as _;
use std::io;
use std::path::{Path, PathBuf};

/// Writes the scenario `name` into `dir` (created if needed); returns the manifest's path.
/// With `undifferenced`, the manifest asks for UD processing (the base files are still written).
pub fn write_scenario(
    dir: &Path,
    name: &str,
    category: Category,
    description: &str,
    sim: &Simulated,
    nav_files: &[PathBuf],
    undifferenced: bool,
) -> io::Result<PathBuf> {
    std::fs::create_dir_all(dir)?;
    let approx = sim.truth.first().map(|t| t.1).unwrap_or_default();
    std::fs::write(dir.join("rover.obs"), obs_text(&sim.rover, "dlepvt simulate", "SIM ROVER", &approx))?;
    std::fs::write(dir.join("base.obs"), obs_text(&sim.base, "dlepvt simulate", "SIM BASE", &sim.base_position))?;
    let mut nav_names = Vec::new();
    for (k, f) in nav_files.iter().enumerate() {
        let file = f.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| format!("nav{k}"));
        let target = format!("nav{k}_{file}");
        std::fs::copy(f, dir.join(&target))?;
        nav_names.push(target);
    }
    let mut truth = String::from("gps_week,tow,x,y,z\n");
    for (t, p) in &sim.truth {
        let _ = writeln!(truth, "{},{:.3},{:.4},{:.4},{:.4}", t.week(), t.tow(), p.x, p.y, p.z);
    }
    std::fs::write(dir.join("truth.csv"), truth)?;
    let mut obs = String::from("gps_week,tow,receiver,sat,signal,multipath_m,noise_m,atmosphere_m,model_error_m,cn0_dbhz\n");
    for o in &sim.observations {
        let kind = match o.kind {
            SignalKind::Direct => "direct",
            SignalKind::DirectAndReflection => "direct+reflection",
            SignalKind::ReflectionOnly => "reflection_only",
            SignalKind::Diffracted => "diffracted",
        };
        let _ = writeln!(
            obs,
            "{},{:.7},{},{}{:02},{kind},{:.4},{:.4},{:.4},{:.4},{:.0}",
            o.tag.week(),
            o.tag.tow(),
            if o.rover { "rover" } else { "base" },
            o.sat.constellation.letter(),
            o.sat.prn,
            o.multipath_m,
            o.noise_m,
            o.atmosphere_m,
            o.model_error_m,
            o.cn0
        );
    }
    std::fs::write(dir.join("observations_truth.csv"), obs)?;
    let nav_list = nav_names.iter().map(|n| format!("\"{n}\"")).collect::<Vec<_>>().join(", ");
    let p = sim.base_position;
    let manifest = format!(
        "name = \"{name}\"\ncategory = \"{}\"\ndescription = \"{description}\"\nundifferenced = {undifferenced}\nrover = \"rover.obs\"\nnavigation = [{nav_list}]\n\n[base]\nobservations = \"base.obs\"\nposition_ecef = [{:.4}, {:.4}, {:.4}]\n\n[truth]\nformat = \"csv\"\npath = \"truth.csv\"\n",
        category.manifest_name(),
        p.x,
        p.y,
        p.z
    );
    let path = dir.join("scenario.toml");
    std::fs::write(&path, manifest)?;
    Ok(path)
}
