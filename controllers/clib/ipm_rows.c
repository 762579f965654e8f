/*
 * ipm_rows.c - the bound rows of the Riccati solver's interior-point method (ipm.c): the rows of
 * one solve stage by stage, their values at a point, the barrier weights and the merged rows of
 * the two sides of a bound (docs/solvers.md section 5), and the warm start from the last solve's
 * point, as it is or a stage on.
 */
#include <string.h>

#include "gpcgen_internal.h"

/* The warm start's move into the interior, controllers.gpc.ipm.WARM_SHIFT */
#define GG_IPM_WARM_SHIFT GG_R(0.1)

/* One bound row: stage j, input l, u(k+j-1) coefficient b, bound hv, side sd. */
static void add_row(gpcgen_ipm *ip, int j, int l, int b, gpcgen_real hv, gpcgen_real sd)
{
    const int m = ip->m;
    ip->cj[m] = j, ip->cl[m] = l, ip->cb[m] = b, ip->h[m] = hv, ip->sd[m] = sd;
    ip->ck[m] = 0, ip->ca[m] = -1;
    ip->m = m + 1;
}

/* One soft row at stage j: kind k (1: z row of output l, 2: s >= 0), slack a, bound hv, side sd. */
static void add_soft_row(gpcgen_ipm *ip, int j, int k, int l, int a, gpcgen_real hv, gpcgen_real sd)
{
    add_row(ip, j, l, 0, hv, sd);
    ip->ck[ip->m - 1] = k;
    ip->ca[ip->m - 1] = a;
}

/* The merged row of the bound rows from `from` on (at most two, the sides of one bound). */
static void merge_rows(gpcgen_ipm *ip, int from)
{
    const int k = ip->mk;
    int i;
    if (from == ip->m) {
        return;
    }
    ip->kl[k] = ip->cl[from];
    ip->kcb[k] = ip->cb[from];
    ip->kup[k] = ip->klo[k] = -1;
    for (i = from; i < ip->m; ++i) {
        if (ip->sd[i] > GG_R(0.0)) {
            ip->kup[k] = i;
        } else {
            ip->klo[k] = i;
        }
    }
    ip->coupled |= ip->kcb[k] != 0;
    ip->mk = k + 1;
}

/* 1 when stage j + 1 has the rows of stage j: their number and, row by row, kind, input or
 * output, slack, u(k+j-1) coefficient and side (the bounds are those of every stage, so this
 * holds where the same kinds of bound reach both stages). j < N. */
static int same_rows(const gpcgen_ipm *ip, int j)
{
    const int a = ip->first[j], b = ip->first[j + 1], n = b - a;
    int i;
    if (ip->first[j + 2] - b != n) {
        return 0;
    }
    for (i = 0; i < n; ++i) {
        if (ip->ck[a + i] != ip->ck[b + i] || ip->cl[a + i] != ip->cl[b + i] || ip->ca[a + i] != ip->ca[b + i]
            || ip->cb[a + i] != ip->cb[b + i] || ip->sd[a + i] != ip->sd[b + i]) {
            return 0;
        }
    }
    return 1;
}

/* The rows, stage by stage (the order of the numpy twin's stage constraints): for j < Nu and each
 * input l, du (upper then lower side), then u, finite sides only; for N0 < j <= N the soft rows,
 * -z_l - s_lo <= off - z_min per lower slack, then z_l - s_hi <= z_max - off per upper one
 * (z_l = Cz_l x + Dz_l u over the stage state);
 * at stage 0 -s <= 0 per slack. side sd: +1 g = e, -1 g = -e; cb: the coefficient (0, +1, -1,
 * before the side) of the stage state's u(k+j-1)[l]. Then which stages have the next one's rows,
 * the merged rows, one per hard bound with a finite side, and the profiles of the arrays; from the
 * bounds, the estimate X (its u part for the incremental algorithm) and base u(k-1) of pb. */
