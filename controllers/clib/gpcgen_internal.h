/*
 * gpcgen_internal.h - private declarations of the loop's building blocks (not installed for
 * users: include gpcgen.h). Exported symbols carry the gpcgen_ prefix all the same.
 *
 * Storage: dense column-major, or "profile" storage for the GPC stack: column j starts at
 * M + off[j] and holds rows 0 .. row_end[j]-1; rows at and beyond row_end[j] are structurally
 * zero. Householder QR keeps a profile whose row_end is non-decreasing in j (every reflector's
 * support lies inside the profile of the columns it is applied to), so no fill-in escapes it.
 *
 * Workspace: the solvers (riccati.c, qp.c, ipm.c with ipm_rows.c and ipm_soft.c, bounds.c) take
 * caller-owned memory one way. gpcgen_<solver>_worksize(dims...) returns the bytes of its work,
 * and gpcgen_<solver>_init(state, mem, dims...) sets the state's dims and sizes and carves its
 * arrays out of mem (at least worksize bytes, aligned to 64 bytes; every array aligned for
 * gpcgen_real, in riccati.c, ipm.c and bounds.c each from a 64-byte boundary). Nothing else is
 * owned: the state holds pointers into mem only, init may be called again on the same memory,
 * and no function allocates, prints or exits. The loop takes each block from the controller's
 * memory (loop_layout.c) and calls init at create (bounds.c calls those of qp.c and ipm.c from
 * its own block). What lives across steps in the loop's double-buffered state (a prepared
 * factorisation: gpcgen_ric_size, gpcgen_gpc_profile_size; the condensed bound rows:
 * gpcgen_bounds_rows_worksize) is sized by its own function and laid out by the loop.
 */
#ifndef GPCGEN_INTERNAL_H
#define GPCGEN_INTERNAL_H

#include <math.h>
#include <stddef.h>

#include "gpcgen.h"

/* ---- the real type's arithmetic ------------------------------------------------------------ */

/* The math functions of gpcgen_real (the f variants in single precision, so that no double
 * arithmetic enters a single-precision build), its infinity, and GG_R(c) for a constant c of
 * the code: written once as a double literal, converted at compile time (exactly the literal in
 * double, the nearest float in single). */
#ifdef GPCGEN_SINGLE
#define GG_SQRT sqrtf
#define GG_FABS fabsf
#define GG_HYPOT hypotf
#define GG_COPYSIGN copysignf
#define GG_CEIL ceilf
#define GG_LOG2 log2f
#define GG_LDEXP ldexpf
#define GG_EXP expf
#define GG_INF HUGE_VALF
#else
#define GG_SQRT sqrt
#define GG_FABS fabs
#define GG_HYPOT hypot
#define GG_COPYSIGN copysign
#define GG_CEIL ceil
#define GG_LOG2 log2
#define GG_LDEXP ldexp
#define GG_EXP exp
#define GG_INF HUGE_VAL
#endif
#define GG_R(c) ((gpcgen_real)(c))

/* The larger of a and b (b when either is NaN) */
static inline gpcgen_real gg_max(gpcgen_real a, gpcgen_real b)
{
    return a > b ? a : b;
}

/* ---- linalg.c ---------------------------------------------------------------------------- */

/* 1 if all n entries are finite. */
int gpcgen_la_finite(int n, const gpcgen_real *x);

/* Euclidean norm without overflow or harmful underflow (scaled when the plain sum of squares
 * is not safe). */
gpcgen_real gpcgen_la_nrm2(int n, const gpcgen_real *x);

/* x^T y (n entries), four partial sums added as (s0 + s2) + (s1 + s3). The vector kernels are
 * inline: the solvers call them on short vectors (tens of entries), where a call costs as much
 * as the arithmetic; each copy is the same code, so the same sums in the same order. */
static inline gpcgen_real gpcgen_la_dot(int n, const gpcgen_real *restrict x, const gpcgen_real *restrict y)
{
    gpcgen_real s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
    int i = 0;
    for (; i + 4 <= n; i += 4) {
        s0 += x[i] * y[i];
        s1 += x[i + 1] * y[i + 1];
        s2 += x[i + 2] * y[i + 2];
        s3 += x[i + 3] * y[i + 3];
    }
    for (; i < n; ++i) {
        s0 += x[i] * y[i];
    }
    return (s0 + s2) + (s1 + s3);
}

/* Sum of squares (no scaling). */
static inline gpcgen_real gpcgen_la_sumsq(int n, const gpcgen_real *x)
{
    return gpcgen_la_dot(n, x, x);
}

/* y += a x (n entries), four at a time, which -O2 packs into vector registers (the plain loop it
 * leaves scalar); each entry is one product and one sum, as in the plain loop. */
static inline void gpcgen_la_axpy(int n, gpcgen_real a, const gpcgen_real *restrict x, gpcgen_real *restrict y)
{
    int i;
    for (i = 0; i + 4 <= n; i += 4) {
        y[i] += a * x[i];
        y[i + 1] += a * x[i + 1];
        y[i + 2] += a * x[i + 2];
        y[i + 3] += a * x[i + 3];
    }
    for (; i < n; ++i) {
        y[i] += a * x[i];
    }
}

/* C (m x n, ldc) = A (m x k, lda) B (k x n, ldb), or C += A B when accumulate is 1. */
void gpcgen_la_gemm(int m, int n, int k, const gpcgen_real *restrict A, int lda,
                    const gpcgen_real *restrict B, int ldb, gpcgen_real *restrict C, int ldc,
                    int accumulate);

/* Householder QR in place, n columns in profile storage (see above), LAPACK dlarfg reflectors
 * H = I - tau v v^T with v[k] = 1 implicit, then row k negated where needed so that
 * R[k][k] >= 0: Q^T = diag(sign) H_{n-1} ... H_0 (controllers.numerics.linalg, the numpy twin).
 * Requires row_end[k] > k and row_end non-decreasing. */
void gpcgen_la_qr(int n, gpcgen_real *M, const size_t *off, const int *row_end, gpcgen_real *tau,
                  gpcgen_real *sign);

/* b <- Q^T b for a factorisation by gpcgen_la_qr (b has row_end[n-1] entries at least). */
void gpcgen_la_apply_qt(int n, const gpcgen_real *restrict M, const size_t *off, const int *row_end,
                        const gpcgen_real *tau, const gpcgen_real *sign, gpcgen_real *restrict b);

