/* main.c -- run the policy over recorded observations; exit 0 only if every action matches the
 * host build bit for bit.
 *
 * Prints each action vector over semihosting (decimal and IEEE-754 bits), then either the magic
 * line `~~~TENET FIRMWARE OK~~~` or one line per mismatching action entry (step, index, got,
 * expected) and their count. main's return value becomes QEMU's exit code.
 *
 * Bit-exact equality is the right tolerance here, not 1e-6: target and host run the same C with
 * -ffp-contract=off, and IEEE-754 add/mul/div are correctly rounded on every FPU and in libgcc's
 * soft-float, so any difference is a real defect (toolchain flag, kernel, or data). */
#include <stdint.h>
#include <stdio.h>

#include "tenet_fw_data.h"

#ifndef TENET_FW_TARGET
#define TENET_FW_TARGET "unknown target"
#endif

/* Kept out of line so -fstack-usage reports the stack of one inference by itself. */
__attribute__((noinline)) void tenet_fw_infer(const float *obs, float *act);

void tenet_fw_infer(const float *obs, float *act)
{
    tenet_policy_act(obs, act);
}

int main(void)
{
    unsigned step, k, mismatches = 0u;
    printf("TeNet firmware on %s: %d obs -> %d act, %ld parameters, %d recorded steps\n",
           TENET_FW_TARGET, TENET_POLICY_OBS_DIM, TENET_POLICY_ACT_DIM,
           (long)TENET_POLICY_PARAM_COUNT, TENET_FW_STEPS);
    for (step = 0u; step < TENET_FW_STEPS; ++step) {
        float obs[TENET_FW_OBS_DIM];
        float act[TENET_FW_ACT_DIM];
        tenet_fw_load_obs(step, obs);
        tenet_fw_infer(obs, act);
        printf("step %2u act", step);
        for (k = 0u; k < TENET_FW_ACT_DIM; ++k) {
            printf(" %+.9g (0x%08lx)", (double)act[k], (unsigned long)tenet_fw_bits(act[k]));
        }
        printf("\n");
        for (k = 0u; k < TENET_FW_ACT_DIM; ++k) {
            const uint32_t got = tenet_fw_bits(act[k]);
            const uint32_t want = tenet_fw_expected_bits[step][k];
            if (got != want) {
                printf("MISMATCH step %u index %u got 0x%08lx (%+.9g) expected 0x%08lx (%+.9g)\n",
                       step, k, (unsigned long)got, (double)act[k], (unsigned long)want,
                       (double)tenet_fw_f32(want));
                ++mismatches;
            }
        }
    }
    if (mismatches != 0u) {
        printf("TENET FIRMWARE FAILED: %u of %u action entries differ from the host build\n",
               mismatches, (unsigned)(TENET_FW_STEPS * TENET_FW_ACT_DIM));
        return 1;
    }
    printf("~~~TENET FIRMWARE OK~~~\n");
    return 0;
}
