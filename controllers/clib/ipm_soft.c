/*
 * ipm_soft.c - soft output bounds in the Riccati solver's interior-point method (ipm.c; docs/solvers.md
 * section 5).
 *
 * Soft output bounds (ns > 0 slacks, one per output and side shared over the horizon): the rows
 * z_min - s_lo <= Cz x(k+j) + Dz u(k+j-1) + off_j <= z_max + s_hi at N0 < j <= N and s >= 0 at stage 0, and the
 * penalty rows rho s (target cslack) at stage 0. The slacks are constant states in front of the
 * stage state, and every one of the N stages gets an array of its own each iteration (the z rows
 * live beyond Nu too), columns [v_j | s | x | u] (gpcgen_ipm_factor_soft): at stage 0, with x(k)
 * and u(k-1) fixed, the slack step is the back substitution on P_0's leading ns x ns triangle (the
 * Schur complement of the slack block), and the penalty row and the barrier row of s_k >= 0 are
 * one row sqrt(rho_k^2 + w_k / 2) on s_k.
 */
#include <string.h>

#include "gpcgen_internal.h"

/* Soft bounds: the stage arrays of all N stages for the weights of this iteration. Stage j's
 * array, columns [v_j | s | x | u] (no v_j from Nu on) and rows (from row 0 without v_j)
 *
 *     [ Rvv      0       0      Rvu ]   nu rows: the bound block's triangle (j < Nu)
 *     [ P Bs    P_s     P Ad        ]   ps rows: P_{j+1} over [s | x u] (P At without v_j)
 *     [ 0     -sq I   sq sd Cz   0  ]   ns rows: the z rows (N0 < j), or at stage 0 the slack
 *                                                rows a_k = sqrt(rho_k^2 + w_k / 2) on s_k
 *     [ 0       0      Qy C      0  ]   ny rows (N0 < j)
 *     [ 0       0       0       Ruu ]   nu rows (j < Nu, a row takes u(k+j-1))
 *
 * and P_N = [z rows of stage N; Qy Cs]: the recursion carries the slacks as constant states in
 * front of the stage state, so that P_0's leading ns x ns triangle is the Schur complement of
 * the slack block. */
