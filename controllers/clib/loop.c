/*
 * loop.c - the controller: memory layout, checks at create, and one sample (gpcgen_step).
 *
 * A sample has two parts. The feedback part uses what was prepared for this sample: the
 * correction with y(k), the free response, right-hand side and back substitution of the GPC,
 * the input, the output offset and the time update to X(k+1|k). The preparation part then
 * makes everything that depends on the model for the next sample, at X(k+1|k): the model
 * functions, the zero-order hold, the Kalman sweeps (warm-started from S(k)) and the GPC
 * factorisation. The numbers are those of the sequence in gpcgen.h; the split means that a
 * step whose input drives the estimate where the model fails (a pose out of reach, a singular
 * input map) fails itself, and that u(k) depends only on the cheap feedback part.
 *
 * Everything a step changes is written into the spare one of two state buffers, and the buffers
 * are swapped only when the whole step has succeeded and its results are finite, so a failed
 * step leaves the controller as it was.
 */
#include <math.h>
#include <stdint.h>
#include <string.h>

#include "gpcgen_internal.h"

/* ---- status ------------------------------------------------------------------------------ */

static const char *const STATUS_NAMES[GPCGEN_STATUS_COUNT] = {
    "GPCGEN_OK",
    "GPCGEN_ERR_NULL_ARGUMENT",
    "GPCGEN_ERR_DIMENSIONS",
    "GPCGEN_ERR_SETTINGS",
    "GPCGEN_ERR_NONFINITE_INPUT",
    "GPCGEN_ERR_MODEL_FAILED",
    "GPCGEN_ERR_MODEL_NONFINITE",
    "GPCGEN_ERR_SINGULAR",
    "GPCGEN_ERR_KALMAN_NOT_CONVERGED",
    "GPCGEN_ERR_NONFINITE_RESULT",
    "GPCGEN_ERR_BOUNDS",
    "GPCGEN_ERR_INFEASIBLE_INPUT",
    "GPCGEN_WARN_QP_NOT_SOLVED",
};

static const char *const STATUS_MESSAGES[GPCGEN_STATUS_COUNT] = {
    "success",
    "a required pointer argument is NULL",
    "dimensions are inconsistent, or do not match the sizes of the model's generated functions",
    "a setting is out of range (Ts, weights, noise factors, Kalman budget or tolerances)",
    "the measurement y or the reference w holds a NaN or an infinity",
    "a model function returned an error code",
    "the model at the current estimate is not finite (a pose out of reach?) or cannot be "
    "discretised",
    "singular factorisation: [Qy G; Qu] has no full column rank (e.g. Qu = 0 with a singular "
    "input map), or the innovation covariance Rv + C P C^T is singular",
    "the square-root Kalman iteration did not converge within kalman_max_iter updates",
    "the step's result is not finite (finite but overflowing inputs)",
    "the bounds contradict each other (u_min > u_max, du_min > 0, du_max < 0, NaN, a lower bound "
    "of +inf or an upper bound of -inf), or bounds were given without dims.constrained",
    "u(k-1) lies outside [u_min, u_max] by more than the rate bounds can bring back in one step",
    "warning, the step is made: the constrained solver stopped at qp_max_iter iterations (or, by "
    "rounding, without a feasible step); u(k) is its first move projected onto the hard bounds",
};

/* The index of a status in the tables, or -1 out of range. Through a long: with -fshort-enums
 * the enum may be an unsigned char, for which a test "< 0" on the enum itself would be dead. */
static int status_index(gpcgen_status status)
{
    const long code = (long)status;
    return code < 0 || code >= (long)GPCGEN_STATUS_COUNT ? -1 : (int)code;
}

const char *gpcgen_status_name(gpcgen_status status)
{
    const int i = status_index(status);
    return i < 0 ? "GPCGEN_STATUS_UNKNOWN" : STATUS_NAMES[i];
}

const char *gpcgen_status_message(gpcgen_status status)
{
    const int i = status_index(status);
    return i < 0 ? "unknown status code" : STATUS_MESSAGES[i];
}

/* The solver of the dims, GPCGEN_SOLVER_AUTO resolved by the rule of gpcgen.h
 * (GPCGEN_RICCATI_RATIO, GPCGEN_RICCATI_RATIO_BOUNDED) in exact integers (dims_ok bounds every dimension, so no product
 * overflows a long long): a function of the dims alone, so memsize and create agree. */
static gpcgen_solver auto_solver(const gpcgen_dims *d)
{
    const long long n = (long long)d->Nu * d->nu, c = (long long)d->nx + 2LL * d->nu;
    const long long condensed = n * n * ((long long)d->N * d->ny + n);
    const long long riccati = (long long)d->N * (c * c * (c + d->ny) + GPCGEN_RICCATI_STAGE);
    if (d->solver != GPCGEN_SOLVER_AUTO) {
        return d->solver;
    }
    if (d->constrained && d->nz > 0) {
        return GPCGEN_SOLVER_CONDENSED;
    }
    return condensed >= (d->constrained ? GPCGEN_RICCATI_RATIO_BOUNDED : GPCGEN_RICCATI_RATIO) * riccati
               ? GPCGEN_SOLVER_RICCATI
               : GPCGEN_SOLVER_CONDENSED;
}

