/* riscv_counter.c -- tenet_board.h on RISC-V: the minstret CSR (machine mode, -bios none).
 *
 * QEMU 7.2 derives minstret from its instruction counter when run with -icount; without -icount
 * it returns host ticks, so the benchmark must run with `-icount shift=0`. bench.c still
 * calibrates with a loop of known length, which checks that one unit is one instruction. */
#include <stdint.h>

#include "tenet_board.h"

const char tenet_board_counter_name[] = "minstret";
const uint32_t tenet_board_counter_mask = 0xFFFFFFFFu;

void tenet_board_counter_start(void)
{
}

uint32_t tenet_board_counter_read(void)
{
    uint32_t value;
    /* GCC 12 splits Zicsr out of rv32imac; enable it for this one instruction only, so the
     * multilib (and picolibc) selected by -march stays the plain rv32imac one. */
    __asm__ volatile(".option push\n\t"
                     ".option arch, +zicsr\n\t"
                     "csrr %0, minstret\n\t"
                     ".option pop"
                     : "=r"(value));
    return value; /* low 32 bits; wraps after 4.29e9 instructions, far beyond one benchmark */
}

int tenet_board_counter_wrapped(void)
{
    return 0;
}

void tenet_board_spin(uint32_t loops)
{
    __asm__ volatile("1:\n\t"
                     "addi %0, %0, -1\n\t"
                     "bnez %0, 1b"
                     : "+r"(loops));
}
