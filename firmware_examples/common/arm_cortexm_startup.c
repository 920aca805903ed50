/* arm_cortexm_startup.c -- vector table and reset code shared by the Cortex-M examples.
 *
 * Reset_Handler enables the FPU where the build has one (__ARM_FP), copies .data from flash,
 * zeroes .bss, opens newlib's semihosting handles (rdimon), runs main and exits through
 * semihosting with main's return value, which QEMU turns into its own exit code. Every fault
 * prints its name over semihosting and exits with a non-zero status instead of hanging, so a
 * crash under `qemu-system-arm` fails the run quickly.
 *
 * Built with -nostartfiles: nothing of newlib's crt0 runs. Symbols come from the linker script
 * (common/arm_cortexm_sections.ld).
 */
#include <stdint.h>
#include <stdlib.h>

extern uint32_t __stack;       /* initial stack pointer: top of RAM */
extern uint32_t __data_load;   /* .data image in flash */
extern uint32_t __data_start;
extern uint32_t __data_end;
extern uint32_t __bss_start__;
extern uint32_t __bss_end__;

extern int main(void);
extern void initialise_monitor_handles(void);

void Reset_Handler(void);
void tenet_fault_nmi(void);
void tenet_fault_hard(void);
void tenet_fault_memmanage(void);
void tenet_fault_bus(void);
void tenet_fault_usage(void);
void tenet_fault_secure(void);
void tenet_fault_unexpected(void);

#define TENET_SEMIHOST_SYS_WRITE0 0x04u
#define TENET_SEMIHOST_SYS_EXIT 0x18u
#define TENET_ADP_STOPPED_RUNTIME_ERROR 0x20023u /* ADP_Stopped_RunTimeErrorUnknown: QEMU exits 1 */

/* One semihosting call (Arm semihosting spec: BKPT 0xAB on M-profile, op in r0, arg in r1). */
static uint32_t tenet_semihost(uint32_t op, uint32_t arg)
{
    register uint32_t r0 __asm__("r0") = op;
    register uint32_t r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xab" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

/* Report a fault and stop QEMU with a non-zero exit status; libc is not trusted here. */
static void tenet_fault_exit(const char *what)
{
    tenet_semihost(TENET_SEMIHOST_SYS_WRITE0, (uint32_t)(uintptr_t)"TENET FAULT: ");
    tenet_semihost(TENET_SEMIHOST_SYS_WRITE0, (uint32_t)(uintptr_t)what);
    tenet_semihost(TENET_SEMIHOST_SYS_WRITE0, (uint32_t)(uintptr_t)"\n");
    for (;;) {
        tenet_semihost(TENET_SEMIHOST_SYS_EXIT, TENET_ADP_STOPPED_RUNTIME_ERROR);
    }
}

void tenet_fault_nmi(void) { tenet_fault_exit("NMI"); }
void tenet_fault_hard(void) { tenet_fault_exit("HardFault"); }
void tenet_fault_memmanage(void) { tenet_fault_exit("MemManage"); }
void tenet_fault_bus(void) { tenet_fault_exit("BusFault"); }
void tenet_fault_usage(void) { tenet_fault_exit("UsageFault"); }
void tenet_fault_secure(void) { tenet_fault_exit("SecureFault"); }
void tenet_fault_unexpected(void) { tenet_fault_exit("unexpected exception or interrupt"); }

/* newlib's exit() runs __libc_fini_array, which calls _fini (normally from crti.o, absent with
 * -nostartfiles). Nothing needs finalising in C firmware. */
void _init(void);
void _fini(void);
void _init(void) {}
void _fini(void) {}

void Reset_Handler(void)
{
    uint32_t *src, *dst;
#if defined(__ARM_FP)
    /* CPACR: full access to CP10/CP11 (the FPU) before any float instruction runs. */
    *(volatile uint32_t *)0xE000ED88u |= 0xFu << 20;
    __asm__ volatile("dsb\n\tisb" ::: "memory");
#endif
    for (src = &__data_load, dst = &__data_start; dst < &__data_end;) {
        *dst++ = *src++;
    }
    for (dst = &__bss_start__; dst < &__bss_end__;) {
        *dst++ = 0u;
    }
    initialise_monitor_handles();
    exit(main()); /* flushes stdio, then rdimon's _exit reports the status over semihosting */
}

typedef void (*tenet_vector)(void);

/* Exceptions 0..15; no peripheral interrupt is enabled, so none has a slot. */
__attribute__((section(".vectors"), used)) const tenet_vector tenet_vectors[16] = {
    (tenet_vector)(uintptr_t)&__stack,
    Reset_Handler,
    tenet_fault_nmi,
    tenet_fault_hard,
    tenet_fault_memmanage,
    tenet_fault_bus,
    tenet_fault_usage,
    tenet_fault_secure,     /* SecureFault on Armv8-M Mainline, reserved before */
    0, 0, 0,
    tenet_fault_unexpected, /* SVCall */
    tenet_fault_unexpected, /* DebugMonitor */
    0,
    tenet_fault_unexpected, /* PendSV */
    tenet_fault_unexpected, /* SysTick (the benchmark polls it with the interrupt off) */
};
