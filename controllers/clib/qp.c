/*
 * qp.c - dual active-set solver of min ||R x - c||^2 s.t. lo <= A x <= hi on the triangular
 * factor R (controllers/gpc/qp.py is the numpy twin; the iteration is the same, step for step).
 *
 * With v = R x - c and x_u = R^-1 c the problem is the least-distance programme
 * min 1/2 ||v||^2 s.t. lo - A x_u <= M v <= hi - A x_u, M = A R^-1 (DAQP's form), solved by the
 * dual method of Goldfarb and Idnani with H = I: start at v = 0 (or at the minimiser on a
 * warm-start working set made dual feasible by dropping the most negative multiplier, one at a
 * time), add the most violated side (its violation divided by ||M_i||), take partial steps that
 * drop a constraint whose multiplier would change sign, stop when nothing is violated. The
 * active normals N (nv x q) are kept as N = Q T, Q with q orthonormal columns and T upper
 * triangular with a positive diagonal: a normal enters by classical Gram-Schmidt, done twice when
 * the first pass keeps less than half of its squared norm (its part orthogonal to Q, the new
 * column, is then orthogonal to rounding for every normal above the dependence tolerance), a
 * normal leaves by Givens rotations of T's rows and Q's columns, so an
 * iteration costs O(nv q), not O(nv^2) as a full orthogonal factor would.
 * Every addition and every removal is one iteration. A violated side whose
 * normal depends on the active ones (n_p = N r, z = 0) is left out until the working set changes
 * when b_p - r^T b_W, which no step changes, is met to the tolerance of it and the sides it
 * combines (met); otherwise a dual step drops the active side that limits it, and with no r_j > 0
 * it is infeasible.
 *
 * Memory proportional to what is active: the rows are read through gpcgen_qp_rows, never stored
 * here. A least-distance row M_i = R^-T a_i is made (one triangular solve) when its side is chosen
 * or enters from the warm start, and for its norm ||M_i|| the first time in a solve that a side of
 * the row misses its bound by more than the part of the tolerance that needs no norm (the choice
 * divides by the norm, and only violated sides are compared); M v for the choice is A (R^-1 v).
 * A side within the tolerance with ||M_i|| ||v|| but beyond the part without it is measured with
 * |M_i| |v| (abs_product: its row made again, not kept).
 * The working set holds at most cap normals (Q, nv cap reals; T packed, cap (cap + 1) / 2): a
 * side that would enter a full set stops the solve with GPCGEN_QP_CAP. Nothing is allocated: the
 * work arrays are laid out by the caller (gpcgen_qp_worksize_cap).
 */
#include <math.h>
#include <string.h>

#include "gpcgen_internal.h"

/* controllers.gpc.qp.PRIMAL_RTOL and DEPENDENT_RTOL in double (45036 and 4504 eps); in single the
 * same share of float's digits (eps_single^p for eps_double^p = the double value: 114 and 41 eps,
 * 1.4e-5 and 4.9e-6), since float's rounding of a step is a few eps times the data's size and
 * the double values would ask a float for more digits than it has, or, scaled by eps alone
 * (5.4e-3 and 5.4e-4), accept violations far above that rounding (gpcgen.h, the real type). */
#ifdef GPCGEN_SINGLE
#define QP_PRIMAL_RTOL (GG_R(114.0) * GPCGEN_EPS)
#define QP_DEPENDENT_RTOL (GG_R(41.0) * GPCGEN_EPS)
#else
#define QP_PRIMAL_RTOL 1e-11
#define QP_DEPENDENT_RTOL 1e-12
#endif

/* in_set of a row whose violated side is dependent on the working set and met to the tolerance of
 * the sides it depends on (met): left out of the choice until the working set changes. */
#define QP_MET 2

/* T(i, k) of the packed triangle: column k holds rows 0..k from k (k + 1) / 2 */
#define TP(q, i, k) ((q)->T[(size_t)(k) * ((size_t)(k) + 1) / 2 + (size_t)(i)])

