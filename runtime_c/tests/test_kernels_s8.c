/* Unit tests of runtime_c/tenet_s8.h (run by ctest), one source for every kernel path.
 *
 *   test_kernels_s8            run every check, print each mismatch, exit 1 on any failure
 *   test_kernels_s8 --digest   hash of the exact output bits of a fixed 39-256-128-4 workload
 *
 * Built several ways by CMake: the portable loop at -O2 (-DTENET_S8_NO_SIMD -DTENET_S8_NO_HOST),
 * -DTENET_S8_EMULATE_DSP (the SXTB16/SMLAD loop on portable emulations of the instructions),
 * -O3 -march=native (the AVX-512 VNNI path where the CPU has it), the AVX2 intrinsics at -O2/-O3
 * (-mavx2 -mfma -mno-avx512f) and on AVX-VNNI (-mavxvnni), and the blocked host loop of
 * 64-bit hosts auto-vectorised at -march=native/haswell/x86-64 (-DTENET_S8_NO_SIMD); ctest
 * requires identical digests. tests/test_c_aarch64.py builds it for AArch64 (NEON smlal and
 * sdot) and runs it under qemu-aarch64 against the x86 digest. Tolerance: 0 LSB
 * everywhere. Weights are written here in the logical (out, in) order and packed into the
 * INTERLEAVED LAYOUT by this file's own packer; the path under test is compared with an independent
 * int64 computation on the logical weights, and the rounding rules with hand-made cases.
 */
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "tenet_s8.h"

#define MAX_ROW 1104
#define MAX_OUT 320

static int failures = 0;

static const char *path_name(void)
{
#if TENET_S8_DSP
    return TENET_S8_DSP == 1 ? "dsp" : "dsp-emulated";
#elif TENET_S8_AVX512
    return "avx512-vnni";
#elif TENET_S8_AVX2
    return TENET_S8_AVX2 == 2 ? "avx-vnni" : "avx2";
#elif TENET_S8_NEON
    return TENET_S8_NEON == 2 ? "neon-dotprod" : "neon";
#elif TENET_S8_HOST
    return "host";
#else
    return "portable";
#endif
}

static uint32_t next_u32(uint32_t *s)
{
    uint32_t x = *s;
    x ^= x << 13;
    x ^= x >> 17;
    x ^= x << 5;
    *s = x;
    return x;
}

static int32_t irange(uint32_t *s, int32_t lo, int32_t hi) /* uniform integer in [lo, hi] */
{
    return lo + (int32_t)(next_u32(s) % (uint32_t)(hi - lo + 1));
}

static float make_bits(uint32_t u)
{
    float f;
    memcpy(&f, &u, sizeof f);
    return f;
}

static void fail_int(const char *what, size_t index, long long actual, long long expected)
{
    ++failures;
    printf("FAIL %s [%zu]: actual %lld expected %lld\n", what, index, actual, expected);
}

/* The rule written out independently of the kernel: int64 throughout. */
static int spec_requant(long long acc, long long mult, unsigned shift)
{
    long long v;
    if (acc <= 0) return 0;
    v = (acc * mult + (1LL << (shift - 1))) / (1LL << shift); /* non-negative: / is floor */
    return v > 127 ? 127 : (int)v;
}

/* The INTERLEAVED LAYOUT, written out here independently of the kernels: logical (n_out, row)
 * row-major weights -> (row / 4, n_out, 4). */
static void pack_layout(const int8_t *logical, size_t n_out, size_t row, int8_t *packed)
{
    size_t o, i;
    for (o = 0; o < n_out; ++o) {
        for (i = 0; i < row; ++i) {
            packed[4 * n_out * (i / 4) + 4 * o + i % 4] = logical[o * row + i];
        }
    }
}

/* mode 0: random inputs in [-127, 127]; 1: extreme alternating +-127; 2: inputs in [0, 127] as
 * after a ReLU (vpdpbusd with x as the unsigned operand on AVX-512 hosts); 3: extreme inputs and biases at the
 * exporter's bound |b| = 2^31 - 1 - 127 * sum|w| (sums reach +-(2^31 - 1): the signed vpdpbusd
 * trick's intermediate int32 sums wrap around and must cancel exactly). */
