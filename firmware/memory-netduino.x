/* QEMU netduinoplus2 (the STM32F405 as QEMU 7.2 models it): 1 MiB flash, the 128 KiB SRAM, and
   in place of the 64 KiB core-coupled RAM at 0x1000_0000, which QEMU does not model, the
   64 KiB that QEMU maps after the SRAM (its SRAM region is 192 KiB, the chip's SRAM and CCM
   together). The tests' builds link the CCM's sections (ccm.x) there; the board build (`rtt`)
   links memory.x, the chip's real map. */
MEMORY
{
  FLASH  : ORIGIN = 0x08000000, LENGTH = 1024K
  RAM    : ORIGIN = 0x20000000, LENGTH = 128K
  CCMRAM : ORIGIN = 0x20020000, LENGTH = 64K
}
