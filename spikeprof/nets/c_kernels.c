/* The C source of spikeprof's kernels (compiled and loaded by ``spikeprof.nets.native``).
   
   Functions (float32 unless noted; every kernel runs a part ``[begin, end)`` of its outer range so
   that ``native.split_run`` can share the work among threads):
   
   * ``rate_encode_u8``: the Bernoulli rate code of a uint8 image, its draws taken from a torch CPU
     generator's own mt19937 state (see ``spikeprof.nets.encoding``);
   * ``lif_forward`` / ``lif_backward``: T steps of the binary or ternary LIF neuron and their
     reverse-time gradient (see ``spikeprof.nets.lif_kernels``);
   * ``ttsa_forward`` / ``ttsa_backward``: TTSA's ``BSN(Q K^T) V`` over T steps and its gradients
     (see ``spikeprof.nets.ttsa_kernel`` and ``native``'s docstring for the bit-for-bit argument).
*/
#include <math.h>
#include <stddef.h>
#include <string.h>
#if defined(__AVX512F__) || (defined(__AVX2__) && defined(__FMA__))
#include <immintrin.h>
#endif

/* TTSA: float32, D = 4 per head. One block = L queries (forward) or keys (backward) of one
   batch-head; the forward block's membrane [Nk][L] stays in L1 over the T steps. */
#define L 16
#define D 4

#ifdef __AVX512F__
typedef __m512 vec;
typedef __mmask16 mask;
#define LOAD(p) _mm512_loadu_ps(p)
#define STORE(p, x) _mm512_storeu_ps(p, x)
#define SET1(x) _mm512_set1_ps(x)
#define ZERO() _mm512_setzero_ps()
#define MUL(a, b) _mm512_mul_ps(a, b)
#define ADD(a, b) _mm512_add_ps(a, b)
#define SUB(a, b) _mm512_sub_ps(a, b)
#define DIV(a, b) _mm512_div_ps(a, b)
#define FMA(a, b, c) _mm512_fmadd_ps(a, b, c)
#define GT(a, b) _mm512_cmp_ps_mask(a, b, _CMP_GT_OQ)
#define MASK_ADD(a, m, b) _mm512_mask_add_ps(a, m, a, b)
#define MASK_SUB(a, m, b) _mm512_mask_sub_ps(a, m, a, b)
#define HSUM(a) _mm512_reduce_add_ps(a)
/* 1 / x: 14-bit estimate and one Newton step (a gradient: float rounding suffices) */
static inline vec RCP(vec x) {
    vec r = _mm512_rcp14_ps(x);
    return _mm512_mul_ps(r, _mm512_fnmadd_ps(x, r, _mm512_set1_ps(2.0f)));
}
#elif defined(__AVX2__) && defined(__FMA__)
/* AVX2 + FMA (no AVX-512): a vector of L = 16 lanes as two 256-bit halves, the same operations
   lane by lane as the other two branches (without it gcc leaves the portable structs scalar: the
   TTSA forward took 4x longer on an AVX2-only EPYC) */
