/*
 * ipm.c - the interior-point method of the Riccati solver with input and rate bounds and soft
 * output bounds (docs/solvers.md section 5).
 *
 * Mehrotra's predictor-corrector on G v + t = h, t, lambda >= 0, where the rows of G are the
 * finite sides of u_min <= u(k+j) <= u_max and du_min <= du(k+j) <= du_max, j < Nu (and the soft
 * rows below). Each hard row
 * lives at one stage j: it takes v_j[l] and, for the incremental algorithm's u rows and the
 * absolute algorithm's du rows, the stage state's u(k+j-1)[l]. A Newton step minimises the
 * criterion's stage rows at the point plus the step, and the barrier rows sqrt(w_i / 2) g_i
 * (w = lambda / t) appended at their stages: one backward square-root Riccati recursion over
 * the Nu decision stages per iteration (the stages from Nu on carry no bound: their arrays are
 * those of the prepared factorisation), two solves on it.
 *
 * The two sides of a bound have one row g up to the sign, so their barrier rows merge into one,
 * sqrt((w_up + w_lo) / 2) g with the target (w_up tau_up - w_lo tau_lo) / (2 sqrt((w_up + w_lo) / 2)):
 * the same sum of squares up to a constant. A stage's merged rows and its Qu rows live on the
 * columns [v_j, u(k+j-1)] only; their QR (the bound block, 2 nu columns) comes first, and its
 * triangle takes their place in the stage array
 *
 *     [ Rvv      0      Rvu ]   nu rows    (v_j | x(k+j) | u(k+j-1))
 *     [ P Bs    P Ad        ]   max(n, ny) rows (P_N = Qy Cs has ny when Nu = N)
 *     [ 0      Qy C     0   ]   ny rows    (N0 < j; zero rows else)
 *     [ 0       0       Ruu ]   nu rows    (only when a row takes u(k+j-1))
 *
 * whose QR follows the profile: the v columns end below the P rows, the x columns below the
 * output rows. A solve starts from the t and lambda the loop kept of the last one, as they are or a
 * stage on (gpcgen_ipm_keep and gpcgen_ipm_warm_start in ipm_rows.c), or cold.
 *
 * Soft output bounds (ns > 0 slacks) take stage arrays of their own (ipm_soft.c); the rows of a
 * solve, their values, weights and merged rows are ipm_rows.c's. Nothing is allocated: every
 * array is laid out by the caller (gpcgen_ipm_worksize bytes, gpcgen_internal.h's convention).
 */
#include <string.h>

#include "gpcgen_internal.h"

/* The stopping tolerances of controllers/gpc/ipm.py (TOL 1e-11, TOL_STALL 1e-8) and, in single
 * precision, the same share of the type's digits (gpcgen.h's rule: eps_single^p where
 * eps_double^p is the double value): 114 eps = 1.4e-5 and 2300 eps = 2.7e-4. */
#ifdef GPCGEN_SINGLE
#define GG_IPM_TOL (114.0f * FLT_EPSILON)
#define GG_IPM_TOL_STALL (2300.0f * FLT_EPSILON)
#else
#define GG_IPM_TOL 1e-11
#define GG_IPM_TOL_STALL 1e-8
#endif
#define GG_IPM_STEP_FRACTION GG_R(0.995)

static size_t al(size_t bytes)
{
    return (bytes + 63u) & ~(size_t)63u;
}

static void sizes(int nx, int nu, int ny, int Nu, int *n, int *cols, int *rows, int *pmax, int *mc)
{
    *n = nx + nu;
    *cols = nu + *n;
    *pmax = *n > ny ? *n : ny;
    *rows = nu + *pmax + ny + nu; /* Rvv, P rows (ny of Qy Cs when Nu = N), outputs, Ruu */
    *mc = 4 * nu * Nu;
}

/* The soft stage arrays for ns slacks: rows rs (Rvv, ps P rows, the stage's z rows or stage 0's
 * slack rows, outputs, Ruu), columns cs, P rows ps; all 0 when ns = 0. */
static void soft_sizes(int nx, int nu, int ny, int ns, int *rs, int *cs, int *ps)
{
    const int n = nx + nu, pmax = n > ny ? n : ny;
    *ps = ns > 0 ? ns + pmax : 0;
    *rs = ns > 0 ? nu + *ps + ns + ny + nu : 0;
    *cs = ns > 0 ? nu + ns + n : 0;
}

static size_t maxz(size_t a, size_t b)
{
    return a > b ? a : b;
}

size_t gpcgen_ipm_worksize(int nx, int nu, int ny, int N, int Nu, int nz)
{
    int n, cols, rows, pmax, mc, rs, cs, ps;
    const int ns = 2 * nz;
    const size_t R = sizeof(gpcgen_real), I = sizeof(int), Z = sizeof(size_t);
    const size_t rt = (size_t)3 * nu, ct = (size_t)2 * nu, mk = (size_t)2 * nu * Nu;
    size_t nS;
    sizes(nx, nu, ny, Nu, &n, &cols, &rows, &pmax, &mc);
    soft_sizes(nx, nu, ny, ns, &rs, &cs, &ps);
    mc += ns * (N + 1);
    nS = (size_t)(ns > 0 ? ns : 1);
    return al(maxz((size_t)Nu * rows * cols, (size_t)N * rs * cs) * R)
           + 2 * al(maxz((size_t)Nu * cols, (size_t)N * cs) * R) + al((size_t)Nu * rt * ct * R)
           + 2 * al((size_t)Nu * ct * R) + al((size_t)cols * Z) + al(ct * Z) + 2 * al((size_t)cs * Z)
           + al((size_t)cols * I) + al(ct * I) + 2 * al((size_t)cs * I)
           + al(maxz((size_t)pmax * n, (size_t)ps * (ns + n)) * R) + al(maxz((size_t)rows, (size_t)rs) * R)
           + al(rt * R) + al(maxz((size_t)pmax, (size_t)ps) * R) + al((size_t)Nu * nu * R) * 8
           + 5 * al(nS * R) + 2 * al((size_t)(N + 1) * n * R) + 2 * al((size_t)n * R)
           + al((size_t)pmax * R) + al((size_t)(N + 1) * ny * R) + 17 * al((size_t)mc * R) + 2 * al(mk * R)
           + 5 * al((size_t)mc * I) + al((size_t)(N + 2) * I) + al((size_t)(N + 1) * I) + 4 * al(mk * I);
}

