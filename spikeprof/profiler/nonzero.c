#include <stdint.h>
#include <stdlib.h>

/* 1 if the magnitude bits a are not an integer: 0 < |x| < 1 (biased exponent below 127), or set bits
   below the binary point (exponent 127..149: the low 150 - e mantissa bits). */
static inline uint32_t fraction_bits(uint32_t a)
{
    uint32_t e = a >> 23;
    uint32_t small = (a != 0u) & (e < 127u);
    uint32_t sh = (e >= 127u && e < 150u) ? 150u - e : 0u;
    return small | ((a & ((1u << sh) - 1u)) != 0u);
}

/* One contiguous run of n magnitudes: its non-zeros; the largest magnitude, and the smallest
   non-zero one less 1 (a zero wraps to the largest value, so a plain min skips it); whether one
   is not an integer (frac_io). */
static uint32_t run_stats(const uint32_t *u, long n, uint32_t *mx_io, uint32_t *mn1_io,
                          uint32_t *frac_io)
{
    uint32_t mx = *mx_io, mn1 = *mn1_io, c = 0, frac = *frac_io;
    for (long k = 0; k < n; k++) {
        uint32_t a = u[k] & 0x7fffffffu;
        c += a != 0;
        mx = a > mx ? a : mx;
        uint32_t v = a - 1u;
        mn1 = v < mn1 ? v : mn1;
        frac |= fraction_bits(a);
    }
    *mx_io = mx; *mn1_io = mn1; *frac_io = frac;
    return c;
}

/* Non-zeros per column of a [q][r] block into cnt[r]; magnitudes as run_stats. */
static void column_stats(const uint32_t *u, long q, long r, uint32_t *cnt, uint32_t *mx_io,
                         uint32_t *mn1_io, uint32_t *frac_io)
{
    uint32_t mx = *mx_io, mn1 = *mn1_io, frac = *frac_io;
    for (long k = 0; k < q; k++) {
        const uint32_t *row = u + k * r;
        for (long j = 0; j < r; j++) {
            uint32_t a = row[j] & 0x7fffffffu;
            cnt[j] += a != 0;
            mx = a > mx ? a : mx;
            uint32_t v = a - 1u;
            mn1 = v < mn1 ? v : mn1;
            frac |= fraction_bits(a);
        }
    }
    *mx_io = mx; *mn1_io = mn1; *frac_io = frac;
}

/* x: float32 [p][q][r], contiguous, fewer than 2^31 elements. out[1 + i*r + j] = non-zeros of
   x[i][:][j]; out[0] = 1 if the non-zero magnitudes differ, else 0. Returns 0; 1 when the
   magnitudes differ and all are integers (a count tensor); -1 if x holds an infinity or a NaN (out
   is then meaningless), -2 if out of memory. */
int count_nonzero(const float *x, long p, long q, long r, double *out)
{
    const uint32_t *u = (const uint32_t *)x;
    uint32_t mx = 0, mn1 = 0xffffffffu, frac = 0;
    uint32_t *cnt = NULL;
    if (r > 1 && !(cnt = malloc(r * sizeof(uint32_t)))) return -2;
    for (long i = 0; i < p; i++) {
        if (r == 1) {
            out[1 + i] = (double)run_stats(u + i * q, q, &mx, &mn1, &frac);
        } else {
            for (long j = 0; j < r; j++) cnt[j] = 0;
            column_stats(u + i * q * r, q, r, cnt, &mx, &mn1, &frac);
            for (long j = 0; j < r; j++) out[1 + i * r + j] = (double)cnt[j];
        }
    }
    free(cnt);
    if (mx >= 0x7f800000u) return -1;
    out[0] = (mx != 0 && mn1 + 1u != mx) ? 1.0 : 0.0;
    return (out[0] != 0.0 && !frac) ? 1 : 0;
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
