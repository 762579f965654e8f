/*
 * bounds.c - the bounds of the loop: hard bounds on u and du over the Nu moves, soft bounds on
 * z = Cz X over the criterion steps (docs/solvers.md sections 4-5; controllers/gpc/bounds.py is the
 * numpy twin of the condensed formulation).
 *
 * The settings' bounds are checked and copied once (gpcgen_bounds_setup). The condensed solver's
 * formulation lives here: its constraint rows over the unknowns [moves in the stack's column
 * order | slacks], none of them stored (the hard rows by their structure, the soft rows from the
 * Markov parameters of z of each preparation), the feasibility check A x of the unconstrained
 * solution, the active-set method (qp.c) on the rows as bounds_rows.c gives them (A x, one
 * least-distance row R^-T a_i, R^-1 x on the prepared factor's profile storage, or on R_1^-1 once
 * a step has made it), and the objective at its solution;
 * the memory of the rows is O(N nz nu + mq) per preparation (docs/solvers.md section 6). The Riccati
 * solver's bounds go to its interior-point method (ipm.c) with the z offsets of the affine term.
 * Either way the first move is projected onto the first step's hard bounds.
 *
 * Rows of the condensed formulation: du(k+j)[l] at j nu + l, then u(k+j)[l] at n + j nu + l; then
 * (N - N0) nlo lower soft rows, (N - N0) nhi upper soft rows and the ns rows s >= 0. Columns in
 * the stack's order, decision (j, l) at (Nu - 1 - j) nu + l, then the slacks: one per finite
 * z_min entry (zlo), then per finite z_max entry (zhi).
 */
#include <math.h>
#include <string.h>

#include "gpcgen_internal.h"

/* ---- workspace (the library's arena, gpcgen_take) ------------------------------------------ */

/* The arrays of the bounds (b->ipm: the Riccati solver's, else the condensed formulation's), for
 * at most 2 nz slacks and 2 (N - N0) nz soft rows; with c->base NULL only the size. */
static void carve(gpcgen_bounds *b, gpcgen_arena *c)
{
    const size_t nx = (size_t)b->nx, nu = (size_t)b->nu, N = (size_t)b->N, nz = (size_t)b->nzmax;
    const size_t nv = (size_t)b->Nu * nu + 2 * nz;
    const size_t mq = 2 * (size_t)b->Nu * nu + 2 * (size_t)(b->N - b->N0) * nz + 2 * nz;
    b->u_min = TAKE_D(c, nu);
    b->u_max = TAKE_D(c, nu);
    b->du_min = TAKE_D(c, nu);
    b->du_max = TAKE_D(c, nu);
    b->us_min = TAKE_D(c, nu);
    b->us_max = TAKE_D(c, nu);
    b->uo_min = TAKE_D(c, nu);
    b->uo_max = TAKE_D(c, nu);
    b->dz = TAKE_D(c, nu);
    if (b->ipm) {
        b->ipm_work = gpcgen_take(c, gpcgen_ipm_worksize(b->nx, b->nu, b->ny, b->N, b->Nu, b->nzmax));
        if (nz > 0) { /* the soft bounds and the z offsets of the stage rows */
            b->zlo = TAKE_I(c, nz);
            b->zhi = TAKE_I(c, nz);
            b->Cz = TAKE_D(c, nz * nx);
            b->Dz = TAKE_D(c, nz * nu);
            b->zmap = TAKE_D(c, nu * nx);
            b->zprobe = TAKE_D(c, nx);
            b->z_min = TAKE_D(c, nz);
            b->z_max = TAKE_D(c, nz);
            b->rho = TAKE_D(c, 2 * nz);
            b->cslack = TAKE_D(c, 2 * nz);
            b->fz = TAKE_D(c, N * nz);
            b->xs = TAKE_D(c, nx);
            b->xsn = TAKE_D(c, nx);
        }
        return;
    }
    b->zlo = TAKE_I(c, nz + 1);
    b->zhi = TAKE_I(c, nz + 1);
    b->Cz = TAKE_D(c, nz * nx);
    b->Dz = TAKE_D(c, nz * nu);
    b->zmap = TAKE_D(c, nu * nx);
    b->zprobe = TAKE_D(c, nx);
    b->z_min = TAKE_D(c, nz);
    b->z_max = TAKE_D(c, nz);
    b->rho = TAKE_D(c, 2 * nz);
    b->cslack = TAKE_D(c, 2 * nz);
    b->Tz = TAKE_D(c, nz * nx);
    b->Tzn = TAKE_D(c, nz * nx);
    b->fz = TAKE_D(c, N * nz);
    b->xs = TAKE_D(c, nx);
    b->xsn = TAKE_D(c, nx);
    b->lo = TAKE_D(c, mq);
    b->hi = TAKE_D(c, mq);
    b->xq = TAKE_D(c, nv);
    b->cext = TAKE_D(c, nv);
    b->Az = TAKE_D(c, mq);
    {
        const size_t cap = b->qp_cap > 0 && (size_t)b->qp_cap < nv ? (size_t)b->qp_cap : nv;
        b->qp_spare_T = cap * (cap + 1) / 2 <= b->spare; /* always without soft bounds: the factor
                                                              holds R_1, n (n + 1) / 2 reals */
        b->qp_work = gpcgen_take(c, gpcgen_qp_worksize_cap((int)nv, (int)mq, (int)cap, !b->qp_spare_T));
        b->inv_at = b->qp_spare_T ? cap * (cap + 1) / 2 : 0;
        b->inv_fits = b->inv_at + (size_t)b->n * ((size_t)b->n + 3) / 2 <= b->spare;
    }
}