void gpcgen_ipm_factor_soft(gpcgen_ipm *ip, const gpcgen_ric *r)
{
    const int nx = ip->nx, nu = ip->nu, ny = ip->ny, n = ip->n, N = ip->N, Nu = ip->Nu, N0 = ip->N0;
    const int ns = ip->ns, rs = ip->rs, cs = ip->cs, ps = ip->ps, rt = ip->rt;
    const gpcgen_ipm_soft *sf = ip->soft;
    const int nzc = sf->Dz != NULL ? n : nx; /* the stage state's columns of z: x, and u with Dz */
    const size_t size = (size_t)rs * (size_t)cs;
    gpcgen_real *Pxu = ip->P + (size_t)ns * ps;
    int pr, tri, j, i, c;

    memset(ip->P, 0, (size_t)ps * (ns + n) * sizeof(gpcgen_real));
    for (i = ip->first[N]; i < ip->first[N + 1]; ++i) { /* the z rows of stage N */
        const int q = ip->ca[i];
        ip->P[q + (size_t)q * ps] = -ip->sq[i];
        for (c = 0; c < nzc; ++c) {
            Pxu[q + (size_t)c * ps] = ip->sq[i] * ip->sd[i] * gpcgen_ipm_zcoef(sf, ip->cl[i], c, nx);
        }
    }
    gpcgen_la_gemm(ny, n, ny, r->Qy, ny, r->Cs, ny, Pxu + ns, ps, 0);
    pr = ns + ny;
    tri = 0;
    for (j = N - 1; j >= 0; --j) {
        const int dec = j < Nu, r0 = dec ? nu : 0;
        const int rC = r0 + ps, rD = rC + ns, rE = rD + ny;
        const size_t *off = dec ? ip->offS : ip->offN;
        gpcgen_real *Wj = ip->W + (size_t)j * size;
        memset(Wj, 0, size * sizeof(gpcgen_real));
        if (dec) { /* [Rvv, Rvu] and Ruu from the bound block's triangle */
            const gpcgen_real *Tj = ip->WT + (size_t)j * (size_t)rt * (size_t)ip->ct;
            gpcgen_ipm_bound_block(ip, r, j);
            for (c = 0; c < nu; ++c) {
                for (i = 0; i <= c; ++i) {
                    Wj[i + off[c]] = Tj[i + (size_t)c * rt];
                }
                if (ip->coupled) {
                    for (i = 0; i < nu; ++i) {
                        Wj[i + off[nu + ns + nx + c]] = Tj[i + (size_t)(nu + c) * rt];
                    }
                    for (i = 0; i <= c; ++i) {
                        Wj[rE + i + off[nu + ns + nx + c]] = Tj[nu + i + (size_t)(nu + c) * rt];
                    }
                }
            }
        }
        /* P_{j+1} [Bs, Ad] (or At) into the stored columns [v | x u], P's slack columns as they are */
        if (tri) { /* P's first ns rows are dense over x u, the rest a triangle */
            gpcgen_ric_products(r, Pxu, ps, ns, 0, dec, Wj + r0, rs);
            gpcgen_ric_products(r, Pxu + ns, ps, pr - ns, 1, dec, Wj + r0 + ns, rs);
        } else {
            gpcgen_ric_products(r, Pxu, ps, pr, 0, dec, Wj + r0, rs);
        }
        for (c = 0; c < ns; ++c) {
            for (i = 0; i < pr; ++i) {
                Wj[r0 + i + off[r0 + c]] = ip->P[i + (size_t)c * ps];
            }
        }
        if (j > N0) {
            for (i = ip->first[j]; i < ip->first[j + 1]; ++i) {
                if (ip->ck[i] == 1) {
                    const int q = ip->ca[i];
                    Wj[rC + q + off[r0 + q]] = -ip->sq[i];
                    for (c = 0; c < nzc; ++c) {
                        Wj[rC + q + off[r0 + ns + c]] = ip->sq[i] * ip->sd[i] * gpcgen_ipm_zcoef(sf, ip->cl[i], c, nx);
                    }
                }
            }
            gpcgen_la_gemm(ny, nx, ny, r->Qy, ny, r->Cs, ny, Wj + rD + off[r0 + ns], rs, 0);
        }
        if (j == 0) { /* the penalty rows rho s and the barrier rows of s >= 0, one row per slack */
            const int s0 = ip->first[1] - ns; /* stage 0's rows end with the slacks' */
            for (c = 0; c < ns; ++c) {
                const gpcgen_real sq = ip->sq[s0 + c];
                ip->as[c] = GG_SQRT(sf->rho[c] * sf->rho[c] + sq * sq);
                Wj[rC + c + off[r0 + c]] = ip->as[c];
            }
        }
        gpcgen_la_qr(r0 + ns + n, Wj, off, dec ? ip->row_endS : ip->row_endN, ip->tau + (size_t)j * cs,
                     ip->sign + (size_t)j * cs);
        for (c = 0; c < ns + n; ++c) {
            for (i = 0; i < ps; ++i) {
                ip->P[i + (size_t)c * ps] = i <= c && i < ns + n ? Wj[r0 + i + off[r0 + c]] : GG_R(0.0);
            }
        }
        pr = ns + n;
        tri = 1;
    }
}

/* Soft bounds: the Newton step for the targets tg on the arrays of factor_soft: backward over all
 * stages, the slack step from stage 0's triangle (dxs_0 = 0), then forward. 1 on a zero pivot. */
