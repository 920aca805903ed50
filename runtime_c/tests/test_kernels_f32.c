/* Unit tests of runtime_c/tenet_f32.h (run by ctest).
 *
 *   test_kernels_f32            run every check, print each mismatch, exit 1 on any failure
 *   test_kernels_f32 --digest   print a hash of the exact output bits of a fixed workload; ctest
 *                               compares the digests of an -O2 and an -O3 build (must be equal)
 *
 * Tolerances: the optimised dense kernel (whichever BUILD-TIME PATH the flags select) and the
 * portable loop must equal the reference kernel bit for bit (same summation order by contract);
 * against a float64 computation a float32 dot product of n terms may differ by about
 * n * 2^-24 * sum|x*w|, so we allow 1e-6 * (1 + sum|x*w|) * n / 64. The shapes cover every
 * block size of every path (16/8/4/2/1 vectors of 16, 8 or 4 floats) and 1-3 leftover outputs.
 * The first line printed names the path (tests/test_f32_kernel_paths.py checks it).
 */
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "tenet_f32.h"

#define MAX_IN 256
#define MAX_OUT 512

static int failures = 0;

static uint32_t next_u32(uint32_t *s)
{
    /* xorshift32: deterministic, state owned by the caller */
    uint32_t x = *s;
    x ^= x << 13;
    x ^= x >> 17;
    x ^= x << 5;
    *s = x;
    return x;
}

static float uniform(uint32_t *s, float lo, float hi)
{
    return lo + (hi - lo) * (float)(next_u32(s) >> 8) * (1.0f / 16777216.0f);
}

static uint32_t bits_of(float v)
{
    uint32_t u;
    memcpy(&u, &v, sizeof u);
    return u;
}

static float make_nan(void)
{
    uint32_t u = 0x7fc00001u;
    float f;
    memcpy(&f, &u, sizeof f);
    return f;
}

static float make_inf(int sign)
{
    uint32_t u = sign < 0 ? 0xff800000u : 0x7f800000u;
    float f;
    memcpy(&f, &u, sizeof f);
    return f;
}

static void fail(const char *what, size_t index, double actual, double expected)
{
    ++failures;
    printf("FAIL %s [%zu]: actual %.9g expected %.9g\n", what, index, actual, expected);
}

static void check_dense(size_t n_in, size_t n_out, uint32_t seed)
{
    static float x[MAX_IN], w[MAX_IN * MAX_OUT], b[MAX_OUT], y[MAX_OUT], y_ref[MAX_OUT], y_cols[MAX_OUT];
    size_t i, o;
    int before = failures;
    for (i = 0; i < n_in; ++i) x[i] = uniform(&seed, -3.0f, 3.0f);
    for (i = 0; i < n_in * n_out; ++i) w[i] = uniform(&seed, -0.5f, 0.5f);
    for (o = 0; o < n_out; ++o) b[o] = uniform(&seed, -0.1f, 0.1f);
    tenet_dense_f32(x, n_in, w, b, n_out, y);
    tenet_dense_f32_ref(x, n_in, w, b, n_out, y_ref);
    tenet_dense_f32_cols(x, n_in, w, b, n_out, 0, y_cols);
    for (o = 0; o < n_out; ++o) {
        double acc = b[o], mag = 1.0, tol;
        for (i = 0; i < n_in; ++i) {
            double t = (double)x[i] * (double)w[i * n_out + o];
            acc += t;
            mag += t < 0 ? -t : t;
        }
        tol = 1e-6 * mag * (double)(n_in < 64 ? 64 : n_in) / 64.0;
        if (bits_of(y[o]) != bits_of(y_ref[o])) fail("dense_f32 vs dense_f32_ref (bits)", o, y[o], y_ref[o]);
        if (bits_of(y_cols[o]) != bits_of(y_ref[o])) fail("dense_f32_cols vs dense_f32_ref (bits)", o, y_cols[o], y_ref[o]);
        if ((double)y[o] - acc > tol || acc - (double)y[o] > tol) fail("dense_f32 vs float64", o, y[o], acc);
    }
    printf("%s dense %zux%zu\n", failures == before ? "ok  " : "FAIL", n_in, n_out);
}