static void *cut(char **p, size_t bytes)
{
    void *out = *p;
    *p += al(bytes);
    return out;
}

void gpcgen_ipm_init(gpcgen_ipm *ip, void *work, int nx, int nu, int ny, int N, int Nu, int N0,
                     int incremental, int ns)
{
    char *p = (char *)work;
    const size_t R = sizeof(gpcgen_real), I = sizeof(int), Z = sizeof(size_t);
    size_t mk, nS;
    int c;
    ip->nx = nx;
    ip->nu = nu;
    ip->ny = ny;
    ip->N = N;
    ip->Nu = Nu;
    ip->N0 = N0;
    ip->incremental = incremental;
    ip->ns = ns;
    ip->soft = NULL;
    sizes(nx, nu, ny, Nu, &ip->n, &ip->cols, &ip->rows, &ip->pmax, &ip->mc);
    soft_sizes(nx, nu, ny, ns, &ip->rs, &ip->cs, &ip->ps);
    ip->mc += ns * (N + 1);
    ip->rt = 3 * nu;
    ip->ct = 2 * nu;
    mk = (size_t)2 * nu * Nu;
    nS = (size_t)(ns > 0 ? ns : 1);
    ip->W = (gpcgen_real *)cut(&p, maxz((size_t)Nu * ip->rows * ip->cols, (size_t)N * ip->rs * ip->cs) * R);
    ip->tau = (gpcgen_real *)cut(&p, maxz((size_t)Nu * ip->cols, (size_t)N * ip->cs) * R);
    ip->sign = (gpcgen_real *)cut(&p, maxz((size_t)Nu * ip->cols, (size_t)N * ip->cs) * R);
    ip->WT = (gpcgen_real *)cut(&p, (size_t)Nu * ip->rt * ip->ct * R);
    ip->tauT = (gpcgen_real *)cut(&p, (size_t)Nu * ip->ct * R);
    ip->signT = (gpcgen_real *)cut(&p, (size_t)Nu * ip->ct * R);
    ip->off = (size_t *)cut(&p, (size_t)ip->cols * Z);
    ip->offT = (size_t *)cut(&p, (size_t)ip->ct * Z);
    ip->offS = (size_t *)cut(&p, (size_t)ip->cs * Z);
    ip->offN = (size_t *)cut(&p, (size_t)ip->cs * Z);
    ip->row_end = (int *)cut(&p, (size_t)ip->cols * I);
    ip->row_endT = (int *)cut(&p, (size_t)ip->ct * I);
    ip->row_endS = (int *)cut(&p, (size_t)ip->cs * I);
    ip->row_endN = (int *)cut(&p, (size_t)ip->cs * I);
    ip->P = (gpcgen_real *)cut(&p, maxz((size_t)ip->pmax * ip->n, (size_t)ip->ps * (ns + ip->n)) * R);
    ip->b = (gpcgen_real *)cut(&p, maxz((size_t)ip->rows, (size_t)ip->rs) * R);
    ip->bT = (gpcgen_real *)cut(&p, (size_t)ip->rt * R);
    ip->p = (gpcgen_real *)cut(&p, maxz((size_t)ip->pmax, (size_t)ip->ps) * R);
    ip->cv = (gpcgen_real *)cut(&p, (size_t)Nu * nu * R);
    ip->v = (gpcgen_real *)cut(&p, (size_t)Nu * nu * R);
    ip->dv = (gpcgen_real *)cut(&p, (size_t)Nu * nu * R);
    ip->bv = (gpcgen_real *)cut(&p, (size_t)Nu * nu * R);
    ip->gv = (gpcgen_real *)cut(&p, (size_t)Nu * nu * R);
    ip->xu = (gpcgen_real *)cut(&p, (size_t)Nu * nu * R);
    ip->ru = (gpcgen_real *)cut(&p, (size_t)Nu * nu * R);
    ip->dxu = (gpcgen_real *)cut(&p, (size_t)Nu * nu * R);
    ip->s = (gpcgen_real *)cut(&p, nS * R);
    ip->ds = (gpcgen_real *)cut(&p, nS * R);
    ip->bs = (gpcgen_real *)cut(&p, nS * R);
    ip->gs = (gpcgen_real *)cut(&p, nS * R);
    ip->as = (gpcgen_real *)cut(&p, nS * R);
    ip->xs = (gpcgen_real *)cut(&p, (size_t)(N + 1) * ip->n * R);
    ip->dxs = (gpcgen_real *)cut(&p, (size_t)(N + 1) * ip->n * R);
    ip->mu = (gpcgen_real *)cut(&p, (size_t)ip->n * R);
    ip->mun = (gpcgen_real *)cut(&p, (size_t)ip->n * R);
    ip->tmp = (gpcgen_real *)cut(&p, (size_t)ip->pmax * R); /* n or ny entries */
    ip->ry = (gpcgen_real *)cut(&p, (size_t)(N + 1) * ny * R);
    ip->h = (gpcgen_real *)cut(&p, (size_t)ip->mc * R);
    ip->t = (gpcgen_real *)cut(&p, (size_t)ip->mc * R);
    ip->lam = (gpcgen_real *)cut(&p, (size_t)ip->mc * R);
    ip->dt = (gpcgen_real *)cut(&p, (size_t)ip->mc * R);
    ip->dl = (gpcgen_real *)cut(&p, (size_t)ip->mc * R);
    ip->dta = (gpcgen_real *)cut(&p, (size_t)ip->mc * R);
    ip->dla = (gpcgen_real *)cut(&p, (size_t)ip->mc * R);
    ip->rp = (gpcgen_real *)cut(&p, (size_t)ip->mc * R);
    ip->gx = (gpcgen_real *)cut(&p, (size_t)ip->mc * R);
    ip->w = (gpcgen_real *)cut(&p, (size_t)ip->mc * R);
    ip->tg = (gpcgen_real *)cut(&p, (size_t)ip->mc * R);
    ip->bt = (gpcgen_real *)cut(&p, (size_t)ip->mc * R);
    ip->bl = (gpcgen_real *)cut(&p, (size_t)ip->mc * R);
    ip->sd = (gpcgen_real *)cut(&p, (size_t)ip->mc * R);
    ip->sq = (gpcgen_real *)cut(&p, (size_t)ip->mc * R);
    ip->tk = (gpcgen_real *)cut(&p, (size_t)ip->mc * R);
    ip->lk = (gpcgen_real *)cut(&p, (size_t)ip->mc * R);
    ip->ms = (gpcgen_real *)cut(&p, mk * R);
    ip->mt = (gpcgen_real *)cut(&p, mk * R);
    ip->cj = (int *)cut(&p, (size_t)ip->mc * I);
    ip->cl = (int *)cut(&p, (size_t)ip->mc * I);
    ip->cb = (int *)cut(&p, (size_t)ip->mc * I);
    ip->ck = (int *)cut(&p, (size_t)ip->mc * I);
    ip->ca = (int *)cut(&p, (size_t)ip->mc * I);
    ip->first = (int *)cut(&p, (size_t)(N + 2) * I);
    ip->same = (int *)cut(&p, (size_t)(N + 1) * I);
    ip->kl = (int *)cut(&p, mk * I);
    ip->kcb = (int *)cut(&p, mk * I);
    ip->kup = (int *)cut(&p, mk * I);
    ip->klo = (int *)cut(&p, mk * I);
    for (c = 0; c < ip->cols; ++c) {
        ip->off[c] = (size_t)c * (size_t)ip->rows;
    }
    for (c = 0; c < ip->ct; ++c) {
        ip->offT[c] = (size_t)c * (size_t)ip->rt;
    }
    /* a soft stage array stores its columns as [v | x u | s] (the products P [Bs, Ad] of the
     * stage model land contiguous) and orders them [v | s | x u] for the QR, so that the slacks
     * are the first entries of P_j and the last unknowns solved for; without v: [x u | s] stored,
     * [s | x u] ordered */
    for (c = 0; c < ip->cs; ++c) {
        const int n = ip->n;
        const int phys = c < nu ? c : (c < nu + ns ? c + n : c - ns);
        ip->offS[c] = (size_t)phys * (size_t)ip->rs;
        if (c < ns + n) {
            ip->offN[c] = (size_t)(c < ns ? n + c : c - ns) * (size_t)ip->rs;
        }
    }
    ip->m = ip->mk = ip->nb = ip->coupled = 0;
    ip->ran = ip->warm = ip->shift = 0;
}

