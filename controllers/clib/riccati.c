/*
 * riccati.c - the GPC criterion stage by stage, solved by a backward square-root Riccati
 * recursion and a forward pass (docs/solvers.md sections 1-2; controllers/gpc/riccati.py is the numpy
 * twin). The same criterion as gpc.c (paper 000, eqs 3-11) in work linear in N.
 *
 * Stage j = 0..N has the state xs_j = [x(k+j); u(k+j-1)] (n = nx + nu) and, for j < Nu, the
 * decision v_j (u or du): xs_{j+1} = Ad xs_j + Bs v_j for j < Nu, xs_{j+1} = At xs_j after it
 * (the input held), with Bs = [B; I], At = [[A, B], [0, I]], and Ad = At (incremental) or
 * [[A, 0], [0, 0]] (absolute). The affine term e of the model is carried as a shift of the
 * reference by its own free response, as controllers/loop/reference.py does.
 *
 * Backward, from P_N = Qy Cs (Cs = [C, 0]), the stage array of columns [v_j | xs_j]
 *
 *     [ Qu     0       ]   (j < Nu)
 *     [ 0      Qy Cs   ]   (N0 < j)
 *     [ P Bs   P Ad    ]   (P At, no v columns, for j >= Nu)
 *     [ 0 ...          ]   zero rows up to the array's height
 *
 * is triangularised in place by Householder QR with a non-negative diagonal (gpcgen_la_qr, dense
 * columns), R = [[Rvv, Rvx], [0, P_j]]: square roots only, nothing of the form P^T P is formed.
 * The arrays (reflectors below the diagonal, R above) are the prepared factorisation. In a step,
 * Q_j^T [e_j; p_{j+1}] = [c_j; p_j] carries the targets backwards, and the forward pass takes
 * v_j = Rvv^-1 (c_j - Rvx xs_j) and simulates.
 */
#include <string.h>

#include "gpcgen_internal.h"

static int rows_of(int nu, int ny, int nx)
{
    const int n = nx + nu;
    return nu + ny + (n > ny ? n : ny);
}

size_t gpcgen_ric_size(int nx, int nu, int ny, int N)
{
    return (size_t)N * (size_t)rows_of(nu, ny, nx) * (size_t)(2 * nu + nx);
}

/* The work arrays of r (its dims set), each from a 64-byte boundary; c->base NULL: only count. */
static void carve(gpcgen_ric *r, gpcgen_arena *c)
{
    const size_t nx = (size_t)r->nx, nu = (size_t)r->nu, ny = (size_t)r->ny, N = (size_t)r->N;
    const size_t rn = nx + nu, rc = nu + rn, rp = rn > ny ? rn : ny, n = (size_t)r->Nu * nu;
    r->Ad = TAKE_D(c, rn * rn);
    r->At = TAKE_D(c, rn * rn);
    r->Bs = TAKE_D(c, rn * nu);
    r->Cs = TAKE_D(c, ny * rn);
    r->P = TAKE_D(c, rp * rn);
    r->off = TAKE_Z(c, rc);
    r->row_end = (int *)gpcgen_take(c, rc * sizeof(int));
    r->b = TAKE_D(c, nu + ny + rp);
    r->p = TAKE_D(c, rp);
    r->cv = TAKE_D(c, n);
    r->fe = TAKE_D(c, N * ny);
    r->wq = TAKE_D(c, N * ny);
    r->x = TAKE_D(c, nx);
    r->xn = TAKE_D(c, nx);
    r->xs = TAKE_D(c, rn);
    r->xsn = TAKE_D(c, rn);
    r->d = TAKE_D(c, nu > ny ? nu : ny);
    r->yq = TAKE_D(c, ny);
}

static void set_dims(gpcgen_ric *r, int nx, int nu, int ny, int N, int Nu, int N0, int incremental)
{
    r->nx = nx;
    r->nu = nu;
    r->ny = ny;
    r->N = N;
    r->Nu = Nu;
    r->N0 = N0;
    r->incremental = incremental;
}

