//! `dlepvt replay`: a scenario's RINEX files as the UBX and RTCM 3 byte streams the firmware
//! reads (host_gnss::replay documents the stream layout).

use anyhow::Context;
use clap::Args;
use host_gnss::replay::replay;
use host_gnss::scenario::load_scenario;
use shared_model::wire::rtcm::MsmKind;
use std::path::PathBuf;

/// Arguments of `dlepvt replay`.
#[derive(Args)]
pub struct ReplayArgs {
    /// Scenario manifest.
    manifest: PathBuf,
    /// Output folder: rover.ubx and base.rtcm.
    #[arg(long)]
    out: PathBuf,
    /// Leave the base observations out (UD stream: ephemerides and time marks only).
    #[arg(long)]
    ud: bool,
    /// Base observations as MSM4, 5, 6 or 7 (5 and 7 carry Doppler, 6 and 7 extended resolution).
    #[arg(long, default_value_t = 7, value_parser = clap::value_parser!(u8).range(4..=7))]
    msm: u8,
}

/// Runs the subcommand.
pub fn run(args: &ReplayArgs) -> anyhow::Result<()> {
    let scenario = load_scenario(&args.manifest).with_context(|| format!("cannot load {}", args.manifest.display()))?;
    let streams = replay(&scenario, args.ud, MsmKind::new(args.msm).context("MSM kind must be 4 to 7")?)?;
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    std::fs::write(args.out.join("rover.ubx"), &streams.rover)?;
    std::fs::write(args.out.join("base.rtcm"), &streams.base)?;
    println!(
        "{}: {} epochs, rover.ubx {} bytes, base.rtcm {} bytes ({} ephemeris messages) in {}",
        scenario.manifest.name,
        streams.epochs,
        streams.rover.len(),
        streams.base.len(),
        streams.ephemerides,
        args.out.display()
    );
    Ok(())
}
