/* STM32F405RG as modelled by QEMU's netduinoplus2: 1 MiB flash, 128 KiB SRAM (+64 KiB CCM, unused). */
MEMORY
{
  FLASH : ORIGIN = 0x08000000, LENGTH = 1024K
  RAM   : ORIGIN = 0x20000000, LENGTH = 128K
}
