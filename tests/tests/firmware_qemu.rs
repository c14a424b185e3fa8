//! The firmware under QEMU's netduinoplus2 (STM32F405, Cortex-M4F, 128 KiB SRAM for statics
//! and stack) against the host: the boot self-test's raw f64 bits, the DSP kernel's on-target
//! comparison with the reference kernel, and the whole output
//! (result frames with the raw bits of corrections, sigmas and positions, and the NMEA) of
//! replayed scenarios, a real one (MSM7 base) and a simulated four-constellation one (MSM5
//! base). Needs the firmware ELF from `cargo xtask test` and qemu-system-arm; under the xtask
//! these tests must run.

use host_gnss::replay::replay;
use host_gnss::scenario::{load_scenario, Scenario};
use shared_model::wire::rtcm::MsmKind;
use shared_model::wire::ubx_config::{CFG_MSG, CFG_RATE, CFG_VALSET};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use system_tests::{host_stream_run, host_stream_run_reporting, repo_root, shipped_manifest};

/// The firmware ELF for `board`, or `None` (test skipped) when it, QEMU or defmt-print is
/// missing.
fn firmware(board: &str) -> Option<PathBuf> {
    let required = std::env::var_os("DLEPVT_REQUIRE_QEMU").is_some();
    let target_dir = std::env::var_os("CARGO_TARGET_DIR").map(Into::into).unwrap_or_else(|| repo_root().join("target"));
    let elf = target_dir.join(format!("thumbv7em-none-eabihf/release/firmware-{board}"));
    let works = |tool: &str| Command::new(tool).arg("--version").output().is_ok_and(|o| o.status.success());
    if !(elf.exists() && works("qemu-system-arm") && works("defmt-print")) {
        assert!(!required, "firmware ELF {}, qemu-system-arm or defmt-print missing", elf.display());
        eprintln!("skipping: firmware not built or qemu-system-arm / defmt-print missing (run `cargo xtask test`)");
        return None;
    }
    Some(elf)
}