static void set_dims(gpcgen_bounds *b, int nx, int nu, int ny, int N, int Nu, int N0, int incremental,
                     int nz, int ipm, int qp_cap, size_t spare)
{
    memset(b, 0, sizeof(*b));
    b->nx = nx;
    b->nu = nu;
    b->ny = ny;
    b->N = N;
    b->Nu = Nu;
    b->N0 = N0;
    b->incremental = incremental;
    b->nzmax = nz;
    b->ipm = ipm;
    b->n = Nu * nu;
    b->qp_cap = qp_cap; /* 0: the unknowns */
    b->spare = ipm ? 0 : spare;
}

size_t gpcgen_bounds_worksize(int nx, int nu, int ny, int N, int Nu, int N0, int incremental, int nz,
                              int ipm, int qp_cap, size_t spare)
{
    gpcgen_bounds b;
    gpcgen_arena c;
    set_dims(&b, nx, nu, ny, N, Nu, N0, incremental, nz, ipm, qp_cap, spare);
    c.base = NULL;
    c.used = 0;
    carve(&b, &c);
    return (c.used + (GG_ALIGN - 1)) & ~(size_t)(GG_ALIGN - 1);
}

void gpcgen_bounds_init(gpcgen_bounds *b, void *mem, int nx, int nu, int ny, int N, int Nu, int N0,
                        int incremental, int nz, int ipm, int qp_cap, size_t spare)
{
    gpcgen_arena c;
    set_dims(b, nx, nu, ny, N, Nu, N0, incremental, nz, ipm, qp_cap, spare);
    c.base = (char *)mem;
    c.used = 0;
    carve(b, &c);
}

/* One preparation's rows (the interior-point method keeps its start in its own work: only the
 * soft rows' state map); with c->base NULL only the size. */
static void carve_rows(gpcgen_bounds_rows *rows, gpcgen_arena *c, int nx, int nu, int N, int Nu, int N0, int nz,
                       int ipm)
{
    const size_t n = (size_t)Nu * (size_t)nu, z = (size_t)nz;
    const size_t mq = 2 * n + 2 * (size_t)(N - N0) * z + 2 * z;
    memset(rows, 0, sizeof(*rows));
    if (nz > 0) {
        rows->Cz = TAKE_D(c, z * (size_t)nx);
    }
    if (!ipm) {
        if (nz > 0) { /* the soft rows' Markov parameters and step response */
            rows->Hz = TAKE_D(c, (size_t)N * z * (size_t)nu);
            rows->Hs = TAKE_D(c, (size_t)N * z * (size_t)nu);
        }
        rows->working = TAKE_I(c, mq);
    }
}

size_t gpcgen_bounds_rows_worksize(int nx, int nu, int N, int Nu, int N0, int nz, int ipm)
{
    gpcgen_bounds_rows rows;
    gpcgen_arena c;
    c.base = NULL;
    c.used = 0;
    carve_rows(&rows, &c, nx, nu, N, Nu, N0, nz, ipm);
    return (c.used + (GG_ALIGN - 1)) & ~(size_t)(GG_ALIGN - 1);
}

void gpcgen_bounds_rows_init(gpcgen_bounds_rows *rows, void *mem, int nx, int nu, int N, int Nu, int N0, int nz,
                             int ipm)
{
    gpcgen_arena c;
    c.base = (char *)mem;
    c.used = 0;
    carve_rows(rows, &c, nx, nu, N, Nu, N0, nz, ipm);
}

void gpcgen_bounds_rows_cz(const gpcgen_bounds *b, gpcgen_bounds_rows *rows)
{
    const int nx = b->nx, nu = b->nu, nz = b->nz;
    int l, c;
    if (nz == 0) {
        return;
    }
    memcpy(rows->Cz, b->Cz, (size_t)nz * nx * sizeof(gpcgen_real));
    if (b->z_output_offset) {
        for (c = 0; c < nx; ++c) {
            for (l = 0; l < nu; ++l) {
                rows->Cz[l + (size_t)c * nz] += b->zmap[l + (size_t)c * nu];
            }
        }
    }
}

