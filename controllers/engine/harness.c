/*
 * harness.c - closed-loop test harness: a generated nonlinear plant, the compiled loop as the
 * controller, and the CSV log of controllers.engine.log (t, w.., y.., u.., du.., xhat..).
 *
 *   harness CONFIG LOG.csv [TIMES.csv]     run the closed loop, write the log (and step times)
 *   harness --fuzz CONFIG STEPS SEED        feed the controller STEPS random measurements and
 *                                           references (finite, huge, NaN, Inf), check that every
 *                                           output stays finite; prints the count per status
 *                                           (and resets the controller after 100 failures in a row)
 *
 * The plant and model functions are named at compile time (controllers/engine/harness.py builds it):
 *   -DGG_LINEARIZATION=<fn>   model linearization (required)
 *   -DGG_INPUT_MAP=<fn>       optional input map      -DGG_FORCE_OFFSET=<fn>  optional force offset
 *   -DGG_OUTPUT_OFFSET=<fn>   optional output offset  -DGG_PLANT_STEP=<fn>    plant (X, u, Ts) -> X+
 *   -DGG_DISCRETE             the model is discrete (default continuous)
 *   -DGG_AFFINE               the linearization has the affine output c
 * each <fn> being a CasADi-generated function with its _work and _sparsity_* entry points.
 *
 * CONFIG is text: entries "name rows cols v_00 v_10 ..." (values column-major), in any order:
 *   samples, Ts, N, Nu, N0, incremental, observer (0 predictor, 1 corrector-predictor),
 *   kalman_sweeps, kalman_max_iter, kalman_tol, rank_rtol, preview (1 1 scalars); profile
 *   (optional 1 1 scalar, default 1: 0 leaves the phase clock off, TIMES then holds totals only);
 *   C (ny x nx), Qy, Qu, Sq, Sr, G (optional), x0 (optional, nxp x 1), u0 (optional), S0 (optional,
 *   nxp x nxp: the initial covariance factor, gpcgen_settings.S0); plant_x0 (npx x 1), plant_C
 *   (ny x npx); w ((samples + N) x ny): the setpoint at each sample;
 *   noise (samples x ny, optional): measurement noise added to y(k); or noise_std (ny x 1) and
 *   noise_seed (1 x 1): normal noise from the generator below;
 *   dist_input (n x (1 + nu)), dist_output (n x (1 + ny)), optional: rows [k_start, value..],
 *   a constant disturbance added to the plant input (over [k, k+1)) or to y(k) from k_start on.
 *
 * Noise generator (deterministic, the same in controllers/engine/harness.py): splitmix64 from the seed,
 * uniforms u = (x >> 11) * 2^-53 from the top 53 bits, normal by Box-Muller
 * z = sqrt(-2 ln(1 - u1)) cos(2 pi u2), one pair of draws per value.
 *
 * Precision: the loop's gpcgen_real (-DGPCGEN_SINGLE: float, with the model functions generated
 * for casadi_real float); the config is read in double and converted, the plant step, the
 * measurement and its noise stay double (the plant is the truth, not part of the controller),
 * and the log is written from the loop's numbers converted back to double.
 *
 * Exit status: 0 done; 1 bad usage, config or file; 2 gpcgen_create failed; 3 a step failed
 * (the message names the sample and the status); 4 (fuzz) a non-finite output or estimate, or a
 * status out of range.
 */
#define _POSIX_C_SOURCE 199309L

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "gpcgen.h"

#define GG_CAT_(a, b) a##b
#define GG_CAT(a, b) GG_CAT_(a, b)
#define GG_DECLARE_T(name, real)                                                             \
    int name(const real **arg, real **res, gpcgen_int *iw, real *w, int mem);                \
    int GG_CAT(name, _work)(gpcgen_int *sz_arg, gpcgen_int *sz_res, gpcgen_int *sz_iw,       \
                            gpcgen_int *sz_w);                                               \
    const gpcgen_int *GG_CAT(name, _sparsity_in)(gpcgen_int i);                              \
    const gpcgen_int *GG_CAT(name, _sparsity_out)(gpcgen_int i);
#define GG_DECLARE(name) GG_DECLARE_T(name, gpcgen_real)
#define GG_FUNCTION(name)                                                                    \
    {                                                                                        \
        name, GG_CAT(name, _work), GG_CAT(name, _sparsity_in), GG_CAT(name, _sparsity_out)   \
    }

#ifndef GG_LINEARIZATION
#error "GG_LINEARIZATION must name the model's linearization function"
#endif
#ifndef GG_PLANT_STEP
#error "GG_PLANT_STEP must name the plant's step function"
#endif
GG_DECLARE(GG_LINEARIZATION)
GG_DECLARE_T(GG_PLANT_STEP, double) /* the plant is the truth: double in both precisions */
#ifdef GG_INPUT_MAP
GG_DECLARE(GG_INPUT_MAP)
#endif
#ifdef GG_FORCE_OFFSET
GG_DECLARE(GG_FORCE_OFFSET)
#endif
#ifdef GG_OUTPUT_OFFSET
GG_DECLARE(GG_OUTPUT_OFFSET)
#endif