size_t gpcgen_qp_worksize_cap(int nv, int m, int cap, int own_T)
{
    const size_t n = (size_t)nv, r = (size_t)m, c = (size_t)cap;
    /* Q; T packed (own_T); lam, r, y, e (cap); v, d, zd, xu, yv (nv); Axu, Mv, norms, clo, chi
     * (m); ints: rows, sides (cap), in_set (m) */
    const size_t t = own_T ? c * (c + 1) / 2 : 0;
    return (n * c + t + 4 * c + 5 * n + 5 * r) * sizeof(gpcgen_real) + (2 * c + r) * sizeof(int);
}

size_t gpcgen_qp_worksize(int nv, int m)
{
    return gpcgen_qp_worksize_cap(nv, m, nv, 1);
}

void gpcgen_qp_init_cap(gpcgen_qp *q, void *work, int nv, int m, int cap, int own_T)
{
    gpcgen_real *p = (gpcgen_real *)work;
    int *ip;
    const size_t n = (size_t)nv, c = (size_t)cap;
    q->nv = nv;
    q->m = m;
    q->cap = cap;
    q->Q = p; p += n * c;
    q->T = NULL;
    if (own_T) {
        q->T = p;
        p += c * (c + 1) / 2;
    }
    q->lam = p; p += c;
    q->r = p; p += c;
    q->y = p; p += c;
    q->e = p; p += c;
    q->v = p; p += n;
    q->d = p; p += n;
    q->zd = p; p += n;
    q->xu = p; p += n;
    q->yv = p; p += n;
    q->Axu = p; p += m;
    q->Mv = p; p += m;
    q->norms = p; p += m;
    q->clo = p; p += m;
    q->chi = p; p += m;
    ip = (int *)p;
    q->rows = ip; ip += c;
    q->sides = ip; ip += c;
    q->in_set = ip;
}

void gpcgen_qp_init(gpcgen_qp *q, void *work, int nv, int m)
{
    gpcgen_qp_init_cap(q, work, nv, m, nv, 1);
}

static void givens(gpcgen_real a, gpcgen_real b, gpcgen_real *c, gpcgen_real *s, gpcgen_real *r)
{
    if (b == GG_R(0.0)) {
        *c = 1.0;
        *s = 0.0;
        *r = a;
        return;
    }
    *r = GG_HYPOT(a, b);
    *c = a / *r;
    *s = b / *r;
}

/* e = Q^T z for the first nq columns of Q (n rows), four columns a pass over z */
static void qt_times(const gpcgen_real *restrict Q, int n, int nq, const gpcgen_real *restrict z,
                     gpcgen_real *restrict e)
{
    int i, j;
    for (j = 0; j + 4 <= nq; j += 4) {
        const gpcgen_real *q0 = Q + (size_t)j * n, *q1 = q0 + n, *q2 = q1 + n, *q3 = q2 + n;
        gpcgen_real s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
        for (i = 0; i < n; ++i) {
            const gpcgen_real zi = z[i];
            s0 += q0[i] * zi;
            s1 += q1[i] * zi;
            s2 += q2[i] * zi;
            s3 += q3[i] * zi;
        }
        e[j] = s0;
        e[j + 1] = s1;
        e[j + 2] = s2;
        e[j + 3] = s3;
    }
    for (; j < nq; ++j) {
        e[j] = gpcgen_la_dot(n, Q + (size_t)j * n, z);
    }
}

/* z -= Q e for the first nq columns of Q (n rows), four columns a pass over z */
static void sub_q_times(const gpcgen_real *restrict Q, int n, int nq, const gpcgen_real *restrict e,
                        gpcgen_real *restrict z)
{
    int i, j;
    for (j = 0; j + 4 <= nq; j += 4) {
        const gpcgen_real *q0 = Q + (size_t)j * n, *q1 = q0 + n, *q2 = q1 + n, *q3 = q2 + n;
        const gpcgen_real e0 = e[j], e1 = e[j + 1], e2 = e[j + 2], e3 = e[j + 3];
        for (i = 0; i + 2 <= n; i += 2) { /* two rows a pass, which -O2 packs into one register */
            z[i] -= (e0 * q0[i] + e1 * q1[i]) + (e2 * q2[i] + e3 * q3[i]);
            z[i + 1] -= (e0 * q0[i + 1] + e1 * q1[i + 1]) + (e2 * q2[i + 1] + e3 * q3[i + 1]);
        }
        for (; i < n; ++i) {
            z[i] -= (e0 * q0[i] + e1 * q1[i]) + (e2 * q2[i] + e3 * q3[i]);
        }
    }
    for (; j < nq; ++j) {
        gpcgen_la_axpy(n, -e[j], Q + (size_t)j * n, z);
    }
}

