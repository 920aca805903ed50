/* tenet_f32.h -- float32 kernels of the TeNet policy runtime (C99, freestanding).
 *
 * This file is the single source of truth for the float32 kernels: ctest checks it as it is,
 * and tenet-export copies the region between the KERNELS markers into every generated header,
 * renaming the `tenet_` / `TENET_` prefix to the header's own private prefix (`<name>_p_` /
 * `<NAME>_P_`), so two generated headers can share one translation unit.
 *
 * Rules for the kernel region (the exporter relies on them):
 *   - every identifier that must be private starts with `tenet_` or `TENET_`;
 *   - only <stdint.h> / <stddef.h> facilities; no libm, no malloc, no globals, no call to any
 *     function (not even one the compiler would insert, such as memset);
 *   - no fused multiply-add, whatever the compiler's flags: every function body that computes
 *     with floats starts with TENET_FP_CONTRACT_OFF (clang: `#pragma STDC FP_CONTRACT OFF`,
 *     scoped to that body); gcc ignores that pragma, so a generated header compiles all its
 *     functions under `#pragma GCC optimize("fp-contract=off")`, this file too (below). gcc
 *     never inlines a function with an optimize attribute into a caller with other options
 *     unless it is always_inline, so a header's entry point (not always_inline) stays a call
 *     and the kernels inlined into it keep the contract. Code that calls the always_inline
 *     kernels of this file directly (the ctest programs) still needs -ffp-contract=off, as do
 *     compilers other than gcc and clang. Never -ffast-math. The results are then
 *     bit-identical at -O0/-O2/-O3, vectorised or not, because vectorisation only runs
 *     independent outputs side by side and never reorders one output's sum.
 *
 * BUILD-TIME PATHS of tenet_dense_f32 (one signature, chosen by the preprocessor, the same bits)
 *   gcc/clang with __AVX512F__: blocks of up to 16 vectors of 16 floats (256 outputs) held in
 *       zmm registers for the whole input loop (GNU vector extensions, no intrinsics header),
 *       so each weight row is read once per block and the sums never go through memory (the
 *       portable loop loads and stores every y[o] once per input);
 *   gcc/clang with __AVX__ (AVX/AVX2, no AVX-512): the same, up to 8 vectors of 8 (ymm);
 *   gcc/clang with __SSE2__ (x86 without AVX) or on AArch64: up to 8 vectors of 4 floats;
 *       TENET_F32_MAX_NV (1, 2, 4, 8 or 16) caps the vectors per block (a tuning knob);
 *   TENET_F32_PORTABLE defined (in a generated header: <NAME>_P_F32_PORTABLE), -O0, or any other
 *       target (Cortex-M, RISC-V, 32-bit ARM, ...): the portable loop, one weight row per input
 *       across all outputs, which compilers vectorise where the target has SIMD.
 *   Every path computes each output as b[o] + x[0]*w[0,o] + x[1]*w[1,o] + ... with one float32
 *   rounding per product and per sum, inputs ascending: the SIMD paths only run several outputs
 *   side by side (the last outputs, fewer than 4, in a zero-padded 4-vector). The SIMD paths
 *   keep their accumulators in registers at -O2/-O3/-Os (gcc -O1 spills them: up to 1 KB).
 */
#ifndef TENET_F32_H
#define TENET_F32_H

#include <stddef.h>
#include <stdint.h>

#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC push_options
#pragma GCC optimize("fp-contract=off")
#endif

/* TENET-KERNELS-BEGIN */
#if defined(__cplusplus)
#define TENET_RESTRICT __restrict
#else
#define TENET_RESTRICT restrict
#endif

/* First in every function body that computes with floats: no contraction of x * w + acc into a
 * fused multiply-add there (clang honours the standard pragma, scoped to the body; gcc ignores
 * it and gets `#pragma GCC optimize("fp-contract=off")` around the functions instead). */
#if defined(__clang__)
#define TENET_FP_CONTRACT_OFF _Pragma("STDC FP_CONTRACT OFF")
#else
#define TENET_FP_CONTRACT_OFF
#endif

/* C99 compile-time check: the kernels assume IEEE-754 binary32 floats. */
typedef char tenet_f32_is_32bit[(sizeof(float) == 4 && sizeof(uint32_t) == 4) ? 1 : -1];