typedef struct { __m256 lo, hi; } vec;
typedef vec mask; /* all-ones lanes where true */
static inline vec LOAD(const float *p) { return (vec){_mm256_loadu_ps(p), _mm256_loadu_ps(p + 8)}; }
static inline void STORE(float *p, vec a) { _mm256_storeu_ps(p, a.lo); _mm256_storeu_ps(p + 8, a.hi); }
static inline vec SET1(float x) { return (vec){_mm256_set1_ps(x), _mm256_set1_ps(x)}; }
#define ZERO() SET1(0.0f)
#define BOTH(op, a, b) ((vec){op((a).lo, (b).lo), op((a).hi, (b).hi)})
static inline vec MUL(vec a, vec b) { return BOTH(_mm256_mul_ps, a, b); }
static inline vec ADD(vec a, vec b) { return BOTH(_mm256_add_ps, a, b); }
static inline vec SUB(vec a, vec b) { return BOTH(_mm256_sub_ps, a, b); }
static inline vec DIV(vec a, vec b) { return BOTH(_mm256_div_ps, a, b); }
static inline vec FMA(vec a, vec b, vec c) {
    return (vec){_mm256_fmadd_ps(a.lo, b.lo, c.lo), _mm256_fmadd_ps(a.hi, b.hi, c.hi)};
}
static inline mask GT(vec a, vec b) {
    return (mask){_mm256_cmp_ps(a.lo, b.lo, _CMP_GT_OQ), _mm256_cmp_ps(a.hi, b.hi, _CMP_GT_OQ)};
}
/* m ? a + b : a (a blend, not a + (b & m): that would turn -0 into +0) */
static inline vec MASK_ADD(vec a, mask m, vec b) {
    vec s = ADD(a, b);
    return (vec){_mm256_blendv_ps(a.lo, s.lo, m.lo), _mm256_blendv_ps(a.hi, s.hi, m.hi)};
}
static inline vec MASK_SUB(vec a, mask m, vec b) {
    vec s = SUB(a, b);
    return (vec){_mm256_blendv_ps(a.lo, s.lo, m.lo), _mm256_blendv_ps(a.hi, s.hi, m.hi)};
}
static inline float HSUM(vec a) {
    __m256 s = _mm256_add_ps(a.lo, a.hi);
    __m128 x = _mm_add_ps(_mm256_castps256_ps128(s), _mm256_extractf128_ps(s, 1));
    x = _mm_add_ps(x, _mm_movehl_ps(x, x));
    x = _mm_add_ss(x, _mm_shuffle_ps(x, x, 1));
    return _mm_cvtss_f32(x);
}
/* 1 / x: 12-bit estimate and one Newton step (a gradient: float rounding suffices) */
static inline __m256 rcp8(__m256 x) {
    __m256 r = _mm256_rcp_ps(x);
    return _mm256_mul_ps(r, _mm256_fnmadd_ps(x, r, _mm256_set1_ps(2.0f)));
}
static inline vec RCP(vec x) { return (vec){rcp8(x.lo), rcp8(x.hi)}; }
#else /* portable: one lane at a time, the same operations */
typedef struct { float x[L]; } vec;
typedef struct { unsigned char x[L]; } mask;
#define LANES(expr) ({ vec r_; for (int l_ = 0; l_ < L; l_++) r_.x[l_] = (expr); r_; })
static inline vec LOAD(const float *p) { vec r; memcpy(r.x, p, sizeof r.x); return r; }
static inline void STORE(float *p, vec a) { memcpy(p, a.x, sizeof a.x); }
static inline vec SET1(float s) { vec r; for (int l = 0; l < L; l++) r.x[l] = s; return r; }
#define ZERO() SET1(0.0f)
#define MUL(a, b) LANES((a).x[l_] * (b).x[l_])
#define ADD(a, b) LANES((a).x[l_] + (b).x[l_])
#define SUB(a, b) LANES((a).x[l_] - (b).x[l_])
#define DIV(a, b) LANES((a).x[l_] / (b).x[l_])
#define FMA(a, b, c) LANES(fmaf((a).x[l_], (b).x[l_], (c).x[l_]))
static inline mask GT(vec a, vec b) {
    mask m;
    for (int l = 0; l < L; l++) m.x[l] = a.x[l] > b.x[l];
    return m;
}
#define MASK_ADD(a, m, b) LANES((m).x[l_] ? (a).x[l_] + (b).x[l_] : (a).x[l_])
#define MASK_SUB(a, m, b) LANES((m).x[l_] ? (a).x[l_] - (b).x[l_] : (a).x[l_])
static inline float HSUM(vec a) { float s = 0.0f; for (int l = 0; l < L; l++) s += a.x[l]; return s; }
#define RCP(a) LANES(1.0f / (a).x[l_])
#endif

/* Bernoulli rate code of a uint8 image: out[t][e] = 1.0 if draw[t][e] < x[e] * (2^32 - 1) / 255 - 2^31
   (the threshold exact in int64, then int32), else 0.0; t < T, e < n. The int32 draws are those of
   torch's Tensor.random_(-2^63, 2^63 - 1) on a CPU generator (its mt19937: state, left, next), two per
   int64 draw, low word first; mt advances the generator as torch does. */
