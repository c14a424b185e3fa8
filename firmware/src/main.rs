//! DLE-PVT co-processor firmware (Cortex-M4F, thumbv7em-none-eabihf).
//!
//! Boot: the `shared-model` self-test (a known broadcast ephemeris, raw f64 bits logged for
//! the host to compare) and the DSP dot-product kernel against the reference kernel
//! ([`dsp::self_test`]). Then the DLE-PVT engine with the integer network runs over the
//! streams ([`shared_model::engine::stream::run`]):
//! - by default from the host's files through semihosting (QEMU): when the host provides
//!   `rover.ubx` (and optionally `base.rtcm`), it writes the result frames and NMEA to
//!   `out.bin`, then logs its counters, the SysTick ticks spent per engine stage and per layer
//!   of the network, and the stack
//!   high-water mark;
//! - with the feature `serial`, from the receiver's UBX on USART1 once it is configured
//!   ([`shared_model::wire::ubx_config`], the outcome as a `$GNTXT`), writing the result
//!   frames and NMEA to USART3 as each epoch is done, and the counters as a `$GNTXT` every
//!   20 epochs, for as long as bytes come ([`serial`]).
//!
//! Logging is `defmt` ([`log`]: frames in the host file `defmt.bin`). Static memory only;
//! malformed bytes are counted and skipped, never a panic.
#![no_std]
#![no_main]

#[cfg(feature = "serial")]
mod board;
mod clock;
mod dsp;
mod float;
#[cfg(not(feature = "serial"))]
mod host_io;
#[cfg(not(feature = "rtt"))]
mod log;
mod model;
#[cfg(feature = "serial")]
mod serial;
mod stack;

use core::mem::MaybeUninit;
use cortex_m_rt::entry;
use defmt::{error, println};
#[cfg(feature = "rtt")]
use defmt_rtt as _;
use dsp::DspDot;
#[cfg(not(feature = "serial"))]
use host_io::HostFile;
use shared_model::engine::stream::StreamState;
use shared_model::engine::{Engine, EngineConfig, IntegerNetwork, Workspace};
use shared_model::learned::inference::blob::Blob;

/// The engine's working memory, built at compile time (no stack copy).
static mut WORKSPACE: Workspace<IntegerNetwork<DspDot>> = Workspace::new(IntegerNetwork::with_kernel());
/// The stream state (the decoders' rings and digests, ephemerides, base epochs) in the
/// core-coupled RAM (ccm.x), which the runtime neither loads nor zeroes: written at boot by [`statics`].
#[link_section = ".ccmram.streams"]
static mut STREAMS: MaybeUninit<StreamState> = MaybeUninit::uninit();

/// The engine's working memory and a fresh stream state. Call once, from `main` only.
fn statics() -> (&'static mut Workspace<IntegerNetwork<DspDot>>, &'static mut StreamState) {
    // SAFETY: called once, from `main` only: these are the only references to the statics.
    unsafe { (&mut *core::ptr::addr_of_mut!(WORKSPACE), (*core::ptr::addr_of_mut!(STREAMS)).write(StreamState::new())) }
}

fn self_test() -> bool {
    match shared_model::gnss::selftest::reference_state() {
        Ok(s) => {
            println!("sat_pos_bits {=u64:016x} {=u64:016x} {=u64:016x}", s.pos.x.to_bits(), s.pos.y.to_bits(), s.pos.z.to_bits());
            println!("sat_vel_bits {=u64:016x} {=u64:016x} {=u64:016x}", s.vel.x.to_bits(), s.vel.y.to_bits(), s.vel.z.to_bits());
            println!("sat_clock_bits {=u64:016x}", s.clock_bias.to_bits());
            let (cases, mismatches) = dsp::self_test();
            println!("dsp_dot_mismatches {} of {}", mismatches, cases);
            let (float_cases, float_mismatches) = float::self_test();
            println!("float_mismatches {} of {}", float_mismatches, float_cases);
            mismatches == 0 && float_mismatches == 0
        }
        Err(_) => {
            error!("self-test failed: ephemeris evaluation error");
            false
        }
    }
}

