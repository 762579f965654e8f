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

#define GG_ALIGN 64
#define GG_MAX_DIM 100000 /* guard against size overflow, far above any use */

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

/* ---- the controller ---------------------------------------------------------------------- */

typedef struct {
    gpcgen_real *xp;    /* nxp: X(k|k-1), the prior of the next step */
    gpcgen_real *u;     /* nu: model input of the last step, u(k-1) for the next one */
    gpcgen_real *u_out; /* nu: applied input of the last step (with the output offset) */
    gpcgen_real *xhat;  /* nxp: estimate used for control at the last step */
    gpcgen_real *move;  /* nu: first move of the last step */
    /* prepared for the next step, at xp: */
    gpcgen_real *A;     /* nx x nx discrete model */
    gpcgen_real *B;     /* nx x nu */
    gpcgen_real *e;     /* nx affine term */
    gpcgen_real *S;     /* nxp x nxp lower: covariance factor after the Kalman sweeps */
    gpcgen_real *kfg;   /* nxp x ny: filter gain for the next measurement */
    gpcgen_real *Mg;    /* the GPC stack's factorisation, profile storage; or the Riccati stage arrays */
    gpcgen_real *tau;   /* Nu nu (Riccati: N (nx + 2 nu)) */
    gpcgen_real *sign;  /* likewise */
    /* constrained, condensed: the bounds' rows of this preparation (bounds.c) */
    gpcgen_bounds_rows rows;
    void *rows_work;
    long steps;
    gpcgen_stats stats;
} gg_state;

struct gpcgen_controller {
    gpcgen_dims dims;
    gpcgen_model model;
    int nxp, nb;          /* estimated state; columns of the ZOH input block */
    gpcgen_real Ts;
    gpcgen_observer observer;
    int sweeps, max_iter;
    gpcgen_real tol;
    gpcgen_clock_fn clock;
    void *clock_data;
    gpcgen_real *C;            /* ny x nx */
    gpcgen_real *Cp;           /* ny x nxp */
    gpcgen_real *Qy, *Qu;      /* ny x ny, nu x nu */
    gpcgen_real *GQ, *CGQ, *Sr; /* nxp x nq, ny x nq, ny x nr */
    gpcgen_real *x0, *u0;      /* nxp, nu: of the last create or reset */
    int has_S0;           /* 1: settings.S0 given, copied into S0 */
    gpcgen_real *S0;           /* nxp x nxp lower: the given initial factor */
    gpcgen_real *S_init[2]; /* nxp x nxp lower: S_init of the last create or reset, and a spare */
    int init_active;      /* which of S_init is current */
    /* model evaluation */
    const gpcgen_real **arg;
    gpcgen_real **res;
    gpcgen_int *iw;
    gpcgen_real *w;
    gpcgen_real *Ac, *Bc, *c;  /* nx x nx, nx x (nf + 1): [Bc, c_total], nx */
    gpcgen_real *T, *F0, *v0;  /* nf x nu, nf, nu */
    gpcgen_real *Bd;           /* nx x (nf + 1) */
    void *zoh_work;
    /* prediction model of the filter, A_g = [[A, B], [0, I]] (eq 5) */
    gpcgen_real *Ap;           /* nxp x nxp */
    /* Kalman */
    gpcgen_kf kf;
    gpcgen_real *S_a, *S_b;    /* nxp x nxp, iteration buffers */
    /* correction and time update */
    gpcgen_real *innov;        /* ny */
    gpcgen_real *xf;           /* nxp */
    /* GPC */
    gpcgen_gpc gpc;
    const struct gg_solver *solver; /* dims.solver resolved: the table entry of its functions */
    gpcgen_ric ric;
    void *ric_work;
    /* bounds (dims.constrained): bounds.c */
    int constrained;
    gpcgen_bounds bounds;
    void *bounds_work;
    gg_state state[2];
    int active;
};

/* ---- memory layout ----------------------------------------------------------------------- */

typedef struct {
    char *base; /* NULL: only count */
    size_t used;
} gg_arena;

static void *take(gg_arena *a, size_t bytes)
{
    size_t start = (a->used + (GG_ALIGN - 1)) & ~(size_t)(GG_ALIGN - 1);
    a->used = start + bytes;
    return a->base != NULL ? (void *)(a->base + start) : NULL;
}

#define TAKE_D(a, n) ((gpcgen_real *)take((a), (size_t)(n) * sizeof(gpcgen_real)))
#define TAKE_I(a, n) ((int *)take((a), (size_t)(n) * sizeof(int)))
#define TAKE_Z(a, n) ((size_t *)take((a), (size_t)(n) * sizeof(size_t)))

