/*
 * linalg.c - dense kernels: Householder QR with a non-negative diagonal on profile storage,
 * application of Q^T, back substitution, LU with partial pivoting, matrix products.
 *
 * The reflectors are those of controllers/numerics/linalg.py (LAPACK dlarfg, then a row sign
 * correction), so that the compiled loop and the numpy reference compute the same factor; the
 * sums are accumulated in a different order (partial sums), which changes results at rounding
 * level only.
 *
 * Speed at plain -O2: the inner loops work on pairs of rows and blocks of columns with restrict
 * pointers (C99), which the compiler's straight-line (SLP) vectoriser turns into packed SSE2
 * arithmetic, and the matrix product keeps a 4 x 2 block of the result in registers.
 */
#include <float.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

#include "gpcgen_internal.h"

/* SSE2 (every x86-64 compiler has it by default) for the two kernels that take the time: the
 * matrix product and the Householder update. -DGPCGEN_NO_SIMD selects the portable scalar code,
 * which computes the same sums in the same order of partial sums up to rounding. */
#if defined(__SSE2__) && !defined(GPCGEN_NO_SIMD) && !defined(GPCGEN_SINGLE)
#include <emmintrin.h>
#define GG_SSE2 1
#else
#define GG_SSE2 0
#endif

int gpcgen_la_finite(int n, const gpcgen_real *x)
{
    /* An IEEE 754 number is an infinity or a NaN exactly when its exponent bits are all ones, that
     * is when adding one at the exponent's lowest bit carries into the sign bit. The bits are read
     * as an integer (memcpy, which compilers make a plain load), so that no floating-point option
     * (-ffast-math, -fno-signed-zeros) can change the test; an OR of the sums has no branch and no
     * compare per entry (two entries per SSE2 register). */
#ifdef GPCGEN_SINGLE
    typedef uint32_t bits_t;
    const bits_t mask = (bits_t)0x7F800000u, low = (bits_t)0x00800000u, top = (bits_t)0x80000000u;
#else
    typedef uint64_t bits_t;
    const bits_t mask = (bits_t)0x7FF0000000000000u, low = (bits_t)0x0010000000000000u,
                 top = (bits_t)0x8000000000000000u;
#endif
    bits_t acc = 0;
    int i = 0;
#if GG_SSE2
    {
        const __m128i vmask = _mm_set1_epi64x((long long)mask), vlow = _mm_set1_epi64x((long long)low);
        __m128i v = _mm_setzero_si128();
        bits_t lanes[2];
        for (; i + 2 <= n; i += 2) {
            const __m128i b = _mm_loadu_si128((const __m128i *)(const void *)(x + i));
            v = _mm_or_si128(v, _mm_add_epi64(_mm_and_si128(b, vmask), vlow));
        }
        _mm_storeu_si128((__m128i *)(void *)lanes, v);
        acc = lanes[0] | lanes[1];
    }
#endif
    for (; i < n; ++i) {
        bits_t b;
        memcpy(&b, x + i, sizeof b);
        acc |= (b & mask) + low;
    }
    return (acc & top) == 0;
}

/* Above this the plain sum of squares is safe: terms whose squares underflowed (below the
 * type's smallest normal number, DBL_MIN 2.2e-308 or FLT_MIN 1.2e-38) are then below eps of it.
 * It must exceed DBL_MIN / DBL_EPSILON (1e-292) or FLT_MIN / FLT_EPSILON (1e-31). */
#ifdef GPCGEN_SINGLE
#define NRM2_SAFE GG_R(1e-30)
#else
#define NRM2_SAFE 1e-280
#endif