/* forward simulation of the stage states from xs_0 (n entries already in xs) under v */
static void simulate(const gpcgen_ipm *ip, const gpcgen_ric *r, const gpcgen_real *v, gpcgen_real *xs)
{
    const int n = ip->n, nu = ip->nu;
    int j;
    for (j = 0; j < ip->N; ++j) {
        const int dec = j < ip->Nu;
        gpcgen_ric_advance(r, dec, xs + (size_t)j * n, dec ? v + (size_t)j * nu : NULL, xs + (size_t)(j + 1) * n);
    }
}

/* the output residual of stage j (> N0) at the point: Qy (w - fe)_{j-1} - Qy Cs xs_j, into ry */
void gpcgen_ipm_output_residual(const gpcgen_ipm *ip, const gpcgen_ric *r, int j, gpcgen_real *ry)
{
    const int ny = ip->ny, n = ip->n;
    int q;
    gpcgen_la_gemm(ny, 1, n, r->Cs, ny, ip->xs + (size_t)j * n, n, ip->tmp, ny, 0);
    gpcgen_la_gemm(ny, 1, ny, r->Qy, ny, ip->tmp, ny, ry, ny, 0);
    for (q = 0; q < ny; ++q) {
        ry[q] = r->wq[(size_t)(j - 1) * ny + q] - ry[q];
    }
}

/* A stage's bound block (its Qu rows and merged rows on [v_j, u(k+j-1)]) triangularised into Tj
 * (the bound block of stage j) */
void gpcgen_ipm_bound_block(gpcgen_ipm *ip, const gpcgen_ric *r, int j)
{
    const int nu = ip->nu, rt = ip->rt, ct = ip->ct;
    const int cT = ip->coupled ? ct : nu;
    const size_t sizeT = (size_t)rt * (size_t)ct;
    gpcgen_real *Tj = ip->WT + (size_t)j * sizeT;
    const int k0 = j * ip->nb;
    int i, c;
    memset(Tj, 0, sizeT * sizeof(gpcgen_real));
    for (c = 0; c < nu; ++c) { /* Qu as it is: a square root of the weight, not always triangular */
        for (i = 0; i < nu; ++i) {
            Tj[i + (size_t)c * rt] = r->Qu[i + (size_t)c * nu];
        }
    }
    for (i = 0; i < ip->nb; ++i) { /* this stage's merged rows */
        const int k = k0 + i, l = ip->kl[k];
        Tj[nu + i + (size_t)l * rt] = ip->ms[k];
        if (ip->kcb[k] != 0) {
            Tj[nu + i + (size_t)(nu + l) * rt] = (gpcgen_real)ip->kcb[k] * ip->ms[k];
        }
    }
    gpcgen_la_qr(cT, Tj, ip->offT, ip->row_endT, ip->tauT + (size_t)j * ct, ip->signT + (size_t)j * ct);
}