/* Back substitution R x = b with the upper triangle of the profile factor; b is overwritten.
 * Returns 1 (and leaves b partly overwritten) if a diagonal element is zero. */
int gpcgen_la_solve_upper(int n, const gpcgen_real *restrict M, const size_t *off,
                          gpcgen_real *restrict b);

/* LU with partial pivoting of A (n x n, lda) in place; returns 1 on an exact zero pivot. */
int gpcgen_la_lu(int n, gpcgen_real *A, int lda, int *piv);

/* B (n x nrhs, ldb) <- A^-1 B with the factors of gpcgen_la_lu. */
void gpcgen_la_lu_solve(int n, int nrhs, const gpcgen_real *restrict A, int lda, const int *piv,
                        gpcgen_real *restrict B, int ldb);

/* ---- kalman.c ---------------------------------------------------------------------------- */

typedef struct {
    int nxp, ny, nr, nq;
    int mW, nW;            /* pre-array transposed: mW = max(nr + nxp + nq, ny + nxp) rows */
    const gpcgen_real *Sr;      /* ny x nr */
    const gpcgen_real *GQ;      /* nxp x nq: G Sq */
    const gpcgen_real *CGQ;     /* ny x nq: C G Sq */
    gpcgen_real sumsq_fixed;    /* ||Sr||_F^2 + ||C G Sq||_F^2 */
    gpcgen_real *W;             /* mW x nW, column-major */
    size_t *off;           /* nW column offsets of W */
    int *row_end;          /* nW: the rows of W each reflection touches (gpcgen_kf_profile) */
    gpcgen_real *tau, *sign;    /* nW */
    gpcgen_real *AS;            /* nxp x nxp */
    gpcgen_real *CAS;           /* ny x nxp */
    int *csel;             /* ny: the column of row i of C if every row is a unit row, else csel[0] = -1 */
    int nunit;             /* the last nunit rows of A are the unit rows e_i^T (A_g's [0, I], eq 5) */
    gpcgen_real top_scale;      /* Frobenius norm of the pre-array's first block row, last update */
} gpcgen_kf;

/* One combined update (paper 000, eqs 24-26): pre-array [[Sr, C A S, C G Sq], [0, A S, G Sq]]
 * triangularised from the right into [[Re, 0, 0], [Kb, S_next, 0]]. S and S_next are nxp x nxp
 * lower triangular (S may be zero). R factor kept in W for gpcgen_kf_gain. */
void gpcgen_kf_update(gpcgen_kf *kf, const gpcgen_real *A, const gpcgen_real *C,
                      const gpcgen_real *S, gpcgen_real *S_next);

/* Orders the columns of G Sq and C G Sq (nxp x nq and ny x nq, the noise inputs: any order gives
 * the same M M^T) by the first nonzero entry of [C G Sq; G Sq], and sets the profile of the
 * pre-array's QR from it: the rows of W that a noise input fills start at that column, and the
 * reflections of the columns before it leave them out (they are zero there). kf's sizes, Sr and
 * off must be set; GQ and CGQ are the arrays kf->GQ and kf->CGQ point at. */
void gpcgen_kf_profile(gpcgen_kf *kf, gpcgen_real *GQ, gpcgen_real *CGQ);

/* Sets kf->csel from C (ny x nxp): a measured-state selector (every row a unit row, as the
 * robots' measured positions) makes C A S a copy of rows of A S in gpcgen_kf_update. */
void gpcgen_kf_selector(gpcgen_kf *kf, const gpcgen_real *C);

/* kfg = Kb Re^-1 (eq 27) from the last update; GPCGEN_ERR_SINGULAR when a diagonal element of
 * Re is below 10 (ny + nxp) eps top_scale (controllers.estimation.kalman._gain). kfg: nxp x ny. */
gpcgen_status gpcgen_kf_gain(const gpcgen_kf *kf, gpcgen_real *kfg);

/* ---- gpc.c ------------------------------------------------------------------------------- */

typedef struct {
    int nx, nu, ny, N, Nu, N0, incremental;
    int m, n;              /* stacked system: m = (N - N0) ny + Nu nu rows, n = Nu nu columns */
    gpcgen_real rank_rtol;
    const gpcgen_real *Qy;      /* ny x ny */
    const gpcgen_real *Qu;      /* nu x nu */
    gpcgen_real *Tc, *Tn;       /* nx x ny: (C A^i)^T */
    gpcgen_real *At, *Bt, *QyT; /* nx x nx, nu x nx, ny x ny: transposes */
    gpcgen_real *h;             /* nu x ny: (C A^i B)^T */
    gpcgen_real *Qh;            /* N blocks nu x ny: (Qy C A^i B)^T */
    gpcgen_real *Qs;            /* N blocks nu x ny: (Qy sum_{t<=i} C A^t B)^T (step response) */
    gpcgen_real *f;             /* N ny: free response */
    gpcgen_real *x, *xn;        /* nx: free-response simulation */
    size_t *off;           /* n: column offsets of the stack's profile storage */
    int *row_end;          /* n */
    int *row_step;         /* m: output rows: step i >= 0; weight rows: -1 - block */
    int *row_index;        /* m: output index o, or input index l */
    gpcgen_real *rhs;           /* m */
    gpcgen_real *z;             /* n, in original order */
    gpcgen_real *c1;            /* n or NULL: receives c_1 of Q^T b (the stack's column order) */
    gpcgen_real cost;
} gpcgen_gpc;

/* Storage of the stack in profile form: sum of row_end over the columns (doubles). */
size_t gpcgen_gpc_profile_size(int nu, int ny, int N, int Nu, int N0);

/* Lay out the row order and profile (done once, at create): row_step, row_index, row_end, off
 * must point to arrays of m, m, n, n entries. */
void gpcgen_gpc_init(gpcgen_gpc *g);

/* Prediction matrices of the model A (nx x nx), B (nx x nu), C (ny x nx) and the factorisation of
 * the stacked matrix [Qy G; Qu] (eqs 8, 12-14) into M, tau, sign (profile storage, n each);
 * GPCGEN_ERR_SINGULAR when it has no full column rank. Depends on the model only. */