gpcgen_real gpcgen_la_nrm2(int n, const gpcgen_real *x)
{
    /* The plain sum of squares is exact enough unless it overflows or its terms underflow;
     * then scale by the largest magnitude (what controllers.numerics.linalg._norm2 always does). */
    gpcgen_real s = gpcgen_la_sumsq(n, x);
    gpcgen_real scale, t;
    int i;
    if (isfinite(s) && s > NRM2_SAFE) {
        return GG_SQRT(s);
    }
    scale = 0.0;
    for (i = 0; i < n; ++i) {
        t = GG_FABS(x[i]);
        if (t > scale || t != t) {
            scale = t;
        }
    }
    if (scale == GG_R(0.0) || !isfinite(scale)) {
        return scale;
    }
    s = 0.0;
    for (i = 0; i < n; ++i) {
        t = x[i] / scale;
        s += t * t;
    }
    return scale * GG_SQRT(s);
}

/* Two columns of C = A B (or C += A B, keep = 1): c0, c1 from b0, b1, in 4 x 2 register blocks */
static void gemm_pair(int m, int k, const gpcgen_real *restrict A, int lda, const gpcgen_real *restrict b0,
                      const gpcgen_real *restrict b1, gpcgen_real *restrict c0, gpcgen_real *restrict c1,
                      gpcgen_real keep)
{
    int i, l;
#if GG_SSE2
    for (i = 0; i + 4 <= m; i += 4) {
        __m128d s0a = _mm_setzero_pd(), s0b = _mm_setzero_pd();
        __m128d s1a = _mm_setzero_pd(), s1b = _mm_setzero_pd();
        const gpcgen_real *a = A + i;
        for (l = 0; l < k; ++l, a += lda) {
            const __m128d xa = _mm_loadu_pd(a), xb = _mm_loadu_pd(a + 2);
            const __m128d y0 = _mm_set1_pd(b0[l]), y1 = _mm_set1_pd(b1[l]);
            s0a = _mm_add_pd(s0a, _mm_mul_pd(xa, y0));
            s0b = _mm_add_pd(s0b, _mm_mul_pd(xb, y0));
            s1a = _mm_add_pd(s1a, _mm_mul_pd(xa, y1));
            s1b = _mm_add_pd(s1b, _mm_mul_pd(xb, y1));
        }
        if (keep != 0.0) {
            s0a = _mm_add_pd(s0a, _mm_loadu_pd(c0 + i));
            s0b = _mm_add_pd(s0b, _mm_loadu_pd(c0 + i + 2));
            s1a = _mm_add_pd(s1a, _mm_loadu_pd(c1 + i));
            s1b = _mm_add_pd(s1b, _mm_loadu_pd(c1 + i + 2));
        }
        _mm_storeu_pd(c0 + i, s0a);
        _mm_storeu_pd(c0 + i + 2, s0b);
        _mm_storeu_pd(c1 + i, s1a);
        _mm_storeu_pd(c1 + i + 2, s1b);
    }
    for (; i + 2 <= m; i += 2) {
        __m128d s0 = _mm_setzero_pd(), s1 = _mm_setzero_pd();
        const gpcgen_real *a = A + i;
        for (l = 0; l < k; ++l, a += lda) {
            const __m128d x = _mm_loadu_pd(a);
            s0 = _mm_add_pd(s0, _mm_mul_pd(x, _mm_set1_pd(b0[l])));
            s1 = _mm_add_pd(s1, _mm_mul_pd(x, _mm_set1_pd(b1[l])));
        }
        if (keep != 0.0) {
            s0 = _mm_add_pd(s0, _mm_loadu_pd(c0 + i));
            s1 = _mm_add_pd(s1, _mm_loadu_pd(c1 + i));
        }
        _mm_storeu_pd(c0 + i, s0);
        _mm_storeu_pd(c1 + i, s1);
    }
#else
    i = 0;
#endif
    for (; i + 4 <= m; i += 4) {
        gpcgen_real s00 = 0.0, s10 = 0.0, s20 = 0.0, s30 = 0.0;
        gpcgen_real s01 = 0.0, s11 = 0.0, s21 = 0.0, s31 = 0.0;
        const gpcgen_real *a = A + i;
        for (l = 0; l < k; ++l, a += lda) {
            const gpcgen_real x0 = a[0], x1 = a[1], x2 = a[2], x3 = a[3];
            const gpcgen_real y0 = b0[l], y1 = b1[l];
            s00 += x0 * y0;
            s10 += x1 * y0;
            s20 += x2 * y0;
            s30 += x3 * y0;
            s01 += x0 * y1;
            s11 += x1 * y1;
            s21 += x2 * y1;
            s31 += x3 * y1;
        }
        /* accumulate or assign, unrolled by hand like the loop above (the two-column and the
           one-column kernels below repeat this shape on purpose: it is the inner loop) */
        if (keep != GG_R(0.0)) {
            c0[i] += s00;
            c0[i + 1] += s10;
            c0[i + 2] += s20;
            c0[i + 3] += s30;
            c1[i] += s01;
            c1[i + 1] += s11;
            c1[i + 2] += s21;
            c1[i + 3] += s31;
        } else {
            c0[i] = s00;
            c0[i + 1] = s10;
            c0[i + 2] = s20;
            c0[i + 3] = s30;
            c1[i] = s01;
            c1[i + 1] = s11;
            c1[i + 2] = s21;
            c1[i + 3] = s31;
        }
    }
    for (; i < m; ++i) {
        gpcgen_real s0 = 0.0, s1 = 0.0;
        const gpcgen_real *a = A + i;
        for (l = 0; l < k; ++l, a += lda) {
            s0 += a[0] * b0[l];
            s1 += a[0] * b1[l];
        }
        c0[i] = keep != GG_R(0.0) ? c0[i] + s0 : s0;
        c1[i] = keep != GG_R(0.0) ? c1[i] + s1 : s1;
    }
}