/* P (pmax x n, pmax >= n) = the upper triangle of the n x n array at T (leading dimension ldt),
 * zeros below it and in the rows from n on: a copy of each column's top and a fill of the rest */
static void upper_triangle(int n, int pmax, const gpcgen_real *T, int ldt, gpcgen_real *P)
{
    int c;
    for (c = 0; c < n; ++c) {
        gpcgen_real *pc = P + (size_t)c * pmax;
        memcpy(pc, T + (size_t)c * ldt, (size_t)(c + 1) * sizeof(gpcgen_real));
        memset(pc + c + 1, 0, (size_t)(pmax - c - 1) * sizeof(gpcgen_real));
    }
}

/* Stage arrays of the Newton system for the merged rows' weights ms over the decision stages:
 * each stage's bound block [Qu, 0; merged rows] (columns v_j, u(k+j-1)) triangularised, then its
 * stage array; P_Nu from the prepared arrays Wp (or Qy Cs when Nu = N). */
static void factor(gpcgen_ipm *ip, const gpcgen_ric *r, const gpcgen_real *Wp)
{
    const int nx = ip->nx, nu = ip->nu, ny = ip->ny, n = ip->n, N = ip->N, Nu = ip->Nu, N0 = ip->N0;
    const int rows = ip->rows, cols = ip->cols, pmax = ip->pmax, prow = r->rows, rt = ip->rt, ct = ip->ct;
    const size_t size = (size_t)rows * (size_t)cols, psize = (size_t)r->rows * (size_t)r->cols;
    const size_t sizeT = (size_t)rt * (size_t)ct;
    int pr, j, i, c, tri;

    if (Nu == N) {
        gpcgen_la_gemm(ny, n, ny, r->Qy, ny, r->Cs, ny, ip->P, pmax, 0);
        pr = ny;
        tri = 0;
    } else {
        const gpcgen_real *Wn = Wp + (size_t)Nu * psize; /* stage Nu: no decision, R is P_Nu */
        upper_triangle(n, pmax, Wn, prow, ip->P);
        pr = n;
        tri = 1;
    }
    for (j = Nu - 1; j >= 0; --j) {
        gpcgen_real *Wj = ip->W + (size_t)j * size;
        const gpcgen_real *Tj = ip->WT + (size_t)j * sizeT;
        gpcgen_ipm_bound_block(ip, r, j);
        memset(Wj, 0, size * sizeof(gpcgen_real));
        for (c = 0; c < nu; ++c) { /* [Rvv, Rvu] and Ruu from the block's triangle */
            for (i = 0; i <= c; ++i) {
                Wj[i + (size_t)c * rows] = Tj[i + (size_t)c * rt];
            }
            if (ip->coupled) {
                for (i = 0; i < nu; ++i) {
                    Wj[i + (size_t)(nu + nx + c) * rows] = Tj[i + (size_t)(nu + c) * rt];
                }
                for (i = 0; i <= c; ++i) {
                    Wj[nu + pmax + ny + i + (size_t)(nu + nx + c) * rows] = Tj[nu + i + (size_t)(nu + c) * rt];
                }
            }
        }
        gpcgen_ric_products(r, ip->P, pmax, pr, tri, 1, Wj + nu, rows);
        if (j > N0) {
            gpcgen_la_gemm(ny, nx, ny, r->Qy, ny, r->Cs, ny, Wj + nu + pmax + (size_t)nu * rows, rows, 0);
        }
        gpcgen_la_qr(cols, Wj, ip->off, ip->row_end, ip->tau + (size_t)j * cols, ip->sign + (size_t)j * cols);
        upper_triangle(n, pmax, Wj + nu + (size_t)nu * rows, rows, ip->P);
        pr = n;
        tri = 1;
    }
}

/* The Newton step for the barrier targets tg (tau, per bound row): the criterion's residuals at
 * the point (ru, and the outputs from xs) and the merged barrier rows' targets, backward over the
 * prepared stages (Wp, taup, signp) from N - 1 to Nu and over the decision stages (the bound
 * block, then the stage array), then forward from dxs_0 = 0: dv and dxs. 1 on a zero pivot. */
