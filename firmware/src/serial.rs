//! The STM32F405/F407 USARTs as `embedded_io` streams: the rover's reception
//! interrupt-driven into a ring buffer (the interrupt takes each byte as it arrives, so none
//! is lost while the network runs, up to the ring's size; losses are counted), transmission
//! polled.
//!
//! Registers are written directly (RM0090 §30.6): `SR`, `DR`, `BRR`, `CR1`. Clocks and pins
//! are switched on through the RCC and GPIO (USART1 on PA9/PA10, USART3 on PB10/PB11,
//! alternate function 7), the baud divisors from the bus clocks [`crate::board`] set (USART2
//! on PA2/PA3, the base's correction link, is not wired yet). QEMU's
//! netduinoplus2 models the USARTs and the NVIC but not the RCC or the GPIO ports (writes
//! there are ignored), and its USART holds back the next byte until the last one is read, so
//! nothing is lost under it.

use crate::board::{modify, read, write, GPIOA, GPIOB, RCC, RCC_AHB1ENR, RCC_APB1ENR, RCC_APB2ENR};
use core::cell::UnsafeCell;
use core::sync::atomic::{AtomicU32, AtomicUsize, Ordering};

/// `SR` bits.
const SR_ORE: u32 = 1 << 3;
const SR_RXNE: u32 = 1 << 5;
const SR_TXE: u32 = 1 << 7;
/// `CR1` bits: receiver, transmitter, reception interrupt, USART enable.
const CR1_RE: u32 = 1 << 2;
const CR1_TE: u32 = 1 << 3;
const CR1_RXNEIE: u32 = 1 << 5;
const CR1_UE: u32 = 1 << 13;

/// Bytes of the reception ring (one less is held at most). The board build (`rtt`) keeps it in
/// the 64 KiB CCM (ccm.x): 4 KiB, more than an epoch's UBX at 115 200 baud while the network
/// runs (about 2.9 KiB in 0.25 s). Under QEMU, which does not model the CCM, 512 bytes, what the
/// SRAM has to spare beside the engine (QEMU's USART holds bytes back instead of losing them).
#[cfg(feature = "rtt")]
pub const RING: usize = 4096;
/// See above.
#[cfg(not(feature = "rtt"))]
pub const RING: usize = 512;

/// One of the chip's USARTs.
#[derive(Clone, Copy)]
pub struct Usart {
    base: usize,
    /// NVIC interrupt number.
    irq: u16,
    /// RCC enable register (offset from the RCC's base) and bit.
    clock: (usize, u32),
    /// GPIO port base and the TX, RX pin numbers.
    pins: (usize, u32, u32),
}

/// USART1 (PA9 TX, PA10 RX): the rover receiver.
pub const USART1: Usart = Usart { base: 0x4001_1000, irq: 37, clock: (RCC_APB2ENR, 1 << 4), pins: (GPIOA, 9, 10) };
/// USART3 (PB10 TX, PB11 RX): the results (result frames and NMEA).
pub const USART3: Usart = Usart { base: 0x4000_4800, irq: 39, clock: (RCC_APB1ENR, 1 << 18), pins: (GPIOB, 10, 11) };

/// The NVIC's number of a device interrupt.
#[derive(Clone, Copy)]
struct Irq(u16);

// SAFETY: the numbers are the STM32F405's USART interrupt lines (37-39), all below 240.
unsafe impl cortex_m::interrupt::InterruptNumber for Irq {
    fn number(self) -> u16 {
        self.0
    }
}