/* One column of C = A B (or C += A B, keep = 1): c0 from b0, in 4 x 1 register blocks */
static void gemm_one(int m, int k, const gpcgen_real *restrict A, int lda, const gpcgen_real *restrict b0,
                     gpcgen_real *restrict c0, gpcgen_real keep)
{
    int i, l;
#if GG_SSE2
    for (i = 0; i + 4 <= m; i += 4) {
        __m128d sa = _mm_setzero_pd(), sb = _mm_setzero_pd();
        const gpcgen_real *a = A + i;
        for (l = 0; l < k; ++l, a += lda) {
            const __m128d y = _mm_set1_pd(b0[l]);
            sa = _mm_add_pd(sa, _mm_mul_pd(_mm_loadu_pd(a), y));
            sb = _mm_add_pd(sb, _mm_mul_pd(_mm_loadu_pd(a + 2), y));
        }
        if (keep != 0.0) {
            sa = _mm_add_pd(sa, _mm_loadu_pd(c0 + i));
            sb = _mm_add_pd(sb, _mm_loadu_pd(c0 + i + 2));
        }
        _mm_storeu_pd(c0 + i, sa);
        _mm_storeu_pd(c0 + i + 2, sb);
    }
#else
    i = 0;
#endif
    for (; i + 4 <= m; i += 4) {
        gpcgen_real s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
        const gpcgen_real *a = A + i;
        for (l = 0; l < k; ++l, a += lda) {
            const gpcgen_real y = b0[l];
            s0 += a[0] * y;
            s1 += a[1] * y;
            s2 += a[2] * y;
            s3 += a[3] * y;
        }
        if (keep != GG_R(0.0)) {
            c0[i] += s0;
            c0[i + 1] += s1;
            c0[i + 2] += s2;
            c0[i + 3] += s3;
        } else {
            c0[i] = s0;
            c0[i + 1] = s1;
            c0[i + 2] = s2;
            c0[i + 3] = s3;
        }
    }
    for (; i < m; ++i) {
        gpcgen_real s = 0.0;
        const gpcgen_real *a = A + i;
        for (l = 0; l < k; ++l, a += lda) {
            s += a[0] * b0[l];
        }
        c0[i] = keep != GG_R(0.0) ? c0[i] + s : s;
    }
}

