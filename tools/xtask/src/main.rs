//! `cargo xtask <task>`: project automation.
//!
//! `test`: installs what is missing (the thumbv7em target, qemu-system-arm when apt-get is
//! available, defmt-print with `cargo install`), checks the formatting (`cargo fmt --check`,
//! `rustfmt.toml`), builds and clippy-checks `shared-model` and the firmware for the Cortex-M4F,
//! checks the firmware's size snapshot, runs the firmware under QEMU and compares its output
//! with the host's (the system tests), and runs every
//! workspace test, then the blob and forward-pass tests once more with shared-model's
//! `wide-network` (the 500k variant). Exits non-zero on the first failing build or check,
//! after all tests when a test fails.

mod sizes;

use std::process::{Command, ExitCode};

const TARGET: &str = "thumbv7em-none-eabihf";

fn run(cmd: &mut Command) -> Result<(), String> {
    eprintln!("xtask: {cmd:?}");
    let status = cmd.status().map_err(|e| format!("cannot start {cmd:?}: {e}"))?;
    if status.success() {
        Ok(())
    } else {
        Err(format!("{cmd:?} failed with {status}"))
    }
}

fn cargo() -> Command {
    Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()))
}

fn output(cmd: &mut Command) -> Option<String> {
    cmd.output().ok().filter(|o| o.status.success()).map(|o| String::from_utf8_lossy(&o.stdout).into_owned())
}

