/*
 * example/main.c - the exported controller in closed loop against the generated plant (written
 * by gpcgen export; do not edit).
 *
 * The controller runs as a sampling timer's interrupt would run it: read the measurement, step,
 * write the input (control_interrupt below). Here the "sensors" and "actuators" are two arrays
 * and the plant is the generated step function, advanced by main between two interrupts; with
 * the compiled-in setpoints, noise and disturbances of the scenario this is the run of
 * gpcgen simulate --backend c, and the CSV log on stdout is the one it writes of this controller,
 * every number as %.17g:
 *   an LTI scenario:  t, w0.., y0.., u0.., du0.., xhat0..
 *   a robot scenario: t, w_x, w_y[, w_phi], x_*, ymeas_*, u1_V.. (u1_Nm.. on the mechanical
 *                     plant), tau1.., i1.., v1.., antagonistic, error, and for a constrained GPC
 *                     cmd1_*.., ur1_*.., qp_iterations, qp_active, qp_capped (robot_log.c says
 *                     what each is and how it is computed from the plant's state).
 *
 * Usage: closed_loop [--harness-log]
 *   --harness-log  print the log of the project's C harness instead, t, w0.., y0.., u0.., du0..,
 *                  xhat0.. (the estimate and the move, which a robot's simulate log does not
 *                  have; an LTI scenario's simulate log is this one).
 *
 * Exit status: 0 done; 1 an unknown argument (the usage on stderr); 2 the controller's setup
 * failed; 3 a plant step, a plant function of the log or a controller step failed (the message
 * on stderr names the sample and the status).
 */
#include <stdio.h>
#include <string.h>

#include "controller_config.h"
#include "example_data.h"
#if EXAMPLE_ROBOT
#include "robot_log.h"
#endif

enum { NY = GPCGEN_CONFIG_NY, NU = GPCGEN_CONFIG_NU, NXP = GPCGEN_CONFIG_NXP, N = GPCGEN_CONFIG_N };

/* the I/O "registers": what the sensors measured at k, what the actuators apply from k on */
static double sensor_y[NY];
static double actuator_u[NU];

static gpcgen_controller *controller;
static long sample;                 /* k, counted by the interrupt */
static gpcgen_status step_status;   /* of the last interrupt */

/* the reference over the horizon at sample k: rows k+1..k+N (preview) or w(k) held */
static void reference(long k, gpcgen_real *w)
{
    int i, j;
    for (i = 0; i < N; ++i) {
        const long row = EXAMPLE_PREVIEW ? k + 1 + i : k;
        for (j = 0; j < NY; ++j) {
            w[i * NY + j] = (gpcgen_real)example_w[row * NY + j];
        }
    }
}

/* the sampling timer's interrupt: read y(k), step, write u(k); bounded work, no allocation.
 * The controller computes in gpcgen_real (float with -DGPCGEN_SINGLE); the I/O stays double. */
static void control_interrupt(void)
{
    gpcgen_real y[NY], w[N * NY], u[NU];
    int j;
    for (j = 0; j < NY; ++j) {
        y[j] = (gpcgen_real)sensor_y[j];
    }
    reference(sample, w);
    step_status = gpcgen_step(controller, y, w, u);
    for (j = 0; j < NU; ++j) { /* on failure the input of the last good step, always finite */
        actuator_u[j] = (double)u[j];
    }
    ++sample;
}

/* y(k) = C X + output disturbance + noise, summed in this order */
static void measure(long k, const double *X)
{
    int i, j;
    for (j = 0; j < NY; ++j) {
        double s = 0.0;
        for (i = 0; i < EXAMPLE_NPX; ++i) {
            s += example_plant_C[j + i * NY] * X[i];
        }
        sensor_y[j] = s;
    }
    for (i = 0; i < EXAMPLE_DIST_OUTPUT; ++i) {
        if (k >= (long)example_dist_output[i * (1 + NY)]) {
            for (j = 0; j < NY; ++j) {
                sensor_y[j] += example_dist_output[i * (1 + NY) + 1 + j];
            }
        }
    }
    for (j = 0; j < NY; ++j) {
        sensor_y[j] += EXAMPLE_NOISE ? example_noise[k * NY + j] : 0.0;
    }
}