static int dims_ok(const gpcgen_dims *d)
{
    if (d->nx < 1 || d->nu < 1 || d->ny < 1 || d->nf < 1 || d->np < 0 || d->np > d->nx) {
        return 0;
    }
    if (d->N < 1 || d->Nu < 1 || d->Nu > d->N || d->N0 < 0 || d->N0 >= d->N) {
        return 0;
    }
    if ((d->incremental != 0 && d->incremental != 1) || (d->constrained != 0 && d->constrained != 1)
        || d->nz < 0 || d->nz > GG_MAX_DIM || (d->nz > 0 && !d->constrained)) {
        return 0;
    }
    if (d->nw < 0 || d->nq < 0 || d->nr < 0) {
        return 0;
    }
    if (d->solver != GPCGEN_SOLVER_CONDENSED && d->solver != GPCGEN_SOLVER_RICCATI
        && d->solver != GPCGEN_SOLVER_AUTO) {
        return 0;
    }
    if (d->sz_arg < 0 || d->sz_res < 0 || d->sz_iw < 0 || d->sz_w < 0) {
        return 0;
    }
    if (d->nx > GG_MAX_DIM || d->nu > GG_MAX_DIM || d->ny > GG_MAX_DIM || d->nf > GG_MAX_DIM
        || d->N > GG_MAX_DIM || d->nw > GG_MAX_DIM || d->nq > GG_MAX_DIM || d->nr > GG_MAX_DIM
        || d->sz_arg > GG_MAX_DIM || d->sz_res > GG_MAX_DIM || d->sz_iw > 100 * GG_MAX_DIM
        || d->sz_w > 100 * GG_MAX_DIM) {
        return 0;
    }
    /* the derived sizes are ints: keep every product of two dimensions, and the stack, in range
     * (in exact integers: each factor is at most GG_MAX_DIM, so no product below overflows) */
    {
        typedef long long gg_ll;
        const gg_ll nxp = (gg_ll)d->nx + (d->incremental ? (gg_ll)d->nu : 0);
        const gg_ll n = (gg_ll)d->Nu * d->nu, m = (gg_ll)(d->N - d->N0) * d->ny + n;
        const gg_ll big = 100000000LL;
        const gg_ll v[8] = {(gg_ll)d->nx, nxp, (gg_ll)d->nu, (gg_ll)d->ny, (gg_ll)d->nf + 1,
                            (gg_ll)d->nw, (gg_ll)d->nq, (gg_ll)d->nr};
        int i, j;
        for (i = 0; i < 8; ++i) { /* every pair, squares included (ny ny, ny nq, nf nu, ...) */
            for (j = i; j < 8; ++j) {
                if (v[i] * v[j] > big) {
                    return 0;
                }
            }
        }
        if (nxp * (d->ny + nxp + d->nr + d->nq) > big || m * n > big
            || (gg_ll)d->N * d->ny * d->nu > big || (gg_ll)d->nx * (d->nx + d->nf + 1) > big) {
            return 0;
        }
    }
    return 1;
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

/* The functions of one solver of the GPC criterion: the table below is indexed by the resolved
 * gpcgen_solver, and it is the one place the loop branches on the solver (auto_solver resolves
 * GPCGEN_SOLVER_AUTO from the dims). */
typedef struct gg_solver {
    int ipm; /* the bounds' formulation (bounds.c): the interior-point method on the recursion (1)
                or the condensed rows of the active-set method (0) */
    /* its own arrays, and the sizes of the prepared factorisation in a state: *fac reals of Mg,
     * *nt of tau and sign (a->base NULL: only count) */
    void (*layout)(const gpcgen_dims *d, gg_arena *a, gpcgen_controller *c, size_t *fac, size_t *nt);
    void (*init)(gpcgen_controller *ctl);
    /* the factorisation of the model of nw (and, constrained, what the bounds prepare of it) */
    gpcgen_status (*factor)(gpcgen_controller *ctl, gg_state *nw);
    /* the unconstrained decisions into ctl->gpc.z and their cost into ctl->gpc.cost */
    gpcgen_status (*solve)(gpcgen_controller *ctl, const gg_state *cur, gg_state *nw, const gpcgen_real *w);
    /* constrained: the bounds of a step (bounds.c), a state's bound rows as created, and the
     * warm start of the interior-point method kept after a step or forgotten at a reset */
    gpcgen_status (*bounded)(gpcgen_bounds *b, const gpcgen_bounds_model *cur, const gpcgen_real *X,
                             gpcgen_bounds_rows *rows, gpcgen_bounds_rows *next, gpcgen_real *z,
                             gpcgen_real *cost, gpcgen_bounds_result *res);
    void (*clear)(gpcgen_controller *ctl, gg_state *st);
    void (*committed)(gpcgen_controller *ctl);
    void (*reset)(gpcgen_controller *ctl);
    /* after a failed preparation: what of the solver is not in the state, rebuilt from cur */
    void (*restore)(gpcgen_controller *ctl, const gg_state *cur);
} gg_solver;

/* the condensed QR: the GPC's stack and its arrays (gpc.c) */
static void condensed_layout(const gpcgen_dims *d, gg_arena *a, gpcgen_controller *c, size_t *fac, size_t *nt)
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

static gpcgen_status condensed_factor(gpcgen_controller *ctl, gg_state *nw)
{
    const gpcgen_status st = gpcgen_gpc_factor(&ctl->gpc, nw->A, nw->B, ctl->C, nw->Mg, nw->tau, nw->sign);
    if (st == GPCGEN_OK && ctl->constrained) { /* the bound rows of the model (bounds.c) */
        gpcgen_bounds_rows_prepare(&ctl->bounds, nw->A, nw->B, &nw->rows);
    }
    return st;
}

static gpcgen_status condensed_solve(gpcgen_controller *ctl, const gg_state *cur, gg_state *nw,
                                     const gpcgen_real *w)
{
    return gpcgen_gpc_solve(&ctl->gpc, cur->A, cur->B, cur->e, ctl->C, cur->Mg, cur->tau, cur->sign,
                            nw->xhat, w);
}

static void condensed_clear(gpcgen_controller *ctl, gg_state *st)
{
    gpcgen_bounds_cold(&ctl->bounds, &st->rows);
}

/* the condensed solver keeps all it prepares, and its warm start, in the state */
static void condensed_none(gpcgen_controller *ctl)
{
    (void)ctl;
}

static void condensed_restore(gpcgen_controller *ctl, const gg_state *cur)
{
    (void)ctl;
    (void)cur;
}

/* the Riccati recursion: its stage arrays and work (riccati.c) */
static void riccati_layout(const gpcgen_dims *d, gg_arena *a, gpcgen_controller *c, size_t *fac, size_t *nt)
{
    c->ric_work = take(a, gpcgen_ric_worksize(d->nx, d->nu, d->ny, d->N, d->Nu));
    *fac = gpcgen_ric_size(d->nx, d->nu, d->ny, d->N);
    *nt = (size_t)d->N * ((size_t)d->nx + 2 * (size_t)d->nu);
}

static void riccati_init(gpcgen_controller *ctl)
{
    const gpcgen_dims *d = &ctl->dims;
    gpcgen_ric_init(&ctl->ric, ctl->ric_work, d->nx, d->nu, d->ny, d->N, d->Nu, d->N0, d->incremental);
}

static gpcgen_status riccati_factor(gpcgen_controller *ctl, gg_state *nw)
{
    return gpcgen_ric_factor(&ctl->ric, nw->A, nw->B, ctl->C, nw->Mg, nw->tau, nw->sign);
}

static gpcgen_status riccati_solve(gpcgen_controller *ctl, const gg_state *cur, gg_state *nw,
                                   const gpcgen_real *w)
{
    const gpcgen_status st = gpcgen_ric_solve(&ctl->ric, cur->A, cur->e, ctl->C, cur->Mg, cur->tau,
                                              cur->sign, nw->xhat, w);
    ctl->gpc.cost = ctl->ric.cost;
    return st;
}

static void riccati_clear(gpcgen_controller *ctl, gg_state *st)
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
static void riccati_restore(gpcgen_controller *ctl, const gg_state *cur)
{
    gpcgen_ric_stage_model(&ctl->ric, cur->A, cur->B, ctl->C);
}

static const gg_solver SOLVERS[2] = {
    [GPCGEN_SOLVER_CONDENSED] = {0, condensed_layout, condensed_init, condensed_factor, condensed_solve, gpcgen_bounds_step_condensed,
     condensed_clear, condensed_none, condensed_none, condensed_restore},
    [GPCGEN_SOLVER_RICCATI] = {1, riccati_layout, riccati_init, riccati_factor, riccati_solve, gpcgen_bounds_step_riccati,
     riccati_clear, riccati_committed, riccati_reset, riccati_restore},
};

static const gg_solver *solver_of(const gpcgen_dims *d)
{
    return &SOLVERS[auto_solver(d)];
}

/* Lay out every array; with a->base == NULL only the size is computed. */
static void layout(const gpcgen_dims *d, gg_arena *a, gpcgen_controller *ctl)
{
    /* sizes in size_t: a product of two of them cannot wrap whatever dims_ok lets through */
    const size_t nx = (size_t)d->nx, nu = (size_t)d->nu, ny = (size_t)d->ny, nf = (size_t)d->nf;
    const size_t nxp = nx + (d->incremental ? nu : 0);
    const size_t nb = nf + 1;
    const size_t nq = (size_t)d->nq, nr = (size_t)d->nr;
    const size_t mW0 = nr + nxp + nq, nW = ny + nxp;
    const size_t mW = mW0 > nW ? mW0 : nW;
    const size_t n = (size_t)d->Nu * nu;
    /* only the resolved solver's arrays are taken: its prepared factorisation in the states' Mg,
     * tau and sign (fac and nt entries) */
    const gg_solver *sv = solver_of(d);
    size_t fac, nt;
    int s;
    gpcgen_controller tmp;
    gpcgen_controller *c = ctl != NULL ? ctl : &tmp;

    c->C = TAKE_D(a, ny * nx);
    c->Cp = TAKE_D(a, ny * nxp);
    c->Qy = TAKE_D(a, ny * ny);
    c->Qu = TAKE_D(a, nu * nu);
    c->GQ = TAKE_D(a, nxp * nq);
    c->CGQ = TAKE_D(a, ny * nq);
    c->Sr = TAKE_D(a, ny * nr);
    c->x0 = TAKE_D(a, nxp);
    c->u0 = TAKE_D(a, nu);
    c->S0 = TAKE_D(a, nxp * nxp);
    c->S_init[0] = TAKE_D(a, nxp * nxp);
    c->S_init[1] = TAKE_D(a, nxp * nxp);
    c->arg = (const gpcgen_real **)take(a, (size_t)(d->sz_arg + 1) * sizeof(const gpcgen_real *));
    c->res = (gpcgen_real **)take(a, (size_t)(d->sz_res + 1) * sizeof(gpcgen_real *));
    c->iw = (gpcgen_int *)take(a, (size_t)(d->sz_iw + 1) * sizeof(gpcgen_int));
    c->w = TAKE_D(a, d->sz_w + 1);
    c->Ac = TAKE_D(a, nx * nx);
    c->Bc = TAKE_D(a, nx * nb);
    c->c = TAKE_D(a, nx);
    c->T = TAKE_D(a, nf * nu);
    c->F0 = TAKE_D(a, nf);
    c->v0 = TAKE_D(a, nu);
    c->Bd = TAKE_D(a, nx * nb);
    c->zoh_work = take(a, gpcgen_zoh_worksize(d->nx, d->nf + 1));
    c->Ap = TAKE_D(a, nxp * nxp);
    c->kf.W = TAKE_D(a, mW * nW);
    c->kf.off = TAKE_Z(a, nW);
    c->kf.row_end = TAKE_I(a, nW);
    c->kf.tau = TAKE_D(a, nW);
    c->kf.sign = TAKE_D(a, nW);
    c->kf.AS = TAKE_D(a, nxp * nxp);
    c->kf.CAS = TAKE_D(a, ny * nxp);
    c->S_a = TAKE_D(a, nxp * nxp);
    c->S_b = TAKE_D(a, nxp * nxp);
    c->innov = TAKE_D(a, ny);
    c->xf = TAKE_D(a, nxp);
    c->gpc.z = TAKE_D(a, n); /* the decisions of either solver (ric.z points here) */
    sv->layout(d, a, c, &fac, &nt);
    if (d->constrained) {
        c->bounds_work = take(a, gpcgen_bounds_worksize(d->nx, d->nu, d->ny, d->N, d->Nu, d->N0,
                                                        d->incremental, d->nz, sv->ipm));
    }
    for (s = 0; s < 2; ++s) {
        gg_state *st = &c->state[s];
        st->xp = TAKE_D(a, nxp);
        st->u = TAKE_D(a, nu);
        st->u_out = TAKE_D(a, nu);
        st->xhat = TAKE_D(a, nxp);
        st->move = TAKE_D(a, nu);
        st->A = TAKE_D(a, nx * nx);
        st->B = TAKE_D(a, nx * nu);
        st->e = TAKE_D(a, nx);
        st->S = TAKE_D(a, nxp * nxp);
        st->kfg = TAKE_D(a, nxp * ny);
        st->Mg = TAKE_D(a, fac);
        st->tau = TAKE_D(a, nt);
        st->sign = TAKE_D(a, nt);
        if (d->constrained) {
            st->rows_work = take(a, gpcgen_bounds_rows_worksize(d->nu, d->N, d->Nu, d->N0, d->nz, sv->ipm));
        }
    }
    c->kf.mW = (int)mW;
    c->kf.nW = (int)nW;
}

size_t gpcgen_memsize(const gpcgen_dims *dims)
{
    gg_arena a;
    if (dims == NULL || !dims_ok(dims)) {
        return 0;
    }
    a.base = NULL;
    a.used = 0;
    (void)take(&a, sizeof(gpcgen_controller));
    layout(dims, &a, NULL);
    return a.used + GG_ALIGN; /* slack to align an arbitrary pointer */
}

/* ---- model functions --------------------------------------------------------------------- */

static int given(const gpcgen_function *f)
{
    return f->eval != NULL;
}

/* dense rows x cols? CasADi's compressed sparsity is {nrow, ncol, 1} for a dense pattern (a
 * column offset array starts with 0, so the 1 is unambiguous), else {nrow, ncol, colind[ncol + 1],
 * row[nnz]} */
static int is_dense(const gpcgen_int *sp, int rows, int cols)
{
    if (sp == NULL || sp[0] != rows || sp[1] != cols) {
        return 0;
    }
    if (sp[2] == 1) {
        return 1;
    }
    return sp[2] == 0 && sp[2 + cols] == (gpcgen_int)rows * cols;
}

/* check a function's inputs and outputs (dense, with these sizes) and its work sizes */
static gpcgen_status check_function(const gpcgen_function *f, const gpcgen_dims *d, int n_in,
                                    const int *in_rows, int n_out, const int *out_rows,
                                    const int *out_cols)
{
    gpcgen_int sz_arg = 0, sz_res = 0, sz_iw = 0, sz_w = 0;
    int k;
    if (f->work == NULL || f->sparsity_in == NULL || f->sparsity_out == NULL) {
        return GPCGEN_ERR_NULL_ARGUMENT;
    }
    for (k = 0; k < n_in; ++k) {
        if (!is_dense(f->sparsity_in(k), in_rows[k], 1)) {
            return GPCGEN_ERR_DIMENSIONS;
        }
    }
    if (f->sparsity_in(n_in) != NULL) {
        return GPCGEN_ERR_DIMENSIONS;
    }
    for (k = 0; k < n_out; ++k) {
        if (!is_dense(f->sparsity_out(k), out_rows[k], out_cols[k])) {
            return GPCGEN_ERR_DIMENSIONS;
        }
    }
    if (f->sparsity_out(n_out) != NULL) {
        return GPCGEN_ERR_DIMENSIONS;
    }
    if (f->work(&sz_arg, &sz_res, &sz_iw, &sz_w) != 0) {
        return GPCGEN_ERR_MODEL_FAILED;
    }
    if (sz_arg > d->sz_arg || sz_res > d->sz_res || sz_iw > d->sz_iw || sz_w > d->sz_w
        || sz_arg < n_in || sz_res < n_out) {
        return GPCGEN_ERR_DIMENSIONS;
    }
    return GPCGEN_OK;
}

static void work_max(const gpcgen_function *f, gpcgen_dims *d)
{
    gpcgen_int a = 0, r = 0, i = 0, w = 0;
    if (!given(f) || f->work == NULL || f->work(&a, &r, &i, &w) != 0) {
        return;
    }
    if (a > d->sz_arg) d->sz_arg = (long)a;
    if (r > d->sz_res) d->sz_res = (long)r;
    if (i > d->sz_iw) d->sz_iw = (long)i;
    if (w > d->sz_w) d->sz_w = (long)w;
}

gpcgen_status gpcgen_dims_from_model(const gpcgen_model *model, gpcgen_dims *dims)
{
    if (model == NULL || dims == NULL) {
        return GPCGEN_ERR_NULL_ARGUMENT;
    }
    dims->nx = model->nx;
    dims->nu = model->nu;
    dims->ny = model->ny;
    dims->nf = model->nf;
    dims->np = model->np;
    dims->sz_arg = dims->sz_res = dims->sz_iw = dims->sz_w = 0;
    work_max(&model->linearization, dims);
    work_max(&model->input_map, dims);
    work_max(&model->force_offset, dims);
    work_max(&model->output_offset, dims);
    return GPCGEN_OK;
}

static gpcgen_status check_model(const gpcgen_model *mo, const gpcgen_dims *d)
{
    int in_rows[1], out_rows[3], out_cols[3];
    gpcgen_status st;
    if (mo->nx != d->nx || mo->nu != d->nu || mo->ny != d->ny || mo->nf != d->nf
        || mo->np != d->np) {
        return GPCGEN_ERR_DIMENSIONS;
    }
    if ((mo->time != GPCGEN_CONTINUOUS && mo->time != GPCGEN_DISCRETE)
        || (mo->affine != 0 && mo->affine != 1)) {
        return GPCGEN_ERR_SETTINGS;
    }
    if (!given(&mo->linearization) || mo->C == NULL) {
        return GPCGEN_ERR_NULL_ARGUMENT;
    }
    in_rows[0] = d->nx;
    out_rows[0] = d->nx;
    out_cols[0] = d->nx;
    out_rows[1] = d->nx;
    out_cols[1] = d->nf;
    out_rows[2] = d->nx;
    out_cols[2] = 1;
    st = check_function(&mo->linearization, d, 1, in_rows, 2 + mo->affine, out_rows, out_cols);
    if (st != GPCGEN_OK) {
        return st;
    }
    if (given(&mo->input_map)) {
        in_rows[0] = d->np;
        out_rows[0] = d->nf;
        out_cols[0] = d->nu;
        if (d->np < 1) {
            return GPCGEN_ERR_DIMENSIONS;
        }
        st = check_function(&mo->input_map, d, 1, in_rows, 1, out_rows, out_cols);
        if (st != GPCGEN_OK) {
            return st;
        }
    } else if (d->nf != d->nu) {
        return GPCGEN_ERR_DIMENSIONS; /* without a map, Bc has one column per input */
    }
    if (given(&mo->force_offset)) {
        in_rows[0] = d->np;
        out_rows[0] = d->nf;
        out_cols[0] = 1;
        if (d->np < 1) {
            return GPCGEN_ERR_DIMENSIONS;
        }
        st = check_function(&mo->force_offset, d, 1, in_rows, 1, out_rows, out_cols);
        if (st != GPCGEN_OK) {
            return st;
        }
    }
    if (given(&mo->output_offset)) {
        in_rows[0] = d->nx;
        out_rows[0] = d->nu;
        out_cols[0] = 1;
        st = check_function(&mo->output_offset, d, 1, in_rows, 1, out_rows, out_cols);
        if (st != GPCGEN_OK) {
            return st;
        }
    }
    return GPCGEN_OK;
}

/* evaluate f(x) -> outputs, and check that the outputs are finite */
static gpcgen_status eval(gpcgen_controller *ctl, const gpcgen_function *f, const gpcgen_real *x,
                          int n_out, gpcgen_real *const *out, const int *out_len)
{
    int k;
    ctl->arg[0] = x;
    for (k = 0; k < n_out; ++k) {
        ctl->res[k] = out[k];
    }
    if (f->eval(ctl->arg, ctl->res, ctl->iw, ctl->w, 0) != 0) {
        return GPCGEN_ERR_MODEL_FAILED;
    }
    for (k = 0; k < n_out; ++k) {
        if (!gpcgen_la_finite(out_len[k], out[k])) {
            return GPCGEN_ERR_MODEL_NONFINITE;
        }
    }
    return GPCGEN_OK;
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
    s->u_min = s->u_max = s->du_min = s->du_max = NULL;
    s->qp_max_iter = 1000;
    s->Cz = s->z_min = s->z_max = s->soft_weight = NULL;
}

static int finite_or_null(int n, const gpcgen_real *x)
{
    return x == NULL || gpcgen_la_finite(n, x);
}

/* The state st as created: prior x0, input u0 (NULL: zeros), nothing prepared yet. */
static void clear_state(gpcgen_controller *ctl, gg_state *st, const gpcgen_real *x0,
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

gpcgen_status gpcgen_create(const gpcgen_dims *dims, const gpcgen_model *model,
                            const gpcgen_settings *settings, void *mem,
                            gpcgen_controller **out)
{
    const gpcgen_settings *s = settings;
    gpcgen_controller *ctl;
    gg_arena a;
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
    if (!dims_ok(&d)) {
        return GPCGEN_ERR_DIMENSIONS;
    }
    nx = d.nx;
    nu = d.nu;
    ny = d.ny;
    nxp = nx + (d.incremental ? nu : 0);
    st = check_model(model, &d);
    if (st != GPCGEN_OK) {
        return st;
    }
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

    /* lay out */
    {
        uintptr_t p = (uintptr_t)mem;
        p = (p + (GG_ALIGN - 1)) & ~(uintptr_t)(GG_ALIGN - 1);
        a.base = (char *)p;
    }
    a.used = 0;
    ctl = (gpcgen_controller *)take(&a, sizeof(gpcgen_controller));
    memset(ctl, 0, sizeof(*ctl));
    layout(&d, &a, ctl);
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
        ctl->kf.row_end[j] = ctl->kf.mW;
    }
    /* the constant blocks of A_g = [[A, B], [0, I]] (eq 5) */
    memset(ctl->Ap, 0, (size_t)nxp * nxp * sizeof(gpcgen_real));
    for (i = nx; i < nxp; ++i) {
        ctl->Ap[i + (size_t)i * nxp] = 1.0;
    }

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
    ctl->solver = solver_of(&d);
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
                           ctl->solver->ipm);
        for (i = 0; i < 2; ++i) {
            gpcgen_bounds_rows_init(&ctl->state[i].rows, ctl->state[i].rows_work, nu, d.N, d.Nu, d.N0, d.nz,
                                    ctl->solver->ipm);
        }
        st = gpcgen_bounds_setup(&ctl->bounds, s, ctl->C);
    } else {
        st = gpcgen_bounds_none(s);
    }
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

