/* QEMU lm3s6965evb (Stellaris LM3S6965, Cortex-M3, no FPU): 256 KB flash, 64 KB SRAM. */
MEMORY
{
    FLASH (rx)  : ORIGIN = 0x00000000, LENGTH = 256K
    RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 64K
}
INCLUDE arm_cortexm_sections.ld
