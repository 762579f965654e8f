/*
 * embedded_main.c - the loop's smallest stand-alone program: one controller in a static buffer,
 * created and stepped a few times, no operating system, no heap, no I/O.
 *
 * It is what controllers/embedded.py cross-compiles for the bare-metal targets (Cortex-M7,
 * Cortex-M4F) to link the loop and a robot's generated model functions with newlib and read the
 * firmware's sizes; it is linked, not run there (docs/embedded.md section 2). The settings are
 * plain (identity weights and noise factors), enough to make every function of the loop reachable.
 *
 * Configuration, all by macros (controllers/embedded.py writes them from a model and its settings):
 *   GG_LINEARIZATION, GG_INPUT_MAP, GG_FORCE_OFFSET, GG_OUTPUT_OFFSET, GG_DISCRETE, GG_AFFINE
 *                       the model's functions, as for controllers/c/harness.c
 *   GG_NX GG_NU GG_NY GG_NF GG_NP   model sizes (gpcgen_model)
 *   GG_N GG_NC GG_N0 GG_INCREMENTAL prediction and control horizons, insensitivity, algorithm
 *   GG_TS               sampling period (s)
 *   GG_MEMSIZE          bytes of the static buffer gpcgen_memory (at least gpcgen_memsize)
 *
 * Exit status: 0 every step succeeded; 1 gpcgen_memsize exceeds GG_MEMSIZE; 2 gpcgen_create
 * failed; 3 a step failed.
 */
#include "gpcgen.h"

#ifdef GPCGEN_SINGLE
typedef gpcgen_real gg_real;
#else
typedef double gg_real;
#endif

#define GG_CAT_(a, b) a##b
#define GG_CAT(a, b) GG_CAT_(a, b)
#define GG_DECLARE(name)                                                                     \
    int name(const gg_real **arg, gg_real **res, gpcgen_int *iw, gg_real *w, int mem);       \
    int GG_CAT(name, _work)(gpcgen_int *sz_arg, gpcgen_int *sz_res, gpcgen_int *sz_iw,       \
                            gpcgen_int *sz_w);                                               \
    const gpcgen_int *GG_CAT(name, _sparsity_in)(gpcgen_int i);                              \
    const gpcgen_int *GG_CAT(name, _sparsity_out)(gpcgen_int i);
#define GG_FUNCTION(name)                                                                    \
    {                                                                                        \
        name, GG_CAT(name, _work), GG_CAT(name, _sparsity_in), GG_CAT(name, _sparsity_out)   \
    }

#if !defined(GG_LINEARIZATION) || !defined(GG_NX) || !defined(GG_NU) || !defined(GG_NY)      \
    || !defined(GG_NF) || !defined(GG_NP) || !defined(GG_N) || !defined(GG_NC)                \
    || !defined(GG_N0) || !defined(GG_INCREMENTAL) || !defined(GG_TS) || !defined(GG_MEMSIZE)
#error "embedded_main.c: the model functions, sizes, horizons, Ts and GG_MEMSIZE must be defined"
#endif

GG_DECLARE(GG_LINEARIZATION)
#ifdef GG_INPUT_MAP
GG_DECLARE(GG_INPUT_MAP)
#endif
#ifdef GG_FORCE_OFFSET
GG_DECLARE(GG_FORCE_OFFSET)
#endif
#ifdef GG_OUTPUT_OFFSET
GG_DECLARE(GG_OUTPUT_OFFSET)
#endif

enum {
    NX = GG_NX,
    NU = GG_NU,
    NY = GG_NY,
    NXP = GG_NX + (GG_INCREMENTAL ? GG_NU : 0),
    N = GG_N,
    STEPS = 10
};

/* the controller's static RAM: everything gpcgen_create lays out */
static unsigned char gpcgen_memory[GG_MEMSIZE];

static gg_real C[NY * NX], Qy[NY * NY], Qu[NU * NU], Sq[NXP * NXP], Sr[NY * NY];
static gg_real y[NY], w[N * NY], u[NU];

int main(void)
{
    static const gpcgen_function lin = GG_FUNCTION(GG_LINEARIZATION);
    gpcgen_model model = {0};
    gpcgen_dims dims = {0};
    gpcgen_settings settings;
    gpcgen_controller *ctl = 0;
    int i, k;

#ifdef GG_DISCRETE
    model.time = GPCGEN_DISCRETE;
#endif
    model.nx = NX;
    model.nu = NU;
    model.ny = NY;
    model.nf = GG_NF;
    model.np = GG_NP;
#ifdef GG_AFFINE
    model.affine = 1;
#endif
    model.linearization = lin;
#ifdef GG_INPUT_MAP
    {
        static const gpcgen_function f = GG_FUNCTION(GG_INPUT_MAP);
        model.input_map = f;
    }
#endif
#ifdef GG_FORCE_OFFSET
    {
        static const gpcgen_function f = GG_FUNCTION(GG_FORCE_OFFSET);
        model.force_offset = f;
    }
#endif
#ifdef GG_OUTPUT_OFFSET
    {
        static const gpcgen_function f = GG_FUNCTION(GG_OUTPUT_OFFSET);
        model.output_offset = f;
    }
#endif
    for (i = 0; i < NY; ++i) { /* y: the leading NY entries of the state (a robot's pose) */
        C[i + i * NY] = 1;
        Qy[i + i * NY] = 1;
        Sr[i + i * NY] = (gg_real)1e-4f;
    }
    for (i = 0; i < NU; ++i) {
        Qu[i + i * NU] = (gg_real)0.1f;
    }
    for (i = 0; i < NXP; ++i) {
        Sq[i + i * NXP] = (gg_real)1e-3f;
    }
    model.C = C;

    if (gpcgen_dims_from_model(&model, &dims) != GPCGEN_OK) {
        return 2;
    }
    dims.N = N;
    dims.Nu = GG_NC;
    dims.N0 = GG_N0;
    dims.incremental = GG_INCREMENTAL;
    dims.nw = NXP;
    dims.nq = NXP;
    dims.nr = NY;
    if (gpcgen_memsize(&dims) > sizeof gpcgen_memory) {
        return 1;
    }
    gpcgen_default_settings(&settings);
    settings.Ts = GG_TS;
    settings.observer = GPCGEN_CORRECTOR_PREDICTOR;
    settings.Qy = Qy;
    settings.Qu = Qu;
    settings.Sq = Sq;
    settings.Sr = Sr;
    if (gpcgen_create(&dims, &model, &settings, gpcgen_memory, &ctl) != GPCGEN_OK) {
        return 2;
    }
    for (k = 0; k < STEPS; ++k) {
        if (gpcgen_step(ctl, y, w, u) != GPCGEN_OK) {
            return 3;
        }
    }
    return 0;
}
