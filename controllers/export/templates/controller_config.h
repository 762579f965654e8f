/*
 * controller_config.h - the exported controller (written by gpcgen export; do not edit).
 *
 * Scenario @SCENARIO@ (@SCENARIO_FILE@), controller @CONTROLLER@:
 * @ABOUT@.
 *
 * Everything the controller needs is compiled in: the dimensions below, and in
 * controller_config.c the horizons, the solver, weights, noise factors, sampling period, bounds,
 * C, Cz, the initial estimate and the initial covariance factor as static const data, and the
 * controller's memory as a static buffer of GPCGEN_CONFIG_MEMSIZE bytes (the arrays of that solver
 * only: gpcgen_dims.solver). Call gpcgen_config_setup() once at
 * start; then gpcgen_step(ctl, y, w, u) once per sample (README.md).
 */
#ifndef CONTROLLER_CONFIG_H
#define CONTROLLER_CONFIG_H

#include <stddef.h>

#include "gpcgen.h"

#ifdef __cplusplus
extern "C" {
#endif

/* the precision the data and the model functions were written in */
#define GPCGEN_CONFIG_SINGLE @SINGLE@
#if GPCGEN_CONFIG_SINGLE && !defined(GPCGEN_SINGLE)
#error "exported in single precision: compile everything with -DGPCGEN_SINGLE"
#endif
#if !GPCGEN_CONFIG_SINGLE && defined(GPCGEN_SINGLE)
#error "exported in double precision: compile without -DGPCGEN_SINGLE"
#endif

#define GPCGEN_CONFIG_NX @NX@          /* model states */
#define GPCGEN_CONFIG_NU @NU@          /* inputs u (the values written to the actuators) */
#define GPCGEN_CONFIG_NY @NY@          /* measured outputs y */
#define GPCGEN_CONFIG_NXP @NXP@         /* estimated state (nx + nu incremental, nx absolute) */
#define GPCGEN_CONFIG_N @N@           /* prediction horizon: w holds N * NY values */
#define GPCGEN_CONFIG_NU_HORIZON @NU_HORIZON@  /* control horizon */
#define GPCGEN_CONFIG_N0 @N0@          /* initial insensitivity */
#define GPCGEN_CONFIG_INCREMENTAL @INCREMENTAL@ /* 1: incremental GPC (gpcgen_move gives du), 0: absolute */
#define GPCGEN_CONFIG_TS @TS@ /* sampling period (s) */
#define GPCGEN_CONFIG_SOLVER @SOLVER@ /* the GPC's solver (gpcgen_dims.solver) */

/* Bytes of the controller's static memory: gpcgen_memsize() of these dimensions when exported
 * (@MEMSIZE_HOST@). A target whose types are larger needs more: gpcgen_config_setup() then
 * refuses with GPCGEN_CONFIG_ERR_MEMSIZE, and gpcgen_config_memsize_needed() tells how much to
 * give with -DGPCGEN_CONFIG_MEMSIZE=<bytes>. */
#ifndef GPCGEN_CONFIG_MEMSIZE
#define GPCGEN_CONFIG_MEMSIZE @MEMSIZE@
#endif

typedef enum {
    GPCGEN_CONFIG_OK = 0,
    GPCGEN_CONFIG_ERR_MEMSIZE,  /* gpcgen_memsize() is larger than GPCGEN_CONFIG_MEMSIZE */
    GPCGEN_CONFIG_ERR_MODEL,    /* gpcgen_dims_from_model() refused the model functions */
    GPCGEN_CONFIG_ERR_CREATE,   /* gpcgen_create() refused; its status is in *create_status */
    GPCGEN_CONFIG_STATUS_COUNT
} gpcgen_config_status;

/* Lay out the controller in the static memory and create it (gpcgen_create). *ctl is the
 * controller on success; *create_status (may be NULL) the status of gpcgen_dims_from_model or
 * gpcgen_create. Call once, or again to start afresh. Allocates nothing, prints nothing. */
gpcgen_config_status gpcgen_config_setup(gpcgen_controller **ctl, gpcgen_status *create_status);

/* One-line explanation of a setup status; never NULL. */
const char *gpcgen_config_status_message(gpcgen_config_status status);

/* gpcgen_memsize() of the exported dimensions on this target (0: the model was refused). */
size_t gpcgen_config_memsize_needed(void);

#ifdef __cplusplus
}
#endif

#endif /* CONTROLLER_CONFIG_H */