static int newton(gpcgen_ipm *ip, const gpcgen_ric *r, const gpcgen_real *Wp, const gpcgen_real *taup,
                  const gpcgen_real *signp)
{
    const int nu = ip->nu, ny = ip->ny, n = ip->n, N = ip->N, Nu = ip->Nu, N0 = ip->N0;
    const int rows = ip->rows, cols = ip->cols, rt = ip->rt, ct = ip->ct;
    const int cT = ip->coupled ? ct : nu;
    const size_t size = (size_t)rows * (size_t)cols, psize = (size_t)r->rows * (size_t)r->cols;
    const size_t sizeT = (size_t)rt * (size_t)ct;
    int pr, j, i, c;

    gpcgen_ipm_merged_targets(ip);
    memcpy(ip->p, ip->ry + (size_t)N * ny, (size_t)ny * sizeof(gpcgen_real)); /* p_N: stage N's output rows */
    pr = ny;
    for (j = N - 1; j >= Nu; --j) {
        int row = 0;
        memset(ip->b, 0, (size_t)r->rows * sizeof(gpcgen_real));
        if (j > N0) {
            memcpy(ip->b, ip->ry + (size_t)j * ny, (size_t)ny * sizeof(gpcgen_real));
            row = ny;
        }
        memcpy(ip->b + row, ip->p, (size_t)pr * sizeof(gpcgen_real));
        gpcgen_la_apply_qt(n, Wp + (size_t)j * psize, r->off, r->row_end, taup + (size_t)j * r->cols,
                           signp + (size_t)j * r->cols, ip->b);
        memcpy(ip->p, ip->b, (size_t)n * sizeof(gpcgen_real));
        pr = n;
    }
    for (j = Nu - 1; j >= 0; --j) {
        memset(ip->bT, 0, (size_t)rt * sizeof(gpcgen_real));
        memcpy(ip->bT, ip->ru + (size_t)j * nu, (size_t)nu * sizeof(gpcgen_real));
        memcpy(ip->bT + nu, ip->mt + (size_t)j * ip->nb, (size_t)ip->nb * sizeof(gpcgen_real));
        gpcgen_la_apply_qt(cT, ip->WT + (size_t)j * sizeT, ip->offT, ip->row_endT, ip->tauT + (size_t)j * ct,
                           ip->signT + (size_t)j * ct, ip->bT);
        memset(ip->b, 0, (size_t)rows * sizeof(gpcgen_real));
        memcpy(ip->b, ip->bT, (size_t)nu * sizeof(gpcgen_real));
        memcpy(ip->b + nu, ip->p, (size_t)pr * sizeof(gpcgen_real));
        if (j > N0) {
            memcpy(ip->b + nu + ip->pmax, ip->ry + (size_t)j * ny, (size_t)ny * sizeof(gpcgen_real));
        }
        if (ip->coupled) {
            memcpy(ip->b + nu + ip->pmax + ny, ip->bT + nu, (size_t)nu * sizeof(gpcgen_real));
        }
        gpcgen_la_apply_qt(cols, ip->W + (size_t)j * size, ip->off, ip->row_end, ip->tau + (size_t)j * cols,
                           ip->sign + (size_t)j * cols, ip->b);
        memcpy(ip->cv + (size_t)j * nu, ip->b, (size_t)nu * sizeof(gpcgen_real));
        memcpy(ip->p, ip->b + nu, (size_t)n * sizeof(gpcgen_real));
        pr = n;
    }
    /* forward from dxs_0 = 0 */
    memset(ip->dxs, 0, (size_t)n * sizeof(gpcgen_real));
    for (j = 0; j < Nu; ++j) {
        const gpcgen_real *Wj = ip->W + (size_t)j * size;
        const gpcgen_real *x = ip->dxs + (size_t)j * n;
        gpcgen_real *dv = ip->dv + (size_t)j * nu;
        for (i = nu - 1; i >= 0; --i) {
            gpcgen_real s = ip->cv[(size_t)j * nu + i];
            for (c = 0; c < n; ++c) {
                s -= Wj[i + (size_t)(nu + c) * rows] * x[c];
            }
            for (c = i + 1; c < nu; ++c) {
                s -= Wj[i + (size_t)c * rows] * dv[c];
            }
            if (Wj[i + (size_t)i * rows] == GG_R(0.0)) {
                return 1;
            }
            dv[i] = s / Wj[i + (size_t)i * rows];
        }
        gpcgen_ric_advance(r, 1, x, dv, ip->dxs + (size_t)(j + 1) * n);
    }
    for (j = Nu; j < N; ++j) {
        gpcgen_ric_advance(r, 0, ip->dxs + (size_t)j * n, NULL, ip->dxs + (size_t)(j + 1) * n);
    }
    return 0;
}

/* The criterion's residuals of the u rows at the point: -Qu v_j (target 0) */
static void input_residuals(gpcgen_ipm *ip, const gpcgen_ric *r)
{
    const int nu = ip->nu;
    int j, q;
    for (j = 0; j < ip->Nu; ++j) {
        gpcgen_la_gemm(nu, 1, nu, r->Qu, nu, ip->v + (size_t)j * nu, nu, ip->ru + (size_t)j * nu, nu, 0);
        for (q = 0; q < nu; ++q) {
            ip->ru[(size_t)j * nu + q] = -ip->ru[(size_t)j * nu + q];
        }
    }
}

/* grad Phi over v by an adjoint pass (controllers.gpc.ipm._gradient), into gv; returns its largest
 * magnitude. Needs ru (input_residuals) and the point's xs. */
static gpcgen_real gradient(gpcgen_ipm *ip, const gpcgen_ric *r)
{
    const int nu = ip->nu, ny = ip->ny, n = ip->n, N = ip->N, Nu = ip->Nu, N0 = ip->N0;
    gpcgen_real big = GG_R(0.0), *t;
    int j, q;
    memset(ip->mu, 0, (size_t)n * sizeof(gpcgen_real));
    for (j = N; j >= 0; --j) {
        /* mun = A^T mu (of the stage after), then the output rows: -2 (Qy Cs)^T ry */
        if (j < N) {
            const gpcgen_real *A = j < Nu ? r->Ad : r->At, *mu = ip->mu;
            int a, b;
            for (a = 0; a + 4 <= n; a += 4) { /* four columns a pass: four chains, each in order */
                const gpcgen_real *c0 = A + (size_t)a * n, *c1 = c0 + n, *c2 = c1 + n, *c3 = c2 + n;
                gpcgen_real s0 = GG_R(0.0), s1 = GG_R(0.0), s2 = GG_R(0.0), s3 = GG_R(0.0);
                for (b = 0; b < n; ++b) {
                    s0 += c0[b] * mu[b];
                    s1 += c1[b] * mu[b];
                    s2 += c2[b] * mu[b];
                    s3 += c3[b] * mu[b];
                }
                ip->mun[a] = s0;
                ip->mun[a + 1] = s1;
                ip->mun[a + 2] = s2;
                ip->mun[a + 3] = s3;
            }
            for (; a < n; ++a) {
                gpcgen_real s = GG_R(0.0);
                for (b = 0; b < n; ++b) {
                    s += A[b + (size_t)a * n] * mu[b];
                }
                ip->mun[a] = s;
            }
            if (j < Nu) { /* gv_j = -2 Qu^T ru_j + Bs^T mu_{j+1} */
                for (a = 0; a < nu; ++a) {
                    gpcgen_real s = GG_R(0.0), u = GG_R(0.0);
                    for (b = 0; b < n; ++b) {
                        s += r->Bs[b + (size_t)a * n] * ip->mu[b];
                    }
                    for (b = 0; b < nu; ++b) {
                        u += r->Qu[b + (size_t)a * nu] * ip->ru[(size_t)j * nu + b];
                    }
                    ip->gv[(size_t)j * nu + a] = GG_R(-2.0) * u + s;
                    if (GG_FABS(ip->gv[(size_t)j * nu + a]) > big) {
                        big = GG_FABS(ip->gv[(size_t)j * nu + a]);
                    }
                }
            }
        } else {
            memset(ip->mun, 0, (size_t)n * sizeof(gpcgen_real));
        }
        if (j > N0) {
            gpcgen_real *ry = ip->ry + (size_t)j * ny;
            int a, b;
            gpcgen_ipm_output_residual(ip, r, j, ry); /* kept for this point's Newton steps */
            /* (Qy Cs)^T ry = Cs^T (Qy^T ry) */
            for (a = 0; a < ny; ++a) {
                gpcgen_real s = GG_R(0.0);
                for (b = 0; b < ny; ++b) {
                    s += r->Qy[b + (size_t)a * ny] * ry[b];
                }
                ip->tmp[a] = s;
            }
            for (a = 0; a < n; ++a) {
                gpcgen_real s = GG_R(0.0);
                for (q = 0; q < ny; ++q) {
                    s += r->Cs[q + (size_t)a * ny] * ip->tmp[q];
                }
                ip->mun[a] += GG_R(-2.0) * s;
            }
        }
        t = ip->mu;
        ip->mu = ip->mun;
        ip->mun = t;
    }
    return big;
}