size_t gpcgen_ric_worksize(int nx, int nu, int ny, int N, int Nu)
{
    gpcgen_ric r;
    gpcgen_arena c;
    set_dims(&r, nx, nu, ny, N, Nu, 0, 0);
    c.base = NULL;
    c.used = 0;
    carve(&r, &c);
    return (c.used + (GG_ALIGN - 1)) & ~(size_t)(GG_ALIGN - 1);
}

void gpcgen_ric_init(gpcgen_ric *r, void *mem, int nx, int nu, int ny, int N, int Nu, int N0, int incremental)
{
    gpcgen_arena c;
    int k;
    set_dims(r, nx, nu, ny, N, Nu, N0, incremental);
    c.base = (char *)mem;
    c.used = 0;
    carve(r, &c);
    r->n = r->nx + r->nu;
    r->cols = r->nu + r->n;
    r->rows = rows_of(r->nu, r->ny, r->nx);
    r->pmax = r->n > r->ny ? r->n : r->ny;
    for (k = 0; k < r->cols; ++k) {
        r->off[k] = (size_t)k * (size_t)r->rows;
        r->row_end[k] = r->rows;
    }
}

/* Ad, At (n x n), Bs (n x nu), Cs (ny x n), column-major */
void gpcgen_ric_stage_model(gpcgen_ric *r, const gpcgen_real *A, const gpcgen_real *B, const gpcgen_real *C)
{
    const int nx = r->nx, nu = r->nu, ny = r->ny, n = r->n;
    int i, c;
    memset(r->At, 0, (size_t)n * n * sizeof(gpcgen_real));
    memset(r->Ad, 0, (size_t)n * n * sizeof(gpcgen_real));
    memset(r->Bs, 0, (size_t)n * nu * sizeof(gpcgen_real));
    memset(r->Cs, 0, (size_t)ny * n * sizeof(gpcgen_real));
    for (c = 0; c < nx; ++c) {
        for (i = 0; i < nx; ++i) {
            r->At[i + (size_t)c * n] = A[i + (size_t)c * nx];
            r->Ad[i + (size_t)c * n] = A[i + (size_t)c * nx];
        }
        for (i = 0; i < ny; ++i) {
            r->Cs[i + (size_t)c * ny] = C[i + (size_t)c * ny];
        }
    }
    for (c = 0; c < nu; ++c) {
        for (i = 0; i < nx; ++i) {
            r->At[i + (size_t)(nx + c) * n] = B[i + (size_t)c * nx];
            r->Bs[i + (size_t)c * n] = B[i + (size_t)c * nx];
        }
        r->At[nx + c + (size_t)(nx + c) * n] = GG_R(1.0);
        r->Bs[nx + c + (size_t)c * n] = GG_R(1.0);
        if (r->incremental) {
            for (i = 0; i < nx; ++i) {
                r->Ad[i + (size_t)(nx + c) * n] = B[i + (size_t)c * nx];
            }
            r->Ad[nx + c + (size_t)(nx + c) * n] = GG_R(1.0);
        }
    }
}

/* out (pr rows, leading dimension ldo) = P [Bs, Ad] (dec) or P At (no decision), from the blocks
 * of the stage model: with P = [Px, Pu] (nx and nu columns), P Bs = Px B + Pu and
 * P At = [Px A, Px B + Pu]; Ad = At (incremental) or [[A, 0], [0, 0]] (absolute). tri: P is the
 * upper triangle of a stage factor (Px's rows from nx on are zero: the blocked product takes its
 * first nx rows); else P is dense (the first stage's Qy Cs). nx^2 (nx + nu) multiplies where the
 * products with the whole stage model take n^2 (n + nu). */
