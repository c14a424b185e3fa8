/* STM32F405RG: 1 MiB flash, 128 KiB SRAM, 64 KiB core-coupled RAM (CCM: used only by the
   board build, `rtt`, through ccm.x; QEMU's netduinoplus2 does not model it). */
MEMORY
{
  FLASH  : ORIGIN = 0x08000000, LENGTH = 1024K
  RAM    : ORIGIN = 0x20000000, LENGTH = 128K
  CCMRAM : ORIGIN = 0x10000000, LENGTH = 64K
}
