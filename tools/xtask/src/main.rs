//! `cargo xtask <task>`: project automation.
//!
//! `test`: installs what is missing (the thumbv7em target, qemu-system-arm when apt-get is
//! available), builds and clippy-checks `shared-model` and the firmware for the Cortex-M4F,
//! runs the firmware under QEMU and compares its output with the host's, and runs every
//! workspace test. Exits non-zero on the first failure.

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
    run(cargo().args(["clippy", "-p", "shared-model", "--target", TARGET, "--", "-D", "warnings"]))?;
    run(cargo().args(["build", "-p", "firmware", "--release", "--target", TARGET]))?;
    run(cargo().args(["clippy", "-p", "firmware", "--release", "--target", TARGET, "--", "-D", "warnings"]))?;
    run(cargo().args(["clippy", "--workspace", "--exclude", "firmware", "--all-targets", "--", "-D", "warnings"]))?;
    if ensure_qemu() {
        std::env::set_var("DLEPVT_REQUIRE_QEMU", "1");
    } else {
        eprintln!("xtask: qemu-system-arm not available: the QEMU system test will report itself skipped");
    }
    run(cargo().args(["test", "--workspace", "--exclude", "firmware"]))
}

fn main() -> ExitCode {
    let task = std::env::args().nth(1).unwrap_or_default();
    let result = match task.as_str() {
        "test" => test(),
        _ => Err("usage: cargo xtask test".to_string()),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("xtask: {e}");
            ExitCode::FAILURE
        }
    }
}