static void check_dense(size_t n_in, size_t n_out, uint32_t seed, int mode)
{
    static int8_t x[MAX_ROW], wl[MAX_OUT * MAX_ROW], w[MAX_OUT * MAX_ROW], y[MAX_OUT];
    static int32_t b[MAX_OUT], mult[MAX_OUT];
    static uint8_t shift[MAX_OUT];
    static float scale[MAX_OUT], act[MAX_OUT];
    static long long want_acc[MAX_OUT];
    uint32_t scratch[MAX_ROW / 2];
    const size_t row = (n_in + 3u) / 4u * 4u;
    size_t i, o;
    int before = failures;
    const int extreme = mode == 1 || mode == 3;
    for (i = 0; i < row; ++i) x[i] = (int8_t)(i < n_in ? (extreme ? (i % 2 ? 127 : -127) : irange(&seed, mode == 2 ? 0 : -127, 127)) : 0);
    for (o = 0; o < n_out; ++o) {
        long long l1 = 0;
        for (i = 0; i < row; ++i) {
            wl[o * row + i] = (int8_t)(i < n_in ? (extreme ? (i % 2 ? 127 : -127) * (o % 2 ? 1 : -1) : irange(&seed, -127, 127)) : 0);
            l1 += wl[o * row + i] < 0 ? -wl[o * row + i] : wl[o * row + i];
        }
        b[o] = mode == 3 ? (int32_t)((o % 4 < 2 ? 1 : -1) * (2147483647LL - 127 * l1)) : irange(&seed, -200000, 200000);
        mult[o] = (int32_t)(0x40000000u + (next_u32(&seed) & 0x3fffffffu));
        shift[o] = (uint8_t)irange(&seed, mode == 3 ? 50 : 30, mode == 3 ? 62 : 44);
        scale[o] = 1.0f / (float)(1 << 20);
    }
    pack_layout(wl, n_out, row, w);
    tenet_dense_relu_s8(x, row, w, b, mult, shift, n_out, scratch, y);
    for (o = 0; o < n_out; ++o) {
        long long acc = b[o];
        int want;
        int32_t got;
        for (i = 0; i < n_in; ++i) acc += (long long)x[i] * (long long)wl[o * row + i];
        want_acc[o] = acc;
        got = tenet_dot_s8_ref(x, w + 4 * o, row, 4 * n_out, b[o]);
        if (got != acc) fail_int("dot_s8_ref vs int64", o, got, acc);
        want = spec_requant(acc, mult[o], shift[o]);
        if (y[o] != want) fail_int("dense_relu_s8 vs spec", o, y[o], want);
    }
    tenet_dense_out_s8(x, row, w, b, scale, n_out, scratch, act);
    for (o = 0; o < n_out; ++o) {
        float v = (float)(int32_t)want_acc[o] * scale[o];
        v = v > 1.0f ? 1.0f : (v < -1.0f ? -1.0f : v);
        if (memcmp(&v, &act[o], sizeof v) != 0) fail_int("dense_out_s8 vs ref (float bits)", o, (long long)(act[o] * 1e6f), (long long)(v * 1e6f));
    }
    printf("%s dense %zux%zu%s (path %s)\n", failures == before ? "ok  " : "FAIL", n_in, n_out,
           mode == 1 ? " extreme" : (mode == 2 ? " non-negative" : (mode == 3 ? " at the int32 bound" : "")), path_name());
}

