/*
 * bounds_rows.c - the condensed rows of a step as the active set reads them (qp.c's
 * gpcgen_qp_rows): A x from the rows' structure, the least-distance rows R^-T a_r one at a time,
 * R^-1 x, and R_1^-1 once a step's triangular solves have cost as much as it (gpcgen_step_rows in
 * gpcgen_internal.h; docs/solvers.md section 6).
 */
#include <string.h>

#include "gpcgen_internal.h"

/* (R_1^-1)(i, k), i <= k, of the packed inverse */
#define RINV(P, i, k) ((P)[(size_t)(k) * ((size_t)(k) + 1) / 2 + (size_t)(i)])

/* The share of the inverse's cost that a step's substitutions must reach before it is made: 1 by
 * the rule of gpcgen_step_rows (gpcgen_internal.h); 0 makes it at a step's first solve, a negative
 * value never (the tests build each). */
#ifndef GPCGEN_QP_INVERSE_FACTOR
#define GPCGEN_QP_INVERSE_FACTOR 1.0
#endif

/* y = P[0:n, 0:n] x for the packed upper triangle P (the inverse, or its leading part): the
 * columns k of P times x[k] added into y in increasing k, four columns a pass over y. Each y[i]
 * receives its terms one at a time in that order, as n axpys from y = 0 would add them, so the
 * sums are those of the column-by-column product to the bit; the pass loads and stores y once
 * per four columns. */
static void inverse_times(const gpcgen_real *P, int n, const gpcgen_real *x, gpcgen_real *restrict y)
{
    int i, k;
    for (i = 0; i < n; ++i) {
        y[i] = 0.0;
    }
    for (k = 0; k + 4 <= n; k += 4) {
        const gpcgen_real *restrict p0 = &RINV(P, 0, k), *restrict p1 = &RINV(P, 0, k + 1);
        const gpcgen_real *restrict p2 = &RINV(P, 0, k + 2), *restrict p3 = &RINV(P, 0, k + 3);
        const gpcgen_real a0 = x[k], a1 = x[k + 1], a2 = x[k + 2], a3 = x[k + 3];
        for (i = 0; i + 2 <= k + 1; i += 2) { /* two rows a pass, one register at -O2 */
            y[i] = (((y[i] + a0 * p0[i]) + a1 * p1[i]) + a2 * p2[i]) + a3 * p3[i];
            y[i + 1] = (((y[i + 1] + a0 * p0[i + 1]) + a1 * p1[i + 1]) + a2 * p2[i + 1]) + a3 * p3[i + 1];
        }
        for (; i <= k; ++i) {
            y[i] = (((y[i] + a0 * p0[i]) + a1 * p1[i]) + a2 * p2[i]) + a3 * p3[i];
        }
        /* rows k + 1 .. k + 3: the columns from their own on (y is zero before them) */
        y[k + 1] = ((y[k + 1] + a1 * p1[k + 1]) + a2 * p2[k + 1]) + a3 * p3[k + 1];
        y[k + 2] = (y[k + 2] + a2 * p2[k + 2]) + a3 * p3[k + 2];
        y[k + 3] = y[k + 3] + a3 * p3[k + 3];
    }
    for (; k < n; ++k) {
        gpcgen_la_axpy(k + 1, x[k], &RINV(P, 0, k), y);
    }
}

/* R_1^-1 into sr->room by columns: column j = -R^-1[0:j, 0:j] R[0:j, j] / R[j, j]. With a zero
 * pivot none is made (and none tried again); rows_solve's back substitution reports the pivot. */
static void make_inverse(gpcgen_step_rows *sr)
{
    const int n = sr->b->n;
    gpcgen_real *P = sr->room;
    int i, j;
    for (j = 0; j < n; ++j) {
        if (sr->M[sr->off[j] + (size_t)j] == GG_R(0.0)) {
            sr->room = NULL;
            return;
        }
    }
    for (j = 0; j < n; ++j) {
        const gpcgen_real *Rj = sr->M + sr->off[j];
        const gpcgen_real d = GG_R(1.0) / Rj[j];
        gpcgen_real *t = &RINV(P, 0, j);
        inverse_times(P, j, Rj, t); /* the columns 0 .. j - 1 made so far */
        for (i = 0; i < j; ++i) {
            t[i] *= -d;
        }
        t[j] = d;
    }
    sr->inv = P;
}

