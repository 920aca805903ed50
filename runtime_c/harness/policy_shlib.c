/* Shared library around one generated policy header, for cffi (tenet.codegen.host).
 * Plain C ABI, so cffi's ABI mode (ffi.dlopen) can call it without a compiler at load time. */
#include <stddef.h>
#include <stdint.h>

#include "tenet_harness.h"

TENET_HARNESS_EXPORT void tenet_harness_act(const float *obs, float *act);
TENET_HARNESS_EXPORT void tenet_harness_act_batch(const float *obs, float *act, size_t n);
TENET_HARNESS_EXPORT int tenet_harness_obs_dim(void);
TENET_HARNESS_EXPORT int tenet_harness_act_dim(void);
TENET_HARNESS_EXPORT long tenet_harness_param_count(void);
TENET_HARNESS_EXPORT void tenet_harness_act_task(size_t task, const float *obs, float *act);
TENET_HARNESS_EXPORT int tenet_harness_task_count(void);

/* One observation (OBS_DIM floats) -> one action (ACT_DIM floats). */
void tenet_harness_act(const float *obs, float *act)
{
    TENET_HARNESS_ACT(obs, act);
}

/* n observations, row-major (n, OBS_DIM) -> (n, ACT_DIM); one C call for a whole batch. */
void tenet_harness_act_batch(const float *obs, float *act, size_t n)
{
    size_t k;
    for (k = 0; k < n; ++k) {
        TENET_HARNESS_ACT(obs + k * TENET_HARNESS_OBS_DIM, act + k * TENET_HARNESS_ACT_DIM);
    }
}

int tenet_harness_obs_dim(void) { return TENET_HARNESS_OBS_DIM; }
int tenet_harness_act_dim(void) { return TENET_HARNESS_ACT_DIM; }
long tenet_harness_param_count(void) { return (long)TENET_HARNESS_PARAM_COUNT; }

/* A bank's policy `task` (TENET_HARNESS_ACT_TASK); a plain header is a bank of one. Out of range:
 * zeros, as a bank's <name>_act_task does. */
void tenet_harness_act_task(size_t task, const float *obs, float *act)
{
#if defined(TENET_HARNESS_ACT_TASK)
    TENET_HARNESS_ACT_TASK(task, obs, act);
#else
    size_t k;
    if (task != 0) {
        for (k = 0; k < TENET_HARNESS_ACT_DIM; ++k) act[k] = 0.0f;
        return;
    }
    TENET_HARNESS_ACT(obs, act);
#endif
}

#if defined(TENET_HARNESS_TASK_COUNT)
int tenet_harness_task_count(void) { return TENET_HARNESS_TASK_COUNT; }
#else
int tenet_harness_task_count(void) { return 1; }
#endif