static void check_requant(void)
{
    /* round half up at exactly half; saturation; acc <= 0 -> 0; large shift */
    struct { int32_t acc, mult; uint32_t shift; int want; } cases[] = {
        {1, 1 << 30, 31, 1},            /* 0.5 -> 1 (half up) */
        {3, 1 << 30, 31, 2},            /* 1.5 -> 2 */
        {5, 1 << 30, 31, 3},            /* 2.5 -> 3 */
        {1, (1 << 30) - 1, 31, 0},      /* just below half -> 0 */
        {0, 0x7fffffff, 1, 0},
        {-5, 0x7fffffff, 31, 0},
        {(int32_t)0x7fffffff, 0x7fffffff, 62, 1}, /* (2^31-1)^2 / 2^62 = 0.99.. -> 1 */
        {1000, 0x7fffffff, 31, 127},    /* saturates */
        {254, 1 << 30, 32, 64},         /* 63.5 -> 64 */
    };
    size_t k;
    int before = failures;
    for (k = 0; k < sizeof cases / sizeof cases[0]; ++k) {
        const int got = tenet_requant_relu_s8(cases[k].acc, cases[k].mult, cases[k].shift);
        if (got != cases[k].want) fail_int("requant_relu_s8", k, got, cases[k].want);
        if (spec_requant(cases[k].acc, cases[k].mult, cases[k].shift) != cases[k].want) fail_int("spec_requant", k, 0, 0);
    }
    printf("%s requant rounding\n", failures == before ? "ok  " : "FAIL");
}

/* The rounding rule through the whole layer (the vector requantisation on SIMD paths): x = (1, 0,
 * 0, 0), W[o][0] = 1, so acc = b[o] + 1; every shift 1..62, halves, saturation, acc <= 0. */
static void check_requant_layer(void)
{
    static int8_t wl[MAX_OUT * 4], w[MAX_OUT * 4], y[MAX_OUT];
    static int32_t b[MAX_OUT], mult[MAX_OUT];
    static uint8_t shift[MAX_OUT];
    const int8_t x[4] = {1, 0, 0, 0};
    uint32_t scratch[2], seed = 77u;
    size_t o;
    int before = failures;
    for (o = 0; o < MAX_OUT; ++o) {
        const uint32_t s = 1u + (uint32_t)(o % 62u);
        wl[o * 4] = 1; wl[o * 4 + 1] = 0; wl[o * 4 + 2] = 0; wl[o * 4 + 3] = 0;
        mult[o] = o % 3 == 0 ? (int32_t)0x40000000 : (int32_t)(0x40000000u + (next_u32(&seed) & 0x3fffffffu));
        shift[o] = (uint8_t)s;
        if (o % 5 == 0) {
            b[o] = -irange(&seed, 1, 1000);                     /* acc <= 0 */
        } else if (o % 5 == 1 && s >= 31u && s <= 37u) {
            b[o] = (int32_t)((2u * irange(&seed, 0, 126) + 1u) << (s - 31u)) - 1; /* exactly k + 0.5 when mult = 2^30 */
        } else if (o % 5 == 2) {
            b[o] = 2147483646;                                  /* acc = 2^31 - 1: saturates unless shift is large */
        } else {
            b[o] = irange(&seed, 0, 1 << (s < 31u ? s / 2u : 30u));
        }
    }
    pack_layout(wl, MAX_OUT, 4, w);
    tenet_dense_relu_s8(x, 4, w, b, mult, shift, MAX_OUT, scratch, y);
    for (o = 0; o < MAX_OUT; ++o) {
        const int want = spec_requant((long long)b[o] + 1, mult[o], shift[o]);
        if (y[o] != want) fail_int("requant in dense_relu_s8", o, y[o], want);
    }
    printf("%s requant rounding through the layer, shifts 1..62 (path %s)\n", failures == before ? "ok  " : "FAIL", path_name());
}

