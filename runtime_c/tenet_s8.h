/* tenet_s8.h -- int8 kernels of the TeNet policy runtime (C99, freestanding).
 *
 * The single source of truth for the int8 kernels: ctest checks this file as it is, and
 * tenet-export copies the region between the KERNELS markers into every int8 header, renaming
 * `tenet_` / `TENET_` to the header's private prefix (`<name>__` / `<NAME>__`).
 * codegen/quantize.py holds the numpy reference of exactly this arithmetic; the two must agree
 * bit for bit (tests/test_int8.py).
 *
 * QUANTISATION SCHEME (TFLM/CMSIS-NN "symmetric int8", zero points all 0)
 *   weights      int8 in [-127, 127], one scale per output channel, stored row-major (out, in)
 *                with each row padded with zeros to `row` = a multiple of 4 inputs;
 *   biases       int32, at scale (input scale * weight scale of the channel);
 *   activations  int8, one scale per tensor; the input in [-127, 127], hidden layers in
 *                [0, 127] (ReLU is the clamp at 0);
 *   accumulation int32 (the exporter proves |acc| < 2^31 for every possible input);
 *   requantise   ONE rounding rule, round half up, one 64-bit product and one shift:
 *                    y = acc <= 0 ? 0 : min(127, (acc * mult + 2^(shift-1)) >> shift)
 *                mult in [1, 2^31 - 1], shift in [1, 62]; acc * mult + 2^(shift-1) < 2^63, and
 *                only non-negative values are shifted (no implementation-defined >> of
 *                negatives). acc <= 0 maps to 0 exactly as the rule would (ReLU).
 *   input        x = clamp(round_half_away((v - mean) * mul), -127, 127) in float32, in this
 *                order: v = obs if finite else mean; t = v - mean; t = t * mul; clamp t to
 *                [-127, 127]; r = (int32)t (truncation); f = t - (float)r (exact);
 *                r += (f >= 0.5) - (f <= -0.5). mul = 1 / (std * input_scale), float32.
 *   output       act = clip((float)acc * scale, -1, 1), scale = input scale * weight scale.
 *   Only the input and output steps use floats; the hidden layers are integer-only, so the
 *   same code runs on cores without an FPU (soft-float only for 39 inputs and 4 outputs).
 *
 * BUILD-TIME PATHS (one signature, chosen by the preprocessor, bit-identical results)
 *   __ARM_FEATURE_DSP (Cortex-M4/M7/M33 with DSP), gcc/clang, little-endian: SXTB16 + SMLAD
 *       inline assembly, two multiply-accumulates per instruction;
 *   TENET_S8_EMULATE_DSP: the same DSP loop with portable C emulations of SXTB16/SMLAD
 *       (the host test of the DSP loop);
 *   TENET_S8_NO_DSP: force the portable loop even where the DSP extension exists;
 *   otherwise, on 64-bit hosts (UINTPTR_MAX > 2^32 - 1; TENET_S8_FORCE_WIDE / TENET_S8_NO_WIDE
 *       override): the host loop, the same rows as dot products in the forms compilers turn
 *       into SIMD multiply-adds -- int16 input x int8 weight (vpmaddwd / vpdpwssd), and on x86
 *       with VNNI (__AVX512VNNI__ / __AVXVNNI__) unsigned-byte input x int8 weight (vpdpbusd)
 *       for inputs that are all >= 0; stack: 2 KB of int16 input copy;
 *   otherwise (MCUs without DSP): the portable loop, tenet_dot_s8_ref per output.
 *   Every path sums the same exact integer products, so every path gives the same bits; the
 *   weight layout is the same for all of them.
 */
#ifndef TENET_S8_H
#define TENET_S8_H

#include <stddef.h>
#include <stdint.h>

/* TENET-KERNELS-BEGIN */
#if defined(__cplusplus)
#define TENET_S8_RESTRICT __restrict
#else
#define TENET_S8_RESTRICT restrict
#endif

#if defined(__ARM_FEATURE_DSP) && !defined(TENET_S8_NO_DSP) && (defined(__GNUC__) || defined(__clang__)) && \
    defined(__BYTE_ORDER__) && (__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__)