/* ---- the settings ---------------------------------------------------------------------------- */

void gpcgen_bounds_offset(gpcgen_bounds *b, const gpcgen_real *v0)
{
    int l;
    if (!b->has_uo) {
        return;
    }
    for (l = 0; l < b->nu; ++l) {
        const gpcgen_real v = v0 != NULL ? v0[l] : GG_R(0.0);
        const gpcgen_real oa = b->uo_min[l] - v, ob = b->uo_max[l] - v; /* +-inf stay infinite */
        gpcgen_real lo = b->us_min[l] > oa ? b->us_min[l] : oa;
        gpcgen_real hi = b->us_max[l] < ob ? b->us_max[l] : ob;
        if (lo > hi) { /* no common point: the u_out interval's point nearest [u_min, u_max] */
            lo = hi = b->us_min[l] > ob ? ob : oa;
        }
        b->u_min[l] = lo;
        b->u_max[l] = hi;
    }
}

gpcgen_status gpcgen_bounds_none(const gpcgen_settings *s)
{
    const int any = s->u_min != NULL || s->u_max != NULL || s->du_min != NULL || s->du_max != NULL
                    || s->u_out_min != NULL || s->u_out_max != NULL;
    const int soft = s->z_min != NULL || s->z_max != NULL || s->z_applied != 0 || s->z_output_offset != 0;
    return any || soft || s->Cz != NULL || s->Dz != NULL ? GPCGEN_ERR_BOUNDS : GPCGEN_OK;
}

/* 1 if v is a usable lower (upper = 0) or upper (upper = 1) bound: not NaN, not the infinity on
 * the wrong side */
static int bound_ok(gpcgen_real v, int upper)
{
    if (isnan(v)) {
        return 0;
    }
    return upper ? v != -GG_INF : v != GG_INF;
}

/* The soft output bounds of the settings: nz outputs z = Cz X + Dz u (Cz NULL: C, nz = ny; Dz
 * NULL: none), the slacks' outputs and their penalty rows. */
static gpcgen_status setup_soft(gpcgen_bounds *b, const gpcgen_settings *s, const gpcgen_real *C)
{
    const int nz = b->nzmax, nx = b->nx;
    const int soft = s->z_min != NULL || s->z_max != NULL;
    int l, a;
    if ((soft && nz < 1) || (!soft && (nz > 0 || s->Cz != NULL || s->Dz != NULL))
        || (s->Cz == NULL && soft && nz != b->ny)) {
        return GPCGEN_ERR_DIMENSIONS;
    }
    b->nz = soft ? nz : 0;
    b->nlo = b->nhi = 0;
    for (l = 0; l < b->nz; ++l) {
        const gpcgen_real a0 = s->z_min != NULL ? s->z_min[l] : -GG_INF;
        const gpcgen_real b0 = s->z_max != NULL ? s->z_max[l] : GG_INF;
        const gpcgen_real w = s->soft_weight != NULL ? s->soft_weight[l] : GG_R(1e6);
        if (!bound_ok(a0, 0) || !bound_ok(b0, 1) || a0 > b0) {
            return GPCGEN_ERR_BOUNDS;
        }
        if (!(isfinite(w) && w > GG_R(0.0))) {
            return GPCGEN_ERR_SETTINGS;
        }
        b->z_min[l] = a0;
        b->z_max[l] = b0;
        if (isfinite(a0)) {
            b->zlo[b->nlo++] = l;
        }
        if (isfinite(b0)) {
            b->zhi[b->nhi++] = l;
        }
    }
    if (b->nz > 0) {
        const gpcgen_real *Cz = s->Cz != NULL ? s->Cz : C;
        if (!gpcgen_la_finite(b->nz * nx, Cz)) {
            return GPCGEN_ERR_SETTINGS;
        }
        memcpy(b->Cz, Cz, (size_t)b->nz * nx * sizeof(gpcgen_real));
        if (s->Dz != NULL && !gpcgen_la_finite(b->nz * b->nu, s->Dz)) {
            return GPCGEN_ERR_SETTINGS;
        }
        if (s->Dz != NULL) {
            memcpy(b->Dz, s->Dz, (size_t)b->nz * b->nu * sizeof(gpcgen_real));
        } else {
            memset(b->Dz, 0, (size_t)b->nz * b->nu * sizeof(gpcgen_real));
        }
    }
    b->has_dz = b->nz > 0 && s->Dz != NULL;
    b->ns = b->nlo + b->nhi;
    /* slack s of output l costs w s + w / s_ref s^2, s_ref = 100 scale_l (docs/solvers.md) */
    for (a = 0; a < b->ns; ++a) {
        const int lz = a < b->nlo ? b->zlo[a] : b->zhi[a - b->nlo];
        const gpcgen_real lo0 = b->z_min[lz], hi0 = b->z_max[lz];
        const gpcgen_real w = s->soft_weight != NULL ? s->soft_weight[lz] : GG_R(1e6);
        gpcgen_real scale = 0.0;
        if (isfinite(lo0) && GG_FABS(lo0) > scale) scale = GG_FABS(lo0);
        if (isfinite(hi0) && GG_FABS(hi0) > scale) scale = GG_FABS(hi0);
        if (isfinite(lo0) && isfinite(hi0) && GG_FABS(hi0 - lo0) > scale) {
            scale = GG_FABS(hi0 - lo0);
        }
        if (scale == GG_R(0.0)) scale = GG_R(1.0);
        b->rho[a] = GG_SQRT(w / (GG_R(100.0) * scale));
        b->cslack[a] = -w / (GG_R(2.0) * b->rho[a]);
    }
    return GPCGEN_OK;
}