static void check_input(void)
{
    /* mean 0, mul 1: x = round_half_away(obs) clamped; plus non-finite -> mean -> 0 */
    const float obs[] = {0.5f, -0.5f, 0.49999997f, -0.49999997f, 1.5f, -2.5f, 126.5f, 127.49f,
                         1e30f, -1e30f, 0.0f, -0.0f, 3.2f, -3.7f};
    const int want[] = {1, -1, 0, 0, 2, -3, 127, 127, 127, -127, 0, 0, 3, -4};
    const size_t n = sizeof obs / sizeof obs[0];
    float mean[16], mul[16], in[16];
    int8_t x[16];
    size_t k;
    int before = failures;
    for (k = 0; k < 16; ++k) { mean[k] = 0.0f; mul[k] = 1.0f; }
    tenet_quantize_input_s8(obs, mean, mul, n, x);
    for (k = 0; k < n; ++k) if (x[k] != want[k]) fail_int("quantize_input_s8", k, x[k], want[k]);
    /* non-finite -> mean -> 0; a huge difference (overflow to Inf) clamps */
    in[0] = make_bits(0x7fc00000u); in[1] = make_bits(0x7f800000u); in[2] = make_bits(0xff800000u);
    in[3] = 3.0e38f; mean[3] = -3.0e38f;
    in[4] = 2.0f; mean[4] = 1.0f; mul[4] = 2.25f; /* (2 - 1) * 2.25 = 2.25 -> 2 */
    in[5] = 2.0f; mean[5] = 1.0f; mul[5] = 2.5f;  /* 2.5 -> 3 */
    for (k = 0; k < 3; ++k) mean[k] = 5.0f;
    tenet_quantize_input_s8(in, mean, mul, 6, x);
    if (x[0] != 0 || x[1] != 0 || x[2] != 0) fail_int("quantize_input_s8 non-finite", 0, x[0] | x[1] | x[2], 0);
    if (x[3] != 127) fail_int("quantize_input_s8 overflow", 3, x[3], 127);
    if (x[4] != 2 || x[5] != 3) fail_int("quantize_input_s8 normaliser", 4, x[4] * 10 + x[5], 23);
    printf("%s input quantisation\n", failures == before ? "ok  " : "FAIL");
}

#if TENET_S8_DSP
static void check_dsp_primitives(void)
{
    /* the instructions' definitions, checked on hand-made words */
    int before = failures;
    /* bytes 0 (0x01) and 2 (0xff) -> halfwords 0x0001, 0xffff; bytes 1, 3 -> 0x007f, 0xff80 */
    if (tenet_s8_sxtb16(0x80ff7f01u) != 0xffff0001u) fail_int("sxtb16", 0, (long long)tenet_s8_sxtb16(0x80ff7f01u), 0xffff0001LL);
    if (tenet_s8_sxtb16_ror8(0x80ff7f01u) != 0xff80007fu) fail_int("sxtb16 ror8", 0, (long long)tenet_s8_sxtb16_ror8(0x80ff7f01u), 0xff80007fLL);
    if (tenet_s8_smlad(0xffff0002u, 0x00030004u, 10) != 10 + 8 - 3) fail_int("smlad", 0, tenet_s8_smlad(0xffff0002u, 0x00030004u, 10), 15);
    if (tenet_s8_smlad(0x80008000u, 0x80008000u, 0) != (int32_t)0x80000000u) fail_int("smlad wrap", 0, tenet_s8_smlad(0x80008000u, 0x80008000u, 0), (long long)(int32_t)0x80000000u);
    printf("%s SXTB16 / SMLAD semantics\n", failures == before ? "ok  " : "FAIL");
}
#endif

