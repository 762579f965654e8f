/*
 * kalman.c - the square-root combined update of the Kalman filter (paper 000, eqs 24-27).
 *
 * The pre-array of eq 25, M = [[Sr, C A S, C G Sq], [0, A S, G Sq]] ((ny + nxp) x (nr + nxp +
 * nq)), is triangularised by an orthogonal transformation from the right: Householder QR of its
 * transpose W = M^T (zero rows appended when W has fewer rows than columns), W = Q [R; 0], so
 * that L = R^T = [[Re, 0], [Kb, S_next]] (eq 26) with a non-negative diagonal. The filter gain is
 * kfg = Kb Re^-1 (eq 27), by back substitution on Re^T kfg^T = Kb^T. This is
 * controllers.estimation.kalman.sqrt_update / steady_state step for step, but for the order of
 * the noise inputs and the QR's profile (gpcgen_kf_profile): the rows of W that the process noise
 * fills are zero before the column of their first entry (a robot's velocity noise enters the
 * velocity states only, the disturbance's noise the disturbance states), and the reflections of
 * the earlier columns leave them out. L is unique (non-negative diagonal), so neither changes it
 * beyond rounding.
 */
#include <float.h>
#include <math.h>
#include <string.h>

#include "gpcgen_internal.h"

/* dst[0..n) = src[0], src[stride], ...: a row of a column-major array, four entries a pass */
static inline void row_copy(int n, const gpcgen_real *restrict src, size_t stride, gpcgen_real *restrict dst)
{
    const size_t s2 = 2 * stride, s3 = 3 * stride, s4 = 4 * stride;
    int i;
    for (i = 0; i + 4 <= n; i += 4) {
        dst[i] = src[0];
        dst[i + 1] = src[stride];
        dst[i + 2] = src[s2];
        dst[i + 3] = src[s3];
        src += s4;
    }
    for (; i < n; ++i) {
        dst[i] = *src;
        src += stride;
    }
}

void gpcgen_kf_update(gpcgen_kf *kf, const gpcgen_real *A, const gpcgen_real *C,
                      const gpcgen_real *S, gpcgen_real *S_next)
{
    const int nxp = kf->nxp, ny = kf->ny, nr = kf->nr, nq = kf->nq, mW = kf->mW;
    gpcgen_real *AS = kf->AS, *CAS = kf->CAS, *W = kf->W;
    int i, j, l;

    /* A S with S lower triangular: columns l, l + 1 from row l of S down (S[l, l + 1] is the zero
     * above the diagonal that every factor here has), two columns per product for its 4 x 2
     * register blocks; the rows of A that are unit rows give rows of S, copied (the product's
     * other terms are exact zeros) */
    for (l = 0; l < nxp; l += 2) {
        gpcgen_la_gemm(nxp - kf->nunit, l + 1 < nxp ? 2 : 1, nxp - l, A + (size_t)l * nxp, nxp,
                       S + l + (size_t)l * nxp, nxp, AS + (size_t)l * nxp, nxp, 0);
    }
    for (l = 0; l < nxp; ++l) {
        const size_t first = (size_t)(nxp - kf->nunit) + (size_t)l * nxp;
        memcpy(AS + first, S + first, (size_t)kf->nunit * sizeof(gpcgen_real));
    }
    if (kf->csel[0] >= 0) { /* C a selector: its products with A S are copies, exact */
        for (l = 0; l < nxp; ++l) {
            for (j = 0; j < ny; ++j) {
                CAS[j + (size_t)l * ny] = AS[kf->csel[j] + (size_t)l * nxp];
            }
        }
    } else {
        gpcgen_la_gemm(ny, nxp, nxp, C, ny, AS, nxp, CAS, ny, 0);
    }
    kf->top_scale = GG_SQRT(kf->sumsq_fixed + gpcgen_la_sumsq(ny * nxp, CAS));

    /* W = M^T: columns 0..ny-1 are the rows of [Sr, C A S, C G Sq], the others those of
     * [0, A S, G Sq]; rows beyond nr + nxp + nq are the zero padding */
    for (j = 0; j < ny + nxp; ++j) {
        gpcgen_real *w = W + (size_t)j * mW;
        if (j < ny) {
            row_copy(nr, kf->Sr + j, (size_t)ny, w);
            row_copy(nxp, CAS + j, (size_t)ny, w + nr);
            row_copy(nq, kf->CGQ + j, (size_t)ny, w + nr + nxp);
        } else {
            for (i = 0; i < nr; ++i) {
                w[i] = GG_R(0.0);
            }
            row_copy(nxp, AS + (j - ny), (size_t)nxp, w + nr);
            row_copy(nq, kf->GQ + (j - ny), (size_t)nxp, w + nr + nxp);
        }
        for (i = nr + nxp + nq; i < mW; ++i) {
            w[i] = GG_R(0.0);
        }
    }
    gpcgen_la_qr(kf->nW, W, kf->off, kf->row_end, kf->tau, kf->sign);

    /* S_next = (R[ny:, ny:])^T, lower triangular: column j is row ny + j of R from its diagonal on */
    for (j = 0; j < nxp; ++j) {
        gpcgen_real *col = S_next + (size_t)j * nxp;
        const gpcgen_real *row = W + (ny + j) + (size_t)ny * mW;
        for (i = 0; i < j; ++i) {
            col[i] = GG_R(0.0);
        }
        row_copy(nxp - j, row + (size_t)j * mW, (size_t)mW, col + j);
    }
}