/* ---- one sample -------------------------------------------------------------------------- */

static double now(const gpcgen_controller *ctl)
{
    return ctl->clock != NULL ? ctl->clock(ctl->clock_data) : 0.0;
}

/* Model at X (its first nx entries): discrete A, B, e into the state nw. */
static gpcgen_status model_step(gpcgen_controller *ctl, const gpcgen_real *X, gg_state *nw,
                                gpcgen_stats *stats)
{
    const gpcgen_model *mo = &ctl->model;
    const int nx = ctl->dims.nx, nu = ctl->dims.nu, nf = ctl->dims.nf;
    gpcgen_real *outs[3];
    int lens[3];
    gpcgen_status st;
    int i;
    double t0 = now(ctl), t1;

    /* linearization: Ac, Bc [, c]; c_total = c + Bc F0 is kept as column nf of Bc */
    outs[0] = ctl->Ac;
    outs[1] = ctl->Bc;
    outs[2] = ctl->c;
    lens[0] = nx * nx;
    lens[1] = nx * nf;
    lens[2] = nx;
    st = eval(ctl, &mo->linearization, X, 2 + mo->affine, outs, lens);
    if (st != GPCGEN_OK) {
        return st;
    }
    {
        gpcgen_real *ct = ctl->Bc + (size_t)nx * nf;
        for (i = 0; i < nx; ++i) {
            ct[i] = mo->affine ? ctl->c[i] : GG_R(0.0);
        }
        if (given(&mo->force_offset)) {
            outs[0] = ctl->F0;
            lens[0] = nf;
            st = eval(ctl, &mo->force_offset, X, 1, outs, lens);
            if (st != GPCGEN_OK) {
                return st;
            }
            gpcgen_la_gemm(nx, 1, nf, ctl->Bc, nx, ctl->F0, nf, ct, nx, 1);
        }
    }
    if (given(&mo->input_map)) {
        outs[0] = ctl->T;
        lens[0] = nf * nu;
        st = eval(ctl, &mo->input_map, X, 1, outs, lens);
        if (st != GPCGEN_OK) {
            return st;
        }
    }
    t1 = now(ctl);
    stats->time_model += t1 - t0;

    /* zero-order hold of [Ac, Bc, c_total], or the discrete model as it is */
    if (mo->time == GPCGEN_CONTINUOUS) {
        st = gpcgen_zoh(nx, ctl->nb, ctl->Ac, ctl->Bc, ctl->Ts, nw->A, ctl->Bd, ctl->zoh_work);
        if (st != GPCGEN_OK) {
            return st;
        }
    } else {
        memcpy(nw->A, ctl->Ac, (size_t)nx * nx * sizeof(gpcgen_real));
        memcpy(ctl->Bd, ctl->Bc, (size_t)nx * ctl->nb * sizeof(gpcgen_real));
    }
    /* B = Bd T (or Bd), e = the last column */
    if (given(&mo->input_map)) {
        gpcgen_la_gemm(nx, nu, nf, ctl->Bd, nx, ctl->T, nf, nw->B, nx, 0);
    } else {
        memcpy(nw->B, ctl->Bd, (size_t)nx * nu * sizeof(gpcgen_real));
    }
    memcpy(nw->e, ctl->Bd + (size_t)nx * nf, (size_t)nx * sizeof(gpcgen_real));
    stats->time_discretize += now(ctl) - t1;
    if (!gpcgen_la_finite(nx * nx, nw->A) || !gpcgen_la_finite(nx * nu, nw->B)
        || !gpcgen_la_finite(nx, nw->e)) {
        return GPCGEN_ERR_MODEL_NONFINITE;
    }
    return GPCGEN_OK;
}