typedef struct { unsigned int *state; int *left; unsigned long long *next; } mt;

static void mt_twist(unsigned int *s) {
    enum { N = 624, M = 397 };
#define MT_TWIST(u, v) ((((u) & 0x80000000u) | ((v) & 0x7fffffffu)) >> 1 ^ ((v) & 1u ? 0x9908b0dfu : 0u))
    for (int i = 0; i < N - M; i++) s[i] = s[i + M] ^ MT_TWIST(s[i], s[i + 1]);
    for (int i = N - M; i < N - 1; i++) s[i] = s[i + M - N] ^ MT_TWIST(s[i], s[i + 1]);
    s[N - 1] = s[M - 1] ^ MT_TWIST(s[N - 1], s[0]);
#undef MT_TWIST
}

/* the next n outputs of the generator into out */
static void mt_fill(mt g, unsigned int *out, size_t n) {
    while (n) {
        if (*g.left == 1) { /* the next output would twist first */
            mt_twist(g.state);
            *g.left = 625;
            *g.next = 0;
        }
        size_t k = (size_t)(*g.left - 1) < n ? (size_t)(*g.left - 1) : n;
        const unsigned int *s = g.state + *g.next;
        for (size_t i = 0; i < k; i++) {
            unsigned int y = s[i];
            y ^= y >> 11;
            y ^= (y << 7) & 0x9d2c5680u;
            y ^= (y << 15) & 0xefc60000u;
            out[i] = y ^ (y >> 18);
        }
        *g.next += k;
        *g.left -= (int)k;
        out += k;
        n -= k;
    }
}

/* state: a CPU generator's get_state() bytes: left (int32) at 8, next (uint64) at 16, the 624
   words (as uint64) from 24; read and written back here */
void rate_encode_u8(int T, long n, const unsigned char *x, unsigned char *state_bytes, float *out) {
    unsigned int words[624];
    unsigned long long stored[624], next;
    int left;
    memcpy(&left, state_bytes + 8, sizeof left);
    memcpy(&next, state_bytes + 16, sizeof next);
    memcpy(stored, state_bytes + 24, sizeof stored);
    for (int i = 0; i < 624; i++) words[i] = (unsigned int)stored[i];
    const mt g = {words, &left, &next};
    enum { CHUNK = 4096 }; /* outputs per batch: an even number */
    unsigned int raw[CHUNK];
    const size_t total = (size_t)T * n, draws = (total + 1) / 2 * 2;
    for (size_t done = 0; done < draws; done += CHUNK) {
        const size_t k = draws - done < CHUNK ? draws - done : CHUNK;
        mt_fill(g, raw, k);
        for (size_t p = 0; p < k; p += 2) { /* one int64 draw: hi = raw[p], lo = raw[p + 1] */
            const unsigned int hi = raw[p], lo = raw[p + 1];
            const int rare = (hi & lo) == 0xffffffffu; /* (2^64 - 1) mod (2^64 - 1) = 0 */
            raw[p] = rare ? 0u : lo;
            raw[p + 1] = rare ? 0x80000000u : hi ^ 0x80000000u;
        }
        const size_t end = done + k < total ? done + k : total;
        for (size_t e = done; e < end;) { /* pieces that do not cross a step boundary */
            const size_t at = e % n, len = n - at < end - e ? n - at : end - e;
            const int *r = (const int *)raw + (e - done);
            const unsigned char *xs = x + at;
            float *o = out + e;
            for (size_t i = 0; i < len; i++)
                o[i] = r[i] < (int)((long long)xs[i] * 16843009LL - 2147483648LL) ? 1.0f : 0.0f;
            e += len;
        }
    }
    for (int i = 0; i < 624; i++) stored[i] = words[i];
    memcpy(state_bytes + 8, &left, sizeof left);
    memcpy(state_bytes + 16, &next, sizeof next);
    memcpy(state_bytes + 24, stored, sizeof stored);
}