/* The column of W (0 .. ny + nxp - 1) where noise input l's row starts, ny + nxp if it is zero. */
static int noise_start(const gpcgen_kf *kf, const gpcgen_real *GQ, const gpcgen_real *CGQ, int l)
{
    int i;
    for (i = 0; i < kf->ny; ++i) {
        if (CGQ[i + (size_t)l * kf->ny] != GG_R(0.0)) {
            return i;
        }
    }
    for (i = 0; i < kf->nxp; ++i) {
        if (GQ[i + (size_t)l * kf->nxp] != GG_R(0.0)) {
            return kf->ny + i;
        }
    }
    return kf->ny + kf->nxp;
}

void gpcgen_kf_profile(gpcgen_kf *kf, gpcgen_real *GQ, gpcgen_real *CGQ)
{
    const int nxp = kf->nxp, ny = kf->ny, nq = kf->nq, dense = kf->nr + nxp;
    int a, b, i, j, l = 0;

    /* insertion sort of the noise inputs by their start (stable: equal starts keep their order) */
    for (a = 1; a < nq; ++a) {
        for (b = a; b > 0 && noise_start(kf, GQ, CGQ, b - 1) > noise_start(kf, GQ, CGQ, b); --b) {
            for (i = 0; i < nxp; ++i) {
                gpcgen_real t = GQ[i + (size_t)b * nxp];
                GQ[i + (size_t)b * nxp] = GQ[i + (size_t)(b - 1) * nxp];
                GQ[i + (size_t)(b - 1) * nxp] = t;
            }
            for (i = 0; i < ny; ++i) {
                gpcgen_real t = CGQ[i + (size_t)b * ny];
                CGQ[i + (size_t)b * ny] = CGQ[i + (size_t)(b - 1) * ny];
                CGQ[i + (size_t)(b - 1) * ny] = t;
            }
        }
    }
    /* rows 0 .. nr + nxp - 1 of W ([Sr; C A S; A S]^T) may be nonzero in every column; noise row l
     * from its start on. Column j's reflection reaches the rows that may be nonzero in columns
     * 0 .. j, and at least row j + 1 (the QR's own zero padding when W is short of rows). */
    for (j = 0; j < kf->nW; ++j) {
        int end;
        while (l < nq && noise_start(kf, GQ, CGQ, l) <= j) {
            ++l;
        }
        end = dense + l;
        if (end < j + 1) {
            end = j + 1;
        }
        if (j > 0 && end < kf->row_end[j - 1]) {
            end = kf->row_end[j - 1];
        }
        kf->row_end[j] = end > kf->mW ? kf->mW : end;
    }
}

void gpcgen_kf_selector(gpcgen_kf *kf, const gpcgen_real *C)
{
    int i, j;
    for (i = 0; i < kf->ny; ++i) {
        int col = -1;
        for (j = 0; j < kf->nxp; ++j) {
            const gpcgen_real c = C[i + (size_t)j * kf->ny];
            if (c == GG_R(1.0) && col < 0) {
                col = j;
            } else if (c != GG_R(0.0)) {
                kf->csel[0] = -1;
                return;
            }
        }
        if (col < 0) {
            kf->csel[0] = -1;
            return;
        }
        kf->csel[i] = col;
    }
}

gpcgen_status gpcgen_kf_gain(const gpcgen_kf *kf, gpcgen_real *kfg)
{
    const int nxp = kf->nxp, ny = kf->ny, mW = kf->mW;
    const gpcgen_real *W = kf->W;
    const gpcgen_real threshold = GG_R(10.0) * (gpcgen_real)(ny + nxp) * GPCGEN_EPS * kf->top_scale;
    int o, q, c;

    for (o = 0; o < ny; ++o) {
        if (!(W[o + (size_t)o * mW] > threshold)) {
            return GPCGEN_ERR_SINGULAR; /* Rv + C P C^T is singular: no gain exists */
        }
    }
    /* Re^T = R[0:ny, 0:ny] (upper), Kb^T = R[0:ny, ny:]: R11 kfg^T = R12, column by column */
    for (c = 0; c < nxp; ++c) {
        const gpcgen_real *r12 = W + (size_t)(ny + c) * mW;
        for (o = ny - 1; o >= 0; --o) {
            gpcgen_real s = r12[o];
            for (q = o + 1; q < ny; ++q) {
                s -= W[o + (size_t)q * mW] * kfg[c + (size_t)q * nxp];
            }
            kfg[c + (size_t)o * nxp] = s / W[o + (size_t)o * mW];
        }
    }
    return GPCGEN_OK;
}