void gpcgen_ric_products(const gpcgen_ric *r, const gpcgen_real *P, int ldp, int pr, int tri, int dec,
                         gpcgen_real *out, int ldo)
{
    const int nx = r->nx, nu = r->nu, n = r->n;
    const int cv = dec ? nu : 0; /* the first x column of out */
    const gpcgen_real *A = r->At, *B = r->At + (size_t)nx * n;
    int i, c;
    /* Px [A, B] by the blocked product: only the first nx rows of a triangular Px are nonzero */
    const int m = tri && pr > nx ? nx : pr;
    gpcgen_real *ox = out + (size_t)cv * ldo, *ob = out + (size_t)(dec ? 0 : nx) * ldo;
    gpcgen_la_gemm(m, nx, nx, P, ldp, A, n, ox, ldo, 0);
    gpcgen_la_gemm(m, nu, nx, P, ldp, B, n, ob, ldo, 0);
    for (c = 0; c < n && m < pr; ++c) {
        gpcgen_real *o = c < nx ? ox + (size_t)c * ldo : ob + (size_t)(c - nx) * ldo;
        for (i = m; i < pr; ++i) {
            o[i] = GG_R(0.0);
        }
    }
    /* Px B + Pu: into the v columns, copied to the u columns (incremental); or in the u columns */
    for (c = 0; c < nu; ++c) {
        const gpcgen_real *pu = P + (size_t)(nx + c) * ldp;
        gpcgen_real *o = out + (size_t)c * ldo, *ou = out + (size_t)(cv + nx + c) * ldo;
        if (dec) {
            for (i = 0; i < pr; ++i) {
                o[i] += pu[i];
            }
            for (i = 0; i < pr; ++i) {
                ou[i] = r->incremental ? o[i] : GG_R(0.0);
            }
        } else {
            for (i = 0; i < pr; ++i) {
                ou[i] += pu[i];
            }
        }
    }
}

/* entry c of [x; u'] in gpcgen_ric_advance: x from xs, u' from xsn (made first) */
static inline gpcgen_real advance_entry(int nx, const gpcgen_real *xs, const gpcgen_real *xsn, int c)
{
    return c < nx ? xs[c] : xsn[c];
}

/* xsn = Ad xs + Bs v (dec) or At xs, by the blocks: x' = A x + B u', u' = u + v (incremental), v
 * (absolute) or u (no decision). xs and xsn are n entries each, distinct. */
void gpcgen_ric_advance(const gpcgen_ric *r, int dec, const gpcgen_real *xs, const gpcgen_real *v,
                        gpcgen_real *xsn)
{
    const int nx = r->nx, nu = r->nu, n = r->n;
    int i, c;
    for (c = 0; c < nu; ++c) {
        xsn[nx + c] = !dec ? xs[nx + c] : (r->incremental ? xs[nx + c] + v[c] : v[c]);
    }
    for (i = 0; i < nx; ++i) {
        xsn[i] = GG_R(0.0);
    }
    /* columns of [A, B] against [x; u'], four a pass over xsn[0:nx] (each entry takes its terms one
     * at a time in the order of the columns, as a column at a time would add them) */
    for (c = 0; c + 4 <= n; c += 4) {
        const gpcgen_real *restrict a0 = r->At + (size_t)c * n, *restrict a1 = a0 + n, *restrict a2 = a1 + n,
                                    *restrict a3 = a2 + n;
        const gpcgen_real x0 = advance_entry(nx, xs, xsn, c), x1 = advance_entry(nx, xs, xsn, c + 1);
        const gpcgen_real x2 = advance_entry(nx, xs, xsn, c + 2), x3 = advance_entry(nx, xs, xsn, c + 3);
        for (i = 0; i + 2 <= nx; i += 2) {
            xsn[i] = (((xsn[i] + a0[i] * x0) + a1[i] * x1) + a2[i] * x2) + a3[i] * x3;
            xsn[i + 1] = (((xsn[i + 1] + a0[i + 1] * x0) + a1[i + 1] * x1) + a2[i + 1] * x2) + a3[i + 1] * x3;
        }
        for (; i < nx; ++i) {
            xsn[i] = (((xsn[i] + a0[i] * x0) + a1[i] * x1) + a2[i] * x2) + a3[i] * x3;
        }
    }
    for (; c < n; ++c) {
        gpcgen_la_axpy(nx, advance_entry(nx, xs, xsn, c), r->At + (size_t)c * n, xsn);
    }
}