#define TENET_S8_DSP 1 /* SXTB16 + SMLAD instructions */
#elif defined(TENET_S8_EMULATE_DSP) && !defined(TENET_S8_NO_DSP)
#define TENET_S8_DSP 2 /* the DSP loop on emulated instructions (host test) */
#else
#define TENET_S8_DSP 0 /* portable loop */
#endif
#if !TENET_S8_DSP && !defined(TENET_S8_NO_WIDE) && (defined(TENET_S8_FORCE_WIDE) || UINTPTR_MAX > 0xffffffffu)
#define TENET_S8_WIDE 1 /* 64-bit hosts: the int16 dot-product loop (below) */
#else
#define TENET_S8_WIDE 0
#endif

/* C99 compile-time checks: binary32 floats, two's-complement fixed-width integers. */
typedef char tenet_s8_types_ok[(sizeof(float) == 4 && sizeof(uint32_t) == 4 && sizeof(int64_t) == 8) ? 1 : -1];

/* 1 if v is neither NaN nor +-Inf, read from the exponent bits (safe under -ffinite-math-only). */
static inline int tenet_s8_isfinite(float v)
{
    union { float f; uint32_t u; } bits;
    bits.f = v;
    return (bits.u & 0x7f800000u) != 0x7f800000u;
}

/* Input quantisation (the scheme's "input" rule above): obs raw floats -> x int8 in
 * [-127, 127]. mul[k] > 0 and finite, mean[k] finite (the exporter checks both). */
static inline void tenet_quantize_input_s8(const float *TENET_S8_RESTRICT obs,
                                           const float *TENET_S8_RESTRICT mean,
                                           const float *TENET_S8_RESTRICT mul, size_t n,
                                           int8_t *TENET_S8_RESTRICT x)
{
    size_t k;
    for (k = 0; k < n; ++k) {
        const float v = tenet_s8_isfinite(obs[k]) ? obs[k] : mean[k];
        float t = v - mean[k];
        int32_t r;
        float f;
        t = t * mul[k];
        t = t > 127.0f ? 127.0f : (t < -127.0f ? -127.0f : t); /* +-Inf clamp too */
        r = (int32_t)t;
        f = t - (float)r;
        r += (f >= 0.5f) - (f <= -0.5f);
        x[k] = (int8_t)r;
    }
}

/* The requantisation rule (see above): acc -> int8 in [0, 127]. shift in [1, 62]. */
static inline int8_t tenet_requant_relu_s8(int32_t acc, int32_t mult, uint32_t shift)
{
#if TENET_S8_WIDE
    /* hosts: no branch (about half the signs are unpredictable); acc <= 0 becomes 0, and
     * (0 * mult + 2^(shift-1)) >> shift = 0 is the ReLU */
    const int64_t pos = acc > 0 ? (int64_t)acc : 0;
    const int64_t v = (pos * (int64_t)mult + ((int64_t)1 << (shift - 1u))) >> shift;
#else
    /* MCUs: skip the 64-bit product for the outputs the ReLU zeroes */
    int64_t v;
    if (acc <= 0) {
        return 0;
    }
    v = ((int64_t)acc * (int64_t)mult + ((int64_t)1 << (shift - 1u))) >> shift;
#endif
    return (int8_t)(v > 127 ? 127 : v);
}

/* Reference dot product, the specification: b + sum_i x[i] * w[i], i ascending, int32.
 * (Integer sums without overflow do not depend on the order: every path gives these bits.) */
static inline int32_t tenet_dot_s8_ref(const int8_t *TENET_S8_RESTRICT x, const int8_t *TENET_S8_RESTRICT w,
                                       size_t n, int32_t b)
{
    int32_t acc = b;
    size_t i;
    for (i = 0; i < n; ++i) {
        acc += (int32_t)x[i] * (int32_t)w[i];
    }
    return acc;
}