/* C = A B (or C += A B) in 4 x 2 register blocks: one load per multiply-add and no stores in
 * the inner loop, which is what the scalar code of -O2 needs to keep the multipliers busy */
void gpcgen_la_gemm(int m, int n, int k, const gpcgen_real *restrict A, int lda,
                    const gpcgen_real *restrict B, int ldb, gpcgen_real *restrict C, int ldc,
                    int accumulate)
{
    const gpcgen_real keep = accumulate ? 1.0 : 0.0;
    int j;
    for (j = 0; j + 2 <= n; j += 2) {
        gemm_pair(m, k, A, lda, B + (size_t)j * ldb, B + (size_t)(j + 1) * ldb, C + (size_t)j * ldc,
                  C + (size_t)(j + 1) * ldc, keep);
    }
    for (; j < n; ++j) {
        gemm_one(m, k, A, lda, B + (size_t)j * ldb, C + (size_t)j * ldc, keep);
    }
}

#if GG_SSE2
/* the lanes of a pair of partial sums: the even rows' into *even (after its first entry), the
 * odd rows' as *odd */
static inline void lanes(__m128d v, gpcgen_real *even, gpcgen_real *odd)
{
    gpcgen_real t[2];
    _mm_storeu_pd(t, v);
    *even += t[0];
    *odd = t[1];
}

/* c[0..1] -= s x[0..1], s in both lanes */
static inline void sub_scaled(gpcgen_real *c, __m128d s, __m128d x)
{
    _mm_storeu_pd(c, _mm_sub_pd(_mm_loadu_pd(c), _mm_mul_pd(s, x)));
}
#endif

/* apply H = I - tau v v^T (v[0] = 1 implicit, v[1..len] = x) to two columns c, d (rows
 * 0..len): dot products and updates by pairs of rows, v loaded once for both columns */
static void reflect2(int len, const gpcgen_real *restrict x, gpcgen_real tau,
                     gpcgen_real *restrict c, gpcgen_real *restrict d)
{
    gpcgen_real a0 = c[0], a1 = 0.0, b0 = d[0], b1 = 0.0, sa, sb;
    int i;
    c += 1;
    d += 1;
#if GG_SSE2
    {
        __m128d va = _mm_setzero_pd(), vb = _mm_setzero_pd(), ta, tb;
        for (i = 0; i + 2 <= len; i += 2) {
            const __m128d xv = _mm_loadu_pd(x + i);
            va = _mm_add_pd(va, _mm_mul_pd(xv, _mm_loadu_pd(c + i)));
            vb = _mm_add_pd(vb, _mm_mul_pd(xv, _mm_loadu_pd(d + i)));
        }
        lanes(va, &a0, &a1);
        lanes(vb, &b0, &b1);
        for (; i < len; ++i) {
            a0 += x[i] * c[i];
            b0 += x[i] * d[i];
        }
        sa = tau * (a0 + a1);
        sb = tau * (b0 + b1);
        c[-1] -= sa;
        d[-1] -= sb;
        ta = _mm_set1_pd(sa);
        tb = _mm_set1_pd(sb);
        for (i = 0; i + 2 <= len; i += 2) {
            const __m128d xv = _mm_loadu_pd(x + i);
            sub_scaled(c + i, ta, xv);
            sub_scaled(d + i, tb, xv);
        }
        for (; i < len; ++i) {
            c[i] -= sa * x[i];
            d[i] -= sb * x[i];
        }
        return;
    }
#endif
    for (i = 0; i + 2 <= len; i += 2) {
        a0 += x[i] * c[i];
        a1 += x[i + 1] * c[i + 1];
        b0 += x[i] * d[i];
        b1 += x[i + 1] * d[i + 1];
    }
    for (; i < len; ++i) {
        a0 += x[i] * c[i];
        b0 += x[i] * d[i];
    }
    sa = tau * (a0 + a1);
    sb = tau * (b0 + b1);
    c[-1] -= sa;
    d[-1] -= sb;
    for (i = 0; i + 2 <= len; i += 2) {
        c[i] -= sa * x[i];
        c[i + 1] -= sa * x[i + 1];
        d[i] -= sb * x[i];
        d[i + 1] -= sb * x[i + 1];
    }
    for (; i < len; ++i) {
        c[i] -= sa * x[i];
        d[i] -= sb * x[i];
    }
}

