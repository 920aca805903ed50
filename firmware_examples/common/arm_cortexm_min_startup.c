/* arm_cortexm_min_startup.c -- startup for the no-libc image (tenet_min.elf): what a product
 * build of a policy costs in flash, without newlib, stdio or heap.
 *
 * Reset_Handler enables the FPU where there is one, copies .data, zeroes .bss, runs main and
 * reports main's return value as QEMU's exit code through semihosting SYS_EXIT_EXTENDED
 * (reason ADP_Stopped_ApplicationExit, subcode = status). Faults exit with status 1 (SYS_EXIT
 * with a run-time-error reason), so a crash fails the run instead of hanging it.
 * Linked with -nostdlib and libgcc only (soft-float and 64-bit helpers).
 */
#include <stdint.h>

extern uint32_t __stack;
extern uint32_t __data_load;
extern uint32_t __data_start;
extern uint32_t __data_end;
extern uint32_t __bss_start__;
extern uint32_t __bss_end__;

extern int main(void);

void Reset_Handler(void);
void tenet_min_fault(void);

#define TENET_SEMIHOST_SYS_EXIT 0x18u
#define TENET_SEMIHOST_SYS_EXIT_EXTENDED 0x20u
#define TENET_ADP_STOPPED_APPLICATION_EXIT 0x20026u
#define TENET_ADP_STOPPED_RUNTIME_ERROR 0x20023u

static uint32_t tenet_min_semihost(uint32_t op, uint32_t arg)
{
    register uint32_t r0 __asm__("r0") = op;
    register uint32_t r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xab" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

void tenet_min_fault(void)
{
    for (;;) {
        tenet_min_semihost(TENET_SEMIHOST_SYS_EXIT, TENET_ADP_STOPPED_RUNTIME_ERROR);
    }
}

void Reset_Handler(void)
{
    uint32_t *src, *dst;
    uint32_t block[2];
#if defined(__ARM_FP)
    *(volatile uint32_t *)0xE000ED88u |= 0xFu << 20; /* CPACR: CP10/CP11 full access */
    __asm__ volatile("dsb\n\tisb" ::: "memory");
#endif
    for (src = &__data_load, dst = &__data_start; dst < &__data_end;) {
        *dst++ = *src++;
    }
    for (dst = &__bss_start__; dst < &__bss_end__;) {
        *dst++ = 0u;
    }
    block[0] = TENET_ADP_STOPPED_APPLICATION_EXIT;
    block[1] = (uint32_t)main();
    for (;;) {
        tenet_min_semihost(TENET_SEMIHOST_SYS_EXIT_EXTENDED, (uint32_t)(uintptr_t)block);
    }
}

typedef void (*tenet_min_vector)(void);

__attribute__((section(".vectors"), used)) const tenet_min_vector tenet_min_vectors[16] = {
    (tenet_min_vector)(uintptr_t)&__stack,
    Reset_Handler,
    tenet_min_fault, tenet_min_fault, tenet_min_fault, tenet_min_fault, tenet_min_fault, tenet_min_fault,
    0, 0, 0,
    tenet_min_fault, tenet_min_fault, 0, tenet_min_fault, tenet_min_fault,
};
