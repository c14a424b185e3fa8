/* The board build's (`rtt`) data in the STM32F405's 64 KiB core-coupled RAM: the reception
   ring (firmware/src/serial.rs). Not loaded and not zeroed at reset: the firmware resets it
   at boot. Linked by build.rs with the `rtt` feature only (QEMU does not model the CCM). */
SECTIONS
{
  .ccmram (NOLOAD) : ALIGN(4)
  {
    *(.ccmram .ccmram.*);
  } > CCMRAM
}
INSERT AFTER .bss;
