/*
 * loop_kalman.c - the loop's square-root Kalman sweeps (kalman.c's combined update, paper 000,
 * eqs 24-27): the initial factor at create and reset, the warm-started sweeps and the filter
 * gain of each preparation.
 */
#include <math.h>
#include <stdint.h>
#include <string.h>

#include "gpcgen_internal.h"

/* Up to budget combined updates on the model in ctl->Ap from S0 (NULL: S = 0), each followed by
 * its filter gain; they stop at the first update j >= 2 of this call whose gain K_j meets the
 * test ||K_j - K_(j-1)||_F <= kalman_tol ||K_j||_F (controllers.estimation.kalman.steady_state,
 * which also says why the gain and not the factor is tested: the factor carries the covariance
 * of modes the output does not see, where rounding accumulates undamped). kfg (nxp x ny, the
 * caller's) holds the previous update's gain and receives the last one; the gain of an update is
 * first made in the Kalman workspace's ny x nxp array CAS, which only the next update uses.
 * *S_out points at the last factor (one of ctl->S_a, ctl->S_b). */
static gpcgen_status kalman_sweeps(gpcgen_controller *ctl, const gpcgen_real *S0, int budget, gpcgen_real *kfg,
                                   const gpcgen_real **S_out, int *iterations, int *converged,
                                   gpcgen_real *change)
{
    const size_t sz = (size_t)ctl->nxp * ctl->nxp, nk = (size_t)ctl->nxp * ctl->dims.ny;
    gpcgen_real *S = ctl->S_a, *Sn = ctl->S_b, *K = ctl->kf.CAS, *t;
    gpcgen_status st;
    int it;

    if (S0 != NULL) {
        memcpy(S, S0, sz * sizeof(gpcgen_real));
    } else {
        memset(S, 0, sz * sizeof(gpcgen_real));
    }
    *converged = 0;
    *change = GG_INF; /* one update has no gain to compare with */
    for (it = 1; it <= budget; ++it) {
        gpcgen_real size, diff = 0.0;
        size_t q;
        gpcgen_kf_update(&ctl->kf, ctl->Ap, ctl->Cp, S, Sn);
        t = S;
        S = Sn;
        Sn = t;
        if (!isfinite(gpcgen_la_sumsq((int)sz, S))) {
            return GPCGEN_ERR_NONFINITE_RESULT;
        }
        st = gpcgen_kf_gain(&ctl->kf, K);
        if (st != GPCGEN_OK) {
            return st;
        }
        size = GG_SQRT(gpcgen_la_sumsq((int)nk, K));
        if (!isfinite(size)) {
            return GPCGEN_ERR_NONFINITE_RESULT;
        }
        if (it > 1) {
            for (q = 0; q < nk; ++q) {
                gpcgen_real dq = K[q] - kfg[q];
                diff += dq * dq;
            }
            diff = GG_SQRT(diff);
            *change = size > GG_R(0.0) ? diff / size : (diff == GG_R(0.0) ? GG_R(0.0) : GG_INF);
        }
        memcpy(kfg, K, nk * sizeof(gpcgen_real));
        if (it > 1 && diff <= ctl->tol * size) {
            *converged = 1;
            break;
        }
    }
    *iterations = it > budget ? budget : it;
    *S_out = S;
    return GPCGEN_OK;
}

/* The initial factor S_init on the model in ctl->Ap: the given S0, or the iteration from S = 0
 * to kalman_tol within kalman_max_iter updates (their count in *iterations). It is made while
 * create or reset prepares the spare state (loop.c, initialise), whose gain array the iteration
 * uses for its gains; the preparation's own sweeps write that array afterwards. */
gpcgen_status gpcgen_loop_initial_factor(gpcgen_controller *ctl, gpcgen_real *S_init, int *iterations)
{
    const size_t sz = (size_t)ctl->nxp * ctl->nxp;
    const gpcgen_real *S;
    int converged;
    gpcgen_real change;
    gpcgen_status st;

    *iterations = 0;
    if (ctl->has_S0) {
        memcpy(S_init, ctl->S0, sz * sizeof(gpcgen_real));
        return GPCGEN_OK;
    }
    st = kalman_sweeps(ctl, NULL, ctl->max_iter, ctl->state[1 - ctl->active].kfg, &S, iterations, &converged,
                       &change);
    if (st != GPCGEN_OK) {
        return st;
    }
    if (!converged) {
        return GPCGEN_ERR_KALMAN_NOT_CONVERGED;
    }
    if (!gpcgen_la_finite((int)sz, S)) {
        return GPCGEN_ERR_NONFINITE_RESULT;
    }
    memcpy(S_init, S, sz * sizeof(gpcgen_real));
    return GPCGEN_OK;
}

/* Kalman on the model in ctl->Ap: kalman_sweeps updates warm-started from S_warm (prev->S at a
 * step, S_init at create and reset), the gain from the last of them (the first of a call never
 * meets kalman_tol: it has no gain of this call to compare with). With kalman_sweeps = 0 a
 * step keeps prev's factor and gain; the preparation at create (prev == NULL) keeps S_init and
 * takes the gain from one update from it (its factor discarded), so the gain is that of S_init. */
gpcgen_status gpcgen_loop_kalman_step(gpcgen_controller *ctl, const gpcgen_real *S_warm,
                                 const gpcgen_loop_state *prev, gpcgen_loop_state *nw, gpcgen_stats *stats)
{
    const int nxp = ctl->nxp, ny = ctl->dims.ny;
    const size_t sz = (size_t)nxp * nxp;
    const gpcgen_real *S;
    int it, converged;
    gpcgen_real change;
    gpcgen_status st;

    if (prev != NULL && ctl->sweeps == 0) {
        memcpy(nw->S, prev->S, sz * sizeof(gpcgen_real));
        memcpy(nw->kfg, prev->kfg, (size_t)nxp * ny * sizeof(gpcgen_real));
        stats->kalman_converged = prev->stats.kalman_converged;
        stats->kalman_change = prev->stats.kalman_change;
        return GPCGEN_OK;
    }
    /* the gain of the last sweep lands in nw->kfg */
    st = kalman_sweeps(ctl, S_warm, ctl->sweeps > 0 ? ctl->sweeps : 1, nw->kfg, &S, &it, &converged,
                       &change);
    if (st != GPCGEN_OK) {
        return st;
    }
    if (ctl->sweeps > 0) {
        memcpy(nw->S, S, sz * sizeof(gpcgen_real));
        stats->kalman_iterations += it;
    } else {
        memcpy(nw->S, S_warm, sz * sizeof(gpcgen_real));
    }
    stats->kalman_converged = converged;
    stats->kalman_change = change;
    return GPCGEN_OK;
}