static gpcgen_real step_length(int m, const gpcgen_real *x, const gpcgen_real *dx)
{
    gpcgen_real a = GG_R(1.0);
    int i;
    for (i = 0; i < m; ++i) {
        if (dx[i] < GG_R(0.0) && -x[i] / dx[i] < a) {
            a = -x[i] / dx[i];
        }
    }
    return a;
}

/* The step for tau (per row in tg): dv, dxs, and the inequality slacks' dt = -r_p - G dv. 1 on a
 * zero pivot. */
static int step(gpcgen_ipm *ip, const gpcgen_ric *r, const gpcgen_real *Wp, const gpcgen_real *taup,
                const gpcgen_real *signp, gpcgen_real *dt)
{
    int i;
    if (ip->ns > 0 ? gpcgen_ipm_newton_soft(ip, r) : newton(ip, r, Wp, taup, signp)) {
        return 1;
    }
    gpcgen_ipm_state_inputs(ip, ip->dv, NULL, ip->dxu);
    gpcgen_ipm_values(ip, ip->dv, ip->dxu, ip->dxs, ip->ds, ip->gx);
    for (i = 0; i < ip->m; ++i) {
        dt[i] = -ip->rp[i] - ip->gx[i];
    }
    return 0;
}

/* The cold start (Nocedal and Wright, section 16.6): an affine step from t = lambda = 1, shifted
 * into the positive orthant. 1 when the step breaks (no pivot is zero after gpcgen_ric_factor:
 * rounding only). */
static int cold_start(gpcgen_ipm *ip, const gpcgen_ipm_problem *pb)
{
    const int m = ip->m;
    int i;
    for (i = 0; i < m; ++i) {
        ip->t[i] = ip->lam[i] = GG_R(1.0);
        ip->rp[i] = ip->gx[i] + ip->t[i] - ip->h[i];
        ip->tg[i] = -ip->rp[i];
    }
    gpcgen_ipm_weights(ip);
    if (ip->ns > 0) {
        gpcgen_ipm_factor_soft(ip, pb->r);
    } else {
        factor(ip, pb->r, pb->Wp);
    }
    for (i = ip->N0 + 1; i <= ip->N; ++i) { /* the point's output residuals, for the step */
        gpcgen_ipm_output_residual(ip, pb->r, i, ip->ry + (size_t)i * ip->ny);
    }
    if (step(ip, pb->r, pb->Wp, pb->taup, pb->signp, ip->dt)) {
        return 1;
    }
    for (i = 0; i < m; ++i) {
        const gpcgen_real dl = -ip->lam[i] - ip->lam[i] * ip->dt[i] / ip->t[i];
        ip->t[i] = gg_max(GG_R(1.0), GG_FABS(ip->t[i] + ip->dt[i]));
        ip->lam[i] = gg_max(GG_R(1.0), GG_FABS(ip->lam[i] + dl));
    }
    return 0;
}

/* The hard rows' forces G^T lambda on v (added to gv) and the scale of the dual residual
 * max_j,l sum |lambda| of stage j's rows on input l. */
static gpcgen_real hard_forces(gpcgen_ipm *ip)
{
    const int nu = ip->nu, Nu = ip->Nu;
    gpcgen_real dscale = GG_R(0.0), sum;
    int i, j;
    /* the stage state's u(k+j-1) of a row at stage j is v_{j-1} (absolute) or u(k-1) plus all
     * v_{i<j} (incremental): its force goes to v_{j-1}, or is summed from the last stage back */
    memset(ip->tmp, 0, (size_t)nu * sizeof(gpcgen_real));
    for (j = Nu - 1; j >= 0; --j) {
        int l;
        for (l = 0; l < nu && ip->incremental; ++l) {
            ip->gv[(size_t)j * nu + l] += ip->tmp[l];
        }
        for (i = ip->first[j]; i < ip->first[j + 1]; ++i) {
            const gpcgen_real f = ip->sd[i] * ip->lam[i];
            if (ip->ck[i] != 0) {
                continue;
            }
            ip->gv[(size_t)j * nu + (size_t)ip->cl[i]] += f;
            if (ip->cb[i] != 0) {
                if (ip->incremental) {
                    ip->tmp[ip->cl[i]] += (gpcgen_real)ip->cb[i] * f;
                } else if (j > 0) {
                    ip->gv[(size_t)(j - 1) * nu + (size_t)ip->cl[i]] += (gpcgen_real)ip->cb[i] * f;
                }
            }
        }
    }
    for (j = 0; j < Nu; ++j) { /* per stage and input: the sum of |lambda| of its rows */
        int l, e;
        for (l = 0; l < nu; ++l) {
            sum = GG_R(0.0);
            for (e = ip->first[j]; e < ip->first[j + 1]; ++e) {
                sum += ip->ck[e] == 0 && ip->cl[e] == l ? ip->lam[e] : GG_R(0.0);
            }
            dscale = gg_max(dscale, sum);
        }
    }
    return dscale;
}