impl Usart {
    /// Clocks, pins, `baud` 8N1 from the port's bus clock in `clocks`, transmitter and
    /// receiver on; with `rx_interrupt`, reception into this port's ring from its interrupt
    /// (see [`on_interrupt`]).
    pub fn enable(&self, baud: u32, clocks: &crate::board::Clocks, rx_interrupt: bool) {
        // GPIOx's clock: bit x of AHB1ENR (the ports lie 0x400 apart from GPIOA).
        modify(RCC + RCC_AHB1ENR, 0, 1 << ((self.pins.0 - GPIOA) / 0x400));
        modify(RCC + self.clock.0, 0, self.clock.1);
        let (port, tx, rx) = self.pins;
        for pin in [tx, rx] {
            // MODER: alternate function (0b10); AFRL / AFRH: AF7.
            modify(port, 0b11 << (2 * pin), 0b10 << (2 * pin));
            let (afr, shift) = (port + 0x20 + 4 * (pin as usize / 8), 4 * (pin % 8));
            modify(afr, 0xF << shift, 7 << shift);
        }
        let bus_hz = if self.clock.0 == RCC_APB2ENR { clocks.apb2_hz } else { clocks.apb1_hz };
        write(self.base + 0x08, bus_hz / baud.max(1));
        write(self.base + 0x0C, CR1_UE | CR1_TE | CR1_RE | if rx_interrupt { CR1_RXNEIE } else { 0 });
        if rx_interrupt {
            // SAFETY: the handler ([`on_interrupt`]) only touches this port's ring.
            unsafe { cortex_m::peripheral::NVIC::unmask(Irq(self.irq)) };
        }
    }

    /// Sends `bytes`, waiting for the transmit register to empty before each.
    pub fn send(&self, bytes: &[u8]) {
        for b in bytes {
            while read(self.base) & SR_TXE == 0 {}
            write(self.base + 0x04, u32::from(*b));
        }
    }
}

/// A single-producer (the interrupt), single-consumer (the main loop) byte ring.
pub struct Ring {
    bytes: UnsafeCell<[u8; RING]>,
    /// Next slot the interrupt writes, next slot the reader reads (both `< RING`).
    head: AtomicUsize,
    tail: AtomicUsize,
    /// Overruns the USART flagged: bytes lost while its interrupt was masked (the ring full)
    /// or late.
    lost: AtomicU32,
}

// SAFETY: the interrupt only writes the slot at `head` before publishing it, the reader only
// reads slots before `head` and publishes `tail` after; the indices are atomic.
unsafe impl Sync for Ring {}

impl Ring {
    const fn new() -> Ring {
        Ring { bytes: UnsafeCell::new([0; RING]), head: AtomicUsize::new(0), tail: AtomicUsize::new(0), lost: AtomicU32::new(0) }
    }

    /// Whether no byte fits.
    fn full(&self) -> bool {
        (self.head.load(Ordering::Relaxed) + 1) % RING == self.tail.load(Ordering::Acquire)
    }

    /// From the interrupt: stores `byte` (the ring is not [`Self::full`]).
    fn push(&self, byte: u8) {
        let head = self.head.load(Ordering::Relaxed);
        // SAFETY: slot `head` is not readable by the consumer until `head` moves past it.
        unsafe { (*self.bytes.get())[head] = byte };
        self.head.store((head + 1) % RING, Ordering::Release);
    }

    /// Moves the bytes held into `buf` (as many as fit); returns how many.
    fn pop_into(&self, buf: &mut [u8]) -> usize {
        let (head, mut tail) = (self.head.load(Ordering::Acquire), self.tail.load(Ordering::Relaxed));
        let mut n = 0;
        while tail != head && n < buf.len() {
            // SAFETY: slots from `tail` up to `head` were published by the producer.
            if let Some(slot) = buf.get_mut(n) {
                *slot = unsafe { (*self.bytes.get())[tail] };
            }
            tail = (tail + 1) % RING;
            n += 1;
        }
        self.tail.store(tail, Ordering::Release);
        n
    }

    /// Empties the ring and its loss count (at boot: the board build's ring is not zeroed by
    /// the runtime). Called before its interrupt is enabled.
    pub fn reset(&self) {
        self.head.store(0, Ordering::Relaxed);
        self.tail.store(0, Ordering::Relaxed);
        self.lost.store(0, Ordering::Relaxed);
    }

    /// Bytes lost so far.
    pub fn lost(&self) -> u32 {
        self.lost.load(Ordering::Relaxed)
    }
}

/// The reception ring of USART1 (the rover).
#[cfg_attr(feature = "rtt", link_section = ".ccmram")]
pub static ROVER_RING: Ring = Ring::new();

