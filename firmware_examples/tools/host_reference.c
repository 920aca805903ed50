/* host_reference.c -- the HOST build of a policy header: prints the actions it computes for the
 * recorded observations as IEEE-754 bit patterns, one step per line ("step: 0x... 0x...").
 * tenet.codegen.mcu_data compiles it with the host C compiler and -ffp-contract=off, the same
 * contract the firmware is built with, and turns its output into tenet_expected.h. */
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "tenet_policy.h"
#include "tenet_obs.h"

typedef char tenet_ref_obs_dim_matches[(TENET_FW_OBS_DIM == TENET_POLICY_OBS_DIM) ? 1 : -1];

int main(void)
{
    unsigned step, k;
    for (step = 0u; step < TENET_FW_STEPS; ++step) {
        float obs[TENET_POLICY_OBS_DIM];
        float act[TENET_POLICY_ACT_DIM];
        for (k = 0u; k < TENET_POLICY_OBS_DIM; ++k) {
            memcpy(&obs[k], &tenet_fw_obs_bits[step][k], sizeof obs[k]);
        }
        tenet_policy_act(obs, act);
        printf("%u:", step);
        for (k = 0u; k < TENET_POLICY_ACT_DIM; ++k) {
            uint32_t bits;
            memcpy(&bits, &act[k], sizeof bits);
            printf(" 0x%08lx", (unsigned long)bits);
        }
        printf("\n");
    }
    return 0;
}