#if TENET_S8_DSP == 1
/* Cortex-M DSP extension. SXTB16: sign-extend bytes 0 and 2 to two halfwords; with ROR #8,
 * bytes 1 and 3. SMLAD: acc + lo(a)*lo(b) + hi(a)*hi(b). */
static inline uint32_t tenet_s8_sxtb16(uint32_t v)
{
    uint32_t r;
    __asm__("sxtb16 %0, %1" : "=r"(r) : "r"(v));
    return r;
}
static inline uint32_t tenet_s8_sxtb16_ror8(uint32_t v)
{
    uint32_t r;
    __asm__("sxtb16 %0, %1, ror #8" : "=r"(r) : "r"(v));
    return r;
}
static inline int32_t tenet_s8_smlad(uint32_t a, uint32_t b, int32_t acc)
{
    int32_t r;
    __asm__("smlad %0, %1, %2, %3" : "=r"(r) : "r"(a), "r"(b), "r"(acc));
    return r;
}
#elif TENET_S8_DSP == 2
/* Portable emulations with the instructions' exact semantics (32-bit wrap-around sums). */
static inline uint32_t tenet_s8_sext8(uint32_t byte) /* 0..255 -> the int8 value as uint16 bits */
{
    return (uint32_t)(((int32_t)(byte & 0xffu) ^ 0x80) - 0x80) & 0xffffu;
}
static inline uint32_t tenet_s8_sxtb16(uint32_t v)
{
    return tenet_s8_sext8(v) | (tenet_s8_sext8(v >> 16) << 16);
}
static inline uint32_t tenet_s8_sxtb16_ror8(uint32_t v)
{
    return tenet_s8_sext8(v >> 8) | (tenet_s8_sext8(v >> 24) << 16);
}
static inline int32_t tenet_s8_half(uint32_t h) /* 16-bit two's complement -> int32 */
{
    return ((int32_t)(h & 0xffffu) ^ 0x8000) - 0x8000;
}
static inline int32_t tenet_s8_smlad(uint32_t a, uint32_t b, int32_t acc)
{
    const uint32_t lo = (uint32_t)(tenet_s8_half(a) * tenet_s8_half(b));
    const uint32_t hi = (uint32_t)(tenet_s8_half(a >> 16) * tenet_s8_half(b >> 16));
    const uint32_t sum = (uint32_t)acc + lo + hi;
    return sum <= 0x7fffffffu ? (int32_t)sum : -(int32_t)(0xffffffffu - sum) - 1;
}
#endif

#if TENET_S8_DSP
/* x (row int8, row % 4 == 0) -> row/2 words for SMLAD: per group of four inputs x0..x3 the
 * words (x0 | x2 << 16) and (x1 | x3 << 16), which pair with SXTB16(w) = (w0, w2) and
 * SXTB16(w ROR 8) = (w1, w3) of the weight word w0..w3 (little-endian). */
static inline void tenet_s8_pack_pairs(const int8_t *TENET_S8_RESTRICT x, size_t row,
                                       uint32_t *TENET_S8_RESTRICT xw)
{
    size_t g;
    for (g = 0; g < row; g += 4) {
        xw[g / 2] = ((uint32_t)(uint16_t)(int16_t)x[g]) | ((uint32_t)(uint16_t)(int16_t)x[g + 2] << 16);
        xw[g / 2 + 1] = ((uint32_t)(uint16_t)(int16_t)x[g + 1]) | ((uint32_t)(uint16_t)(int16_t)x[g + 3] << 16);
    }
}

/* b + sum over one padded weight row: four multiply-accumulates per weight word, eight per
 * loop iteration. */
