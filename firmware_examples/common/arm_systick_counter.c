/* arm_systick_counter.c -- tenet_board.h on Cortex-M: SysTick on the processor clock.
 *
 * DWT->CYCCNT reads 0 under QEMU 7.2, so the benchmark uses SysTick (CLKSOURCE = processor
 * clock, interrupt off), a 24-bit down-counter. With -icount shift=0 its ticks are a fixed number
 * of guest instructions (40 on mps2-an386 by the scouting notes); bench.c measures that ratio
 * with a loop of known length instead of trusting a constant per board. */
#include <stdint.h>

#include "tenet_board.h"

#define TENET_SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define TENET_SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define TENET_SYST_CVR (*(volatile uint32_t *)0xE000E018u)
#define TENET_SYST_ENABLE 0x1u
#define TENET_SYST_CLKSOURCE_CPU 0x4u
#define TENET_SYST_COUNTFLAG 0x10000u

const char tenet_board_counter_name[] = "systick";
const uint32_t tenet_board_counter_mask = 0x00FFFFFFu;

void tenet_board_counter_start(void)
{
    TENET_SYST_CSR = 0u;
    TENET_SYST_RVR = 0x00FFFFFFu;
    TENET_SYST_CVR = 0u; /* any write clears the counter and COUNTFLAG */
    TENET_SYST_CSR = TENET_SYST_ENABLE | TENET_SYST_CLKSOURCE_CPU;
    tenet_board_spin(256u);        /* let the first reload (0 -> RVR) happen ... */
    (void)TENET_SYST_CSR;          /* ... and clear the COUNTFLAG it may have set */
}

uint32_t tenet_board_counter_read(void)
{
    return (0x00FFFFFFu - TENET_SYST_CVR) & 0x00FFFFFFu; /* turn the down-count into an up-count */
}

int tenet_board_counter_wrapped(void)
{
    return (TENET_SYST_CSR & TENET_SYST_COUNTFLAG) != 0u; /* reading clears COUNTFLAG */
}

void tenet_board_spin(uint32_t loops)
{
    __asm__ volatile("1:\n\t"
                     "subs %0, %0, #1\n\t"
                     "bne 1b"
                     : "+r"(loops)
                     :
                     : "cc");
}
