//! A monotonic tick counter from the SysTick down-counter (24 bits, core clock), extended in
//! software; read often enough (every stage of an epoch) that it never wraps twice unseen.
//! Under QEMU with `-icount shift=0` one guest instruction is 1 ns of virtual time, so on
//! mps2-an386 (25 MHz system clock) one tick is 40 executed instructions.

use cortex_m::peripheral::SYST;

const RELOAD: u32 = 0x00FF_FFFF;

static mut LAST: u32 = RELOAD;
static mut TOTAL: u64 = 0;

/// Starts SysTick from the core clock, free-running; in the serial build with its interrupt
/// at every wrap (handled by doing nothing), so that the reader's sleep wakes up to feed the
/// watchdog while the line is silent.
pub fn start(mut syst: SYST) {
    syst.set_clock_source(cortex_m::peripheral::syst::SystClkSource::Core);
    syst.set_reload(RELOAD);
    syst.clear_current();
    #[cfg(feature = "serial")]
    syst.enable_interrupt();
    syst.enable_counter();
}

/// Ticks since [`start`].
pub fn now() -> u64 {
    let current = SYST::get_current() & RELOAD;
    // SAFETY: single-threaded firmware without interrupts touching these statics.
    unsafe {
        let elapsed = LAST.wrapping_sub(current) & RELOAD;
        LAST = current;
        TOTAL += u64::from(elapsed);
        TOTAL
    }
}
