/* QEMU mps2-an386 (Cortex-M4F, AN386 FPGA image):
   code memory (ZBT SSRAM1, where QEMU loads -kernel) at 0x0000_0000, 4 MiB;
   data memory (ZBT SSRAM2/3) at 0x2000_0000, 4 MiB. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 4M
  RAM   : ORIGIN = 0x20000000, LENGTH = 4M
}
