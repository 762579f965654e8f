/*
 * gpc.c - state-space GPC, absolute and incremental, solved by Householder QR (paper 000,
 * eqs 3-16; docs/conventions.md section 7; controllers/gpc/controller.py is the numpy twin).
 *
 * Prediction (eqs 7-8) over k+1..k+N: y_hat = f + G u with the free response f simulated from
 * the estimate (including the affine term e of the model) and G built from the Markov parameters
 * C A^i B. Incremental (eqs 4-6): the augmented model X_g = [X; u(k-1)] has the Markov parameters
 * C_g A_g^i B_g = sum_{t<=i} C A^t B (the step response of the original model), so everything is
 * computed in the original coordinates. Absolute: the input after the control horizon is held,
 * so the last column block is the step response.
 *
 * The stacked over-determined system [Qy G; Qu] u = [Qy (w - f); 0] (eq 12), criterion rows
 * k+N0+1..k+N only, is triangularised by Householder QR with a positive diagonal (eqs 13-14) and
 * R_1 u = c_1 solved by back substitution (eq 15); ||c_z||^2 is the optimal cost. G^T G is never
 * formed.
 *
 * Order of the unknowns and equations. The least-squares solution does not depend on the order of
 * the rows, nor (being unique) on the order of the unknowns, so both are chosen to keep the
 * factorisation cheap: the column blocks are taken last move first (u(k+Nu-1), ..., u(k)), and the
 * rows are ordered so that each column block brings in only the output rows it is the first to
 * reach (steps k+N, k+N-1, ... down to k+1+j for block j) followed by its own Qu rows. Then the
 * nonzeros of every column end at a row that does not decrease from column to column (a
 * "profile" or skyline), Householder reflectors never fill in beyond it, and only the profile is
 * stored and worked on: for N = 20, Nu = 19 about 40 % of the dense stack's work and memory.
 */
#include <math.h>
#include <string.h>

#include "gpcgen_internal.h"

size_t gpcgen_gpc_profile_size(int nu, int ny, int N, int Nu, int N0)
{
    size_t total = 0;
    int r = 0, hi = N - 1, p, l, lo, j;
    for (p = 0; p < Nu; ++p) {
        j = Nu - 1 - p;
        lo = j > N0 ? j : N0;
        if (lo <= hi) {
            r += (hi - lo + 1) * ny;
            hi = lo - 1;
        }
        r += nu;
        for (l = 0; l < nu; ++l) {
            total += (size_t)r;
        }
    }
    return total;
}

void gpcgen_gpc_init(gpcgen_gpc *g)
{
    const int nu = g->nu, ny = g->ny, N = g->N, Nu = g->Nu, N0 = g->N0;
    int r = 0, hi = N - 1, p, i, o, l, lo, j;
    size_t off = 0;
    g->n = Nu * nu;
    g->m = (N - N0) * ny + Nu * nu;
    for (p = 0; p < Nu; ++p) {
        j = Nu - 1 - p;
        lo = j > N0 ? j : N0;
        for (i = hi; i >= lo; --i) {
            for (o = 0; o < ny; ++o) {
                g->row_step[r] = i;
                g->row_index[r] = o;
                ++r;
            }
        }
        if (lo <= hi) {
            hi = lo - 1;
        }
        for (l = 0; l < nu; ++l) {
            g->row_step[r] = -1 - j;
            g->row_index[r] = l;
            ++r;
        }
        for (l = 0; l < nu; ++l) {
            g->row_end[p * nu + l] = r;
            g->off[p * nu + l] = off;
            off += (size_t)r;
        }
    }
}