/* ---- the solvers ------------------------------------------------------------------------- */

/* the condensed QR: the GPC's stack and its arrays (gpc.c) */
static void condensed_layout(const gpcgen_dims *d, gpcgen_arena *a, gpcgen_controller *c, size_t *fac, size_t *nt)
{
    const size_t nx = (size_t)d->nx, nu = (size_t)d->nu, ny = (size_t)d->ny, N = (size_t)d->N;
    const size_t n = (size_t)d->Nu * nu, m = (size_t)(d->N - d->N0) * ny + (size_t)d->Nu * nu;
    c->gpc.Tc = TAKE_D(a, ny * nx);
    c->gpc.Tn = TAKE_D(a, ny * nx);
    c->gpc.At = TAKE_D(a, nx * nx);
    c->gpc.Bt = TAKE_D(a, nu * nx);
    c->gpc.QyT = TAKE_D(a, ny * ny);
    c->gpc.h = TAKE_D(a, ny * nu);
    c->gpc.Qh = TAKE_D(a, N * ny * nu);
    c->gpc.Qs = TAKE_D(a, N * ny * nu);
    c->gpc.f = TAKE_D(a, N * ny);
    c->gpc.x = TAKE_D(a, nx);
    c->gpc.xn = TAKE_D(a, nx);
    c->gpc.off = TAKE_Z(a, n);
    c->gpc.row_end = TAKE_I(a, n);
    c->gpc.row_step = TAKE_I(a, m);
    c->gpc.row_index = TAKE_I(a, m);
    c->gpc.rhs = TAKE_D(a, m);
    c->gpc.c1 = d->constrained ? TAKE_D(a, n) : NULL;
    *fac = gpcgen_gpc_profile_size(d->nu, d->ny, d->N, d->Nu, d->N0);
    *nt = n;
}

static void condensed_init(gpcgen_controller *ctl)
{
    gpcgen_gpc_init(&ctl->gpc);
}

static gpcgen_status condensed_factor(gpcgen_controller *ctl, gpcgen_loop_state *nw)
{
    const gpcgen_status st = gpcgen_gpc_factor(&ctl->gpc, nw->A, nw->B, ctl->C, nw->Mg, nw->tau, nw->sign);
    if (st == GPCGEN_OK && ctl->constrained) { /* the bound rows of the model (bounds.c) */
        gpcgen_bounds_rows_prepare(&ctl->bounds, nw->A, nw->B, &nw->rows);
    }
    return st;
}

static gpcgen_status condensed_solve(gpcgen_controller *ctl, const gpcgen_loop_state *cur, gpcgen_loop_state *nw,
                                     const gpcgen_real *w)
{
    return gpcgen_gpc_solve(&ctl->gpc, cur->A, cur->B, cur->e, ctl->C, cur->Mg, cur->tau, cur->sign,
                            nw->xhat, w);
}

static void condensed_clear(gpcgen_controller *ctl, gpcgen_loop_state *st)
{
    gpcgen_bounds_cold(&ctl->bounds, &st->rows);
}

/* the condensed solver keeps all it prepares, and its warm start, in the state */
static void condensed_none(gpcgen_controller *ctl)
{
    (void)ctl;
}

static void condensed_restore(gpcgen_controller *ctl, const gpcgen_loop_state *cur)
{
    (void)ctl;
    (void)cur;
}

/* the Riccati recursion: its stage arrays and work (riccati.c) */
static void riccati_layout(const gpcgen_dims *d, gpcgen_arena *a, gpcgen_controller *c, size_t *fac, size_t *nt)
{
    c->ric_work = gpcgen_take(a, gpcgen_ric_worksize(d->nx, d->nu, d->ny, d->N, d->Nu));
    *fac = gpcgen_ric_size(d->nx, d->nu, d->ny, d->N);
    *nt = (size_t)d->N * ((size_t)d->nx + 2 * (size_t)d->nu);
}

static void riccati_init(gpcgen_controller *ctl)
{
    const gpcgen_dims *d = &ctl->dims;
    gpcgen_ric_init(&ctl->ric, ctl->ric_work, d->nx, d->nu, d->ny, d->N, d->Nu, d->N0, d->incremental);
}

static gpcgen_status riccati_factor(gpcgen_controller *ctl, gpcgen_loop_state *nw)
{
    return gpcgen_ric_factor(&ctl->ric, nw->A, nw->B, ctl->C, nw->Mg, nw->tau, nw->sign);
}

static gpcgen_status riccati_solve(gpcgen_controller *ctl, const gpcgen_loop_state *cur, gpcgen_loop_state *nw,
                                   const gpcgen_real *w)
{
    const gpcgen_status st = gpcgen_ric_solve(&ctl->ric, cur->A, cur->e, ctl->C, cur->Mg, cur->tau,
                                              cur->sign, nw->xhat, w);
    ctl->gpc.cost = ctl->ric.cost;
    return st;
}