/* The merit of the point: the largest of the scaled primal residual r_p = G v + t - h (into rp),
 * the dual residual grad Phi + G^T lambda over max |G_j|^T |lambda_j| and the complementarity;
 * into *pc the larger of the primal residual and the complementarity alone. */
static gpcgen_real merit_of(gpcgen_ipm *ip, const gpcgen_ric *r, gpcgen_real *pc)
{
    const int m = ip->m, nv = ip->Nu * ip->nu;
    gpcgen_real pmax = GG_R(0.0), dmax = GG_R(0.0), cmax = GG_R(0.0), dscale, gmax;
    int i;
    gpcgen_ipm_values(ip, ip->v, ip->xu, ip->xs, ip->s, ip->gx);
    input_residuals(ip, r);
    gmax = gradient(ip, r);
    dscale = hard_forces(ip);
    dscale = gg_max(dscale, gmax);
    if (ip->ns > 0) { /* the soft rows' forces and the slacks' residuals */
        dscale = gg_max(dscale, gpcgen_ipm_soft_forces(ip, r));
        for (i = 0; i < ip->ns; ++i) {
            dmax = gg_max(dmax, GG_FABS(ip->gs[i]));
        }
    }
    for (i = 0; i < m; ++i) {
        ip->rp[i] = ip->gx[i] + ip->t[i] - ip->h[i];
        pmax = gg_max(pmax, GG_FABS(ip->rp[i]) / (GG_R(1.0) + GG_FABS(ip->h[i])));
        {
            const gpcgen_real ct = ip->t[i] / (GG_R(1.0) + GG_FABS(ip->h[i]));
            const gpcgen_real cl = ip->lam[i] / (GG_R(1.0) + dscale);
            cmax = gg_max(cmax, ct < cl ? ct : cl);
        }
    }
    for (i = 0; i < nv; ++i) {
        dmax = gg_max(dmax, GG_FABS(ip->gv[i]));
    }
    *pc = gg_max(pmax, cmax);
    return gg_max(gg_max(pmax, dmax / (GG_R(1.0) + dscale)), cmax);
}

/* One predictor-corrector iteration from the point (rp of merit_of): the new weights and arrays,
 * the affine step, the centring, the corrected step, the step to the fraction of the boundary.
 * 1 when a step breaks (rounding). */
static int iterate(gpcgen_ipm *ip, const gpcgen_ipm_problem *pb, const gpcgen_real *xu0)
{
    const gpcgen_ric *r = pb->r;
    const int m = ip->m, nv = ip->Nu * ip->nu, n = ip->n, N = ip->N;
    gpcgen_real a, mu, sigma, sum;
    int i;
    mu = GG_R(0.0);
    for (i = 0; i < m; ++i) {
        mu += ip->t[i] * ip->lam[i];
    }
    mu /= (gpcgen_real)m;
    gpcgen_ipm_weights(ip);
    if (ip->ns > 0) {
        gpcgen_ipm_factor_soft(ip, r);
    } else {
        factor(ip, r, pb->Wp);
    }
    /* predictor: tau = -r_p */
    for (i = 0; i < m; ++i) {
        ip->tg[i] = -ip->rp[i];
    }
    if (step(ip, r, pb->Wp, pb->taup, pb->signp, ip->dta)) {
        return 1;
    }
    for (i = 0; i < m; ++i) {
        ip->dla[i] = -ip->lam[i] - ip->lam[i] * ip->dta[i] / ip->t[i];
    }
    a = step_length(m, ip->t, ip->dta);
    {
        const gpcgen_real b = step_length(m, ip->lam, ip->dla);
        a = a < b ? a : b;
    }
    sum = GG_R(0.0);
    for (i = 0; i < m; ++i) {
        sum += (ip->t[i] + a * ip->dta[i]) * (ip->lam[i] + a * ip->dla[i]);
    }
    sigma = sum / (gpcgen_real)m / mu;
    sigma = sigma * sigma * sigma;
    /* corrector: r_c = t lambda + dt_a dlambda_a - sigma mu, tau = -r_p - t + r_c / lambda */
    for (i = 0; i < m; ++i) {
        ip->dl[i] = ip->t[i] * ip->lam[i] + ip->dta[i] * ip->dla[i] - sigma * mu;
        ip->tg[i] = -ip->rp[i] - ip->t[i] + ip->dl[i] / ip->lam[i];
    }
    if (step(ip, r, pb->Wp, pb->taup, pb->signp, ip->dt)) {
        return 1;
    }
    for (i = 0; i < m; ++i) {
        ip->dl[i] = (-ip->dl[i] - ip->lam[i] * ip->dt[i]) / ip->t[i];
    }
    a = step_length(m, ip->t, ip->dt);
    {
        const gpcgen_real b = step_length(m, ip->lam, ip->dl);
        a = a < b ? a : b;
    }
    a = GG_IPM_STEP_FRACTION * a;
    if (a > GG_R(1.0)) {
        a = GG_R(1.0);
    }
    for (i = 0; i < nv; ++i) {
        ip->v[i] += a * ip->dv[i];
    }
    for (i = 0; i < (N + 1) * n; ++i) {
        ip->xs[i] += a * ip->dxs[i];
    }
    for (i = 0; i < ip->ns; ++i) {
        ip->s[i] += a * ip->ds[i];
    }
    for (i = 0; i < m; ++i) {
        ip->t[i] += a * ip->dt[i];
        ip->lam[i] += a * ip->dl[i];
    }
    gpcgen_ipm_state_inputs(ip, ip->v, xu0, ip->xu);
    return 0;
}