void gpcgen_ipm_rows(gpcgen_ipm *ip, const gpcgen_ipm_problem *pb)
{
    const gpcgen_real *u_min = pb->u_min, *u_max = pb->u_max, *du_min = pb->du_min, *du_max = pb->du_max;
    const gpcgen_real *X = pb->X, *base = pb->base;
    const int has_u = pb->has_u, has_du = pb->has_du;
    const int nu = ip->nu, inc = ip->incremental, ns = ip->ns, last = ns > 0 ? ip->N : ip->Nu - 1;
    const gpcgen_ipm_soft *sf = ip->soft;
    int j, l, c, rt;
    ip->m = ip->mk = ip->coupled = 0;
    for (j = 0; j <= last; ++j) {
        if (j < ip->Nu && has_du) {
            for (l = 0; l < nu; ++l) {
                const int b = inc ? 0 : -1, from = ip->m;
                if (isfinite(du_max[l])) {
                    add_row(ip, j, l, b, du_max[l], GG_R(1.0));
                }
                if (isfinite(du_min[l])) {
                    add_row(ip, j, l, b, -du_min[l], GG_R(-1.0));
                }
                merge_rows(ip, from);
            }
        }
        if (j < ip->Nu && has_u) {
            for (l = 0; l < nu; ++l) {
                const int b = inc ? 1 : 0, from = ip->m;
                const gpcgen_real off = inc ? base[l] - X[ip->nx + l] : GG_R(0.0);
                if (isfinite(u_max[l])) {
                    add_row(ip, j, l, b, u_max[l] - off, GG_R(1.0));
                }
                if (isfinite(u_min[l])) {
                    add_row(ip, j, l, b, -(u_min[l] - off), GG_R(-1.0));
                }
                merge_rows(ip, from);
            }
        }
        if (ns > 0 && j > ip->N0) {
            const gpcgen_real *f = sf->off + (size_t)(j - 1) * sf->nz;
            int a;
            for (a = 0; a < sf->nlo; ++a) {
                l = sf->zlo[a];
                add_soft_row(ip, j, 1, l, a, f[l] - sf->z_min[l], GG_R(-1.0));
            }
            for (a = 0; a < sf->nhi; ++a) {
                l = sf->zhi[a];
                add_soft_row(ip, j, 1, l, sf->nlo + a, sf->z_max[l] - f[l], GG_R(1.0));
            }
        }
        if (ns > 0 && j == 0) {
            int a;
            for (a = 0; a < ns; ++a) {
                add_soft_row(ip, j, 2, -1, a, GG_R(0.0), GG_R(-1.0));
            }
        }
    }
    for (j = 0, l = 0; j <= ip->N + 1; ++j) { /* first[j]: the first row of stage j */
        while (l < ip->m && ip->cj[l] < j) {
            ++l;
        }
        ip->first[j] = l;
    }
    for (j = 0; j <= ip->N; ++j) {
        ip->same[j] = j < ip->N && same_rows(ip, j);
    }
    /* every stage has the same bounds: nb merged rows each */
    ip->nb = ip->mk / ip->Nu;
    rt = nu + (ip->nb > (ip->coupled ? nu : 0) ? ip->nb : (ip->coupled ? nu : 0));
    for (c = 0; c < ip->ct; ++c) {
        ip->row_endT[c] = rt;
    }
    for (c = 0; c < ip->cols; ++c) { /* v: Rvv and P rows; x: and the outputs; u: and Ruu */
        const int nxr = nu + ip->pmax + ip->ny;
        ip->row_end[c] = c < nu ? nu + ip->pmax : (c < nu + ip->nx ? nxr : nxr + (ip->coupled ? nu : 0));
    }
    if (ns > 0) { /* v: Rvv and P rows; s: and the z rows; x: and the outputs; u: and Ruu */
        const int n = ip->n, ps = ip->ps, ny = ip->ny;
        for (c = 0; c < ip->cs; ++c) {
            ip->row_endS[c] = c < nu ? nu + ps
                                     : (c < nu + ns ? nu + ps + ns
                                                    : (c < nu + ns + ip->nx || !ip->coupled ? nu + ps + ns + ny
                                                                                            : nu + ps + ns + ny + nu));
            if (c < ns + n) {
                ip->row_endN[c] = c < ns ? ps + ns : ps + ns + ny;
            }
        }
    }
}

/* u(k+j-1) of the stage states j < Nu for the decisions v (Nu nu): xu0 the first (base for the
 * absolute algorithm, the estimate's u part for the incremental one; zero for a step) */
void gpcgen_ipm_state_inputs(const gpcgen_ipm *ip, const gpcgen_real *v, const gpcgen_real *xu0,
                         gpcgen_real *xu)
{
    const int nu = ip->nu;
    int j, l;
    for (l = 0; l < nu; ++l) {
        xu[l] = xu0 != NULL ? xu0[l] : GG_R(0.0);
    }
    for (j = 1; j < ip->Nu; ++j) {
        for (l = 0; l < nu; ++l) {
            xu[(size_t)j * nu + l] = ip->incremental ? xu[(size_t)(j - 1) * nu + l] + v[(size_t)(j - 1) * nu + l]
                                                     : v[(size_t)(j - 1) * nu + l];
        }
    }
}

gpcgen_real gpcgen_ipm_zcoef(const gpcgen_ipm_soft *sf, int l, int c, int nx)
{
    if (c < nx) {
        return sf->Cz[l + (size_t)c * sf->nz];
    }
    return sf->Dz != NULL ? sf->Dz[l + (size_t)(c - nx) * sf->nz] : GG_R(0.0);
}