static void riccati_clear(gpcgen_controller *ctl, gpcgen_loop_state *st)
{
    (void)ctl;
    (void)st;
}

static void riccati_committed(gpcgen_controller *ctl)
{
    gpcgen_ipm_keep(&ctl->bounds.ipm_state); /* this solve's point starts the next */
}

static void riccati_reset(gpcgen_controller *ctl)
{
    gpcgen_ipm_forget(&ctl->bounds.ipm_state); /* the first solve after a reset starts cold */
}

/* A failed preparation may have left the recursion's stage model at the failed model
 * (gpcgen_ric_stage_model): rebuild it from the state that stays current. */
static void riccati_restore(gpcgen_controller *ctl, const gpcgen_loop_state *cur)
{
    gpcgen_ric_stage_model(&ctl->ric, cur->A, cur->B, ctl->C);
}

static const gpcgen_loop_solver SOLVERS[2] = {
    [GPCGEN_SOLVER_CONDENSED] = {0, condensed_layout, condensed_init, condensed_factor, condensed_solve, gpcgen_bounds_step_condensed,
     condensed_clear, condensed_none, condensed_none, condensed_restore},
    [GPCGEN_SOLVER_RICCATI] = {1, riccati_layout, riccati_init, riccati_factor, riccati_solve, gpcgen_bounds_step_riccati,
     riccati_clear, riccati_committed, riccati_reset, riccati_restore},
};

const gpcgen_loop_solver *gpcgen_loop_solver_of(const gpcgen_dims *d)
{
    return &SOLVERS[auto_solver(d)];
}

/* ---- create ------------------------------------------------------------------------------ */

static gpcgen_status initialise(gpcgen_controller *ctl, const gpcgen_real *x0,
                                const gpcgen_real *u0);

void gpcgen_default_settings(gpcgen_settings *s)
{
    if (s == NULL) {
        return;
    }
    memset(s, 0, sizeof(*s));
    s->Ts = 0.0;
    s->observer = GPCGEN_PREDICTOR;
    s->Qy = s->Qu = s->G = s->Sq = s->Sr = s->x0 = s->u0 = s->S0 = NULL;
    s->kalman_sweeps = 1;
    s->kalman_max_iter = 10000;
    s->kalman_tol = GPCGEN_DEFAULT_KALMAN_TOL;
    s->rank_rtol = GPCGEN_DEFAULT_RANK_RTOL;
    s->clock = NULL;
    s->clock_data = NULL;
    s->u_min = s->u_max = s->du_min = s->du_max = s->u_out_min = s->u_out_max = NULL;
    s->qp_max_iter = 1000;
    s->Cz = s->Dz = s->z_min = s->z_max = s->soft_weight = NULL;
    s->z_applied = 0;
    s->z_output_offset = 0;
}

static int finite_or_null(int n, const gpcgen_real *x)
{
    return x == NULL || gpcgen_la_finite(n, x);
}

/* The state st as created: prior x0, input u0 (NULL: zeros), nothing prepared yet. */
static void clear_state(gpcgen_controller *ctl, gpcgen_loop_state *st, const gpcgen_real *x0,
                        const gpcgen_real *u0)
{
    const int nxp = ctl->nxp, nu = ctl->dims.nu, ny = ctl->dims.ny, nx = ctl->dims.nx;
    int i;
    for (i = 0; i < nxp; ++i) {
        st->xp[i] = x0 != NULL ? x0[i] : GG_R(0.0);
    }
    for (i = 0; i < nu; ++i) {
        st->u[i] = u0 != NULL ? u0[i] : GG_R(0.0);
    }
    memset(st->u_out, 0, (size_t)nu * sizeof(gpcgen_real));
    memcpy(st->xhat, st->xp, (size_t)nxp * sizeof(gpcgen_real));
    memset(st->move, 0, (size_t)nu * sizeof(gpcgen_real));
    memset(st->A, 0, (size_t)nx * nx * sizeof(gpcgen_real));
    memset(st->B, 0, (size_t)nx * nu * sizeof(gpcgen_real));
    memset(st->e, 0, (size_t)nx * sizeof(gpcgen_real));
    memset(st->S, 0, (size_t)nxp * nxp * sizeof(gpcgen_real));
    memset(st->kfg, 0, (size_t)nxp * ny * sizeof(gpcgen_real));
    if (ctl->constrained) {
        ctl->solver->clear(ctl, st);
    }
    st->steps = 0;
    memset(&st->stats, 0, sizeof(st->stats));
    st->stats.nxp = nxp;
}

