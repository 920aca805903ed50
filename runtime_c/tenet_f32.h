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
 *   gcc/clang with __AVX__ (AVX/AVX2, no AVX-512): the same, up to 8 vectors of 8 (ymm), with a
 *       prefetch hint for the block's columns TENET_F32_PREFETCH_ROWS (default 8; 0: none) rows
 *       ahead: a 64-output block reads a quarter or half of each row, a pattern the hardware
 *       prefetchers of AVX2-only cores (Zen 3 measured, docs/results/speed.md) follow less well
 *       than one stream (a hint changes no arithmetic);
 *   gcc/clang with __SSE2__ (x86 without AVX) or on AArch64: up to 8 vectors of 4 floats;
 *       TENET_F32_MAX_NV (1, 2, 4, 8 or 16) caps the vectors per block (a tuning knob);
 *   gcc/clang on Cortex-M with a single-precision FPU (__ARM_ARCH_PROFILE 'M' and __ARM_FP & 4:
 *       M4F, M7, M33, M55), optimising: blocks of 16 (then 8, 4) outputs held in s-registers for
 *       the whole input loop, each step one VMLA.F32 (inline assembly), which rounds the product
 *       before the addition (a chained multiply-accumulate, FPMul then FPAdd in the Armv7-M and
 *       Armv8-M pseudocode: not the fused VFMA), so exactly acc = acc + x * w; the weights come
 *       8 at a time by VLDM into s16-s23. Per input and 16 outputs: 3 loads and 16 VMLA where the
 *       portable loop spends a load, a store, VMUL and VADD per output (309K -> 65K
 *       instructions per MT50 policy call on Cortex-M4F under QEMU, docs/results/firmware.md);
 *       the 1-3 outputs left over take the portable loop. Stack: 32 bytes (s16-s23 saved);
 *   TENET_F32_PORTABLE defined (in a generated header: <NAME>_P_F32_PORTABLE), -O0, or any other
 *       target (Cortex-M without an FPU, RISC-V, 32-bit A-profile ARM, ...): the portable loop,
 *       one weight row per input across all outputs, which compilers vectorise where the target
 *       has SIMD.
 *   Every path computes each output as b[o] + x[0]*w[0,o] + x[1]*w[1,o] + ... with one float32
 *   rounding per product and per sum, inputs ascending: the SIMD and FPU-register paths only run
 *   several outputs side by side (the last outputs, fewer than 4, in a zero-padded 4-vector).
 *   The SIMD paths keep their accumulators in registers at -O2/-O3/-Os (gcc -O1 spills them: up
 *   to 1 KB).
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
#if !defined(TENET_F32_PREFETCH_ROWS)
#define TENET_F32_PREFETCH_ROWS 8 /* a block reads part of each row: hint the row 8 ahead */
#endif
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
#if !defined(TENET_F32_PREFETCH_ROWS) || !TENET_F32_VW
#undef TENET_F32_PREFETCH_ROWS
#define TENET_F32_PREFETCH_ROWS 0 /* no prefetch hints */
#endif

/* Cortex-M with a single-precision FPU (M4F, M7, M33, M55...; gcc/clang, optimising): blocks of
 * outputs held in FPU registers across the whole input loop, each step one VMLA (BUILD-TIME
 * PATHS above). */
#if !TENET_F32_VW && !defined(TENET_F32_PORTABLE) && (defined(__GNUC__) || defined(__clang__)) && \
    defined(__OPTIMIZE__) && defined(__ARM_ARCH_PROFILE) && defined(__ARM_FP)
#if __ARM_ARCH_PROFILE == 'M' && (__ARM_FP & 4)
#define TENET_F32_VFP 1
#endif
#endif
#if !defined(TENET_F32_VFP)
#define TENET_F32_VFP 0
#endif

#if TENET_F32_VFP
/* VMLA.F32: acc + x * w with the product ROUNDED before the addition (a chained, not fused,
 * multiply-accumulate: the Armv7-M and Armv8-M manuals define it as FPMul then FPAdd), so
 * exactly the reference's acc = acc + x * w in one instruction instead of VMUL + VADD. gcc 12
 * never emits it (-ffp-contract=off: VMUL + VADD; =fast: the fused VFMA), hence the asm;
 * volatile keeps the loads and multiply-accumulates in the written order, so the register
 * blocks below do not get copied around. */
static inline __attribute__((always_inline)) float tenet_f32_vmla(float acc, float x, float w)
{
    __asm__ __volatile__("vmla.f32 %0, %1, %2" : "+t"(acc) : "t"(x), "t"(w));
    return acc;
}