/* Counts a triangular solve of order len; makes the inverse once they have cost as much. */
static void count_solve(gpcgen_step_rows *sr, int len)
{
    const gpcgen_real n = (gpcgen_real)sr->b->n;
    if (sr->inv == NULL && sr->room != NULL && GPCGEN_QP_INVERSE_FACTOR >= 0.0) {
        sr->work += GG_R(0.5) * (gpcgen_real)len * (gpcgen_real)len;
        if (sr->work >= (gpcgen_real)GPCGEN_QP_INVERSE_FACTOR * n * n * n / GG_R(6.0)) {
            make_inverse(sr);
        }
    }
}

/* Mi += w times row c of R_1^-1 (its entries c..n-1) */
static void add_inverse_row(const gpcgen_step_rows *sr, int c, gpcgen_real w, gpcgen_real *Mi)
{
    const int n = sr->b->n;
    int k;
    for (k = c; k < n; ++k) {
        Mi[k] += w * RINV(sr->inv, c, k);
    }
}

/* Entry (o, l) of the soft rows' block (i, j): z at step i + 1 against move j, H_{i-j} (absolute,
 * j < Nu - 1), else the step response up to i - j; Dz on the blocks that make u(k+i), the input
 * over the sample into step i + 1 (absolute: block min(i, Nu - 1); incremental: blocks
 * 0..min(i, Nu - 1), the constant Dz u(k-1) goes to the sides). j <= i. Those blocks read
 * exactly Hs_{i-j} or, absolute with j = i < Nu - 1, Hz_0, where soft_markov added Dz. */
static gpcgen_real soft_entry(const gpcgen_bounds *b, const gpcgen_bounds_rows *rows, int i, int j, int o, int l)
{
    const size_t at = (size_t)(i - j) * b->nz * b->nu + o + (size_t)l * b->nz;
    return b->incremental || j == b->Nu - 1 ? rows->Hs[at] : rows->Hz[at];
}

/* The soft row r (2 n <= r < mq - ns): its step i (from 0), output o and slack column sc (the
 * slack's coefficient +1 lower, -1 upper in *sgn). */
static void soft_row(const gpcgen_bounds *b, int r, int *i, int *o, int *sc, gpcgen_real *sgn)
{
    const int steps = b->N - b->N0, k = r - 2 * b->n;
    if (k < steps * b->nlo) {
        *i = k / b->nlo;
        *o = b->zlo[k % b->nlo];
        *sc = b->n + k % b->nlo;
        *sgn = 1.0;
    } else {
        const int h = k - steps * b->nlo;
        *i = h / b->nhi;
        *o = b->zhi[h % b->nhi];
        *sc = b->n + b->nlo + h % b->nhi;
        *sgn = -1.0;
    }
}

/* Ax = A x for the unknowns x (nv): the hard rows by their structure (du itself or the difference
 * of two moves, u the cumulative sum or the move), the soft rows by their blocks. */
static void rows_times(const void *ctx, const gpcgen_real *x, gpcgen_real *Ax)
{
    const gpcgen_step_rows *sr = (const gpcgen_step_rows *)ctx;
    const gpcgen_bounds *b = sr->b;
    const int nu = b->nu, Nu = b->Nu, n = b->n, m = b->mq, N0 = b->N0;
    int j, l, r;
    if (b->incremental) { /* du = the move, u = the moves' running sum */
        for (j = 0; j < Nu; ++j) {
            const gpcgen_real *xj = x + (size_t)(Nu - 1 - j) * nu;
            for (l = 0; l < nu; ++l) {
                Ax[j * nu + l] = xj[l];
                Ax[n + j * nu + l] = j > 0 ? Ax[n + (j - 1) * nu + l] + xj[l] : xj[l];
            }
        }
    } else { /* u = the move, du = its difference to the move before (the first: the move) */
        for (j = 0; j < Nu; ++j) {
            const gpcgen_real *xj = x + (size_t)(Nu - 1 - j) * nu;
            for (l = 0; l < nu; ++l) {
                Ax[j * nu + l] = j > 0 ? xj[l] - xj[l + nu] : xj[l];
                Ax[n + j * nu + l] = xj[l];
            }
        }
    }
    for (r = 2 * n; r < m - b->ns; ++r) {
        int i, o, sc, jj;
        gpcgen_real sgn, s = 0.0;
        soft_row(b, r, &i, &o, &sc, &sgn);
        i += N0;
        for (jj = 0; jj < Nu && jj <= i; ++jj) {
            for (l = 0; l < nu; ++l) {
                s += soft_entry(b, sr->rows, i, jj, o, l) * x[(Nu - 1 - jj) * nu + l];
            }
        }
        Ax[r] = s + sgn * x[sc];
    }
    for (r = m - b->ns; r < m; ++r) {
        Ax[r] = x[n + r - (m - b->ns)];
    }
}