gpcgen_status gpcgen_gpc_factor(gpcgen_gpc *g, const gpcgen_real *A, const gpcgen_real *B,
                                const gpcgen_real *C, gpcgen_real *M, gpcgen_real *tau,
                                gpcgen_real *sign);

/* Free response from the estimate X (nxp) with the affine term e (nx), right-hand side for the
 * reference w (N ny), Q^T and back substitution with a factorisation of gpcgen_gpc_factor.
 * Leaves the decision sequence in g->z (Nu nu: u or du, block j for step k+j) and the cost in
 * g->cost. */
gpcgen_status gpcgen_gpc_solve(gpcgen_gpc *g, const gpcgen_real *A, const gpcgen_real *B,
                               const gpcgen_real *e, const gpcgen_real *C, const gpcgen_real *M,
                               const gpcgen_real *tau, const gpcgen_real *sign,
                               const gpcgen_real *X, const gpcgen_real *w);

/* ---- riccati.c --------------------------------------------------------------------------- */

typedef struct {
    int nx, nu, ny, N, Nu, N0, incremental;
    int n, cols, rows, pmax; /* n = nx + nu stage state, cols = nu + n, stage array rows, P rows */
    gpcgen_real rank_rtol;
    const gpcgen_real *Qy;      /* ny x ny */
    const gpcgen_real *Qu;      /* nu x nu */
    gpcgen_real *Ad, *At;       /* n x n: stage transitions with and without a decision */
    gpcgen_real *Bs;            /* n x nu: [B; I] */
    gpcgen_real *Cs;            /* ny x n: [C, 0] */
    gpcgen_real *P;             /* pmax x n: the cost to go's factor */
    size_t *off;           /* cols: dense column offsets of a stage array */
    int *row_end;          /* cols, all rows */
    gpcgen_real *b;             /* rows: a stage's targets */
    gpcgen_real *p;             /* pmax */
    gpcgen_real *cv;            /* Nu nu: c_j of every decision stage */
    gpcgen_real *fe;            /* N ny: free response of the affine term */
    gpcgen_real *wq;            /* N ny: Qy (w - fe) */
    gpcgen_real *x, *xn;        /* nx */
    gpcgen_real *xs, *xsn;      /* n */
    gpcgen_real *d, *yq;        /* max(nu, ny), ny */
    gpcgen_real *z;             /* Nu nu: the decisions, block j for step k+j (the GPC's z) */
    gpcgen_real cost;
} gpcgen_ric;

/* Reals of the N stage arrays (the prepared factorisation), and the tau / sign entries: N cols. */
size_t gpcgen_ric_size(int nx, int nu, int ny, int N);

/* Bytes of the recursion's work (gpcgen_internal.h's convention); gpcgen_ric_init lays it out and
 * sets the dims, the sizes and the dense column layout. rank_rtol, Qy, Qu and z (Nu nu, the
 * loop's decisions) are the caller's to set. */
size_t gpcgen_ric_worksize(int nx, int nu, int ny, int N, int Nu);
void gpcgen_ric_init(gpcgen_ric *r, void *mem, int nx, int nu, int ny, int N, int Nu, int N0, int incremental);

/* The stage model of the recursion, At, Ad, Bs, Cs, from A (nx x nx), B (nx x nu), C (ny x nx):
 * gpcgen_ric_factor builds it first; it is one copy, not part of the loop's double-buffered
 * state, so the loop rebuilds it from the state that stays current when a preparation fails. */
void gpcgen_ric_stage_model(gpcgen_ric *r, const gpcgen_real *A, const gpcgen_real *B,
                            const gpcgen_real *C);

/* Stage model of A (nx x nx), B (nx x nu), C (ny x nx) and the backward recursion's stage arrays
 * into W (gpcgen_ric_size reals), tau, sign (N cols each); GPCGEN_ERR_SINGULAR when a decision
 * block has a diagonal element at most rank_rtol times the largest decision column norm. */
gpcgen_status gpcgen_ric_factor(gpcgen_ric *r, const gpcgen_real *A, const gpcgen_real *B,
                                const gpcgen_real *C, gpcgen_real *W, gpcgen_real *tau, gpcgen_real *sign);

/* out (pr rows, leading dimension ldo) = P [Bs, Ad] (dec) or P At: pr x (nu + n) or pr x n, from
 * the blocks of r's stage model; tri: P (leading dimension ldp) is upper triangular. */
void gpcgen_ric_products(const gpcgen_ric *r, const gpcgen_real *P, int ldp, int pr, int tri, int dec,
                         gpcgen_real *out, int ldo);

/* xsn = Ad xs + Bs v (dec) or At xs (n entries each, distinct), by the stage model's blocks. */
void gpcgen_ric_advance(const gpcgen_ric *r, int dec, const gpcgen_real *xs, const gpcgen_real *v,
                        gpcgen_real *xsn);

/* Targets for the estimate X (nxp) and the reference w (N ny) shifted by the free response of
 * the affine term e (nx) of A, backward pass over them, forward pass: the decisions in r->z and
 * the criterion at them (eq 9) in r->cost. */
gpcgen_status gpcgen_ric_solve(gpcgen_ric *r, const gpcgen_real *A, const gpcgen_real *e, const gpcgen_real *C,
                               const gpcgen_real *W, const gpcgen_real *tau, const gpcgen_real *sign,
                               const gpcgen_real *X, const gpcgen_real *w);

/* ---- ipm.c ------------------------------------------------------------------------------- */

typedef enum {
    GPCGEN_QP_OPTIMAL = 0,   /* every side holds to rounding, multipliers dual feasible */
    GPCGEN_QP_MAX_ITER = 1,  /* the iteration cap was reached (the iterate is dual feasible) */
    GPCGEN_QP_INFEASIBLE = 2, /* a violated side that no step can satisfy */
    GPCGEN_QP_CAP = 3         /* a side would enter a working set at its cap (dims.qp_cap; the
                                 active set only; the iterate is dual feasible) */
} gpcgen_qp_status;

/* Soft output bounds z_min - s_lo <= z <= z_max + s_hi (z = Cz x(k+j) + off_j, N0 < j <= N), one
 * slack per finite side shared over the horizon, penalised by ||rho s - cslack||^2 (the exact
 * penalty soft_weight s + soft_weight / s_ref s^2 up to a constant), s >= 0. */