/* ---- config ------------------------------------------------------------------------------ */

#define MAX_ENTRIES 64

typedef struct {
    char name[32];
    int rows, cols;
    double *v;        /* as read */
    gpcgen_real *r;   /* the same values in the loop's real type (for its settings) */
} entry;

typedef struct {
    entry e[MAX_ENTRIES];
    int n;
} config;

static void config_free(config *c)
{
    int i;
    for (i = 0; i < c->n; ++i) {
        free(c->e[i].v);
        free(c->e[i].r);
    }
    c->n = 0;
}

static int config_read(const char *path, config *c)
{
    FILE *f = fopen(path, "r");
    char name[32];
    c->n = 0;
    if (f == NULL) {
        fprintf(stderr, "harness: cannot open config %s\n", path);
        return 1;
    }
    while (fscanf(f, "%31s", name) == 1) {
        entry *e;
        long k, count;
        if (c->n == MAX_ENTRIES) {
            fprintf(stderr, "harness: %s: more than %d entries\n", path, MAX_ENTRIES);
            fclose(f);
            return 1;
        }
        e = &c->e[c->n];
        if (fscanf(f, "%d %d", &e->rows, &e->cols) != 2 || e->rows < 0 || e->cols < 0) {
            fprintf(stderr, "harness: %s: entry %s: expected rows and cols\n", path, name);
            fclose(f);
            return 1;
        }
        count = (long)e->rows * e->cols;
        e->v = (double *)malloc((size_t)(count > 0 ? count : 1) * sizeof(double));
        e->r = (gpcgen_real *)malloc((size_t)(count > 0 ? count : 1) * sizeof(gpcgen_real));
        if (e->v == NULL || e->r == NULL) {
            free(e->v);
            free(e->r);
            fclose(f);
            return 1;
        }
        strcpy(e->name, name);
        ++c->n;
        for (k = 0; k < count; ++k) {
            if (fscanf(f, "%lf", &e->v[k]) != 1) {
                fprintf(stderr, "harness: %s: entry %s: expected %ld numbers\n", path, name, count);
                fclose(f);
                return 1;
            }
            e->r[k] = (gpcgen_real)e->v[k];
        }
    }
    fclose(f);
    return 0;
}

static const entry *find(const config *c, const char *name)
{
    int i;
    for (i = 0; i < c->n; ++i) {
        if (strcmp(c->e[i].name, name) == 0) {
            return &c->e[i];
        }
    }
    return NULL;
}

/* entry of the given shape (rows/cols < 0: any); NULL and a message when missing or ill-shaped */
static const entry *need(const config *c, const char *name, int rows, int cols, int optional)
{
    const entry *e = find(c, name);
    if (e == NULL) {
        if (!optional) {
            fprintf(stderr, "harness: config: missing entry %s\n", name);
        }
        return NULL;
    }
    if ((rows >= 0 && e->rows != rows) || (cols >= 0 && e->cols != cols)) {
        fprintf(stderr, "harness: config: entry %s: expected %d x %d, got %d x %d\n", name, rows,
                cols, e->rows, e->cols);
        return NULL;
    }
    return e;
}

static int scalar(const config *c, const char *name, double *out)
{
    const entry *e = need(c, name, 1, 1, 0);
    if (e == NULL) {
        return 1;
    }
    *out = e->v[0];
    return 0;
}

/* ---- noise ------------------------------------------------------------------------------- */

static uint64_t splitmix64(uint64_t *state)
{
    uint64_t z = (*state += 0x9E3779B97F4A7C15ULL);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    return z ^ (z >> 31);
}

static double uniform01(uint64_t *state)
{
    return (double)(splitmix64(state) >> 11) * (1.0 / 9007199254740992.0);
}

static double normal(uint64_t *state)
{
    const double u1 = uniform01(state);
    const double u2 = uniform01(state);
    return sqrt(-2.0 * log(1.0 - u1)) * cos(6.283185307179586 * u2);
}

/* ---- timing ------------------------------------------------------------------------------ */