gpcgen_status gpcgen_ric_factor(gpcgen_ric *r, const gpcgen_real *A, const gpcgen_real *B,
                                const gpcgen_real *C, gpcgen_real *W, gpcgen_real *tau, gpcgen_real *sign)
{
    const int nu = r->nu, ny = r->ny, n = r->n, N = r->N, Nu = r->Nu, N0 = r->N0;
    const int rows = r->rows, cols = r->cols, pmax = r->pmax;
    const size_t size = (size_t)rows * (size_t)cols;
    gpcgen_real scale = GG_R(0.0);
    int pr, j, i, c;

    gpcgen_ric_stage_model(r, A, B, C);
    /* P_N = Qy Cs: the outputs of step k+N (N > N0 always) */
    gpcgen_la_gemm(ny, n, ny, r->Qy, ny, r->Cs, ny, r->P, pmax, 0);
    pr = ny;
    for (j = N - 1; j >= 0; --j) {
        const int dec = j < Nu, nv = dec ? nu : 0;
        gpcgen_real *Wj = W + (size_t)j * size;
        int row = 0;
        memset(Wj, 0, size * sizeof(gpcgen_real));
        if (dec) {
            for (c = 0; c < nu; ++c) {
                for (i = 0; i < nu; ++i) {
                    Wj[i + (size_t)c * rows] = r->Qu[i + (size_t)c * nu];
                }
            }
            row = nu;
        }
        if (j > N0) {
            gpcgen_la_gemm(ny, n, ny, r->Qy, ny, r->Cs, ny, Wj + row + (size_t)nv * rows, rows, 0);
            row += ny;
        }
        gpcgen_ric_products(r, r->P, pmax, pr, j < N - 1, dec, Wj + row, rows);
        for (c = 0; c < nv; ++c) {
            const gpcgen_real norm = gpcgen_la_nrm2(rows, Wj + (size_t)c * rows);
            if (norm > scale) {
                scale = norm;
            }
        }
        /* rows >= nv + n: the zero rows below make every column reach past the diagonal */
        gpcgen_la_qr(nv + n, Wj, r->off, r->row_end, tau + (size_t)j * cols, sign + (size_t)j * cols);
        for (c = 0; c < n; ++c) { /* P_j: the trailing triangle of R */
            for (i = 0; i < pmax; ++i) {
                r->P[i + (size_t)c * pmax] = i <= c && i < n ? Wj[nv + i + (size_t)(nv + c) * rows] : GG_R(0.0);
            }
        }
        pr = n;
    }
    if (!(scale > GG_R(0.0)) || !isfinite(scale)) {
        return GPCGEN_ERR_SINGULAR;
    }
    for (j = 0; j < Nu; ++j) {
        const gpcgen_real *Wj = W + (size_t)j * size;
        for (i = 0; i < nu; ++i) {
            if (!(GG_FABS(Wj[i + (size_t)i * rows]) > r->rank_rtol * scale)) {
                return GPCGEN_ERR_SINGULAR; /* the criterion does not determine this move */
            }
        }
    }
    return GPCGEN_OK;
}

