/*
 * loop_kalman.c - the loop's square-root Kalman sweeps (kalman.c's combined update, paper 000,
 * eqs 24-27): the initial factor at create and reset, the warm-started sweeps and the filter
 * gain of each preparation.
 */
#include <math.h>
#include <stdint.h>
#include <string.h>

#include "gpcgen_internal.h"

/* Up to budget combined updates on the model in ctl->Ap from S0 (NULL: S = 0), stopping early
 * when one meets kalman_tol; *S_out points at the last factor (one of ctl->S_a, ctl->S_b), the
 * R factor of the last update is left in the Kalman workspace for gpcgen_kf_gain. */
static gpcgen_status kalman_sweeps(gpcgen_controller *ctl, const gpcgen_real *S0, int budget,
                                   const gpcgen_real **S_out, int *iterations, int *converged,
                                   gpcgen_real *change)
{
    const size_t sz = (size_t)ctl->nxp * ctl->nxp;
    gpcgen_real *S = ctl->S_a, *Sn = ctl->S_b, *t;
    int it;

    if (S0 != NULL) {
        memcpy(S, S0, sz * sizeof(gpcgen_real));
    } else {
        memset(S, 0, sz * sizeof(gpcgen_real));
    }
    *converged = 0;
    *change = 0.0;
    for (it = 1; it <= budget; ++it) {
        gpcgen_real size, diff = 0.0;
        size_t q;
        gpcgen_kf_update(&ctl->kf, ctl->Ap, ctl->Cp, S, Sn);
        size = GG_SQRT(gpcgen_la_sumsq((int)sz, Sn));
        for (q = 0; q < sz; ++q) {
            gpcgen_real dq = Sn[q] - S[q];
            diff += dq * dq;
        }
        diff = GG_SQRT(diff);
        *change = size > GG_R(0.0) ? diff / size : (diff == GG_R(0.0) ? GG_R(0.0) : GG_INF);
        t = S;
        S = Sn;
        Sn = t;
        if (!isfinite(size) || !isfinite(diff)) {
            return GPCGEN_ERR_NONFINITE_RESULT;
        }
        if (diff <= ctl->tol * size) {
            *converged = 1;
            break;
        }
    }
    *iterations = it > budget ? budget : it;
    *S_out = S;
    return GPCGEN_OK;
}

/* The initial factor S_init on the model in ctl->Ap: the given S0, or the iteration from S = 0
 * to kalman_tol within kalman_max_iter updates (their count in *iterations). */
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
    st = kalman_sweeps(ctl, NULL, ctl->max_iter, &S, iterations, &converged, &change);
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
 * step, S_init at create and reset), the gain from the last of them. With kalman_sweeps = 0 a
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
    st = kalman_sweeps(ctl, S_warm, ctl->sweeps > 0 ? ctl->sweeps : 1, &S, &it, &converged,
                       &change);
    if (st != GPCGEN_OK) {
        return st;
    }
    st = gpcgen_kf_gain(&ctl->kf, nw->kfg);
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