/* The settings against the dims and the model (checked before anything is laid out). */
static gpcgen_status check_settings(const gpcgen_dims *dp, const gpcgen_model *model, const gpcgen_settings *s,
                                    int nxp)
{
    const gpcgen_dims d = *dp;
    const int nx = d.nx, nu = d.nu, ny = d.ny;
    int i, j;
    if (s->Qy == NULL || s->Qu == NULL || s->Sq == NULL || s->Sr == NULL) {
        return GPCGEN_ERR_NULL_ARGUMENT;
    }
    if (s->G == NULL && d.nw != nxp) {
        return GPCGEN_ERR_DIMENSIONS; /* the identity noise input is nxp x nxp */
    }
    if (model->time == GPCGEN_CONTINUOUS && !(isfinite(s->Ts) && s->Ts > GG_R(0.0))) {
        return GPCGEN_ERR_SETTINGS;
    }
    if ((s->observer != GPCGEN_PREDICTOR && s->observer != GPCGEN_CORRECTOR_PREDICTOR)
        || s->kalman_sweeps < 0 || s->kalman_max_iter < 1
        || !(isfinite(s->kalman_tol) && s->kalman_tol > GG_R(0.0))
        || !(isfinite(s->rank_rtol) && s->rank_rtol >= GG_R(0.0))) {
        return GPCGEN_ERR_SETTINGS;
    }
    if (!gpcgen_la_finite(ny * ny, s->Qy) || !gpcgen_la_finite(nu * nu, s->Qu)
        || !gpcgen_la_finite(d.nw * d.nq, s->Sq) || !gpcgen_la_finite(ny * d.nr, s->Sr)
        || !finite_or_null(nxp * d.nw, s->G) || !finite_or_null(nxp, s->x0)
        || !finite_or_null(nu, s->u0) || !gpcgen_la_finite(ny * nx, model->C)) {
        return GPCGEN_ERR_SETTINGS;
    }
    if (s->S0 != NULL) { /* a lower-triangular factor: finite, nothing above the diagonal */
        if (!gpcgen_la_finite(nxp * nxp, s->S0)) {
            return GPCGEN_ERR_SETTINGS;
        }
        for (j = 1; j < nxp; ++j) {
            for (i = 0; i < j; ++i) {
                if (s->S0[i + (size_t)j * nxp] != GG_R(0.0)) {
                    return GPCGEN_ERR_SETTINGS;
                }
            }
        }
    }
    return GPCGEN_OK;
}

/* The GPC's solver (the table entry of the dims) and the bounds of the settings. */
static gpcgen_status setup_solver(gpcgen_controller *ctl, const gpcgen_settings *s)
{
    const gpcgen_dims d = ctl->dims;
    const int nx = d.nx, nu = d.nu, ny = d.ny;
    gpcgen_status st;
    int i;

    /* GPC */
    ctl->gpc.nx = nx;
    ctl->gpc.nu = nu;
    ctl->gpc.ny = ny;
    ctl->gpc.N = d.N;
    ctl->gpc.Nu = d.Nu;
    ctl->gpc.N0 = d.N0;
    ctl->gpc.incremental = d.incremental;
    ctl->gpc.rank_rtol = s->rank_rtol;
    ctl->gpc.Qy = ctl->Qy;
    ctl->gpc.Qu = ctl->Qu;
    ctl->solver = gpcgen_loop_solver_of(&d);
    ctl->gpc.n = d.Nu * nu; /* the decisions' count */
    ctl->gpc.m = (d.N - d.N0) * ny + d.Nu * nu;
    ctl->ric.rank_rtol = s->rank_rtol;
    ctl->ric.Qy = ctl->Qy;
    ctl->ric.Qu = ctl->Qu;
    ctl->solver->init(ctl);
    ctl->ric.z = ctl->gpc.z;
    ctl->constrained = d.constrained;
    if (ctl->constrained) { /* the bounds' work and a state's rows (bounds.c), then the bounds */
        gpcgen_bounds_init(&ctl->bounds, ctl->bounds_work, nx, nu, ny, d.N, d.Nu, d.N0, d.incremental, d.nz,
                           ctl->solver->ipm, d.qp_cap,
                           ctl->solver->ipm ? 0 : gpcgen_gpc_profile_size(nu, ny, d.N, d.Nu, d.N0));
        for (i = 0; i < 2; ++i) {
            gpcgen_bounds_rows_init(&ctl->state[i].rows, ctl->state[i].rows_work, nx, nu, d.N, d.Nu, d.N0, d.nz,
                                    ctl->solver->ipm);
        }
        st = gpcgen_bounds_setup(&ctl->bounds, s, ctl->C);
        if (st == GPCGEN_OK && s->z_output_offset
            && (!gpcgen_loop_given(&ctl->model.output_offset) || d.np >= nx)) {
            st = GPCGEN_ERR_SETTINGS; /* the output offset's map needs the offset and a non-pose part */
        }
    } else {
        st = gpcgen_bounds_none(s);
    }
    return st;
}