/* apply H to four columns c[0..3] at once (rows 0..len): each column's sums and updates are
 * those of reflect2 (the same partial sums in the same order), with v loaded once for four
 * columns and four independent chains of additions in the products; without SSE2, two
 * reflect2 passes */
static void reflect4(int len, const gpcgen_real *restrict x, gpcgen_real tau, gpcgen_real *restrict c0,
                     gpcgen_real *restrict c1, gpcgen_real *restrict c2, gpcgen_real *restrict c3)
{
#if GG_SSE2
    gpcgen_real a0 = c0[0], b0 = c1[0], e0 = c2[0], f0 = c3[0], a1, b1, e1, f1, sa, sb, se, sf;
    __m128d va = _mm_setzero_pd(), vb = _mm_setzero_pd(), ve = _mm_setzero_pd(), vf = _mm_setzero_pd();
    __m128d ta, tb, te, tf;
    int i;
    c0 += 1;
    c1 += 1;
    c2 += 1;
    c3 += 1;
    for (i = 0; i + 2 <= len; i += 2) {
        const __m128d xv = _mm_loadu_pd(x + i);
        va = _mm_add_pd(va, _mm_mul_pd(xv, _mm_loadu_pd(c0 + i)));
        vb = _mm_add_pd(vb, _mm_mul_pd(xv, _mm_loadu_pd(c1 + i)));
        ve = _mm_add_pd(ve, _mm_mul_pd(xv, _mm_loadu_pd(c2 + i)));
        vf = _mm_add_pd(vf, _mm_mul_pd(xv, _mm_loadu_pd(c3 + i)));
    }
    lanes(va, &a0, &a1);
    lanes(vb, &b0, &b1);
    lanes(ve, &e0, &e1);
    lanes(vf, &f0, &f1);
    for (; i < len; ++i) {
        a0 += x[i] * c0[i];
        b0 += x[i] * c1[i];
        e0 += x[i] * c2[i];
        f0 += x[i] * c3[i];
    }
    sa = tau * (a0 + a1);
    sb = tau * (b0 + b1);
    se = tau * (e0 + e1);
    sf = tau * (f0 + f1);
    c0[-1] -= sa;
    c1[-1] -= sb;
    c2[-1] -= se;
    c3[-1] -= sf;
    ta = _mm_set1_pd(sa);
    tb = _mm_set1_pd(sb);
    te = _mm_set1_pd(se);
    tf = _mm_set1_pd(sf);
    for (i = 0; i + 2 <= len; i += 2) {
        const __m128d xv = _mm_loadu_pd(x + i);
        sub_scaled(c0 + i, ta, xv);
        sub_scaled(c1 + i, tb, xv);
        sub_scaled(c2 + i, te, xv);
        sub_scaled(c3 + i, tf, xv);
    }
    for (; i < len; ++i) {
        c0[i] -= sa * x[i];
        c1[i] -= sb * x[i];
        c2[i] -= se * x[i];
        c3[i] -= sf * x[i];
    }
#else
    reflect2(len, x, tau, c0, c1);
    reflect2(len, x, tau, c2, c3);
#endif
}