/// The weights, or `None` (logged) when the blob is refused.
fn weights() -> Option<Blob<'static>> {
    match Blob::parse(model::BLOB) {
        Ok(b) => Some(b),
        Err(e) => {
            error!("weights refused: {}", defmt::Display2Format(&e));
            None
        }
    }
}

/// Baud rate of the receiver's and the results' serial lines.
#[cfg(feature = "serial")]
const BAUD: u32 = 115_200;

/// The receiver's measurement period asked for at boot.
#[cfg(feature = "serial")]
const PERIOD_MS: u16 = 1000;

/// Sends `text` as a `$GNTXT` sentence on the results' line.
#[cfg(feature = "serial")]
fn announce(text: &str) {
    let mut sentence: heapless::String<96> = heapless::String::new();
    let _ = shared_model::wire::nmea::txt(text, &mut sentence);
    serial::USART3.send(sentence.as_bytes());
}

/// Configures the receiver on USART1 for RXM-RAWX and RXM-SFRBX
/// ([`shared_model::wire::ubx_config`]: VALSET, or CFG-MSG and CFG-RATE for an M8, each
/// resent three times when not answered within 1 s of SysTick at `core_hz`) and announces the
/// outcome on USART3. Bytes that are not an answer are dropped: the stream is read once this
/// returns.
#[cfg(feature = "serial")]
fn configure_receiver(rover: &mut serial::SerialIn, core_hz: u32) {
    use core::fmt::Write;
    use shared_model::wire::ubx_config::{ConfigStatus, Configurator, Step};
    let mut configurator = Configurator::new(PERIOD_MS, u64::from(core_hz), 3);
    let mut decoder = shared_model::wire::ubx::FrameDecoder::<256>::new();
    let status = loop {
        board::feed_watchdog();
        match configurator.step(clock::now()) {
            Step::Send(command) => serial::USART1.send(command.bytes()),
            Step::Wait => {
                let n = rover.read_available(decoder.free_space());
                decoder.commit(n);
                while let Some(frame) = decoder.next_frame() {
                    configurator.on_frame(frame);
                }
            }
            Step::Done(status) => break status,
        }
    };
    let mut text: heapless::String<64> = heapless::String::new();
    let _ = match status {
        ConfigStatus::Configured { generation9: true } => write!(text, "u-blox configured: CFG-VALSET (F9)"),
        ConfigStatus::Configured { generation9: false } => write!(text, "u-blox configured: CFG-MSG and CFG-RATE (M8)"),
        ConfigStatus::Refused((class, id)) => write!(text, "u-blox refused UBX {class:02X} {id:02X}: stream as it is"),
        ConfigStatus::NoAnswer((class, id)) => write!(text, "u-blox did not answer UBX {class:02X} {id:02X}: stream as it is"),
    };
    announce(&text);
}

/// Runs the engine over the receiver's UBX on USART1 (undifferenced: no base link yet),
/// writing to USART3, once the receiver is configured; returns only when the blob is refused
/// or the stream engine fails.
#[cfg(feature = "serial")]
fn run_streams() -> bool {
    let Some(blob) = weights() else { return false };
    let mut out = serial::SerialOut(serial::USART3);
    let clocks = board::start_clocks();
    board::start_watchdog();
    board::start_led();
    // Listening from here on; announced on the results' line, as receivers do at boot.
    serial::ROVER_RING.reset();
    serial::USART1.enable(BAUD, &clocks, true);
    serial::USART3.enable(BAUD, &clocks, false);
    announce(if clocks.pll { "DLE-PVT co-processor ready, core 168 MHz (PLL)" } else { "DLE-PVT co-processor ready, core 16 MHz HSI (no PLL lock)" });
    let mut rover = serial::SerialIn { usart: serial::USART1, ring: &serial::ROVER_RING };
    configure_receiver(&mut rover, clocks.core_hz);
    let (work, streams) = statics();
    let mut engine = Engine::new(blob, work, EngineConfig::device());
    engine.set_clock(clock::now);
    // After every epoch: the status LED (toggled by a fix, lit without one); every
    // REPORT_EPOCHS epochs the counters on USART3 and the stack's high-water mark in the log,
    // as the run never ends.
    let (mut fixes, mut lit) = (0, false);
    let result = shared_model::engine::stream::run_reporting(streams, &mut rover, None::<&mut serial::SerialIn>, &mut engine, &mut out, |summary, out| {
        lit = summary.dle_fixes == fixes || !lit;
        fixes = summary.dle_fixes;
        board::led(lit);
        if shared_model::engine::stream::report_due(summary) {
            println!("stack_high_water_bytes {}", stack::high_water_bytes());
        }
        shared_model::engine::stream::write_counters(summary, serial::ROVER_RING.lost(), out)
    });
    error!(
        "serial stream ended: {}, rover bytes lost {}, stack high water {} bytes",
        defmt::Debug2Format(&result),
        serial::ROVER_RING.lost(),
        stack::high_water_bytes()
    );
    false
}