gpcgen_status gpcgen_gpc_factor(gpcgen_gpc *g, const gpcgen_real *A, const gpcgen_real *B,
                                const gpcgen_real *C, gpcgen_real *M, gpcgen_real *tau,
                                gpcgen_real *sign)
{
    const int nx = g->nx, nu = g->nu, ny = g->ny, N = g->N, Nu = g->Nu;
    const int n = g->n;
    const size_t blk = (size_t)ny * nu;
    gpcgen_real *Tc = g->Tc, *Tn = g->Tn, *t;
    gpcgen_real scale = 0.0;
    int i, j, l, q, p, r, c;

    /* Markov parameters C A^i B (eq 8), weighted, transposed (nu x ny blocks, so that the products
     * have nx or nu rows): Qh_i^T = (C A^i B)^T Qy^T = B^T (A^T)^i C^T Qy^T, and the step response
     * Qs_i^T = sum_{t<=i} Qh_t^T. U = (A^T)^i C^T (nx x ny) is carried from step to step. */
    for (i = 0; i < nx; ++i) {
        for (q = 0; q < nx; ++q) {
            g->At[q + (size_t)i * nx] = A[i + (size_t)q * nx];
        }
        for (q = 0; q < nu; ++q) {
            g->Bt[q + (size_t)i * nu] = B[i + (size_t)q * nx];
        }
        for (q = 0; q < ny; ++q) {
            Tc[i + (size_t)q * nx] = C[q + (size_t)i * ny];
        }
    }
    for (i = 0; i < ny; ++i) {
        for (q = 0; q < ny; ++q) {
            g->QyT[q + (size_t)i * ny] = g->Qy[i + (size_t)q * ny];
        }
    }
    for (i = 0; i < N; ++i) {
        gpcgen_real *Qh = g->Qh + (size_t)i * blk, *Qs = g->Qs + (size_t)i * blk;
        gpcgen_la_gemm(nu, ny, nx, g->Bt, nu, Tc, nx, g->h, nu, 0);
        gpcgen_la_gemm(nu, ny, ny, g->h, nu, g->QyT, ny, Qh, nu, 0);
        for (q = 0; q < (int)blk; ++q) {
            Qs[q] = i > 0 ? Qs[q - (int)blk] + Qh[q] : Qh[q];
        }
        if (i + 1 < N) {
            gpcgen_la_gemm(nx, ny, nx, g->At, nx, Tc, nx, Tn, nx, 0);
            t = Tc;
            Tc = Tn;
            Tn = t;
        }
    }

    /* the stacked matrix [Qy G; Qu] in profile order, row group by row group (the ny rows of an
     * output step, the nu rows of a weight block; row_index is 0 at the start of each group) */
    for (c = 0; c < n; ++c) {
        gpcgen_real *col = M + g->off[c];
        const int re = g->row_end[c];
        const gpcgen_real *Hb;
        gpcgen_real norm;
        p = c / nu;
        l = c % nu;
        j = Nu - 1 - p; /* the column's move u(k+j) or du(k+j), input l */
        Hb = (g->incremental || j == Nu - 1) ? g->Qs : g->Qh;
        for (r = 0; r < re;) {
            const int st = g->row_step[r];
            if (st >= 0) {
                if (j <= st) {
                    const gpcgen_real *h = Hb + (size_t)(st - j) * blk + l; /* row l of the block */
                    for (q = 0; q < ny; ++q) {
                        col[r + q] = h[(size_t)q * nu];
                    }
                } else {
                    for (q = 0; q < ny; ++q) {
                        col[r + q] = 0.0;
                    }
                }
                r += ny;
            } else {
                const gpcgen_real *w = g->Qu + (size_t)l * nu; /* column l of Qu */
                const int own = -1 - st == j;
                for (q = 0; q < nu; ++q) {
                    col[r + q] = own ? w[q] : GG_R(0.0);
                }
                r += nu;
            }
        }
        norm = gpcgen_la_nrm2(re, col);
        if (norm > scale) {
            scale = norm;
        }
    }
    if (!(scale > GG_R(0.0)) || !isfinite(scale)) {
        return GPCGEN_ERR_SINGULAR;
    }
    gpcgen_la_qr(n, M, g->off, g->row_end, tau, sign); /* eqs 13-14 */
    for (c = 0; c < n; ++c) {
        if (!(GG_FABS(M[g->off[c] + c]) > g->rank_rtol * scale)) {
            return GPCGEN_ERR_SINGULAR; /* the criterion does not determine every move */
        }
    }
    return GPCGEN_OK;
}

gpcgen_status gpcgen_gpc_solve(gpcgen_gpc *g, const gpcgen_real *A, const gpcgen_real *B,
                               const gpcgen_real *e, const gpcgen_real *C, const gpcgen_real *M,
                               const gpcgen_real *tau, const gpcgen_real *sign,
                               const gpcgen_real *X, const gpcgen_real *w)
{
    const int nx = g->nx, nu = g->nu, ny = g->ny, N = g->N, Nu = g->Nu;
    const int m = g->m, n = g->n;
    const gpcgen_real *uh = g->incremental ? X + nx : NULL; /* the u(k-1) part of X_g */
    gpcgen_real *t;
    int i, j, l, o, q, p, r;

    /* free response f_i = C x_{i+1}, x_{i+1} = A x_i (+ B u(k-1)) + e, x_0 = X (eq 8) */
    memcpy(g->x, X, (size_t)nx * sizeof(gpcgen_real));
    for (i = 0; i < N; ++i) {
        gpcgen_la_gemm(nx, 1, nx, A, nx, g->x, nx, g->xn, nx, 0);
        if (uh != NULL) {
            gpcgen_la_gemm(nx, 1, nu, B, nx, uh, nu, g->xn, nx, 1);
        }
        for (q = 0; q < nx; ++q) {
            g->xn[q] += e[q];
        }
        gpcgen_la_gemm(ny, 1, nx, C, ny, g->xn, nx, g->f + (size_t)i * ny, ny, 0);
        t = g->x;
        g->x = g->xn;
        g->xn = t;
    }

    /* right-hand side [Qy (w - f); 0] in the stack's row order, c = Q^T b */
    for (r = 0; r < m; ++r) {
        const int st = g->row_step[r];
        gpcgen_real s = 0.0;
        if (st >= 0) {
            o = g->row_index[r];
            for (q = 0; q < ny; ++q) {
                s += g->Qy[o + (size_t)q * ny]
                     * (w[(size_t)st * ny + q] - g->f[(size_t)st * ny + q]);
            }
        }
        g->rhs[r] = s;
    }
    gpcgen_la_apply_qt(n, M, g->off, g->row_end, tau, sign, g->rhs);
    if (g->c1 != NULL) { /* for the constrained solver: min ||R_1 u - c_1||^2 */
        memcpy(g->c1, g->rhs, (size_t)n * sizeof(gpcgen_real));
    }
    if (gpcgen_la_solve_upper(n, M, g->off, g->rhs)) { /* eq 15 */
        return GPCGEN_ERR_SINGULAR;
    }
    g->cost = gpcgen_la_sumsq(m - n, g->rhs + n); /* eq 14: J = c_z^T c_z */
    for (p = 0; p < Nu; ++p) {
        j = Nu - 1 - p;
        for (l = 0; l < nu; ++l) {
            g->z[j * nu + l] = g->rhs[p * nu + l];
        }
    }
    return GPCGEN_OK;
}
