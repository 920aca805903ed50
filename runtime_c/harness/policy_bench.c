/* Control-frequency benchmark of one generated policy: the policy called in a plain C loop.
 *
 *   policy_bench [calls_per_repeat [repeats]]     default 20000 x 50, after 20000 warm-up calls
 *   policy_bench --check                          NaN/Inf/huge observations -> finite actions in
 *                                                 [-1, 1]; exit 1 on any violation (ctest)
 *   policy_bench --digest                         hash of the action bits for 1000 observations
 *                                                 (ctest compares an -O2 and an -O3 build)
 *
 * Prints one JSON object. Each call gets a different observation from a table of 64 and an
 * empty asm barrier stops the compiler from hoisting the (pure) policy out of the loop.
 */
#define _POSIX_C_SOURCE 199309L
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "tenet_harness.h"

#define N_OBS 64

static double now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e9 + (double)ts.tv_nsec;
}

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static float special(int which)
{
    const uint32_t table[4] = {0x7fc00000u, 0x7f800000u, 0xff800000u, 0x7f7fffffu};
    float f;
    memcpy(&f, &table[which & 3], sizeof f);
    return f;
}

static int check(void)
{
    static float obs[TENET_HARNESS_OBS_DIM], act[TENET_HARNESS_ACT_DIM];
    uint32_t seed = 7u;
    int bad = 0, trial, i, k;
    for (trial = 0; trial < 400; ++trial) {
        for (i = 0; i < TENET_HARNESS_OBS_DIM; ++i) obs[i] = tenet_harness_noise(&seed) * (float)(1 + trial % 7);
        if (trial >= 100) {
            for (k = 0; k < 1 + trial % 5; ++k) obs[(trial * 7 + k * 13) % TENET_HARNESS_OBS_DIM] = special(trial + k);
        }
        if (trial >= 300) {
            for (i = 0; i < TENET_HARNESS_OBS_DIM; ++i) obs[i] = special(trial + i);
        }
        TENET_HARNESS_ACT(obs, act);
        for (k = 0; k < TENET_HARNESS_ACT_DIM; ++k) {
            if (!(act[k] >= -1.0f && act[k] <= 1.0f)) {
                printf("FAIL trial %d act[%d] = %g\n", trial, k, (double)act[k]);
                ++bad;
            }
        }
    }
    printf("{\"check\": \"%s\", \"violations\": %d}\n", bad ? "FAIL" : "ok", bad);
    return bad ? 1 : 0;
}

static int digest(void)
{
    static float obs[TENET_HARNESS_OBS_DIM], act[TENET_HARNESS_ACT_DIM];
    uint32_t seed = 99u, h = 2166136261u, u;
    int trial, i, k;
    for (trial = 0; trial < 1000; ++trial) {
        for (i = 0; i < TENET_HARNESS_OBS_DIM; ++i) obs[i] = tenet_harness_noise(&seed);
        TENET_HARNESS_ACT(obs, act);
        for (k = 0; k < TENET_HARNESS_ACT_DIM; ++k) {
            memcpy(&u, &act[k], sizeof u);
            h ^= u;
            h *= 16777619u;
        }
    }
    printf("%08lx\n", (unsigned long)h);
    return 0;
}

int main(int argc, char **argv)
{
    static float obs[N_OBS][TENET_HARNESS_OBS_DIM];
    static float act[TENET_HARNESS_ACT_DIM];
    static double per_call[1000];
    long calls = 20000, repeats = 50, r, c;
    uint32_t seed = 1u;
    double checksum = 0.0, t0;
    int i, k;
    if (argc > 1 && strcmp(argv[1], "--check") == 0) return check();
    if (argc > 1 && strcmp(argv[1], "--digest") == 0) return digest();
    if (argc > 1) calls = atol(argv[1]);
    if (argc > 2) repeats = atol(argv[2]);
    if (calls < 1 || repeats < 1 || repeats > 1000) {
        fprintf(stderr, "usage: policy_bench [calls_per_repeat>=1 [repeats 1..1000]]\n");
        return 2;
    }
    for (k = 0; k < N_OBS; ++k)
        for (i = 0; i < TENET_HARNESS_OBS_DIM; ++i) obs[k][i] = tenet_harness_noise(&seed);
    for (c = 0; c < 20000; ++c) {
        TENET_HARNESS_ACT(obs[c % N_OBS], act);
        __asm__ volatile("" : : "r"(act) : "memory");
    }
    for (r = 0; r < repeats; ++r) {
        t0 = now_ns();
        for (c = 0; c < calls; ++c) {
            TENET_HARNESS_ACT(obs[c % N_OBS], act);
            __asm__ volatile("" : : "r"(act) : "memory");
        }
        per_call[r] = (now_ns() - t0) / (double)calls / 1000.0;
        checksum += (double)act[0];
    }
    qsort(per_call, (size_t)repeats, sizeof per_call[0], cmp_double);
    printf("{\"us_per_call_median\": %.6f, \"us_per_call_min\": %.6f, \"us_per_call_max\": %.6f, "
           "\"calls_per_repeat\": %ld, \"repeats\": %ld, \"param_count\": %ld, \"checksum\": %.6f}\n",
           per_call[repeats / 2], per_call[0], per_call[repeats - 1], calls, repeats,
           (long)TENET_HARNESS_PARAM_COUNT, checksum);
    return 0;
}
