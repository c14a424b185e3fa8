//! Stack high-water mark: the free RAM between the end of the statics and the stack is
//! painted at boot; the lowest overwritten word later tells how deep the stack went.
//! (QEMU 7.2's netduinoplus2 does not model the core-coupled RAM, so the stack shares the
//! 128 KiB SRAM with the statics; a stack that outgrew the gap would silently run into them.)

const PAINT: u32 = 0x5AA5_5AA5;
/// Words just below the current stack pointer left unpainted at boot (the painter's frame).
const MARGIN_WORDS: usize = 64;

extern "C" {
    static mut __sheap: u32;
    static _stack_start: u32;
}

fn bounds() -> (*mut u32, *mut u32) {
    // Only the addresses of the linker symbols are taken.
    (core::ptr::addr_of_mut!(__sheap), core::ptr::addr_of!(_stack_start) as *mut u32)
}

/// Paints the unused stack area (call first thing in `main`).
pub fn paint() {
    let (low, _) = bounds();
    let sp = cortex_m::register::msp::read() as usize as *mut u32;
    let mut p = low;
    // SAFETY: [__sheap, sp − margin) is RAM that no live object uses yet.
    unsafe {
        let end = sp.sub(MARGIN_WORDS);
        while p < end {
            p.write_volatile(PAINT);
            p = p.add(1);
        }
    }
}

/// Bytes of stack used at the deepest point so far.
pub fn high_water_bytes() -> usize {
    let (low, top) = bounds();
    let mut p = low;
    // SAFETY: reads words of RAM between the statics and the stack top.
    unsafe {
        while p < top && p.read_volatile() == PAINT {
            p = p.add(1);
        }
    }
    top as usize - p as usize
}