/* Up to budget combined updates on the model in ctl->Ap from S0 (NULL: S = 0), stopping early
 * when one meets kalman_tol; *S_out points at the last factor (one of ctl->S_a, ctl->S_b), the
 * R factor of the last update is left in the Kalman workspace for gpcgen_kf_gain. */
static gpcgen_status kalman_sweeps(gpcgen_controller *ctl, const gpcgen_real *S0, int budget,
                                   const gpcgen_real **S_out, int *iterations, int *converged,
                                   gpcgen_real *change)
{
    const size_t sz = (size_t)ctl->nxp * ctl->nxp;
    gpcgen_real *S = ctl->S_a, *Sn = ctl->S_b, *t;
    int it;

    if (S0 != NULL) {
        memcpy(S, S0, sz * sizeof(gpcgen_real));
    } else {
        memset(S, 0, sz * sizeof(gpcgen_real));
    }
    *converged = 0;
    *change = 0.0;
    for (it = 1; it <= budget; ++it) {
        gpcgen_real size, diff = 0.0;
        size_t q;
        gpcgen_kf_update(&ctl->kf, ctl->Ap, ctl->Cp, S, Sn);
        size = GG_SQRT(gpcgen_la_sumsq((int)sz, Sn));
        for (q = 0; q < sz; ++q) {
            gpcgen_real dq = Sn[q] - S[q];
            diff += dq * dq;
        }
        diff = GG_SQRT(diff);
        *change = size > GG_R(0.0) ? diff / size : (diff == GG_R(0.0) ? GG_R(0.0) : GG_INF);
        t = S;
        S = Sn;
        Sn = t;
        if (!isfinite(size) || !isfinite(diff)) {
            return GPCGEN_ERR_NONFINITE_RESULT;
        }
        if (diff <= ctl->tol * size) {
            *converged = 1;
            break;
        }
    }
    *iterations = it > budget ? budget : it;
    *S_out = S;
    return GPCGEN_OK;
}