static void check_elementwise(void)
{
    const float mean[6] = {1.0f, -2.0f, 0.5f, 0.0f, 3.0f, 4.0f};
    const float stdv[6] = {2.0f, 0.5f, 0.25f, 1.0f, 3.0f, 0.1f};
    float obs[6], x[6], y[8], act[8], r[5];
    const float y_in[8] = {0.5f, 1.5f, -1.5f, 1.0f, -1.0f, 0.0f, 0.0f, 0.0f};
    const float y_out[8] = {0.5f, 1.0f, -1.0f, 1.0f, -1.0f, 1.0f, -1.0f, 0.0f};
    size_t k;
    int before = failures;

    obs[0] = 3.0f; obs[1] = make_nan(); obs[2] = make_inf(1); obs[3] = make_inf(-1);
    obs[4] = 0.0f; obs[5] = 4.1f;
    tenet_normalize_f32(obs, mean, stdv, 6, x);
    if (x[0] != 1.0f) fail("normalize finite", 0, x[0], 1.0);
    for (k = 1; k < 4; ++k) if (x[k] != 0.0f) fail("normalize non-finite -> mean", k, x[k], 0.0);
    if (x[4] != (0.0f - 3.0f) / 3.0f) fail("normalize division", 4, x[4], (0.0f - 3.0f) / 3.0f);
    if (x[5] != (4.1f - 4.0f) / 0.1f) fail("normalize true division", 5, x[5], (4.1f - 4.0f) / 0.1f);

    memcpy(y, y_in, sizeof y);
    y[5] = make_inf(1); y[6] = make_inf(-1); y[7] = make_nan();
    tenet_clip_action_f32(y, 8, act);
    for (k = 0; k < 8; ++k) if (bits_of(act[k]) != bits_of(y_out[k])) fail("clip_action", k, act[k], y_out[k]);

    r[0] = -1.0f; r[1] = 0.0f; r[2] = 2.5f; r[3] = -0.0f; r[4] = 1e-30f;
    tenet_relu_f32(r, 5);
    if (r[0] != 0.0f || r[1] != 0.0f || r[2] != 2.5f || bits_of(r[3]) != 0u || r[4] != 1e-30f)
        fail("relu", 0, r[0], 0.0);

    if (!tenet_isfinite_f32(1.0f) || tenet_isfinite_f32(make_nan()) || tenet_isfinite_f32(make_inf(-1)))
        fail("isfinite", 0, 0, 1);
    if (tenet_isnan_f32(make_inf(1)) || !tenet_isnan_f32(make_nan()) || tenet_isnan_f32(0.0f))
        fail("isnan", 0, 0, 1);
    printf("%s normalize / relu / clip / isfinite\n", failures == before ? "ok  " : "FAIL");
}

/* A fixed 39-256-128-4 forward pass; its output bits hashed (FNV-1a) for the -O2/-O3 check. */
static void digest(void)
{
    static float w0[39 * 256], w1[256 * 128], w2[128 * 4];
    static float b0[256], b1[128], b2[4];
    float obs[39], x[39], h0[256], h1[128], y[4], act[4];
    float mean[39], stdv[39];
    uint32_t seed = 12345u, h = 2166136261u;
    size_t k, rep;
    for (k = 0; k < sizeof w0 / sizeof w0[0]; ++k) w0[k] = uniform(&seed, -0.2f, 0.2f);
    for (k = 0; k < sizeof w1 / sizeof w1[0]; ++k) w1[k] = uniform(&seed, -0.1f, 0.1f);
    for (k = 0; k < sizeof w2 / sizeof w2[0]; ++k) w2[k] = uniform(&seed, -0.1f, 0.1f);
    for (k = 0; k < 256; ++k) b0[k] = uniform(&seed, -0.1f, 0.1f);
    for (k = 0; k < 128; ++k) b1[k] = uniform(&seed, -0.1f, 0.1f);
    for (k = 0; k < 4; ++k) b2[k] = uniform(&seed, -0.1f, 0.1f);
    for (k = 0; k < 39; ++k) { mean[k] = uniform(&seed, -1, 1); stdv[k] = uniform(&seed, 0.1f, 2); }
    for (rep = 0; rep < 100; ++rep) {
        for (k = 0; k < 39; ++k) obs[k] = uniform(&seed, -3.0f, 3.0f);
        if (rep % 10 == 0) obs[rep % 39] = make_nan();
        tenet_normalize_f32(obs, mean, stdv, 39, x);
        tenet_dense_f32(x, 39, w0, b0, 256, h0);
        tenet_relu_f32(h0, 256);
        tenet_dense_f32(h0, 256, w1, b1, 128, h1);
        tenet_relu_f32(h1, 128);
        tenet_dense_f32(h1, 128, w2, b2, 4, y);
        tenet_clip_action_f32(y, 4, act);
        for (k = 0; k < 256; ++k) { h ^= bits_of(h0[k]); h *= 16777619u; }
        for (k = 0; k < 4; ++k) { h ^= bits_of(act[k]); h *= 16777619u; }
    }
    printf("%08lx\n", (unsigned long)h);
}

int main(int argc, char **argv)
{
    if (argc > 1 && strcmp(argv[1], "--digest") == 0) {
        digest();
        return 0;
    }
    static const size_t shapes[][2] = {
        {1, 1}, {7, 13}, {39, 256}, {256, 128}, {128, 4}, {3, 256}, /* the MT policy and friends */
        {5, 501},  /* 256 + 128 + 64 + 32 + 16 + 4 + 1: every zmm block size, then the tails */
        {9, 255},  /* 8 ymm + 4 + 2 + 1 vectors, 4 + 3 leftovers */
        {2, 3}, {2, 2}, {4, 6}, {16, 8}, {33, 12}, {64, 17}, {20, 40}, {11, 300}, {256, 511}};
    size_t k;
#if TENET_F32_VW
    printf("path: simd, %d floats per vector, up to %d vectors per block\n", TENET_F32_VW, TENET_F32_NV);
#else
    printf("path: portable\n");
#endif
    for (k = 0; k < sizeof shapes / sizeof shapes[0]; ++k) check_dense(shapes[k][0], shapes[k][1], (uint32_t)(k + 1));
    check_elementwise();
    if (failures) {
        printf("%d mismatches\n", failures);
        return 1;
    }
    printf("~~~TENET KERNEL TESTS PASSED~~~\n");
    return 0;
}
