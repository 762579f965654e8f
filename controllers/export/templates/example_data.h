/*
 * example_data.h - the example run's data (written by gpcgen export; do not edit): scenario
 * @SCENARIO@, controller @CONTROLLER@, @SAMPLES@ samples.
 *
 * The setpoints, the measurement noise, the disturbances, the plant's initial state and output
 * matrix of the run gpcgen simulate --backend c makes, compiled in; and the plant itself, the
 * generated step function @PLANT@ (X, u, Ts) -> X_next. A robot scenario adds what its log
 * computes from the plant's state: the plant's input map R^T T (and its null space R for the
 * mechanical plant), generated, and the drives' constants.
 */
#ifndef EXAMPLE_DATA_H
#define EXAMPLE_DATA_H

#define EXAMPLE_SAMPLES @SAMPLES@L   /* samples k = 0 .. EXAMPLE_SAMPLES - 1 */
#define EXAMPLE_NPX @NPX@           /* plant states */
#define EXAMPLE_PREVIEW @PREVIEW@       /* 1: the reference over the horizon is w(k+1..k+N), 0: w(k) held */
#define EXAMPLE_NOISE @NOISE@         /* 1: example_noise holds the measurement noise, 0: none */
#define EXAMPLE_DIST_INPUT @DIST_INPUT@    /* rows of example_dist_input */
#define EXAMPLE_DIST_OUTPUT @DIST_OUTPUT@   /* rows of example_dist_output */
#define EXAMPLE_ROBOT @ROBOT@         /* 1: a robot scenario, whose simulate log robot_log.c writes */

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

#if EXAMPLE_ROBOT
#define EXAMPLE_DOF @DOF@            /* pose coordinates i: x, y (and phi) */
#define EXAMPLE_DRIVES @DRIVES@         /* drives m */
#define EXAMPLE_JOINTS @JOINTS@         /* joint angles of the robot, the rows of its null space R (0: not needed) */
#define EXAMPLE_DRIVE_PLANT @DRIVE_PLANT@     /* 1: the plant with DC drives (terminal voltages in, state [x; xd; M_k]),
                                     0: the mechanical plant (joint torques in, state [x; xd]) */
#define EXAMPLE_RECORD @RECORD@         /* 1: a constrained GPC: the solver's record columns */

/* per drive j: ratio eta, k_t, k_e ratio, R_a; example_driven[j] is its joint's row of R */
extern const double example_gear[];
extern const double example_kt[];
extern const double example_ke_ratio[];
extern const double example_resistance[];
extern const int example_driven[];

/* The plant's input map R^T T at the pose x (EXAMPLE_DOF x EXAMPLE_DRIVES, column-major): F = R^T T tau;
 * 0 on success (the generated function's status). */
int example_input_map(const double *x, double *RtT);
#if !EXAMPLE_DRIVE_PLANT
/* The plant's null space R at the pose x (EXAMPLE_JOINTS x EXAMPLE_DOF, column-major): the joint
 * velocities are R xd; 0 on success. */
int example_null_space(const double *x, double *R);
#endif
#endif /* EXAMPLE_ROBOT */

#endif /* EXAMPLE_DATA_H */
