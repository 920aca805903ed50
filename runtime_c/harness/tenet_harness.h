/* Host harness glue: binds a generated policy header to fixed names.
 *
 * The build (CMake or tenet.codegen.host) writes `tenet_harness_config.h` next to the
 * objects, containing:
 *     #include "/path/to/policy.h"
 *     #define TENET_HARNESS_ACT        <name>_act
 *     #define TENET_HARNESS_OBS_DIM    <NAME>_OBS_DIM
 *     #define TENET_HARNESS_ACT_DIM    <NAME>_ACT_DIM
 *     #define TENET_HARNESS_PARAM_COUNT <NAME>_PARAM_COUNT
 * and, for a policy bank, TENET_HARNESS_ACT_TASK <name>_act_task and TENET_HARNESS_TASK_COUNT
 * <NAME>_TASK_COUNT (TENET_HARNESS_ACT then runs task 0).
 */
#ifndef TENET_HARNESS_H
#define TENET_HARNESS_H

#include "tenet_harness_config.h"

#if defined(_WIN32)
#define TENET_HARNESS_EXPORT __declspec(dllexport)
#else
#define TENET_HARNESS_EXPORT __attribute__((visibility("default")))
#endif

/* Deterministic test observations: xorshift32 noise of about unit scale, state owned by caller. */
static inline float tenet_harness_noise(uint32_t *s)
{
    uint32_t x = *s;
    x ^= x << 13;
    x ^= x >> 17;
    x ^= x << 5;
    *s = x;
    return -2.0f + 4.0f * (float)(x >> 8) * (1.0f / 16777216.0f);
}

#endif
