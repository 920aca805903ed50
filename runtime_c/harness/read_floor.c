/* Read-bandwidth floor of a batch-1 policy call: the time to stream N bytes of weights through
 * the core once, as a policy call must, from whichever cache level holds them.
 *
 *   read_floor BYTES [windows]     e.g. read_floor 174608 (the MT50 float32 weights)
 *
 * Sums the buffer with eight independent 8-float accumulators (AVX: 256-bit loads and adds, no
 * multiply), 2000 passes per window; prints the min and median microseconds per pass and the
 * bandwidth at the min. A float32 kernel that reads every weight once per call cannot beat this
 * for the same bytes. Build: gcc -std=c99 -O2 -mavx2 read_floor.c -o read_floor
 */
#define _POSIX_C_SOURCE 199309L
#include <immintrin.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#define MAX_BYTES (4u << 20)
#define MAX_WINDOWS 1000
#define PASSES 2000

static float buffer[MAX_BYTES / 4] __attribute__((aligned(64)));

static double now_us(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e6 + (double)ts.tv_nsec * 1e-3;
}

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

int main(int argc, char **argv)
{
    static double times[MAX_WINDOWS];
    long bytes = argc > 1 ? atol(argv[1]) : 174608;
    int windows = argc > 2 ? atoi(argv[2]) : 200, w, p;
    size_t n, i;
    __m256 total = _mm256_setzero_ps();
    float out[8];
    if (bytes < 256 || bytes > (long)MAX_BYTES || windows < 1 || windows > MAX_WINDOWS) {
        fprintf(stderr, "usage: read_floor BYTES (256..%u) [windows 1..%d]\n", MAX_BYTES, MAX_WINDOWS);
        return 2;
    }
    n = (size_t)bytes / 256 * 64; /* whole groups of 64 floats */
    for (i = 0; i < n; ++i) buffer[i] = (float)(i % 7) * 1e-3f;
    for (w = 0; w < windows; ++w) {
        double t0 = now_us();
        for (p = 0; p < PASSES; ++p) {
            __m256 a0 = _mm256_setzero_ps(), a1 = a0, a2 = a0, a3 = a0, a4 = a0, a5 = a0, a6 = a0, a7 = a0;
            for (i = 0; i < n; i += 64) {
                a0 = _mm256_add_ps(a0, _mm256_load_ps(buffer + i));
                a1 = _mm256_add_ps(a1, _mm256_load_ps(buffer + i + 8));
                a2 = _mm256_add_ps(a2, _mm256_load_ps(buffer + i + 16));
                a3 = _mm256_add_ps(a3, _mm256_load_ps(buffer + i + 24));
                a4 = _mm256_add_ps(a4, _mm256_load_ps(buffer + i + 32));
                a5 = _mm256_add_ps(a5, _mm256_load_ps(buffer + i + 40));
                a6 = _mm256_add_ps(a6, _mm256_load_ps(buffer + i + 48));
                a7 = _mm256_add_ps(a7, _mm256_load_ps(buffer + i + 56));
            }
            a0 = _mm256_add_ps(_mm256_add_ps(_mm256_add_ps(a0, a1), _mm256_add_ps(a2, a3)),
                               _mm256_add_ps(_mm256_add_ps(a4, a5), _mm256_add_ps(a6, a7)));
            total = _mm256_add_ps(total, a0);
            __asm__ __volatile__("" : "+x"(total)); /* keep every pass */
        }
        times[w] = (now_us() - t0) / PASSES;
    }
    qsort(times, (size_t)windows, sizeof times[0], cmp_double);
    _mm256_storeu_ps(out, total);
    printf("{\"bytes\": %zu, \"us_per_pass_min\": %.4f, \"us_per_pass_median\": %.4f, \"gb_per_s_at_min\": %.1f, "
           "\"checksum\": %g}\n", n * 4, times[0], times[windows / 2], (double)(n * 4) / times[0] * 1e-3, (double)out[0]);
    return 0;
}
