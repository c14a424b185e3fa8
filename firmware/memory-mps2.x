/* QEMU mps2-an386 (Cortex-M4F, the same core and FPU as the STM32F405): 4 MiB code SRAM,
   4 MiB data SRAM. Used by the host-vs-firmware stream tests, whose stack does not yet fit
   the STM32F405's RAM (docs/RESULTS.md, firmware section). */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 4096K
  RAM   : ORIGIN = 0x20000000, LENGTH = 4096K
}