/// The cargo target directory (CARGO_TARGET_DIR, else `target` in the workspace).
fn target_dir() -> std::path::PathBuf {
    std::env::var_os("CARGO_TARGET_DIR").map(Into::into).unwrap_or_else(|| std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../target"))
}

fn ensure_target() -> Result<(), String> {
    let installed = output(Command::new("rustup").args(["target", "list", "--installed"])).unwrap_or_default();
    if installed.lines().any(|l| l.trim() == TARGET) {
        return Ok(());
    }
    run(Command::new("rustup").args(["target", "add", TARGET]))
}

/// qemu-system-arm, installed with apt-get when missing and possible; `false` when absent.
fn ensure_qemu() -> bool {
    let present = || output(Command::new("qemu-system-arm").arg("--version")).is_some();
    if present() {
        return true;
    }
    if output(Command::new("apt-get").arg("--version")).is_some() {
        let _ = run(Command::new("apt-get").args(["update", "-qq"]));
        let _ = run(Command::new("apt-get").args(["install", "-y", "-qq", "qemu-system-arm"]));
    }
    present()
}

fn test() -> Result<(), String> {
    ensure_target()?;
    run(cargo().args(["fmt", "--all", "--check"]))?;
    run(cargo().args(["clippy", "-p", "shared-model", "--target", TARGET, "--", "-D", "warnings"]))?;
    // The STM32F405 link (QEMU netduinoplus2), copied to firmware-netduinoplus2 for the
    // system tests (bench/firmware_instructions.sh links its own mps2-an386 build).
    run(cargo().args(["build", "-p", "firmware", "--release", "--target", TARGET]))?;
    let release = target_dir().join(TARGET).join("release");
    std::fs::copy(release.join("firmware"), release.join("firmware-netduinoplus2")).map_err(|e| format!("cannot copy the firmware ELF: {e}"))?;
    sizes::check(&release.join("firmware-netduinoplus2"), &std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../firmware/size-snapshot.txt"))?;
    run(cargo().args(["clippy", "-p", "firmware", "--release", "--target", TARGET, "--", "-D", "warnings"]))?;
    // The serial build (the rover's UBX on USART1, the results on USART3: firmware/src/serial.rs)
    // for the serial system test, copied to firmware-serial-netduinoplus2.
    run(cargo().args(["build", "-p", "firmware", "--release", "--target", TARGET, "--features", "serial"]))?;
    std::fs::copy(release.join("firmware"), release.join("firmware-serial-netduinoplus2")).map_err(|e| format!("cannot copy the serial firmware ELF: {e}"))?;
    run(cargo().args(["clippy", "-p", "firmware", "--release", "--target", TARGET, "--features", "serial", "--", "-D", "warnings"]))?;
    // The board build (serial, the log over RTT, no semihosting: firmware/README.md): built and
    // checked only, as no probe is attached here.
    run(cargo().args(["build", "-p", "firmware", "--release", "--target", TARGET, "--features", "serial,rtt"]))?;
    run(cargo().args(["clippy", "-p", "firmware", "--release", "--target", TARGET, "--features", "serial,rtt", "--", "-D", "warnings"]))?;
    run(cargo().args(["clippy", "--workspace", "--exclude", "firmware", "--all-targets", "--", "-D", "warnings"]))?;
    if ensure_qemu() && ensure_defmt_print() {
        std::env::set_var("DLEPVT_REQUIRE_QEMU", "1");
    } else {
        eprintln!("xtask: qemu-system-arm or defmt-print not available: the QEMU system tests will report themselves skipped");
    }
    // The data-diversity experiment's 500k network (`wide-network`): the blob and both forward
    // passes against its burn model.
    let wide = ["test", "-p", "system-tests", "--test", "inference", "--features", "shared-model/wide-network"];
    run_tests(&mut [cargo().args(["test", "--workspace", "--exclude", "firmware"]), cargo().args(wide)])
}

/// Runs each `cargo test` in turn, echoing its output, and closes with one summary line of
/// the passed and failed tests of every test binary (`summary: N passed, M failed`); fails
/// when any of them fails, after running them all.
fn run_tests(commands: &mut [&mut Command]) -> Result<(), String> {
    let (mut passed, mut failed) = (0u64, 0u64);
    let mut failures = Vec::new();
    for cmd in commands.iter_mut() {
        if let Err(e) = run_counting(cmd, &mut passed, &mut failed) {
            failures.push(e);
        }
    }
    println!("summary: {passed} passed, {failed} failed");
    if failures.is_empty() {
        Ok(())
    } else {
        Err(failures.join("; "))
    }
}

/// Runs one `cargo test`, echoing its output, adding its binaries' passed and failed counts.
fn run_counting(cmd: &mut Command, passed: &mut u64, failed: &mut u64) -> Result<(), String> {
    use std::io::{BufRead, BufReader};
    eprintln!("xtask: {cmd:?}");
    let mut child = cmd.stdout(std::process::Stdio::piped()).spawn().map_err(|e| format!("cannot start {cmd:?}: {e}"))?;
    if let Some(out) = child.stdout.take() {
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            println!("{line}");
            if let Some(rest) = line.strip_prefix("test result: ") {
                let count =
                    |word: &str| rest.split(';').find_map(|part| part.trim().strip_suffix(word).and_then(|n| n.trim().rsplit(' ').next()?.parse::<u64>().ok()));
                *passed += count("passed").unwrap_or(0);
                *failed += count("failed").unwrap_or(0);
            }
        }
    }
    let status = child.wait().map_err(|e| e.to_string())?;
    if status.success() {
        Ok(())
    } else {
        Err(format!("{cmd:?} failed with {status}"))
    }
}

/// defmt-print (decodes the firmware's defmt log), installed with `cargo install` into
/// cargo's bin folder (put on PATH) when missing; `false` when absent.
fn ensure_defmt_print() -> bool {
    let present = || output(Command::new("defmt-print").arg("--version")).is_some();
    if present() {
        return true;
    }
    let home =
        std::env::var_os("CARGO_HOME").map(std::path::PathBuf::from).or_else(|| std::env::var_os("HOME").map(|h| std::path::PathBuf::from(h).join(".cargo")));
    if let Some(bin) = home.map(|h| h.join("bin")) {
        let path = std::env::var_os("PATH").unwrap_or_default();
        let joined = std::env::join_paths(std::iter::once(bin).chain(std::env::split_paths(&path))).unwrap_or(path);
        std::env::set_var("PATH", joined);
    }
    if !present() {
        let _ = run(cargo().args(["install", "defmt-print", "--version", "1.2.0", "--locked"]));
    }
    present()
}

/// Rows (latitudes −90° to 90°) and columns (longitudes −180° to 180°) of the 3° geoid grid.
const GEOID_ROWS: usize = 61;
const GEOID_COLUMNS: usize = 121;

/// `geoid-grid`: writes `shared-model/src/gnss/geoid/grid.rs`, the EGM2008 geoid undulation in
/// centimetres on a 3° grid, from the `egm2008` crate (its grid values, read at the nodes).
fn geoid_grid() -> Result<(), String> {
    use std::fmt::Write as _;
    let mut rows = String::new();
    for r in 0..GEOID_ROWS {
        let lat = -90.0 + 3.0 * r as f32;
        let row: Result<Vec<String>, String> = (0..GEOID_COLUMNS)
            .map(|c| {
                let lon = -180.0 + 3.0 * c as f32;
                let n = egm2008::geoid_height(lat, lon).map_err(|e| format!("egm2008 at {lat}, {lon}: {e}"))?;
                Ok(format!("{}", (f64::from(n) * 100.0).round() as i16))
            })
            .collect();
        let _ = writeln!(rows, "    [{}],", row?.join(", "));
    }
    let text = format!(
        "// Written by `cargo xtask geoid-grid` from the `egm2008` crate (BSD-3-Clause, flightaware/egm2008;\n\
         // EGM2008 by the US National Geospatial-Intelligence Agency). Do not edit.\n\n\
         /// EGM2008 geoid undulation (cm) at latitude −90° + 3°·row, longitude −180° + 3°·column.\n\
         #[rustfmt::skip]\n\
         pub(super) static GRID: [[i16; {GEOID_COLUMNS}]; {GEOID_ROWS}] = [\n{rows}];\n"
    );
    let path = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared-model/src/gnss/geoid/grid.rs");
    std::fs::write(&path, text).map_err(|e| format!("cannot write {}: {e}", path.display()))
}

fn main() -> ExitCode {
    let task = std::env::args().nth(1).unwrap_or_default();
    let result = match task.as_str() {
        "test" => test(),
        "geoid-grid" => geoid_grid(),
        _ => Err("usage: cargo xtask test | geoid-grid".to_string()),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("xtask: {e}");
            ExitCode::FAILURE
        }
    }
}