gpcgen_status gpcgen_bounds_setup(gpcgen_bounds *b, const gpcgen_settings *s, const gpcgen_real *C)
{
    const int nu = b->nu, n = b->n, steps = b->N - b->N0;
    gpcgen_status st;
    int l;
    st = setup_soft(b, s, C);
    if (st != GPCGEN_OK) {
        return st;
    }
    b->nv = n + b->ns;
    b->mq = 2 * n + steps * b->ns + b->ns;
    if (s->qp_max_iter < 1) {
        return GPCGEN_ERR_SETTINGS;
    }
    b->qp_max_iter = s->qp_max_iter;
    if (s->z_applied != 0 && (s->z_applied != 1 || !b->incremental || b->ns == 0)) {
        return GPCGEN_ERR_SETTINGS; /* a flag, for the incremental loop's soft bounds only */
    }
    b->z_applied = s->z_applied;
    if (s->z_output_offset != 0 && (s->z_output_offset != 1 || b->ns == 0 || b->nz < nu)) {
        return GPCGEN_ERR_SETTINGS; /* a flag, for soft rows whose first nu are the offset's */
    }
    b->z_output_offset = s->z_output_offset;
    b->has_u = b->has_du = b->has_uo = 0;
    for (l = 0; l < nu; ++l) {
        const gpcgen_real a = s->u_min != NULL ? s->u_min[l] : -GG_INF;
        const gpcgen_real bu = s->u_max != NULL ? s->u_max[l] : GG_INF;
        const gpcgen_real c = s->du_min != NULL ? s->du_min[l] : -GG_INF;
        const gpcgen_real d = s->du_max != NULL ? s->du_max[l] : GG_INF;
        const gpcgen_real oa = s->u_out_min != NULL ? s->u_out_min[l] : -GG_INF;
        const gpcgen_real ob = s->u_out_max != NULL ? s->u_out_max[l] : GG_INF;
        if (!bound_ok(a, 0) || !bound_ok(bu, 1) || !bound_ok(c, 0) || !bound_ok(d, 1) || a > bu
            || c > GG_R(0.0) || d < GG_R(0.0) || !bound_ok(oa, 0) || !bound_ok(ob, 1) || oa > ob) {
            return GPCGEN_ERR_BOUNDS;
        }
        b->u_min[l] = b->us_min[l] = a;
        b->u_max[l] = b->us_max[l] = bu;
        b->uo_min[l] = oa;
        b->uo_max[l] = ob;
        b->du_min[l] = c;
        b->du_max[l] = d;
        b->has_uo |= isfinite(oa) || isfinite(ob);
        b->has_u |= isfinite(a) || isfinite(bu) || isfinite(oa) || isfinite(ob);
        b->has_du |= isfinite(c) || isfinite(d);
    }
    if (b->ipm) { /* the stage rows of the bounds are made per solve */
        gpcgen_ipm_init(&b->ipm_state, b->ipm_work, b->nx, nu, b->ny, b->N, b->Nu, b->N0, b->incremental,
                        b->ns);
        return GPCGEN_OK;
    }
    if (b->qp_cap > b->nv || b->qp_cap == 0) { /* 0: the unknowns; no more can be independent */
        b->qp_cap = b->nv;
    }
    gpcgen_qp_init_cap(&b->qp, b->qp_work, b->nv, b->mq, b->qp_cap, !b->qp_spare_T);
    return GPCGEN_OK;
}

/* ---- the condensed rows of a preparation ----------------------------------------------------- */