/* A fixed 39-256-128-4 int8 forward pass; hash of every hidden byte and action bit. */
static void digest(void)
{
    static int8_t l0[256 * 40], l1[128 * 256], l2[4 * 128], w0[256 * 40], w1[128 * 256], w2[4 * 128];
    static int32_t b0[256], b1[128], b2[4], m0[256], m1[128];
    static uint8_t s0[256], s1[128];
    float obs[39], mean[39], mul[39], scale[4], act[4];
    int8_t x[40], h0[256], h1[128];
    uint32_t scratch[128], seed = 4242u, h = 2166136261u, u;
    size_t k, rep;
    for (k = 0; k < sizeof l0; ++k) l0[k] = (int8_t)((k % 40) < 39 ? irange(&seed, -127, 127) : 0);
    for (k = 0; k < sizeof l1; ++k) l1[k] = (int8_t)irange(&seed, -127, 127);
    for (k = 0; k < sizeof l2; ++k) l2[k] = (int8_t)irange(&seed, -127, 127);
    pack_layout(l0, 256, 40, w0);
    pack_layout(l1, 128, 256, w1);
    pack_layout(l2, 4, 128, w2);
    for (k = 0; k < 256; ++k) { b0[k] = irange(&seed, -3000, 3000); m0[k] = 0x40000000 + irange(&seed, 0, 0x3fffffff); s0[k] = (uint8_t)irange(&seed, 40, 42); }
    for (k = 0; k < 128; ++k) { b1[k] = irange(&seed, -3000, 3000); m1[k] = 0x40000000 + irange(&seed, 0, 0x3fffffff); s1[k] = (uint8_t)irange(&seed, 40, 42); }
    for (k = 0; k < 4; ++k) { b2[k] = irange(&seed, -3000, 3000); scale[k] = 1.0f / 30000.0f; }
    for (k = 0; k < 39; ++k) { mean[k] = (float)irange(&seed, -100, 100) / 64.0f; mul[k] = 10.0f + (float)irange(&seed, 0, 1000) / 37.0f; }
    x[39] = 0;
    for (rep = 0; rep < 200; ++rep) {
        for (k = 0; k < 39; ++k) obs[k] = (float)irange(&seed, -100000, 100000) / 10000.0f;
        if (rep % 10 == 0) obs[rep % 39] = make_bits(0x7fc00000u);
        tenet_quantize_input_s8(obs, mean, mul, 39, x);
        tenet_dense_relu_s8(x, 40, w0, b0, m0, s0, 256, scratch, h0);
        tenet_dense_relu_s8(h0, 256, w1, b1, m1, s1, 128, scratch, h1);
        tenet_dense_out_s8(h1, 128, w2, b2, scale, 4, scratch, act);
        for (k = 0; k < 40; ++k) { h ^= (uint8_t)x[k]; h *= 16777619u; }
        for (k = 0; k < 256; ++k) { h ^= (uint8_t)h0[k]; h *= 16777619u; }
        for (k = 0; k < 128; ++k) { h ^= (uint8_t)h1[k]; h *= 16777619u; }
        for (k = 0; k < 4; ++k) { memcpy(&u, &act[k], sizeof u); h ^= u; h *= 16777619u; }
    }
    printf("%08lx\n", (unsigned long)h);
}

int main(int argc, char **argv)
{
    if (argc > 1 && strcmp(argv[1], "--digest") == 0) {
        digest();
        return 0;
    }
    check_dense(1, 1, 1u, 0);
    check_dense(7, 13, 2u, 0);
    check_dense(39, 256, 3u, 0);
    check_dense(256, 128, 4u, 0);
    check_dense(128, 4, 5u, 0);
    check_dense(12, 3, 6u, 0);
    check_dense(256, 8, 7u, 1);
    check_dense(39, 5, 8u, 1);
    check_dense(4, 7, 9u, 0);      /* row 4 < 16: the host loop's read-ahead reaches 3 rows on */
    check_dense(40, 9, 10u, 0);
    check_dense(39, 256, 11u, 2);  /* ReLU-like inputs */
    check_dense(256, 128, 12u, 2);
    check_dense(12, 3, 13u, 2);
    check_dense(1100, 3, 14u, 0);  /* long rows */
    check_dense(1100, 3, 15u, 2);
    check_dense(39, 256, 16u, 3);  /* sums at the int32 bound */
    check_dense(1100, 21, 17u, 3);
    check_dense(128, 4, 18u, 3);
    check_dense(100, 37, 19u, 0);  /* two vectors of 16 outputs and a partial one */
    check_dense(100, 37, 20u, 2);
    check_dense(64, 300, 21u, 0);  /* two chunks of 128 outputs and 44 more */
    check_dense(64, 300, 22u, 2);
    check_dense(256, 33, 23u, 0);  /* host loop: two full blocks and a one-output tail */
    check_dense(256, 33, 24u, 3);
    check_requant();
    check_requant_layer();
    check_input();
#if TENET_S8_DSP
    check_dsp_primitives();
#endif
    if (failures) {
        printf("%d mismatches\n", failures);
        return 1;
    }
    printf("~~~TENET KERNEL TESTS PASSED~~~ (int8, path %s)\n", path_name());
    return 0;
}
