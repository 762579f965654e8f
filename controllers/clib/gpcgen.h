/*
 * gpcgen.h - the compiled state-space GPC + square-root Kalman loop (C99).
 *
 * One sample of the loop (gpcgen_step), for a model X(k+1) = A X(k) + B u(k) + e, y = C X that
 * depends on the state (a parallel robot) or not (an LTI plant):
 *
 *   1. evaluate the model functions at the prior estimate X(k|k-1): the continuous
 *      Ac(X), Bc(X) [, c(X)] of the exact linearisation (paper 001, eqs 13-20) or the global
 *      robot + drive model (eqs 22-27), an input map T(x) and a force offset F0(x) if given;
 *   2. discretise with a zero-order hold, one matrix exponential of the augmented matrix by a
 *      truncated Taylor series at small norms, else by scaling and squaring of a diagonal Pade
 *      approximant (docs/conventions.md section 6);
 *   3. square-root Kalman: kalman_sweeps combined updates of the covariance factor (paper 000,
 *      eqs 24-27) per sample, warm-started from the last sample's factor (paper 000, Fig 5
 *      note), and the filter gain of the last of them;
 *   4. correction X(k|k) = X(k|k-1) + kfg (y(k) - C X(k|k-1)) (eq 29);
 *   5. prediction matrices (paper 000, eqs 7-8; incremental form eqs 4-6), the stacked system
 *      [Qy G; Qu] u = [Qy (w - f); 0] (eq 12) triangularised by Householder QR with a positive
 *      diagonal (eqs 13-14) and solved by back substitution (eq 15);
 *   6. input u(k) (absolute) or u(k) = u(k-1) + du(k) (incremental, eq 16), plus the output
 *      offset (the back-EMF voltage of the global model, paper 001 eq 25) if given;
 *   7. time update X(k+1|k) = A X(k|k) + B u(k) + e (eqs 28 and 30 are the same recursion).
 *
 * Steps 1-3 and the factorisation of step 5 depend on the model only; they are made at the end
 * of the previous sample, at the prior X(k|k-1) it has just computed, so u(k) costs only the
 * correction, the free response and the back substitution (gpcgen_stats.time_feedback), and a
 * step whose input drives the estimate where the model fails (a pose out of reach, a singular
 * input map) fails itself and changes nothing.
 *
 * Before the first step, gpcgen_create (and gpcgen_reset) make that preparation at x0: the model
 * there, its zero-order hold, the initial covariance factor S_init, then the kalman_sweeps updates
 * warm-started from S_init, the gain and the GPC factorisation, as a step would. S_init is the
 * setting S0 when given, else the iteration from S = 0 to convergence at x0 (kalman_max_iter,
 * kalman_tol); gpcgen_initial_factor returns it. So every step, the first included, does the same
 * bounded work (kalman_sweeps updates), and a controller created with S0 = the initial factor of
 * another gives the same numbers bit for bit.
 *
 * Memory is the caller's: gpcgen_memsize(dims) bytes, handed to gpcgen_create(). Nothing in the
 * library allocates, prints or exits. Every function that can fail returns a gpcgen_status; a
 * failed gpcgen_step leaves the controller exactly as it was, so the next good step gives the
 * result it would have given had the bad one never been made.
 *
 * Matrices are dense and column-major (element (i, j) of an m x n matrix at [i + j*m]), as in
 * CasADi's generated code. Every pointer member says its dimension.
 */
#ifndef GPCGEN_H
#define GPCGEN_H

#include <float.h>
#include <stddef.h>