/* Mi = R^-T a_r: the row a_r, then R_1^T y = a_r[:n] from its first nonzero f, by forward
 * substitution (the columns of R_1 are the rows of R_1^T) or, with the inverse, as the sum of the
 * rows of R_1^-1 that a_r's nonzero entries weigh (a rate row: one row; an amplitude row: a sum of
 * rows), the slacks' entries over rho. */
static void rows_ldrow(void *ctx, int r, gpcgen_real *Mi)
{
    gpcgen_step_rows *sr = (gpcgen_step_rows *)ctx;
    const gpcgen_bounds *b = sr->b;
    const int nu = b->nu, Nu = b->Nu, n = b->n, m = b->mq, nv = b->nv;
    int k, f = n;
    memset(Mi, 0, (size_t)nv * sizeof(gpcgen_real));
    if (r < n) { /* du(k+j)[l]: du itself, or u(k+j) - u(k+j-1) */
        const int j = r / nu, col = (Nu - 1 - j) * nu + r % nu;
        Mi[col] = 1.0;
        if (!b->incremental && j > 0) {
            Mi[col + nu] = -1.0;
        }
        f = col;
    } else if (r < 2 * n) { /* u(k+j)[l]: u(k-1) + du(k) + ... + du(k+j), or the move itself */
        const int j = (r - n) / nu, col = (Nu - 1 - j) * nu + (r - n) % nu;
        int i;
        for (i = 0; i <= (b->incremental ? j : 0); ++i) {
            Mi[col + i * nu] = 1.0;
        }
        f = col;
    } else if (r < m - b->ns) {
        int i, o, sc, jj, l;
        gpcgen_real sgn;
        soft_row(b, r, &i, &o, &sc, &sgn);
        i += b->N0;
        for (jj = 0; jj < Nu && jj <= i; ++jj) {
            for (l = 0; l < nu; ++l) {
                Mi[(Nu - 1 - jj) * nu + l] = soft_entry(b, sr->rows, i, jj, o, l);
            }
        }
        Mi[sc] = sgn;
        f = (Nu - 1 - (i < Nu - 1 ? i : Nu - 1)) * nu;
    } else {
        Mi[n + r - (m - b->ns)] = 1.0;
    }
    count_solve(sr, n - f);
    if (sr->inv != NULL) { /* a_r[f:n] into the scratch after the inverse */
        gpcgen_real *a = sr->room + (size_t)n * ((size_t)n + 1) / 2;
        memcpy(a + f, Mi + f, (size_t)(n - f) * sizeof(gpcgen_real));
        memset(Mi + f, 0, (size_t)(n - f) * sizeof(gpcgen_real));
        for (k = f; k < n; ++k) {
            if (a[k] != GG_R(0.0)) {
                add_inverse_row(sr, k, a[k], Mi);
            }
        }
    } else {
        for (k = f; k < n; ++k) {
            const gpcgen_real *Rk = sr->M + sr->off[k];
            Mi[k] = (Mi[k] - gpcgen_la_dot(k - f, Rk + f, Mi + f)) / Rk[k];
        }
    }
    for (k = n; k < nv; ++k) {
        Mi[k] /= b->rho[k - n];
    }
}

/* ||M_r|| of every hard row and every slack row into norms (mq; a zero row: 1), the soft rows'
 * left as they are, from R_1^-1 in one pass over its columns k (0 without the inverse). Row c of
 * R_1^-1 (column c of the unknowns) is M of the rate row of that move in the incremental form and
 * of its amplitude row in the absolute one; the incremental amplitude row of c is the sum of the
 * rows c, c + nu, ... (its move and those before it), kept for column k in t; the absolute rate
 * row is row c less row c + nu (the first move's, whose c + nu is past the last column: row c).
 * The sums of squares go into norms by columns c (rates, then amplitudes), whose blocks of nu are
 * the moves in reverse (c = (Nu - 1 - j) nu + l): the blocks are swapped into the rows' order. */
