/*
 * robot_log.c - the log gpcgen simulate --backend c writes of a robot GPC, <controller>.csv
 * (written by gpcgen export; do not edit). Every number as %.17g, one row per sample:
 *
 *   t                          time k Ts (s)
 *   w_x, w_y (, w_phi)         the setpoint w(k)
 *   x_x, x_y (, x_phi)         the plant's true pose
 *   ymeas_x, ..                the measured pose y(k), noise included
 *   u1_V, .. (u1_Nm, ..)       the input the actuators apply: terminal voltages (the plant with DC
 *                              drives) or joint torques (the mechanical plant with ideal drives)
 *   tau1, ..                   joint torques (Nm)
 *   i1, ..                     drive currents (A)
 *   v1, ..                     terminal voltages (V)
 *   antagonistic               |tau_a| (Nm): the torque the drives exert against each other
 *   error                      |p - p_ref| (m): hypot of the platform's position error
 *
 * and for a constrained GPC (EXAMPLE_RECORD) the controller's record:
 *
 *   cmd1_V, ..                 the controller's output u(k) (the applied input: nothing clips it)
 *   ur1_V, ..                  its model input u_r(k), without the output offset (gpcgen_input)
 *   qp_iterations, qp_active   the constrained solver's iterations and final working set
 *   qp_capped                  1 when the iteration cap ended the solve (qp_status != 0)
 *                              (gpcgen_get_stats of the step)
 *
 * The signals are those of controllers.experiments.robot_report.run_metrics, from the plant's
 * state X(k), in double:
 *   plant with drives, X = [x; xd; M_k]: tau = ratio eta M_k, i = M_k / k_t, v = u;
 *   mechanical plant, X = [x; xd]: tau = u, i = tau / (ratio eta k_t), and the static voltage
 *   v = R_a i + k_e ratio theta' (the inductance's L di/dt neglected), theta' = (R(x) xd)[driven]
 *   the driven joints' velocities, R(x) the plant's null space (example_null_space).
 *
 * The antagonistic torque is the norm of the orthogonal projection of tau onto the null space of
 * A = R^T T(x) (i x m) at the true pose x: tau_a = (I - pinv(A) A) tau (paper 001, eq 10,
 * F = R^T T tau). robot_antagonistic computes it with a Householder QR of A^T (m x i) with column
 * pivoting: A^T P = Q R_, so the first r columns of Q span the row space of A and
 * |tau_a| = |(Q^T tau)[r..m-1]|, the reflections applied to tau directly (Q is never formed).
 * Rank rule, comparable to numpy's (matrix_rank, and the SVD of run_metrics): numpy counts the
 * singular values above s_1 max(i, m) eps; here a pivot |R_jj| (the largest norm left in the
 * remaining columns) counts when it is above |R_11| max(i, m) eps. |R_11| is the largest row norm
 * of A, within a factor sqrt(i) of s_1, and the pivots of a column-pivoted QR follow the singular
 * values; at the poses a plant accepts (R^T T well away from singular, modelgen.model
 * check_pose) both rules give r = i.
 */
#include <float.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "example_data.h"
#include "robot_log.h"

#if EXAMPLE_DOF < 2 || EXAMPLE_DOF > 3
#error "a robot's pose has 2 (x, y) or 3 (x, y, phi) coordinates"
#endif
#if GPCGEN_CONFIG_NY != EXAMPLE_DOF || GPCGEN_CONFIG_NU != EXAMPLE_DRIVES
#error "the controller measures the pose and commands the drives"
#endif

enum { NI = EXAMPLE_DOF, NM = EXAMPLE_DRIVES };

#if EXAMPLE_DRIVE_PLANT
#define UNIT "V"
#else
#define UNIT "Nm"
#endif

static const char *const coordinate[3] = {"x", "y", "phi"};

static void names(const char *prefix, const char *suffix, int n, int numbered)
{
    int j;
    for (j = 0; j < n; ++j) {
        if (numbered) {
            printf(",%s%d%s", prefix, j + 1, suffix);
        } else {
            printf(",%s%s", prefix, coordinate[j]);
        }
    }
}

void robot_log_header(void)
{
    printf("t");
    names("w_", "", NI, 0);
    names("x_", "", NI, 0);
    names("ymeas_", "", NI, 0);
    names("u", "_" UNIT, NM, 1);
    names("tau", "", NM, 1);
    names("i", "", NM, 1);
    names("v", "", NM, 1);
    printf(",antagonistic,error");
    if (EXAMPLE_RECORD) {
        names("cmd", "_" UNIT, NM, 1);
        names("ur", "_" UNIT, NM, 1);
        printf(",qp_iterations,qp_active,qp_capped");
    }
    printf("\n");
}

/* sqrt of the sum of squares of x[0..n-1] */
static double norm2(const double *x, int n)
{
    double s = 0.0;
    int r;
    for (r = 0; r < n; ++r) {
        s += x[r] * x[r];
    }
    return sqrt(s);
}