#ifdef __cplusplus
extern "C" {
#endif

/* ------------------------------------------------------------------------------------------ */
/* the real type                                                                               */
/* ------------------------------------------------------------------------------------------ */

/* Every real number of the loop, its model functions included, is a gpcgen_real: double, or
 * float when the library (and everything that includes this header) is compiled with
 * -DGPCGEN_SINGLE, for targets with a single-precision FPU only (Cortex-M4F). It must equal
 * CasADi's casadi_real of the generated model code (CodeGenerator option "casadi_real": "float"
 * for single, modelgen.codegen.render_functions). GPCGEN_EPS is its machine epsilon. Only the
 * optional clock and the phase times of gpcgen_stats stay double in both: a float cannot hold a
 * time stamp to the microsecond. */
#ifdef GPCGEN_SINGLE
typedef float gpcgen_real;
#define GPCGEN_EPS FLT_EPSILON
#else
typedef double gpcgen_real;
#define GPCGEN_EPS DBL_EPSILON
#endif

/* ------------------------------------------------------------------------------------------ */
/* status                                                                                      */
/* ------------------------------------------------------------------------------------------ */

typedef enum {
    GPCGEN_OK = 0,
    GPCGEN_ERR_NULL_ARGUMENT,      /* a required pointer is NULL */
    GPCGEN_ERR_DIMENSIONS,         /* dims inconsistent, or not those of the model's functions */
    GPCGEN_ERR_SETTINGS,           /* a setting out of range (Ts, weights, Kalman budget, ...) */
    GPCGEN_ERR_NONFINITE_INPUT,    /* y or w holds NaN or Inf */
    GPCGEN_ERR_MODEL_FAILED,       /* a model function returned non-zero */
    GPCGEN_ERR_MODEL_NONFINITE,    /* the model at the estimate is not finite (a pose out of reach)
                                      or cannot be discretised */
    GPCGEN_ERR_SINGULAR,           /* [Qy G; Qu] without full column rank, or a singular
                                      innovation covariance */
    GPCGEN_ERR_KALMAN_NOT_CONVERGED, /* create or reset without S0: the iteration from S = 0 did
                                        not meet kalman_tol within kalman_max_iter updates */
    GPCGEN_ERR_NONFINITE_RESULT,   /* the step overflowed (finite but huge inputs) */
    GPCGEN_ERR_BOUNDS,             /* contradictory bounds: u_min > u_max, du_min > 0, du_max < 0,
                                      NaN, a lower bound of +inf or an upper one of -inf; or bounds
                                      given to a controller created without dims.constrained */
    GPCGEN_ERR_INFEASIBLE_INPUT,   /* u(k-1) outside [u_min, u_max] by more than the rate bounds
                                      can bring back in one step: no input meets both */
    GPCGEN_WARN_QP_NOT_SOLVED,     /* not a failure, the step is made: the constrained solver
                                      stopped at qp_max_iter iterations (or found, by rounding, no
                                      feasible step); u(k) is the last iterate's first move projected
                                      onto the input and rate bounds of the first step */
    GPCGEN_STATUS_COUNT
} gpcgen_status;

/* Symbolic name ("GPCGEN_ERR_SINGULAR") and one-line explanation of a status; never NULL. */
const char *gpcgen_status_name(gpcgen_status status);
const char *gpcgen_status_message(gpcgen_status status);

/* ------------------------------------------------------------------------------------------ */
/* model: CasADi-generated functions                                                           */
/* ------------------------------------------------------------------------------------------ */

/* CasADi's casadi_int (its default, long long int). The generated code must use the default. */
typedef long long gpcgen_int;

typedef int (*gpcgen_eval_fn)(const gpcgen_real **arg, gpcgen_real **res, gpcgen_int *iw,
                              gpcgen_real *w, int mem);
typedef int (*gpcgen_work_fn)(gpcgen_int *sz_arg, gpcgen_int *sz_res, gpcgen_int *sz_iw,
                              gpcgen_int *sz_w);
typedef const gpcgen_int *(*gpcgen_sparsity_fn)(gpcgen_int i);

/* One generated function <name>, by its entry points <name>, <name>_work, <name>_sparsity_in,
 * <name>_sparsity_out. eval == NULL means "not given" (for the optional functions). The
 * work sizes come from <name>_work (the *_SZ_* macros), never from guesswork; inputs and outputs
 * must be dense (checked at create against the sparsity patterns). The loop calls eval with
 * mem = 0: functions that need a memory checkout are not supported. */
typedef struct {
    gpcgen_eval_fn eval;
    gpcgen_work_fn work;
    gpcgen_sparsity_fn sparsity_in;
    gpcgen_sparsity_fn sparsity_out;
} gpcgen_function;

typedef enum {
    GPCGEN_CONTINUOUS = 0, /* linearization gives Ac, Bc [, c]; the loop discretises (ZOH) */
    GPCGEN_DISCRETE = 1    /* linearization gives A, B [, e] of the sampled model directly */
} gpcgen_time;

/* The model the loop controls. A robot's mechanical model: linearization = exact_linearization
 * (X -> Ac, Bc with nf = dof generalised-force columns), input_map = input_map (x -> R^T T,
 * dof x m, so that the inputs are the joint torques), force_offset = gravity_force (x -> Fg).
 * The global model: linearization = global_linearization (Xg -> Ac, Bc, c; affine = 1, nf = nu),
 * output_offset = back_emf (Xg -> ue). An LTI plant: a linearization with constant outputs. */
typedef struct {
    gpcgen_time time;
    int nx;          /* model state X */
    int nu;          /* model input u */
    int ny;          /* measured output y = C X */
    int nf;          /* columns of Bc: nu without input map, the map's rows with it */
    int np;          /* leading entries of X the input map and force offset take (the pose) */
    int affine;      /* 1: linearization has a third output c (nx), the affine term */
    gpcgen_function linearization; /* X (nx) -> Ac (nx x nx), Bc (nx x nf) [, c (nx)] */
    gpcgen_function input_map;     /* optional: x (np) -> T (nf x nu); the input matrix is Bc T */
    gpcgen_function force_offset;  /* optional: x (np) -> F0 (nf); adds Bc F0 to the affine term */
    gpcgen_function output_offset; /* optional: X (nx) -> v0 (nu), added to the applied input */
    const gpcgen_real *C;          /* ny x nx output matrix (copied at create) */
} gpcgen_model;

/* ------------------------------------------------------------------------------------------ */
/* dimensions and settings                                                                     */
/* ------------------------------------------------------------------------------------------ */

/* GPCGEN_SOLVER_AUTO takes the Riccati recursion when the condensed QR's work
 * (Nu nu)^2 (N ny + Nu nu) is at least GPCGEN_RICCATI_RATIO (without bounds) or
 * GPCGEN_RICCATI_RATIO_BOUNDED (with hard bounds: the active set against the interior point)
 * times the recursion's N (c^2 (c + ny) + GPCGEN_RICCATI_STAGE), c = nx + 2 nu: the crossovers
 * of gpcgen_step's time measured on random LTI models, nx = 2..14, N = 5..100 (docs/solvers.md
 * section 6). Soft output bounds: the condensed QR. */
#define GPCGEN_RICCATI_RATIO 10
#define GPCGEN_RICCATI_RATIO_BOUNDED 223
#define GPCGEN_RICCATI_STAGE 200

typedef enum {
    GPCGEN_SOLVER_CONDENSED = 0, /* Householder QR of the stacked [Qy G; Qu] (eqs 12-15) */
    GPCGEN_SOLVER_RICCATI = 1,   /* stage-wise square-root Riccati recursion and forward pass */
    GPCGEN_SOLVER_AUTO = 2       /* the faster one for the dims (see gpcgen_dims.solver) */
} gpcgen_solver;

/* Everything the memory size depends on. nxp = nx + nu (incremental) or nx (absolute) is the
 * length of the estimated state. */
typedef struct {
    int nx, nu, ny, nf, np;  /* as in gpcgen_model */
    int N;                   /* prediction horizon, N >= 1 */
    int Nu;                  /* control horizon, 1 <= Nu <= N */
    int N0;                  /* initial insensitivity, 0 <= N0 < N (rows k+1..k+N0 left out) */
    int incremental;         /* 0: absolute algorithm, 1: incremental (eqs 4-6, 16) */
    int nw;                  /* columns of the process-noise input G (nxp x nw) */
    int nq;                  /* columns of Sq (nw x nq), Qw = Sq Sq^T */
    int nr;                  /* columns of Sr (ny x nr), Rv = Sr Sr^T */
    int constrained;         /* 1: room for the bounds of the settings, 0: none */
    int nz;                  /* soft-bounded outputs z = Cz X (0: none; needs constrained = 1) */
    /* The condensed solver's active set holds at most qp_cap bounds (0, what a zeroed dims says:
     * the unknowns, Nu nu moves and a slack per finite soft bound, the most that can be
     * independent; else 1 .. Nu nu + 2 nz). Its memory is (Nu nu + 2 nz)^2 reals (the orthogonal
     * factor), qp_cap (qp_cap + 1) / 2 for the working set's triangle (in the spare prepared
     * state's factor storage when it fits there, always without soft bounds) and a few per bound
     * row: no row of the bounds is stored. A bound that would enter a full set ends the solve
     * (gpcgen_stats.qp_status 3, GPCGEN_WARN_QP_NOT_SOLVED). The interior point (riccati) does not
     * read it. */
    int qp_cap;
    /* The GPC's solver (docs/solvers.md): GPCGEN_SOLVER_CONDENSED (0, what a zeroed dims says), the
     * QR of [Qy G; Qu]; GPCGEN_SOLVER_RICCATI, the criterion stage by stage by a square-root
     * Riccati recursion, work linear in N (with bounds, hard and soft, by an interior-point
     * method); or GPCGEN_SOLVER_AUTO,
     * resolved from these dims alone by the rule of GPCGEN_RICCATI_RATIO and, with constrained = 1,
     * GPCGEN_RICCATI_RATIO_BOUNDED (the same dims always give the same solver; with nz > 0 the
     * condensed one). gpcgen_memsize reserves what
     * the resolved solver needs only: the condensed factorisation (and, constrained, the room of
     * its active-set method), or the stage arrays of the recursion (and, constrained, those of
     * its interior-point method). */
    gpcgen_solver solver;
    long sz_arg, sz_res, sz_iw, sz_w; /* work of the model functions (gpcgen_dims_from_model) */
} gpcgen_dims;

/* Fill nx, nu, ny, nf, np and the work sizes of dims from a model (maximum over its functions).
 * The horizons, the algorithm, the noise sizes, the bounds' sizes and the solver are left as
 * they are. */
gpcgen_status gpcgen_dims_from_model(const gpcgen_model *model, gpcgen_dims *dims);

typedef enum {
    GPCGEN_PREDICTOR = 0,           /* eq 28: control uses X(k|k-1) */
    GPCGEN_CORRECTOR_PREDICTOR = 1  /* eqs 29-30: control uses X(k|k) */
} gpcgen_observer;

typedef double (*gpcgen_clock_fn)(void *data); /* seconds, any origin (double in both precisions) */

typedef struct {
    gpcgen_real Ts;                 /* sampling period (s), > 0 (unused by a discrete model) */
    gpcgen_observer observer;
    const gpcgen_real *Qy;          /* ny x ny per-step square-root output weight */
    const gpcgen_real *Qu;          /* nu x nu per-step square-root weight of u (absolute) or du */
    const gpcgen_real *G;           /* nxp x nw process-noise input; NULL: identity (nw = nxp) */
    const gpcgen_real *Sq;          /* nw x nq, any factor of Qw = Sq Sq^T */
    const gpcgen_real *Sr;          /* ny x nr, any factor of Rv = Sr Sr^T */
    const gpcgen_real *x0;          /* nxp initial estimate X(0|-1); NULL: zeros */
    const gpcgen_real *u0;          /* nu model input before k = 0; NULL: zeros */
    const gpcgen_real *S0;          /* nxp x nxp lower-triangular initial covariance factor
                                       S_init (finite, zero above the diagonal; copied at
                                       create, used by every reset too); NULL: the iteration
                                       from S = 0 at x0 */
    int kalman_sweeps;              /* combined updates per sample, >= 0, fewer when one meets
                                       kalman_tol (0: the gain of S_init is kept: one update
                                       from S_init at create gives it, S stays S_init) */
    int kalman_max_iter;            /* budget of the iteration from S = 0 at create and reset,
                                       >= 1 */
    gpcgen_real kalman_tol;         /* stop at the first update j >= 2 of a call with
                                       ||K_j - K_j-1||_F <= tol ||K_j||_F (the filter gain's
                                       change, docs/conventions.md section 8), > 0 */
    gpcgen_real rank_rtol;          /* |R_jj| <= rank_rtol * max column norm: singular, >= 0 */
    gpcgen_clock_fn clock;          /* optional, for the phase times of gpcgen_stats */
    void *clock_data;
    /* Hard bounds (dims.constrained = 1), each nu entries or NULL (no bound); -inf / +inf entries
     * are no bound. u_min <= u(k+j) <= u_max and du_min <= du(k+j) <= du_max for j = 0..Nu-1,
     * with du(k) = u(k) - u(k-1) and u(k-1) the model input of the last step (u0 at the first),
     * du_min <= 0 <= du_max. The condensed solver solves them on the GPC's QR factor by a dual
     * active-set method warm-started from the last step's active set; the Riccati solver by
     * Mehrotra's primal-dual interior-point method, its Newton steps by the recursion with
     * barrier-weighted bound rows, warm-started from the last step's point (docs/solvers.md
     * sections 5-6; docs/embedding.md section 4 names their reference implementations). */
    const gpcgen_real *u_min, *u_max, *du_min, *du_max;
    /* Hard bounds on the applied input u_out = u + v0 that gpcgen_step writes (v0 the model's
     * output offset at the estimate, e.g. a drive's back-EMF compensation: then u_out is the
     * terminal voltage), nu entries each or NULL; +-inf entries are no bound. The step's v0 is
     * exact at k and held over the later steps: u_out_min - v0 <= u(k+j) <= u_out_max - v0 joins
     * [u_min, u_max] input by input (the tighter side holds; where the two intervals do not
     * meet, the point of the u_out interval nearest [u_min, u_max]). Without an output offset
     * v0 = 0. */
    const gpcgen_real *u_out_min, *u_out_max;
    int qp_max_iter;                /* cap on the active-set changes (condensed) or the
                                       interior-point iterations (riccati) of one step, >= 1 */
    /* Soft bounds on z(k+j) = Cz X(k+j) + Dz u(k+j-1) over the steps j = N0+1..N (dims.nz
     * outputs; u(k+j-1) the input held over the sample into step j, as the hard input bounds see
     * it): z_min - s_lo <= z <= z_max + s_hi, s >= 0, one slack per output and side shared over
     * the horizon, penalised by soft_weight s + soft_weight / (100 scale) s^2 (an exact penalty,
     * docs/solvers.md). */
    const gpcgen_real *Cz;          /* nz x nx; NULL: C (then nz = ny) */
    const gpcgen_real *Dz;          /* nz x nu; NULL: none (z = Cz X) */
    const gpcgen_real *z_min;       /* nz or NULL; +-inf entries: no bound */
    const gpcgen_real *z_max;       /* nz or NULL; +-inf entries: no bound */
    const gpcgen_real *soft_weight; /* nz, > 0; NULL: 1e6 each */
    int z_applied;                  /* incremental: 1 predicts z from u(k-1) as applied (the model
                                       input of the last step), 0 (default) from the estimate's
                                       input part X[nx:], which carries an input disturbance d: a
                                       drive current is (u(k-1) + d) / R_a there, u(k-1) / R_a in
                                       the motor */
    int z_output_offset;            /* 1: the first nu rows of Cz add Cv, the state map of the
                                       model's output offset at the prepared pose (v0(X) = Cv X
                                       for v0 linear in X[np:] at a fixed pose X[:np], as a
                                       drive's back-EMF is), updated with the model every sample:
                                       with Cz = 0 and Dz = I on those rows, z is the terminal
                                       voltage u + back-EMF over the horizon (needs an
                                       output_offset, nz >= nu, np < nx); 0 (default): none */
} gpcgen_settings;

/* The default tolerances. Double: kalman_tol 1e-12 (4504 eps), rank_rtol 1e-10 (4.5e5 eps).
 * Single: the same share of the type's digits, eps_single^p where eps_double^p is the double
 * value: kalman_tol 40 eps (4.8e-6), rank_rtol 320 eps (3.8e-5). The reason: the Kalman change
 * and the pivots of the QR carry a rounding of a few eps of their size, so the double values
 * cannot be met by a float, and the double values' multiples of eps (5.4e-4, 5.4e-2 in single)
 * would stop the Kalman iteration early and take well-posed GPC stacks for singular ones. The
 * constrained solver's and the filter gain's internal thresholds follow the same rule (qp.c) or
 * are eps-relative already (the gain's: 10 (ny + nxp) GPCGEN_EPS of the pre-array's size). */
#ifdef GPCGEN_SINGLE
#define GPCGEN_DEFAULT_KALMAN_TOL (40.0f * FLT_EPSILON)
#define GPCGEN_DEFAULT_RANK_RTOL (320.0f * FLT_EPSILON)
#else
#define GPCGEN_DEFAULT_KALMAN_TOL 1e-12
#define GPCGEN_DEFAULT_RANK_RTOL 1e-10
#endif

/* Defaults: Ts = 0 (must be set), predictor, all pointers NULL (S0 too), kalman_sweeps = 1,
 * kalman_max_iter = 10000, kalman_tol = GPCGEN_DEFAULT_KALMAN_TOL, rank_rtol =
 * GPCGEN_DEFAULT_RANK_RTOL, no clock, no bounds, qp_max_iter = 1000. */
void gpcgen_default_settings(gpcgen_settings *settings);

/* ------------------------------------------------------------------------------------------ */
/* the controller                                                                              */
/* ------------------------------------------------------------------------------------------ */

typedef struct gpcgen_controller gpcgen_controller;

/* Bytes of memory gpcgen_create needs for these dims (alignment slack included, so any
 * pointer will do): the arrays of the solver dims.solver resolves to, and no other's; 0 when dims
 * are inconsistent (dims.solver not a gpcgen_solver among them). */
size_t gpcgen_memsize(const gpcgen_dims *dims);

/* Lay out a controller in mem (gpcgen_memsize(dims) bytes, owned by the caller and kept alive
 * as long as the controller is used) and check dims against the model's functions and the
 * settings. The model's function pointers are copied; C and the settings' matrices are copied
 * into mem. Then the preparation at x0 (top of this file), which may fail like a step's:
 * GPCGEN_ERR_MODEL_FAILED, GPCGEN_ERR_MODEL_NONFINITE (the model at x0), GPCGEN_ERR_SINGULAR,
 * GPCGEN_ERR_KALMAN_NOT_CONVERGED, GPCGEN_ERR_NONFINITE_RESULT; a bad S0 is GPCGEN_ERR_SETTINGS.
 * On success *out points into mem; on any failure *out is NULL. */
gpcgen_status gpcgen_create(const gpcgen_dims *dims, const gpcgen_model *model,
                            const gpcgen_settings *settings, void *mem,
                            gpcgen_controller **out);

/* One sample. y: ny measured outputs y(k). w: N*ny reference values over the horizon,
 * w[i*ny + j] for output j at step k+1+i (rows of a C-ordered N x ny array). u_out: nu inputs
 * to apply from k to k+1 (the model input plus the output offset). On failure the state is
 * unchanged and u_out receives the input of the last successful step (zeros before the first),
 * so it is always finite. */
gpcgen_status gpcgen_step(gpcgen_controller *ctl, const gpcgen_real *y, const gpcgen_real *w,
                          gpcgen_real *u_out);

/* Start again from an initial estimate and input (NULL: zeros): the preparation at x0 of
 * gpcgen_create again (S_init = S0, or the iteration from S = 0 at the new x0), with its
 * statuses. A failed reset leaves the controller as it was. */
gpcgen_status gpcgen_reset(gpcgen_controller *ctl, const gpcgen_real *x0, const gpcgen_real *u0);

typedef struct {
    long steps;              /* successful steps since create or reset */
    int nxp;                 /* length of the estimated state */
    int kalman_iterations;   /* combined updates in the last successful step (after create or
                                reset: in their preparation): kalman_sweeps at most, fewer when
                                one meets kalman_tol, in every step alike */
    int kalman_init_iterations; /* updates of the iteration from S = 0 at the last create or
                                   reset (0 when S0 was given) */
    int kalman_converged;    /* whether the last of them met kalman_tol */
    gpcgen_real kalman_change; /* ||K_j - K_j-1||_F / ||K_j||_F of the last update (inf after a
                                  single update: it has no gain to compare with) */
    gpcgen_real cost;        /* criterion value at the applied sequence (eq 14: ||c_z||^2 without
                                active bounds) */
    int qp_iterations;       /* active-set changes (condensed) or interior-point iterations
                                (riccati) of the constrained solver in the last step */
    int qp_active;           /* bounds in its final working set (riccati: bounds whose multiplier
                                exceeds their slack) */
    int qp_status;           /* 0 optimal, 1 iteration cap, 2 no feasible step (rounding; the
                                active set only), 3 the working set at dims.qp_cap (the active
                                set only) */
    int qp_inverse;          /* 1 when the active set's triangular solves cost enough in the step
                                for it to make R_1^-1 (docs/solvers.md section 6), else 0 */
    double time_model;       /* seconds in the last step (only with a clock): model functions */
    double time_discretize;  /* zero-order hold */
    double time_kalman;      /* combined updates and gain */
    double time_gpc;         /* prediction matrices, stacked system, QR and back substitution */
    double time_feedback;    /* from the call to u(k): correction, GPC solve, output offset */
    double time_total;       /* the whole step */
} gpcgen_stats;

void gpcgen_get_stats(const gpcgen_controller *ctl, gpcgen_stats *stats);

/* Read-only views into the controller, valid until the next step or reset. "Prepared" means
 * made at the end of the last step for the next one (at the prior), see the top of this file. */
/* nxp: the estimate used for control at k */
const gpcgen_real *gpcgen_estimate(const gpcgen_controller *ctl);
/* nxp: X(k+1|k), the prior of the next step */
const gpcgen_real *gpcgen_prior(const gpcgen_controller *ctl);
/* nu: the first move, u or du */
const gpcgen_real *gpcgen_move(const gpcgen_controller *ctl);
/* nu: the model input u(k) */
const gpcgen_real *gpcgen_input(const gpcgen_controller *ctl);
/* nxp x ny: the prepared filter gain kfg (eq 27) for y(k+1) */
const gpcgen_real *gpcgen_filter_gain(const gpcgen_controller *ctl);
/* nxp x nxp, lower: the prepared covariance factor S */
const gpcgen_real *gpcgen_covariance_factor(const gpcgen_controller *ctl);
/* nxp x nxp, lower: S_init of the last create or reset (valid until the next reset), the S0 that
 * makes another controller of the same design start exactly as this one */
const gpcgen_real *gpcgen_initial_factor(const gpcgen_controller *ctl);
/* the prepared A (nx x nx), and B (nx x nu), e (nx) through the pointers that are not NULL */
const gpcgen_real *gpcgen_model_matrices(const gpcgen_controller *ctl, const gpcgen_real **B,
                                         const gpcgen_real **e);

/* ------------------------------------------------------------------------------------------ */
/* zero-order hold (also used by the loop)                                                     */
/* ------------------------------------------------------------------------------------------ */

/* Bytes of work gpcgen_zoh needs for nx states and nb input columns. */
size_t gpcgen_zoh_worksize(int nx, int nb);

/* A = expm(Ac Ts), Bd = int_0^Ts expm(Ac t) dt Bc: one exponential of [[Ac, Bc], [0, 0]] Ts by
 * the truncated Taylor series of degree 2, 3, 5, 7 or 10 when ||Ac Ts||_1 is at most its theta
 * (Al-Mohy and Higham 2011; at most 0.144), else by scaling and squaring of a diagonal Pade
 * approximant of degree 3, 5, 7, 9 or 13 (Higham 2005), the input columns scaled by powers of two
 * first; when the last states are first-order lags
 * (rows of Ac zero but for a diagonal -p with p Ts >= 1 and >= twice the rest's 1-norm, a robot's
 * drives), their part is split off exactly and only the rest's exponential is taken (zoh.c).
 * Ac: nx x nx, Bc: nx x nb, A: nx x nx, Bd: nx x nb, work: gpcgen_zoh_worksize bytes, aligned
 * for gpcgen_real. Returns GPCGEN_ERR_DIMENSIONS when nx (nx + nb) exceeds INT_MAX (its counts are
 * ints), GPCGEN_ERR_MODEL_NONFINITE for non-finite input, a norm that needs more than 64
 * squarings, or a singular Pade denominator. */
gpcgen_status gpcgen_zoh(int nx, int nb, const gpcgen_real *Ac, const gpcgen_real *Bc,
                         gpcgen_real Ts, gpcgen_real *A, gpcgen_real *Bd, void *work);

#ifdef __cplusplus
}
#endif

#endif /* GPCGEN_H */