/* d = Q^T nvec (q entries) and z = nvec - Q d, its part orthogonal to the active normals, by
 * classical Gram-Schmidt, with a second pass (which removes what the first's rounding left along
 * Q, and adds it to d) when the first kept less than half of ||nvec||^2: above that, the first
 * pass's z is orthogonal to Q to rounding (Daniel, Gragg, Kaufman and Stewart's criterion with
 * 1 / sqrt(2)). nn = ||nvec||, which the callers have. Returns ||z||. */
static gpcgen_real project(const gpcgen_qp *q, const gpcgen_real *nvec, gpcgen_real nn, gpcgen_real *d,
                           gpcgen_real *z)
{
    const int n = q->nv, nq = q->q;
    const gpcgen_real before = nn * nn;
    gpcgen_real after = before;
    int j, pass;
    memcpy(z, nvec, (size_t)n * sizeof(gpcgen_real));
    for (j = 0; j < nq; ++j) {
        d[j] = 0.0;
    }
    for (pass = 0; pass < 2 && nq > 0; ++pass) {
        if (pass == 1 && after > GG_R(0.5) * before) {
            break;
        }
        qt_times(q->Q, n, nq, z, q->e);
        sub_q_times(q->Q, n, nq, q->e, z);
        for (j = 0; j < nq; ++j) {
            d[j] += q->e[j];
        }
        if (pass == 0) { /* what the first pass kept decides the second */
            after = gpcgen_la_sumsq(n, z);
        }
    }
    return gpcgen_la_nrm2(n, z);
}

/* columns a != b of the n-row matrix F rotated by (c, s), two rows a pass */
static void rot_cols(gpcgen_real *F, int n, int a, int b, gpcgen_real c, gpcgen_real s)
{
    gpcgen_real *restrict ja = F + (size_t)a * n, *restrict jb = F + (size_t)b * n;
    int i;
    for (i = 0; i + 2 <= n; i += 2) {
        const gpcgen_real t0 = ja[i], t1 = ja[i + 1];
        ja[i] = c * t0 + s * jb[i];
        ja[i + 1] = c * t1 + s * jb[i + 1];
        jb[i] = -s * t0 + c * jb[i];
        jb[i + 1] = -s * t1 + c * jb[i + 1];
    }
    for (; i < n; ++i) {
        const gpcgen_real t = ja[i];
        ja[i] = c * t + s * jb[i];
        jb[i] = -s * t + c * jb[i];
    }
}

/* Append the normal whose projection (project) is d, z with ||z|| = zn > 0; q < cap. */
static void add(gpcgen_qp *q, const gpcgen_real *d, const gpcgen_real *z, gpcgen_real zn, int row, int side,
                gpcgen_real lam)
{
    const int n = q->nv, k0 = q->q;
    gpcgen_real *qk = q->Q + (size_t)k0 * n;
    int i;
    for (i = 0; i + 2 <= n; i += 2) {
        qk[i] = z[i] / zn;
        qk[i + 1] = z[i + 1] / zn;
    }
    for (; i < n; ++i) {
        qk[i] = z[i] / zn;
    }
    for (i = 0; i < k0; ++i) {
        TP(q, i, k0) = d[i];
    }
    TP(q, k0, k0) = zn;
    q->lam[k0] = lam;
    q->rows[k0] = row;
    q->sides[k0] = side;
    q->q = k0 + 1;
}

/* Remove active normal k: the columns after it move one to the left, and the rotation of rows j,
 * j + 1 that clears the subdiagonal of (new) column j is applied to the later columns in their
 * old places before they move (the packed columns have no room for the subdiagonal). */
