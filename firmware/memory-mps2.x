/* QEMU mps2-an386 (Cortex-M4F, the same core and FPU as the STM32F405): 4 MiB code SRAM,
   4 MiB data SRAM, the last 64 KiB of which stand for the STM32F405's core-coupled RAM (ccm.x).
   Used by bench/firmware_instructions.sh, whose deterministic instruction count needs this
   board's 25 MHz SysTick (the tests run on netduinoplus2). */
MEMORY
{
  FLASH  : ORIGIN = 0x00000000, LENGTH = 4096K
  RAM    : ORIGIN = 0x20000000, LENGTH = 4032K
  CCMRAM : ORIGIN = 0x203F0000, LENGTH = 64K
}