/* the plant over [k-1, k): u(k-1) plus the input disturbances active at k-1 */
static int plant_step(long k, double *X)
{
    double up[NU], Xn[EXAMPLE_NPX];
    int i, j;
    for (j = 0; j < NU; ++j) {
        up[j] = actuator_u[j];
    }
    for (i = 0; i < EXAMPLE_DIST_INPUT; ++i) {
        if (k - 1 >= (long)example_dist_input[i * (1 + NU)]) {
            for (j = 0; j < NU; ++j) {
                up[j] += example_dist_input[i * (1 + NU) + 1 + j];
            }
        }
    }
    if (example_plant_step(X, up, GPCGEN_CONFIG_TS, Xn) != 0) {
        return 1;
    }
    memcpy(X, Xn, sizeof(Xn));
    return 0;
}

/* the harness's log: t, w, y, u, du (the move, or the change of u), xhat */
static void harness_header(void)
{
    int j;
    printf("t");
    for (j = 0; j < NY; ++j) printf(",w%d", j);
    for (j = 0; j < NY; ++j) printf(",y%d", j);
    for (j = 0; j < NU; ++j) printf(",u%d", j);
    for (j = 0; j < NU; ++j) printf(",du%d", j);
    for (j = 0; j < NXP; ++j) printf(",xhat%d", j);
    printf("\n");
}

static void harness_row(long k, const double *u_prev)
{
    const gpcgen_real *xhat = gpcgen_estimate(controller);
    int j;
    printf("%.17g", (double)((int)k * GPCGEN_CONFIG_TS));
    for (j = 0; j < NY; ++j) printf(",%.17g", example_w[k * NY + j]);
    for (j = 0; j < NY; ++j) printf(",%.17g", sensor_y[j]);
    for (j = 0; j < NU; ++j) printf(",%.17g", actuator_u[j]);
    for (j = 0; j < NU; ++j) {
        printf(",%.17g", GPCGEN_CONFIG_INCREMENTAL ? (double)gpcgen_move(controller)[j] : actuator_u[j] - u_prev[j]);
    }
    for (j = 0; j < NXP; ++j) printf(",%.17g", (double)xhat[j]);
    printf("\n");
}

int main(int argc, char **argv)
{
    double X[EXAMPLE_NPX], u_prev[NU] = {0};
    gpcgen_status create_status;
    gpcgen_config_status setup;
    int harness_log;
    long k;

    if (argc > 2 || (argc == 2 && strcmp(argv[1], "--harness-log") != 0)) {
        fprintf(stderr, "usage: %s [--harness-log]\n", argc > 0 ? argv[0] : "closed_loop");
        return 1;
    }
    harness_log = !EXAMPLE_ROBOT || argc == 2;   /* an LTI scenario's simulate log is the harness's */
    setup = gpcgen_config_setup(&controller, &create_status);
    if (setup != GPCGEN_CONFIG_OK) {
        fprintf(stderr, "example: setup: %s; %s (%s); memory %lu bytes given, %lu needed\n",
                gpcgen_config_status_message(setup), gpcgen_status_name(create_status),
                gpcgen_status_message(create_status), (unsigned long)GPCGEN_CONFIG_MEMSIZE,
                (unsigned long)gpcgen_config_memsize_needed());
        return 2;
    }
    memcpy(X, example_plant_x0, sizeof(X));

    if (harness_log) {
        harness_header();
    }
#if EXAMPLE_ROBOT
    else {
        robot_log_header();
    }
#endif

    for (k = 0; k < EXAMPLE_SAMPLES; ++k) {
        if (k > 0 && plant_step(k, X) != 0) {
            fprintf(stderr, "example: sample %ld: the plant step failed\n", k);
            return 3;
        }
        measure(k, X);
        control_interrupt();
        if (step_status != GPCGEN_OK && step_status != GPCGEN_WARN_QP_NOT_SOLVED) {
            fprintf(stderr, "example: sample %ld: gpcgen_step: %s (%s)\n", k, gpcgen_status_name(step_status),
                    gpcgen_status_message(step_status));
            return 3;
        }
        if (harness_log) {
            harness_row(k, u_prev);
        }
#if EXAMPLE_ROBOT
        else if (robot_log_row(k, X, &example_w[k * NY], sensor_y, actuator_u, controller) != 0) {
            fprintf(stderr, "example: sample %ld: a plant function of the log failed\n", k);
            return 3;
        }
#endif
        memcpy(u_prev, actuator_u, sizeof(u_prev));
    }
    return 0;
}
