#include <stdint.h>
#include <stdlib.h>

/* One contiguous run of n magnitudes: its non-zeros; the largest magnitude, and the smallest
   non-zero one less 1 (a zero wraps to the largest value, so a plain min skips it). */
static uint32_t run_stats(const uint32_t *u, long n, uint32_t *mx_io, uint32_t *mn1_io)
{
    uint32_t mx = *mx_io, mn1 = *mn1_io, c = 0;
    for (long k = 0; k < n; k++) {
        uint32_t a = u[k] & 0x7fffffffu;
        c += a != 0;
        mx = a > mx ? a : mx;
        uint32_t v = a - 1u;
        mn1 = v < mn1 ? v : mn1;
    }
    *mx_io = mx; *mn1_io = mn1;
    return c;
}

/* Non-zeros per column of a [q][r] block into cnt[r]; magnitudes as run_stats. */
static void column_stats(const uint32_t *u, long q, long r, uint32_t *cnt, uint32_t *mx_io,
                         uint32_t *mn1_io)
{
    uint32_t mx = *mx_io, mn1 = *mn1_io;
    for (long k = 0; k < q; k++) {
        const uint32_t *row = u + k * r;
        for (long j = 0; j < r; j++) {
            uint32_t a = row[j] & 0x7fffffffu;
            cnt[j] += a != 0;
            mx = a > mx ? a : mx;
            uint32_t v = a - 1u;
            mn1 = v < mn1 ? v : mn1;
        }
    }
    *mx_io = mx; *mn1_io = mn1;
}

/* x: float32 [p][q][r], contiguous, fewer than 2^31 elements. out[1 + i*r + j] = non-zeros of
   x[i][:][j]; out[0] = 1 if the non-zero magnitudes differ, else 0. Returns 0; -1 if x holds an
   infinity or a NaN (out is then meaningless), -2 if out of memory. */
int count_nonzero(const float *x, long p, long q, long r, double *out)
{
    const uint32_t *u = (const uint32_t *)x;
    uint32_t mx = 0, mn1 = 0xffffffffu;
    uint32_t *cnt = NULL;
    if (r > 1 && !(cnt = malloc(r * sizeof(uint32_t)))) return -2;
    for (long i = 0; i < p; i++) {
        if (r == 1) {
            out[1 + i] = (double)run_stats(u + i * q, q, &mx, &mn1);
        } else {
            for (long j = 0; j < r; j++) cnt[j] = 0;
            column_stats(u + i * q * r, q, r, cnt, &mx, &mn1);
            for (long j = 0; j < r; j++) out[1 + i * r + j] = (double)cnt[j];
        }
    }
    free(cnt);
    if (mx >= 0x7f800000u) return -1;
    out[0] = (mx != 0 && mn1 + 1u != mx) ? 1.0 : 0.0;
    return 0;
}

/* 1 if every magnitude of x (n floats, finite: count_nonzero ran first) is an integer, else 0: the
   count test of an operand that is not a spike tensor (sinabs' multi-spikes, sum-pooled spikes). Its
   own pass, run only where counts are asked for, so the spike test above keeps its vector loop. */
int all_integer(const float *x, long n)
{
    const float big = 8388608.0f;  /* 2^23: from here on every float is an integer */
    int fractional = 0;
    for (long k = 0; k < n; k++) {
        float v = __builtin_fabsf(x[k]);
        /* below 2^23, v + 2^23 rounds to an integer: subtracting 2^23 gives v back iff v is one
           (exact IEEE arithmetic, no contraction: cbuild's -ffp-contract=off) */
        fractional |= (v < big) & ((v + big) - big != v);
    }
    return !fractional;
}

/* Spikes of a neuron call, x: float32 [steps][n], contiguous, n < 2^31: per step the non-zeros
   (nz[t]) and the negative ones (neg[t]); -0.0 is a zero, an infinity counts by its sign.
   Returns 0; 1 if the non-zero magnitudes differ (not binary or ternary spikes); -1 if x holds a
   NaN (the counts are then meaningless). */
int count_signs(const float *x, long steps, long n, long *nz, long *neg)
{
    const uint32_t *u = (const uint32_t *)x;
    uint32_t nan = 0, mx = 0, mn1 = 0xffffffffu;
    for (long t = 0; t < steps; t++) {
        const uint32_t *row = u + t * n;
        uint32_t c = 0, m = 0;
        for (long k = 0; k < n; k++) {
            uint32_t a = row[k] & 0x7fffffffu, z = a != 0;
            c += z;
            m += (row[k] >> 31) & z;
            nan |= a > 0x7f800000u;
            mx = a > mx ? a : mx;
            uint32_t v = a - 1u;
            mn1 = v < mn1 ? v : mn1;
        }
        nz[t] = c;
        neg[t] = m;
    }
    if (nan) return -1;
    return (mx != 0 && mn1 + 1u != mx) ? 1 : 0;
}