/* Eight weights p[0..7] into w0..w7, the variables bound to s16-s23, with one VLDM (gcc -O2
 * emits eight VLDRs for eight float loads); the _INC form also advances p by 8. */
#define TENET_F32_VLDM8(p, w0, w1, w2, w3, w4, w5, w6, w7) \
    __asm__ __volatile__("vldmia %8, {s16-s23}" \
            : "=t"(w0), "=t"(w1), "=t"(w2), "=t"(w3), "=t"(w4), "=t"(w5), "=t"(w6), "=t"(w7) \
            : "r"(p), "m"(*(const float (*)[8])(p)))
#define TENET_F32_VLDM8_INC(p, w0, w1, w2, w3, w4, w5, w6, w7) \
    __asm__ __volatile__("vldmia %8!, {s16-s23}" \
            : "=t"(w0), "=t"(w1), "=t"(w2), "=t"(w3), "=t"(w4), "=t"(w5), "=t"(w6), "=t"(w7), "+r"(p) \
            : "m"(*(const float (*)[8])(p)))

/* The outputs [o, o + 16), their sums in 16 registers over all inputs (16 accumulators, the
 * input and 8 weights of the 32 s-registers; the row is read in two halves): lane by lane
 * acc = acc + x[i] * w[i * n_out + o + k], i ascending, the reference's arithmetic. Written
 * out by hand: gcc -O2 keeps an accumulator array in memory. Per input 1 + 2 loads, 16 VMLA. */
static inline __attribute__((always_inline)) void tenet_dense_f32_vfp16(const float *TENET_RESTRICT x, size_t n_in,
                                                                       const float *TENET_RESTRICT w,
                                                                       const float *TENET_RESTRICT b, size_t n_out,
                                                                       size_t o, float *TENET_RESTRICT y)
{
    TENET_FP_CONTRACT_OFF
    float a0 = b[o], a1 = b[o + 1], a2 = b[o + 2], a3 = b[o + 3];
    float a4 = b[o + 4], a5 = b[o + 5], a6 = b[o + 6], a7 = b[o + 7];
    float a8 = b[o + 8], a9 = b[o + 9], a10 = b[o + 10], a11 = b[o + 11];
    float a12 = b[o + 12], a13 = b[o + 13], a14 = b[o + 14], a15 = b[o + 15];
    const float *row = w + o;
    size_t i;
    for (i = 0; i < n_in; ++i, row += n_out - 8) {
        const float xi = x[i];
        register float w0 __asm__("s16"), w1 __asm__("s17"), w2 __asm__("s18"), w3 __asm__("s19");
        register float w4 __asm__("s20"), w5 __asm__("s21"), w6 __asm__("s22"), w7 __asm__("s23");
        TENET_F32_VLDM8_INC(row, w0, w1, w2, w3, w4, w5, w6, w7);
        a0 = tenet_f32_vmla(a0, xi, w0);
        a1 = tenet_f32_vmla(a1, xi, w1);
        a2 = tenet_f32_vmla(a2, xi, w2);
        a3 = tenet_f32_vmla(a3, xi, w3);
        a4 = tenet_f32_vmla(a4, xi, w4);
        a5 = tenet_f32_vmla(a5, xi, w5);
        a6 = tenet_f32_vmla(a6, xi, w6);
        a7 = tenet_f32_vmla(a7, xi, w7);
        TENET_F32_VLDM8(row, w0, w1, w2, w3, w4, w5, w6, w7);
        a8 = tenet_f32_vmla(a8, xi, w0);
        a9 = tenet_f32_vmla(a9, xi, w1);
        a10 = tenet_f32_vmla(a10, xi, w2);
        a11 = tenet_f32_vmla(a11, xi, w3);
        a12 = tenet_f32_vmla(a12, xi, w4);
        a13 = tenet_f32_vmla(a13, xi, w5);
        a14 = tenet_f32_vmla(a14, xi, w6);
        a15 = tenet_f32_vmla(a15, xi, w7);
    }
    y[o] = a0;
    y[o + 1] = a1;
    y[o + 2] = a2;
    y[o + 3] = a3;
    y[o + 4] = a4;
    y[o + 5] = a5;
    y[o + 6] = a6;
    y[o + 7] = a7;
    y[o + 8] = a8;
    y[o + 9] = a9;
    y[o + 10] = a10;
    y[o + 11] = a11;
    y[o + 12] = a12;
    y[o + 13] = a13;
    y[o + 14] = a14;
    y[o + 15] = a15;
}

