/*
 * controller_config.c - the exported controller's data and its setup (written by gpcgen export;
 * do not edit). Scenario @SCENARIO@, controller @CONTROLLER@.
 *
 * Matrices are column-major (element (i, j) of an m x n matrix at [i + j*m]), as gpcgen.h
 * expects; numbers are written so that they read back to the values the exporter computed.
 */
#include <math.h>
#include <string.h>

#include "controller_config.h"
@INCLUDES@
/* the four entry points of one generated function */
#define GPCGEN_CONFIG_FUNCTION(f) {f, f##_work, f##_sparsity_in, f##_sparsity_out}

@FUNCTIONS@
@DATA@
/* the controller's memory: fixed at export, checked against gpcgen_memsize() at setup */
static unsigned char gpcgen_config_memory[GPCGEN_CONFIG_MEMSIZE];

static const char *const gpcgen_config_messages[GPCGEN_CONFIG_STATUS_COUNT] = {
    "success",
    "gpcgen_memsize() of the exported dimensions is larger than GPCGEN_CONFIG_MEMSIZE on this target "
    "(gpcgen_config_memsize_needed() gives the size to set)",
    "gpcgen_dims_from_model() refused the model functions (see the gpcgen status)",
    "gpcgen_create() refused the exported settings (see the gpcgen status)",
};

const char *gpcgen_config_status_message(gpcgen_config_status status)
{
    if ((unsigned)status >= (unsigned)GPCGEN_CONFIG_STATUS_COUNT) {
        return "unknown status";
    }
    return gpcgen_config_messages[status];
}

static void gpcgen_config_model(gpcgen_model *model)
{
    memset(model, 0, sizeof(*model));
@MODEL@}

static gpcgen_status gpcgen_config_dims(const gpcgen_model *model, gpcgen_dims *dims)
{
    gpcgen_status st;
    memset(dims, 0, sizeof(*dims));
    st = gpcgen_dims_from_model(model, dims);
    if (st != GPCGEN_OK) {
        return st;
    }
@DIMS@    return GPCGEN_OK;
}

size_t gpcgen_config_memsize_needed(void)
{
    gpcgen_model model;
    gpcgen_dims dims;
    gpcgen_config_model(&model);
    if (gpcgen_config_dims(&model, &dims) != GPCGEN_OK) {
        return 0;
    }
    return gpcgen_memsize(&dims);
}

gpcgen_config_status gpcgen_config_setup(gpcgen_controller **ctl, gpcgen_status *create_status)
{
    gpcgen_model model;
    gpcgen_dims dims;
    gpcgen_settings settings;
    gpcgen_status st;
    size_t need;

    if (create_status != NULL) {
        *create_status = GPCGEN_OK;
    }
    gpcgen_config_model(&model);
    st = gpcgen_config_dims(&model, &dims);
    if (st != GPCGEN_OK) {
        if (create_status != NULL) {
            *create_status = st;
        }
        return GPCGEN_CONFIG_ERR_MODEL;
    }
    need = gpcgen_memsize(&dims);
    if (need == 0 || need > sizeof(gpcgen_config_memory)) {
        return GPCGEN_CONFIG_ERR_MEMSIZE;
    }
    gpcgen_default_settings(&settings);
@SETTINGS@    st = gpcgen_create(&dims, &model, &settings, gpcgen_config_memory, ctl);
    if (create_status != NULL) {
        *create_status = st;
    }
    return st == GPCGEN_OK ? GPCGEN_CONFIG_OK : GPCGEN_CONFIG_ERR_CREATE;
}
