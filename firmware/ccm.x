/* Data in the STM32F405's 64 KiB core-coupled RAM (or the QEMU builds' stand-in for it: see
   memory-netduino.x, memory-mps2.x): the stream state (firmware/src/main.rs) and, in the board
   build, the reception ring (firmware/src/serial.rs). Neither loaded nor zeroed at reset: the
   firmware writes what it keeps there at boot. The CCM is not reachable by DMA; nothing here
   is read or written by it. */
SECTIONS
{
  .ccmram (NOLOAD) : ALIGN(4)
  {
    *(.ccmram .ccmram.*);
  } > CCMRAM
}
INSERT AFTER .bss;
