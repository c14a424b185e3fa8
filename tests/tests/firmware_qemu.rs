//! The firmware under QEMU (netduinoplus2, Cortex-M4F) against the host: the boot self-test's
//! raw f64 bits must be identical. Needs the firmware built for thumbv7em-none-eabihf and
//! qemu-system-arm (`cargo xtask test` provides both and then requires this test to run).

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use system_tests::repo_root;

fn host_lines() -> Vec<String> {
    let s = shared_model::selftest::reference_state().unwrap();
    vec![
        format!("sat_pos_bits {:016x} {:016x} {:016x}", s.pos.x.to_bits(), s.pos.y.to_bits(), s.pos.z.to_bits()),
        format!("sat_vel_bits {:016x} {:016x} {:016x}", s.vel.x.to_bits(), s.vel.y.to_bits(), s.vel.z.to_bits()),
        format!("sat_clock_bits {:016x}", s.clock_bias.to_bits()),
    ]
}

#[test]
fn firmware_self_test_is_bit_identical_to_the_host() {
    let required = std::env::var_os("DLEPVT_REQUIRE_QEMU").is_some();
    let target_dir = std::env::var_os("CARGO_TARGET_DIR").map(Into::into).unwrap_or_else(|| repo_root().join("target"));
    let elf = target_dir.join("thumbv7em-none-eabihf/release/firmware");
    let qemu = Command::new("qemu-system-arm").arg("--version").output().is_ok_and(|o| o.status.success());
    if !(elf.exists() && qemu) {
        assert!(!required, "firmware ELF {} or qemu-system-arm missing", elf.display());
        eprintln!("skipping: firmware not built or qemu-system-arm missing (run `cargo xtask test`)");
        return;
    }
    let mut child = Command::new("qemu-system-arm")
        .args(["-machine", "netduinoplus2", "-nographic", "-semihosting-config", "enable=on,target=native", "-kernel"])
        .arg(&elf)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > Duration::from_secs(60) {
            child.kill().unwrap();
            panic!("firmware did not exit within 60 s");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "firmware exit {:?}: {}", out.status, String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    let lines: Vec<String> = text.lines().map(|l| l.trim().to_string()).filter(|l| l.contains("_bits")).collect();
    assert_eq!(lines, host_lines());
}