gpcgen_status gpcgen_create(const gpcgen_dims *dims, const gpcgen_model *model,
                            const gpcgen_settings *settings, void *mem,
                            gpcgen_controller **out)
{
    const gpcgen_settings *s = settings;
    gpcgen_controller *ctl;
    gpcgen_arena a;
    gpcgen_dims d;
    gpcgen_status st;
    int nx, nu, ny, nxp, i, j;

    if (out != NULL) {
        *out = NULL;
    }
    if (dims == NULL || model == NULL || settings == NULL || mem == NULL || out == NULL) {
        return GPCGEN_ERR_NULL_ARGUMENT;
    }
    d = *dims;
    if (!gpcgen_loop_dims_ok(&d)) {
        return GPCGEN_ERR_DIMENSIONS;
    }
    nx = d.nx;
    nu = d.nu;
    ny = d.ny;
    nxp = nx + (d.incremental ? nu : 0);
    st = gpcgen_loop_check_model(model, &d);
    if (st != GPCGEN_OK) {
        return st;
    }
    st = check_settings(&d, model, s, nxp);
    if (st != GPCGEN_OK) {
        return st;
    }

    /* lay out */
    {
        uintptr_t p = (uintptr_t)mem;
        p = (p + (GG_ALIGN - 1)) & ~(uintptr_t)(GG_ALIGN - 1);
        a.base = (char *)p;
    }
    a.used = 0;
    ctl = (gpcgen_controller *)gpcgen_take(&a, sizeof(gpcgen_controller));
    memset(ctl, 0, sizeof(*ctl));
    gpcgen_loop_layout(&d, &a, ctl);
    ctl->dims = d;
    ctl->model = *model;
    ctl->nxp = nxp;
    ctl->nb = d.nf + 1;
    ctl->Ts = s->Ts;
    ctl->observer = s->observer;
    ctl->sweeps = s->kalman_sweeps;
    ctl->max_iter = s->kalman_max_iter;
    ctl->tol = s->kalman_tol;
    ctl->clock = s->clock;
    ctl->clock_data = s->clock_data;

    memcpy(ctl->C, model->C, (size_t)ny * nx * sizeof(gpcgen_real));
    memset(ctl->Cp, 0, (size_t)ny * nxp * sizeof(gpcgen_real));
    memcpy(ctl->Cp, model->C, (size_t)ny * nx * sizeof(gpcgen_real)); /* C_g = [C, 0] (eq 5) */
    ctl->model.C = ctl->C;
    memcpy(ctl->Qy, s->Qy, (size_t)ny * ny * sizeof(gpcgen_real));
    memcpy(ctl->Qu, s->Qu, (size_t)nu * nu * sizeof(gpcgen_real));
    memcpy(ctl->Sr, s->Sr, (size_t)ny * d.nr * sizeof(gpcgen_real));
    /* G Sq (nxp x nq) and C_g G Sq (ny x nq) are constant */
    if (s->G == NULL) {
        memcpy(ctl->GQ, s->Sq, (size_t)nxp * d.nq * sizeof(gpcgen_real));
    } else {
        gpcgen_la_gemm(nxp, d.nq, d.nw, s->G, nxp, s->Sq, d.nw, ctl->GQ, nxp, 0);
    }
    gpcgen_la_gemm(ny, d.nq, nxp, ctl->Cp, ny, ctl->GQ, nxp, ctl->CGQ, ny, 0);
    if (!gpcgen_la_finite(nxp * d.nq, ctl->GQ) || !gpcgen_la_finite(ny * d.nq, ctl->CGQ)) {
        return GPCGEN_ERR_SETTINGS;
    }
    for (i = 0; i < nxp; ++i) {
        ctl->x0[i] = s->x0 != NULL ? s->x0[i] : GG_R(0.0);
    }
    for (i = 0; i < nu; ++i) {
        ctl->u0[i] = s->u0 != NULL ? s->u0[i] : GG_R(0.0);
    }

    /* Kalman */
    ctl->kf.nxp = nxp;
    ctl->kf.ny = ny;
    ctl->kf.nr = d.nr;
    ctl->kf.nq = d.nq;
    ctl->kf.Sr = ctl->Sr;
    ctl->kf.GQ = ctl->GQ;
    ctl->kf.CGQ = ctl->CGQ;
    ctl->kf.sumsq_fixed =
        gpcgen_la_sumsq(ny * d.nr, ctl->Sr) + gpcgen_la_sumsq(ny * d.nq, ctl->CGQ);
    for (j = 0; j < ctl->kf.nW; ++j) {
        ctl->kf.off[j] = (size_t)j * ctl->kf.mW;
    }
    gpcgen_kf_profile(&ctl->kf, ctl->GQ, ctl->CGQ);
    gpcgen_kf_selector(&ctl->kf, ctl->Cp);
    ctl->kf.nunit = nxp - nx;
    /* the constant blocks of A_g = [[A, B], [0, I]] (eq 5) */
    memset(ctl->Ap, 0, (size_t)nxp * nxp * sizeof(gpcgen_real));
    for (i = nx; i < nxp; ++i) {
        ctl->Ap[i + (size_t)i * nxp] = 1.0;
    }

    st = setup_solver(ctl, s);
    if (st != GPCGEN_OK) {
        return st;
    }

    /* the initial factor, copied (its checks come with the other settings' above) */
    ctl->has_S0 = s->S0 != NULL;
    if (ctl->has_S0) {
        memcpy(ctl->S0, s->S0, (size_t)nxp * nxp * sizeof(gpcgen_real));
    }

    /* the preparation at x0 (S_init, then that of a regular step) */
    ctl->active = 0;
    ctl->init_active = 0;
    st = initialise(ctl, s->x0, s->u0);
    if (st != GPCGEN_OK) {
        return st;
    }
    *out = ctl;
    return GPCGEN_OK;
}