static void drop(gpcgen_qp *q, int k)
{
    const int n = q->nv, nq = q->q;
    int j, i;
    for (j = k; j < nq - 1; ++j) {
        q->lam[j] = q->lam[j + 1];
        q->rows[j] = q->rows[j + 1];
        q->sides[j] = q->sides[j + 1];
    }
    q->lam[nq - 1] = 0.0;
    for (j = k; j < nq - 1; ++j) { /* new column j is old column j + 1 (rows 0..j + 1) */
        gpcgen_real c, s, r;
        givens(TP(q, j, j + 1), TP(q, j + 1, j + 1), &c, &s, &r);
        if (s != GG_R(0.0)) {
            for (i = j + 2; i < nq; ++i) { /* old columns j + 2.. = new columns j + 1.. */
                const gpcgen_real t = TP(q, j, i);
                TP(q, j, i) = c * t + s * TP(q, j + 1, i);
                TP(q, j + 1, i) = -s * t + c * TP(q, j + 1, i);
            }
            rot_cols(q->Q, n, j, j + 1, c, s);
        }
        TP(q, j, j + 1) = r;
        memmove(&TP(q, 0, j), &TP(q, 0, j + 1), (size_t)(j + 1) * sizeof(gpcgen_real));
    }
    q->q = nq - 1;
}

/* r = T^-1 d (q entries) */
static void solve_T(const gpcgen_qp *q, const gpcgen_real *d, gpcgen_real *r)
{
    const int nq = q->q;
    int i, k;
    for (i = nq - 1; i >= 0; --i) {
        gpcgen_real s = d[i];
        for (k = i + 1; k < nq; ++k) {
            s -= TP(q, i, k) * r[k];
        }
        r[i] = s / TP(q, i, i);
    }
}

/* y = T^-T b (q entries) */
static void solve_Tt(const gpcgen_qp *q, const gpcgen_real *b, gpcgen_real *y)
{
    const int nq = q->q;
    int i, k;
    for (i = 0; i < nq; ++i) {
        gpcgen_real s = b[i];
        for (k = 0; k < i; ++k) {
            s -= TP(q, k, i) * y[k];
        }
        y[i] = s / TP(q, i, i);
    }
}

/* side < 0: lower, n = M_i, b = lo_i - A_i x_u; side > 0: upper, n = -M_i, b = A_i x_u - hi_i.
 * M_i = R^-T a_i is made by the rows (one triangular solve), never stored. */
static void normal(const gpcgen_qp *q, const gpcgen_qp_rows *ops, int row, int side, gpcgen_real *out)
{
    int i;
    ops->ldrow(ops->ctx, row, out);
    if (side > 0) {
        for (i = 0; i < q->nv; ++i) {
            out[i] = -out[i];
        }
    }
}

static gpcgen_real bound(const gpcgen_qp *q, const gpcgen_real *lo, const gpcgen_real *hi, int row,
                         int side)
{
    return side < 0 ? lo[row] - q->Axu[row] : q->Axu[row] - hi[row];
}

static void clear_working(gpcgen_qp *q)
{
    q->q = 0;
}

/* ||M_i|| of a row (1 for a zero row) from its norm nn */
static void set_norm(gpcgen_qp *q, int row, gpcgen_real nn)
{
    q->norms[row] = nn > GG_R(0.0) ? nn : GG_R(1.0);
}

/* The start of a solve: x_u = R^-1 c, A x_u (the caller's when it has them), the sides'
 * thresholds (clo, chi), no norm made, no active normal. 1 on a zero pivot of R. */
static int start(gpcgen_qp *q, const gpcgen_qp_rows *ops, const gpcgen_real *c, const gpcgen_real *lo,
                 const gpcgen_real *hi)
{
    const int n = q->nv, m = q->m;
    int i;
    if (ops->xu != NULL) {
        memcpy(q->xu, ops->xu, (size_t)n * sizeof(gpcgen_real));
        memcpy(q->Axu, ops->Axu, (size_t)m * sizeof(gpcgen_real));
    } else {
        memcpy(q->xu, c, (size_t)n * sizeof(gpcgen_real));
        if (ops->solve(ops->ctx, q->xu)) {
            return 1;
        }
        ops->times(ops->ctx, q->xu, q->Axu);
    }
    for (i = 0; i < m; ++i) {
        const gpcgen_real a = q->Axu[i], fa = GG_FABS(a);
        q->norms[i] = -1.0;
        q->in_set[i] = 0;
        /* an infinite side's threshold is -inf (its bound's term is inf): never beyond it */
        q->clo[i] = (lo[i] - a) - QP_PRIMAL_RTOL * (GG_FABS(lo[i]) + fa);
        q->chi[i] = (a - hi[i]) - QP_PRIMAL_RTOL * (GG_FABS(hi[i]) + fa);
    }
    clear_working(q);
    q->batched = 0;
    q->nmet = 0;
    memset(q->v, 0, (size_t)n * sizeof(gpcgen_real));
    return 0;
}

