/* STM32F405RG, the board build (`rtt`): 1 MiB flash, 128 KiB SRAM, 64 KiB core-coupled RAM
   (CCM: the stream state and the reception ring, through ccm.x). The QEMU builds link
   memory-netduino.x or memory-mps2.x. */
MEMORY
{
  FLASH  : ORIGIN = 0x08000000, LENGTH = 1024K
  RAM    : ORIGIN = 0x20000000, LENGTH = 128K
  CCMRAM : ORIGIN = 0x10000000, LENGTH = 64K
}