/* The point, the stage states from [X; u(k-1)] under v, into xs */
static void start_states(gpcgen_ipm *ip, const gpcgen_ipm_problem *pb, const gpcgen_real *xu0)
{
    memcpy(ip->xs, pb->X, (size_t)ip->nx * sizeof(gpcgen_real));
    memcpy(ip->xs + ip->nx, xu0, (size_t)ip->nu * sizeof(gpcgen_real));
    simulate(ip, pb->r, ip->v, ip->xs);
}

/* Keep the point as the best iterate so far (or, restore = 1, return to it). */
static void best_point(gpcgen_ipm *ip, int restore)
{
    const size_t nv = (size_t)ip->Nu * ip->nu, m = (size_t)ip->m, ns = (size_t)ip->ns;
    const size_t R = sizeof(gpcgen_real);
    if (restore) {
        memcpy(ip->v, ip->bv, nv * R);
        memcpy(ip->t, ip->bt, m * R);
        memcpy(ip->lam, ip->bl, m * R);
        memcpy(ip->s, ip->bs, ns * R);
    } else {
        memcpy(ip->bv, ip->v, nv * R);
        memcpy(ip->bt, ip->t, m * R);
        memcpy(ip->bl, ip->lam, m * R);
        memcpy(ip->bs, ip->s, ns * R);
    }
}

/* The criterion at the iterate (eq 9): ||Qu v_j||^2 and the output rows */
static gpcgen_real criterion(gpcgen_ipm *ip, const gpcgen_ric *r)
{
    const int nv = ip->Nu * ip->nu;
    gpcgen_real sum = GG_R(0.0);
    int j;
    input_residuals(ip, r);
    sum += gpcgen_la_sumsq(nv, ip->ru);
    for (j = ip->N0 + 1; j <= ip->N; ++j) {
        gpcgen_real *ry = ip->ry + (size_t)j * ip->ny;
        gpcgen_ipm_output_residual(ip, r, j, ry);
        sum += gpcgen_la_sumsq(ip->ny, ry);
    }
    return sum;
}

gpcgen_qp_status gpcgen_ipm_solve(gpcgen_ipm *ip, const gpcgen_ipm_problem *pb, gpcgen_real *z,
                                  gpcgen_ipm_result *out)
{
    const int nu = ip->nu, nx = ip->nx, Nu = ip->Nu;
    const int nv = Nu * nu, max_iter = pb->max_iter;
    gpcgen_qp_status status = GPCGEN_QP_MAX_ITER;
    gpcgen_real best = GG_INF, pc;
    int m, i, it, best_it = 0, stalled = 0;
    const gpcgen_real *xu0;

    out->iterations = 0;
    out->active = 0;
    ip->ran = 0;
    ip->soft = ip->ns > 0 ? pb->soft : NULL;
    if (ip->ns > 0) {
        memset(ip->s, 0, (size_t)ip->ns * sizeof(gpcgen_real));
    }
    gpcgen_ipm_rows(ip, pb);
    m = ip->m;
    xu0 = ip->incremental ? pb->X + nx : pb->base;
    /* the point: the unconstrained sequence and its stage states from [X; u(k-1)] */
    memcpy(ip->v, z, (size_t)nv * sizeof(gpcgen_real));
    start_states(ip, pb, xu0);
    gpcgen_ipm_state_inputs(ip, ip->v, xu0, ip->xu);
    gpcgen_ipm_values(ip, ip->v, ip->xu, ip->xs, ip->s, ip->gx); /* the slacks at zero */
    for (i = 0; i < m; ++i) {
        if (!(ip->gx[i] <= ip->h[i])) {
            break;
        }
    }
    if (i == m) { /* the unconstrained sequence meets every bound */
        return GPCGEN_QP_OPTIMAL;
    }
    ip->ran = 1;
    input_residuals(ip, pb->r);
    if (ip->warm) {
        gpcgen_ipm_warm_start(ip);
    } else if (cold_start(ip, pb)) {
        return GPCGEN_QP_MAX_ITER;
    }
    for (it = 1; it <= max_iter; ++it) {
        const gpcgen_real merit = merit_of(ip, pb->r, &pc);
        if (!isfinite(merit)) { /* the barrier weights overflowed: the best iterate, if any */
            stalled = best < GG_INF;
            break;
        }
        if (merit <= GG_R(GG_IPM_TOL)) {
            status = GPCGEN_QP_OPTIMAL;
            it -= 1;
            break;
        }
        if (merit < best) {
            best = merit;
            best_it = it - 1;
            best_point(ip, 0);
        } else if (best <= GG_R(GG_IPM_TOL_STALL)) { /* rounding stops the progress: the best iterate */
            stalled = 1;
            status = GPCGEN_QP_OPTIMAL;
            break;
        } else if (pc <= GG_R(GG_IPM_TOL)) {
            /* only the dual residual is left, above TOL_STALL, and it stopped falling: the rounding
             * of the gradient over a long horizon; the iterations would only shrink t and grow the
             * weights lambda / t until they overflow. The best iterate, not solved to TOL_STALL. */
            stalled = 1;
            break;
        }
        if (iterate(ip, pb, xu0)) {
            break;
        }
    }
    if (it > max_iter) {
        it = max_iter;
    }
    if (stalled) {
        best_point(ip, 1);
        it = best_it;
        start_states(ip, pb, xu0);
    }
    out->iterations = it;
    for (i = 0; i < m; ++i) {
        out->active += ip->ck[i] != 2 && ip->lam[i] > ip->t[i]; /* not the slacks' s >= 0 */
    }
    memcpy(z, ip->v, (size_t)nv * sizeof(gpcgen_real));
    out->cost = criterion(ip, pb->r);
    return status;
}