void gpcgen_bounds_cold(const gpcgen_bounds *b, gpcgen_bounds_rows *rows)
{
    int r;
    memset(rows->working, 0, (size_t)(b->mq - b->ns) * sizeof(int));
    for (r = b->mq - b->ns; r < b->mq; ++r) { /* the slacks at their bound s = 0 (dual feasible: soft_weight > 0) */
        rows->working[r] = -1;
    }
    rows->warm = rows->shift = 0;
}

/* The soft rows of z = Cz X + Dz u over the criterion steps as functions of the moves, kept as
 * the Markov parameters Hz_i = Cz A^i B of the preparation and their step response Hs_i (sum of
 * Hz_0..Hz_i); block (i, j) of the rows is soft_block (the rows are made from them on demand,
 * never stored). */
static void soft_markov(gpcgen_bounds *b, const gpcgen_real *Cz, const gpcgen_real *Am, const gpcgen_real *Bm,
                        gpcgen_bounds_rows *rows)
{
    const int nx = b->nx, nu = b->nu, N = b->N, nz = b->nz;
    const size_t blk = (size_t)nz * nu;
    gpcgen_real *T = b->Tz, *Tn = b->Tzn, *t;
    size_t q;
    int i;
    memcpy(T, Cz, (size_t)nz * nx * sizeof(gpcgen_real));
    for (i = 0; i < N; ++i) { /* Hz_i = Cz A^i B (nz x nu), T = Cz A^i */
        gpcgen_la_gemm(nz, nu, nx, T, nz, Bm, nx, rows->Hz + (size_t)i * blk, nz, 0);
        gpcgen_la_gemm(nz, nx, nx, T, nz, Am, nx, Tn, nz, 0);
        t = T;
        T = Tn;
        Tn = t;
    }
    for (q = 0; q < blk; ++q) {
        gpcgen_real v = 0.0;
        for (i = 0; i < N; ++i) {
            v += rows->Hz[(size_t)i * blk + q];
            rows->Hs[(size_t)i * blk + q] = v;
        }
    }
    if (b->has_dz) { /* Dz once per preparation, where soft_entry reads it: every Hs_i, and Hz_0 */
        for (q = 0; q < blk; ++q) {
            for (i = 0; i < N; ++i) {
                rows->Hs[(size_t)i * blk + q] += b->Dz[q];
            }
            rows->Hz[q] += b->Dz[q];
        }
    }
}

void gpcgen_bounds_rows_prepare(gpcgen_bounds *b, const gpcgen_real *A, const gpcgen_real *B,
                                gpcgen_bounds_rows *rows)
{
    if (b->ns > 0) {
        soft_markov(b, rows->Cz, A, B, rows);
    }
}

/* ---- one step -------------------------------------------------------------------------------- */

static gpcgen_real clampd(gpcgen_real v, gpcgen_real lo, gpcgen_real hi)
{
    return v < lo ? lo : (v > hi ? hi : v);
}

/* The first move into the first step's hard bounds: the iterate's when the solver stopped early;
 * after a solve, a change of the rounding the solver's tolerance allows (which grows with the
 * data: huge references) so that u(k) always meets the bounds. */
static void project_first(const gpcgen_bounds *b, const gpcgen_real *base, gpcgen_real *z)
{
    int l;
    for (l = 0; l < b->nu; ++l) {
        gpcgen_real mv = isfinite(z[l]) ? z[l] : GG_R(0.0), u;
        if (b->incremental) {
            mv = clampd(mv, b->du_min[l], b->du_max[l]);
            u = clampd(base[l] + mv, b->u_min[l], b->u_max[l]);
            if (b->has_du) {
                u = clampd(u, base[l] + b->du_min[l], base[l] + b->du_max[l]);
            }
            z[l] = u - base[l];
        } else {
            u = clampd(mv, b->u_min[l], b->u_max[l]);
            if (b->has_du) {
                u = clampd(u, base[l] + b->du_min[l], base[l] + b->du_max[l]);
            }
            z[l] = u;
        }
    }
}

/* The free response of z over the horizon into b->fz (N nz): x_{i+1} = A x_i (+ B u) + e from
 * x_0 = X (zero when NULL), u held (none when NULL), z_i = Cz x_{i+1}. */
static void z_free_response(gpcgen_bounds *b, const gpcgen_real *Cz, const gpcgen_bounds_model *cur,
                            const gpcgen_real *X, const gpcgen_real *u)
{
    const int nx = b->nx, nu = b->nu, nz = b->nz, N = b->N;
    gpcgen_real *t;
    int i, k;
    if (X != NULL) {
        memcpy(b->xs, X, (size_t)nx * sizeof(gpcgen_real));
    } else {
        memset(b->xs, 0, (size_t)nx * sizeof(gpcgen_real));
    }
    for (i = 0; i < N; ++i) {
        gpcgen_la_gemm(nx, 1, nx, cur->A, nx, b->xs, nx, b->xsn, nx, 0);
        if (u != NULL) {
            gpcgen_la_gemm(nx, 1, nu, cur->B, nx, u, nu, b->xsn, nx, 1);
        }
        for (k = 0; k < nx; ++k) {
            b->xsn[k] += cur->e[k];
        }
        gpcgen_la_gemm(nz, 1, nx, Cz, nz, b->xsn, nx, b->fz + (size_t)i * nz, nz, 0);
        t = b->xs;
        b->xs = b->xsn;
        b->xsn = t;
    }
}

