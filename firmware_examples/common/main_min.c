/* main_min.c -- the no-stdio check image: run the policy over the recorded observations and
 * return the number of action entries that differ from the host build's bits (0 = bit-exact).
 * No printf, no libc: with arm_cortexm_min_startup.c this is a complete product-like image, and
 * its size is what the policy really costs in flash. */
#include <stdint.h>

#include "tenet_fw_data.h"

__attribute__((noinline)) void tenet_fw_infer(const float *obs, float *act);

void tenet_fw_infer(const float *obs, float *act)
{
    tenet_policy_act(obs, act);
}

int main(void)
{
    unsigned step, k;
    int mismatches = 0;
    for (step = 0u; step < TENET_FW_STEPS; ++step) {
        float obs[TENET_FW_OBS_DIM];
        float act[TENET_FW_ACT_DIM];
        tenet_fw_load_obs(step, obs);
        tenet_fw_infer(obs, act);
        for (k = 0u; k < TENET_FW_ACT_DIM; ++k) {
            mismatches += tenet_fw_bits(act[k]) != tenet_fw_expected_bits[step][k];
        }
    }
    return mismatches > 100 ? 100 : mismatches;
}