gpcgen_status gpcgen_ric_solve(gpcgen_ric *r, const gpcgen_real *A, const gpcgen_real *e, const gpcgen_real *C,
                               const gpcgen_real *W, const gpcgen_real *tau, const gpcgen_real *sign,
                               const gpcgen_real *X, const gpcgen_real *w)
{
    const int nx = r->nx, nu = r->nu, ny = r->ny, n = r->n, N = r->N, Nu = r->Nu, N0 = r->N0;
    const int rows = r->rows, cols = r->cols;
    const size_t size = (size_t)rows * (size_t)cols;
    gpcgen_real *t, cost = GG_R(0.0);
    int i, j, q, c, pr;

    /* the affine term's free response fe_i = C x_{i+1}, x_{i+1} = A x_i + e, x_0 = 0 */
    memset(r->x, 0, (size_t)nx * sizeof(gpcgen_real));
    for (i = 0; i < N; ++i) {
        gpcgen_la_gemm(nx, 1, nx, A, nx, r->x, nx, r->xn, nx, 0);
        for (q = 0; q < nx; ++q) {
            r->xn[q] += e[q];
        }
        gpcgen_la_gemm(ny, 1, nx, C, ny, r->xn, nx, r->fe + (size_t)i * ny, ny, 0);
        t = r->x;
        r->x = r->xn;
        r->xn = t;
    }
    /* targets w - fe, weighted: the output rows' targets Qy (w_i - fe_i) in wq */
    for (i = 0; i < N; ++i) {
        for (q = 0; q < ny; ++q) {
            r->d[q] = w[(size_t)i * ny + q] - r->fe[(size_t)i * ny + q];
        }
        gpcgen_la_gemm(ny, 1, ny, r->Qy, ny, r->d, ny, r->wq + (size_t)i * ny, ny, 0);
    }

    /* backward over the targets: p_N = Qy (w - fe) of step k+N */
    memcpy(r->p, r->wq + (size_t)(N - 1) * ny, (size_t)ny * sizeof(gpcgen_real));
    pr = ny;
    for (j = N - 1; j >= 0; --j) {
        const int dec = j < Nu, nv = dec ? nu : 0;
        int row = nv;
        memset(r->b, 0, (size_t)rows * sizeof(gpcgen_real));
        if (j > N0) {
            memcpy(r->b + row, r->wq + (size_t)(j - 1) * ny, (size_t)ny * sizeof(gpcgen_real));
            row += ny;
        }
        memcpy(r->b + row, r->p, (size_t)pr * sizeof(gpcgen_real));
        gpcgen_la_apply_qt(nv + n, W + (size_t)j * size, r->off, r->row_end, tau + (size_t)j * cols,
                           sign + (size_t)j * cols, r->b);
        if (dec) {
            memcpy(r->cv + (size_t)j * nu, r->b, (size_t)nu * sizeof(gpcgen_real));
        }
        memcpy(r->p, r->b + nv, (size_t)n * sizeof(gpcgen_real));
        pr = n;
    }

    /* forward: v_j = Rvv^-1 (c_j - Rvx xs_j), the stages simulated, the criterion summed */
    memcpy(r->xs, X, (size_t)nx * sizeof(gpcgen_real));
    for (q = nx; q < n; ++q) {
        r->xs[q] = r->incremental ? X[q] : GG_R(0.0);
    }
    for (j = 0; j < N; ++j) {
        const gpcgen_real *Wj = W + (size_t)j * size;
        if (j < Nu) {
            gpcgen_real *v = r->z + (size_t)j * nu;
            for (i = nu - 1; i >= 0; --i) {
                gpcgen_real s = r->cv[(size_t)j * nu + i];
                for (c = 0; c < n; ++c) {
                    s -= Wj[i + (size_t)(nu + c) * rows] * r->xs[c];
                }
                for (c = i + 1; c < nu; ++c) {
                    s -= Wj[i + (size_t)c * rows] * v[c];
                }
                if (Wj[i + (size_t)i * rows] == GG_R(0.0)) {
                    return GPCGEN_ERR_SINGULAR;
                }
                v[i] = s / Wj[i + (size_t)i * rows];
            }
            gpcgen_la_gemm(nu, 1, nu, r->Qu, nu, v, nu, r->d, nu, 0);
            cost += gpcgen_la_sumsq(nu, r->d);
            gpcgen_ric_advance(r, 1, r->xs, v, r->xsn);
        } else {
            gpcgen_ric_advance(r, 0, r->xs, NULL, r->xsn);
        }
        t = r->xs;
        r->xs = r->xsn;
        r->xsn = t;
        if (j + 1 > N0) { /* the output of step k+j+1 against its target */
            gpcgen_la_gemm(ny, 1, n, r->Cs, ny, r->xs, n, r->yq, ny, 0);
            gpcgen_la_gemm(ny, 1, ny, r->Qy, ny, r->yq, ny, r->d, ny, 0);
            for (q = 0; q < ny; ++q) {
                r->d[q] -= r->wq[(size_t)j * ny + q];
            }
            cost += gpcgen_la_sumsq(ny, r->d);
        }
    }
    r->cost = cost;
    return GPCGEN_OK;
}
