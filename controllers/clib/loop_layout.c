/*
 * loop_layout.c - the controller's memory: the checks of the dims and the layout of every array
 * in the caller's memory (gpcgen_memsize, gpcgen_create). Nothing is allocated.
 */
#include <math.h>
#include <stdint.h>
#include <string.h>

#include "gpcgen_internal.h"

void *gpcgen_take(gpcgen_arena *a, size_t bytes)
{
    size_t start = (a->used + (GG_ALIGN - 1)) & ~(size_t)(GG_ALIGN - 1);
    a->used = start + bytes;
    return a->base != NULL ? (void *)(a->base + start) : NULL;
}

int gpcgen_loop_dims_ok(const gpcgen_dims *d)
{
    if (d->nx < 1 || d->nu < 1 || d->ny < 1 || d->nf < 1 || d->np < 0 || d->np > d->nx) {
        return 0;
    }
    if (d->N < 1 || d->Nu < 1 || d->Nu > d->N || d->N0 < 0 || d->N0 >= d->N) {
        return 0;
    }
    if ((d->incremental != 0 && d->incremental != 1) || (d->constrained != 0 && d->constrained != 1)
        || d->nz < 0 || d->nz > GG_MAX_DIM || (d->nz > 0 && !d->constrained)) {
        return 0;
    }
    if (d->qp_cap < 0 || (long long)d->qp_cap > (long long)d->Nu * d->nu + 2LL * d->nz) {
        return 0;
    }
    if (d->nw < 0 || d->nq < 0 || d->nr < 0) {
        return 0;
    }
    if (d->solver != GPCGEN_SOLVER_CONDENSED && d->solver != GPCGEN_SOLVER_RICCATI
        && d->solver != GPCGEN_SOLVER_AUTO) {
        return 0;
    }
    if (d->sz_arg < 0 || d->sz_res < 0 || d->sz_iw < 0 || d->sz_w < 0) {
        return 0;
    }
    if (d->nx > GG_MAX_DIM || d->nu > GG_MAX_DIM || d->ny > GG_MAX_DIM || d->nf > GG_MAX_DIM
        || d->N > GG_MAX_DIM || d->nw > GG_MAX_DIM || d->nq > GG_MAX_DIM || d->nr > GG_MAX_DIM
        || d->sz_arg > GG_MAX_DIM || d->sz_res > GG_MAX_DIM || d->sz_iw > 100 * GG_MAX_DIM
        || d->sz_w > 100 * GG_MAX_DIM) {
        return 0;
    }
    /* the derived sizes are ints: keep every product of two dimensions, and the stack, in range
     * (in exact integers: each factor is at most GG_MAX_DIM, so no product below overflows) */
    {
        typedef long long gg_ll;
        const gg_ll nxp = (gg_ll)d->nx + (d->incremental ? (gg_ll)d->nu : 0);
        const gg_ll n = (gg_ll)d->Nu * d->nu, m = (gg_ll)(d->N - d->N0) * d->ny + n;
        const gg_ll big = 100000000LL;
        const gg_ll v[8] = {(gg_ll)d->nx, nxp, (gg_ll)d->nu, (gg_ll)d->ny, (gg_ll)d->nf + 1,
                            (gg_ll)d->nw, (gg_ll)d->nq, (gg_ll)d->nr};
        int i, j;
        for (i = 0; i < 8; ++i) { /* every pair, squares included (ny ny, ny nq, nf nu, ...) */
            for (j = i; j < 8; ++j) {
                if (v[i] * v[j] > big) {
                    return 0;
                }
            }
        }
        if (nxp * (d->ny + nxp + d->nr + d->nq) > big || m * n > big
            || (gg_ll)d->N * d->ny * d->nu > big || (gg_ll)d->nx * (d->nx + d->nf + 1) > big) {
            return 0;
        }
    }
    return 1;
}