/* Add Dz u to every step's z in b->fz (nothing without settings.Dz). */
static void add_input_part(gpcgen_bounds *b, const gpcgen_real *u)
{
    int i;
    if (b->has_dz) {
        for (i = 0; i < b->N; ++i) {
            gpcgen_la_gemm(b->nz, 1, b->nu, b->Dz, b->nz, u, b->nu, b->fz + (size_t)i * b->nz, b->nz, 1);
        }
    }
}

/* GPCGEN_ERR_INFEASIBLE_INPUT when u(k-1) = base lies outside [u_min, u_max] by more than the
 * rate bounds can bring back in one step. */
static gpcgen_status reachable(const gpcgen_bounds *b, const gpcgen_real *base)
{
    int l;
    if (b->has_u && b->has_du) {
        for (l = 0; l < b->nu; ++l) {
            const gpcgen_real a = b->u_min[l] > base[l] + b->du_min[l] ? b->u_min[l]
                                                                     : base[l] + b->du_min[l];
            const gpcgen_real c = b->u_max[l] < base[l] + b->du_max[l] ? b->u_max[l]
                                                                     : base[l] + b->du_max[l];
            if (a > c) {
                return GPCGEN_ERR_INFEASIBLE_INPUT;
            }
        }
    }
    return GPCGEN_OK;
}

gpcgen_status gpcgen_bounds_step_riccati(gpcgen_bounds *b, const gpcgen_bounds_model *cur,
                                         const gpcgen_real *X, gpcgen_bounds_rows *rows,
                                         gpcgen_bounds_rows *next, gpcgen_real *z, gpcgen_real *cost,
                                         gpcgen_bounds_result *res)
{
    const gpcgen_real *base = cur->u; /* u(k-1): the model input of the last step */
    gpcgen_ipm_problem pb;
    gpcgen_ipm_result out;
    gpcgen_ipm_soft soft;
    gpcgen_status st = reachable(b, base);
    (void)next;
    if (st != GPCGEN_OK) {
        return st;
    }
    if (b->ns > 0) {
        /* the stage states carry the estimate: the z rows' offsets are the free response of
         * the affine term alone, and with z_applied that of u(k-1) - X[nx:] held (the stage
         * states' input part is the estimate's) */
        int l;
        if (b->incremental) {
            for (l = 0; l < b->nu; ++l) {
                b->dz[l] = base[l] - X[b->nx + l];
            }
        }
        z_free_response(b, rows->Cz, cur, NULL, b->z_applied ? b->dz : NULL);
        if (b->incremental) { /* the stage states' input part against u(k-1) of the hard bounds */
            add_input_part(b, b->dz);
        }
        soft.nz = b->nz;
        soft.nlo = b->nlo;
        soft.nhi = b->nhi;
        soft.zlo = b->zlo;
        soft.zhi = b->zhi;
        soft.Cz = rows->Cz;
        soft.Dz = b->has_dz ? b->Dz : NULL;
        soft.z_min = b->z_min;
        soft.z_max = b->z_max;
        soft.rho = b->rho;
        soft.cslack = b->cslack;
        soft.off = b->fz;
    }
    pb.r = cur->ric;
    pb.Wp = cur->M;
    pb.taup = cur->tau;
    pb.signp = cur->sign;
    pb.u_min = b->u_min;
    pb.u_max = b->u_max;
    pb.du_min = b->du_min;
    pb.du_max = b->du_max;
    pb.has_u = b->has_u;
    pb.has_du = b->has_du;
    pb.soft = b->ns > 0 ? &soft : NULL;
    pb.X = X;
    pb.base = base;
    pb.max_iter = b->qp_max_iter;
    out.cost = 0.0;
    res->status = gpcgen_ipm_solve(&b->ipm_state, &pb, z, &out);
    res->warn = 0;
    if (b->ipm_state.ran) {
        *cost = out.cost;
        res->warn = res->status != GPCGEN_QP_OPTIMAL;
        project_first(b, base, z);
    }
    res->iterations = out.iterations;
    res->active = out.active;
    res->inverse = 0;
    return GPCGEN_OK;
}

