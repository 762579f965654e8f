/*
 * firmware_main.c - an exported controller as firmware holds it: set up once from its
 * controller_config.h, then stepped; no operating system, no heap, no I/O.
 *
 * controllers/export/embedded.py links it with an exported folder's library (the loop, the model
 * functions, controller_config.c) for the bare-metal targets, so that the sizes read from the
 * program are the controller's and the C library's start-up, without the example's plant, data
 * and printing (docs/embedded.md section 2). It is linked, not run there; the measurement and the
 * reference are zeros, enough to make every function the controller calls reachable.
 *
 * Exit status: 0 every step made; 2 the setup failed; 3 a step failed.
 */
#include "controller_config.h"

#ifdef GPCGEN_SINGLE
typedef gpcgen_real gg_real;
#else
typedef double gg_real;
#endif

enum { NY = GPCGEN_CONFIG_NY, NU = GPCGEN_CONFIG_NU, N = GPCGEN_CONFIG_N, STEPS = 10 };

static gg_real y[NY], w[N * NY], u[NU];

int main(void)
{
    gpcgen_controller *ctl = 0;
    int k;

    if (gpcgen_config_setup(&ctl, 0) != GPCGEN_CONFIG_OK) {
        return 2;
    }
    for (k = 0; k < STEPS; ++k) {
        const gpcgen_status st = gpcgen_step(ctl, y, w, u);
        if (st != GPCGEN_OK && st != GPCGEN_WARN_QP_NOT_SOLVED) {
            return 3;
        }
    }
    return 0;
}