/* the reflection H = I - v v^T / beta applied to y (rows j..NM-1); v = (v0, a[j+1..NM-1]) */
static void reflect(double v0, const double *a, double beta, double *y, int j)
{
    double dot = v0 * y[j], f;
    int r;
    for (r = j + 1; r < NM; ++r) {
        dot += a[r] * y[r];
    }
    f = dot / beta;
    y[j] -= f * v0;
    for (r = j + 1; r < NM; ++r) {
        y[r] -= f * a[r];
    }
}

double robot_antagonistic(const double *RtT, const double *tau)
{
    double a[NM * NI];   /* A^T, NM x NI column-major: column c is row c of R^T T */
    double z[NM];        /* Q^T tau, built reflection by reflection */
    double tol = 0.0;
    const int steps = NI < NM ? NI : NM;
    int c, r, j, rank = 0;
    for (c = 0; c < NI; ++c) {
        for (r = 0; r < NM; ++r) {
            a[c * NM + r] = RtT[c + r * NI];
        }
    }
    memcpy(z, tau, sizeof(z));
    for (j = 0; j < steps; ++j) {
        double best = -1.0, x0, alpha, beta, v0;
        int p = j;
        for (c = j; c < NI; ++c) {   /* the pivot: the largest norm left in rows j.. */
            const double s = norm2(&a[c * NM + j], NM - j);
            if (s > best) {
                best = s;
                p = c;
            }
        }
        if (j == 0) {
            tol = best * (double)(NM > NI ? NM : NI) * DBL_EPSILON;
        }
        if (!(best > tol)) {         /* what is left is rounding: the rank is j */
            break;
        }
        if (p != j) {
            for (r = 0; r < NM; ++r) {
                const double t = a[j * NM + r];
                a[j * NM + r] = a[p * NM + r];
                a[p * NM + r] = t;
            }
        }
        /* H maps column j's rows j.. onto alpha e_j: v = x - alpha e_1, v^T v / 2 = beta */
        x0 = a[j * NM + j];
        alpha = x0 >= 0.0 ? -best : best;
        v0 = x0 - alpha;
        beta = best * (best + fabs(x0));
        for (c = j + 1; c < NI; ++c) {
            reflect(v0, &a[j * NM], beta, &a[c * NM], j);
        }
        reflect(v0, &a[j * NM], beta, z, j);
        a[j * NM + j] = alpha;
        ++rank;
    }
    return norm2(&z[rank], NM - rank);
}

int robot_log_row(long k, const double *X, const double *w, const double *y, const double *u,
                  const gpcgen_controller *ctl)
{
    double RtT[NI * NM], tau[NM], current[NM], voltage[NM];
    int j;
#if EXAMPLE_DRIVE_PLANT
    for (j = 0; j < NM; ++j) {
        const double Mk = X[2 * NI + j];
        tau[j] = Mk * example_gear[j];
        current[j] = Mk / example_kt[j];
        voltage[j] = u[j];
    }
#else
    double R[EXAMPLE_JOINTS * NI];
    if (example_null_space(X, R) != 0) {
        return 1;
    }
    for (j = 0; j < NM; ++j) {
        double rate = 0.0;   /* the driven joint's velocity theta' = (R xd)[driven] */
        int c;
        for (c = 0; c < NI; ++c) {
            rate += R[example_driven[j] + c * EXAMPLE_JOINTS] * X[NI + c];
        }
        tau[j] = u[j];
        current[j] = u[j] / (example_gear[j] * example_kt[j]);
        voltage[j] = example_resistance[j] * current[j] + example_ke_ratio[j] * rate;
    }
#endif
    if (example_input_map(X, RtT) != 0) {
        return 1;
    }
    printf("%.17g", (double)((int)k * GPCGEN_CONFIG_TS));
    for (j = 0; j < NI; ++j) printf(",%.17g", w[j]);
    for (j = 0; j < NI; ++j) printf(",%.17g", X[j]);
    for (j = 0; j < NI; ++j) printf(",%.17g", y[j]);
    for (j = 0; j < NM; ++j) printf(",%.17g", u[j]);
    for (j = 0; j < NM; ++j) printf(",%.17g", tau[j]);
    for (j = 0; j < NM; ++j) printf(",%.17g", current[j]);
    for (j = 0; j < NM; ++j) printf(",%.17g", voltage[j]);
    printf(",%.17g,%.17g", robot_antagonistic(RtT, tau), hypot(X[0] - w[0], X[1] - w[1]));
    if (EXAMPLE_RECORD) {
        gpcgen_stats stats;
        const gpcgen_real *ur = gpcgen_input(ctl);
        gpcgen_get_stats(ctl, &stats);
        for (j = 0; j < NM; ++j) printf(",%.17g", u[j]);
        for (j = 0; j < NM; ++j) printf(",%.17g", (double)ur[j]);
        printf(",%d,%d,%d", stats.qp_iterations, stats.qp_active, stats.qp_status != 0);
    }
    printf("\n");
    return 0;
}