static void reflect1(int len, const gpcgen_real *restrict x, gpcgen_real tau,
                     gpcgen_real *restrict c)
{
    const gpcgen_real s = tau * (c[0] + gpcgen_la_dot(len, x, c + 1));
    c[0] -= s;
    gpcgen_la_axpy(len, -s, x, c + 1);
}

/* sqrt(a^2 + b^2): the plain formula where its sum is safe (as in gpcgen_la_nrm2; within an ulp
 * of hypot, which is several times slower and was a tenth of the interior-point method's time),
 * hypot where it may overflow or underflow. */
static gpcgen_real hypot_safe(gpcgen_real a, gpcgen_real b)
{
    const gpcgen_real s = a * a + b * b;
    if (isfinite(s) && s > NRM2_SAFE) {
        return GG_SQRT(s);
    }
    return GG_HYPOT(a, b);
}

void gpcgen_la_qr(int n, gpcgen_real *M, const size_t *off, const int *row_end, gpcgen_real *tau,
                  gpcgen_real *sign)
{
    int k, j, i;
    for (k = 0; k < n; ++k) {
        gpcgen_real *ck = M + off[k];
        const int re = row_end[k];
        const int len = re - k - 1; /* entries below the diagonal inside the profile */
        const gpcgen_real alpha = ck[k];
        const gpcgen_real xnorm = gpcgen_la_nrm2(len, ck + k + 1);
        gpcgen_real beta;
        if (xnorm == GG_R(0.0)) {
            /* already triangular in this column: no reflection */
            tau[k] = 0.0;
            beta = alpha;
        } else {
            const gpcgen_real t = -GG_COPYSIGN(hypot_safe(alpha, xnorm), alpha);
            const gpcgen_real d = alpha - t; /* |d| = |alpha| + |t| >= xnorm > 0 */
            beta = t;
            tau[k] = (beta - alpha) / beta;
            if (GG_FABS(d) > NRM2_SAFE) { /* its reciprocal is finite: one division, not len */
                const gpcgen_real rd = GG_R(1.0) / d;
                for (i = k + 1; i + 2 <= re; i += 2) { /* essential part of v, v[k] = 1 implicit */
                    ck[i] *= rd;
                    ck[i + 1] *= rd;
                }
                if (i < re) {
                    ck[i] *= rd;
                }
            } else {
                for (i = k + 1; i < re; ++i) {
                    ck[i] /= d;
                }
            }
            for (j = k + 1; j + 4 <= n; j += 4) {
                reflect4(len, ck + k + 1, tau[k], M + off[j] + k, M + off[j + 1] + k, M + off[j + 2] + k,
                         M + off[j + 3] + k);
            }
            for (; j + 2 <= n; j += 2) {
                reflect2(len, ck + k + 1, tau[k], M + off[j] + k, M + off[j + 1] + k);
            }
            if (j < n) {
                reflect1(len, ck + k + 1, tau[k], M + off[j] + k);
            }
        }
        ck[k] = beta;
        if (beta < GG_R(0.0)) {
            /* negate row k (exact): later reflectors act on rows k+1.. only */
            sign[k] = -1.0;
            for (j = k; j < n; ++j) {
                M[off[j] + k] = -M[off[j] + k];
            }
        } else {
            sign[k] = 1.0;
        }
    }
}

void gpcgen_la_apply_qt(int n, const gpcgen_real *restrict M, const size_t *off, const int *row_end,
                        const gpcgen_real *tau, const gpcgen_real *sign, gpcgen_real *restrict b)
{
    int k;
    for (k = 0; k < n; ++k) {
        const gpcgen_real *ck = M + off[k];
        const int len = row_end[k] - k - 1;
        gpcgen_real s;
        if (tau[k] == GG_R(0.0)) {
            continue;
        }
        s = tau[k] * (b[k] + gpcgen_la_dot(len, ck + k + 1, b + k + 1));
        b[k] -= s;
        gpcgen_la_axpy(len, -s, ck + k + 1, b + k + 1);
    }
    for (k = 0; k < n; ++k) {
        b[k] *= sign[k];
    }
}

