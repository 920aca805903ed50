/* QEMU mps2-an505 (Cortex-M33), secure aliases: code SRAM at 0x10000000, SRAM at 0x38000000.
 * The core resets in Secure state with its vector table at 0x10000000. */
MEMORY
{
    FLASH (rx)  : ORIGIN = 0x10000000, LENGTH = 4M
    RAM   (rwx) : ORIGIN = 0x38000000, LENGTH = 4M
}
INCLUDE arm_cortexm_sections.ld
