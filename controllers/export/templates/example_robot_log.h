/*
 * robot_log.h - the log gpcgen simulate --backend c writes of a robot GPC (written by gpcgen
 * export; do not edit). robot_log.c says what each column is and how it is computed.
 */
#ifndef ROBOT_LOG_H
#define ROBOT_LOG_H

#include "controller_config.h"

/* The header line of simulate's <controller>.csv. */
void robot_log_header(void);

/* One row of it: sample k, the plant's true state X(k), the setpoint row w(k) (NY values), the
 * measured pose y(k), the input u(k) the actuators apply, and the controller (its solver's
 * record and model input, for a constrained GPC). 0: printed; 1: a generated plant function
 * failed at X(k) (nothing printed). */
int robot_log_row(long k, const double *X, const double *w, const double *y, const double *u,
                  const gpcgen_controller *ctl);

/* |tau_a|: the norm of the part of the joint torques tau (EXAMPLE_DRIVES) in the null space of the
 * input map RtT = R^T T (EXAMPLE_DOF x EXAMPLE_DRIVES, column-major). */
double robot_antagonistic(const double *RtT, const double *tau);

#endif /* ROBOT_LOG_H */
