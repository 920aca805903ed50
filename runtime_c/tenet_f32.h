/* tenet_f32.h -- float32 kernels of the TeNet policy runtime (C99, freestanding).
 *
 * This file is the single source of truth for the float32 kernels: ctest checks it as it is,
 * and tenet-export copies the region between the KERNELS markers into every generated header,
 * renaming the `tenet_` / `TENET_` prefix to the header's own private prefix (`<name>__`), so
 * two generated headers can share one translation unit.
 *
 * Rules for the kernel region (the exporter relies on them):
 *   - every identifier that must be private starts with `tenet_` or `TENET_`;
 *   - only <stdint.h> / <stddef.h> facilities; no libm, no malloc, no globals;
 *   - compile with -ffp-contract=off (no fused multiply-add) and without -ffast-math: the
 *     results are then bit-identical at -O0/-O2/-O3, vectorised or not, because vectorisation
 *     only runs independent outputs side by side and never reorders one output's sum.
 */
#ifndef TENET_F32_H
#define TENET_F32_H

#include <stddef.h>
#include <stdint.h>

/* TENET-KERNELS-BEGIN */
#if defined(__cplusplus)
#define TENET_RESTRICT __restrict
#else
#define TENET_RESTRICT restrict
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
    size_t o, i;
    for (o = 0; o < n_out; ++o) {
        float acc = b[o];
        for (i = 0; i < n_in; ++i) {
            acc = acc + x[i] * w[i * n_out + o];
        }
        y[o] = acc;
    }
}

/* Dense layer, same contract and bit-identical result as tenet_dense_f32_ref. The inner loop
 * runs over contiguous outputs (one weight row per input), which gcc/clang turn into SIMD
 * multiplies and adds; each y[o] still sums its terms in ascending i. */
static inline void tenet_dense_f32(const float *TENET_RESTRICT x, size_t n_in,
                                   const float *TENET_RESTRICT w,
                                   const float *TENET_RESTRICT b, size_t n_out,
                                   float *TENET_RESTRICT y)
{
    size_t o, i;
    for (o = 0; o < n_out; ++o) {
        y[o] = b[o];
    }
    for (i = 0; i < n_in; ++i) {
        const float xi = x[i];
        const float *TENET_RESTRICT row = w + i * n_out;
        for (o = 0; o < n_out; ++o) {
            y[o] = y[o] + xi * row[o];
        }
    }
}

/* In-place ReLU: x[k] = x[k] > 0 ? x[k] : 0 (NaN stays NaN, -0 becomes 0). */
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

#endif /* TENET_F32_H */