/* 1 if v is neither NaN nor +-Inf. Reads the exponent bits, so it stays correct even if a
 * caller compiles with -ffinite-math-only (which would fold `v != v` to 0). */
static inline int tenet_isfinite_f32(float v)
{
    union { float f; uint32_t u; } bits;
    bits.f = v;
    return (bits.u & 0x7f800000u) != 0x7f800000u;
}

/* 1 if v is a NaN (exponent all ones, mantissa non-zero), by its bits as above. */
static inline int tenet_isnan_f32(float v)
{
    union { float f; uint32_t u; } bits;
    bits.f = v;
    return (bits.u & 0x7fffffffu) > 0x7f800000u;
}

/* Reference dense layer, the specification: for each output o (any order),
 *   y[o] = b[o] + x[0]*w[0*n_out+o] + x[1]*w[1*n_out+o] + ... (i ascending, float32 each step).
 * w is INPUT-MAJOR: w[i*n_out + o] is the weight from input i to output o.
 * x, w, b and y must not overlap. n_in >= 1, n_out >= 1. */
static inline void tenet_dense_f32_ref(const float *TENET_RESTRICT x, size_t n_in,
                                       const float *TENET_RESTRICT w,
                                       const float *TENET_RESTRICT b, size_t n_out,
                                       float *TENET_RESTRICT y)
{
    TENET_FP_CONTRACT_OFF
    size_t o, i;
    for (o = 0; o < n_out; ++o) {
        float acc = b[o];
        for (i = 0; i < n_in; ++i) {
            acc = acc + x[i] * w[i * n_out + o];
        }
        y[o] = acc;
    }
}

/* Portable dense loop over the outputs [o0, n_out): y[o] = b[o] + x[0] * w[o], then for each
 * further input i (one weight row) y[o] = y[o] + x[i] * w[i * n_out + o]. Contiguous outputs in
 * the inner loop, which compilers turn into SIMD multiplies and adds; each y[o] still sums in
 * ascending i. (The first input is folded into the bias pass: a plain y[o] = b[o] loop becomes
 * a call to memcpy at -O2, which a no-libc firmware image lacks; the header calls nothing.) */
static inline void tenet_dense_f32_cols(const float *TENET_RESTRICT x, size_t n_in,
                                        const float *TENET_RESTRICT w,
                                        const float *TENET_RESTRICT b, size_t n_out, size_t o0,
                                        float *TENET_RESTRICT y)
{
    TENET_FP_CONTRACT_OFF
    size_t o, i;
    const float x0 = x[0];
    for (o = o0; o < n_out; ++o) {
        y[o] = b[o] + x0 * w[o];
    }
    for (i = 1; i < n_in; ++i) {
        const float xi = x[i];
        const float *TENET_RESTRICT row = w + i * n_out;
        for (o = o0; o < n_out; ++o) {
            y[o] = y[o] + xi * row[o];
        }
    }
}

/* SIMD paths only when optimising (__OPTIMIZE__): at -O0 nothing would stay in registers anyway */
#if !defined(TENET_F32_PORTABLE) && (defined(__GNUC__) || defined(__clang__)) && defined(__OPTIMIZE__)
#if defined(__AVX512F__)
#define TENET_F32_VW 16 /* floats per vector: zmm */
#define TENET_F32_NV 16 /* vectors per block: 16 accumulators of the 32 zmm registers */
#elif defined(__AVX__)
#define TENET_F32_VW 8 /* ymm */
#define TENET_F32_NV 8 /* 8 accumulators of the 16 ymm registers */
#elif defined(__SSE2__) || defined(__aarch64__)
#define TENET_F32_VW 4 /* xmm / AArch64 NEON (IEEE; 32-bit ARM NEON flushes denormals: not used) */
#define TENET_F32_NV 8
#endif
#if defined(TENET_F32_VW) && defined(TENET_F32_MAX_NV) /* tuning knob: 1, 2, 4, 8 or 16 */
#undef TENET_F32_NV
#define TENET_F32_NV TENET_F32_MAX_NV
#endif
#endif
#if !defined(TENET_F32_VW)
#define TENET_F32_VW 0 /* portable loop only */
#endif