/// The USART and the ring of a reception interrupt line.
fn port(irqn: i16) -> Option<(Usart, &'static Ring)> {
    (i32::from(irqn) == i32::from(USART1.irq)).then_some((USART1, &ROVER_RING))
}

/// The device interrupt `irqn`: a USART1 reception moves the byte into its ring
/// (an overrun flagged by the USART counts as one lost byte). With the ring full the byte is
/// left in the USART and its interrupt masked until the reader makes room
/// ([`SerialIn`]): the line then overruns on a real receiver (counted), and QEMU, which sends
/// the next byte only once the last was read, waits. Other interrupts are ignored.
pub fn on_interrupt(irqn: i16) {
    let Some((usart, ring)) = port(irqn) else { return };
    let sr = read(usart.base);
    if sr & (SR_RXNE | SR_ORE) == 0 {
        return;
    }
    if ring.full() {
        // Masked in the NVIC rather than in the USART: QEMU 7.2 keeps its interrupt line
        // raised until the data register is read.
        cortex_m::peripheral::NVIC::mask(Irq(usart.irq));
        return;
    }
    if sr & SR_ORE != 0 {
        ring.lost.fetch_add(1, Ordering::Relaxed);
    }
    // Reading DR clears RXNE and, after the SR read, ORE.
    ring.push(read(usart.base + 0x04) as u8);
}

/// A reception ring as a blocking `embedded_io` reader: waits (asleep) for at least one byte;
/// a serial line never ends, so it never returns 0 for a non-empty buffer. `usart` is the
/// ring's port, whose reception interrupt it unmasks again once it has taken bytes.
pub struct SerialIn {
    /// The port.
    pub usart: Usart,
    /// Its reception ring.
    pub ring: &'static Ring,
}

/// A USART's transmitter as an `embedded_io` writer.
pub struct SerialOut(pub Usart);

/// Serial I/O does not fail (losses are counted in the ring).
#[derive(Debug, Clone, Copy)]
pub struct Never;

impl embedded_io::Error for Never {
    fn kind(&self) -> embedded_io::ErrorKind {
        embedded_io::ErrorKind::Other
    }
}

impl embedded_io::ErrorType for SerialIn {
    type Error = Never;
}

impl SerialIn {
    /// Moves the bytes received so far into `buf` (as many as fit) without waiting; returns
    /// how many.
    pub fn read_available(&mut self, buf: &mut [u8]) -> usize {
        cortex_m::interrupt::disable();
        let n = self.ring.pop_into(buf);
        if n > 0 {
            // Room again: the interrupt unmasked (a byte held back raises it at once).
            // SAFETY: its handler only touches this port's ring.
            unsafe { cortex_m::peripheral::NVIC::unmask(Irq(self.usart.irq)) };
        }
        // SAFETY: interrupts were on before (the main loop runs with them on).
        unsafe { cortex_m::interrupt::enable() };
        n
    }
}

impl embedded_io::Read for SerialIn {
    fn read(&mut self, buf: &mut [u8]) -> Result<usize, Never> {
        if buf.is_empty() {
            return Ok(0);
        }
        loop {
            // Woken at least by SysTick's interrupt (crate::clock): the watchdog is fed while
            // the line is silent too.
            crate::board::feed_watchdog();
            // Checked with interrupts masked, so that a byte arriving between the check and
            // the sleep still wakes it (WFI wakes on a pending interrupt).
            cortex_m::interrupt::disable();
            let n = self.ring.pop_into(buf);
            if n == 0 {
                cortex_m::asm::wfi();
            } else {
                // Room again: the interrupt unmasked (a byte held back raises it at once).
                // SAFETY: its handler only touches this port's ring.
                unsafe { cortex_m::peripheral::NVIC::unmask(Irq(self.usart.irq)) };
            }
            // SAFETY: interrupts were on before (the main loop runs with them on).
            unsafe { cortex_m::interrupt::enable() };
            if n > 0 {
                return Ok(n);
            }
        }
    }
}

impl embedded_io::ErrorType for SerialOut {
    type Error = Never;
}

impl embedded_io::Write for SerialOut {
    fn write(&mut self, buf: &[u8]) -> Result<usize, Never> {
        self.0.send(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> Result<(), Never> {
        Ok(())
    }
}
