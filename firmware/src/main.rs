//! DLE-PVT co-processor firmware (Cortex-M4F, thumbv7em-none-eabihf).
//!
//! For now the boot self-test of the `shared-model` core ([`shared_model::selftest`]): it
//! evaluates a known broadcast ephemeris and prints the raw f64 bits of the result over
//! semihosting, so the host system test can compare them bit for bit. The UBX/RTCM ingest and
//! the engine follow (see the firmware issue).
#![no_std]
#![no_main]

use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hprintln};

#[entry]
fn main() -> ! {
    match shared_model::selftest::reference_state() {
        Ok(s) => {
            hprintln!("sat_pos_bits {:016x} {:016x} {:016x}", s.pos.x.to_bits(), s.pos.y.to_bits(), s.pos.z.to_bits());
            hprintln!("sat_vel_bits {:016x} {:016x} {:016x}", s.vel.x.to_bits(), s.vel.y.to_bits(), s.vel.z.to_bits());
            hprintln!("sat_clock_bits {:016x}", s.clock_bias.to_bits());
            debug::exit(debug::EXIT_SUCCESS);
        }
        Err(_) => {
            hprintln!("self-test failed: ephemeris evaluation error");
            debug::exit(debug::EXIT_FAILURE);
        }
    }
    loop {
        cortex_m::asm::wfi();
    }
}

#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    debug::exit(debug::EXIT_FAILURE);
    loop {
        cortex_m::asm::wfi();
    }
}