/* The same for the outputs [o, o + 8). */
static inline __attribute__((always_inline)) void tenet_dense_f32_vfp8(const float *TENET_RESTRICT x, size_t n_in,
                                                                      const float *TENET_RESTRICT w,
                                                                      const float *TENET_RESTRICT b, size_t n_out,
                                                                      size_t o, float *TENET_RESTRICT y)
{
    TENET_FP_CONTRACT_OFF
    float a0 = b[o], a1 = b[o + 1], a2 = b[o + 2], a3 = b[o + 3];
    float a4 = b[o + 4], a5 = b[o + 5], a6 = b[o + 6], a7 = b[o + 7];
    const float *TENET_RESTRICT row = w + o;
    size_t i;
    for (i = 0; i < n_in; ++i, row += n_out) {
        const float xi = x[i];
        register float w0 __asm__("s16"), w1 __asm__("s17"), w2 __asm__("s18"), w3 __asm__("s19");
        register float w4 __asm__("s20"), w5 __asm__("s21"), w6 __asm__("s22"), w7 __asm__("s23");
        TENET_F32_VLDM8(row, w0, w1, w2, w3, w4, w5, w6, w7);
        a0 = tenet_f32_vmla(a0, xi, w0);
        a1 = tenet_f32_vmla(a1, xi, w1);
        a2 = tenet_f32_vmla(a2, xi, w2);
        a3 = tenet_f32_vmla(a3, xi, w3);
        a4 = tenet_f32_vmla(a4, xi, w4);
        a5 = tenet_f32_vmla(a5, xi, w5);
        a6 = tenet_f32_vmla(a6, xi, w6);
        a7 = tenet_f32_vmla(a7, xi, w7);
    }
    y[o] = a0;
    y[o + 1] = a1;
    y[o + 2] = a2;
    y[o + 3] = a3;
    y[o + 4] = a4;
    y[o + 5] = a5;
    y[o + 6] = a6;
    y[o + 7] = a7;
}

/* The same for the outputs [o, o + 4). */
static inline __attribute__((always_inline)) void tenet_dense_f32_vfp4(const float *TENET_RESTRICT x, size_t n_in,
                                                                      const float *TENET_RESTRICT w,
                                                                      const float *TENET_RESTRICT b, size_t n_out,
                                                                      size_t o, float *TENET_RESTRICT y)
{
    TENET_FP_CONTRACT_OFF
    float a0 = b[o], a1 = b[o + 1], a2 = b[o + 2], a3 = b[o + 3];
    const float *TENET_RESTRICT row = w + o;
    size_t i;
    for (i = 0; i < n_in; ++i, row += n_out) {
        const float xi = x[i];
        a0 = tenet_f32_vmla(a0, xi, row[0]);
        a1 = tenet_f32_vmla(a1, xi, row[1]);
        a2 = tenet_f32_vmla(a2, xi, row[2]);
        a3 = tenet_f32_vmla(a3, xi, row[3]);
    }
    y[o] = a0;
    y[o + 1] = a1;
    y[o + 2] = a2;
    y[o + 3] = a3;
}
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
        /* the same columns PREFETCH_ROWS rows on (this row near the end: never past the array) */
        const float *ahead = w + (i + TENET_F32_PREFETCH_ROWS < n_in ? i + TENET_F32_PREFETCH_ROWS : i) * n_out + o;
        TENET_F32_UNROLL
        for (k = 0; k < nv; ++k) {
            tenet_f32_vec wk;
            if (TENET_F32_PREFETCH_ROWS && (k * TENET_F32_VW) % 16 == 0) { /* one hint per 64-byte line */
                __builtin_prefetch(ahead + k * TENET_F32_VW, 0, 3);
            }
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
#elif TENET_F32_VFP
    size_t o = 0;
    for (; o + 16 <= n_out; o += 16) {
        tenet_dense_f32_vfp16(x, n_in, w, b, n_out, o, y);
    }
    for (; o + 8 <= n_out; o += 8) {
        tenet_dense_f32_vfp8(x, n_in, w, b, n_out, o, y);
    }
    for (; o + 4 <= n_out; o += 4) {
        tenet_dense_f32_vfp4(x, n_in, w, b, n_out, o, y);
    }
    if (o < n_out) {
        tenet_dense_f32_cols(x, n_in, w, b, n_out, o, y);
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
