//! The STM32F405's clock tree and independent watchdog (serial build), by their registers
//! (RM0090 §6.3 RCC, §3.9 flash interface, §21 IWDG):
//! - the core at 168 MHz from the 16 MHz HSI through the PLL (M 16, N 336, P 2, Q 7: 48 MHz
//!   for USB), the flash at 5 wait states with prefetch and both caches on first, the AHB at
//!   168 MHz, APB1 at 42 MHz (USART3), APB2 at 84 MHz (USART1);
//! - the independent watchdog from the LSI (about 32 kHz, 17-47 kHz) divided by 256, reloaded
//!   at 1 000: about 8 s, at least 5.4 s, longer than an epoch on the HSI (2.6 s);
//! - the status LED on PC1 (the Adafruit Feather STM32F405's red LED): it toggles at every
//!   epoch with a DLE fix and stays lit through epochs without one, so a receiver running at
//!   1 Hz blinks it at 0.5 Hz while fixing.
//!
//! Every wait for the hardware is bounded: QEMU 7.2 models neither the RCC, the flash
//! interface nor the IWDG (reads give 0, writes do nothing), so there the PLL never reports
//! lock, the wait gives up and the chip stays on the HSI, which [`start_clocks`] returns (and
//! the firmware announces).

/// The clocks the chip runs on.
#[derive(Clone, Copy)]
pub struct Clocks {
    /// Core and SysTick.
    pub core_hz: u32,
    /// APB1 (USART2, USART3) and APB2 (USART1, USART6).
    pub apb1_hz: u32,
    /// See [`Self::apb1_hz`].
    pub apb2_hz: u32,
    /// Whether the PLL locked (168 MHz) or the chip stayed on the HSI (16 MHz).
    pub pll: bool,
}

/// The RCC's base, and its registers' offsets from it.
pub const RCC: usize = 0x4002_3800;
const RCC_CR: usize = 0x00;
const RCC_PLLCFGR: usize = 0x04;
const RCC_CFGR: usize = 0x08;
pub const RCC_AHB1ENR: usize = 0x30;
pub const RCC_APB1ENR: usize = 0x40;
pub const RCC_APB2ENR: usize = 0x44;
const FLASH_ACR: usize = 0x4002_3C00;
/// GPIO ports (0x400 apart).
pub const GPIOA: usize = 0x4002_0000;
pub const GPIOB: usize = 0x4002_0400;
const GPIOC: usize = 0x4002_0800;
/// The LED's pin on GPIOC.
const LED_PIN: u32 = 1;
const IWDG_KR: usize = 0x4000_3000;
const IWDG_PR: usize = 0x4000_3004;
const IWDG_RLR: usize = 0x4000_3008;

const CR_PLLON: u32 = 1 << 24;
const CR_PLLRDY: u32 = 1 << 25;
/// PLLM 16 (1 MHz in), PLLN 336 (336 MHz VCO), PLLP 2 (code 0), PLLQ 7, source HSI (bit 22 clear).
const PLLCFGR: u32 = 16 | (336 << 6) | (7 << 24);
/// LATENCY 5 wait states, PRFTEN, ICEN, DCEN.
const ACR: u32 = 5 | (1 << 8) | (1 << 9) | (1 << 10);
/// PPRE1 /4, PPRE2 /2 (HPRE /1).
const CFGR_PRESCALERS: u32 = (0b101 << 10) | (0b100 << 13);
/// SW = PLL, and SWS (the clock switched to) = PLL.
const CFGR_SW_PLL: u32 = 0b10;
const CFGR_SWS_PLL: u32 = 0b10 << 2;
/// Register reads a ready flag gets: the PLL locks within about 100 µs, some 1 600 reads on
/// the HSI.
const READY_POLLS: u32 = 100_000;

/// A peripheral register of the STM32F405 (RM0090 §2.3), read.
pub fn read(address: usize) -> u32 {
    // SAFETY: `address` is one of this chip's memory-mapped registers, 4-byte aligned.
    unsafe { core::ptr::read_volatile(address as *const u32) }
}

/// A peripheral register written.
pub fn write(address: usize, value: u32) {
    // SAFETY: as in `read`.
    unsafe { core::ptr::write_volatile(address as *mut u32, value) }
}

/// A peripheral register's `clear` bits cleared and `set` bits set.
pub fn modify(address: usize, clear: u32, set: u32) {
    write(address, read(address) & !clear | set);
}

/// Whether `done(read(address))` holds within [`READY_POLLS`] reads.
fn becomes(address: usize, done: impl Fn(u32) -> bool) -> bool {
    (0..READY_POLLS).any(|_| done(read(address)))
}

/// Switches the core to 168 MHz through the PLL; stays on the 16 MHz HSI when the PLL does not
/// lock or the switch is not confirmed.
pub fn start_clocks() -> Clocks {
    const HSI: Clocks = Clocks { core_hz: 16_000_000, apb1_hz: 16_000_000, apb2_hz: 16_000_000, pll: false };
    write(RCC + RCC_PLLCFGR, PLLCFGR);
    modify(RCC + RCC_CR, 0, CR_PLLON);
    if !becomes(RCC + RCC_CR, |cr| cr & CR_PLLRDY != 0) {
        return HSI;
    }
    // Wait states before the faster clock; the prescalers before the switch.
    write(FLASH_ACR, ACR);
    if !becomes(FLASH_ACR, |acr| acr & 0xF == ACR & 0xF) {
        return HSI;
    }
    write(RCC + RCC_CFGR, CFGR_PRESCALERS);
    write(RCC + RCC_CFGR, CFGR_PRESCALERS | CFGR_SW_PLL);
    if !becomes(RCC + RCC_CFGR, |cfgr| cfgr & (0b11 << 2) == CFGR_SWS_PLL) {
        // Back to the HSI with undivided buses.
        write(RCC + RCC_CFGR, 0);
        return HSI;
    }
    Clocks { core_hz: 168_000_000, apb1_hz: 42_000_000, apb2_hz: 84_000_000, pll: true }
}

/// Starts the independent watchdog (it cannot be stopped); [`feed_watchdog`] at least every
/// 5 s from then on.
pub fn start_watchdog() {
    write(IWDG_KR, 0x5555); // unlock PR and RLR
    write(IWDG_PR, 6); // LSI / 256
    write(IWDG_RLR, 1000);
    write(IWDG_KR, 0xAAAA); // reload
    write(IWDG_KR, 0xCCCC); // start
}

/// Reloads the watchdog's counter.
pub fn feed_watchdog() {
    write(IWDG_KR, 0xAAAA);
}

/// The status LED's pin as a push-pull output, off.
pub fn start_led() {
    modify(RCC + RCC_AHB1ENR, 0, 1 << 2); // GPIOC's clock
    modify(GPIOC, 0b11 << (2 * LED_PIN), 0b01 << (2 * LED_PIN)); // MODER: output
    led(false);
}

/// The status LED on or off (GPIOC's BSRR: set or reset the pin).
pub fn led(on: bool) {
    write(GPIOC + 0x18, if on { 1 << LED_PIN } else { 1 << (LED_PIN + 16) });
}