gpcgen_status gpcgen_reset(gpcgen_controller *ctl, const gpcgen_real *x0, const gpcgen_real *u0)
{
    gpcgen_status st;

    if (ctl == NULL) {
        return GPCGEN_ERR_NULL_ARGUMENT;
    }
    if (!finite_or_null(ctl->nxp, x0) || !finite_or_null(ctl->dims.nu, u0)) {
        return GPCGEN_ERR_SETTINGS;
    }
    st = initialise(ctl, x0, u0);
    if (st != GPCGEN_OK) {
        ctl->solver->restore(ctl, &ctl->state[ctl->active]);
    } else if (ctl->constrained) {
        ctl->solver->reset(ctl);
    }
    return st;
}

/* Everything that depends on the model, at the prior nw->xp, into nw: prev is the state whose
 * factor warm-starts the Kalman sweeps, or NULL for the preparation at create and reset, which
 * first makes the initial factor into S_init (and counts its updates in
 * stats->kalman_init_iterations); times and Kalman figures are added to stats. */
static gpcgen_status prepare(gpcgen_controller *ctl, const gpcgen_loop_state *prev, gpcgen_real *S_init,
                             gpcgen_loop_state *nw, gpcgen_stats *stats)
{
    const int nx = ctl->dims.nx, nu = ctl->dims.nu, nxp = ctl->nxp;
    gpcgen_status st;
    double t0, t1;
    int l;

    st = gpcgen_loop_model_step(ctl, nw->xp, nw, stats);
    if (st == GPCGEN_OK && ctl->constrained && ctl->bounds.z_output_offset) {
        st = gpcgen_loop_output_map(ctl, nw->xp, ctl->bounds.zmap, ctl->bounds.zprobe);
    }
    if (st != GPCGEN_OK) {
        return st;
    }
    if (ctl->constrained) { /* the soft rows' state map of this preparation */
        gpcgen_bounds_rows_cz(&ctl->bounds, &nw->rows);
    }
    /* A_g = [[A, B], [0, I]] (eq 5); the constant blocks were set at create */
    for (l = 0; l < nx; ++l) {
        memcpy(ctl->Ap + (size_t)l * nxp, nw->A + (size_t)l * nx, (size_t)nx * sizeof(gpcgen_real));
    }
    if (ctl->dims.incremental) {
        for (l = 0; l < nu; ++l) {
            memcpy(ctl->Ap + (size_t)(nx + l) * nxp, nw->B + (size_t)l * nx,
                   (size_t)nx * sizeof(gpcgen_real));
        }
    }
    t0 = gpcgen_loop_now(ctl);
    if (prev == NULL) {
        st = gpcgen_loop_initial_factor(ctl, S_init, &stats->kalman_init_iterations);
        if (st != GPCGEN_OK) {
            return st;
        }
    }
    st = gpcgen_loop_kalman_step(ctl, prev != NULL ? prev->S : S_init, prev, nw, stats);
    if (st != GPCGEN_OK) {
        return st;
    }
    t1 = gpcgen_loop_now(ctl);
    stats->time_kalman += t1 - t0;
    st = ctl->solver->factor(ctl, nw);
    stats->time_gpc += gpcgen_loop_now(ctl) - t1;
    return st;
}

/* Create and reset: the spare state as created at x0, u0 (NULL: zeros) and prepared there, the
 * initial factor into the spare S_init; both become current only when all of it succeeded with
 * finite values, so a failed reset leaves the controller as it was. */
static gpcgen_status initialise(gpcgen_controller *ctl, const gpcgen_real *x0,
                                const gpcgen_real *u0)
{
    gpcgen_loop_state *nw = &ctl->state[1 - ctl->active];
    gpcgen_real *S_init = ctl->S_init[1 - ctl->init_active];
    const int nxp = ctl->nxp, ny = ctl->dims.ny;
    double t0;
    gpcgen_status st;

    clear_state(ctl, nw, x0, u0);
    t0 = gpcgen_loop_now(ctl);
    st = prepare(ctl, NULL, S_init, nw, &nw->stats);
    if (st != GPCGEN_OK) {
        return st;
    }
    if (!gpcgen_la_finite(nxp * nxp, nw->S) || !gpcgen_la_finite(nxp * ny, nw->kfg)) {
        return GPCGEN_ERR_NONFINITE_RESULT;
    }
    nw->stats.time_total = gpcgen_loop_now(ctl) - t0;
    memcpy(ctl->x0, nw->xp, (size_t)nxp * sizeof(gpcgen_real));
    memcpy(ctl->u0, nw->u, (size_t)ctl->dims.nu * sizeof(gpcgen_real));
    ctl->active = 1 - ctl->active;
    ctl->init_active = 1 - ctl->init_active;
    return GPCGEN_OK;
}

/* The bounds on the sequence of this step (bounds.c): the unconstrained one if it meets them, else
 * the constrained solver's. Overwrites ctl->gpc.z and ctl->gpc.cost; *warn = 1 when the solver
 * stopped early. */
