/* tenet_fw_data.h -- pulls in the policy and the generated data, and checks they fit together.
 *
 * tenet_policy.h    the policy under test (a tenet-export header; default the golden data/tenet_policy.h)
 * tenet_obs.h       TENET_FW_STEPS recorded observations as float32 bit patterns
 * tenet_expected.h  the actions the HOST build of the same header computed for them (bits)
 * All three are written into the build tree by tenet.codegen.mcu_data at CMake configure time. */
#ifndef TENET_FW_DATA_H
#define TENET_FW_DATA_H

#include <stdint.h>
#include <string.h>

#include "tenet_policy.h"
#include "tenet_obs.h"
#include "tenet_expected.h"

typedef char tenet_fw_obs_dim_matches[(TENET_FW_OBS_DIM == TENET_POLICY_OBS_DIM) ? 1 : -1];
typedef char tenet_fw_act_dim_matches[(TENET_FW_ACT_DIM == TENET_POLICY_ACT_DIM) ? 1 : -1];

static inline float tenet_fw_f32(uint32_t bits)
{
    float value;
    memcpy(&value, &bits, sizeof value);
    return value;
}

static inline uint32_t tenet_fw_bits(float value)
{
    uint32_t bits;
    memcpy(&bits, &value, sizeof bits);
    return bits;
}

/* Observation `step` of the recording as floats. */
static inline void tenet_fw_load_obs(unsigned step, float *obs)
{
    unsigned k;
    for (k = 0; k < TENET_FW_OBS_DIM; ++k) {
        obs[k] = tenet_fw_f32(tenet_fw_obs_bits[step][k]);
    }
}

#endif /* TENET_FW_DATA_H */