/* Lay out every array; with a->base == NULL only the size is computed. */
void gpcgen_loop_layout(const gpcgen_dims *d, gpcgen_arena *a, gpcgen_controller *ctl)
{
    /* sizes in size_t: a product of two of them cannot wrap whatever dims_ok lets through */
    const size_t nx = (size_t)d->nx, nu = (size_t)d->nu, ny = (size_t)d->ny, nf = (size_t)d->nf;
    const size_t nxp = nx + (d->incremental ? nu : 0);
    const size_t nb = nf + 1;
    const size_t nq = (size_t)d->nq, nr = (size_t)d->nr;
    const size_t mW0 = nr + nxp + nq, nW = ny + nxp;
    const size_t mW = mW0 > nW ? mW0 : nW;
    const size_t n = (size_t)d->Nu * nu;
    /* only the resolved solver's arrays are taken: its prepared factorisation in the states' Mg,
     * tau and sign (fac and nt entries) */
    const gpcgen_loop_solver *sv = gpcgen_loop_solver_of(d);
    size_t fac, nt;
    int s;
    gpcgen_controller tmp;
    gpcgen_controller *c = ctl != NULL ? ctl : &tmp;

    c->C = TAKE_D(a, ny * nx);
    c->Cp = TAKE_D(a, ny * nxp);
    c->Qy = TAKE_D(a, ny * ny);
    c->Qu = TAKE_D(a, nu * nu);
    c->GQ = TAKE_D(a, nxp * nq);
    c->CGQ = TAKE_D(a, ny * nq);
    c->Sr = TAKE_D(a, ny * nr);
    c->x0 = TAKE_D(a, nxp);
    c->u0 = TAKE_D(a, nu);
    c->S0 = TAKE_D(a, nxp * nxp);
    c->S_init[0] = TAKE_D(a, nxp * nxp);
    c->S_init[1] = TAKE_D(a, nxp * nxp);
    c->arg = (const gpcgen_real **)gpcgen_take(a, (size_t)(d->sz_arg + 1) * sizeof(const gpcgen_real *));
    c->res = (gpcgen_real **)gpcgen_take(a, (size_t)(d->sz_res + 1) * sizeof(gpcgen_real *));
    c->iw = (gpcgen_int *)gpcgen_take(a, (size_t)(d->sz_iw + 1) * sizeof(gpcgen_int));
    c->w = TAKE_D(a, d->sz_w + 1);
    c->Ac = TAKE_D(a, nx * nx);
    c->Bc = TAKE_D(a, nx * nb);
    c->c = TAKE_D(a, nx);
    c->T = TAKE_D(a, nf * nu);
    c->F0 = TAKE_D(a, nf);
    c->v0 = TAKE_D(a, nu);
    c->Bd = TAKE_D(a, nx * nb);
    c->zoh_work = gpcgen_take(a, gpcgen_zoh_worksize(d->nx, d->nf + 1));
    c->Ap = TAKE_D(a, nxp * nxp);
    c->kf.W = TAKE_D(a, mW * nW);
    c->kf.off = TAKE_Z(a, nW);
    c->kf.row_end = TAKE_I(a, nW);
    c->kf.tau = TAKE_D(a, nW);
    c->kf.sign = TAKE_D(a, nW);
    c->kf.AS = TAKE_D(a, nxp * nxp);
    c->kf.CAS = TAKE_D(a, ny * nxp);
    c->kf.csel = TAKE_I(a, ny);
    c->S_a = TAKE_D(a, nxp * nxp);
    c->S_b = TAKE_D(a, nxp * nxp);
    c->innov = TAKE_D(a, ny);
    c->xf = TAKE_D(a, nxp);
    c->gpc.z = TAKE_D(a, n); /* the decisions of either solver (ric.z points here) */
    sv->layout(d, a, c, &fac, &nt);
    if (d->constrained) {
        c->bounds_work = gpcgen_take(a, gpcgen_bounds_worksize(d->nx, d->nu, d->ny, d->N, d->Nu, d->N0,
                                                        d->incremental, d->nz, sv->ipm, d->qp_cap,
                                                        sv->ipm ? 0 : fac)); /* the spare state's factor */
    }
    for (s = 0; s < 2; ++s) {
        gpcgen_loop_state *st = &c->state[s];
        st->xp = TAKE_D(a, nxp);
        st->u = TAKE_D(a, nu);
        st->u_out = TAKE_D(a, nu);
        st->xhat = TAKE_D(a, nxp);
        st->move = TAKE_D(a, nu);
        st->A = TAKE_D(a, nx * nx);
        st->B = TAKE_D(a, nx * nu);
        st->e = TAKE_D(a, nx);
        st->S = TAKE_D(a, nxp * nxp);
        st->kfg = TAKE_D(a, nxp * ny);
        st->Mg = TAKE_D(a, fac);
        st->tau = TAKE_D(a, nt);
        st->sign = TAKE_D(a, nt);
        if (d->constrained) {
            st->rows_work = gpcgen_take(a, gpcgen_bounds_rows_worksize(d->nx, d->nu, d->N, d->Nu, d->N0, d->nz, sv->ipm));
        }
    }
    c->kf.mW = (int)mW;
    c->kf.nW = (int)nW;
}

size_t gpcgen_memsize(const gpcgen_dims *dims)
{
    gpcgen_arena a;
    if (dims == NULL || !gpcgen_loop_dims_ok(dims)) {
        return 0;
    }
    a.base = NULL;
    a.used = 0;
    (void)gpcgen_take(&a, sizeof(gpcgen_controller));
    gpcgen_loop_layout(dims, &a, NULL);
    return a.used + GG_ALIGN; /* slack to align an arbitrary pointer */
}