static gpcgen_status bounded_step(gpcgen_controller *ctl, gpcgen_loop_state *cur, gpcgen_loop_state *nw, int *warn)
{
    gpcgen_bounds_model m;
    gpcgen_bounds_result res;
    gpcgen_status st;
    m.A = cur->A;
    m.B = cur->B;
    m.e = cur->e;
    m.M = cur->Mg;
    m.tau = cur->tau;
    m.sign = cur->sign;
    m.u = cur->u;
    m.gpc = &ctl->gpc;
    m.ric = &ctl->ric;
    m.spare = nw->Mg; /* prepared only after the bounds (prepare below) */
    gpcgen_bounds_offset(&ctl->bounds, gpcgen_loop_given(&ctl->model.output_offset) ? ctl->v0 : NULL);
    st = ctl->solver->bounded(&ctl->bounds, &m, nw->xhat, &cur->rows, &nw->rows, ctl->gpc.z, &ctl->gpc.cost,
                              &res);
    if (st != GPCGEN_OK) {
        return st;
    }
    *warn = res.warn;
    nw->stats.qp_iterations = res.iterations;
    nw->stats.qp_active = res.active;
    nw->stats.qp_status = (int)res.status;
    nw->stats.qp_inverse = res.inverse;
    return GPCGEN_OK;
}

static void clear_times(gpcgen_stats *s)
{
    s->time_model = s->time_discretize = s->time_kalman = s->time_gpc = 0.0;
    s->time_feedback = s->time_total = 0.0;
    s->kalman_iterations = 0;
}

gpcgen_status gpcgen_step(gpcgen_controller *ctl, const gpcgen_real *y, const gpcgen_real *w,
                          gpcgen_real *u_out)
{
    gpcgen_loop_state *cur, *nw;
    int nx, nu, ny, nxp, i, l, warn = 0;
    gpcgen_status st;
    double t0, t1;

    if (ctl == NULL || u_out == NULL) {
        return GPCGEN_ERR_NULL_ARGUMENT;
    }
    cur = &ctl->state[ctl->active];
    nw = &ctl->state[1 - ctl->active];
    nx = ctl->dims.nx;
    nu = ctl->dims.nu;
    ny = ctl->dims.ny;
    nxp = ctl->nxp;
    t0 = gpcgen_loop_now(ctl);
    clear_times(&nw->stats);
    if (y == NULL || w == NULL) {
        st = GPCGEN_ERR_NULL_ARGUMENT;
        goto fail;
    }
    if (!gpcgen_la_finite(ny, y) || !gpcgen_la_finite(ctl->dims.N * ny, w)) {
        st = GPCGEN_ERR_NONFINITE_INPUT;
        goto fail;
    }
    /* feedback: correction (eq 29) with the gain prepared for this measurement */
    gpcgen_la_gemm(ny, 1, nxp, ctl->Cp, ny, cur->xp, nxp, ctl->innov, ny, 0);
    for (i = 0; i < ny; ++i) {
        ctl->innov[i] = y[i] - ctl->innov[i];
    }
    memcpy(ctl->xf, cur->xp, (size_t)nxp * sizeof(gpcgen_real));
    gpcgen_la_gemm(nxp, 1, ny, cur->kfg, nxp, ctl->innov, ny, ctl->xf, nxp, 1);
    memcpy(nw->xhat, ctl->observer == GPCGEN_CORRECTOR_PREDICTOR ? ctl->xf : cur->xp,
           (size_t)nxp * sizeof(gpcgen_real));

    /* the output offset v0 at the estimate (the u_out bounds of the step need it) */
    if (gpcgen_loop_given(&ctl->model.output_offset)) {
        gpcgen_real *outs[1];
        int lens[1];
        t1 = gpcgen_loop_now(ctl);
        outs[0] = ctl->v0;
        lens[0] = nu;
        st = gpcgen_loop_eval(ctl, &ctl->model.output_offset, nw->xhat, 1, outs, lens);
        if (st != GPCGEN_OK) {
            goto fail;
        }
        nw->stats.time_model += gpcgen_loop_now(ctl) - t1;
    }

    /* GPC with the prepared factorisation (eqs 8, 12-15) and the input (eq 16) */
    t1 = gpcgen_loop_now(ctl);
    st = ctl->solver->solve(ctl, cur, nw, w);
    if (st != GPCGEN_OK) {
        goto fail;
    }
    nw->stats.qp_iterations = nw->stats.qp_active = nw->stats.qp_status = nw->stats.qp_inverse = 0;
    if (ctl->constrained) {
        st = bounded_step(ctl, cur, nw, &warn);
        if (st != GPCGEN_OK) {
            goto fail;
        }
    }
    for (l = 0; l < nu; ++l) {
        nw->move[l] = ctl->gpc.z[l];
        nw->u[l] = ctl->dims.incremental ? cur->u[l] + nw->move[l] : nw->move[l];
    }
    nw->stats.time_gpc += gpcgen_loop_now(ctl) - t1;
    if (gpcgen_loop_given(&ctl->model.output_offset)) {
        for (l = 0; l < nu; ++l) {
            nw->u_out[l] = nw->u[l] + ctl->v0[l];
        }
    } else {
        memcpy(nw->u_out, nw->u, (size_t)nu * sizeof(gpcgen_real));
    }
    nw->stats.time_feedback = gpcgen_loop_now(ctl) - t0;

    /* time update X(k+1|k) = A_g X(k|k) + B_g v + [e; 0], v = u or du (eqs 28, 30) */
    {
        const gpcgen_real *v = ctl->dims.incremental ? nw->move : nw->u;
        gpcgen_la_gemm(nx, 1, nx, cur->A, nx, ctl->xf, nx, nw->xp, nx, 0);
        if (ctl->dims.incremental) {
            gpcgen_la_gemm(nx, 1, nu, cur->B, nx, ctl->xf + nx, nu, nw->xp, nx, 1);
        }
        gpcgen_la_gemm(nx, 1, nu, cur->B, nx, v, nu, nw->xp, nx, 1);
        for (i = 0; i < nx; ++i) {
            nw->xp[i] += cur->e[i];
        }
        for (i = nx; i < nxp; ++i) {
            nw->xp[i] = ctl->xf[i] + v[i - nx];
        }
    }
    if (!gpcgen_la_finite(nu, nw->u_out) || !gpcgen_la_finite(nu, nw->u)
        || !gpcgen_la_finite(nxp, nw->xp) || !gpcgen_la_finite(nxp, nw->xhat)
        || !isfinite(ctl->gpc.cost)) {
        st = GPCGEN_ERR_NONFINITE_RESULT;
        goto fail;
    }
    nw->stats.cost = ctl->gpc.cost;

    /* preparation of the next step, at X(k+1|k) */
    st = prepare(ctl, cur, NULL, nw, &nw->stats);
    if (st != GPCGEN_OK) {
        goto fail;
    }
    if (!gpcgen_la_finite(nxp * nxp, nw->S) || !gpcgen_la_finite(nxp * ny, nw->kfg)) {
        st = GPCGEN_ERR_NONFINITE_RESULT;
        goto fail;
    }

    /* commit */
    if (ctl->constrained) {
        ctl->solver->committed(ctl);
    }
    nw->steps = cur->steps + 1;
    nw->stats.kalman_init_iterations = cur->stats.kalman_init_iterations;
    nw->stats.steps = nw->steps;
    nw->stats.nxp = nxp;
    nw->stats.time_total = gpcgen_loop_now(ctl) - t0;
    ctl->active = 1 - ctl->active;
    memcpy(u_out, nw->u_out, (size_t)nu * sizeof(gpcgen_real));
    return warn ? GPCGEN_WARN_QP_NOT_SOLVED : GPCGEN_OK;

fail:
    ctl->solver->restore(ctl, cur);
    memcpy(u_out, cur->u_out, (size_t)nu * sizeof(gpcgen_real));
    return st;
}

