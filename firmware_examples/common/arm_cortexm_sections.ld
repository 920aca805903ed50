/* arm_cortexm_sections.ld -- section layout shared by the Cortex-M examples.
 * Each target's link.ld defines MEMORY { FLASH, RAM } and INCLUDEs this file.
 * .data lives in RAM and is loaded from FLASH (`> RAM AT > FLASH`): an explicit AT(addr) once
 * overflowed flash silently here, this form makes the linker check both regions. */
ENTRY(Reset_Handler)

SECTIONS
{
    .vectors : {
        KEEP(*(.vectors))
    } > FLASH

    .text : {
        *(.text .text.*)
        *(.glue_7 .glue_7t .vfp11_veneer .v4_bx)
        KEEP(*(.init)) KEEP(*(.fini))
    } > FLASH

    .rodata : ALIGN(8) {
        *(.rodata .rodata.*)
    } > FLASH

    /* Constructor/destructor tables are writable input sections: kept apart so .rodata stays
     * read-only (size tools count a writable section as data). */
    .init_array : ALIGN(4) {
        PROVIDE_HIDDEN(__preinit_array_start = .); KEEP(*(.preinit_array)); PROVIDE_HIDDEN(__preinit_array_end = .);
        PROVIDE_HIDDEN(__init_array_start = .); KEEP(*(SORT(.init_array.*))) KEEP(*(.init_array)); PROVIDE_HIDDEN(__init_array_end = .);
        PROVIDE_HIDDEN(__fini_array_start = .); KEEP(*(SORT(.fini_array.*))) KEEP(*(.fini_array)); PROVIDE_HIDDEN(__fini_array_end = .);
    } > FLASH

    .ARM.exidx : {
        *(.ARM.exidx* .gnu.linkonce.armexidx.*)
    } > FLASH

    .data : ALIGN(4) {
        __data_start = .;
        *(.data .data.*)
        . = ALIGN(4);
        __data_end = .;
    } > RAM AT > FLASH
    __data_load = LOADADDR(.data);

    .bss (NOLOAD) : ALIGN(4) {
        __bss_start__ = .;
        *(.bss .bss.*)
        *(COMMON)
        . = ALIGN(8);
        __bss_end__ = .;
    } > RAM

    /* newlib's _sbrk grows the heap up from `end`; the stack grows down from the top of RAM. */
    end = .;
    __end__ = .;
    __stack = ORIGIN(RAM) + LENGTH(RAM);
    /* At least this much must stay free between .bss and the top of RAM (stack + printf heap). */
    ASSERT(__stack - end >= 0x2000, "RAM: less than 8 KB left for stack and heap")

    /DISCARD/ : { *(.ARM.extab*) }
}