typedef struct {
    int nz, nlo, nhi;                 /* outputs; finite z_min, z_max entries (ns = nlo + nhi) */
    const int *zlo, *zhi;             /* nlo, nhi: the outputs of the lower, upper slacks */
    const gpcgen_real *Cz;            /* nz x nx */
    const gpcgen_real *Dz;            /* nz x nu on the stage state's u(k+j-1), or NULL */
    const gpcgen_real *z_min, *z_max; /* nz */
    const gpcgen_real *rho, *cslack;  /* ns: the penalty rows and their targets */
    const gpcgen_real *off;           /* N nz: offset of z(k+j) in row j - 1 (the affine term's
                                         free response) */
} gpcgen_ipm_soft;

/* The coefficient of the stage state's entry c (x(k+j) for c < nx, then u(k+j-1)) in soft
 * output l's z: Cz[l, c], then Dz[l, c - nx] (zero without Dz). */
gpcgen_real gpcgen_ipm_zcoef(const gpcgen_ipm_soft *sf, int l, int c, int nx);

typedef struct {
    int nx, nu, ny, N, Nu, N0, incremental;
    int n, cols, rows, pmax; /* stage state nx + nu, stage array columns nu + n and rows, P rows */
    int rt, ct;              /* room of a stage's bound block: rows 3 nu, columns 2 nu */
    int mc, m;               /* room for bound rows (4 nu Nu + 2 nz (N + 1)), rows of this solve */
    int mk, nb, coupled;     /* merged rows of this solve, per stage, any with a u(k+j-1) part */
    int ran;                 /* the last solve iterated (the unconstrained sequence broke a bound) */
    int warm;                /* a start is kept (gpcgen_ipm_keep) for the next solve */
    int shift;               /* the kept start is taken a stage on (gpcgen_ipm_keep's choice) */
    /* soft bounds (ns > 0): stage arrays of all N stages over [v_j | s | x | u], rs rows, cs
     * columns (nu + ns + n), P over [s | x | u] with ps = ns + pmax rows */
    int ns, rs, cs, ps;
    const gpcgen_ipm_soft *soft; /* the soft bounds of this solve (ns > 0) */
    gpcgen_real *W, *tau, *sign; /* Nu stage arrays rows x cols, Nu cols reflectors each (soft: N
                                    arrays rs x cs, N cs reflectors each) */
    gpcgen_real *WT, *tauT, *signT; /* Nu bound blocks rt x ct, Nu ct reflectors each */
    size_t *off, *offT;      /* cols, ct: column offsets of a stage array, of a bound block */
    int *row_end, *row_endT; /* cols, ct: the column profiles */
    size_t *offS, *offN;     /* cs: column offsets of a soft stage array with and without v_j */
    int *row_endS, *row_endN; /* cs: their profiles */
    gpcgen_real *P;          /* pmax x n (soft: ps x (ns + n)): the cost to go's factor */
    gpcgen_real *b, *bT, *p; /* rows (soft: rs), rt, pmax (soft: ps): a stage's targets, its bound
                                block's, the cost to go's */
    gpcgen_real *cv, *v, *dv, *bv, *gv, *xu, *ru, *dxu; /* Nu nu: c_j, point, step, best point,
                                                          gradient, u(k+j-1) of point and step,
                                                          input rows' residuals */
    gpcgen_real *s, *ds, *bs, *gs, *as; /* 2 nz: slacks of the point, of the step, of the best
                                           point, their gradient, stage 0's slack row weights */
    gpcgen_real *xs, *dxs;   /* (N + 1) n: stage states of the point and of the step */
    gpcgen_real *mu, *mun;   /* n: adjoint */
    gpcgen_real *tmp;        /* pmax */
    gpcgen_real *ry;         /* (N + 1) ny: the point's output residuals at N0 < j <= N (the
                                gradient's pass or the cold start makes them, the Newton steps
                                of that point read them) */
    gpcgen_real *h, *t, *lam, *dt, *dl, *dta, *dla, *rp, *gx, *w, *tg, *bt, *bl, *sd; /* mc each */
    gpcgen_real *sq;         /* mc: sqrt(w / 2) of each row */
    gpcgen_real *tk, *lk;    /* mc: the start kept for the next solve */
    gpcgen_real *ms, *mt;    /* 2 nu Nu: weight and target of each merged row */
    int *cj, *cl, *cb;       /* mc: stage, input (z row: output) and u(k+j-1) coefficient of a row */
    int *ck, *ca;            /* mc: kind (0 hard, 1 z row, 2 s >= 0) and slack of a row */
    int *first;              /* N + 2: first row of each stage */
    int *same;               /* N + 1: 1 where stage j + 1 has the rows of stage j (the warm start
                                takes its entries a stage on there) */
    int *kl, *kcb, *kup, *klo; /* 2 nu Nu: a merged row's input, u(k+j-1) coefficient, upper and
                                  lower bound row (-1: none) */
} gpcgen_ipm;

/* Bytes of work of the interior-point method (aligned for gpcgen_real), with room for nz soft
 * bounded outputs (2 nz slacks). */
size_t gpcgen_ipm_worksize(int nx, int nu, int ny, int N, int Nu, int nz);

/* Lay out its arrays in work (gpcgen_ipm_worksize bytes) for ns <= 2 nz slacks. */
void gpcgen_ipm_init(gpcgen_ipm *ip, void *work, int nx, int nu, int ny, int N, int Nu, int N0,
                     int incremental, int ns);

/* Keep the last solve's t and lambda as the start of the next one (the loop calls it when a step
 * succeeds; a solve that did not iterate keeps none), or forget the kept start. */
void gpcgen_ipm_keep(gpcgen_ipm *ip);
void gpcgen_ipm_forget(gpcgen_ipm *ip);
/* t and lambda of a solve from the kept start (ipm_rows.c), as it is or a stage on */
void gpcgen_ipm_warm_start(gpcgen_ipm *ip);

/* The problem of one solve: the Riccati solver r (after gpcgen_ric_solve: its stage model and
 * weighted targets) with the prepared stage arrays Wp, taup, signp of gpcgen_ric_factor (without
 * soft bounds); the hard bounds (nu each, +-inf: none; du_min <= 0 <= du_max) over the Nu moves
 * and the soft bounds soft (NULL when ns = 0: none) over the steps N0 < j <= N; X the estimate
 * (nx, and its u part for the incremental algorithm), base u(k-1); the iteration cap. */