/* ---- accessors --------------------------------------------------------------------------- */

void gpcgen_get_stats(const gpcgen_controller *ctl, gpcgen_stats *stats)
{
    if (ctl == NULL || stats == NULL) {
        return;
    }
    *stats = ctl->state[ctl->active].stats;
}

/* One read-only accessor per buffer of the public header (each documented in gpcgen.h): the same
 * two lines on purpose, a macro would hide the names a user greps for. */
const gpcgen_real *gpcgen_estimate(const gpcgen_controller *ctl)
{
    return ctl != NULL ? ctl->state[ctl->active].xhat : NULL;
}

const gpcgen_real *gpcgen_prior(const gpcgen_controller *ctl)
{
    return ctl != NULL ? ctl->state[ctl->active].xp : NULL;
}

const gpcgen_real *gpcgen_move(const gpcgen_controller *ctl)
{
    return ctl != NULL ? ctl->state[ctl->active].move : NULL;
}

const gpcgen_real *gpcgen_input(const gpcgen_controller *ctl)
{
    return ctl != NULL ? ctl->state[ctl->active].u : NULL;
}

const gpcgen_real *gpcgen_filter_gain(const gpcgen_controller *ctl)
{
    return ctl != NULL ? ctl->state[ctl->active].kfg : NULL;
}

const gpcgen_real *gpcgen_covariance_factor(const gpcgen_controller *ctl)
{
    return ctl != NULL ? ctl->state[ctl->active].S : NULL;
}

const gpcgen_real *gpcgen_initial_factor(const gpcgen_controller *ctl)
{
    return ctl != NULL ? ctl->S_init[ctl->init_active] : NULL;
}

const gpcgen_real *gpcgen_model_matrices(const gpcgen_controller *ctl, const gpcgen_real **B,
                                    const gpcgen_real **e)
{
    const gpcgen_loop_state *st;
    if (ctl == NULL) {
        return NULL;
    }
    st = &ctl->state[ctl->active];
    if (B != NULL) {
        *B = st->B;
    }
    if (e != NULL) {
        *e = st->e;
    }
    return st->A;
}

