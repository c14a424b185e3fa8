//! The `defmt` global logger: encoded log frames go to the host file `defmt.bin` through
//! semihosting (a real board sends the same bytes over RTT or a UART); `defmt-print -e <elf>
//! < defmt.bin` turns them back into text. Before [`init`] (or when the host refuses the
//! file) log frames are dropped.

use core::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use cortex_m_semihosting::{nr, syscall};

/// Semihosting handle of `defmt.bin`; `usize::MAX` while there is none.
static HANDLE: AtomicUsize = AtomicUsize::new(usize::MAX);
/// Interrupts were enabled when the current frame began.
static INTERRUPTS_WERE_ON: AtomicBool = AtomicBool::new(false);
static mut ENCODER: defmt::Encoder = defmt::Encoder::new();

/// Opens `defmt.bin` on the host for the log frames.
pub fn init() {
    let path = b"defmt.bin\0";
    // SAFETY: OPEN reads the NUL-terminated path, which outlives the call.
    let handle = unsafe { syscall!(OPEN, path.as_ptr(), nr::open::W_TRUNC_BINARY, path.len() - 1) };
    HANDLE.store(handle, Ordering::Relaxed);
}

fn write_out(bytes: &[u8]) {
    let handle = HANDLE.load(Ordering::Relaxed);
    if handle != usize::MAX {
        // SAFETY: WRITE reads `bytes.len()` bytes of `bytes`.
        unsafe {
            syscall!(WRITE, handle, bytes.as_ptr(), bytes.len());
        }
    }
}

#[defmt::global_logger]
struct SemihostingLogger;

// SAFETY: a frame is written from `acquire` to `release` with interrupts masked, so no
// other log frame can begin meanwhile and the encoder is never used concurrently.
unsafe impl defmt::Logger for SemihostingLogger {
    fn acquire() {
        let primask = cortex_m::register::primask::read();
        cortex_m::interrupt::disable();
        INTERRUPTS_WERE_ON.store(primask.is_active(), Ordering::Relaxed);
        // SAFETY: exclusive access (interrupts masked).
        unsafe { (*core::ptr::addr_of_mut!(ENCODER)).start_frame(write_out) }
    }

    unsafe fn flush() {}

    unsafe fn release() {
        // SAFETY: exclusive access (interrupts masked) until they are restored.
        unsafe { (*core::ptr::addr_of_mut!(ENCODER)).end_frame(write_out) };
        if INTERRUPTS_WERE_ON.load(Ordering::Relaxed) {
            // SAFETY: restores the state found in `acquire`.
            unsafe { cortex_m::interrupt::enable() };
        }
    }

    unsafe fn write(bytes: &[u8]) {
        // SAFETY: exclusive access (interrupts masked).
        unsafe { (*core::ptr::addr_of_mut!(ENCODER)).write(bytes, write_out) }
    }
}