static inline int32_t tenet_dot_s8_dsp(const uint32_t *TENET_S8_RESTRICT xw, const int8_t *TENET_S8_RESTRICT w,
                                       size_t row, int32_t b)
{
    int32_t acc = b;
    size_t g = 0;
    uint32_t w0, w1;
    for (; g + 8 <= row; g += 8) {
        __builtin_memcpy(&w0, w + g, 4);
        __builtin_memcpy(&w1, w + g + 4, 4);
        acc = tenet_s8_smlad(xw[g / 2], tenet_s8_sxtb16(w0), acc);
        acc = tenet_s8_smlad(xw[g / 2 + 1], tenet_s8_sxtb16_ror8(w0), acc);
        acc = tenet_s8_smlad(xw[g / 2 + 2], tenet_s8_sxtb16(w1), acc);
        acc = tenet_s8_smlad(xw[g / 2 + 3], tenet_s8_sxtb16_ror8(w1), acc);
    }
    if (g < row) { /* row % 8 == 4 */
        __builtin_memcpy(&w0, w + g, 4);
        acc = tenet_s8_smlad(xw[g / 2], tenet_s8_sxtb16(w0), acc);
        acc = tenet_s8_smlad(xw[g / 2 + 1], tenet_s8_sxtb16_ror8(w0), acc);
    }
    return acc;
}
#endif

#if TENET_S8_WIDE
/* Host loop. gcc maps an int8 x int8 dot product to per-product widening (vpmovsxbw, vpmullw,
 * vpmovsxwd), but an int16 x int8 one to vpmaddwd (AVX2) / vpdpwssd (AVX-VNNI), 16 to 32
 * multiply-accumulates per instruction. So the layer's input is widened once to int16 (xs,
 * TENET_S8_XS entries on the stack) and every row is a dot product with it. xs is zero-padded
 * to `span`, a multiple of 16 (one vector of int16), and the dot products of all outputs but
 * the last few run over `span` entries: the extra weights they read are the first ones of the
 * next row and meet zeros, so the sums are exact and the loop has no scalar tail (the 39-input
 * layer would otherwise spend more time in its 8-entry tail than in its vector body). */
#define TENET_S8_XS 1024

/* xs[i] = x[i] for i < row, 0 for row <= i < span. */
static inline void tenet_s8_widen(const int8_t *TENET_S8_RESTRICT x, size_t row, size_t span,
                                  int16_t *TENET_S8_RESTRICT xs)
{
    size_t i;
    for (i = 0; i < row; ++i) {
        xs[i] = x[i];
    }
    for (; i < span; ++i) {
        xs[i] = 0;
    }
}

/* b + sum_{i < n} xs[i] * w[i], i ascending, int32 (tenet_dot_s8_ref with an int16 input). */
static inline int32_t tenet_dot_s8_wide(const int16_t *TENET_S8_RESTRICT xs, const int8_t *TENET_S8_RESTRICT w,
                                        size_t n, int32_t b)
{
    int32_t acc = b;
    size_t i;
    for (i = 0; i < n; ++i) {
        acc += (int32_t)xs[i] * (int32_t)w[i];
    }
    return acc;
}

#if defined(__AVX512VNNI__) || defined(__AVXVNNI__)
/* x86 with VNNI: an unsigned-byte x signed-byte dot product is one vpdpbusd per 32 to 64
 * products, no widening at all; used for layers whose inputs are all >= 0 (every layer after
 * a ReLU), where reading the int8 input as unsigned bytes gives the same values. */
#define TENET_S8_VNNI 1
static inline int32_t tenet_dot_s8_u8(const unsigned char *TENET_S8_RESTRICT xu, const int8_t *TENET_S8_RESTRICT w,
                                      size_t n, int32_t b)
{
    int32_t acc = b;
    size_t i;
    for (i = 0; i < n; ++i) {
        acc += (int32_t)xu[i] * (int32_t)w[i];
    }
    return acc;
}

/* 1 if every x[i] >= 0. */
static inline int tenet_s8_nonneg(const int8_t *TENET_S8_RESTRICT x, size_t n)
{
    int neg = 0;
    size_t i;
    for (i = 0; i < n; ++i) {
        neg |= x[i] < 0;
    }
    return !neg;
}
#else
#define TENET_S8_VNNI 0
#endif

/* How many leading outputs o may read `span` weights from w + o * row without leaving the
 * (n_out, row) array: those with o * row + span <= n_out * row. */
static inline size_t tenet_s8_span_outputs(size_t row, size_t span, size_t n_out)
{
    const size_t extra = (span - row + row - 1u) / row; /* rows the read-ahead reaches into */
    return n_out > extra ? n_out - extra : 0u;
}
#endif

