/* QEMU riscv32 virt, -bios none: the image is loaded into DRAM at 0x80000000 and started there in
 * machine mode. The virt board has no flash for programs, so the first 4 MB of DRAM play flash
 * (code, constants, the .data image) and the next 1 MB play RAM: the same split a microcontroller
 * has, and the sizes reported are those a real part would need.
 * Symbols below are the ones picolibc's crt0-semihost and libc expect (__data_*, __bss_*,
 * __tls_*, __stack, __global_pointer$, heap bounds). */
ENTRY(_start)

MEMORY
{
    FLASH (rx)  : ORIGIN = 0x80000000, LENGTH = 4M
    RAM   (rwx) : ORIGIN = 0x80400000, LENGTH = 1M
}

PHDRS
{
    text PT_LOAD;
    ram_init PT_LOAD;
    ram PT_LOAD;
    tls PT_TLS;
}

SECTIONS
{
    .text : {
        KEEP(*(.text.init.enter))
        KEEP(*(.init .init.*))
        *(.text.unlikely .text.unlikely.*)
        *(.text.startup .text.startup.*)
        *(.text .text.*)
        KEEP(*(.fini .fini.*))
    } > FLASH :text

    .rodata : ALIGN(8) {
        *(.rodata .rodata.* .srodata .srodata.*)
    } > FLASH :text

    /* Writable input sections: kept out of .rodata so it stays read-only. */
    .init_array : ALIGN(8) {
        *(.data.rel.ro .data.rel.ro.*)
        PROVIDE_HIDDEN(__preinit_array_start = .); KEEP(*(.preinit_array)); PROVIDE_HIDDEN(__preinit_array_end = .);
        PROVIDE_HIDDEN(__init_array_start = .); KEEP(*(SORT_BY_INIT_PRIORITY(.init_array.*))) KEEP(*(.init_array)); PROVIDE_HIDDEN(__init_array_end = .);
        PROVIDE_HIDDEN(__fini_array_start = .); KEEP(*(SORT_BY_INIT_PRIORITY(.fini_array.*))) KEEP(*(.fini_array)); PROVIDE_HIDDEN(__fini_array_end = .);
    } > FLASH :text

    /* .data then .tdata: crt0 copies both with one memcpy(__data_start, __data_source, __data_size). */
    .data : ALIGN(8) {
        *(.data .data.*)
        . = ALIGN(8);
        PROVIDE(__global_pointer$ = . + 0x800);
        *(.sdata .sdata.* .sdata2.*)
    } > RAM AT > FLASH :ram_init
    __data_start = ADDR(.data);
    __data_source = LOADADDR(.data);

    .tdata : ALIGN(8) {
        *(.tdata .tdata.*)
        . = ALIGN(8);
        __data_end = .;
    } > RAM AT > FLASH :tls :ram_init
    __tls_base = ADDR(.tdata);
    __tdata_source = LOADADDR(.tdata);
    __tdata_size = SIZEOF(.tdata);
    __data_size = __data_end - __data_start;

    /* .tbss is the start of the zeroed area; .tbss_space gives it real room (the linker does not
     * advance `.` over a TLS bss section by itself). */
    .tbss (NOLOAD) : ALIGN(8) {
        *(.tbss .tbss.* .tcommon)
    } > RAM :tls :ram
    __bss_start = ADDR(.tbss);
    __tbss_size = SIZEOF(.tbss);
    __tls_size = __data_end - __tls_base + SIZEOF(.tbss);
    __tls_align = MAX(ALIGNOF(.tdata), ALIGNOF(.tbss));
    .tbss_space (NOLOAD) : {
        . = ADDR(.tbss) + SIZEOF(.tbss);
    } > RAM :ram

    .bss (NOLOAD) : ALIGN(8) {
        *(.sbss .sbss.* .bss .bss.* COMMON)
        . = ALIGN(8);
        __bss_end = .;
    } > RAM :ram
    __bss_size = __bss_end - __bss_start;

    end = __bss_end;
    __heap_start = __bss_end;
    __stack = ORIGIN(RAM) + LENGTH(RAM);
    __heap_end = __stack - 0x4000; /* 16 KB reserved for the stack */
    ASSERT(__heap_end > __heap_start, "RAM: no room left for the stack")

    /DISCARD/ : { *(.note .note.*) *(.eh_frame .eh_frame.*) }
}
