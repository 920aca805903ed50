/* bench.c -- instructions per inference under QEMU (-icount shift=0), for tenet-bench mcu.
 *
 * Reads the board counter (tenet_board.h) around: nothing (the cost of two reads), two spin
 * loops of known length (units -> instructions), and TENET_FW_BENCH_RUNS inferences over the
 * recorded observations. Prints one `TENET_BENCH key=value ...` line; the Python side turns it
 * into instructions per inference. These are QEMU instruction counts, not cycles. */
#include <stdint.h>
#include <stdio.h>

#include "tenet_board.h"
#include "tenet_fw_data.h"

#ifndef TENET_FW_BENCH_RUNS
#define TENET_FW_BENCH_RUNS 16
#endif
#define TENET_FW_CALIB_LOOPS 100000u

__attribute__((noinline)) void tenet_fw_infer(const float *obs, float *act);

void tenet_fw_infer(const float *obs, float *act)
{
    tenet_policy_act(obs, act);
}

static uint32_t tenet_fw_elapsed(uint32_t start)
{
    return (tenet_board_counter_read() - start) & tenet_board_counter_mask;
}

int main(void)
{
    static float obs[TENET_FW_STEPS][TENET_FW_OBS_DIM]; /* loaded before timing starts */
    float act[TENET_FW_ACT_DIM];
    volatile uint32_t sink = 0u; /* keeps every inference observable */
    uint32_t t0, empty, spin1, spin2, policy;
    unsigned run;

    for (run = 0u; run < TENET_FW_STEPS; ++run) {
        tenet_fw_load_obs(run, obs[run]);
    }
    tenet_board_counter_start();

    t0 = tenet_board_counter_read();
    empty = tenet_fw_elapsed(t0);

    t0 = tenet_board_counter_read();
    tenet_board_spin(TENET_FW_CALIB_LOOPS);
    spin1 = tenet_fw_elapsed(t0);

    t0 = tenet_board_counter_read();
    tenet_board_spin(2u * TENET_FW_CALIB_LOOPS);
    spin2 = tenet_fw_elapsed(t0);

    t0 = tenet_board_counter_read();
    for (run = 0u; run < TENET_FW_BENCH_RUNS; ++run) {
        tenet_fw_infer(obs[run % TENET_FW_STEPS], act);
        sink ^= tenet_fw_bits(act[0]);
    }
    policy = tenet_fw_elapsed(t0);

    if (tenet_board_counter_wrapped()) {
        printf("TENET_BENCH error: the %s counter wrapped; use fewer runs\n", tenet_board_counter_name);
        return 1;
    }
    printf("TENET_BENCH counter=%s empty=%lu spin_loops=%lu spin1=%lu spin2=%lu runs=%d policy=%lu sink=0x%08lx\n",
           tenet_board_counter_name, (unsigned long)empty, (unsigned long)TENET_FW_CALIB_LOOPS,
           (unsigned long)spin1, (unsigned long)spin2, TENET_FW_BENCH_RUNS, (unsigned long)policy,
           (unsigned long)sink);
    return 0;
}