typedef struct {
    const gpcgen_ric *r;
    const gpcgen_real *Wp, *taup, *signp;
    const gpcgen_real *u_min, *u_max, *du_min, *du_max;
    int has_u, has_du;
    const gpcgen_ipm_soft *soft;
    const gpcgen_real *X, *base;
    int max_iter;
} gpcgen_ipm_problem;

/* What a solve reports: its iterations, the bounds whose multiplier exceeds its slack (the
 * slacks' s >= 0 not counted) and the criterion at the iterate (eq 9, without the slack penalty). */
typedef struct {
    int iterations, active;
    gpcgen_real cost;
} gpcgen_ipm_result;

/* The criterion of pb under its bounds by Mehrotra's predictor-corrector (docs/solvers.md section
 * 5), started from the kept start (gpcgen_ipm_keep) or cold. z (Nu nu): in, the unconstrained
 * decisions; out, the last iterate (unchanged when it meets every bound: then 0 iterations, and
 * out->cost untouched). The slacks of the iterate are in ip->s. GPCGEN_QP_OPTIMAL, or
 * GPCGEN_QP_MAX_ITER at the cap (or when rounding breaks a step). */
gpcgen_qp_status gpcgen_ipm_solve(gpcgen_ipm *ip, const gpcgen_ipm_problem *pb, gpcgen_real *z,
                                  gpcgen_ipm_result *out);

/* The parts of the method in ipm_rows.c (the rows of a solve: from pb, G [v; xu; xs; s] row by row
 * into out, u(k+j-1) of the stage states for the decisions v from xu0, the barrier weights, the
 * merged rows' targets) and ipm_soft.c (the soft bounds' stage arrays, Newton step and forces),
 * and those of ipm.c they use (a stage's output residual into ry, its bound block). */
void gpcgen_ipm_rows(gpcgen_ipm *ip, const gpcgen_ipm_problem *pb);
void gpcgen_ipm_values(const gpcgen_ipm *ip, const gpcgen_real *v, const gpcgen_real *xu, const gpcgen_real *xs,
                       const gpcgen_real *s, gpcgen_real *out);
void gpcgen_ipm_state_inputs(const gpcgen_ipm *ip, const gpcgen_real *v, const gpcgen_real *xu0,
                             gpcgen_real *xu);
void gpcgen_ipm_weights(gpcgen_ipm *ip);
void gpcgen_ipm_merged_targets(gpcgen_ipm *ip);
void gpcgen_ipm_output_residual(const gpcgen_ipm *ip, const gpcgen_ric *r, int j, gpcgen_real *ry);
void gpcgen_ipm_bound_block(gpcgen_ipm *ip, const gpcgen_ric *r, int j);
void gpcgen_ipm_factor_soft(gpcgen_ipm *ip, const gpcgen_ric *r);
int gpcgen_ipm_newton_soft(gpcgen_ipm *ip, const gpcgen_ric *r);
gpcgen_real gpcgen_ipm_soft_forces(gpcgen_ipm *ip, const gpcgen_ric *r);

/* ---- qp.c -------------------------------------------------------------------------------- */


typedef struct {
    int nv, m;             /* unknowns, constraint rows */
    int cap;               /* the most active normals (<= nv) */
    int q;                 /* active normals */
    gpcgen_real *Q;             /* nv x cap: orthonormal columns, N = Q T for the q active normals N */
    gpcgen_real *T;             /* cap (cap + 1) / 2: the triangle T, packed by columns (in the
                                   work, or the caller's when laid out without it) */
    gpcgen_real *lam;           /* cap: multipliers of the active normals (least-distance form) */
    gpcgen_real *r, *y, *e;     /* cap each: T^-1 d, warm-start solve, re-orthogonalisation */
    gpcgen_real *v;             /* nv: the iterate v = R x - c */
    gpcgen_real *d, *zd;        /* nv each: Q^T n (q entries; a least-distance row while the
                                   norms are made), candidate normal */
    gpcgen_real *xu, *yv;       /* nv each: R^-1 c, R^-1 v */
    gpcgen_real vnorm;          /* ||v|| at the last choice */
    gpcgen_real *Axu, *Mv, *norms; /* m each: A x_u, M v, ||M_i|| (negative: not made yet) */
    gpcgen_real *clo, *chi;     /* m each: the sides' thresholds, b - PRIMAL_RTOL (|bound| + |A_i x_u|)
                                   (-inf: no bound): clo - M v > 0 (chi + M v > 0) when the lower
                                   (upper) side misses by more than the tolerance without the
                                   norm's term */
    int *rows, *sides;     /* cap: row and side (+1 upper, -1 lower) of each active normal */
    int *in_set;           /* m: side of the row in the working set, 0 if none */
    int batched;           /* the rows' norms made at once in this solve (gpcgen_qp_rows.norms) */
    int nmet;              /* rows with in_set QP_MET (qp.c) */
} gpcgen_qp;

/* The constraint rows as the solver reads them, none stored by it: times, A x (m) for x (nv);
 * ldrow, the least-distance row M_i = R^-T a_i (nv); solve, x = R^-1 x in place (1 on a zero
 * pivot); xu, Axu (or NULL: made by the solver), the unconstrained minimiser R^-1 c (nv) and
 * A of it (m) when the caller has them, R's pivots then non-zero; norms (or NULL), ||M_i|| of
 * the rows it can make at once into norms (m; a zero row: 1; the other entries as they are), 1
 * if it made them, 0 if not (yet), asked when a norm is needed until it answers 1. bounds.c
 * makes them from the structure of its rows; gpcgen_qp_solve from dense arrays. */
typedef struct {
    void *ctx;             /* the rows' own state: ldrow and solve may update it (bounds_rows.c
                              counts their work and makes R_1^-1), times only reads it */
    void (*times)(const void *ctx, const gpcgen_real *x, gpcgen_real *Ax);
    void (*ldrow)(void *ctx, int i, gpcgen_real *Mi);
    int (*solve)(void *ctx, gpcgen_real *x);
    int (*norms)(void *ctx, gpcgen_real *norms);
    const gpcgen_real *xu, *Axu;
} gpcgen_qp_rows;

