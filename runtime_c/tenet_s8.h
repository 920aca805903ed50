/* tenet_s8.h -- int8 kernels of the TeNet policy runtime (C99, freestanding).
 *
 * The single source of truth for the int8 kernels: ctest checks this file as it is, and
 * tenet-export copies the region between the KERNELS markers into every int8 header, renaming
 * `tenet_` / `TENET_` to the header's private prefix (`<name>_p_` / `<NAME>_P_`).
 * codegen/quantize.py holds the numpy reference of exactly this arithmetic; the two must agree
 * bit for bit (tests/test_int8.py).
 *
 * QUANTISATION SCHEME (TFLM/CMSIS-NN "symmetric int8", zero points all 0)
 *   weights      int8 in [-127, 127], one scale per output channel; each row (the inputs of one
 *                output) padded with zeros to `row` = a multiple of 4 inputs, and stored in the
 *                INTERLEAVED LAYOUT below;
 *   biases       int32, at scale (input scale * weight scale of the channel);
 *   activations  int8, one scale per tensor; the input in [-127, 127], hidden layers in
 *                [0, 127] (ReLU is the clamp at 0);
 *   accumulation int32 (the exporter proves |b| + 127 * sum_i |w[o][i]| < 2^31 for every
 *                channel, so no partial sum of any input, in any order, can overflow);
 *   requantise   ONE rounding rule, round half up, one 64-bit product and one shift:
 *                    y = acc <= 0 ? 0 : min(127, (acc * mult + 2^(shift-1)) >> shift)
 *                mult in [1, 2^31 - 1], shift in [1, 62]; acc * mult + 2^(shift-1) < 2^63, and
 *                only non-negative values are shifted (no implementation-defined >> of
 *                negatives). acc <= 0 maps to 0 exactly as the rule would (ReLU).
 *   input        x = clamp(round_half_away((v - mean) * mul), -127, 127) in float32, in this
 *                order: v = obs if finite else mean; t = v - mean; t = t * mul; clamp t to
 *                [-127, 127]; r = (int32)t (truncation); f = t - (float)r (exact);
 *                r += (f >= 0.5) - (f <= -0.5). mul = 1 / (std * input scale), float32 (one
 *                input scale per observation entry: the normaliser and the scale are folded
 *                into mul).
 *   output       act = clip((float)acc * scale, -1, 1), scale = input scale * weight scale.
 *   Only the input and output steps use floats; the hidden layers are integer-only, so the
 *   same code runs on cores without an FPU (soft-float only for 39 inputs and 4 outputs).
 *
 * INTERLEAVED LAYOUT (one layout for every path)
 *   The weights are an array (row / 4, n_out, 4): for each group of four inputs, the four
 *   weights of output 0, then of output 1, ...:
 *       W[o][i] = w[4 * n_out * g + 4 * o + j],   i = 4 g + j.
 *   So one group of 16 consecutive outputs is one vector of 64 bytes for x86 vpdpbusd (16
 *   outputs x 4 inputs per instruction; 8 outputs per 32 bytes for AVX2, 4 per 16 bytes for
 *   NEON), and one output's weights are 32-bit words 4 * n_out bytes apart (the SMLAD loop
 *   reads one word per four inputs).
 *
 * BUILD-TIME PATHS (one signature, chosen by the preprocessor, bit-identical results)
 *   __ARM_FEATURE_DSP (Cortex-M4/M7/M33 with DSP), gcc/clang, little-endian: single-instruction
 *       inline assembly (SXTB16, SMLAD, LDRD, SMMUL, USAT). The inputs are packed once per layer
 *       into SMLAD's halfword pairs; blocks of four outputs keep their sums in registers, each
 *       pair of input words loaded once for all four, two groups of four inputs per iteration:
 *       per 16 multiply-accumulates 3 LDRD, 8 SXTB16 and 8 SMLAD (the one-output loop: 6 loads,
 *       8 SXTB16, 8 SMLAD per 16). The layers inline into the forward pass (constant strides).
 *       Requantisation for shift >= 33 is SMMUL, a shift and USAT (tenet_s8_requant_dsp; the
 *       same value as the 64-bit rule). Stack: row/2 words of packed inputs (`scratch`). With
 *       the W16 LAYOUT (tenet-export --mcu-layout speed, twice the weight flash; see the end of
 *       this file) the weights are SMLAD's pairs already: 5 LDRD and 8 SMLAD per 16. Measured on
 *       the MT50 policy under QEMU (Cortex-M4F): 99K instructions per call with the one-output
 *       loop, 66K blocked, 46K with the W16 LAYOUT (docs/results/firmware.md);
 *   TENET_S8_EMULATE_DSP: the same DSP loops with portable C emulations of the instructions
 *       (the host test of the DSP loops);
 *   TENET_S8_NO_DSP: force the portable loop even where the DSP extension exists;
 *   x86 with AVX-512 F/BW/VL/VNNI (gcc/clang, e.g. -march=native on Ice Lake or later, Zen 4):
 *       compiler intrinsics (<immintrin.h>, the compiler's own header, included only then):
 *       vpdpbusd, 64 multiply-accumulates per instruction, eight vectors of 16 outputs at a
 *       time. It multiplies unsigned by signed bytes: an input >= 0 (after a ReLU) is the
 *       unsigned operand; a signed input (the first layer) is the signed operand and the weights
 *       the unsigned one as w + 128 (w ^ 0x80), and 128 * sum_i x[i] is subtracted.
 *       Requantisation, input quantisation and dequantisation run 16 lanes at a time; stack:
 *       512 bytes of sums. TENET_S8_NO_SIMD avoids this path;
 *   x86-64 with AVX2 but not the above (gcc/clang, e.g. -march=native on Haswell..Alder Lake,
 *       Zen 1-3; -mavx2 -mfma -mno-avx512f on any AVX2 CPU): <immintrin.h> intrinsics, 8
 *       outputs x 4 inputs per 256-bit vector, eight vectors (64 outputs) at a time:
 *       vpmaddubsw + vpmaddwd (32 multiply-accumulates per pair), or with __AVXVNNI__
 *       (-mavxvnni: Alder Lake, Sapphire Rapids, Zen 5) one 256-bit vpdpbusd. The unsigned
 *       operand is |x| and the signed one w * sign(x) (vpsignb; skipped when every x >= 0), so
 *       vpmaddubsw's int16 pair sums never saturate. Requantisation, input quantisation and
 *       dequantisation run 8 lanes at a time; partial vectors through vpmaskmovd (no access
 *       past the arrays). Stack: 256 bytes of sums. TENET_S8_NO_SIMD avoids this path;
 *   AArch64 with NEON, little-endian (gcc/clang: Raspberry Pi 3-5, Jetson, Apple, Graviton):
 *       <arm_neon.h> intrinsics, 4 outputs x 4 inputs per 128-bit vector, blocks of 16 outputs:
 *       sdot where __ARM_FEATURE_DOTPROD (-march=armv8.2-a+dotprod and later cores), else
 *       smull + smlal (two groups' int8 x int8 products summed in int16, exact) + sadalp.
 *       Requantisation per output, as in the portable loop. Stack: 64 bytes of sums.
 *       TENET_S8_NO_SIMD avoids this path;
 *   64-bit hosts without the above built with AVX2 or for AArch64 (i.e. with TENET_S8_NO_SIMD),
 *       or anywhere with TENET_S8_FORCE_HOST (SSE2-only x86-64 builds measured no faster than
 *       the portable loop, so not by default): a C loop
 *       written for auto-vectorisation (no intrinsics): blocks of 16 outputs, per group of four
 *       inputs one elementwise pass over the block's 64 contiguous weight bytes times the
 *       inputs repeated (int16 products, int32 per-byte sums). Stack: 384 bytes (256 of sums,
 *       128 of repeated inputs) plus 64 of block results. TENET_S8_NO_HOST avoids this path
 *       (TENET_S8_NO_SIMD alone leaves it on);
 *   otherwise: the portable loop, tenet_dot_s8_ref per output.
 *   Every path sums the same exact integer products (int32 wrap-around of intermediate sums
 *   cancels exactly: the final sum is in range), so every path gives the same bits.
 *   A header exported with --mcu-layout speed stores its weights in the W16 LAYOUT instead and
 *   calls tenet_dense_relu_s8w16 / tenet_dense_out_s8w16: the DSP loop above where
 *   __ARM_FEATURE_DSP, the portable loop on that layout everywhere else (the x86/NEON paths read
 *   the INTERLEAVED LAYOUT only).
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
#if !TENET_S8_DSP && !defined(TENET_S8_NO_SIMD) && (defined(__GNUC__) || defined(__clang__)) && \
    defined(__AVX512F__) && defined(__AVX512BW__) && defined(__AVX512VL__) && defined(__AVX512VNNI__)
#define TENET_S8_AVX512 1 /* x86 AVX-512 VNNI intrinsics */
#include <immintrin.h>
#else
#define TENET_S8_AVX512 0
#endif
#if !TENET_S8_DSP && !TENET_S8_AVX512 && !defined(TENET_S8_NO_SIMD) && (defined(__GNUC__) || defined(__clang__)) && \
    defined(__AVX2__) && defined(__x86_64__) /* 64-bit: _mm_cvtsi128_si64 */
#if defined(__AVXVNNI__)
#define TENET_S8_AVX2 2 /* x86 AVX-VNNI: 256-bit vpdpbusd */
#else
#define TENET_S8_AVX2 1 /* x86 AVX2: vpmaddubsw + vpmaddwd */
#endif
#include <immintrin.h>
#else
#define TENET_S8_AVX2 0
#endif
#if !TENET_S8_DSP && !TENET_S8_AVX512 && !TENET_S8_AVX2 && !defined(TENET_S8_NO_SIMD) && \
    (defined(__GNUC__) || defined(__clang__)) && defined(__aarch64__) && defined(__ARM_NEON) && \
    defined(__BYTE_ORDER__) && (__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__)
#if defined(__ARM_FEATURE_DOTPROD)
#define TENET_S8_NEON 2 /* AArch64 NEON with the dot-product extension: sdot */
#else
#define TENET_S8_NEON 1 /* AArch64 NEON: smull + smlal + sadalp */
#endif
#include <arm_neon.h>
#else
#define TENET_S8_NEON 0
#endif
#if !TENET_S8_DSP && !TENET_S8_AVX512 && !TENET_S8_AVX2 && !TENET_S8_NEON && !defined(TENET_S8_NO_HOST) && \
    (defined(TENET_S8_FORCE_HOST) || \
     (defined(UINTPTR_MAX) && UINTPTR_MAX > 0xffffffffu && (defined(__AVX2__) || defined(__aarch64__))))