/* The warm start: the working set's sides, skipping infinite and dependent ones and those beyond
 * the cap, then dual feasibility by dropping the most negative multiplier (x: scratch). Returns
 * the drops (each an iteration). */
static int warm_start(gpcgen_qp *q, const gpcgen_qp_rows *ops, const gpcgen_real *lo, const gpcgen_real *hi,
                      const int *working, int max_iter, gpcgen_real *x)
{
    const int n = q->nv, m = q->m;
    int it = 0, i, k, j;
    for (i = 0; i < m; ++i) {
        const int side = working[i];
        gpcgen_real nn, n2;
        if (side == 0 || !isfinite(side < 0 ? lo[i] : hi[i]) || q->q >= n || q->q >= q->cap) {
            continue;
        }
        normal(q, ops, i, side, x);
        nn = gpcgen_la_nrm2(n, x);
        n2 = project(q, x, nn, q->d, q->zd);
        set_norm(q, i, nn);
        if (n2 <= QP_DEPENDENT_RTOL * nn) {
            continue;
        }
        add(q, q->d, q->zd, n2, i, side, 0.0);
    }
    while (q->q > 0) {
        for (j = 0; j < q->q; ++j) {
            q->d[j] = bound(q, lo, hi, q->rows[j], q->sides[j]);
        }
        solve_Tt(q, q->d, q->y);
        solve_T(q, q->y, q->r);
        k = 0;
        for (j = 1; j < q->q; ++j) {
            if (q->r[j] < q->r[k]) {
                k = j;
            }
        }
        if (q->r[k] >= GG_R(0.0)) {
            memcpy(q->lam, q->r, (size_t)q->q * sizeof(gpcgen_real));
            for (i = 0; i < n; ++i) {
                gpcgen_real s = 0.0;
                for (j = 0; j < q->q; ++j) {
                    s += q->Q[i + (size_t)j * n] * q->y[j];
                }
                q->v[i] = s;
            }
            break;
        }
        if (it >= max_iter) { /* the cap inside the warm start: start cold, stop there */
            clear_working(q);
            break;
        }
        drop(q, k);
        ++it;
    }
    for (j = 0; j < q->q; ++j) {
        q->in_set[q->rows[j]] = q->sides[j];
    }
    return it;
}

/* The violation b - n^T v of a side at the v of the last choice (q->Mv), and the magnitude of its
 * terms that QP_PRIMAL_RTOL scales (|bound| + |A_i x_u| + ||M_i|| ||v||). */
static inline gpcgen_real side_violation(const gpcgen_qp *q, const gpcgen_real *lo, const gpcgen_real *hi, int row,
                                         int side)
{
    return side < 0 ? (lo[row] - q->Axu[row]) - q->Mv[row] : (q->Axu[row] - hi[row]) + q->Mv[row];
}

/* (norm: with the term of ||M_i||, made; else without it, a lower bound) */
static gpcgen_real side_magnitude(const gpcgen_qp *q, const gpcgen_real *lo, const gpcgen_real *hi, int row,
                                  int side, int norm)
{
    const gpcgen_real t = GG_FABS(side < 0 ? lo[row] : hi[row]) + GG_FABS(q->Axu[row]);
    return norm ? t + q->norms[row] * q->vnorm : t;
}

/* |M_i| |v| (entry by entry) of row i, M_i in q->d (made there unless `made`: its norm was just
 * made from it): the magnitude of M_i v's terms, at most ||M_i|| ||v||. Far smaller when the large
 * entries of v are where M_i's are small, as with the slacks' targets and a soft row, whose slack
 * entry is 1 / rho. */