/// The device interrupts: the USARTs' reception ([`serial::on_interrupt`]).
#[cfg(feature = "serial")]
#[cortex_m_rt::exception]
unsafe fn DefaultHandler(irqn: i16) {
    serial::on_interrupt(irqn);
}

/// Runs the engine over the host's streams; `false` on a failure worth a non-zero exit.
#[cfg(not(feature = "serial"))]
fn run_streams() -> bool {
    let Ok(mut rover) = HostFile::read_only(b"rover.ubx\0") else {
        println!("no rover.ubx: self-test only");
        return true;
    };
    let mut base = HostFile::read_only(b"base.rtcm\0").ok();
    let Ok(mut out) = HostFile::create(b"out.bin\0") else {
        error!("cannot create out.bin");
        return false;
    };
    let Some(blob) = weights() else { return false };
    let (work, streams) = statics();
    let mut engine = Engine::new(blob, work, EngineConfig::device());
    engine.set_clock(clock::now);
    match shared_model::engine::stream::run(streams, &mut rover, base.as_mut(), &mut engine, &mut out) {
        Ok(s) => {
            println!(
                "epochs {} dle_fixes {} rover_frames {} rover_bad {} base_frames {} base_bad {} refused {} dropped_observations {} evicted_ephemerides {}",
                s.epochs,
                s.dle_fixes,
                s.rover.frames,
                s.rover.bad_checksum,
                s.base.frames,
                s.base.bad_checksum,
                s.refused,
                s.dropped_observations,
                s.evicted_ephemerides
            );
            let t = engine.stage_ticks();
            println!("stage_ticks io {} initial {} tokens {} model {} mapa {}", t[0], t[1], t[2], t[3], t[4]);
            for (layer, ticks) in engine.layer_ticks().iter().enumerate() {
                println!("layer_ticks {} {}", layer, ticks);
            }
            println!("stack_high_water_bytes {}", stack::high_water_bytes());
            true
        }
        Err(e) => {
            error!("stream error {}", defmt::Debug2Format(&e));
            false
        }
    }
}

#[entry]
fn main() -> ! {
    stack::paint();
    #[cfg(not(feature = "rtt"))]
    log::init();
    if let Some(p) = cortex_m::Peripherals::take() {
        clock::start(p.SYST);
    }
    let ok = self_test() && run_streams();
    stop(ok)
}

/// Ends the run: under QEMU the semihosting exit with `ok`'s status; on a board (`rtt`) the
/// core sleeps and the watchdog, no longer fed, resets it (serial build).
fn stop(ok: bool) -> ! {
    #[cfg(not(feature = "rtt"))]
    cortex_m_semihosting::debug::exit(if ok { cortex_m_semihosting::debug::EXIT_SUCCESS } else { cortex_m_semihosting::debug::EXIT_FAILURE });
    #[cfg(feature = "rtt")]
    let _ = ok;
    loop {
        cortex_m::asm::wfi();
    }
}

#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    error!("panic");
    stop(false)
}
