/*
 * step_timer.c - times every gpcgen_step of a program without changing the program: its sources
 * are compiled with -Dgpcgen_step=gpcgen_timed_step (controllers/export/embedded.py, timing = True), so
 * that each call goes through gpcgen_timed_step below, which reads CLOCK_MONOTONIC around the real
 * gpcgen_step. At exit the times (seconds, %.9g, one a line, in call order) are written to the
 * file named by the environment variable GPCGEN_STEP_TIMES (nothing when it is unset).
 *
 * Host only (POSIX clock); used by gpcgen bench export on an exported folder's example.
 */
#define _POSIX_C_SOURCE 199309L

#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#undef gpcgen_step
#include "gpcgen.h"

#ifdef GPCGEN_SINGLE
typedef gpcgen_real gg_real;
#else
typedef double gg_real;
#endif

enum { GG_MAX_STEPS = 1000000 };

static double step_seconds[GG_MAX_STEPS];
static long step_count;
static int registered;

gpcgen_status gpcgen_timed_step(gpcgen_controller *ctl, const gg_real *y, const gg_real *w, gg_real *u_out);

static void write_times(void)
{
    const char *path = getenv("GPCGEN_STEP_TIMES");
    FILE *f;
    long k;
    if (path == NULL || (f = fopen(path, "w")) == NULL) {
        return;
    }
    for (k = 0; k < step_count; ++k) {
        fprintf(f, "%.9g\n", step_seconds[k]);
    }
    fclose(f);
}

gpcgen_status gpcgen_timed_step(gpcgen_controller *ctl, const gg_real *y, const gg_real *w, gg_real *u_out)
{
    struct timespec a, b;
    gpcgen_status st;
    if (!registered) {
        registered = 1;
        if (atexit(write_times) != 0) {
            registered = 0;
        }
    }
    clock_gettime(CLOCK_MONOTONIC, &a);
    st = gpcgen_step(ctl, y, w, u_out);
    clock_gettime(CLOCK_MONOTONIC, &b);
    if (step_count < GG_MAX_STEPS) {
        step_seconds[step_count++] = (double)(b.tv_sec - a.tv_sec) + 1e-9 * (double)(b.tv_nsec - a.tv_nsec);
    }
    return st;
}