/* G [v; xu; xs; s] row by row into out (xs: (N + 1) n stage states, s: the slacks) */
void gpcgen_ipm_values(const gpcgen_ipm *ip, const gpcgen_real *v, const gpcgen_real *xu, const gpcgen_real *xs,
                   const gpcgen_real *s, gpcgen_real *out)
{
    int i;
    for (i = 0; i < ip->m; ++i) {
        if (ip->ck[i] == 0) {
            const size_t k = (size_t)ip->cj[i] * ip->nu + (size_t)ip->cl[i];
            gpcgen_real g = v[k];
            if (ip->cb[i] != 0) {
                g += (gpcgen_real)ip->cb[i] * xu[k];
            }
            out[i] = ip->sd[i] * g;
        } else if (ip->ck[i] == 1) { /* sd (Cz_l x_j + Dz_l u_j) - s_a over the stage state */
            const gpcgen_ipm_soft *sf = ip->soft;
            const gpcgen_real *x = xs + (size_t)ip->cj[i] * ip->n;
            const int nc = sf->Dz != NULL ? ip->n : ip->nx;
            gpcgen_real g = GG_R(0.0);
            int c;
            for (c = 0; c < nc; ++c) {
                g += gpcgen_ipm_zcoef(sf, ip->cl[i], c, ip->nx) * x[c];
            }
            out[i] = ip->sd[i] * g - s[ip->ca[i]];
        } else {
            out[i] = -s[ip->ca[i]];
        }
    }
}

/* The merged rows' targets (w_up tau_up - w_lo tau_lo) / (2 ms) from the rows' tau in tg */
void gpcgen_ipm_merged_targets(gpcgen_ipm *ip)
{
    int i;
    for (i = 0; i < ip->mk; ++i) {
        const int up = ip->kup[i], lo = ip->klo[i];
        gpcgen_real t = GG_R(0.0);
        if (up >= 0) {
            t += ip->w[up] * ip->tg[up];
        }
        if (lo >= 0) {
            t -= ip->w[lo] * ip->tg[lo];
        }
        ip->mt[i] = t / (GG_R(2.0) * ip->ms[i]);
    }
}

/* the barrier weights w = lambda / t per bound row with sqrt(w / 2), and each merged row's
 * sqrt((w_up + w_lo) / 2) */
void gpcgen_ipm_weights(gpcgen_ipm *ip)
{
    int i;
    for (i = 0; i < ip->m; ++i) {
        ip->w[i] = ip->lam[i] / ip->t[i];
        ip->sq[i] = GG_SQRT(ip->w[i] / GG_R(2.0)); /* the soft rows' barrier rows */
    }
    for (i = 0; i < ip->mk; ++i) {
        gpcgen_real s = GG_R(0.0);
        if (ip->kup[i] >= 0) {
            s += ip->w[ip->kup[i]];
        }
        if (ip->klo[i] >= 0) {
            s += ip->w[ip->klo[i]];
        }
        ip->ms[i] = GG_SQRT(s / GG_R(2.0));
    }
}

/* How many rows on the kept entries of stage j's rows lie: a stage on (shift = 1) where the next
 * stage has the same rows (ip->same), else none. */
static int stage_offset(const gpcgen_ipm *ip, int j, int shift)
{
    return shift && ip->same[j] ? ip->first[j + 1] - ip->first[j] : 0;
}

/* Which start would have been nearer the point this solve ended at, made from the kept one it
 * started from: the rows on which the kept point, as it is (0) or a stage on (1), says whether the
 * bound holds (lambda > t) other than the end point does. 1 when a stage on misses fewer. */
static int shift_predicts(const gpcgen_ipm *ip)
{
    int i, j, miss[2] = {0, 0};
    for (j = 0; j <= ip->N; ++j) {
        const int d = stage_offset(ip, j, 1);
        for (i = ip->first[j]; i < ip->first[j + 1]; ++i) {
            const int on = ip->lam[i] > ip->t[i];
            miss[0] += on != (ip->lk[i] > ip->tk[i]);
            miss[1] += on != (ip->lk[i + d] > ip->tk[i + d]);
        }
    }
    return miss[1] < miss[0];
}

void gpcgen_ipm_keep(gpcgen_ipm *ip)
{
    ip->shift = ip->ran && ip->warm ? shift_predicts(ip) : 0;
    ip->warm = ip->ran;
    if (ip->ran) {
        memcpy(ip->tk, ip->t, (size_t)ip->m * sizeof(gpcgen_real));
        memcpy(ip->lk, ip->lam, (size_t)ip->m * sizeof(gpcgen_real));
    }
}

void gpcgen_ipm_forget(gpcgen_ipm *ip)
{
    ip->warm = ip->shift = 0;
}

/* The kept start, as it is or a stage on (gpcgen_ipm_keep's choice, stage_offset), moved into the
 * interior (controllers.gpc.ipm.WARM_SHIFT) */
void gpcgen_ipm_warm_start(gpcgen_ipm *ip)
{
    const int m = ip->m;
    gpcgen_real lmax = GG_R(0.0);
    int i, j;
    for (i = 0; i < m; ++i) {
        lmax = gg_max(lmax, ip->lk[i]);
    }
    for (j = 0; j <= ip->N; ++j) {
        const int d = stage_offset(ip, j, ip->shift);
        for (i = ip->first[j]; i < ip->first[j + 1]; ++i) {
            ip->t[i] = gg_max(ip->tk[i + d], GG_IPM_WARM_SHIFT * (GG_R(1.0) + GG_FABS(ip->h[i])));
            ip->lam[i] = gg_max(ip->lk[i + d], GG_IPM_WARM_SHIFT * (GG_R(1.0) + lmax));
        }
    }
}