#if TENET_F32_VW
/* clang splits 512-bit vectors into 256-bit halves unless the function asks for the width, and
 * unrolls the per-vector loops fully by itself after inlining (clang 14 was slower with
 * `#pragma unroll`). gcc -O2 does not unroll them fully unless told, and then keeps the
 * accumulators in memory (measured 3.5 instead of 2.3 us per MT50 policy call). */
#if defined(__clang__)
#define TENET_F32_VATTR __attribute__((always_inline, min_vector_width(TENET_F32_VW * 32)))
#define TENET_F32_UNROLL
#else
#define TENET_F32_VATTR __attribute__((always_inline))
#define TENET_F32_UNROLL _Pragma("GCC unroll 16")
#endif
typedef float tenet_f32_vec __attribute__((vector_size(TENET_F32_VW * 4)));
typedef float tenet_f32_vec4 __attribute__((vector_size(16)));

/* One block: the outputs [o, o + nv * VW) as nv vector accumulators, kept in registers over the
 * whole input loop (nv is a constant after inlining, so the k loops unroll away). Lane by lane
 * this is acc = acc + x[i] * w[i * n_out + o + lane], i ascending: the reference's arithmetic.
 * Unaligned loads and stores through __builtin_memcpy (no alignment or aliasing assumptions). */
static inline TENET_F32_VATTR void tenet_dense_f32_block(const float *TENET_RESTRICT x, size_t n_in,
                                                         const float *TENET_RESTRICT w,
                                                         const float *TENET_RESTRICT b, size_t n_out,
                                                         size_t o, size_t nv, float *TENET_RESTRICT y)
{
    TENET_FP_CONTRACT_OFF
    tenet_f32_vec acc[TENET_F32_NV];
    size_t i, k;
    TENET_F32_UNROLL
    for (k = 0; k < nv; ++k) {
        __builtin_memcpy(&acc[k], b + o + k * TENET_F32_VW, sizeof acc[k]);
    }
    for (i = 0; i < n_in; ++i) {
        const float xi = x[i];
        const float *TENET_RESTRICT row = w + i * n_out + o;
        TENET_F32_UNROLL
        for (k = 0; k < nv; ++k) {
            tenet_f32_vec wk;
            __builtin_memcpy(&wk, row + k * TENET_F32_VW, sizeof wk);
            acc[k] = acc[k] + xi * wk;
        }
    }
    TENET_F32_UNROLL
    for (k = 0; k < nv; ++k) {
        __builtin_memcpy(y + o + k * TENET_F32_VW, &acc[k], sizeof acc[k]);
    }
}

/* The outputs [o, o + r), 1 <= r <= 4, in one 4-vector; lanes r..3 are zero-padded and dropped.
 * (A scalar loop here lets gcc "fold-left" vectorise across the inputs, several times slower.) */
static inline TENET_F32_VATTR void tenet_dense_f32_tail4(const float *TENET_RESTRICT x, size_t n_in,
                                                         const float *TENET_RESTRICT w,
                                                         const float *TENET_RESTRICT b, size_t n_out,
                                                         size_t o, size_t r, float *TENET_RESTRICT y)
{
    TENET_FP_CONTRACT_OFF
    tenet_f32_vec4 acc = {0.0f, 0.0f, 0.0f, 0.0f};
    size_t i, k;
    for (k = 0; k < r; ++k) {
        acc[k] = b[o + k];
    }
    for (i = 0; i < n_in; ++i) {
        const float *TENET_RESTRICT row = w + i * n_out + o;
        tenet_f32_vec4 wk = {0.0f, 0.0f, 0.0f, 0.0f};
        if (r == 4) {
            __builtin_memcpy(&wk, row, sizeof wk);
        } else {
            for (k = 0; k < r; ++k) {
                wk[k] = row[k];
            }
        }
        acc = acc + x[i] * wk;
    }
    for (k = 0; k < r; ++k) {
        y[o + k] = acc[k];
    }
}

/* The dense layer inlines too (attributes on this declaration), so n_out is a constant at each
 * call and the block sizes it does not use vanish. */
static inline TENET_F32_VATTR void tenet_dense_f32(const float *TENET_RESTRICT x, size_t n_in,
                                                   const float *TENET_RESTRICT w,
                                                   const float *TENET_RESTRICT b, size_t n_out,
                                                   float *TENET_RESTRICT y);