/* By columns, two a pass over b: entry j - 1 takes column j's term, then its own quotient, and
 * the entries above take both columns' terms one after the other, in the order of one axpy per
 * column, so that b is the same to the bit. */
int gpcgen_la_solve_upper(int n, const gpcgen_real *restrict M, const size_t *off,
                          gpcgen_real *restrict b)
{
    int i, j;
    for (j = n - 1; j >= 1; j -= 2) {
        const gpcgen_real *c1 = M + off[j], *c0 = M + off[j - 1];
        gpcgen_real b1, b0;
        if (c1[j] == GG_R(0.0)) {
            return 1;
        }
        b1 = b[j] / c1[j];
        b[j] = b1;
        if (c0[j - 1] == GG_R(0.0)) {
            return 1;
        }
        b0 = (b[j - 1] + -b1 * c1[j - 1]) / c0[j - 1];
        b[j - 1] = b0;
        for (i = 0; i + 2 <= j - 1; i += 2) { /* two rows a pass, one register at -O2 */
            b[i] = (b[i] + -b1 * c1[i]) + -b0 * c0[i];
            b[i + 1] = (b[i + 1] + -b1 * c1[i + 1]) + -b0 * c0[i + 1];
        }
        for (; i < j - 1; ++i) {
            b[i] = (b[i] + -b1 * c1[i]) + -b0 * c0[i];
        }
    }
    if (j == 0) {
        if (M[off[0]] == GG_R(0.0)) {
            return 1;
        }
        b[0] = b[0] / M[off[0]];
    }
    return 0;
}

int gpcgen_la_lu(int n, gpcgen_real *A, int lda, int *piv)
{
    int i, j, k;
    for (k = 0; k < n; ++k) {
        gpcgen_real *ck = A + (size_t)k * lda;
        int p = k;
        gpcgen_real big = GG_FABS(ck[k]);
        gpcgen_real pivot;
        for (i = k + 1; i < n; ++i) {
            if (GG_FABS(ck[i]) > big) {
                big = GG_FABS(ck[i]);
                p = i;
            }
        }
        piv[k] = p;
        if (big == GG_R(0.0)) {
            return 1;
        }
        if (p != k) {
            for (j = 0; j < n; ++j) {
                gpcgen_real *cj = A + (size_t)j * lda;
                gpcgen_real t = cj[k];
                cj[k] = cj[p];
                cj[p] = t;
            }
        }
        pivot = ck[k];
        for (i = k + 1; i < n; ++i) {
            ck[i] /= pivot;
        }
        for (j = k + 1; j < n; ++j) {
            gpcgen_real *cj = A + (size_t)j * lda;
            gpcgen_la_axpy(n - k - 1, -cj[k], ck + k + 1, cj + k + 1);
        }
    }
    return 0;
}

void gpcgen_la_lu_solve(int n, int nrhs, const gpcgen_real *restrict A, int lda, const int *piv,
                        gpcgen_real *restrict B, int ldb)
{
    int i, j, r;
    for (r = 0; r < nrhs; ++r) {
        gpcgen_real *b = B + (size_t)r * ldb;
        for (i = 0; i < n; ++i) {
            if (piv[i] != i) {
                gpcgen_real t = b[i];
                b[i] = b[piv[i]];
                b[piv[i]] = t;
            }
        }
        for (j = 0; j < n; ++j) { /* unit lower triangle */
            gpcgen_la_axpy(n - j - 1, -b[j], A + (size_t)j * lda + j + 1, b + j + 1);
        }
        for (j = n - 1; j >= 0; --j) { /* upper triangle */
            const gpcgen_real *cj = A + (size_t)j * lda;
            b[j] /= cj[j];
            gpcgen_la_axpy(j, -b[j], cj, b);
        }
    }
}