/* Hidden dense layer: y[o] = requant_relu(b[o] + sum_i x[i] * w[o*row + i], mult[o], shift[o]).
 * x has `row` entries (row % 4 == 0, the ones past n_in are multiplied by zero weights but
 * must be initialised); w row-major (n_out, row). scratch: row/2 words, used by the DSP path only
 * (an unused local array costs nothing in the portable build). */
static inline void tenet_dense_relu_s8(const int8_t *TENET_S8_RESTRICT x, size_t row,
                                       const int8_t *TENET_S8_RESTRICT w,
                                       const int32_t *TENET_S8_RESTRICT b,
                                       const int32_t *TENET_S8_RESTRICT mult,
                                       const uint8_t *TENET_S8_RESTRICT shift, size_t n_out,
                                       uint32_t *TENET_S8_RESTRICT scratch,
                                       int8_t *TENET_S8_RESTRICT y)
{
    size_t o;
#if TENET_S8_DSP
    tenet_s8_pack_pairs(x, row, scratch);
    for (o = 0; o < n_out; ++o) {
        y[o] = tenet_requant_relu_s8(tenet_dot_s8_dsp(scratch, w + o * row, row, b[o]), mult[o], shift[o]);
    }
#else
    (void)scratch;
#if TENET_S8_WIDE
    {
        int16_t xs[TENET_S8_XS];
        const size_t span = (row + 15u) / 16u * 16u;
#if TENET_S8_VNNI
        if (tenet_s8_nonneg(x, row)) {
            const unsigned char *TENET_S8_RESTRICT xu = (const unsigned char *)x;
            for (o = 0; o < n_out; ++o) {
                y[o] = tenet_requant_relu_s8(tenet_dot_s8_u8(xu, w + o * row, row, b[o]), mult[o], shift[o]);
            }
            return;
        }
#endif
        if (span <= TENET_S8_XS) {
            const size_t n_span = tenet_s8_span_outputs(row, span, n_out);
            tenet_s8_widen(x, row, span, xs);
            for (o = 0; o < n_span; ++o) {
                y[o] = tenet_requant_relu_s8(tenet_dot_s8_wide(xs, w + o * row, span, b[o]), mult[o], shift[o]);
            }
            for (; o < n_out; ++o) {
                y[o] = tenet_requant_relu_s8(tenet_dot_s8_wide(xs, w + o * row, row, b[o]), mult[o], shift[o]);
            }
            return;
        }
    }
#endif
    for (o = 0; o < n_out; ++o) {
        y[o] = tenet_requant_relu_s8(tenet_dot_s8_ref(x, w + o * row, row, b[o]), mult[o], shift[o]);
    }
#endif
}

/* Output dense layer: act[o] = clip((float)(b[o] + sum_i x[i] * w[o*row + i]) * scale[o], -1, 1).
 * Same layout and scratch as tenet_dense_relu_s8; the result is always finite. */
static inline void tenet_dense_out_s8(const int8_t *TENET_S8_RESTRICT x, size_t row,
                                      const int8_t *TENET_S8_RESTRICT w,
                                      const int32_t *TENET_S8_RESTRICT b,
                                      const float *TENET_S8_RESTRICT scale, size_t n_out,
                                      uint32_t *TENET_S8_RESTRICT scratch,
                                      float *TENET_S8_RESTRICT act)
{
    size_t o;
    int32_t acc;
    float v;
#if TENET_S8_DSP
    tenet_s8_pack_pairs(x, row, scratch);
#else
    (void)scratch;
#endif
    for (o = 0; o < n_out; ++o) {
#if TENET_S8_DSP
        acc = tenet_dot_s8_dsp(scratch, w + o * row, row, b[o]);
#else
        acc = tenet_dot_s8_ref(x, w + o * row, row, b[o]);
#endif
        v = (float)acc * scale[o];
        act[o] = v > 1.0f ? 1.0f : (v < -1.0f ? -1.0f : v);
    }
}
/* TENET-KERNELS-END */

#endif /* TENET_S8_H */