/* LIF neurons over T steps of n elements each (elements e0 <= e < e1), [T][n] layouts. Fresh neuron:
   mem0 = NULL (step 0's membrane is its current). The trace may be the current (in place). Binary:
   m = fmaf(m', beta, I) - th s' (PyTorch's add(alpha) then sub(alpha)), s = m > th. Ternary:
   m = (I + beta m') - reset (reset th+ after +1, th- after -1, else 0), s = (m >= th+) - (m <= th-).
   Blocks of LIF_BLOCK elements run all T steps while their state is in L1. */
#define LIF_BLOCK 2048
void lif_forward(int ternary, int T, long n, const float *cur, const float *mem0, const float *spk0,
                 float beta, float thp, float thn, float *trace, float *spk, long e0, long e1) {
    for (long b = e0; b < e1; b += LIF_BLOCK) {
        const long end = b + LIF_BLOCK < e1 ? b + LIF_BLOCK : e1;
        for (int t = 0; t < T; t++) {
            const size_t o = (size_t)t * n;
            const float *x = cur + o, *pm = t ? trace + o - n : mem0, *ps = t ? spk + o - n : spk0;
            float *m = trace + o, *s = spk + o;
            if (!pm) {
                for (long e = b; e < end; e++) {
                    const float v = x[e];
                    m[e] = v;
                    s[e] = ternary ? (v >= thp ? 1.0f : 0.0f) - (v <= thn ? 1.0f : 0.0f)
                                   : (v > thp ? 1.0f : 0.0f);
                }
            } else if (ternary) {
                for (long e = b; e < end; e++) {
                    const float reset = ps[e] > 0.0f ? thp : (ps[e] < 0.0f ? thn : 0.0f);
                    const float v = (x[e] + beta * pm[e]) - reset;
                    m[e] = v;
                    s[e] = (v >= thp ? 1.0f : 0.0f) - (v <= thn ? 1.0f : 0.0f);
                }
            } else {
                for (long e = b; e < end; e++) {
                    const float v = fmaf(pm[e], beta, x[e]) - thp * ps[e];
                    m[e] = v;
                    s[e] = v > thp ? 1.0f : 0.0f;
                }
            }
        }
    }
}

/* grad [T][n] = dL/dI of lif_forward from its trace: g[t] = dL/ds[t] S'(m[t]) + beta g[t+1] (+ the
   membrane outputs' gradients: gmem_last for the last step or gmem_trace for every step; gspk and
   both may be NULL). S' = (alpha/2) / (1 + (pi/2 alpha (m - th))^2), summed over both thresholds
   for the ternary neuron. */
void lif_backward(int ternary, int T, long n, const float *trace, const float *gspk,
                  const float *gmem_last, const float *gmem_trace, float beta, float thp, float thn,
                  float alpha, float *grad, long e0, long e1) {
    const float cf = (float)(M_PI / 2.0 * alpha), c = cf * cf, half = alpha / 2.0f;
    for (long b = e0; b < e1; b += LIF_BLOCK) {
        const long end = b + LIF_BLOCK < e1 ? b + LIF_BLOCK : e1;
        for (int t = T - 1; t >= 0; t--) {
            const size_t o = (size_t)t * n;
            const float *m = trace + o, *gs = gspk ? gspk + o : NULL;
            const float *gm = gmem_trace ? gmem_trace + o : (t == T - 1 ? gmem_last : NULL);
            const float *next = t < T - 1 ? grad + o + n : NULL;
            float *g = grad + o;
            for (long e = b; e < end; e++) {
                float v = 0.0f;
                if (gs) {
                    const float x = m[e] - thp, y = m[e] - thn;
                    float sur = half / (1.0f + c * x * x);
                    if (ternary) sur += half / (1.0f + c * y * y);
                    v = gs[e] * sur;
                }
                if (gm) v += gm[e];
                if (next) v += beta * next[e];
                g[e] = v;
            }
        }
    }
}

