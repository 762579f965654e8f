/*
 * example_data.h - the example run's data (written by gpcgen export; do not edit): scenario
 * @SCENARIO@, controller @CONTROLLER@, @SAMPLES@ samples.
 *
 * The setpoints, the measurement noise, the disturbances, the plant's initial state and output
 * matrix of the run gpcgen simulate --backend c makes, compiled in; and the plant itself, the
 * generated step function @PLANT@ (X, u, Ts) -> X_next.
 */
#ifndef EXAMPLE_DATA_H
#define EXAMPLE_DATA_H

#define EXAMPLE_SAMPLES @SAMPLES@L   /* samples k = 0 .. EXAMPLE_SAMPLES - 1 */
#define EXAMPLE_NPX @NPX@           /* plant states */
#define EXAMPLE_PREVIEW @PREVIEW@       /* 1: the reference over the horizon is w(k+1..k+N), 0: w(k) held */
#define EXAMPLE_NOISE @NOISE@         /* 1: example_noise holds the measurement noise, 0: none */
#define EXAMPLE_DIST_INPUT @DIST_INPUT@    /* rows of example_dist_input */
#define EXAMPLE_DIST_OUTPUT @DIST_OUTPUT@   /* rows of example_dist_output */

/* setpoint w(k) of output j at [k * NY + j], k = 0 .. EXAMPLE_SAMPLES + N - 1 */
extern const double example_w[];
/* measurement noise of output j at sample k, [k * NY + j] */
extern const double example_noise[];
/* constant disturbances from sample k_start on, rows [k_start, value (NU or NY)] */
extern const double example_dist_input[];
extern const double example_dist_output[];
/* plant initial state (EXAMPLE_NPX) and output matrix y = C X (NY x EXAMPLE_NPX, column-major) */
extern const double example_plant_x0[];
extern const double example_plant_C[];

/* One plant step over Ts: X_next = f(X, u, Ts); 0 on success (the generated function's status). */
int example_plant_step(const double *X, const double *u, double Ts, double *X_next);

#endif /* EXAMPLE_DATA_H */