static double seconds(void *unused)
{
    struct timespec ts;
    (void)unused;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* ---- fuzz ------------------------------------------------------------------------------- */

/* one random value: plausible (around centre), moderately large, huge, tiny, zero or non-finite */
static double fuzz_value(uint64_t *st, double centre)
{
    const double r = uniform01(st);
    const double sgn = uniform01(st) < 0.5 ? -1.0 : 1.0;
    if (r < 0.55) {
        return centre + 1e-3 * normal(st);
    }
    if (r < 0.70) {
        return sgn * pow(10.0, 4.0 * uniform01(st));
    }
    if (r < 0.80) {
        return sgn * pow(10.0, 300.0 * uniform01(st));
    }
    if (r < 0.85) {
        return sgn * pow(10.0, -300.0 * uniform01(st));
    }
    if (r < 0.90) {
        return 0.0;
    }
    if (r < 0.95) {
        return sgn * HUGE_VAL;
    }
    return nan("");
}

static int all_finite(int n, const gpcgen_real *x)
{
    int i = 0;
    while (i < n && isfinite(x[i])) {
        ++i;
    }
    return i == n;
}

static int fuzz(gpcgen_controller *ctl, int nu, int ny, int nxp, int N, const double *centre,
                const gpcgen_real *x0, const gpcgen_real *u0, long steps, uint64_t seed)
{
    long counts[GPCGEN_STATUS_COUNT];
    long k, code, bad = 0, resets = 0, failing = 0;
    int i, j;
    gpcgen_real *y = (gpcgen_real *)malloc((size_t)ny * sizeof(gpcgen_real));
    gpcgen_real *w = (gpcgen_real *)malloc((size_t)N * ny * sizeof(gpcgen_real));
    gpcgen_real *u = (gpcgen_real *)malloc((size_t)nu * sizeof(gpcgen_real));
    uint64_t st = seed;
    if (y == NULL || w == NULL || u == NULL) {
        free(y);
        free(w);
        free(u);
        return 1;
    }
    memset(counts, 0, sizeof(counts));
    for (k = 0; k < steps; ++k) {
        /* most samples entirely plausible, so that the loop keeps running between the bad ones */
        const int plausible = uniform01(&st) < 0.5;
        gpcgen_status status;
        for (j = 0; j < ny; ++j) {
            const double yj = plausible ? centre[j] + 1e-3 * normal(&st)
                                        : fuzz_value(&st, centre[j]);
            y[j] = (gpcgen_real)yj;
        }
        for (i = 0; i < N; ++i) {
            for (j = 0; j < ny; ++j) {
                w[(size_t)i * ny + j] = (gpcgen_real)(plausible || uniform01(&st) < 0.9
                                                          ? centre[j] + 1e-3 * normal(&st)
                                                          : fuzz_value(&st, centre[j]));
            }
        }
        status = gpcgen_step(ctl, y, w, u);
        code = (long)status; /* a long: with -fshort-enums the enum may be unsigned */
        if (code < 0 || code >= (long)GPCGEN_STATUS_COUNT) {
            fprintf(stderr, "harness: fuzz step %ld: status %ld out of range\n", k, code);
            ++bad;
            continue;
        }
        ++counts[status];
        if (!all_finite(nu, u) || !all_finite(nxp, gpcgen_estimate(ctl))
            || !all_finite(nxp, gpcgen_prior(ctl))) {
            fprintf(stderr, "harness: fuzz step %ld: a non-finite output (status %s)\n", k,
                    gpcgen_status_name(status));
            ++bad;
        }
        /* a huge but finite reference is followed faithfully, and the estimate it leads to can
         * make every later step fail (the model there is not finite): start again, as an
         * application would on a run of failures */
        failing = status == GPCGEN_OK || status == GPCGEN_WARN_QP_NOT_SOLVED ? 0 : failing + 1;
        if (failing == 100) {
            gpcgen_reset(ctl, x0, u0);
            failing = 0;
            ++resets;
        }
    }
    printf("fuzz steps %ld non-finite %ld resets %ld\n", steps, bad, resets);
    for (i = 0; i < GPCGEN_STATUS_COUNT; ++i) {
        printf("%s %ld\n", gpcgen_status_name((gpcgen_status)i), counts[i]);
    }
    free(y);
    free(w);
    free(u);
    return bad > 0 ? 4 : 0;
}

/* ---- main -------------------------------------------------------------------------------- */

/* the sparsity of the plant step's input i (its size: sp_in(i)[0]) */
static const gpcgen_int *sp_in(gpcgen_int i)
{
    return GG_CAT(GG_PLANT_STEP, _sparsity_in)(i);
}

/* one run: the config, the controller, the entries the loop reads, its buffers and log rows */
typedef struct {
    config cfg;
    gpcgen_model model;
    gpcgen_dims dims;
    gpcgen_settings set;
    gpcgen_controller *ctl;
    void *mem;
    const entry *ex0, *eu0, *epx0, *epC, *ew, *enoise, *estd, *eseed, *edi, *edo;
    double Ts, preview;
    int samples, nx, nu, ny, nxp, npx, N, ncol;
    const double **parg;
    double **pres;
    gpcgen_int *piw;
    double *pw, *X, *Xn, *y, *up, *noise_buf, *lrows, *trows;
    gpcgen_real *yr, *u, *uprev, *du, *wh;
    uint64_t seed_state;
    FILE *log, *times;
    long done_steps;
} run;

/* the model from the functions named at compile time (its C and ny come from the config) */
static void model_init(gpcgen_model *model)
{
    gpcgen_function none = {NULL, NULL, NULL, NULL};
    memset(model, 0, sizeof(*model));
#ifdef GG_DISCRETE
    model->time = GPCGEN_DISCRETE;
#else
    model->time = GPCGEN_CONTINUOUS;
#endif
#ifdef GG_AFFINE
    model->affine = 1;
#endif
    {
        gpcgen_function lin = GG_FUNCTION(GG_LINEARIZATION);
        const gpcgen_int *s_in = lin.sparsity_in(0);
        const gpcgen_int *s_b = lin.sparsity_out(1);
        model->linearization = lin;
        model->nx = (int)s_in[0];
        model->nf = (int)s_b[1];
    }
    model->input_map = none;
    model->force_offset = none;
    model->output_offset = none;
    model->nu = model->nf;
#ifdef GG_INPUT_MAP
    {
        gpcgen_function f = GG_FUNCTION(GG_INPUT_MAP);
        model->input_map = f;
        model->np = (int)f.sparsity_in(0)[0];
        model->nu = (int)f.sparsity_out(0)[1];
    }
#endif
#ifdef GG_FORCE_OFFSET
    {
        gpcgen_function f = GG_FUNCTION(GG_FORCE_OFFSET);
        model->force_offset = f;
        model->np = (int)f.sparsity_in(0)[0];
    }
#endif
#ifdef GG_OUTPUT_OFFSET
    {
        gpcgen_function f = GG_FUNCTION(GG_OUTPUT_OFFSET);
        model->output_offset = f;
    }
#endif
}

/* C and the scalar entries: the model's ny and C, the dims, settings and sizes; 0, or 1 */
static int read_settings(run *r)
{
    const config *cfg = &r->cfg;
    gpcgen_dims *dims = &r->dims;
    gpcgen_settings *set = &r->set;
    const entry *eC;
    double v, tol, rtol;
    r->nx = r->model.nx;
    r->nu = r->model.nu;
    eC = need(cfg, "C", -1, r->nx, 0);
    if (eC == NULL) {
        return 1;
    }
    r->ny = eC->rows;
    r->model.ny = r->ny;
    r->model.C = eC->r;
    memset(dims, 0, sizeof(*dims));
    gpcgen_dims_from_model(&r->model, dims);
    gpcgen_default_settings(set);
    if (scalar(cfg, "samples", &v)) { return 1; }
    r->samples = (int)v;
    if (scalar(cfg, "Ts", &r->Ts) || scalar(cfg, "preview", &r->preview)) { return 1; }
    set->Ts = (gpcgen_real)r->Ts;
    if (scalar(cfg, "N", &v)) { return 1; }
    dims->N = r->N = (int)v;
    if (scalar(cfg, "Nu", &v)) { return 1; }
    dims->Nu = (int)v;
    if (scalar(cfg, "N0", &v)) { return 1; }
    dims->N0 = (int)v;
    if (scalar(cfg, "incremental", &v)) { return 1; }
    dims->incremental = (int)v;
    if (scalar(cfg, "observer", &v)) { return 1; }
    set->observer = (int)v == 1 ? GPCGEN_CORRECTOR_PREDICTOR : GPCGEN_PREDICTOR;
    if (scalar(cfg, "kalman_sweeps", &v)) { return 1; }
    set->kalman_sweeps = (int)v;
    if (scalar(cfg, "kalman_max_iter", &v)) { return 1; }
    set->kalman_max_iter = (int)v;
    if (scalar(cfg, "kalman_tol", &tol) || scalar(cfg, "rank_rtol", &rtol)) { return 1; }
    set->kalman_tol = (gpcgen_real)tol;
    set->rank_rtol = (gpcgen_real)rtol;
    r->nxp = r->nx + (dims->incremental ? r->nu : 0);
    return 0;
}

/* the weights, the initial state and the plant's entries (w, noise, disturbances), checked
 * against the sizes and the plant step; 0, or 1 */
static int read_entries(run *r)
{
    const config *cfg = &r->cfg;
    const int nu = r->nu, ny = r->ny, nxp = r->nxp;
    const entry *eQy, *eQu, *eSq, *eSr, *eG, *eS0;
    eQy = need(cfg, "Qy", ny, ny, 0);
    eQu = need(cfg, "Qu", nu, nu, 0);
    eG = need(cfg, "G", nxp, -1, 1);
    eSq = need(cfg, "Sq", eG != NULL ? eG->cols : nxp, -1, 0);
    eSr = need(cfg, "Sr", ny, -1, 0);
    r->ex0 = need(cfg, "x0", nxp, 1, 1);
    r->eu0 = need(cfg, "u0", nu, 1, 1);
    eS0 = need(cfg, "S0", nxp, nxp, 1);
    r->epx0 = need(cfg, "plant_x0", -1, 1, 0);
    r->ew = need(cfg, "w", r->samples + r->N, ny, 0);
    if (eQy == NULL || eQu == NULL || eSq == NULL || eSr == NULL || r->epx0 == NULL
        || r->ew == NULL) {
        return 1;
    }
    r->npx = r->epx0->rows;
    r->epC = need(cfg, "plant_C", ny, r->npx, 0);
    r->enoise = need(cfg, "noise", r->samples, ny, 1);
    r->estd = need(cfg, "noise_std", ny, 1, 1);
    r->eseed = need(cfg, "noise_seed", 1, 1, 1);
    r->edi = need(cfg, "dist_input", -1, 1 + nu, 1);
    r->edo = need(cfg, "dist_output", -1, 1 + ny, 1);
    if (r->epC == NULL || (find(cfg, "dist_input") != NULL && r->edi == NULL)
        || (find(cfg, "dist_output") != NULL && r->edo == NULL)
        || (find(cfg, "noise") != NULL && r->enoise == NULL)
        || (find(cfg, "S0") != NULL && eS0 == NULL)
        || ((r->estd == NULL) != (r->eseed == NULL)) || (r->enoise != NULL && r->estd != NULL)) {
        return 1;
    }
    if (sp_in(0)[0] != r->npx || sp_in(1)[0] != nu) {
        fprintf(stderr, "harness: plant_x0 has %d entries and the model %d inputs; the plant "
                        "step takes %lld states and %lld inputs\n",
                r->npx, nu, (long long)sp_in(0)[0], (long long)sp_in(1)[0]);
        return 1;
    }
    r->dims.nw = eG != NULL ? eG->cols : nxp;
    r->dims.nq = eSq->cols;
    r->dims.nr = eSr->cols;
    r->set.Qy = eQy->r;
    r->set.Qu = eQu->r;
    r->set.G = eG != NULL ? eG->r : NULL;
    r->set.Sq = eSq->r;
    r->set.Sr = eSr->r;
    r->set.x0 = r->ex0 != NULL ? r->ex0->r : NULL;
    r->set.u0 = r->eu0 != NULL ? r->eu0->r : NULL;
    r->set.S0 = eS0 != NULL ? eS0->r : NULL;
    return 0;
}

/* the optional hard and soft bounds (any makes it constrained) and solver entries; 0, or 1 */
static int read_bounds(run *r)
{
    static const char *const names[6] = {"u_min", "u_max", "du_min", "du_max", "u_out_min", "u_out_max"};
    static const char *const soft[3] = {"z_min", "z_max", "soft_weight"};
    const config *cfg = &r->cfg;
    gpcgen_settings *set = &r->set;
    const gpcgen_real **dst[6] = {&set->u_min, &set->u_max, &set->du_min, &set->du_max, &set->u_out_min,
                                  &set->u_out_max};
    const gpcgen_real **sdst[3] = {&set->z_min, &set->z_max, &set->soft_weight};
    const entry *eb, *ez;
    int b;
    for (b = 0; b < 6; ++b) {
        eb = need(cfg, names[b], r->nu, 1, 1);
        if (find(cfg, names[b]) != NULL && eb == NULL) {
            return 1;
        }
        if (eb != NULL) {
            *dst[b] = eb->r;
            r->dims.constrained = 1;
        }
    }
    eb = need(cfg, "qp_max_iter", 1, 1, 1);
    if (eb != NULL) {
        set->qp_max_iter = (int)eb->v[0];
    }
    r->dims.qp_cap = (eb = need(cfg, "qp_cap", 1, 1, 1)) != NULL ? (int)eb->v[0] : 0; /* optional, 0: nv */
    eb = need(cfg, "solver", 1, 1, 1); /* optional: dims.solver (0 condensed, 1 riccati, 2 auto) */
    if (eb != NULL) {
        r->dims.solver = (gpcgen_solver)(int)eb->v[0];
    }
    ez = find(cfg, "z_min") != NULL ? find(cfg, "z_min") : find(cfg, "z_max"); /* nz x 1; Cz, Dz nz x nx, nu */
    if (ez != NULL) {
        const int nz = ez->rows;
        const entry *ecz = need(cfg, "Cz", nz, r->nx, 1), *edz = need(cfg, "Dz", nz, r->nu, 1);
        if ((find(cfg, "Cz") != NULL && ecz == NULL) || (find(cfg, "Dz") != NULL && edz == NULL)) {
            return 1;
        }
        set->Cz = ecz != NULL ? ecz->r : NULL;
        set->Dz = edz != NULL ? edz->r : NULL;
        r->dims.nz = nz;
        r->dims.constrained = 1;
        /* read like the hard bounds above: an entry present but of the wrong size fails */
        for (b = 0; b < 3; ++b) {
            eb = need(cfg, soft[b], nz, 1, 1);
            if (find(cfg, soft[b]) != NULL && eb == NULL) {
                return 1;
            }
            if (eb != NULL) {
                *sdst[b] = eb->r;
            }
        }
    }
    eb = need(cfg, "z_applied", 1, 1, 1); /* optional: gpcgen_settings.z_applied (0 or 1) */
    set->z_applied = eb != NULL ? (int)eb->v[0] : 0;
    eb = need(cfg, "z_output_offset", 1, 1, 1); /* optional: gpcgen_settings.z_output_offset */
    set->z_output_offset = eb != NULL ? (int)eb->v[0] : 0;
    return 0;
}

/* the controller in its own memory; 0, 1 (no memory) or 2 (gpcgen_create failed) */
static int create_controller(run *r, int timed)
{
    /* phase times need the library's clock (about a dozen clock reads per step); "profile 1 1 0"
     * leaves it off, so that TIMES holds only the step's total, undisturbed */
    const entry *ep = need(&r->cfg, "profile", 1, 1, 1);
    int status;
    if (timed && (ep == NULL || ep->v[0] != 0.0)) {
        r->set.clock = seconds;
    }
    r->mem = malloc(gpcgen_memsize(&r->dims) + 1);
    if (r->mem == NULL) {
        return 1;
    }
    status = gpcgen_create(&r->dims, &r->model, &r->set, r->mem, &r->ctl);
    if (status != GPCGEN_OK) {
        fprintf(stderr, "harness: gpcgen_create: %s (%s)\n",
                gpcgen_status_name((gpcgen_status)status),
                gpcgen_status_message((gpcgen_status)status));
        return 2;
    }
    return 0;
}

/* --fuzz: the random steps around the plant's initial output; fuzz's status, or 1 */
static int run_fuzz(run *r, long steps, uint64_t seed)
{
    double *centre = (double *)malloc((size_t)r->ny * sizeof(double));
    int i, j, rc;
    if (centre == NULL) {
        return 1;
    }
    for (j = 0; j < r->ny; ++j) {
        centre[j] = 0.0;
        for (i = 0; i < r->npx; ++i) {
            centre[j] += r->epC->v[j + (size_t)i * r->ny] * r->epx0->v[i];
        }
    }
    rc = fuzz(r->ctl, r->nu, r->ny, r->nxp, r->N, centre, r->ex0 != NULL ? r->ex0->r : NULL,
              r->eu0 != NULL ? r->eu0->r : NULL, steps, seed);
    free(centre);
    return rc;
}

/* the plant's work space and state, the buffers (u(-1) = 0), noise seed and log rows; 0, or 1 */
static int alloc_buffers(run *r)
{
    const int nu = r->nu, ny = r->ny;
    gpcgen_int sz_arg = 0, sz_res = 0, sz_iw = 0, sz_w = 0;
    GG_CAT(GG_PLANT_STEP, _work)(&sz_arg, &sz_res, &sz_iw, &sz_w);
    r->parg = (const double **)malloc((size_t)(sz_arg + 1) * sizeof(double *));
    r->pres = (double **)malloc((size_t)(sz_res + 1) * sizeof(double *));
    r->piw = (gpcgen_int *)malloc((size_t)(sz_iw + 1) * sizeof(gpcgen_int));
    r->pw = (double *)malloc((size_t)(sz_w + 1) * sizeof(double));
    r->X = (double *)malloc((size_t)r->npx * sizeof(double));
    r->Xn = (double *)malloc((size_t)r->npx * sizeof(double));
    r->y = (double *)malloc((size_t)ny * sizeof(double));
    r->yr = (gpcgen_real *)malloc((size_t)ny * sizeof(gpcgen_real));
    r->noise_buf = (double *)malloc((size_t)ny * sizeof(double));
    r->u = (gpcgen_real *)calloc((size_t)nu, sizeof(gpcgen_real));
    r->up = (double *)calloc((size_t)nu, sizeof(double));
    r->uprev = (gpcgen_real *)calloc((size_t)nu, sizeof(gpcgen_real));
    r->du = (gpcgen_real *)calloc((size_t)nu, sizeof(gpcgen_real));
    r->wh = (gpcgen_real *)malloc((size_t)r->N * ny * sizeof(gpcgen_real));
    if (r->parg == NULL || r->pres == NULL || r->piw == NULL || r->pw == NULL || r->X == NULL
        || r->Xn == NULL || r->y == NULL || r->yr == NULL || r->noise_buf == NULL || r->u == NULL
        || r->up == NULL || r->uprev == NULL || r->du == NULL || r->wh == NULL) {
        return 1;
    }
    memcpy(r->X, r->epx0->v, (size_t)r->npx * sizeof(double));
    if (r->eseed != NULL) {
        r->seed_state = (uint64_t)r->eseed->v[0];
    }
    r->ncol = 1 + 2 * ny + 2 * nu + r->nxp;
    r->lrows = (double *)malloc((size_t)r->samples * r->ncol * sizeof(double) + 1);
    r->trows = (double *)malloc((size_t)r->samples * 6 * sizeof(double) + 1);
    return r->lrows == NULL || r->trows == NULL;
}

/* open LOG (argv[2]) and TIMES (argv[3], when given) and write their headers; 0, or 1 */
static int open_logs(run *r, int argc, char **argv)
{
    int j;
    r->log = fopen(argv[2], "w");
    if (r->log == NULL) {
        fprintf(stderr, "harness: cannot write %s\n", argv[2]);
        return 1;
    }
    fprintf(r->log, "t");
    for (j = 0; j < r->ny; ++j) fprintf(r->log, ",w%d", j);
    for (j = 0; j < r->ny; ++j) fprintf(r->log, ",y%d", j);
    for (j = 0; j < r->nu; ++j) fprintf(r->log, ",u%d", j);
    for (j = 0; j < r->nu; ++j) fprintf(r->log, ",du%d", j);
    for (j = 0; j < r->nxp; ++j) fprintf(r->log, ",xhat%d", j);
    fprintf(r->log, "\n");
    if (argc == 4) {
        r->times = fopen(argv[3], "w");
        if (r->times == NULL) {
            fprintf(stderr, "harness: cannot write %s\n", argv[3]);
            return 1;
        }
        fprintf(r->times, "step,model,discretize,kalman,gpc,feedback,total\n");
    }
    return 0;
}

/* plant: apply u(k-1) (+ input disturbance of k-1) over [k-1, k); 0, or 3 after a message */
static int plant_step(run *r, int k)
{
    const entry *edi = r->edi;
    double Tsv = r->Ts;
    int i, j;
    for (j = 0; j < r->nu; ++j) {
        r->up[j] = (double)r->u[j];
    }
    if (edi != NULL) {
        for (i = 0; i < edi->rows; ++i) {
            if (k - 1 >= (int)edi->v[i]) {
                for (j = 0; j < r->nu; ++j) {
                    r->up[j] += edi->v[i + (size_t)(1 + j) * edi->rows];
                }
            }
        }
    }
    r->parg[0] = r->X;
    r->parg[1] = r->up;
    r->parg[2] = &Tsv;
    r->pres[0] = r->Xn;
    if (GG_PLANT_STEP(r->parg, r->pres, r->piw, r->pw, 0) != 0) {
        fprintf(stderr, "harness: sample %d: the plant step failed\n", k);
        return 3;
    }
    memcpy(r->X, r->Xn, (size_t)r->npx * sizeof(double));
    return 0;
}

/* measurement y(k) = C X + output disturbance + noise (given, or drawn from the generator) */
static void measure(run *r, int k)
{
    const entry *edo = r->edo;
    const int ny = r->ny;
    int i, j;
    for (j = 0; j < ny; ++j) {
        double s = 0.0;
        for (i = 0; i < r->npx; ++i) {
            s += r->epC->v[j + (size_t)i * ny] * r->X[i];
        }
        r->noise_buf[j] = 0.0;
        if (r->enoise != NULL) {
            r->noise_buf[j] = r->enoise->v[k + (size_t)j * r->samples];
        }
        r->y[j] = s;
    }
    if (edo != NULL) {
        for (i = 0; i < edo->rows; ++i) {
            if (k >= (int)edo->v[i]) {
                for (j = 0; j < ny; ++j) {
                    r->y[j] += edo->v[i + (size_t)(1 + j) * edo->rows];
                }
            }
        }
    }
    if (r->estd != NULL) {
        for (j = 0; j < ny; ++j) {
            r->noise_buf[j] = r->estd->v[j] * normal(&r->seed_state);
        }
    }
    for (j = 0; j < ny; ++j) {
        r->y[j] += r->noise_buf[j];
    }
}

/* step k on y(k) and w over the horizon; the phase times and the log row kept in memory (no stdio
 * between the steps); 0, or 3 */
static int control_step(run *r, int k)
{
    const int nu = r->nu, ny = r->ny;
    double t0 = 0.0, t1 = 0.0;
    const gpcgen_real *xhat;
    double *row;
    int i, j, c = 0, status;
    for (i = 0; i < r->N; ++i) {
        const int wrow = r->preview != 0.0 ? k + 1 + i : k;
        for (j = 0; j < ny; ++j) {
            r->wh[(size_t)i * ny + j] = r->ew->r[wrow + (size_t)j * r->ew->rows];
        }
    }
    if (r->times != NULL) {
        t0 = seconds(NULL);
    }
    for (j = 0; j < ny; ++j) {
        r->yr[j] = (gpcgen_real)r->y[j];
    }
    status = gpcgen_step(r->ctl, r->yr, r->wh, r->u);
    if (r->times != NULL) {
        t1 = seconds(NULL);
    }
    if (status != GPCGEN_OK && status != GPCGEN_WARN_QP_NOT_SOLVED) { /* the warning: made */
        fprintf(stderr, "harness: sample %d: gpcgen_step: %s (%s)\n", k,
                gpcgen_status_name((gpcgen_status)status),
                gpcgen_status_message((gpcgen_status)status));
        return 3;
    }
    if (r->times != NULL) {
        gpcgen_stats st;
        gpcgen_get_stats(r->ctl, &st);
        row = r->trows + (size_t)k * 6;
        row[0] = st.time_model;
        row[1] = st.time_discretize;
        row[2] = st.time_kalman;
        row[3] = st.time_gpc;
        row[4] = st.time_feedback;
        row[5] = t1 - t0;
    }
    if (r->dims.incremental) {
        memcpy(r->du, gpcgen_move(r->ctl), (size_t)nu * sizeof(gpcgen_real));
    } else {
        for (j = 0; j < nu; ++j) {
            r->du[j] = r->u[j] - r->uprev[j];
        }
    }
    memcpy(r->uprev, r->u, (size_t)nu * sizeof(gpcgen_real));
    xhat = gpcgen_estimate(r->ctl);
    row = r->lrows + (size_t)k * r->ncol;
    row[c++] = k * r->Ts;
    for (j = 0; j < ny; ++j) row[c++] = r->ew->v[k + (size_t)j * r->ew->rows];
    for (j = 0; j < ny; ++j) row[c++] = r->y[j];
    for (j = 0; j < nu; ++j) row[c++] = (double)r->u[j];
    for (j = 0; j < nu; ++j) row[c++] = (double)r->du[j];
    for (j = 0; j < r->nxp; ++j) row[c++] = (double)xhat[j];
    return 0;
}

/* the closed loop over the samples, counting the steps done; 0, or 3 at the first failure */
static int run_samples(run *r)
{
    int k, rc;
    for (k = 0; k < r->samples; ++k) {
        if (k > 0 && (rc = plant_step(r, k)) != 0) {
            return rc;
        }
        measure(r, k);
        if ((rc = control_step(r, k)) != 0) {
            return rc;
        }
        ++r->done_steps;
    }
    return 0;
}

/* write the rows of the steps done to LOG and TIMES (those opened) and close them */
static void write_logs(run *r)
{
    long s;
    int j;
    if (r->log != NULL) {
        for (s = 0; s < r->done_steps; ++s) {
            const double *row = r->lrows + (size_t)s * r->ncol;
            for (j = 0; j < r->ncol; ++j) {
                fprintf(r->log, j == 0 ? "%.17g" : ",%.17g", row[j]);
            }
            fprintf(r->log, "\n");
        }
        fclose(r->log);
    }
    if (r->times != NULL) {
        for (s = 0; s < r->done_steps; ++s) {
            const double *row = r->trows + (size_t)s * 6;
            fprintf(r->times, "%ld,%.9e,%.9e,%.9e,%.9e,%.9e,%.9e\n", s, row[0], row[1], row[2],
                    row[3], row[4], row[5]);
        }
        fclose(r->times);
    }
}

/* free the run's memory (the controller's included) and its config */
static void run_free(run *r)
{
    void *bufs[] = {r->lrows, r->trows, r->mem, r->parg, r->pres, r->piw, r->pw, r->X, r->Xn,
                    r->y, r->yr, r->noise_buf, r->u, r->up, r->uprev, r->du, r->wh};
    size_t i;
    for (i = 0; i < sizeof(bufs) / sizeof(bufs[0]); ++i) {
        free(bufs[i]);
    }
    config_free(&r->cfg);
}

/* the command line (see the top of the file), the run and its exit status */
int main(int argc, char **argv)
{
    run r;
    const char *config_path = NULL;
    long fuzz_steps = 0;
    uint64_t fuzz_seed = 0;
    int rc;
    if (argc == 5 && strcmp(argv[1], "--fuzz") == 0) {
        fuzz_steps = atol(argv[3]);
        fuzz_seed = (uint64_t)strtoull(argv[4], NULL, 10);
        config_path = argv[2];
        if (fuzz_steps < 1) {
            fprintf(stderr, "harness: --fuzz: expected a positive number of steps, got %s\n", argv[3]);
            return 1;
        }
    } else if (argc == 3 || argc == 4) {
        config_path = argv[1];
    } else {
        fprintf(stderr, "usage: %s CONFIG LOG.csv [TIMES.csv]\n       %s --fuzz CONFIG STEPS SEED\n",
                argv[0], argv[0]);
        return 1;
    }
    memset(&r, 0, sizeof(r));
    if (config_read(config_path, &r.cfg)) {
        config_free(&r.cfg);
        return 1;
    }
    model_init(&r.model);
    rc = read_settings(&r) || read_entries(&r) || read_bounds(&r) ? 1 : 0;
    if (rc == 0) {
        rc = create_controller(&r, argc == 4 && fuzz_steps == 0);
    }
    if (rc == 0 && fuzz_steps > 0) {
        rc = run_fuzz(&r, fuzz_steps, fuzz_seed);
    } else if (rc == 0 && (rc = alloc_buffers(&r)) == 0 && (rc = open_logs(&r, argc, argv)) == 0) {
        rc = run_samples(&r);
    }
    write_logs(&r);
    run_free(&r);
    return rc;
}
