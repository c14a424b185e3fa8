//! `dlepvt orbit-check`: our satellite positions against the smartLoc libRSF input file.

use clap::Args;
use host_gnss::orbit_check::compare_librsf;
use host_gnss::scenario::load_scenario;
use std::path::PathBuf;

/// Arguments of `dlepvt orbit-check`.
#[derive(Args)]
pub struct OrbitCheckArgs {
    /// The scenario whose rover observations and navigation files to use.
    manifest: PathBuf,
    /// libRSF input file with `pseudorange3` records (satellite ECEF per pseudorange).
    #[arg(long)]
    librsf: PathBuf,
    /// GPS seconds of week of the libRSF file's time 0.
    #[arg(long, default_value_t = 126_641.7)]
    time_origin_tow: f64,
}

/// Runs the subcommand and prints a Markdown table.
pub fn run(args: &OrbitCheckArgs) -> anyhow::Result<()> {
    let scenario = load_scenario(&args.manifest)?;
    let rows = compare_librsf(&args.librsf, &scenario, args.time_origin_tow)?;
    println!("| constellation | records | median (m), ECEF at transmission | max (m) | median (m), rotated to reception | max (m) | unmatched |");
    println!("|---|---:|---:|---:|---:|---:|---:|");
    for r in rows {
        println!("| {:?} | {} | {:.3} | {:.3} | {:.3} | {:.3} | {} |", r.constellation, r.count, r.plain.0, r.plain.1, r.rotated.0, r.rotated.1, r.unmatched);
    }
    Ok(())
}