static gpcgen_real abs_product(const gpcgen_qp *q, const gpcgen_qp_rows *ops, int i, int made)
{
    gpcgen_real t = 0.0;
    int k;
    if (!made) {
        ops->ldrow(ops->ctx, i, q->d);
    }
    for (k = 0; k < q->nv; ++k) {
        t += GG_FABS(q->d[k]) * GG_FABS(q->v[k]);
    }
    return t;
}

/* The most violated side of a row outside the working set at v (scaled by the row norm of M):
 * its row (-1: none) and *side. M v = A (R^-1 v): one triangular solve and the rows' product
 * (none at v = 0), R^-1 v kept in q->yv.
 * A row's norm is made (into q->norms, q->d its scratch) when one of its sides misses its bound
 * by more than the tolerance without the norm's term, a lower bound of the tolerance. A side
 * within the tolerance with ||M_i|| ||v|| is violated still when it misses by more than the one
 * with |M_i| |v| (abs_product), the terms' magnitude itself. A row that needs its norm first asks
 * the rows for all norms at once (gpcgen_qp_rows.norms), until they make them. */
static int most_violated(gpcgen_qp *q, const gpcgen_qp_rows *ops, const gpcgen_real *lo, const gpcgen_real *hi,
                         int *side_out)
{
    const int n = q->nv, m = q->m;
    int p = -1, side = 0, i, s;
    gpcgen_real best = -GG_INF;
    q->vnorm = gpcgen_la_nrm2(n, q->v);
    if (q->vnorm == GG_R(0.0)) { /* the unconstrained minimiser */
        memset(q->yv, 0, (size_t)n * sizeof(gpcgen_real));
        memset(q->Mv, 0, (size_t)m * sizeof(gpcgen_real));
    } else {
        memcpy(q->yv, q->v, (size_t)n * sizeof(gpcgen_real));
        (void)ops->solve(ops->ctx, q->yv); /* R's pivots were checked at the start */
        ops->times(ops->ctx, q->yv, q->Mv);
    }
    for (i = 0; i < m; ++i) {
        const gpcgen_real mv = q->Mv[i];
        /* most rows: both sides within the tolerance without the norm's term (a lower bound) */
        if ((!(q->clo[i] - mv > GG_R(0.0)) && !(q->chi[i] + mv > GG_R(0.0))) || q->in_set[i] != 0) {
            continue;
        }
        for (s = -1; s <= 1; s += 2) {
            gpcgen_real viol, dist;
            int made = 0; /* q->d holds M_i */
            if (!((s < 0 ? q->clo[i] - mv : q->chi[i] + mv) > GG_R(0.0))) {
                continue;
            }
            viol = side_violation(q, lo, hi, i, s);
            if (q->norms[i] < GG_R(0.0) && !q->batched && ops->norms != NULL) {
                q->batched = ops->norms(ops->ctx, q->norms); /* the rows' batch, once they can */
            }
            if (q->norms[i] < GG_R(0.0)) {
                ops->ldrow(ops->ctx, i, q->d);
                set_norm(q, i, gpcgen_la_nrm2(n, q->d));
                made = 1;
            }
            if (!(viol > QP_PRIMAL_RTOL * side_magnitude(q, lo, hi, i, s, 1)) &&
                !(viol > QP_PRIMAL_RTOL * (side_magnitude(q, lo, hi, i, s, 0) + abs_product(q, ops, i, made)))) {
                continue; /* met to the tolerance with ||M_i|| ||v||, and with |M_i| |v| */
            }
            dist = viol / q->norms[i];
            if (dist > best) {
                best = dist;
                p = i;
                side = s;
            }
        }
    }
    *side_out = side;
    return p;
}

/* Whether side `side` of row p, whose normal is N r (dependent on the working set, r in q->r), is
 * met to rounding: no step changes b_p - r^T b_W (b_W the working set's bounds), estimated as the
 * violation of p less the r-weighted violations of the active sides (the rounding of r cancels
 * against that of v), against the tolerance of p plus the |r|-weighted ones of the active sides. */