/* The rows come in kinds, each a run of blocks of one width: rates and amplitudes (Nu blocks of
 * nu), lower and upper soft rows (N - N0 blocks of nlo, nhi), then the slacks' rows. Block j of a
 * kind (a move, an output step) is the time step of the last step's block j + 1; the last block of
 * each kind (the held move, the last output step) and the slacks' rows keep their own. The four
 * kinds' first rows in first[0..3] (first[4]: the slacks'), their widths in width. */
static void kinds(const gpcgen_bounds *b, int *first, int *width)
{
    const int n = b->n, steps = b->N - b->N0;
    first[0] = 0;
    first[1] = n;
    first[2] = 2 * n;
    first[3] = 2 * n + steps * b->nlo;
    first[4] = b->mq - b->ns;
    width[0] = width[1] = b->nu;
    width[2] = b->nlo;
    width[3] = b->nhi;
}

/* dst = the working set src of the last step a step on (kinds); the cold set stays cold. */
static void ahead(const gpcgen_bounds *b, const int *src, int *dst)
{
    int first[5], width[4], k;
    kinds(b, first, width);
    for (k = 0; k < 4; ++k) {
        const int len = first[k + 1] - first[k], w = width[k];
        if (len > 0) {
            memcpy(dst + first[k], src + first[k] + w, (size_t)(len - w) * sizeof(int));
            memcpy(dst + first[k + 1] - w, src + first[k + 1] - w, (size_t)w * sizeof(int));
        }
    }
    memcpy(dst + first[4], src + first[4], (size_t)b->ns * sizeof(int));
}

/* the entries i < n where a and b differ */
static int misses(const int *a, const int *b, int n)
{
    int i, c = 0;
    for (i = 0; i < n; ++i) {
        c += a[i] != b[i];
    }
    return c;
}

/* Whether the next step starts from the working set `end` that this step's solve ended at a step
 * on: whether `kept`, the set it started from (taken as it was or a step on), read a step on
 * misses fewer rows of end than read as it is (a tie keeps the choice `last`). */
static int shift_predicts(const gpcgen_bounds *b, const int *kept, const int *end, int last)
{
    int first[5], width[4], k, on = 0;
    const int as_is = misses(end, kept, b->mq);
    kinds(b, first, width);
    for (k = 0; k < 4; ++k) {
        const int len = first[k + 1] - first[k], w = width[k];
        if (len > 0) {
            on += misses(end + first[k], kept + first[k] + w, len - w);
            on += misses(end + first[k + 1] - w, kept + first[k + 1] - w, w);
        }
    }
    on += misses(end + first[4], kept + first[4], b->ns);
    return on < as_is || (on == as_is && last);
}

/* The bounds of the condensed rows for the prior u(k-1) = base and the estimate X: lo <= Acon x
 * <= hi. */
static void sides(gpcgen_bounds *b, const gpcgen_real *Cz, const gpcgen_bounds_model *cur, const gpcgen_real *X)
{
    const int nu = b->nu, Nu = b->Nu, n = b->n, m = b->mq;
    const int nx = b->nx, nz = b->nz, N = b->N, N0 = b->N0;
    const int steps = N - N0, inc = b->incremental;
    const gpcgen_real *base = cur->u;
    int j, l, r;
    for (l = 0; l < nu; ++l) { /* the first move's block, then copies of the later moves' */
        b->lo[l] = inc ? b->du_min[l] : b->du_min[l] + base[l];
        b->hi[l] = inc ? b->du_max[l] : b->du_max[l] + base[l];
        b->lo[n + l] = inc ? b->u_min[l] - base[l] : b->u_min[l];
        b->hi[n + l] = inc ? b->u_max[l] - base[l] : b->u_max[l];
    }
    for (j = 1; j < Nu; ++j) {
        memcpy(b->lo + j * nu, b->du_min, (size_t)nu * sizeof(gpcgen_real));
        memcpy(b->hi + j * nu, b->du_max, (size_t)nu * sizeof(gpcgen_real));
        memcpy(b->lo + n + j * nu, b->lo + n, (size_t)nu * sizeof(gpcgen_real));
        memcpy(b->hi + n + j * nu, b->hi + n, (size_t)nu * sizeof(gpcgen_real));
    }
    if (b->ns > 0) {
        /* free response of z: x_{i+1} = A x_i (+ B u(k-1)) + e from the estimate, z = Cz x */
        int i, a;
        z_free_response(b, Cz, cur, X, inc ? (b->z_applied ? base : X + nx) : NULL);
        if (inc) { /* Dz u(k-1) of u(k+i) = u(k-1) + du(k) + ... + du(k+i) */
            add_input_part(b, base);
        }
        for (i = 0; i < steps; ++i) {
            const gpcgen_real *f = b->fz + (size_t)(N0 + i) * nz;
            for (a = 0; a < b->nlo; ++a) {
                r = 2 * n + i * b->nlo + a;
                b->lo[r] = b->z_min[b->zlo[a]] - f[b->zlo[a]];
                b->hi[r] = GG_INF;
            }
            for (a = 0; a < b->nhi; ++a) {
                r = 2 * n + steps * b->nlo + i * b->nhi + a;
                b->lo[r] = -GG_INF;
                b->hi[r] = b->z_max[b->zhi[a]] - f[b->zhi[a]];
            }
        }
        for (a = 0; a < b->ns; ++a) {
            r = m - b->ns + a;
            b->lo[r] = 0.0;
            b->hi[r] = GG_INF;
        }
    }
}