/* Bytes of work for nv unknowns, m rows and at most cap active normals (1 <= cap <= nv; aligned
 * for gpcgen_real): nv cap (+ cap (cap + 1) / 2 with own_T: the triangle) reals and O(nv + m);
 * gpcgen_qp_worksize: cap = nv, own_T = 1. */
size_t gpcgen_qp_worksize_cap(int nv, int m, int cap, int own_T);
size_t gpcgen_qp_worksize(int nv, int m);

/* Lay out the solver's arrays in work (gpcgen_qp_worksize_cap bytes; gpcgen_qp_init: cap = nv,
 * own_T = 1). Without own_T, q->T is NULL: the caller points it at cap (cap + 1) / 2 reals of
 * its own before each solve. */
void gpcgen_qp_init_cap(gpcgen_qp *q, void *work, int nv, int m, int cap, int own_T);
void gpcgen_qp_init(gpcgen_qp *q, void *work, int nv, int m);

/* min ||R x - c||^2 s.t. lo <= A x <= hi (infinite sides: no bound) by the dual active-set method
 * on the least-distance form with M = A R^-1 (docs/solvers.md section 4), the rows given by ops.
 * working (m, or NULL): in, the warm-start sides (+1, -1, 0); out, the final working set. x (nv)
 * the minimiser (the last iterate unless optimal), mult (m, or NULL) the multipliers of J
 * (grad J + A^T mult = 0), *iterations additions plus removals. */
gpcgen_qp_status gpcgen_qp_solve_rows(gpcgen_qp *q, const gpcgen_qp_rows *ops, const gpcgen_real *c,
                                      const gpcgen_real *lo, const gpcgen_real *hi, int *working, int max_iter,
                                      gpcgen_real *x, gpcgen_real *mult, int *iterations);

/* The same on dense rows: R nv x nv upper (column-major), A, M = A R^-1: m x nv (column-major). */
gpcgen_qp_status gpcgen_qp_solve(gpcgen_qp *q, const gpcgen_real *R, const gpcgen_real *c,
                                 const gpcgen_real *A, const gpcgen_real *M, const gpcgen_real *lo,
                                 const gpcgen_real *hi, int *working, int max_iter, gpcgen_real *x,
                                 gpcgen_real *mult, int *iterations);

/* Back substitution R x = b (R: n x n upper, column-major), b overwritten; 1 on a zero pivot. */
int gpcgen_qp_back(int n, const gpcgen_real *R, gpcgen_real *b);

/* ---- bounds.c ----------------------------------------------------------------------------- */

/* The condensed rows of one preparation (double-buffered with the rest of the loop's state). */
typedef struct {
    gpcgen_real *Hz, *Hs; /* N nz x nu each (soft rows): the Markov parameters Cz A^i B of z and
                             their step response, of which the soft rows are made on demand */
    int *working;      /* mq: the final working set (warm start of the next step) */
    int warm;          /* working is a solve's final set (0: the cold set) */
    int shift;         /* the next step starts from working a step on (bounds.c, shift_predicts) */
    gpcgen_real *Cz;   /* nz x nx: the soft rows' state map of this preparation (settings' Cz, plus
                          the output offset's map with z_output_offset); NULL without soft rows */
} gpcgen_bounds_rows;

/* The bounds of the settings and the work of their solvers (bounds.c's header comment): the
 * condensed formulation (ipm = 0) or the Riccati solver's interior-point method (ipm = 1). */
typedef struct {
    int nx, nu, ny, N, Nu, N0, incremental, nzmax, ipm;
    int n;                 /* Nu nu moves */
    int has_u, has_du, has_uo, qp_max_iter, z_applied;
    int qp_cap;            /* the active set's most normals (dims.qp_cap; nv when 0 or above) */
    size_t spare;          /* reals of the spare state's factor storage the triangle may use (0: its own) */
    int qp_spare_T;        /* 1: the active set's triangle lives in the spare state's factor storage */
    size_t inv_at;         /* where R_1^-1 (packed) and n reals of scratch may follow it there */
    int inv_fits;          /* 1: the spare storage also holds them, n (n + 1) / 2 + n reals */
    gpcgen_real *u_min, *u_max, *du_min, *du_max; /* nu each, +-inf: no bound; u_min, u_max
                                                     those of the step (gpcgen_bounds_offset) */
    gpcgen_real *us_min, *us_max, *uo_min, *uo_max; /* nu each: the settings' u and u_out bounds */
    gpcgen_real *dz;            /* nu: u(k-1) - X[nx:] (z_applied, riccati) */
    /* soft output bounds on z = Cz X over the criterion steps: nz outputs, one slack per finite
     * z_min entry (zlo) then per finite z_max entry (zhi); nv unknowns, mq condensed rows */
    int nz, ns, nlo, nhi, nv, mq;
    int *zlo, *zhi;             /* nz each */
    gpcgen_real *Cz;            /* nz x nx */
    gpcgen_real *Dz;            /* nz x nu: z's input part (zero without settings.Dz) */
    int has_dz;                 /* settings.Dz given */
    int z_output_offset;        /* settings.z_output_offset */
    gpcgen_real *zmap, *zprobe; /* nu x nx, nx: the output offset's map and its probe state */
    gpcgen_real *z_min, *z_max; /* nz */
    gpcgen_real *rho, *cslack;  /* 2 nz: sqrt(w / s_ref) and -w / (2 rho) */
    gpcgen_real *Tz, *Tzn;      /* nz x nx twice: Cz A^i while the Markov parameters are made */
    gpcgen_real *fz, *xs, *xsn; /* N nz, nx, nx: free response of z */
    gpcgen_real *lo, *hi;       /* mq */
    gpcgen_real *xq, *cext, *Az; /* nv, nv, mq */
    gpcgen_qp qp;
    void *qp_work;
    gpcgen_ipm ipm_state;
    void *ipm_work;
} gpcgen_bounds;

/* ---- bounds_rows.c ------------------------------------------------------------------------- */