static int met(const gpcgen_qp *q, const gpcgen_real *lo, const gpcgen_real *hi, int p, int side)
{
    gpcgen_real excess = side_violation(q, lo, hi, p, side), tol = side_magnitude(q, lo, hi, p, side, 1);
    int j;
    for (j = 0; j < q->q; ++j) {
        excess -= q->r[j] * side_violation(q, lo, hi, q->rows[j], q->sides[j]);
        tol += GG_FABS(q->r[j]) * side_magnitude(q, lo, hi, q->rows[j], q->sides[j], 1);
    }
    return excess <= QP_PRIMAL_RTOL * tol;
}

/* One side p entering: dual steps that drop the limiting active side (partial) until p enters
 * (full step), or it is met as dependent (in_set QP_MET), or the solve stops with *status.
 * nv: p's normal, x: scratch (z). Returns 1 if p entered. */
static int enter(gpcgen_qp *q, const gpcgen_real *lo, const gpcgen_real *hi, int p, int side, const gpcgen_real *nv,
                 int max_iter, int *it, gpcgen_real *x, gpcgen_qp_status *status)
{
    const int n = q->nv, m = q->m;
    const gpcgen_real bp = bound(q, lo, hi, p, side);
    const gpcgen_real nn = gpcgen_la_nrm2(n, nv); /* p's normal is fixed over the call */
    gpcgen_real lam_p = 0.0;
    int fresh = 1, i, j;
    for (;;) {
        const int nq = q->q;
        gpcgen_real t1 = GG_INF, t2 = GG_INF, n2;
        int dependent, kb = -1;
        n2 = project(q, nv, nn, q->d, x); /* z in x */
        solve_T(q, q->d, q->r);
        dependent = n2 <= QP_DEPENDENT_RTOL * nn;
        if (dependent && fresh && met(q, lo, hi, p, side)) {
            q->in_set[p] = QP_MET; /* satisfied to rounding given the working set: not added */
            ++q->nmet;
            return 0;
        }
        fresh = 0;
        if (!dependent) {
            t1 = (bp - gpcgen_la_dot(n, nv, q->v)) / (n2 * n2);
        }
        for (j = 0; j < nq; ++j) {
            if (q->r[j] > GG_R(0.0) && q->lam[j] / q->r[j] < t2) {
                t2 = q->lam[j] / q->r[j];
                kb = j;
            }
        }
        if (t1 == GG_INF && t2 == GG_INF) {
            *status = GPCGEN_QP_INFEASIBLE;
            return 0;
        }
        if (!(t2 < t1) && nq >= q->cap) { /* p would enter a full working set */
            *status = GPCGEN_QP_CAP;
            return 0;
        }
        if (*it >= max_iter) {
            *status = GPCGEN_QP_MAX_ITER;
            return 0;
        }
        ++*it;
        for (i = 0; q->nmet > 0 && i < m; ++i) { /* the working set changes: every side is measured again */
            if (q->in_set[i] == QP_MET) {
                q->in_set[i] = 0;
                --q->nmet;
            }
        }
        if (t2 < t1) { /* partial step: kb leaves */
            if (!dependent) {
                gpcgen_la_axpy(n, t2, x, q->v);
            }
            for (j = 0; j < nq; ++j) {
                q->lam[j] -= t2 * q->r[j];
            }
            lam_p += t2;
            q->in_set[q->rows[kb]] = 0;
            drop(q, kb);
        } else { /* full step: p enters */
            gpcgen_la_axpy(n, t1, x, q->v);
            for (j = 0; j < nq; ++j) {
                q->lam[j] -= t1 * q->r[j];
            }
            lam_p += t1;
            add(q, q->d, x, n2, p, side, lam_p);
            q->in_set[p] = side;
            return 1;
        }
    }
}