/* score of key j for the block's queries (q: D vectors), scaled if asked; exact for ternary Q, K */
static inline vec score(const vec *q, const float *kj, int use_scale, vec sc) {
    vec s = MUL(q[0], SET1(kj[0]));
    for (int d = 1; d < D; d++) s = FMA(q[d], SET1(kj[d]), s);
    return use_scale ? MUL(s, sc) : s;
}

/* the attention-map neuron: step t's membrane from step t-1's (first: the score itself) */
static inline vec membrane(int first, vec prev, vec s, vec beta, vec th) {
    if (first) return s;
    vec x = FMA(prev, beta, s);
    return MASK_SUB(x, GT(prev, th), th);
}

/* The TTSA kernels read and write the nets' own token layout [T][B][N][H][D] (heads side by side in
   the model dimension, D = 4 per head), so no transposed or padded copies are made: one unit of
   work is a batch-head bh = b * H + h; tokens of one head are H * D floats apart. */
typedef struct { int T, B, H, Nq, Nk; } dims;

static inline size_t at(dims g, int t, int b, int n, int N, int h) {
    return (((size_t)t * g.B + b) * N + n) * (size_t)(g.H * D) + (size_t)h * D;
}

/* component d of tokens n0 .. n0 + L - 1 of one head (zeros past N) as a vector */
static inline vec gather(const float *x, dims g, int t, int b, int n0, int N, int h, int d) {
    float lanes[L];
    for (int l = 0; l < L; l++) lanes[l] = n0 + l < N ? x[at(g, t, b, n0 + l, N, h) + d] : 0.0f;
    return LOAD(lanes);
}

static inline void scatter(float *x, dims g, int t, int b, int n0, int N, int h, int d, vec v) {
    float lanes[L];
    STORE(lanes, v);
    for (int l = 0; l < L && n0 + l < N; l++) x[at(g, t, b, n0 + l, N, h) + d] = lanes[l];
}

/* out = per step BSN(Q K^T (* scale)) V for batch-heads bh0 <= bh < bh1; work: Nk*L floats.
   q, out [T][B][Nq][H][D]; k, v [T][B][Nk][H][D]. */
void ttsa_forward(int T, int B, int H, int Nq, int Nk, const float *q, const float *k, const float *v,
                  float beta_, float th_, float scale, int use_scale, float *out, float *work,
                  int bh0, int bh1) {
    const dims g = {T, B, H, Nq, Nk};
    const vec beta = SET1(beta_), th = SET1(th_), sc = SET1(scale);
    for (int bh = bh0; bh < bh1; bh++) {
        const int b = bh / H, h = bh % H;
        for (int i = 0; i < Nq; i += L)
            for (int t = 0; t < T; t++) {
                vec qv[D], a[D];
                for (int d = 0; d < D; d++) {
                    qv[d] = gather(q, g, t, b, i, Nq, h, d);
                    a[d] = ZERO();
                }
                const float *kb = k + at(g, t, b, 0, Nk, h), *vb = v + at(g, t, b, 0, Nk, h);
                const size_t stride = (size_t)H * D;
                for (int j = 0; j < Nk; j++) {
                    float *mj = work + (size_t)j * L;
                    vec s = score(qv, kb + j * stride, use_scale, sc);
                    vec m = membrane(t == 0, t ? LOAD(mj) : ZERO(), s, beta, th);
                    STORE(mj, m);
                    mask spk = GT(m, th);
                    for (int d = 0; d < D; d++) a[d] = MASK_ADD(a[d], spk, SET1(vb[j * stride + d]));
                }
                for (int d = 0; d < D; d++) scatter(out, g, t, b, i, Nq, h, d, a[d]);
            }
    }
}

/* gradients of ttsa_forward for batch-heads bh0 <= bh < bh1 (go = dL/dout), vectorised over keys (L
   per block); gq, gk, gv in the inputs' layouts, overwritten. Surrogate (alpha/2) / (1 + (pi/2 alpha
   (m - th))^2). work: (T+1)*Nkb*Nq + Nq*D*L floats, Nkb = Nk rounded up to L. The membrane trace is
   recomputed as ttsa_forward computes it, bit for bit. */