/* The initial factor S_init on the model in ctl->Ap: the given S0, or the iteration from S = 0
 * to kalman_tol within kalman_max_iter updates (their count in *iterations). */
static gpcgen_status initial_factor(gpcgen_controller *ctl, gpcgen_real *S_init, int *iterations)
{
    const size_t sz = (size_t)ctl->nxp * ctl->nxp;
    const gpcgen_real *S;
    int converged;
    gpcgen_real change;
    gpcgen_status st;

    *iterations = 0;
    if (ctl->has_S0) {
        memcpy(S_init, ctl->S0, sz * sizeof(gpcgen_real));
        return GPCGEN_OK;
    }
    st = kalman_sweeps(ctl, NULL, ctl->max_iter, &S, iterations, &converged, &change);
    if (st != GPCGEN_OK) {
        return st;
    }
    if (!converged) {
        return GPCGEN_ERR_KALMAN_NOT_CONVERGED;
    }
    if (!gpcgen_la_finite((int)sz, S)) {
        return GPCGEN_ERR_NONFINITE_RESULT;
    }
    memcpy(S_init, S, sz * sizeof(gpcgen_real));
    return GPCGEN_OK;
}

/* Kalman on the model in ctl->Ap: kalman_sweeps updates warm-started from S_warm (prev->S at a
 * step, S_init at create and reset), the gain from the last of them. With kalman_sweeps = 0 a
 * step keeps prev's factor and gain; the preparation at create (prev == NULL) keeps S_init and
 * takes the gain from one update from it (its factor discarded), so the gain is that of S_init. */