#endif

/* Dense layer, same contract and bit-identical result as tenet_dense_f32_ref (see BUILD-TIME
 * PATHS above): SIMD blocks of outputs where available, else the portable loop. */
static inline void tenet_dense_f32(const float *TENET_RESTRICT x, size_t n_in,
                                   const float *TENET_RESTRICT w,
                                   const float *TENET_RESTRICT b, size_t n_out,
                                   float *TENET_RESTRICT y)
{
    TENET_FP_CONTRACT_OFF
#if TENET_F32_VW
    size_t o = 0;
    /* widest blocks first: a block of nv vectors reads nv * VW contiguous floats of each row */
#if TENET_F32_NV >= 16
    for (; o + 16 * TENET_F32_VW <= n_out; o += 16 * TENET_F32_VW) {
        tenet_dense_f32_block(x, n_in, w, b, n_out, o, 16, y);
    }
#endif
#if TENET_F32_NV >= 8
    for (; o + 8 * TENET_F32_VW <= n_out; o += 8 * TENET_F32_VW) {
        tenet_dense_f32_block(x, n_in, w, b, n_out, o, 8, y);
    }
#endif
#if TENET_F32_NV >= 4
    for (; o + 4 * TENET_F32_VW <= n_out; o += 4 * TENET_F32_VW) {
        tenet_dense_f32_block(x, n_in, w, b, n_out, o, 4, y);
    }
#endif
#if TENET_F32_NV >= 2
    for (; o + 2 * TENET_F32_VW <= n_out; o += 2 * TENET_F32_VW) {
        tenet_dense_f32_block(x, n_in, w, b, n_out, o, 2, y);
    }
#endif
    for (; o + TENET_F32_VW <= n_out; o += TENET_F32_VW) {
        tenet_dense_f32_block(x, n_in, w, b, n_out, o, 1, y);
    }
    for (; o + 4 <= n_out; o += 4) { /* fewer than VW outputs left (VW > 4 only) */
        tenet_dense_f32_tail4(x, n_in, w, b, n_out, o, 4, y);
    }
    if (o < n_out) {
        tenet_dense_f32_tail4(x, n_in, w, b, n_out, o, n_out - o, y);
    }
#else
    tenet_dense_f32_cols(x, n_in, w, b, n_out, 0, y);
#endif
}

/* In-place ReLU: x[k] = x[k] > 0 ? x[k] : 0, so NaN and -0 become +0. */
static inline void tenet_relu_f32(float *x, size_t n)
{
    size_t k;
    for (k = 0; k < n; ++k) {
        x[k] = x[k] > 0.0f ? x[k] : 0.0f;
    }
}

/* Observation normaliser: x[k] = (obs[k] - mean[k]) / std[k], a true float32 division;
 * a non-finite obs[k] (NaN, +-Inf) is replaced by mean[k] first, so it normalises to 0.
 * std[k] must be finite and > 0 (the exporter checks this). */
static inline void tenet_normalize_f32(const float *TENET_RESTRICT obs,
                                       const float *TENET_RESTRICT mean,
                                       const float *TENET_RESTRICT std, size_t n,
                                       float *TENET_RESTRICT x)
{
    TENET_FP_CONTRACT_OFF
    size_t k;
    for (k = 0; k < n; ++k) {
        const float v = tenet_isfinite_f32(obs[k]) ? obs[k] : mean[k];
        x[k] = (v - mean[k]) / std[k];
    }
}

/* Action output: act[k] = clip(y[k], -1, 1), and a NaN y[k] gives 0, so act is always finite
 * and inside [-1, 1] (+-Inf clip to +-1). */
static inline void tenet_clip_action_f32(const float *TENET_RESTRICT y, size_t n,
                                         float *TENET_RESTRICT act)
{
    TENET_FP_CONTRACT_OFF
    size_t k;
    for (k = 0; k < n; ++k) {
        float v = y[k];
        if (tenet_isnan_f32(v)) {
            v = 0.0f;
        }
        act[k] = v > 1.0f ? 1.0f : (v < -1.0f ? -1.0f : v);
    }
}
/* TENET-KERNELS-END */

#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC pop_options
#endif

#endif /* TENET_F32_H */