int gpcgen_ipm_newton_soft(gpcgen_ipm *ip, const gpcgen_ric *r)
{
    const int nu = ip->nu, ny = ip->ny, n = ip->n, N = ip->N, Nu = ip->Nu, N0 = ip->N0;
    const int ns = ip->ns, rs = ip->rs, cs = ip->cs, ps = ip->ps, rt = ip->rt, ct = ip->ct;
    const int cT = ip->coupled ? ct : nu;
    const gpcgen_ipm_soft *sf = ip->soft;
    const size_t size = (size_t)rs * (size_t)cs, sizeT = (size_t)rt * (size_t)ct;
    int pr, j, i, c;

    gpcgen_ipm_merged_targets(ip);
    memset(ip->p, 0, (size_t)ps * sizeof(gpcgen_real));
    for (i = ip->first[N]; i < ip->first[N + 1]; ++i) {
        ip->p[ip->ca[i]] = ip->sq[i] * ip->tg[i];
    }
    memcpy(ip->p + ns, ip->ry + (size_t)N * ny, (size_t)ny * sizeof(gpcgen_real));
    pr = ns + ny;
    for (j = N - 1; j >= 0; --j) {
        const int dec = j < Nu, r0 = dec ? nu : 0;
        const int rC = r0 + ps, rD = rC + ns, rE = rD + ny;
        memset(ip->b, 0, (size_t)rs * sizeof(gpcgen_real));
        if (dec) {
            memset(ip->bT, 0, (size_t)rt * sizeof(gpcgen_real));
            memcpy(ip->bT, ip->ru + (size_t)j * nu, (size_t)nu * sizeof(gpcgen_real));
            memcpy(ip->bT + nu, ip->mt + (size_t)j * ip->nb, (size_t)ip->nb * sizeof(gpcgen_real));
            gpcgen_la_apply_qt(cT, ip->WT + (size_t)j * sizeT, ip->offT, ip->row_endT, ip->tauT + (size_t)j * ct,
                               ip->signT + (size_t)j * ct, ip->bT);
            memcpy(ip->b, ip->bT, (size_t)nu * sizeof(gpcgen_real));
            if (ip->coupled) {
                memcpy(ip->b + rE, ip->bT + nu, (size_t)nu * sizeof(gpcgen_real));
            }
        }
        memcpy(ip->b + r0, ip->p, (size_t)pr * sizeof(gpcgen_real));
        if (j > N0) {
            for (i = ip->first[j]; i < ip->first[j + 1]; ++i) {
                if (ip->ck[i] == 1) {
                    ip->b[rC + ip->ca[i]] = ip->sq[i] * ip->tg[i];
                }
            }
            memcpy(ip->b + rD, ip->ry + (size_t)j * ny, (size_t)ny * sizeof(gpcgen_real));
        }
        if (j == 0) { /* (rho (c_s - rho s) - w / 2 tau) / a: the penalty and barrier rows merged */
            const int s0 = ip->first[1] - ns;
            for (c = 0; c < ns; ++c) {
                const gpcgen_real res = sf->cslack[c] - sf->rho[c] * ip->s[c];
                ip->b[rC + c] = (sf->rho[c] * res - GG_R(0.5) * ip->w[s0 + c] * ip->tg[s0 + c]) / ip->as[c];
            }
        }
        gpcgen_la_apply_qt(r0 + ns + n, ip->W + (size_t)j * size, dec ? ip->offS : ip->offN,
                           dec ? ip->row_endS : ip->row_endN, ip->tau + (size_t)j * cs, ip->sign + (size_t)j * cs,
                           ip->b);
        if (dec) {
            memcpy(ip->cv + (size_t)j * nu, ip->b, (size_t)nu * sizeof(gpcgen_real));
        }
        memcpy(ip->p, ip->b + r0, (size_t)(ns + n) * sizeof(gpcgen_real));
        pr = ns + n;
    }
    /* the slack step: P_0 [ds; 0] = p_0 in its first ns rows, a triangle */
    {
        const gpcgen_real *W0 = ip->W;
        for (i = ns - 1; i >= 0; --i) {
            gpcgen_real t = ip->p[i];
            const gpcgen_real d = W0[nu + i + ip->offS[nu + i]];
            for (c = i + 1; c < ns; ++c) {
                t -= W0[nu + i + ip->offS[nu + c]] * ip->ds[c];
            }
            if (d == GG_R(0.0)) {
                return 1;
            }
            ip->ds[i] = t / d;
        }
    }
    /* forward from dxs_0 = 0 */
    memset(ip->dxs, 0, (size_t)n * sizeof(gpcgen_real));
    for (j = 0; j < Nu; ++j) {
        const gpcgen_real *Wj = ip->W + (size_t)j * size;
        const gpcgen_real *x = ip->dxs + (size_t)j * n;
        gpcgen_real *dv = ip->dv + (size_t)j * nu;
        for (i = nu - 1; i >= 0; --i) {
            gpcgen_real t = ip->cv[(size_t)j * nu + i];
            for (c = 0; c < ns; ++c) {
                t -= Wj[i + ip->offS[nu + c]] * ip->ds[c];
            }
            for (c = 0; c < n; ++c) {
                t -= Wj[i + ip->offS[nu + ns + c]] * x[c];
            }
            for (c = i + 1; c < nu; ++c) {
                t -= Wj[i + ip->offS[c]] * dv[c];
            }
            if (Wj[i + ip->offS[i]] == GG_R(0.0)) {
                return 1;
            }
            dv[i] = t / Wj[i + ip->offS[i]];
        }
        gpcgen_ric_advance(r, 1, x, dv, ip->dxs + (size_t)(j + 1) * n);
    }
    for (j = Nu; j < N; ++j) {
        gpcgen_ric_advance(r, 0, ip->dxs + (size_t)j * n, NULL, ip->dxs + (size_t)(j + 1) * n);
    }
    return 0;
}