static gpcgen_status kalman_step(gpcgen_controller *ctl, const gpcgen_real *S_warm,
                                 const gg_state *prev, gg_state *nw, gpcgen_stats *stats)
{
    const int nxp = ctl->nxp, ny = ctl->dims.ny;
    const size_t sz = (size_t)nxp * nxp;
    const gpcgen_real *S;
    int it, converged;
    gpcgen_real change;
    gpcgen_status st;

    if (prev != NULL && ctl->sweeps == 0) {
        memcpy(nw->S, prev->S, sz * sizeof(gpcgen_real));
        memcpy(nw->kfg, prev->kfg, (size_t)nxp * ny * sizeof(gpcgen_real));
        stats->kalman_converged = prev->stats.kalman_converged;
        stats->kalman_change = prev->stats.kalman_change;
        return GPCGEN_OK;
    }
    st = kalman_sweeps(ctl, S_warm, ctl->sweeps > 0 ? ctl->sweeps : 1, &S, &it, &converged,
                       &change);
    if (st != GPCGEN_OK) {
        return st;
    }
    st = gpcgen_kf_gain(&ctl->kf, nw->kfg);
    if (st != GPCGEN_OK) {
        return st;
    }
    if (ctl->sweeps > 0) {
        memcpy(nw->S, S, sz * sizeof(gpcgen_real));
        stats->kalman_iterations += it;
    } else {
        memcpy(nw->S, S_warm, sz * sizeof(gpcgen_real));
    }
    stats->kalman_converged = converged;
    stats->kalman_change = change;
    return GPCGEN_OK;
}