/* The rows of a step: the bounds, the preparation's soft blocks and its factor R_1 (profile
 * storage, column c at M + off[c], rows 0..c), with R = blockdiag(R_1, diag(rho)).
 * Their triangular solves with R_1 (a least-distance row for a choice's norm or an entering side,
 * R_1^-1 v for a choice) wait at every entry for the one before. With R_1^-1 at hand a
 * least-distance row is the sum of its rows that the row's entries weigh (du: one row; u, the
 * sums of the moves: a sum of rows) and R_1^-1 v a product, whose entries do not wait on each
 * other. The inverse costs n^3 / 6 multiply-adds; it is made once this step's solves have done
 * that much work (packed by columns, in the spare state's factor storage after the triangle, when
 * it fits), so a step costs at most about twice what the better of the two ways would, and a
 * step with few solves never makes it. */
typedef struct {
    const gpcgen_bounds *b;
    const gpcgen_bounds_rows *rows;
    const gpcgen_real *M;
    const size_t *off;
    gpcgen_real *room;    /* n (n + 1) / 2 reals for R_1^-1 and n of scratch, or NULL */
    gpcgen_real *inv;     /* R_1^-1 once made (= room), else NULL */
    gpcgen_real work;     /* multiply-adds of this step's triangular solves so far */
} gpcgen_step_rows;

/* sr for one step's rows, and ops reading them (xu, Axu: NULL); room: n (n + 3) / 2 reals for
 * R_1^-1 and its scratch, or NULL for none. */
void gpcgen_step_rows_init(gpcgen_step_rows *sr, gpcgen_qp_rows *ops, const gpcgen_bounds *b,
                           const gpcgen_bounds_rows *rows, const gpcgen_real *M, const size_t *off,
                           gpcgen_real *room);

/* What the bounds of a step read of the prepared state. */
typedef struct {
    const gpcgen_real *A, *B, *e;      /* the discrete model: nx x nx, nx x nu, nx */
    const gpcgen_real *M, *tau, *sign; /* its prepared factorisation (gpc.c's or riccati.c's) */
    const gpcgen_real *u;              /* u(k-1), the model input of the last step */
    const gpcgen_gpc *gpc;             /* condensed: the unconstrained solution (rhs), c1, off */
    const gpcgen_ric *ric;             /* riccati: the recursion after gpcgen_ric_solve */
    gpcgen_real *spare;                /* the spare state's factor storage, free until the step's
                                          preparation (the active set's triangle, qp_spare_T) */
} gpcgen_bounds_model;

/* What the bounds of a step report. */
typedef struct {
    int iterations, active, warn; /* warn: the solver stopped early */
    int inverse;                  /* the active set made R_1^-1 (bounds_rows.c) */
    gpcgen_qp_status status;
} gpcgen_bounds_result;

/* Bytes of the bounds' work for nz soft outputs; gpcgen_bounds_init lays it out. */
/* spare: the reals of a prepared state's factor storage (gpcgen_loop_state.Mg), which a step does
 * not use in the spare state until its preparation: the active set's triangle is laid out there
 * when it fits (gpcgen_bounds_model.spare), else in the bounds' work. */
size_t gpcgen_bounds_worksize(int nx, int nu, int ny, int N, int Nu, int N0, int incremental, int nz,
                              int ipm, int qp_cap, size_t spare);
void gpcgen_bounds_init(gpcgen_bounds *b, void *mem, int nx, int nu, int ny, int N, int Nu, int N0,
                        int incremental, int nz, int ipm, int qp_cap, size_t spare);

/* Bytes of one preparation's condensed rows (0 for ipm = 1); gpcgen_bounds_rows_init lays them out. */
size_t gpcgen_bounds_rows_worksize(int nx, int nu, int N, int Nu, int N0, int nz, int ipm);
void gpcgen_bounds_rows_init(gpcgen_bounds_rows *rows, void *mem, int nx, int nu, int N, int Nu, int N0, int nz,
                             int ipm);

/* The soft rows' state map of a preparation: the settings' Cz, plus b->zmap on its first nu rows
 * with z_output_offset (the caller has filled b->zmap at the prepared point). */
void gpcgen_bounds_rows_cz(const gpcgen_bounds *b, gpcgen_bounds_rows *rows);

/* The step's input bounds u_min, u_max from the settings' u and u_out bounds and the output
 * offset v0 (nu; NULL: zeros) of this step's estimate (gpcgen.h, u_out_min). */
void gpcgen_bounds_offset(gpcgen_bounds *b, const gpcgen_real *v0);

/* Settings without dims.constrained: GPCGEN_ERR_BOUNDS when they give any bound. */
gpcgen_status gpcgen_bounds_none(const gpcgen_settings *s);

/* Check and copy the bounds of the settings (C: the outputs' map, Cz's default), lay out the
 * constant rows (condensed) or the interior-point method (riccati). */
gpcgen_status gpcgen_bounds_setup(gpcgen_bounds *b, const gpcgen_settings *s, const gpcgen_real *C);

/* The cold working set of the condensed rows: the slacks at their bound s = 0. */
void gpcgen_bounds_cold(const gpcgen_bounds *b, gpcgen_bounds_rows *rows);

/* The condensed rows of the model A, B: the soft rows' Markov parameters (the hard rows need
 * nothing). */
void gpcgen_bounds_rows_prepare(gpcgen_bounds *b, const gpcgen_real *A, const gpcgen_real *B,
                                gpcgen_bounds_rows *rows);

/* The bounds on the decisions z (Nu nu, the unconstrained sequence on entry) of this step at the
 * estimate X: unchanged when it meets them, else the solver's, its first move projected onto
 * the first step's hard bounds, and *cost its criterion. rows: the condensed rows of cur's
 * preparation (their least-distance rows made on demand), next: the working set of the next
 * step (condensed; unused by the Riccati solver's, whose start the interior-point method keeps).
 * GPCGEN_ERR_INFEASIBLE_INPUT when u(k-1) cannot reach [u_min, u_max] in one move. */
gpcgen_status gpcgen_bounds_step_condensed(gpcgen_bounds *b, const gpcgen_bounds_model *cur,
                                           const gpcgen_real *X, gpcgen_bounds_rows *rows,
                                           gpcgen_bounds_rows *next, gpcgen_real *z, gpcgen_real *cost,
                                           gpcgen_bounds_result *res);