/// Runs `elf` on QEMU `machine` in `dir` (the semihosting files' folder); returns its defmt
/// log (`defmt.bin`) decoded by defmt-print.
fn qemu(machine: &str, elf: &Path, dir: &Path, limit: Duration) -> String {
    let mut child = Command::new("qemu-system-arm")
        .args(["-machine", machine, "-nographic", "-semihosting-config", "enable=on,target=native", "-kernel"])
        .arg(elf)
        .current_dir(dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > limit {
            child.kill().unwrap();
            panic!("firmware did not exit within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let out = child.wait_with_output().unwrap();
    let log = decode_log(elf, dir);
    assert!(out.status.success(), "firmware exit {:?}: {log}{}", out.status, String::from_utf8_lossy(&out.stderr));
    log
}

/// The deepest stack a firmware log reports (`stack_high_water_bytes` lines) is within the
/// size snapshot's `stack_high_water`.
fn assert_stack_within_the_snapshot(log: &str) {
    let stack: u64 =
        log.lines().filter_map(|l| l.strip_prefix("stack_high_water_bytes ")).filter_map(|v| v.trim().parse().ok()).max().expect("stack high-water line");
    let snapshot = std::fs::read_to_string(repo_root().join("firmware/size-snapshot.txt")).unwrap();
    let limit: u64 =
        snapshot.lines().find_map(|l| l.strip_prefix("stack_high_water ")).and_then(|v| v.trim().parse().ok()).expect("stack_high_water in the snapshot");
    assert!(stack <= limit, "stack high-water {stack} bytes grew past the snapshot's {limit}: explain it and update firmware/size-snapshot.txt");
    eprintln!("stack high-water {stack} bytes (snapshot {limit})");
}

/// The firmware's defmt frames in `dir/defmt.bin` as text.
fn decode_log(elf: &Path, dir: &Path) -> String {
    let frames = std::fs::File::open(dir.join("defmt.bin")).expect("the firmware wrote no defmt.bin");
    let out = Command::new("defmt-print").arg("-e").arg(elf).stdin(frames).output().unwrap();
    assert!(out.status.success(), "defmt-print: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dlepvt-qemu-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn host_lines() -> Vec<String> {
    let s = shared_model::gnss::selftest::reference_state().unwrap();
    vec![
        format!("sat_pos_bits {:016x} {:016x} {:016x}", s.pos.x.to_bits(), s.pos.y.to_bits(), s.pos.z.to_bits()),
        format!("sat_vel_bits {:016x} {:016x} {:016x}", s.vel.x.to_bits(), s.vel.y.to_bits(), s.vel.z.to_bits()),
        format!("sat_clock_bits {:016x}", s.clock_bias.to_bits()),
    ]
}

#[test]
fn firmware_self_test_is_bit_identical_to_the_host() {
    let Some(elf) = firmware("netduinoplus2") else { return };
    let text = qemu("netduinoplus2", &elf, &temp_dir("selftest"), Duration::from_secs(60));
    let lines: Vec<String> = text.lines().map(|l| l.trim().to_string()).filter(|l| l.contains("_bits")).collect();
    assert_eq!(lines, host_lines());
    // The DSP dot-product kernel against the reference kernel, and the fast double
    // arithmetic against compiler-builtins' general routines, on the MCU itself.
    for (prefix, at_least) in [("dsp_dot_mismatches ", 8500), ("float_mismatches ", 10_000)] {
        let line = text.lines().find_map(|l| l.trim().strip_prefix(prefix)).unwrap_or_else(|| panic!("no {prefix}line"));
        let (mismatches, cases) = line.split_once(" of ").unwrap();
        assert_eq!(mismatches, "0", "{prefix}");
        assert!(cases.parse::<u32>().unwrap() > at_least, "{prefix}: {cases} cases");
    }
}

/// Replays `scenario` (base observations as `msm`), runs it on the host and on the firmware,
/// and compares every byte.
fn bit_identical(scenario: &Scenario, msm: MsmKind, name: &str) {
    let Some(elf) = firmware("netduinoplus2") else { return };
    let streams = replay(scenario, false, msm).unwrap();
    let dir = temp_dir(name);
    std::fs::write(dir.join("rover.ubx"), &streams.rover).unwrap();
    std::fs::write(dir.join("base.rtcm"), &streams.base).unwrap();
    let (host, summary) = host_stream_run(&streams.rover, &streams.base);
    let log = qemu("netduinoplus2", &elf, &dir, Duration::from_secs(900));
    let firmware_out = std::fs::read(dir.join("out.bin")).unwrap();
    eprintln!(
        "{name}: {} epochs, {} DLE fixes, {} output bytes; firmware: {}",
        summary.epochs,
        summary.dle_fixes,
        host.len(),
        log.lines().filter(|l| l.starts_with("epochs") || l.starts_with("stack")).collect::<Vec<_>>().join("; ")
    );
    assert!(summary.epochs as usize == streams.epochs && summary.dle_fixes as f64 > 0.9 * summary.epochs as f64, "{summary:?}");
    assert_stack_within_the_snapshot(&log);
    let first_difference = host.iter().zip(&firmware_out).position(|(a, b)| a != b);
    assert_eq!((first_difference, firmware_out.len()), (None, host.len()), "firmware output differs from the host's");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_real_scenario_is_bit_identical_on_the_firmware() {
    let s = load_scenario(&shipped_manifest("matrtklib_static_nagoya")).unwrap();
    bit_identical(&s, MsmKind::MSM7, "nagoya");
}

#[test]
fn a_simulated_four_constellation_scenario_is_bit_identical_on_the_firmware() {
    use simulator::generate::{default_start, simulate, Preset, SimConfig};
    let nav_file = repo_root().join("data/matrtklib_static_nagoya/base.nav");
    let nav = host_gnss::rinex::nav::read_nav(&nav_file).unwrap();
    let cfg = SimConfig { duration_s: 120.0, ..SimConfig::preset(Preset::Deep) };
    let sim = simulate(&cfg, &nav, default_start(&nav).unwrap(), 5);
    let dir = temp_dir("sim-scenario");
    let manifest = simulator::output::write_scenario(&dir, "sim_deep_4c", Preset::Deep.category(), "QEMU test", &sim, &[nav_file], false).unwrap();
    let s = load_scenario(&manifest).unwrap();
    let constellations: std::collections::BTreeSet<_> = s.rover.epochs.iter().flat_map(|e| e.observations.iter().map(|o| o.sat.constellation)).collect();
    assert_eq!(constellations.len(), 4);
    // MSM5 base observations: standard resolution (as MSM4) with the Doppler the tokens need.
    bit_identical(&s, MsmKind::new(5).unwrap(), "sim");
}

/// The first `epochs` rover epochs of a UBX stream of whole frames: its bytes up to the end
/// of the `epochs`-th RXM-RAWX frame.
fn first_epochs(rover: &[u8], epochs: usize) -> &[u8] {
    use shared_model::wire::ubx::{Frame, FrameDecoder, RXM_RAWX};
    let (mut end, mut seen, mut cut) = (0, 0, rover.len());
    FrameDecoder::<4096>::new().decode_all(rover, |f| {
        end += f.len();
        let g = Frame::of(f);
        if (g.class, g.id) == RXM_RAWX {
            seen += 1;
            if seen == epochs {
                cut = cut.min(end);
            }
        }
    });
    &rover[..cut]
}

/// The NMEA sentences of a stream engine's output (UBX frames and `\r\n`-ended sentences
/// in turn), in order.
fn nmea_sentences(out: &[u8]) -> Vec<String> {
    let (mut sentences, mut i) = (Vec::new(), 0);
    while i < out.len() {
        let rest = &out[i..];
        if rest.starts_with(&[0xB5, 0x62]) && rest.len() >= 6 {
            i += 8 + usize::from(u16::from_le_bytes([rest[4], rest[5]]));
        } else {
            let end = rest.windows(2).position(|w| w == b"\r\n").map_or(rest.len(), |p| p + 2);
            sentences.push(String::from_utf8(rest[..end].to_vec()).expect("NMEA is ASCII"));
            i += end;
        }
    }
    sentences
}

/// How the u-blox at the other end of USART1 answers the firmware's configuration commands.
#[derive(Clone, Copy, PartialEq)]
enum Receiver {
    /// Acknowledges UBX-CFG-VALSET.
    F9,
    /// Refuses VALSET (ACK-NAK), acknowledges CFG-MSG and CFG-RATE.
    M8,
    /// Never answers.
    Silent,
}

/// The UBX frame `class, id, payload`.
fn ubx_frame(class_id: (u8, u8), payload: &[u8]) -> Vec<u8> {
    let mut f = vec![0xB5, 0x62, class_id.0, class_id.1];
    f.extend_from_slice(&(payload.len() as u16).to_le_bytes());
    f.extend_from_slice(payload);
    let ck = shared_model::wire::ubx::checksum(&f[2..]);
    f.extend_from_slice(&ck);
    f
}

/// Acts as `receiver` during the firmware's boot-time configuration: reads its commands from
/// USART1's socket and answers them, until the configuration's `$GNTXT` comes on USART3 (read
/// back by the `nmea` crate). Returns that sentence and the commands' class and id in order, a
/// command resent at once (its answer came after the firmware's timeout: the host may be
/// loaded) counted once.
fn answer_configuration(receiver: Receiver, rover: &mut std::os::unix::net::UnixStream, out: &mut std::os::unix::net::UnixStream) -> (String, Vec<(u8, u8)>) {
    use shared_model::wire::ubx::{Frame, FrameDecoder};
    use shared_model::wire::ubx_config::{ACK_ACK, ACK_NAK, CFG_VALSET};
    use std::io::{Read, Write};
    rover.set_read_timeout(Some(Duration::from_millis(5))).unwrap();
    out.set_read_timeout(Some(Duration::from_millis(5))).unwrap();
    let (mut decoder, mut commands, mut status) = (Box::new(FrameDecoder::<1024>::new()), Vec::new(), Vec::new());
    let mut last: Vec<u8> = Vec::new();
    let start = Instant::now();
    while !status.ends_with(b"\r\n") {
        assert!(start.elapsed() < Duration::from_secs(60), "no configuration sentence on USART3");
        let mut chunk = [0u8; 256];
        if let Ok(n) = rover.read(&mut chunk) {
            decoder.push(&chunk[..n]);
        }
        while let Some(frame) = decoder.next_frame() {
            let f = Frame::of(frame);
            if frame != last.as_slice() {
                commands.push((f.class, f.id));
                last = frame.to_vec();
            }
            let answer = match receiver {
                Receiver::Silent => None,
                Receiver::F9 => Some(ACK_ACK),
                Receiver::M8 => Some(if (f.class, f.id) == CFG_VALSET { ACK_NAK } else { ACK_ACK }),
            };
            if let Some(kind) = answer {
                rover.write_all(&ubx_frame(kind, &[f.class, f.id])).unwrap();
            }
        }
        let mut byte = [0u8];
        if let Ok(1) = out.read(&mut byte) {
            status.push(byte[0]);
        }
    }
    let status = String::from_utf8(status).unwrap();
    assert!(matches!(nmea::parse_str(status.trim_end()), Ok(nmea::ParseResult::TXT(_))), "{status}");
    (status, commands)
}

/// What the serial firmware did in [`serial_firmware_output`].
struct SerialRun {
    /// The ready sentence.
    banner: String,
    /// The configuration's `$GNTXT` sentence.
    status: String,
    /// The configuration commands it sent: class and id, in order.
    commands: Vec<(u8, u8)>,
    /// What USART3 sent after the configuration's sentence.
    output: Vec<u8>,
    /// The defmt log, decoded.
    log: String,
}

/// Runs the serial firmware (`--features serial`) on QEMU's netduinoplus2 with its USARTs on
/// Unix sockets: once its ready sentence has come on USART3 (read back by the `nmea` crate),
/// `receiver` answers its configuration ([`answer_configuration`]), then `pieces` of a
/// receiver's stream go into USART1 in turn, each followed by its pause. Returns the run once
/// USART3's output after the configuration is `expected` bytes long or nothing more came for
/// 60 s. `None` (test skipped) without the firmware or QEMU.
fn serial_firmware_output(name: &str, receiver: Receiver, pieces: Vec<(Vec<u8>, Duration)>, expected: usize) -> Option<SerialRun> {
    use std::io::{Read, Write};
    use std::os::unix::net::UnixStream;
    let elf = firmware("serial-netduinoplus2")?;
    let dir = temp_dir(name);
    let (rover_socket, out_socket) = (dir.join("rover.sock"), dir.join("out.sock"));
    let chardev = |path: &Path| format!("unix:{},server=on,wait=on", path.display());
    let mut child = Command::new("qemu-system-arm")
        .args(["-machine", "netduinoplus2", "-display", "none", "-monitor", "none", "-semihosting-config", "enable=on,target=native", "-kernel"])
        .arg(&elf)
        .args(["-serial", &chardev(&rover_socket), "-serial", "null", "-serial", &chardev(&out_socket)])
        .current_dir(&dir)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // QEMU listens on each socket in turn and starts the firmware once both are connected.
    let connect = |path: &Path| {
        let start = Instant::now();
        loop {
            match UnixStream::connect(path) {
                Ok(s) => return s,
                Err(_) if start.elapsed() < Duration::from_secs(20) => std::thread::sleep(Duration::from_millis(20)),
                Err(e) => panic!("cannot connect to {}: {e}", path.display()),
            }
        }
    };
    let mut rover_in = connect(&rover_socket);
    let mut out = connect(&out_socket);
    // The firmware listens once it has announced itself (bytes before are dropped, as by a
    // USART that is not enabled yet); a receiver would be talking already.
    out.set_read_timeout(Some(Duration::from_secs(120))).unwrap();
    let mut banner = Vec::new();
    while !banner.ends_with(b"\r\n") {
        let mut byte = [0u8];
        out.read_exact(&mut byte).expect("no ready sentence on USART3");
        banner.push(byte[0]);
    }
    let banner = String::from_utf8(banner).unwrap();
    assert!(matches!(nmea::parse_str(banner.trim_end()), Ok(nmea::ParseResult::TXT(_))), "{banner}");
    let (status, commands) = answer_configuration(receiver, &mut rover_in, &mut out);
    eprintln!("{name}: {} after {commands:02X?}", status.trim_end());
    let sender = std::thread::spawn(move || {
        for (piece, pause) in pieces {
            rover_in.write_all(&piece)?;
            std::thread::sleep(pause);
        }
        Ok::<_, std::io::Error>(rover_in)
    });
    out.set_read_timeout(Some(Duration::from_millis(200))).unwrap();
    let (mut received, start, mut last) = (Vec::new(), Instant::now(), Instant::now());
    let mut chunk = [0u8; 4096];
    while received.len() < expected && last.elapsed() < Duration::from_secs(60) {
        match out.read(&mut chunk) {
            Ok(0) => break,
            Ok(n) => {
                received.extend_from_slice(&chunk[..n]);
                last = Instant::now();
            }
            Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {}
            Err(e) => panic!("reading USART3: {e}"),
        }
    }
    let _ = child.kill();
    let _ = child.wait();
    assert!(sender.join().unwrap().is_ok(), "the rover stream was not taken whole");
    eprintln!("{name}: {} output bytes in {:?}", received.len(), start.elapsed());
    let log = decode_log(&elf, &dir);
    let _ = std::fs::remove_dir_all(&dir);
    Some(SerialRun { banner, status, commands, output: received, log })
}

/// The serial firmware's USART3 output against the host stream engine's over the same bytes:
/// byte for byte, and every NMEA sentence read back by the `nmea` crate.
fn assert_serial_output_is_the_hosts(serial: &[u8], host: &[u8], summary: &shared_model::engine::stream::StreamSummary) {
    let first_difference = host.iter().zip(serial).position(|(a, b)| a != b);
    assert_eq!((first_difference, serial.len()), (None, host.len()), "USART3 output differs from the host's");
    let sentences = nmea_sentences(serial);
    assert!(sentences.len() >= 2 * summary.dle_fixes as usize, "{} sentences", sentences.len());
    for line in &sentences {
        nmea::parse_str(line.trim_end()).unwrap_or_else(|e| panic!("{line}: {e:?}"));
    }
    // The counters, every REPORT_EPOCHS epochs: the same as the host's at the same epochs.
    let counters = sentences.iter().filter(|l| l.starts_with("$GNTXT,01,01,02,ep ")).count();
    assert_eq!(counters as u32, summary.epochs / shared_model::engine::stream::REPORT_EPOCHS, "counter sentences");
}

/// The host stream engine over `rover` as the serial build runs it: the counters' `$GNTXT`
/// every `REPORT_EPOCHS` epochs (nothing lost on the host's line).
fn host_serial_run(rover: &[u8]) -> (Vec<u8>, shared_model::engine::stream::StreamSummary) {
    host_stream_run_reporting(rover, &[], |summary, out| shared_model::engine::stream::write_counters(summary, 0, out))
}

/// The Nagoya replay's first 60 epochs, rover only (undifferenced, GPS from the receiver's own
/// subframes): 107 192 bytes of UBX.
fn nagoya_rover_stream() -> Vec<u8> {
    first_epochs(&nagoya_whole_rover_stream(), 60).to_vec()
}

/// The whole Nagoya replay, rover only: 301 epochs, 524 016 bytes of UBX.
fn nagoya_whole_rover_stream() -> Vec<u8> {
    let s = load_scenario(&shipped_manifest("matrtklib_static_nagoya")).unwrap();
    replay(&s, true, MsmKind::MSM7).unwrap().rover
}

/// A whole real scenario's receiver stream through the serial ports (`serial_firmware_output`):
/// USART3 sends what the host stream engine writes, epoch by epoch, byte for byte.
#[test]
fn a_real_scenario_through_the_serial_ports_is_bit_identical_to_the_host() {
    let rover = nagoya_whole_rover_stream();
    let (host, summary) = host_serial_run(&rover);
    assert!(summary.epochs == 301 && summary.dle_fixes > 290, "{summary:?}");
    let Some(run) = serial_firmware_output("serial", Receiver::F9, vec![(rover, Duration::ZERO)], host.len()) else { return };
    assert!(run.status.contains("u-blox configured: CFG-VALSET (F9)") && run.commands == [CFG_VALSET], "{} {:?}", run.status, run.commands);
    // QEMU models no RCC: the PLL never reports lock, and the bounded wait leaves the HSI on.
    assert!(run.banner.contains("core 16 MHz HSI (no PLL lock)"), "{}", run.banner);
    assert_serial_output_is_the_hosts(&run.output, &host, &summary);
    // The serial build's statics plus this stack fit the SRAM as the snapshot's do.
    assert_stack_within_the_snapshot(&run.log);
}

/// A receiver that never answers the configuration: the firmware sends VALSET (four times,
/// 1 s apart on the core's clock: the state machine's unit tests count them), says so on
/// USART3, and then reads the stream as it comes, with the host's results byte for byte.
#[test]
fn a_receiver_that_never_answers_is_given_up_on_and_its_stream_still_read() {
    let rover = nagoya_rover_stream();
    let (host, summary) = host_serial_run(&rover);
    let Some(run) = serial_firmware_output("serial-silent", Receiver::Silent, vec![(rover, Duration::ZERO)], host.len()) else { return };
    assert!(run.status.contains("u-blox did not answer UBX 06 8A") && run.commands == [CFG_VALSET], "{} {:?}", run.status, run.commands);
    assert_serial_output_is_the_hosts(&run.output, &host, &summary);
}

/// `rover` (whole UBX frames) damaged in its first two thirds: 40 bytes of garbage (sync
/// bytes among them) after every 7th frame and one flipped bit in every 11th.
fn damaged(rover: &[u8]) -> Vec<u8> {
    let mut frames = Vec::new();
    let mut i = 0;
    while i + 6 <= rover.len() {
        let end = (i + 8 + usize::from(u16::from_le_bytes([rover[i + 4], rover[i + 5]]))).min(rover.len());
        frames.push(&rover[i..end]);
        i = end;
    }
    let mut rng = host_gnss::rng::Rng::new(0x2545_f491);
    let mut next = || rng.next_u64() as u32;
    let mut out = Vec::new();
    for (k, frame) in frames.iter().enumerate() {
        let damaging = k < 2 * frames.len() / 3;
        let mut f = frame.to_vec();
        if damaging && k % 11 == 5 {
            let at = next() as usize % f.len();
            f[at] ^= 1 << (next() % 8);
        }
        out.extend_from_slice(&f);
        if damaging && k % 7 == 3 {
            out.extend((0..40).map(|j| {
                if j % 13 == 0 {
                    0xB5
                } else if j % 13 == 1 {
                    0x62
                } else {
                    next() as u8
                }
            }));
        }
    }
    out
}

/// Faults on the serial line: garbage and flipped bits between and inside frames, and the
/// receiver falling silent for 10 s halfway. No hang, and what comes out of USART3 is what the
/// host stream engine makes of the same bytes: the epochs whose frames survive, byte for byte.
#[test]
fn a_damaged_and_interrupted_serial_stream_recovers_as_on_the_host() {
    let rover = damaged(&nagoya_rover_stream());
    let (host, summary) = host_serial_run(&rover);
    assert!(summary.rover.bad_checksum > 0 && summary.epochs < 60 && summary.dle_fixes > 30, "{summary:?}");
    eprintln!("damaged stream on the host: {summary:?}");
    let half = rover.len() / 2;
    let pieces = vec![(rover[..half].to_vec(), Duration::from_secs(10)), (rover[half..].to_vec(), Duration::ZERO)];
    let Some(run) = serial_firmware_output("serial-faults", Receiver::M8, pieces, host.len()) else { return };
    assert!(run.status.contains("(M8)") && run.commands == [CFG_VALSET, CFG_MSG, CFG_MSG, CFG_RATE], "{} {:?}", run.status, run.commands);
    assert_serial_output_is_the_hosts(&run.output, &host, &summary);
}
