/* QEMU mps2-an386 (Cortex-M4F, the same core and FPU as the STM32F405): 4 MiB code SRAM,
   4 MiB data SRAM. Used by bench/firmware_instructions.sh, whose deterministic instruction
   count needs this board's 25 MHz SysTick (the tests run on netduinoplus2). */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 4096K
  RAM   : ORIGIN = 0x20000000, LENGTH = 4096K
}