#define TENET_S8_HOST 1 /* portable C blocked loop that compilers vectorise (64-bit hosts) */
#else
#define TENET_S8_HOST 0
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

#if TENET_S8_AVX2
/* All-ones in the first n (<= 8) 32-bit lanes: the masks of vpmaskmovd, which never touches the
 * memory of masked-off lanes (no read past the weights of the last outputs). */
static inline __m256i tenet_s8_v8_lanes(size_t n)
{
    return _mm256_cmpgt_epi32(_mm256_set1_epi32((int32_t)n), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
}

/* The first nb (<= 8) 32-bit lanes of v, each in [-128, 127] or saturated to it, as bytes. */
static inline void tenet_s8_v8_store_bytes(__m256i v, size_t nb, int8_t *TENET_S8_RESTRICT y)
{
    const __m256i b = _mm256_packs_epi16(_mm256_packs_epi32(v, v), _mm256_setzero_si256()); /* per 128-bit half */
    const __m128i lo8 = _mm_unpacklo_epi32(_mm256_castsi256_si128(b), _mm256_extracti128_si256(b, 1));
    uint64_t bits;
    size_t k;
    if (nb == 8u) {
        _mm_storel_epi64((__m128i *)(void *)y, lo8);
    } else { /* byte by byte from a register: a copy loop from memory would become a memcpy call */
        bits = (uint64_t)_mm_cvtsi128_si64(lo8);
        for (k = 0; k < nb; ++k) {
            y[k] = (int8_t)(uint8_t)(bits >> (8u * k));
        }
    }
}
#endif

/* Input quantisation (the scheme's "input" rule above): obs raw floats -> x int8 in
 * [-127, 127]. mul[k] > 0 and finite, mean[k] finite (the exporter checks both). */
static inline void tenet_quantize_input_s8(const float *TENET_S8_RESTRICT obs,
                                           const float *TENET_S8_RESTRICT mean,
                                           const float *TENET_S8_RESTRICT mul, size_t n,
                                           int8_t *TENET_S8_RESTRICT x)
{
    size_t k;
#if TENET_S8_AVX512
    /* the same float32 operations 16 lanes at a time (min/max = the clamp: t is never NaN) */
    const __m512i exp_bits = _mm512_set1_epi32(0x7f800000);
    const __m512i one = _mm512_set1_epi32(1);
    for (k = 0; k < n; k += 16u) {
        const __mmask16 m = n - k >= 16u ? (__mmask16)0xffffu : (__mmask16)((1u << (n - k)) - 1u);
        const __m512 o = _mm512_maskz_loadu_ps(m, obs + k);
        const __m512 mu = _mm512_maskz_loadu_ps(m, mean + k);
        const __mmask16 finite = _mm512_cmpneq_epi32_mask(_mm512_and_si512(_mm512_castps_si512(o), exp_bits), exp_bits);
        __m512 t = _mm512_sub_ps(_mm512_mask_blend_ps(finite, mu, o), mu);
        __m512 f;
        __m512i r;
        t = _mm512_mul_ps(t, _mm512_maskz_loadu_ps(m, mul + k));
        t = _mm512_min_ps(_mm512_max_ps(t, _mm512_set1_ps(-127.0f)), _mm512_set1_ps(127.0f));
        r = _mm512_cvttps_epi32(t);
        f = _mm512_sub_ps(t, _mm512_cvtepi32_ps(r));
        r = _mm512_mask_add_epi32(r, _mm512_cmp_ps_mask(f, _mm512_set1_ps(0.5f), _CMP_GE_OQ), r, one);
        r = _mm512_mask_sub_epi32(r, _mm512_cmp_ps_mask(f, _mm512_set1_ps(-0.5f), _CMP_LE_OQ), r, one);
        _mm512_mask_cvtepi32_storeu_epi8(x + k, m, r);
    }
#elif TENET_S8_AVX2
    /* the same float32 operations 8 lanes at a time; a masked-off lane loads zeros and gives 0 */
    const __m256i exp_bits = _mm256_set1_epi32(0x7f800000);
    for (k = 0; k < n; k += 8u) {
        const size_t nb = n - k < 8u ? n - k : 8u;
        const __m256i m = tenet_s8_v8_lanes(nb);
        const __m256 o = _mm256_maskload_ps(obs + k, m);
        const __m256 mu = _mm256_maskload_ps(mean + k, m);
        const __m256 inf_nan = _mm256_castsi256_ps(
            _mm256_cmpeq_epi32(_mm256_and_si256(_mm256_castps_si256(o), exp_bits), exp_bits));
        __m256 t = _mm256_sub_ps(_mm256_blendv_ps(o, mu, inf_nan), mu);
        __m256 f;
        __m256i r;
        t = _mm256_mul_ps(t, _mm256_maskload_ps(mul + k, m));
        t = _mm256_min_ps(_mm256_max_ps(t, _mm256_set1_ps(-127.0f)), _mm256_set1_ps(127.0f));
        r = _mm256_cvttps_epi32(t);
        f = _mm256_sub_ps(t, _mm256_cvtepi32_ps(r));
        r = _mm256_sub_epi32(r, _mm256_castps_si256(_mm256_cmp_ps(f, _mm256_set1_ps(0.5f), _CMP_GE_OQ)));  /* +1 */
        r = _mm256_add_epi32(r, _mm256_castps_si256(_mm256_cmp_ps(f, _mm256_set1_ps(-0.5f), _CMP_LE_OQ))); /* -1 */
        tenet_s8_v8_store_bytes(r, nb, x + k);
    }
#else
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
#endif
}

/* The requantisation rule (see above): acc -> int8 in [0, 127]. shift in [1, 62]. */
static inline int8_t tenet_requant_relu_s8(int32_t acc, int32_t mult, uint32_t shift)
{
    int64_t v;
    if (acc <= 0) { /* MCUs: skip the 64-bit product for the outputs the ReLU zeroes */
        return 0;
    }
    v = ((int64_t)acc * (int64_t)mult + ((int64_t)1 << (shift - 1u))) >> shift;
    return (int8_t)(v > 127 ? 127 : v);
}

/* Reference dot product, the specification: b + sum_i x[i] * W[o][i], i ascending, int32, for
 * the output whose first weight word is at wo = w + 4 * o, the next ones `step` = 4 * n_out
 * bytes apart (INTERLEAVED LAYOUT). Integer sums without overflow do not depend on the order: every path gives
 * these bits. */
static inline int32_t tenet_dot_s8_ref(const int8_t *TENET_S8_RESTRICT x, const int8_t *TENET_S8_RESTRICT wo,
                                       size_t row, size_t step, int32_t b)
{
    int32_t acc = b;
    size_t g;
    for (g = 0; g < row; g += 4u, wo += step) {
        acc += (int32_t)x[g] * (int32_t)wo[0];
        acc += (int32_t)x[g + 1u] * (int32_t)wo[1];
        acc += (int32_t)x[g + 2u] * (int32_t)wo[2];
        acc += (int32_t)x[g + 3u] * (int32_t)wo[3];
    }
    return acc;
}

#if TENET_S8_DSP == 1
/* Cortex-M builds inline the layers into the forward pass, so row and n_out are constants
 * there: the weight strides become immediate offsets and the registers stay free for the
 * accumulators (gcc -O2 otherwise keeps one out-of-line copy of a layer and spills). */
#define TENET_S8_DSP_INLINE __attribute__((always_inline))
#else
#define TENET_S8_DSP_INLINE
#endif

#if TENET_S8_DSP == 1
/* Cortex-M DSP extension, one instruction each. SXTB16: sign-extend bytes 0 and 2 to two
 * halfwords; with ROR #8, bytes 1 and 3. SMLAD: acc + lo(a)*lo(b) + hi(a)*hi(b) (wraps modulo
 * 2^32). SMMUL: the high word of the 64-bit product. USAT #7 (ASR #1): clamp(v >> 1, 0, 127).
 * LDRD: two words; in assembly because gcc splits word loads from C into single LDRs when it
 * cannot prove the pair aligned, and reorders them into spills. The "m" operands tell the
 * compiler which bytes each load reads (as char: no aliasing assumption); every address is
 * word-aligned (the arrays are 64-byte aligned, offsets multiples of 4), which LDRD needs. */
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
static inline uint32_t tenet_s8_mulhi(int32_t a, int32_t b) /* floor(a * b / 2^32) for a, b > 0 */
{
    uint32_t r;
    __asm__("smmul %0, %1, %2" : "=r"(r) : "r"(a), "r"(b));
    return r;
}
static inline uint32_t tenet_s8_usat7_half(uint32_t v) /* min(127, v >> 1) for v < 2^31 */
{
    uint32_t r;
    __asm__("usat %0, #7, %1, asr #1" : "=r"(r) : "r"(v));
    return r;
}
#if defined(__thumb2__) /* Thumb-2 LDRD takes any two registers (A32 needs an even/odd pair) */
#define TENET_S8_LDRD_ASM 1
static inline void tenet_s8_ld2(const uint8_t *p, uint32_t *w0, uint32_t *w1) /* the words at p, p + 4 */
{
    __asm__("ldrd %0, %1, [%2]" : "=r"(*w0), "=r"(*w1) : "r"(p), "m"(*(const uint8_t (*)[8])p));
}
static inline void tenet_s8_ld2_8(const uint8_t *p, uint32_t *w0, uint32_t *w1) /* the words at p + 8, p + 12 */
{
    __asm__("ldrd %0, %1, [%2, #8]" : "=r"(*w0), "=r"(*w1) : "r"(p), "m"(*(const uint8_t (*)[16])p));
}
static inline void tenet_s8_ld2_inc(const uint8_t **p, uint32_t *w0, uint32_t *w1) /* at *p, then *p += 8 */
{
    __asm__("ldrd %0, %1, [%2], #8" : "=r"(*w0), "=r"(*w1), "+r"(*p) : "m"(*(const uint8_t (*)[8])*p));
}
#endif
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
static inline uint32_t tenet_s8_mulhi(int32_t a, int32_t b)
{
    return (uint32_t)(((uint64_t)(uint32_t)a * (uint32_t)b) >> 32);
}
static inline uint32_t tenet_s8_usat7_half(uint32_t v)
{
    return v >> 1 > 127u ? 127u : v >> 1;
}
#endif

#if TENET_S8_DSP && !defined(TENET_S8_LDRD_ASM) /* the emulation, and 32-bit A-profile cores in A32 code */
static inline void tenet_s8_ld2(const uint8_t *p, uint32_t *w0, uint32_t *w1)
{
    __builtin_memcpy(w0, p, 4);
    __builtin_memcpy(w1, p + 4, 4);
}
static inline void tenet_s8_ld2_8(const uint8_t *p, uint32_t *w0, uint32_t *w1)
{
    tenet_s8_ld2(p + 8, w0, w1);
}
static inline void tenet_s8_ld2_inc(const uint8_t **p, uint32_t *w0, uint32_t *w1)
{
    tenet_s8_ld2(*p, w0, w1);
    *p += 8;
}
#endif

#if TENET_S8_DSP
/* x (row int8, row % 4 == 0) -> row/2 words for SMLAD: per group of four inputs x0..x3 the
 * words (x0 | x2 << 16) and (x1 | x3 << 16), i.e. SXTB16 and SXTB16 ROR 8 of the input word.
 * They pair with SXTB16(w) = (w0, w2) and SXTB16(w ROR 8) = (w1, w3) of a weight word w0..w3
 * (little-endian), and with the two weight words of an output in the W16 LAYOUT. */
static inline void tenet_s8_pack_pairs(const int8_t *TENET_S8_RESTRICT x, size_t row,
                                       uint32_t *TENET_S8_RESTRICT xw)
{
    size_t g;
    uint32_t v;
    for (g = 0; g < row; g += 4) {
        __builtin_memcpy(&v, x + g, 4);
        xw[g / 2] = tenet_s8_sxtb16(v);
        xw[g / 2 + 1] = tenet_s8_sxtb16_ror8(v);
    }
}

/* b + sum over one output's weights (tenet_dot_s8_ref on packed inputs): four
 * multiply-accumulates per weight word, eight per loop iteration. */
static inline int32_t tenet_dot_s8_dsp(const uint32_t *TENET_S8_RESTRICT xw, const int8_t *TENET_S8_RESTRICT wo,
                                       size_t row, size_t step, int32_t b)
{
    int32_t acc = b;
    const uint32_t *TENET_S8_RESTRICT end = xw + row / 8u * 4u;
    uint32_t w0, w1;
    for (; xw != end; xw += 4, wo += 2u * step) {
        __builtin_memcpy(&w0, wo, 4);
        __builtin_memcpy(&w1, wo + step, 4);
        acc = tenet_s8_smlad(xw[0], tenet_s8_sxtb16(w0), acc);
        acc = tenet_s8_smlad(xw[1], tenet_s8_sxtb16_ror8(w0), acc);
        acc = tenet_s8_smlad(xw[2], tenet_s8_sxtb16(w1), acc);
        acc = tenet_s8_smlad(xw[3], tenet_s8_sxtb16_ror8(w1), acc);
    }
    if (row % 8u) { /* row % 8 == 4 */
        __builtin_memcpy(&w0, wo, 4);
        acc = tenet_s8_smlad(xw[0], tenet_s8_sxtb16(w0), acc);
        acc = tenet_s8_smlad(xw[1], tenet_s8_sxtb16_ror8(w0), acc);
    }
    return acc;
}

/* Four multiply-accumulates of one weight word w0..w3 with the packed inputs x0 = (x0, x2),
 * x1 = (x1, x3): SXTB16, SMLAD, SXTB16 ROR 8, SMLAD. */
#define TENET_S8_DSP_MAC4(x0, x1, w, acc) \
    acc = tenet_s8_smlad(x1, tenet_s8_sxtb16_ror8(w), tenet_s8_smlad(x0, tenet_s8_sxtb16(w), acc))

/* One group of four inputs for four outputs, INTERLEAVED LAYOUT (16 contiguous bytes at p):
 * 3 LDRD (inputs, then two words at a time), 8 SXTB16, 8 SMLAD for 16 multiply-accumulates. */
#define TENET_S8_DSP_GROUP4(xp, p, a0, a1, a2, a3) \
    do { \
        uint32_t x0_, x1_, w0_, w1_; \
        tenet_s8_ld2_inc(&(xp), &x0_, &x1_); \
        tenet_s8_ld2(p, &w0_, &w1_); \
        TENET_S8_DSP_MAC4(x0_, x1_, w0_, a0); \
        TENET_S8_DSP_MAC4(x0_, x1_, w1_, a1); \
        tenet_s8_ld2_8(p, &w0_, &w1_); \
        TENET_S8_DSP_MAC4(x0_, x1_, w0_, a2); \
        TENET_S8_DSP_MAC4(x0_, x1_, w1_, a3); \
    } while (0)

/* Register blocking, INTERLEAVED LAYOUT: a[k] += sum_i x[i] W[o + k][i] for the four
 * consecutive outputs whose weight words start at p = w + 4 o, groups gstep = 4 * n_out bytes
 * apart; xw = the packed inputs. Each pair of input words is loaded once for all four outputs,
 * two groups per iteration (the one-output loop reads 6 words per 8 multiply-accumulates). */
static inline TENET_S8_DSP_INLINE void tenet_s8_dsp_sums4(const uint32_t *xw, size_t row, const int8_t *w,
                                                         size_t gstep, int32_t *TENET_S8_RESTRICT a)
{
    int32_t a0 = a[0], a1 = a[1], a2 = a[2], a3 = a[3];
    const uint8_t *xp = (const uint8_t *)xw, *p = (const uint8_t *)w;
    const uint8_t *const end = xp + row / 8u * 16u; /* 16 bytes of packed inputs per 8 inputs */
    for (; xp != end; p += 2u * gstep) {
        TENET_S8_DSP_GROUP4(xp, p, a0, a1, a2, a3);
        TENET_S8_DSP_GROUP4(xp, p + gstep, a0, a1, a2, a3);
    }
    if (row % 8u) { /* row % 8 == 4: one group left */
        TENET_S8_DSP_GROUP4(xp, p, a0, a1, a2, a3);
    }
    a[0] = a0;
    a[1] = a1;
    a[2] = a2;
    a[3] = a3;
}

/* One group for a full block of four outputs in the W16 LAYOUT (32 contiguous bytes at q): the
 * weights are the halfword pairs SMLAD takes, so 5 LDRD and 8 SMLAD for 16 multiply-accumulates. */
#define TENET_S8_W16_GROUP4(xp, q, a0, a1, a2, a3) \
    do { \
        uint32_t x0_, x1_, w0_, w1_; \
        tenet_s8_ld2_inc(&(xp), &x0_, &x1_); \
        tenet_s8_ld2_inc(&(q), &w0_, &w1_); \
        a0 = tenet_s8_smlad(x1_, w1_, tenet_s8_smlad(x0_, w0_, a0)); \
        tenet_s8_ld2_inc(&(q), &w0_, &w1_); \
        a1 = tenet_s8_smlad(x1_, w1_, tenet_s8_smlad(x0_, w0_, a1)); \
        tenet_s8_ld2_inc(&(q), &w0_, &w1_); \
        a2 = tenet_s8_smlad(x1_, w1_, tenet_s8_smlad(x0_, w0_, a2)); \
        tenet_s8_ld2_inc(&(q), &w0_, &w1_); \
        a3 = tenet_s8_smlad(x1_, w1_, tenet_s8_smlad(x0_, w0_, a3)); \
    } while (0)

/* The same as tenet_s8_dsp_sums4 for a full block of four outputs in the W16 LAYOUT whose
 * weights start at q: one sequential stream of weights, two groups per iteration. */
static inline TENET_S8_DSP_INLINE void tenet_s8_w16_sums4(const uint32_t *xw, size_t row, const int16_t *w,
                                                         int32_t *TENET_S8_RESTRICT a)
{
    int32_t a0 = a[0], a1 = a[1], a2 = a[2], a3 = a[3];
    const uint8_t *xp = (const uint8_t *)xw, *q = (const uint8_t *)w;
    const uint8_t *const end = xp + row / 8u * 16u;
    while (xp != end) {
        TENET_S8_W16_GROUP4(xp, q, a0, a1, a2, a3);
        TENET_S8_W16_GROUP4(xp, q, a0, a1, a2, a3);
    }
    if (row % 8u) { /* row % 8 == 4: one group left */
        TENET_S8_W16_GROUP4(xp, q, a0, a1, a2, a3);
    }
    a[0] = a0;
    a[1] = a1;
    a[2] = a2;
    a[3] = a3;
}

/* b + sum over output k of a W16 block of nb (< 4) outputs whose weights start at w. */
static inline int32_t tenet_s8_w16_dot_dsp(const uint32_t *TENET_S8_RESTRICT xw, size_t row,
                                           const int16_t *TENET_S8_RESTRICT w, size_t nb, size_t k, int32_t b)
{
    const uint8_t *q = (const uint8_t *)(w + 4u * k);
    uint32_t w0, w1;
    size_t g;
    for (g = 0; g < row / 4u; ++g, q += 8u * nb) {
        tenet_s8_ld2(q, &w0, &w1);
        b = tenet_s8_smlad(xw[2u * g + 1u], w1, tenet_s8_smlad(xw[2u * g], w0, b));
    }
    return b;
}

/* tenet_requant_relu_s8 in fewer instructions on a 32-bit core, the same value. For acc > 0
 * and shift >= 33 (the usual case: mult is normalised to [2^30, 2^31) and the scale ratio is
 * below 1), with hi = floor(acc * mult / 2^32) (one SMMUL) and q = hi >> (shift - 33),
 *     q = floor(acc * mult / 2^(shift - 1))   (a floor of a floor is the floor of the quotient),
 *     floor((acc * mult + 2^(shift-1)) / 2^shift) = (q + 1) >> 1, and min(127, .) is USAT #7.
 * q < 2^30, so q + 1 fits. Smaller shifts take the 64-bit rule. */
static inline int8_t tenet_s8_requant_dsp(int32_t acc, int32_t mult, uint32_t shift)
{
    if (acc <= 0) { /* the ReLU: about half the outputs of a layer, in two instructions */
        return 0;
    }
    if (shift < 33u) {
        return tenet_requant_relu_s8(acc, mult, shift);
    }
    return (int8_t)tenet_s8_usat7_half((tenet_s8_mulhi(acc, mult) >> (shift - 33u)) + 1u);
}
#endif

#if TENET_S8_AVX512
/* Mask of the first n (<= 16) 32-bit lanes, and of the first n (<= 64) bytes. */
static inline __mmask16 tenet_s8_lanes(size_t n)
{
    return (__mmask16)((1u << n) - 1u);
}
static inline __mmask64 tenet_s8_bytes(size_t n)
{
    return n >= 64u ? ~(__mmask64)0 : (((__mmask64)1 << n) - 1u);
}

/* 1 if some x[i] < 0 (i < n). */
static inline int tenet_s8_any_negative(const int8_t *TENET_S8_RESTRICT x, size_t n)
{
    __mmask64 neg = 0;
    size_t i;
    for (i = 0; i < n; i += 64u) {
        neg |= _mm512_movepi8_mask(_mm512_maskz_loadu_epi8(tenet_s8_bytes(n - i), x + i));
    }
    return neg != 0;
}

/* The four bytes x[0..3] in every 32-bit lane. */
static inline __m512i tenet_s8_bcast4(const int8_t *TENET_S8_RESTRICT x)
{
    int32_t v;
    __builtin_memcpy(&v, x, 4);
    return _mm512_set1_epi32(v);
}

/* Every lane: 128 * sum_i x[i] (mod 2^32), what a signed-input sum subtracts (see below). */
static inline __m512i tenet_s8_signed_offset(const int8_t *TENET_S8_RESTRICT x, size_t row)
{
    __m512i s = _mm512_setzero_si512();
    size_t i;
    for (i = 0; i < row; i += 64u) {
        s = _mm512_dpbusd_epi32(s, _mm512_set1_epi8(1), _mm512_maskz_loadu_epi8(tenet_s8_bytes(row - i), x + i));
    }
    return _mm512_slli_epi32(_mm512_set1_epi32(_mm512_reduce_add_epi32(s)), 7);
}

/* The sums of 128 consecutive outputs (eight vectors of 16 lanes) whose weights start at w0 =
 * w + 4 * start, groups gstep = 4 * n_out bytes apart: a[v] lane r += sum_i x[i] W[start+16v+r][i].
 * A signed x is vpdpbusd's signed operand and the weights, read as w ^ 0x80 = w + 128, its
 * unsigned one: the sum gains 128 * sum_i x[i], which the caller took off a[] already.
 * Intermediate int32 sums may wrap around; the final one is exact (it is in range). */
static inline void tenet_s8_dots128(const int8_t *TENET_S8_RESTRICT x, size_t row,
                                    const int8_t *TENET_S8_RESTRICT w0, size_t gstep, int negative,
                                    __m512i *TENET_S8_RESTRICT a)
{
    __m512i a0 = a[0], a1 = a[1], a2 = a[2], a3 = a[3], a4 = a[4], a5 = a[5], a6 = a[6], a7 = a[7];
    const int8_t *TENET_S8_RESTRICT p = w0;
    size_t g;
    if (negative) {
        const __m512i flip = _mm512_set1_epi32((int32_t)-2139062144); /* bytes 0x80 */
        for (g = 0; g < row; g += 4u, p += gstep) {
            const __m512i xb = tenet_s8_bcast4(x + g);
            a0 = _mm512_dpbusd_epi32(a0, _mm512_xor_si512(_mm512_loadu_si512(p), flip), xb);
            a1 = _mm512_dpbusd_epi32(a1, _mm512_xor_si512(_mm512_loadu_si512(p + 64), flip), xb);
            a2 = _mm512_dpbusd_epi32(a2, _mm512_xor_si512(_mm512_loadu_si512(p + 128), flip), xb);
            a3 = _mm512_dpbusd_epi32(a3, _mm512_xor_si512(_mm512_loadu_si512(p + 192), flip), xb);
            a4 = _mm512_dpbusd_epi32(a4, _mm512_xor_si512(_mm512_loadu_si512(p + 256), flip), xb);
            a5 = _mm512_dpbusd_epi32(a5, _mm512_xor_si512(_mm512_loadu_si512(p + 320), flip), xb);
            a6 = _mm512_dpbusd_epi32(a6, _mm512_xor_si512(_mm512_loadu_si512(p + 384), flip), xb);
            a7 = _mm512_dpbusd_epi32(a7, _mm512_xor_si512(_mm512_loadu_si512(p + 448), flip), xb);
        }
    } else {
        for (g = 0; g < row; g += 4u, p += gstep) {
            const __m512i xb = tenet_s8_bcast4(x + g);
            a0 = _mm512_dpbusd_epi32(a0, xb, _mm512_loadu_si512(p));
            a1 = _mm512_dpbusd_epi32(a1, xb, _mm512_loadu_si512(p + 64));
            a2 = _mm512_dpbusd_epi32(a2, xb, _mm512_loadu_si512(p + 128));
            a3 = _mm512_dpbusd_epi32(a3, xb, _mm512_loadu_si512(p + 192));
            a4 = _mm512_dpbusd_epi32(a4, xb, _mm512_loadu_si512(p + 256));
            a5 = _mm512_dpbusd_epi32(a5, xb, _mm512_loadu_si512(p + 320));
            a6 = _mm512_dpbusd_epi32(a6, xb, _mm512_loadu_si512(p + 384));
            a7 = _mm512_dpbusd_epi32(a7, xb, _mm512_loadu_si512(p + 448));
        }
    }
    a[0] = a0; a[1] = a1; a[2] = a2; a[3] = a3; a[4] = a4; a[5] = a5; a[6] = a6; a[7] = a7;
}

/* The same for nb <= 16 outputs (one vector, masked loads), four chains over the groups. */
static inline __m512i tenet_s8_dots16(const int8_t *TENET_S8_RESTRICT x, size_t row,
                                      const int8_t *TENET_S8_RESTRICT p, size_t gstep, size_t nb, int negative,
                                      __m512i acc)
{
    const __mmask64 m = tenet_s8_bytes(4u * nb);
    const __m512i flip = negative ? _mm512_set1_epi32((int32_t)-2139062144) : _mm512_setzero_si512();
    __m512i a1 = _mm512_setzero_si512(), a2 = a1, a3 = a1;
    size_t g = 0;
    if (negative) {
        for (; g + 16u <= row; g += 16u, p += 4u * gstep) {
            acc = _mm512_dpbusd_epi32(acc, _mm512_xor_si512(_mm512_maskz_loadu_epi8(m, p), flip), tenet_s8_bcast4(x + g));
            a1 = _mm512_dpbusd_epi32(a1, _mm512_xor_si512(_mm512_maskz_loadu_epi8(m, p + gstep), flip), tenet_s8_bcast4(x + g + 4u));
            a2 = _mm512_dpbusd_epi32(a2, _mm512_xor_si512(_mm512_maskz_loadu_epi8(m, p + 2u * gstep), flip), tenet_s8_bcast4(x + g + 8u));
            a3 = _mm512_dpbusd_epi32(a3, _mm512_xor_si512(_mm512_maskz_loadu_epi8(m, p + 3u * gstep), flip), tenet_s8_bcast4(x + g + 12u));
        }
        for (; g < row; g += 4u, p += gstep) {
            acc = _mm512_dpbusd_epi32(acc, _mm512_xor_si512(_mm512_maskz_loadu_epi8(m, p), flip), tenet_s8_bcast4(x + g));
        }
    } else {
        for (; g + 16u <= row; g += 16u, p += 4u * gstep) {
            acc = _mm512_dpbusd_epi32(acc, tenet_s8_bcast4(x + g), _mm512_maskz_loadu_epi8(m, p));
            a1 = _mm512_dpbusd_epi32(a1, tenet_s8_bcast4(x + g + 4u), _mm512_maskz_loadu_epi8(m, p + gstep));
            a2 = _mm512_dpbusd_epi32(a2, tenet_s8_bcast4(x + g + 8u), _mm512_maskz_loadu_epi8(m, p + 2u * gstep));
            a3 = _mm512_dpbusd_epi32(a3, tenet_s8_bcast4(x + g + 12u), _mm512_maskz_loadu_epi8(m, p + 3u * gstep));
        }
        for (; g < row; g += 4u, p += gstep) {
            acc = _mm512_dpbusd_epi32(acc, tenet_s8_bcast4(x + g), _mm512_maskz_loadu_epi8(m, p));
        }
    }
    return _mm512_add_epi32(_mm512_add_epi32(acc, a1), _mm512_add_epi32(a2, a3));
}

/* Sums of the (up to) 128 outputs from `start`: acc[v] lane r = b[o] + sum_i x[i] W[o][i], o =
 * start + 16 v + r (lanes past n_out: unspecified). offset = 128 * sum_i x[i] for a signed x,
 * else 0. Returns the number of outputs done. */
static inline size_t tenet_s8_chunk_sums(const int8_t *TENET_S8_RESTRICT x, size_t row,
                                         const int8_t *TENET_S8_RESTRICT w, const int32_t *TENET_S8_RESTRICT b,
                                         size_t n_out, size_t start, int negative, __m512i offset,
                                         __m512i *TENET_S8_RESTRICT acc)
{
    const size_t gstep = 4u * n_out, n = n_out - start < 128u ? n_out - start : 128u;
    size_t v;
    for (v = 0; 16u * v < n; ++v) {
        const size_t nb = n - 16u * v < 16u ? n - 16u * v : 16u;
        acc[v] = _mm512_sub_epi32(_mm512_maskz_loadu_epi32(tenet_s8_lanes(nb), b + start + 16u * v), offset);
    }
    if (n == 128u) {
        tenet_s8_dots128(x, row, w + 4u * start, gstep, negative, acc);
    } else {
        for (v = 0; 16u * v < n; ++v) {
            const size_t nb = n - 16u * v < 16u ? n - 16u * v : 16u;
            acc[v] = tenet_s8_dots16(x, row, w + 4u * (start + 16u * v), gstep, nb, negative, acc[v]);
        }
    }
    return n;
}

/* The requantisation rule on 16 lanes: y[r] = R(acc[r], mult[r], shift[r]) for r < nb. With
 * p = max(acc, 0) * mult (vpmuludq: both factors are below 2^31, so unsigned 32 x 32 -> 64 is
 * exact; even and odd lanes separately) and q = p >> (shift - 1), the rule's
 * (p + 2^(shift-1)) >> shift equals (q + 1) >> 1 (write p = q 2^(shift-1) + r, r < 2^(shift-1)).
 * q is clamped to 255 first (then (q + 1) >> 1 <= 128), and the store saturates to 127. */
static inline void tenet_s8_requant16(__m512i acc, const int32_t *TENET_S8_RESTRICT mult,
                                      const uint8_t *TENET_S8_RESTRICT shift, size_t nb,
                                      int8_t *TENET_S8_RESTRICT y)
{
    const __mmask16 k = tenet_s8_lanes(nb);
    const __m512i one = _mm512_set1_epi32(1), low = _mm512_set1_epi64(0xffffffff), q255 = _mm512_set1_epi64(255);
    const __m512i pos = _mm512_max_epi32(acc, _mm512_setzero_si512());
    const __m512i mu = _mm512_maskz_loadu_epi32(k, mult);
    const __m512i s1 = _mm512_sub_epi32(_mm512_cvtepu8_epi32(_mm_maskz_loadu_epi8(k, shift)), one); /* shift - 1 */
    __m512i qe = _mm512_srlv_epi64(_mm512_mul_epu32(pos, mu), _mm512_and_si512(s1, low));
    __m512i qo = _mm512_srlv_epi64(_mm512_mul_epu32(_mm512_srli_epi64(pos, 32), _mm512_srli_epi64(mu, 32)),
                                   _mm512_srli_epi64(s1, 32));
    qe = _mm512_min_epu64(qe, q255);
    qo = _mm512_min_epu64(qo, q255);
    _mm512_mask_cvtsepi32_storeu_epi8(y, k, _mm512_srli_epi32(_mm512_add_epi32(_mm512_or_si512(qe, _mm512_slli_epi64(qo, 32)), one), 1));
}
#endif

#if TENET_S8_AVX2
/* x86 AVX2 (and AVX-VNNI). One 256-bit vector holds one group of four inputs for 8
 * consecutive outputs (32 bytes of the INTERLEAVED LAYOUT). vpmaddubsw multiplies unsigned by
 * signed bytes and adds adjacent pairs into int16 with saturation, so the unsigned operand must
 * stay <= 127 for the pair sums to be exact (|2 * 127 * 127| < 2^15): it is |x| (vpabsb), and
 * the signed operand the weights with the sign of x moved onto them (vpsignb: w * sign(x),
 * exact because w is in [-127, 127]). After a ReLU (every x >= 0) x itself is the unsigned
 * operand and vpsignb is skipped. vpmaddwd by ones adds the two int16 pair sums into the
 * output's int32 lane (exact). Under AVX-VNNI the same operands go to vpdpbusd, which
 * multiplies and adds the four products into int32 in one instruction (no saturation). */

/* The four bytes x[0..3] in every 32-bit lane. */
static inline __m256i tenet_s8_v8_bcast4(const int8_t *TENET_S8_RESTRICT x)
{
    int32_t v;
    __builtin_memcpy(&v, x, 4);
    return _mm256_set1_epi32(v);
}

/* acc + per 32-bit lane the four products of u (unsigned bytes, each <= 127) and s (signed). */
static inline __m256i tenet_s8_v8_madd(__m256i acc, __m256i u, __m256i s)
{
#if TENET_S8_AVX2 == 2
    return _mm256_dpbusd_avx_epi32(acc, u, s);
#else
    return _mm256_add_epi32(acc, _mm256_madd_epi16(_mm256_maddubs_epi16(u, s), _mm256_set1_epi16(1)));
#endif
}

/* 1 if some x[i] < 0 (i < n, n % 4 == 0). */
static inline int tenet_s8_v8_any_negative(const int8_t *TENET_S8_RESTRICT x, size_t n)
{
    uint32_t neg = 0, v;
    size_t i = 0;
    for (; i + 32u <= n; i += 32u) {
        neg |= (uint32_t)_mm256_movemask_epi8(_mm256_loadu_si256((const __m256i *)(const void *)(x + i)));
    }
    for (; i < n; i += 4u) {
        __builtin_memcpy(&v, x + i, 4);
        neg |= v & 0x80808080u;
    }
    return neg != 0;
}

/* a[v] lane r += sum_i x[i] W[o][i], o = start + 8 v + r, for the 64 consecutive outputs whose
 * first weight word is at p = w + 4 * start, groups gstep = 4 * n_out bytes apart: eight
 * accumulators in registers, one broadcast of x per group. */
static inline void tenet_s8_v8_dots64(const int8_t *TENET_S8_RESTRICT x, size_t row,
                                      const int8_t *TENET_S8_RESTRICT p, size_t gstep, int negative,
                                      __m256i *TENET_S8_RESTRICT a)
{
    __m256i a0 = a[0], a1 = a[1], a2 = a[2], a3 = a[3], a4 = a[4], a5 = a[5], a6 = a[6], a7 = a[7];
    const __m256i *q;
    size_t g;
    if (negative) {
        for (g = 0; g < row; g += 4u, p += gstep) {
            const __m256i xb = tenet_s8_v8_bcast4(x + g), ux = _mm256_abs_epi8(xb);
            q = (const __m256i *)(const void *)p;
            a0 = tenet_s8_v8_madd(a0, ux, _mm256_sign_epi8(_mm256_loadu_si256(q), xb));
            a1 = tenet_s8_v8_madd(a1, ux, _mm256_sign_epi8(_mm256_loadu_si256(q + 1), xb));
            a2 = tenet_s8_v8_madd(a2, ux, _mm256_sign_epi8(_mm256_loadu_si256(q + 2), xb));
            a3 = tenet_s8_v8_madd(a3, ux, _mm256_sign_epi8(_mm256_loadu_si256(q + 3), xb));
            a4 = tenet_s8_v8_madd(a4, ux, _mm256_sign_epi8(_mm256_loadu_si256(q + 4), xb));
            a5 = tenet_s8_v8_madd(a5, ux, _mm256_sign_epi8(_mm256_loadu_si256(q + 5), xb));
            a6 = tenet_s8_v8_madd(a6, ux, _mm256_sign_epi8(_mm256_loadu_si256(q + 6), xb));
            a7 = tenet_s8_v8_madd(a7, ux, _mm256_sign_epi8(_mm256_loadu_si256(q + 7), xb));
        }
    } else {
        for (g = 0; g < row; g += 4u, p += gstep) {
            const __m256i xb = tenet_s8_v8_bcast4(x + g);
            q = (const __m256i *)(const void *)p;
            a0 = tenet_s8_v8_madd(a0, xb, _mm256_loadu_si256(q));
            a1 = tenet_s8_v8_madd(a1, xb, _mm256_loadu_si256(q + 1));
            a2 = tenet_s8_v8_madd(a2, xb, _mm256_loadu_si256(q + 2));
            a3 = tenet_s8_v8_madd(a3, xb, _mm256_loadu_si256(q + 3));
            a4 = tenet_s8_v8_madd(a4, xb, _mm256_loadu_si256(q + 4));
            a5 = tenet_s8_v8_madd(a5, xb, _mm256_loadu_si256(q + 5));
            a6 = tenet_s8_v8_madd(a6, xb, _mm256_loadu_si256(q + 6));
            a7 = tenet_s8_v8_madd(a7, xb, _mm256_loadu_si256(q + 7));
        }
    }
    a[0] = a0; a[1] = a1; a[2] = a2; a[3] = a3; a[4] = a4; a[5] = a5; a[6] = a6; a[7] = a7;
}

/* The same for nb <= 8 outputs (one vector; a partial one through vpmaskmovd), two chains. */
static inline __m256i tenet_s8_v8_dots8(const int8_t *TENET_S8_RESTRICT x, size_t row,
                                        const int8_t *TENET_S8_RESTRICT p, size_t gstep, size_t nb, int negative,
                                        __m256i acc)
{
    const __m256i m = tenet_s8_v8_lanes(nb);
    __m256i a1 = _mm256_setzero_si256(), w0, w1;
    size_t g = 0;
    for (; g + 8u <= row; g += 8u, p += 2u * gstep) {
        const __m256i x0 = tenet_s8_v8_bcast4(x + g), x1 = tenet_s8_v8_bcast4(x + g + 4u);
        if (nb == 8u) {
            w0 = _mm256_loadu_si256((const __m256i *)(const void *)p);
            w1 = _mm256_loadu_si256((const __m256i *)(const void *)(p + gstep));
        } else {
            w0 = _mm256_maskload_epi32((const int *)(const void *)p, m);
            w1 = _mm256_maskload_epi32((const int *)(const void *)(p + gstep), m);
        }
        if (negative) {
            acc = tenet_s8_v8_madd(acc, _mm256_abs_epi8(x0), _mm256_sign_epi8(w0, x0));
            a1 = tenet_s8_v8_madd(a1, _mm256_abs_epi8(x1), _mm256_sign_epi8(w1, x1));
        } else {
            acc = tenet_s8_v8_madd(acc, x0, w0);
            a1 = tenet_s8_v8_madd(a1, x1, w1);
        }
    }
    if (g < row) { /* row % 8 == 4 */
        const __m256i x0 = tenet_s8_v8_bcast4(x + g);
        w0 = nb == 8u ? _mm256_loadu_si256((const __m256i *)(const void *)p)
                      : _mm256_maskload_epi32((const int *)(const void *)p, m);
        acc = negative ? tenet_s8_v8_madd(acc, _mm256_abs_epi8(x0), _mm256_sign_epi8(w0, x0))
                       : tenet_s8_v8_madd(acc, x0, w0);
    }
    return _mm256_add_epi32(acc, a1);
}

/* Sums of the (up to) 64 outputs from `start`: acc[v] lane r = b[o] + sum_i x[i] W[o][i], o =
 * start + 8 v + r (lanes past n_out: 0). Returns the number of outputs done. */
static inline size_t tenet_s8_v8_chunk_sums(const int8_t *TENET_S8_RESTRICT x, size_t row,
                                            const int8_t *TENET_S8_RESTRICT w, const int32_t *TENET_S8_RESTRICT b,
                                            size_t n_out, size_t start, int negative, __m256i *TENET_S8_RESTRICT acc)
{
    const size_t gstep = 4u * n_out, n = n_out - start < 64u ? n_out - start : 64u;
    size_t v;
    for (v = 0; 8u * v < n; ++v) {
        const size_t nb = n - 8u * v < 8u ? n - 8u * v : 8u;
        acc[v] = _mm256_maskload_epi32((const int *)(const void *)(b + start + 8u * v), tenet_s8_v8_lanes(nb));
    }
    if (n == 64u) {
        tenet_s8_v8_dots64(x, row, w + 4u * start, gstep, negative, acc);
    } else {
        for (v = 0; 8u * v < n; ++v) {
            const size_t nb = n - 8u * v < 8u ? n - 8u * v : 8u;
            acc[v] = tenet_s8_v8_dots8(x, row, w + 4u * (start + 8u * v), gstep, nb, negative, acc[v]);
        }
    }
    return n;
}

/* The requantisation rule on 8 lanes (tenet_s8_requant16's arithmetic): p = max(acc, 0) *
 * mult by vpmuludq (exact, both below 2^31), q = p >> (shift - 1) clamped to 255, y = (q + 1)
 * >> 1, saturated to 127 by the packing. */
static inline void tenet_s8_v8_requant(__m256i acc, const int32_t *TENET_S8_RESTRICT mult,
                                       const uint8_t *TENET_S8_RESTRICT shift, size_t nb,
                                       int8_t *TENET_S8_RESTRICT y)
{
    const __m256i one = _mm256_set1_epi32(1), low = _mm256_set1_epi64x(0xffffffff), q255 = _mm256_set1_epi64x(255);
    const __m256i pos = _mm256_max_epi32(acc, _mm256_setzero_si256());
    const __m256i mu = _mm256_maskload_epi32((const int *)(const void *)mult, tenet_s8_v8_lanes(nb));
    uint64_t sh = 0x0101010101010101u; /* shift 1 in the lanes past nb */
    __m256i s1, qe, qo;
    size_t k;
    if (nb == 8u) {
        __builtin_memcpy(&sh, shift, 8);
    } else { /* into a register byte by byte (a copy loop to memory would become a memcpy call) */
        for (k = 0; k < nb; ++k) {
            sh = (sh & ~((uint64_t)0xff << (8u * k))) | ((uint64_t)shift[k] << (8u * k));
        }
    }
    s1 = _mm256_sub_epi32(_mm256_cvtepu8_epi32(_mm_cvtsi64_si128((long long)sh)), one);
    qe = _mm256_srlv_epi64(_mm256_mul_epu32(pos, mu), _mm256_and_si256(s1, low));
    qo = _mm256_srlv_epi64(_mm256_mul_epu32(_mm256_srli_epi64(pos, 32), _mm256_srli_epi64(mu, 32)),
                           _mm256_srli_epi64(s1, 32));
    qe = _mm256_blendv_epi8(qe, q255, _mm256_cmpgt_epi64(qe, q255)); /* p < 2^62: signed compare is fine */
    qo = _mm256_blendv_epi8(qo, q255, _mm256_cmpgt_epi64(qo, q255));
    tenet_s8_v8_store_bytes(_mm256_srli_epi32(_mm256_add_epi32(_mm256_or_si256(qe, _mm256_slli_epi64(qo, 32)), one), 1),
                            nb, y);
}
#endif

#if TENET_S8_NEON
/* AArch64 NEON. One 128-bit vector holds one group of four inputs for 4 consecutive outputs
 * (16 bytes of the INTERLEAVED LAYOUT); blocks of up to 16 outputs (4 vectors) share one
 * broadcast of the four inputs. Signed by signed bytes, so no offset trick:
 *   sdot (__ARM_FEATURE_DOTPROD, e.g. -march=armv8.2-a+dotprod: Cortex-A55/A76 and later,
 *       Apple M1): each 32-bit lane gains the four products of its bytes, exact in int32;
 *   otherwise smull + smlal: int8 x int8 -> int16 products of two consecutive groups summed in
 *       one int16 lane (|2 * 127 * 127| < 2^15, exact), then sadalp adds adjacent int16 pairs
 *       into int32 (lanes: output 0 inputs 0+1, output 0 inputs 2+3, output 1 ...); addp of the
 *       two halves' accumulators gives one int32 per output at the end.
 * Outputs past the last multiple of 4 take the reference loop (no read past the weights). */
#define TENET_S8_NEON_BLOCK 16

/* The four bytes x[0..3] in every 32-bit lane. */
static inline int8x16_t tenet_s8_neon_bcast4(const int8_t *TENET_S8_RESTRICT x)
{
    int32_t v;
    __builtin_memcpy(&v, x, 4);
    return vreinterpretq_s8_s32(vdupq_n_s32(v));
}

/* sums[4v + r] = b[4v + r] + sum_i x[i] W[4v + r][i] for nv (<= 4) vectors of 4 outputs whose
 * first weight word is at p, groups gstep = 4 * n_out bytes apart; sums has 16 entries (those
 * past 4 nv: unspecified). */
static inline void tenet_s8_neon_vectors(const int8_t *TENET_S8_RESTRICT x, size_t row,
                                         const int8_t *TENET_S8_RESTRICT p, size_t gstep, size_t nv,
                                         const int32_t *TENET_S8_RESTRICT b, int32_t *TENET_S8_RESTRICT sums)
{
    size_t g, v;
#if TENET_S8_NEON == 2
    int32x4_t a[4];
    for (v = 0; v < 4u; ++v) { /* all four: gcc -O3 cannot see that only nv are read */
        a[v] = vdupq_n_s32(0);
    }
    for (g = 0; g < row; g += 4u, p += gstep) {
        const int8x16_t xb = tenet_s8_neon_bcast4(x + g);
        for (v = 0; v < nv; ++v) {
            a[v] = vdotq_s32(a[v], vld1q_s8(p + 16u * v), xb);
        }
    }
    /* All four vectors stored (sums has room), the bias added to the nv real ones: a store loop
     * of nv plain copies would become a call to memcpy at -Os. */
    for (v = 0; v < 4u; ++v) {
        vst1q_s32(sums + 4u * v, v < nv ? vaddq_s32(a[v], vld1q_s32(b + 4u * v)) : a[v]);
    }
#else
    int32x4_t lo[4], hi[4];
    for (v = 0; v < 4u; ++v) { /* all four: gcc -O3 cannot see that only nv are read */
        lo[v] = vdupq_n_s32(0);
        hi[v] = lo[v];
    }
    for (g = 0; g + 8u <= row; g += 8u, p += 2u * gstep) {
        const int8x16_t x0 = tenet_s8_neon_bcast4(x + g), x1 = tenet_s8_neon_bcast4(x + g + 4u);
        for (v = 0; v < nv; ++v) {
            const int8x16_t w0 = vld1q_s8(p + 16u * v), w1 = vld1q_s8(p + gstep + 16u * v);
            lo[v] = vpadalq_s16(lo[v], vmlal_s8(vmull_s8(vget_low_s8(w0), vget_low_s8(x0)), vget_low_s8(w1), vget_low_s8(x1)));
            hi[v] = vpadalq_s16(hi[v], vmlal_high_s8(vmull_high_s8(w0, x0), w1, x1));
        }
    }
    if (g < row) { /* row % 8 == 4: one group left */
        const int8x16_t x0 = tenet_s8_neon_bcast4(x + g);
        for (v = 0; v < nv; ++v) {
            const int8x16_t w0 = vld1q_s8(p + 16u * v);
            lo[v] = vpadalq_s16(lo[v], vmull_s8(vget_low_s8(w0), vget_low_s8(x0)));
            hi[v] = vpadalq_s16(hi[v], vmull_high_s8(w0, x0));
        }
    }
    for (v = 0; v < 4u; ++v) { /* as above: all four, the bias on the nv real ones */
        const int32x4_t sv = vpaddq_s32(lo[v], hi[v]);
        vst1q_s32(sums + 4u * v, v < nv ? vaddq_s32(sv, vld1q_s32(b + 4u * v)) : sv);
    }
#endif
}

/* sums[k] = b[o + k] + sum_i x[i] W[o + k][i] for the whole vectors of 4 among the (up to)
 * TENET_S8_NEON_BLOCK outputs from o; returns how many outputs that is (the caller takes the
 * reference loop for the rest: here, clang -O3 would turn the row == 0 case of that loop into
 * a call to memcpy, which a no-libc image lacks). */
static inline size_t tenet_s8_neon_sums(const int8_t *TENET_S8_RESTRICT x, size_t row,
                                        const int8_t *TENET_S8_RESTRICT w, const int32_t *TENET_S8_RESTRICT b,
                                        size_t n_out, size_t o, int32_t *TENET_S8_RESTRICT sums)
{
    const size_t nb = n_out - o < TENET_S8_NEON_BLOCK ? n_out - o : TENET_S8_NEON_BLOCK, nv = nb / 4u;
    if (nv == 4u) { /* a constant trip count: the accumulators stay in registers */
        tenet_s8_neon_vectors(x, row, w + 4u * o, 4u * n_out, 4u, b + o, sums);
    } else if (nv) {
        tenet_s8_neon_vectors(x, row, w + 4u * o, 4u * n_out, nv, b + o, sums);
    }
    return 4u * nv;
}
#endif

#if TENET_S8_HOST
/* Outputs per block of the host loop: 16 outputs = 64 weight bytes per group of four inputs. */
#define TENET_S8_HOST_BLOCK 16

/* xp = the four inputs x[0..3], repeated nb times (one per output of the block). */
static inline void tenet_s8_host_repeat(const int8_t *TENET_S8_RESTRICT x, size_t nb, int16_t *TENET_S8_RESTRICT xp)
{
    const int16_t x0 = x[0], x1 = x[1], x2 = x[2], x3 = x[3];
    size_t k;
    for (k = 0; k < nb; ++k) {
        xp[4u * k] = x0;
        xp[4u * k + 1u] = x1;
        xp[4u * k + 2u] = x2;
        xp[4u * k + 3u] = x3;
    }
}

/* sums[k] = b[k] + sum_i x[i] W[k][i] for the nb (<= TENET_S8_HOST_BLOCK) consecutive outputs
 * whose first weight word is at p, groups gstep = 4 * n_out bytes apart (INTERLEAVED LAYOUT).
 * a[4k + j] collects the products of input 4g + j and output k: each group of four inputs is
 * one elementwise pass over 4 * nb contiguous weight bytes and xp (the four inputs repeated),
 * which gcc and clang vectorise (SSE2/AVX2/NEON). Every product fits int16 (127 * 127 < 2^15);
 * the int32 partial sums cannot overflow (see accumulation above), so the result is the
 * reference's. row >= 4.
 * a[] starts as the first group's products (zeros past 4 * nb), not as a zero-fill of 4 * nb
 * entries: nb is not a constant, and clang -O3 turns such a loop into a call to memset, which
 * a no-libc image lacks (the header calls nothing). */
static inline void tenet_s8_host_sums(const int8_t *TENET_S8_RESTRICT x, size_t row,
                                      const int8_t *TENET_S8_RESTRICT p, size_t gstep, size_t nb,
                                      const int32_t *TENET_S8_RESTRICT b, int32_t *TENET_S8_RESTRICT sums)
{
    int32_t a[4 * TENET_S8_HOST_BLOCK];
    int16_t xp[4 * TENET_S8_HOST_BLOCK];
    size_t g, k;
    for (k = 0; k < 4u * TENET_S8_HOST_BLOCK; ++k) { /* the biases in a[4k], zeros elsewhere */
        a[k] = (k & 3u) == 0 && k < 4u * nb ? b[k / 4u] : 0;
    }
    for (g = 0; g < row; g += 4u, p += gstep) {
        tenet_s8_host_repeat(x + g, nb, xp);
        for (k = 0; k < 4u * nb; ++k) {
            a[k] += (int16_t)(xp[k] * p[k]);
        }
    }
    for (k = 0; k < nb; ++k) {
        sums[k] = a[4u * k] + a[4u * k + 1u] + a[4u * k + 2u] + a[4u * k + 3u];
    }
}

/* The sums of all n_out outputs, one block at a time (the last one may be shorter). */
static inline void tenet_s8_host_all(const int8_t *TENET_S8_RESTRICT x, size_t row,
                                     const int8_t *TENET_S8_RESTRICT w, const int32_t *TENET_S8_RESTRICT b,
                                     size_t n_out, int32_t *TENET_S8_RESTRICT sums, size_t o)
{
    const size_t nb = n_out - o < TENET_S8_HOST_BLOCK ? n_out - o : TENET_S8_HOST_BLOCK;
    if (nb == TENET_S8_HOST_BLOCK) { /* a constant trip count: fully vectorised */
        tenet_s8_host_sums(x, row, w + 4u * o, 4u * n_out, TENET_S8_HOST_BLOCK, b + o, sums);
    } else {
        tenet_s8_host_sums(x, row, w + 4u * o, 4u * n_out, nb, b + o, sums);
    }
}
#endif

#if TENET_S8_DSP == 1
/* On Cortex-M the layers inline into the forward pass (see TENET_S8_DSP_INLINE): the attribute
 * goes on these declarations. */
static inline TENET_S8_DSP_INLINE void tenet_dense_relu_s8(const int8_t *TENET_S8_RESTRICT x, size_t row,
                                                           const int8_t *TENET_S8_RESTRICT w,
                                                           const int32_t *TENET_S8_RESTRICT b,
                                                           const int32_t *TENET_S8_RESTRICT mult,
                                                           const uint8_t *TENET_S8_RESTRICT shift, size_t n_out,
                                                           uint32_t *TENET_S8_RESTRICT scratch,
                                                           int8_t *TENET_S8_RESTRICT y);
static inline TENET_S8_DSP_INLINE void tenet_dense_out_s8(const int8_t *TENET_S8_RESTRICT x, size_t row,
                                                          const int8_t *TENET_S8_RESTRICT w,
                                                          const int32_t *TENET_S8_RESTRICT b,
                                                          const float *TENET_S8_RESTRICT scale, size_t n_out,
                                                          uint32_t *TENET_S8_RESTRICT scratch,
                                                          float *TENET_S8_RESTRICT act);
static inline TENET_S8_DSP_INLINE void tenet_dense_relu_s8w16(const int8_t *TENET_S8_RESTRICT x, size_t row,
                                                              const int16_t *TENET_S8_RESTRICT w,
                                                              const int32_t *TENET_S8_RESTRICT b,
                                                              const int32_t *TENET_S8_RESTRICT mult,
                                                              const uint8_t *TENET_S8_RESTRICT shift, size_t n_out,
                                                              uint32_t *TENET_S8_RESTRICT scratch,
                                                              int8_t *TENET_S8_RESTRICT y);
static inline TENET_S8_DSP_INLINE void tenet_dense_out_s8w16(const int8_t *TENET_S8_RESTRICT x, size_t row,
                                                             const int16_t *TENET_S8_RESTRICT w,
                                                             const int32_t *TENET_S8_RESTRICT b,
                                                             const float *TENET_S8_RESTRICT scale, size_t n_out,
                                                             uint32_t *TENET_S8_RESTRICT scratch,
                                                             float *TENET_S8_RESTRICT act);
#endif

/* Hidden dense layer: y[o] = requant_relu(b[o] + sum_i x[i] * W[o][i], mult[o], shift[o]).
 * x has `row` entries (row % 4 == 0, the ones past n_in are multiplied by zero weights but
 * must be initialised); w in the INTERLEAVED LAYOUT. scratch: row/2 words, used by the DSP
 * path only (an unused local array costs nothing elsewhere). */
static inline void tenet_dense_relu_s8(const int8_t *TENET_S8_RESTRICT x, size_t row,
                                       const int8_t *TENET_S8_RESTRICT w,
                                       const int32_t *TENET_S8_RESTRICT b,
                                       const int32_t *TENET_S8_RESTRICT mult,
                                       const uint8_t *TENET_S8_RESTRICT shift, size_t n_out,
                                       uint32_t *TENET_S8_RESTRICT scratch,
                                       int8_t *TENET_S8_RESTRICT y)
{
    size_t o;
#if TENET_S8_AVX512
    const int negative = tenet_s8_any_negative(x, row);
    const __m512i offset = negative ? tenet_s8_signed_offset(x, row) : _mm512_setzero_si512();
    __m512i acc[8];
    size_t n, v;
    (void)scratch;
    for (o = 0; o < n_out; o += n) {
        n = tenet_s8_chunk_sums(x, row, w, b, n_out, o, negative, offset, acc);
        for (v = 0; 16u * v < n; ++v) {
            tenet_s8_requant16(acc[v], mult + o + 16u * v, shift + o + 16u * v, n - 16u * v < 16u ? n - 16u * v : 16u,
                               y + o + 16u * v);
        }
    }
#elif TENET_S8_AVX2
    const int negative = tenet_s8_v8_any_negative(x, row);
    __m256i acc[8];
    size_t n, v;
    (void)scratch;
    for (o = 0; o < n_out; o += n) {
        n = tenet_s8_v8_chunk_sums(x, row, w, b, n_out, o, negative, acc);
        for (v = 0; 8u * v < n; ++v) {
            tenet_s8_v8_requant(acc[v], mult + o + 8u * v, shift + o + 8u * v, n - 8u * v < 8u ? n - 8u * v : 8u,
                                y + o + 8u * v);
        }
    }
#elif TENET_S8_NEON
    int32_t sums[TENET_S8_NEON_BLOCK];
    size_t k, done;
    (void)scratch;
    for (o = 0; o < n_out; o += TENET_S8_NEON_BLOCK) {
        done = tenet_s8_neon_sums(x, row, w, b, n_out, o, sums);
        for (k = 0; k < TENET_S8_NEON_BLOCK && o + k < n_out; ++k) {
            const int32_t acc = k < done ? sums[k] : tenet_dot_s8_ref(x, w + 4u * (o + k), row, 4u * n_out, b[o + k]);
            y[o + k] = tenet_requant_relu_s8(acc, mult[o + k], shift[o + k]);
        }
    }
#elif TENET_S8_HOST
    int32_t sums[TENET_S8_HOST_BLOCK];
    size_t k;
    (void)scratch;
    for (o = 0; o < n_out; o += TENET_S8_HOST_BLOCK) {
        tenet_s8_host_all(x, row, w, b, n_out, sums, o);
        for (k = 0; k < TENET_S8_HOST_BLOCK && o + k < n_out; ++k) {
            y[o + k] = tenet_requant_relu_s8(sums[k], mult[o + k], shift[o + k]);
        }
    }
#elif TENET_S8_DSP
    int32_t a[4];
    tenet_s8_pack_pairs(x, row, scratch);
    for (o = 0; o + 4u <= n_out; o += 4u) {
        a[0] = b[o];
        a[1] = b[o + 1u];
        a[2] = b[o + 2u];
        a[3] = b[o + 3u];
        tenet_s8_dsp_sums4(scratch, row, w + 4u * o, 4u * n_out, a);
        y[o] = tenet_s8_requant_dsp(a[0], mult[o], shift[o]);
        y[o + 1u] = tenet_s8_requant_dsp(a[1], mult[o + 1u], shift[o + 1u]);
        y[o + 2u] = tenet_s8_requant_dsp(a[2], mult[o + 2u], shift[o + 2u]);
        y[o + 3u] = tenet_s8_requant_dsp(a[3], mult[o + 3u], shift[o + 3u]);
    }
    if (n_out % 4u) { /* the last n_out % 4 outputs, one at a time */
        for (o = n_out - n_out % 4u; o < n_out; ++o) {
            y[o] = tenet_s8_requant_dsp(tenet_dot_s8_dsp(scratch, w + 4u * o, row, 4u * n_out, b[o]), mult[o],
                                        shift[o]);
        }
    }
#else
    (void)scratch;
    for (o = 0; o < n_out; ++o) {
        y[o] = tenet_requant_relu_s8(tenet_dot_s8_ref(x, w + 4u * o, row, 4u * n_out, b[o]), mult[o], shift[o]);
    }
#endif
}

/* Output dense layer: act[o] = clip((float)(b[o] + sum_i x[i] * W[o][i]) * scale[o], -1, 1).
 * Same layout and scratch as tenet_dense_relu_s8; the result is always finite. */
static inline void tenet_dense_out_s8(const int8_t *TENET_S8_RESTRICT x, size_t row,
                                      const int8_t *TENET_S8_RESTRICT w,
                                      const int32_t *TENET_S8_RESTRICT b,
                                      const float *TENET_S8_RESTRICT scale, size_t n_out,
                                      uint32_t *TENET_S8_RESTRICT scratch,
                                      float *TENET_S8_RESTRICT act)
{
    size_t o;
#if TENET_S8_AVX512
    const int negative = tenet_s8_any_negative(x, row);
    const __m512i offset = negative ? tenet_s8_signed_offset(x, row) : _mm512_setzero_si512();
    __m512i sums[8];
    size_t n, v;
    (void)scratch;
    for (o = 0; o < n_out; o += n) {
        n = tenet_s8_chunk_sums(x, row, w, b, n_out, o, negative, offset, sums);
        for (v = 0; 16u * v < n; ++v) {
            const __mmask16 k = tenet_s8_lanes(n - 16u * v < 16u ? n - 16u * v : 16u);
            __m512 f = _mm512_mul_ps(_mm512_cvtepi32_ps(sums[v]), _mm512_maskz_loadu_ps(k, scale + o + 16u * v));
            f = _mm512_min_ps(_mm512_max_ps(f, _mm512_set1_ps(-1.0f)), _mm512_set1_ps(1.0f)); /* never NaN */
            _mm512_mask_storeu_ps(act + o + 16u * v, k, f);
        }
    }
#elif TENET_S8_AVX2
    const int negative = tenet_s8_v8_any_negative(x, row);
    __m256i sums[8];
    size_t n, v;
    (void)scratch;
    for (o = 0; o < n_out; o += n) {
        n = tenet_s8_v8_chunk_sums(x, row, w, b, n_out, o, negative, sums);
        for (v = 0; 8u * v < n; ++v) {
            const __m256i k = tenet_s8_v8_lanes(n - 8u * v < 8u ? n - 8u * v : 8u);
            __m256 f = _mm256_mul_ps(_mm256_cvtepi32_ps(sums[v]), _mm256_maskload_ps(scale + o + 8u * v, k));
            f = _mm256_min_ps(_mm256_max_ps(f, _mm256_set1_ps(-1.0f)), _mm256_set1_ps(1.0f)); /* never NaN */
            _mm256_maskstore_ps(act + o + 8u * v, k, f);
        }
    }
#elif TENET_S8_NEON
    int32_t sums[TENET_S8_NEON_BLOCK];
    size_t k, done;
    float v;
    (void)scratch;
    for (o = 0; o < n_out; o += TENET_S8_NEON_BLOCK) {
        done = tenet_s8_neon_sums(x, row, w, b, n_out, o, sums);
        for (k = 0; k < TENET_S8_NEON_BLOCK && o + k < n_out; ++k) {
            const int32_t acc = k < done ? sums[k] : tenet_dot_s8_ref(x, w + 4u * (o + k), row, 4u * n_out, b[o + k]);
            v = (float)acc * scale[o + k];
            act[o + k] = v > 1.0f ? 1.0f : (v < -1.0f ? -1.0f : v);
        }
    }
#elif TENET_S8_HOST
    int32_t sums[TENET_S8_HOST_BLOCK];
    size_t k;
    float v;
    (void)scratch;
    for (o = 0; o < n_out; o += TENET_S8_HOST_BLOCK) {
        tenet_s8_host_all(x, row, w, b, n_out, sums, o);
        for (k = 0; k < TENET_S8_HOST_BLOCK && o + k < n_out; ++k) {
            v = (float)sums[k] * scale[o + k];
            act[o + k] = v > 1.0f ? 1.0f : (v < -1.0f ? -1.0f : v);
        }
    }
#elif TENET_S8_DSP
    int32_t a[4];
    size_t k;
    float v;
    tenet_s8_pack_pairs(x, row, scratch);
    for (o = 0; o + 4u <= n_out; o += 4u) {
        a[0] = b[o];
        a[1] = b[o + 1u];
        a[2] = b[o + 2u];
        a[3] = b[o + 3u];
        tenet_s8_dsp_sums4(scratch, row, w + 4u * o, 4u * n_out, a);
        for (k = 0; k < 4u; ++k) {
            v = (float)a[k] * scale[o + k];
            act[o + k] = v > 1.0f ? 1.0f : (v < -1.0f ? -1.0f : v);
        }
    }
    if (n_out % 4u) { /* the last n_out % 4 outputs, one at a time */
        for (o = n_out - n_out % 4u; o < n_out; ++o) {
            v = (float)tenet_dot_s8_dsp(scratch, w + 4u * o, row, 4u * n_out, b[o]) * scale[o];
            act[o] = v > 1.0f ? 1.0f : (v < -1.0f ? -1.0f : v);
        }
    }
#else
    int32_t acc;
    float v;
    (void)scratch;
    for (o = 0; o < n_out; ++o) {
        acc = tenet_dot_s8_ref(x, w + 4u * o, row, 4u * n_out, b[o]);
        v = (float)acc * scale[o];
        act[o] = v > 1.0f ? 1.0f : (v < -1.0f ? -1.0f : v);
    }
#endif
}
/* ---- W16 LAYOUT (tenet-export --mcu-layout speed): the same int8 values stored widened ----
 * The weights are int16 (each in [-127, 127]), in blocks of four consecutive outputs (the last
 * block: the n_out % 4 outputs left, nb of them); within a block, per group g of four inputs,
 * per output k of the block, four halfwords W[o][4g], W[o][4g+2], W[o][4g+1], W[o][4g+3]:
 *     block o / 4 starts at halfword 4 * (o / 4) * row, and output k = o % 4 of a block of nb
 *     outputs has its group g at 4 * (g * nb + k) from there.
 * Each output's group is then two words (W[4g] | W[4g+2] << 16), (W[4g+1] | W[4g+3] << 16)
 * that SMLAD multiplies with the packed inputs as they are (no SXTB16), and the DSP loop reads
 * the weights in one sequential stream. Twice the flash of the INTERLEAVED LAYOUT; the same
 * arithmetic (exact int32 sums), so the same bits as every other path. Without the DSP
 * extension a portable loop reads this layout. */

/* Reference dot product on the W16 LAYOUT, the specification for it: b + sum_i x[i] W[o][i]
 * for output k of the block of nb outputs whose halfwords start at q. */
static inline int32_t tenet_dot_s8w16_ref(const int8_t *TENET_S8_RESTRICT x, const int16_t *TENET_S8_RESTRICT q,
                                          size_t row, size_t nb, size_t k, int32_t b)
{
    int32_t acc = b;
    size_t g;
    for (q += 4u * k, g = 0; g < row; g += 4u, q += 4u * nb) {
        acc += (int32_t)x[g] * (int32_t)q[0];
        acc += (int32_t)x[g + 2u] * (int32_t)q[1];
        acc += (int32_t)x[g + 1u] * (int32_t)q[2];
        acc += (int32_t)x[g + 3u] * (int32_t)q[3];
    }
    return acc;
}

/* tenet_dense_relu_s8 on the W16 LAYOUT: y[o] = requant_relu(b[o] + sum_i x[i] W[o][i]). */
static inline void tenet_dense_relu_s8w16(const int8_t *TENET_S8_RESTRICT x, size_t row,
                                          const int16_t *TENET_S8_RESTRICT w,
                                          const int32_t *TENET_S8_RESTRICT b,
                                          const int32_t *TENET_S8_RESTRICT mult,
                                          const uint8_t *TENET_S8_RESTRICT shift, size_t n_out,
                                          uint32_t *TENET_S8_RESTRICT scratch,
                                          int8_t *TENET_S8_RESTRICT y)
{
    size_t o;
#if TENET_S8_DSP
    const int16_t *q = w; /* the first weight of the block */
    int32_t a[4];
    tenet_s8_pack_pairs(x, row, scratch);
    for (o = 0; o + 4u <= n_out; o += 4u, q += 4u * row) { /* a block: 4 * row halfwords */
        a[0] = b[o];
        a[1] = b[o + 1u];
        a[2] = b[o + 2u];
        a[3] = b[o + 3u];
        tenet_s8_w16_sums4(scratch, row, q, a);
        y[o] = tenet_s8_requant_dsp(a[0], mult[o], shift[o]);
        y[o + 1u] = tenet_s8_requant_dsp(a[1], mult[o + 1u], shift[o + 1u]);
        y[o + 2u] = tenet_s8_requant_dsp(a[2], mult[o + 2u], shift[o + 2u]);
        y[o + 3u] = tenet_s8_requant_dsp(a[3], mult[o + 3u], shift[o + 3u]);
    }
    if (n_out % 4u) { /* the last, shorter block */
        for (o = n_out - n_out % 4u; o < n_out; ++o) {
            y[o] = tenet_s8_requant_dsp(tenet_s8_w16_dot_dsp(scratch, row, q, n_out % 4u, o % 4u, b[o]), mult[o],
                                        shift[o]);
        }
    }
#else
    (void)scratch;
    for (o = 0; o < n_out; ++o) {
        const size_t first = o - o % 4u, nb = n_out - first < 4u ? n_out - first : 4u;
        y[o] = tenet_requant_relu_s8(tenet_dot_s8w16_ref(x, w + first * row, row, nb, o % 4u, b[o]), mult[o], shift[o]);
    }
#endif
}

/* tenet_dense_out_s8 on the W16 LAYOUT: act[o] = clip((float)(b[o] + sum_i x[i] W[o][i]) * scale[o], -1, 1). */
static inline void tenet_dense_out_s8w16(const int8_t *TENET_S8_RESTRICT x, size_t row,
                                         const int16_t *TENET_S8_RESTRICT w,
                                         const int32_t *TENET_S8_RESTRICT b,
                                         const float *TENET_S8_RESTRICT scale, size_t n_out,
                                         uint32_t *TENET_S8_RESTRICT scratch,
                                         float *TENET_S8_RESTRICT act)
{
    size_t o;
    int32_t acc;
    float v;
#if TENET_S8_DSP
    int32_t a[4];
    size_t k;
    tenet_s8_pack_pairs(x, row, scratch);
    for (o = 0; o + 4u <= n_out; o += 4u) {
        a[0] = b[o];
        a[1] = b[o + 1u];
        a[2] = b[o + 2u];
        a[3] = b[o + 3u];
        tenet_s8_w16_sums4(scratch, row, w + o * row, a);
        for (k = 0; k < 4u; ++k) {
            v = (float)a[k] * scale[o + k];
            act[o + k] = v > 1.0f ? 1.0f : (v < -1.0f ? -1.0f : v);
        }
    }
    if (n_out % 4u) { /* the last, shorter block */
        for (o = n_out - n_out % 4u; o < n_out; ++o) {
            acc = tenet_s8_w16_dot_dsp(scratch, row, w + (n_out - n_out % 4u) * row, n_out % 4u, o % 4u, b[o]);
            v = (float)acc * scale[o];
            act[o] = v > 1.0f ? 1.0f : (v < -1.0f ? -1.0f : v);
        }
    }
#else
    (void)scratch;
    for (o = 0; o < n_out; ++o) {
        const size_t first = o - o % 4u, nb = n_out - first < 4u ? n_out - first : 4u;
        acc = tenet_dot_s8w16_ref(x, w + first * row, row, nb, o % 4u, b[o]);
        v = (float)acc * scale[o];
        act[o] = v > 1.0f ? 1.0f : (v < -1.0f ? -1.0f : v);
    }
#endif
}
/* TENET-KERNELS-END */

#endif /* TENET_S8_H */