/* Soft bounds: the z rows' forces G^T lambda on v by an adjoint pass (added to gv) and on the
 * slacks with the penalty's gradient 2 rho (rho s - c_s) (into gs); returns the scale of the
 * dual residual they add: the largest |G_j|^T lambda_j entry of their columns and the largest
 * |grad| of the penalty. */
gpcgen_real gpcgen_ipm_soft_forces(gpcgen_ipm *ip, const gpcgen_ric *r)
{
    const int nx = ip->nx, nu = ip->nu, n = ip->n, N = ip->N, Nu = ip->Nu, ns = ip->ns;
    const gpcgen_ipm_soft *sf = ip->soft;
    const int nzc = sf->Dz != NULL ? n : nx; /* the stage state's columns of z */
    gpcgen_real big = GG_R(0.0), *t;
    int j, i, a, b;
    for (a = 0; a < ns; ++a) {
        const gpcgen_real g = GG_R(2.0) * sf->rho[a] * (sf->rho[a] * ip->s[a] - sf->cslack[a]);
        big = gg_max(big, GG_FABS(g));
        ip->gs[a] = g;
    }
    memset(ip->mu, 0, (size_t)n * sizeof(gpcgen_real));
    for (j = N; j >= 0; --j) {
        if (j < N) {
            const gpcgen_real *A = j < Nu ? r->Ad : r->At;
            for (a = 0; a < n; ++a) {
                gpcgen_real s = GG_R(0.0);
                for (b = 0; b < n; ++b) {
                    s += A[b + (size_t)a * n] * ip->mu[b];
                }
                ip->mun[a] = s;
            }
            if (j < Nu) {
                for (a = 0; a < nu; ++a) {
                    gpcgen_real s = GG_R(0.0);
                    for (b = 0; b < n; ++b) {
                        s += r->Bs[b + (size_t)a * n] * ip->mu[b];
                    }
                    ip->gv[(size_t)j * nu + a] += s;
                }
            }
        } else {
            memset(ip->mun, 0, (size_t)n * sizeof(gpcgen_real));
        }
        memset(ip->tmp, 0, (size_t)nzc * sizeof(gpcgen_real)); /* |G_j|^T lambda_j over x (u) */
        for (i = ip->first[j]; i < ip->first[j + 1]; ++i) {
            if (ip->ck[i] == 0) {
                continue;
            }
            ip->gs[ip->ca[i]] -= ip->lam[i];
            big = gg_max(big, GG_FABS(ip->lam[i])); /* its slack column: one row per stage */
            if (ip->ck[i] == 1) {
                const gpcgen_real f = ip->sd[i] * ip->lam[i];
                for (a = 0; a < nzc; ++a) {
                    const gpcgen_real cz = gpcgen_ipm_zcoef(sf, ip->cl[i], a, nx);
                    ip->mun[a] += f * cz;
                    ip->tmp[a] += GG_FABS(cz) * GG_FABS(ip->lam[i]);
                }
            }
        }
        for (a = 0; a < nzc; ++a) {
            big = gg_max(big, ip->tmp[a]);
        }
        t = ip->mu;
        ip->mu = ip->mun;
        ip->mun = t;
    }
    return big;
}