void ttsa_backward(int T, int B, int H, int Nq, int Nk, const float *q, const float *k, const float *v,
                   const float *go, float beta_, float th_, float scale, int use_scale, float alpha,
                   float *gq, float *gk, float *gv, float *work, int bh0, int bh1) {
    const dims g = {T, B, H, Nq, Nk};
    const size_t block = (size_t)Nq * L, nb = (Nk + L - 1) / L;
    float *trace = work, *gnext = trace + T * nb * block, *gqacc = gnext + nb * block;
    const float cf = (float)(M_PI / 2.0 * alpha);
    const vec beta = SET1(beta_), th = SET1(th_), sc = SET1(scale), c = SET1(cf * cf);
    const vec half = SET1(alpha / 2.0f), one = SET1(1.0f);
    for (int bh = bh0; bh < bh1; bh++) {
        const int b = bh / H, h = bh % H;
        for (int t = 0; t < T; t++)
            for (size_t jb = 0; jb < nb; jb++) {
                vec kv[D];
                for (int d = 0; d < D; d++) kv[d] = gather(k, g, t, b, (int)(jb * L), Nk, h, d);
                float *m = trace + (t * nb + jb) * block;
                for (int i = 0; i < Nq; i++) {
                    const float *qi = q + at(g, t, b, i, Nq, h);
                    vec s = MUL(SET1(qi[0]), kv[0]);
                    for (int d = 1; d < D; d++) s = FMA(SET1(qi[d]), kv[d], s);
                    if (use_scale) s = MUL(s, sc);
                    vec prev = t ? LOAD(m - nb * block + i * L) : ZERO();
                    STORE(m + i * L, membrane(t == 0, prev, s, beta, th));
                }
            }
        for (int t = T - 1; t >= 0; t--) {
            memset(gqacc, 0, sizeof(float) * Nq * D * L);
            for (size_t jb = 0; jb < nb; jb++) {
                vec kv[D], vv[D], gkv[D], gvv[D];
                for (int d = 0; d < D; d++) {
                    kv[d] = gather(k, g, t, b, (int)(jb * L), Nk, h, d);
                    vv[d] = gather(v, g, t, b, (int)(jb * L), Nk, h, d);
                    gkv[d] = gvv[d] = ZERO();
                }
                const float *m = trace + (t * nb + jb) * block;
                float *gb = gnext + jb * block;
                for (int i = 0; i < Nq; i++) {
                    const float *goi = go + at(g, t, b, i, Nq, h), *qi = q + at(g, t, b, i, Nq, h);
                    vec mi = LOAD(m + i * L), gs = MUL(SET1(goi[0]), vv[0]);
                    for (int d = 1; d < D; d++) gs = FMA(SET1(goi[d]), vv[d], gs);
                    vec x = SUB(mi, th);
                    vec gm = MUL(gs, MUL(half, RCP(FMA(MUL(x, x), c, one))));
                    if (t < T - 1) gm = FMA(LOAD(gb + i * L), beta, gm);
                    STORE(gb + i * L, gm);
                    if (use_scale) gm = MUL(gm, sc);
                    mask spk = GT(mi, th);
                    float *acc = gqacc + (size_t)i * D * L;
                    for (int d = 0; d < D; d++) {
                        gkv[d] = FMA(gm, SET1(qi[d]), gkv[d]);
                        gvv[d] = MASK_ADD(gvv[d], spk, SET1(goi[d]));
                        STORE(acc + d * L, FMA(gm, kv[d], LOAD(acc + d * L)));
                    }
                }
                for (int d = 0; d < D; d++) {
                    scatter(gk, g, t, b, (int)(jb * L), Nk, h, d, gkv[d]);
                    scatter(gv, g, t, b, (int)(jb * L), Nk, h, d, gvv[d]);
                }
            }
            for (int i = 0; i < Nq; i++)
                for (int d = 0; d < D; d++)
                    gq[at(g, t, b, i, Nq, h) + d] = HSUM(LOAD(gqacc + ((size_t)i * D + d) * L));
        }
    }
}