/* Everything that depends on the model, at the prior nw->xp, into nw: prev is the state whose
 * factor warm-starts the Kalman sweeps, or NULL for the preparation at create and reset, which
 * first makes the initial factor into S_init (and counts its updates in
 * stats->kalman_init_iterations); times and Kalman figures are added to stats. */
static gpcgen_status prepare(gpcgen_controller *ctl, const gg_state *prev, gpcgen_real *S_init,
                             gg_state *nw, gpcgen_stats *stats)
{
    const int nx = ctl->dims.nx, nu = ctl->dims.nu, nxp = ctl->nxp;
    gpcgen_status st;
    double t0, t1;
    int l;

    st = model_step(ctl, nw->xp, nw, stats);
    if (st != GPCGEN_OK) {
        return st;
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
    t0 = now(ctl);
    if (prev == NULL) {
        st = initial_factor(ctl, S_init, &stats->kalman_init_iterations);
        if (st != GPCGEN_OK) {
            return st;
        }
    }
    st = kalman_step(ctl, prev != NULL ? prev->S : S_init, prev, nw, stats);
    if (st != GPCGEN_OK) {
        return st;
    }
    t1 = now(ctl);
    stats->time_kalman += t1 - t0;
    st = ctl->solver->factor(ctl, nw);
    stats->time_gpc += now(ctl) - t1;
    return st;
}

/* Create and reset: the spare state as created at x0, u0 (NULL: zeros) and prepared there, the
 * initial factor into the spare S_init; both become current only when all of it succeeded with
 * finite values, so a failed reset leaves the controller as it was. */
static gpcgen_status initialise(gpcgen_controller *ctl, const gpcgen_real *x0,
                                const gpcgen_real *u0)
{
    gg_state *nw = &ctl->state[1 - ctl->active];
    gpcgen_real *S_init = ctl->S_init[1 - ctl->init_active];
    const int nxp = ctl->nxp, ny = ctl->dims.ny;
    double t0;
    gpcgen_status st;

    clear_state(ctl, nw, x0, u0);
    t0 = now(ctl);
    st = prepare(ctl, NULL, S_init, nw, &nw->stats);
    if (st != GPCGEN_OK) {
        return st;
    }
    if (!gpcgen_la_finite(nxp * nxp, nw->S) || !gpcgen_la_finite(nxp * ny, nw->kfg)) {
        return GPCGEN_ERR_NONFINITE_RESULT;
    }
    nw->stats.time_total = now(ctl) - t0;
    memcpy(ctl->x0, nw->xp, (size_t)nxp * sizeof(gpcgen_real));
    memcpy(ctl->u0, nw->u, (size_t)ctl->dims.nu * sizeof(gpcgen_real));
    ctl->active = 1 - ctl->active;
    ctl->init_active = 1 - ctl->init_active;
    return GPCGEN_OK;
}

/* The bounds on the sequence of this step (bounds.c): the unconstrained one if it meets them, else
 * the constrained solver's. Overwrites ctl->gpc.z and ctl->gpc.cost; *warn = 1 when the solver
 * stopped early. */
static gpcgen_status bounded_step(gpcgen_controller *ctl, gg_state *cur, gg_state *nw, int *warn)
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
    st = ctl->solver->bounded(&ctl->bounds, &m, nw->xhat, &cur->rows, &nw->rows, ctl->gpc.z, &ctl->gpc.cost,
                              &res);
    if (st != GPCGEN_OK) {
        return st;
    }
    *warn = res.warn;
    nw->stats.qp_iterations = res.iterations;
    nw->stats.qp_active = res.active;
    nw->stats.qp_status = (int)res.status;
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
    gg_state *cur, *nw;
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
    t0 = now(ctl);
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

    /* GPC with the prepared factorisation (eqs 8, 12-15) and the input (eq 16) */
    t1 = now(ctl);
    st = ctl->solver->solve(ctl, cur, nw, w);
    if (st != GPCGEN_OK) {
        goto fail;
    }
    nw->stats.qp_iterations = nw->stats.qp_active = nw->stats.qp_status = 0;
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
    nw->stats.time_gpc += now(ctl) - t1;
    if (given(&ctl->model.output_offset)) {
        gpcgen_real *outs[1];
        int lens[1];
        t1 = now(ctl);
        outs[0] = ctl->v0;
        lens[0] = nu;
        st = eval(ctl, &ctl->model.output_offset, nw->xhat, 1, outs, lens);
        if (st != GPCGEN_OK) {
            goto fail;
        }
        for (l = 0; l < nu; ++l) {
            nw->u_out[l] = nw->u[l] + ctl->v0[l];
        }
        nw->stats.time_model += now(ctl) - t1;
    } else {
        memcpy(nw->u_out, nw->u, (size_t)nu * sizeof(gpcgen_real));
    }
    nw->stats.time_feedback = now(ctl) - t0;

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
    nw->stats.time_total = now(ctl) - t0;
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
    const gg_state *st;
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