gpcgen_qp_status gpcgen_qp_solve_rows(gpcgen_qp *q, const gpcgen_qp_rows *ops, const gpcgen_real *c,
                                      const gpcgen_real *lo, const gpcgen_real *hi, int *working, int max_iter,
                                      gpcgen_real *x, gpcgen_real *mult, int *iterations)
{
    const int n = q->nv, m = q->m;
    gpcgen_real *nv = q->zd; /* the normal of the candidate, kept while z is formed in x */
    gpcgen_qp_status status = GPCGEN_QP_OPTIMAL;
    int it = 0, fresh = 0, i, j; /* fresh: q->yv is R^-1 v at the last v */

    if (start(q, ops, c, lo, hi)) {
        return GPCGEN_QP_INFEASIBLE;
    }
    if (working != NULL) {
        it = warm_start(q, ops, lo, hi, working, max_iter, x);
    }
    for (;;) {
        int p, side = 0;
        p = most_violated(q, ops, lo, hi, &side);
        fresh = 1;
        if (p < 0) {
            break;
        }
        if (it >= max_iter) {
            status = GPCGEN_QP_MAX_ITER;
            break;
        }
        fresh = 0; /* enter may step */
        normal(q, ops, p, side, nv);
        if (!enter(q, lo, hi, p, side, nv, max_iter, &it, x, &status) && q->in_set[p] != QP_MET) {
            break;
        }
    }

    /* x = R^-1 (c + v) = x_u + R^-1 v, the working set and the multipliers of J = ||R x - c||^2 */
    if (fresh) {
        for (i = 0; i < n; ++i) {
            x[i] = q->xu[i] + q->yv[i];
        }
    } else {
        for (i = 0; i < n; ++i) {
            x[i] = c[i] + q->v[i];
        }
        (void)ops->solve(ops->ctx, x);
    }
    for (i = 0; i < m; ++i) {
        if (mult != NULL) {
            mult[i] = 0.0;
        }
        if (working != NULL) {
            working[i] = 0;
        }
    }
    for (j = 0; j < q->q; ++j) {
        if (mult != NULL) {
            mult[q->rows[j]] = GG_R(2.0) * q->lam[j] * q->sides[j];
        }
        if (working != NULL) {
            working[q->rows[j]] = q->sides[j];
        }
    }
    *iterations = it;
    return status;
}

/* ---- dense rows: R (nv x nv upper), A and M = A R^-1 (m x nv), column-major ---------------- */

typedef struct {
    int nv, m;
    const gpcgen_real *R, *A, *M;
} dense_rows;

static void dense_times(const void *ctx, const gpcgen_real *x, gpcgen_real *out)
{
    const dense_rows *d = (const dense_rows *)ctx;
    gpcgen_la_gemm(d->m, 1, d->nv, d->A, d->m, x, d->nv, out, d->m, 0);
}

static void dense_ldrow(void *ctx, int i, gpcgen_real *out)
{
    const dense_rows *d = (const dense_rows *)ctx;
    int k;
    for (k = 0; k < d->nv; ++k) {
        out[k] = d->M[i + (size_t)k * d->m];
    }
}

static int dense_solve(void *ctx, gpcgen_real *x)
{
    const dense_rows *d = (const dense_rows *)ctx;
    return gpcgen_qp_back(d->nv, d->R, x);
}

gpcgen_qp_status gpcgen_qp_solve(gpcgen_qp *q, const gpcgen_real *R, const gpcgen_real *c,
                                 const gpcgen_real *A, const gpcgen_real *M, const gpcgen_real *lo,
                                 const gpcgen_real *hi, int *working, int max_iter, gpcgen_real *x,
                                 gpcgen_real *mult, int *iterations)
{
    dense_rows d;
    gpcgen_qp_rows ops;
    d.nv = q->nv;
    d.m = q->m;
    d.R = R;
    d.A = A;
    d.M = M;
    ops.ctx = &d;
    ops.times = dense_times;
    ops.ldrow = dense_ldrow;
    ops.solve = dense_solve;
    ops.norms = NULL;
    ops.xu = NULL;
    ops.Axu = NULL;
    return gpcgen_qp_solve_rows(q, &ops, c, lo, hi, working, max_iter, x, mult, iterations);
}

int gpcgen_qp_back(int n, const gpcgen_real *R, gpcgen_real *b)
{
    int i, k;
    for (i = n - 1; i >= 0; --i) {
        gpcgen_real s = b[i];
        if (R[i + (size_t)i * n] == GG_R(0.0)) {
            return 1;
        }
        for (k = i + 1; k < n; ++k) {
            s -= R[i + (size_t)k * n] * b[k];
        }
        b[i] = s / R[i + (size_t)i * n];
    }
    return 0;
}