gpcgen_status gpcgen_bounds_step_riccati(gpcgen_bounds *b, const gpcgen_bounds_model *cur,
                                         const gpcgen_real *X, gpcgen_bounds_rows *rows,
                                         gpcgen_bounds_rows *next, gpcgen_real *z, gpcgen_real *cost,
                                         gpcgen_bounds_result *res);

/* ---- the controller (loop.c; loop_layout.c, loop_model.c, loop_kalman.c) ------------------- */

/* The layout of gpcgen_controller, private to the library: loop.c is the controller's create,
 * reset and step and the table of the two solvers; loop_layout.c its memory, loop_model.c the
 * model functions, loop_kalman.c the Kalman sweeps. */

#define GG_ALIGN 64
#define GG_MAX_DIM 100000 /* guard against size overflow, far above any use */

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
} gpcgen_loop_state;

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
    const struct gpcgen_loop_solver *solver; /* dims.solver resolved: the table entry of its functions */
    gpcgen_ric ric;
    void *ric_work;
    /* bounds (dims.constrained): bounds.c */
    int constrained;
    gpcgen_bounds bounds;
    void *bounds_work;
    gpcgen_loop_state state[2];
    int active;
};

typedef struct {
    char *base; /* NULL: only count */
    size_t used;
} gpcgen_arena;

/* The next block of the arena, from a GG_ALIGN boundary (NULL when only counting). */
void *gpcgen_take(gpcgen_arena *a, size_t bytes);

#define TAKE_D(a, n) ((gpcgen_real *)gpcgen_take((a), (size_t)(n) * sizeof(gpcgen_real)))
#define TAKE_I(a, n) ((int *)gpcgen_take((a), (size_t)(n) * sizeof(int)))
#define TAKE_Z(a, n) ((size_t *)gpcgen_take((a), (size_t)(n) * sizeof(size_t)))

/* The functions of one solver of the GPC criterion: the table below is indexed by the resolved
 * gpcgen_solver, and it is the one place the loop branches on the solver (auto_solver resolves
 * GPCGEN_SOLVER_AUTO from the dims). */
typedef struct gpcgen_loop_solver {
    int ipm; /* the bounds' formulation (bounds.c): the interior-point method on the recursion (1)
                or the condensed rows of the active-set method (0) */
    /* its own arrays, and the sizes of the prepared factorisation in a state: *fac reals of Mg,
     * *nt of tau and sign (a->base NULL: only count) */
    void (*layout)(const gpcgen_dims *d, gpcgen_arena *a, gpcgen_controller *c, size_t *fac, size_t *nt);
    void (*init)(gpcgen_controller *ctl);
    /* the factorisation of the model of nw (and, constrained, what the bounds prepare of it) */
    gpcgen_status (*factor)(gpcgen_controller *ctl, gpcgen_loop_state *nw);
    /* the unconstrained decisions into ctl->gpc.z and their cost into ctl->gpc.cost */
    gpcgen_status (*solve)(gpcgen_controller *ctl, const gpcgen_loop_state *cur, gpcgen_loop_state *nw, const gpcgen_real *w);
    /* constrained: the bounds of a step (bounds.c), a state's bound rows as created, and the
     * warm start of the interior-point method kept after a step or forgotten at a reset */
    gpcgen_status (*bounded)(gpcgen_bounds *b, const gpcgen_bounds_model *cur, const gpcgen_real *X,
                             gpcgen_bounds_rows *rows, gpcgen_bounds_rows *next, gpcgen_real *z,
                             gpcgen_real *cost, gpcgen_bounds_result *res);
    void (*clear)(gpcgen_controller *ctl, gpcgen_loop_state *st);
    void (*committed)(gpcgen_controller *ctl);
    void (*reset)(gpcgen_controller *ctl);
    /* after a failed preparation: what of the solver is not in the state, rebuilt from cur */
    void (*restore)(gpcgen_controller *ctl, const gpcgen_loop_state *cur);
} gpcgen_loop_solver;

/* loop.c: the table entry of the solver the dims resolve to. */
const gpcgen_loop_solver *gpcgen_loop_solver_of(const gpcgen_dims *d);

/* loop_layout.c: 1 if the dims are consistent and in range; every array laid out in a (a->base
 * NULL: only the size is computed, ctl may be NULL). */
int gpcgen_loop_dims_ok(const gpcgen_dims *d);
void gpcgen_loop_layout(const gpcgen_dims *d, gpcgen_arena *a, gpcgen_controller *ctl);

/* loop_model.c: the clock (0 without one); 1 if a model function is given; the model's functions
 * against the dims; f(x) into out (n_out outputs of out_len entries, checked finite); the
 * discrete model at X into nw (the model functions' and the hold's times added to stats). */
double gpcgen_loop_now(const gpcgen_controller *ctl);
int gpcgen_loop_given(const gpcgen_function *f);
gpcgen_status gpcgen_loop_check_model(const gpcgen_model *mo, const gpcgen_dims *d);
gpcgen_status gpcgen_loop_eval(gpcgen_controller *ctl, const gpcgen_function *f, const gpcgen_real *x,
                               int n_out, gpcgen_real *const *out, const int *out_len);
gpcgen_status gpcgen_loop_model_step(gpcgen_controller *ctl, const gpcgen_real *X, gpcgen_loop_state *nw,
                                     gpcgen_stats *stats);
/* The state map of the output offset at the pose X[:np] into map (nu x nx): column c >= np is
 * v0 at [X[:np]; e_c], the columns of the pose are zero; probe (nx) is work. */
gpcgen_status gpcgen_loop_output_map(gpcgen_controller *ctl, const gpcgen_real *X, gpcgen_real *map,
                                     gpcgen_real *probe);

/* loop_kalman.c: the initial factor S_init on the model in ctl->Ap (the given S0, or the
 * iteration from S = 0), and the sweeps of a preparation warm-started from S_warm (prev NULL: at
 * create and reset). */
gpcgen_status gpcgen_loop_initial_factor(gpcgen_controller *ctl, gpcgen_real *S_init, int *iterations);
gpcgen_status gpcgen_loop_kalman_step(gpcgen_controller *ctl, const gpcgen_real *S_warm,
                                      const gpcgen_loop_state *prev, gpcgen_loop_state *nw, gpcgen_stats *stats);

#endif /* GPCGEN_INTERNAL_H */