static int rows_norms(void *ctx, gpcgen_real *norms)
{
    gpcgen_step_rows *sr = (gpcgen_step_rows *)ctx;
    const gpcgen_bounds *b = sr->b;
    const int nu = b->nu, Nu = b->Nu, n = b->n, m = b->mq;
    gpcgen_real *restrict t, *restrict r2 = norms, *restrict a2 = norms + n;
    int k, c, j, l, r;
    if (sr->inv == NULL) {
        return 0;
    }
    t = sr->room + (size_t)n * ((size_t)n + 1) / 2;
    memset(norms, 0, (size_t)(2 * n) * sizeof(gpcgen_real));
    for (k = 0; k < n; ++k) {
        const gpcgen_real *restrict P = &RINV(sr->inv, 0, k); /* rows 0..k of column k */
        if (b->incremental) {
            for (c = k; c >= 0 && c + nu > k; --c) { /* no row c + nu in column k */
                t[c] = P[c];
                r2[c] += P[c] * P[c];
                a2[c] += P[c] * P[c];
            }
            for (; c >= 0; --c) {
                t[c] = P[c] + t[c + nu];
                r2[c] += P[c] * P[c];
                a2[c] += t[c] * t[c];
            }
        } else {
            for (c = 0; c + nu <= k; ++c) {
                const gpcgen_real dif = P[c] - P[c + nu];
                r2[c] += dif * dif;
                a2[c] += P[c] * P[c];
            }
            for (; c <= k; ++c) {
                r2[c] += P[c] * P[c];
                a2[c] += P[c] * P[c];
            }
        }
    }
    for (j = 0; 2 * j < Nu - 1; ++j) { /* block j <-> block Nu - 1 - j, in both halves */
        for (l = 0; l < nu; ++l) {
            for (r = 0; r <= n; r += n) {
                const size_t x = (size_t)(r + j * nu + l), y = (size_t)(r + (Nu - 1 - j) * nu + l);
                const gpcgen_real w = norms[x];
                norms[x] = norms[y];
                norms[y] = w;
            }
        }
    }
    for (r = 0; r < 2 * n; ++r) {
        norms[r] = norms[r] > GG_R(0.0) ? GG_SQRT(norms[r]) : GG_R(1.0);
    }
    for (r = m - b->ns; r < m; ++r) {
        const gpcgen_real w = GG_R(1.0) / b->rho[r - (m - b->ns)];
        norms[r] = w > GG_R(0.0) ? w : GG_R(1.0);
    }
    return 1;
}

/* x = R^-1 x: back substitution by columns of R_1, the slacks over rho; 1 on a zero pivot. */
static int rows_solve(void *ctx, gpcgen_real *x)
{
    gpcgen_step_rows *sr = (gpcgen_step_rows *)ctx;
    const gpcgen_bounds *b = sr->b;
    const int n = b->n;
    int k;
    count_solve(sr, n);
    if (sr->inv != NULL) { /* R_1^-1 x by its columns, into the scratch after it */
        gpcgen_real *y = sr->room + (size_t)n * ((size_t)n + 1) / 2;
        inverse_times(sr->inv, n, x, y);
        memcpy(x, y, (size_t)n * sizeof(gpcgen_real));
    } else if (gpcgen_la_solve_upper(n, sr->M, sr->off, x)) {
        return 1;
    }
    for (k = n; k < b->nv; ++k) {
        x[k] /= b->rho[k - n];
    }
    return 0;
}

void gpcgen_step_rows_init(gpcgen_step_rows *sr, gpcgen_qp_rows *ops, const gpcgen_bounds *b,
                           const gpcgen_bounds_rows *rows, const gpcgen_real *M, const size_t *off,
                           gpcgen_real *room)
{
    sr->b = b;
    sr->rows = rows;
    sr->M = M;
    sr->off = off;
    sr->room = room;
    sr->inv = NULL;
    sr->work = 0.0;
    ops->ctx = sr;
    ops->times = rows_times;
    ops->ldrow = rows_ldrow;
    ops->solve = rows_solve;
    ops->norms = rows_norms;
    ops->xu = NULL;
    ops->Axu = NULL;
}