gpcgen_status gpcgen_bounds_step_condensed(gpcgen_bounds *b, const gpcgen_bounds_model *cur,
                                           const gpcgen_real *X, gpcgen_bounds_rows *rows,
                                           gpcgen_bounds_rows *next, gpcgen_real *z, gpcgen_real *cost,
                                           gpcgen_bounds_result *res)
{
    const gpcgen_gpc *g = cur->gpc;
    const int nu = b->nu, Nu = b->Nu, n = b->n, m = b->mq;
    const gpcgen_real *base = cur->u; /* u(k-1): the model input of the last step */
    const gpcgen_real *zp = g->rhs;   /* the unconstrained solution, stack column order */
    int j, l, r, k, feasible = 1, it = 0, active = 0;
    gpcgen_qp_status qs = GPCGEN_QP_OPTIMAL;
    gpcgen_status st = reachable(b, base);
    gpcgen_step_rows sr;
    gpcgen_qp_rows ops;

    res->warn = 0;
    if (st != GPCGEN_OK) {
        return st;
    }
    /* ops.xu stays NULL with slacks: x_u's slack part is c_s / rho, not the checked zero */
    gpcgen_step_rows_init(&sr, &ops, b, rows, cur->M, g->off, b->inv_fits ? cur->spare + b->inv_at : NULL);
    sides(b, rows->Cz, cur, X);
    memcpy(b->xq, zp, (size_t)n * sizeof(gpcgen_real)); /* the slacks at zero */
    memset(b->xq + n, 0, (size_t)b->ns * sizeof(gpcgen_real));
    ops.times(ops.ctx, b->xq, b->Az);
    for (r = 0; r < m; ++r) { /* without a branch per row (a NaN is outside) */
        feasible &= (b->Az[r] >= b->lo[r]) & (b->Az[r] <= b->hi[r]);
    }
    if (feasible) {
        gpcgen_bounds_cold(b, next);
    } else {
        if (b->ns == 0) { /* x_u and A x_u: the unconstrained solution and the check's rows */
            ops.xu = zp;
            ops.Axu = b->Az;
        }
        gpcgen_real c = 0.0;
        if (rows->shift) { /* the last step's final set, a step on or as it is */
            ahead(b, rows->working, next->working);
        } else {
            memcpy(next->working, rows->working, (size_t)m * sizeof(int));
        }
        memcpy(b->cext, g->c1, (size_t)n * sizeof(gpcgen_real));
        memcpy(b->cext + n, b->cslack, (size_t)b->ns * sizeof(gpcgen_real));
        if (b->qp_spare_T) { /* the triangle in the spare state's factor storage, free until the
                                preparation at the end of the step */
            b->qp.T = cur->spare;
        }
        qs = gpcgen_qp_solve_rows(&b->qp, &ops, b->cext, b->lo, b->hi, next->working, b->qp_max_iter, b->xq,
                                  NULL, &it);
        for (j = 0; j < Nu; ++j) {
            for (l = 0; l < nu; ++l) {
                z[j * nu + l] = b->xq[(Nu - 1 - j) * nu + l];
            }
        }
        if (b->ns == 0) { /* J = ||R_1 x - c_1||^2 + ||c_z||^2, R_1 x - c_1 the solver's v */
            c = gpcgen_la_sumsq(n, b->qp.v);
        } else {
            for (r = 0; r < n; ++r) {
                gpcgen_real e = -g->c1[r];
                for (k = r; k < n; ++k) {
                    e += cur->M[g->off[k] + (size_t)r] * b->xq[k];
                }
                c += e * e;
            }
        }
        *cost += c;
        for (r = 0; r < m - b->ns; ++r) { /* the bounds, not the slacks' s >= 0 */
            active += next->working[r] != 0;
        }
        next->shift = rows->warm && shift_predicts(b, rows->working, next->working, rows->shift);
        next->warm = 1;
        res->warn = qs != GPCGEN_QP_OPTIMAL;
        project_first(b, base, z);
    }
    res->iterations = it;
    res->active = active;
    res->inverse = sr.inv != NULL;
    res->status = qs;
    return GPCGEN_OK;
}
