/*
 * loop_model.c - the model functions of the loop: their checks at create (dense inputs and
 * outputs of the sizes of the dims), their evaluation with finite outputs, and the discrete
 * model A, B, e at an estimate (the model functions, then the zero-order hold).
 */
#include <math.h>
#include <stdint.h>
#include <string.h>

#include "gpcgen_internal.h"

double gpcgen_loop_now(const gpcgen_controller *ctl)
{
    return ctl->clock != NULL ? ctl->clock(ctl->clock_data) : 0.0;
}

/* ---- model functions --------------------------------------------------------------------- */

int gpcgen_loop_given(const gpcgen_function *f)
{
    return f->eval != NULL;
}

/* dense rows x cols? CasADi's compressed sparsity is {nrow, ncol, 1} for a dense pattern (a
 * column offset array starts with 0, so the 1 is unambiguous), else {nrow, ncol, colind[ncol + 1],
 * row[nnz]} */
static int is_dense(const gpcgen_int *sp, int rows, int cols)
{
    if (sp == NULL || sp[0] != rows || sp[1] != cols) {
        return 0;
    }
    if (sp[2] == 1) {
        return 1;
    }
    return sp[2] == 0 && sp[2 + cols] == (gpcgen_int)rows * cols;
}

/* check a function's inputs and outputs (dense, with these sizes) and its work sizes */
static gpcgen_status check_function(const gpcgen_function *f, const gpcgen_dims *d, int n_in,
                                    const int *in_rows, int n_out, const int *out_rows,
                                    const int *out_cols)
{
    gpcgen_int sz_arg = 0, sz_res = 0, sz_iw = 0, sz_w = 0;
    int k;
    if (f->work == NULL || f->sparsity_in == NULL || f->sparsity_out == NULL) {
        return GPCGEN_ERR_NULL_ARGUMENT;
    }
    for (k = 0; k < n_in; ++k) {
        if (!is_dense(f->sparsity_in(k), in_rows[k], 1)) {
            return GPCGEN_ERR_DIMENSIONS;
        }
    }
    if (f->sparsity_in(n_in) != NULL) {
        return GPCGEN_ERR_DIMENSIONS;
    }
    for (k = 0; k < n_out; ++k) {
        if (!is_dense(f->sparsity_out(k), out_rows[k], out_cols[k])) {
            return GPCGEN_ERR_DIMENSIONS;
        }
    }
    if (f->sparsity_out(n_out) != NULL) {
        return GPCGEN_ERR_DIMENSIONS;
    }
    if (f->work(&sz_arg, &sz_res, &sz_iw, &sz_w) != 0) {
        return GPCGEN_ERR_MODEL_FAILED;
    }
    if (sz_arg > d->sz_arg || sz_res > d->sz_res || sz_iw > d->sz_iw || sz_w > d->sz_w
        || sz_arg < n_in || sz_res < n_out) {
        return GPCGEN_ERR_DIMENSIONS;
    }
    return GPCGEN_OK;
}

static void work_max(const gpcgen_function *f, gpcgen_dims *d)
{
    gpcgen_int a = 0, r = 0, i = 0, w = 0;
    if (!gpcgen_loop_given(f) || f->work == NULL || f->work(&a, &r, &i, &w) != 0) {
        return;
    }
    if (a > d->sz_arg) d->sz_arg = (long)a;
    if (r > d->sz_res) d->sz_res = (long)r;
    if (i > d->sz_iw) d->sz_iw = (long)i;
    if (w > d->sz_w) d->sz_w = (long)w;
}

gpcgen_status gpcgen_dims_from_model(const gpcgen_model *model, gpcgen_dims *dims)
{
    if (model == NULL || dims == NULL) {
        return GPCGEN_ERR_NULL_ARGUMENT;
    }
    dims->nx = model->nx;
    dims->nu = model->nu;
    dims->ny = model->ny;
    dims->nf = model->nf;
    dims->np = model->np;
    dims->sz_arg = dims->sz_res = dims->sz_iw = dims->sz_w = 0;
    work_max(&model->linearization, dims);
    work_max(&model->input_map, dims);
    work_max(&model->force_offset, dims);
    work_max(&model->output_offset, dims);
    return GPCGEN_OK;
}

gpcgen_status gpcgen_loop_check_model(const gpcgen_model *mo, const gpcgen_dims *d)
{
    int in_rows[1], out_rows[3], out_cols[3];
    gpcgen_status st;
    if (mo->nx != d->nx || mo->nu != d->nu || mo->ny != d->ny || mo->nf != d->nf
        || mo->np != d->np) {
        return GPCGEN_ERR_DIMENSIONS;
    }
    if ((mo->time != GPCGEN_CONTINUOUS && mo->time != GPCGEN_DISCRETE)
        || (mo->affine != 0 && mo->affine != 1)) {
        return GPCGEN_ERR_SETTINGS;
    }
    if (!gpcgen_loop_given(&mo->linearization) || mo->C == NULL) {
        return GPCGEN_ERR_NULL_ARGUMENT;
    }
    in_rows[0] = d->nx;
    out_rows[0] = d->nx;
    out_cols[0] = d->nx;
    out_rows[1] = d->nx;
    out_cols[1] = d->nf;
    out_rows[2] = d->nx;
    out_cols[2] = 1;
    st = check_function(&mo->linearization, d, 1, in_rows, 2 + mo->affine, out_rows, out_cols);
    if (st != GPCGEN_OK) {
        return st;
    }
    if (gpcgen_loop_given(&mo->input_map)) {
        in_rows[0] = d->np;
        out_rows[0] = d->nf;
        out_cols[0] = d->nu;
        if (d->np < 1) {
            return GPCGEN_ERR_DIMENSIONS;
        }
        st = check_function(&mo->input_map, d, 1, in_rows, 1, out_rows, out_cols);
        if (st != GPCGEN_OK) {
            return st;
        }
    } else if (d->nf != d->nu) {
        return GPCGEN_ERR_DIMENSIONS; /* without a map, Bc has one column per input */
    }
    if (gpcgen_loop_given(&mo->force_offset)) {
        in_rows[0] = d->np;
        out_rows[0] = d->nf;
        out_cols[0] = 1;
        if (d->np < 1) {
            return GPCGEN_ERR_DIMENSIONS;
        }
        st = check_function(&mo->force_offset, d, 1, in_rows, 1, out_rows, out_cols);
        if (st != GPCGEN_OK) {
            return st;
        }
    }
    if (gpcgen_loop_given(&mo->output_offset)) {
        in_rows[0] = d->nx;
        out_rows[0] = d->nu;
        out_cols[0] = 1;
        st = check_function(&mo->output_offset, d, 1, in_rows, 1, out_rows, out_cols);
        if (st != GPCGEN_OK) {
            return st;
        }
    }
    return GPCGEN_OK;
}

/* evaluate f(x) -> outputs, and check that the outputs are finite */
gpcgen_status gpcgen_loop_eval(gpcgen_controller *ctl, const gpcgen_function *f, const gpcgen_real *x,
                          int n_out, gpcgen_real *const *out, const int *out_len)
{
    int k;
    ctl->arg[0] = x;
    for (k = 0; k < n_out; ++k) {
        ctl->res[k] = out[k];
    }
    if (f->eval(ctl->arg, ctl->res, ctl->iw, ctl->w, 0) != 0) {
        return GPCGEN_ERR_MODEL_FAILED;
    }
    for (k = 0; k < n_out; ++k) {
        if (!gpcgen_la_finite(out_len[k], out[k])) {
            return GPCGEN_ERR_MODEL_NONFINITE;
        }
    }
    return GPCGEN_OK;
}

/* Model at X (its first nx entries): discrete A, B, e into the state nw. */
gpcgen_status gpcgen_loop_model_step(gpcgen_controller *ctl, const gpcgen_real *X, gpcgen_loop_state *nw,
                                gpcgen_stats *stats)
{
    const gpcgen_model *mo = &ctl->model;
    const int nx = ctl->dims.nx, nu = ctl->dims.nu, nf = ctl->dims.nf;
    gpcgen_real *outs[3];
    int lens[3];
    gpcgen_status st;
    int i;
    double t0 = gpcgen_loop_now(ctl), t1;

    /* linearization: Ac, Bc [, c]; c_total = c + Bc F0 is kept as column nf of Bc */
    outs[0] = ctl->Ac;
    outs[1] = ctl->Bc;
    outs[2] = ctl->c;
    lens[0] = nx * nx;
    lens[1] = nx * nf;
    lens[2] = nx;
    st = gpcgen_loop_eval(ctl, &mo->linearization, X, 2 + mo->affine, outs, lens);
    if (st != GPCGEN_OK) {
        return st;
    }
    {
        gpcgen_real *ct = ctl->Bc + (size_t)nx * nf;
        for (i = 0; i < nx; ++i) {
            ct[i] = mo->affine ? ctl->c[i] : GG_R(0.0);
        }
        if (gpcgen_loop_given(&mo->force_offset)) {
            outs[0] = ctl->F0;
            lens[0] = nf;
            st = gpcgen_loop_eval(ctl, &mo->force_offset, X, 1, outs, lens);
            if (st != GPCGEN_OK) {
                return st;
            }
            gpcgen_la_gemm(nx, 1, nf, ctl->Bc, nx, ctl->F0, nf, ct, nx, 1);
        }
    }
    if (gpcgen_loop_given(&mo->input_map)) {
        outs[0] = ctl->T;
        lens[0] = nf * nu;
        st = gpcgen_loop_eval(ctl, &mo->input_map, X, 1, outs, lens);
        if (st != GPCGEN_OK) {
            return st;
        }
    }
    t1 = gpcgen_loop_now(ctl);
    stats->time_model += t1 - t0;

    /* zero-order hold of [Ac, Bc, c_total], or the discrete model as it is */
    if (mo->time == GPCGEN_CONTINUOUS) {
        st = gpcgen_zoh(nx, ctl->nb, ctl->Ac, ctl->Bc, ctl->Ts, nw->A, ctl->Bd, ctl->zoh_work);
        if (st != GPCGEN_OK) {
            return st;
        }
    } else {
        memcpy(nw->A, ctl->Ac, (size_t)nx * nx * sizeof(gpcgen_real));
        memcpy(ctl->Bd, ctl->Bc, (size_t)nx * ctl->nb * sizeof(gpcgen_real));
    }
    /* B = Bd T (or Bd), e = the last column */
    if (gpcgen_loop_given(&mo->input_map)) {
        gpcgen_la_gemm(nx, nu, nf, ctl->Bd, nx, ctl->T, nf, nw->B, nx, 0);
    } else {
        memcpy(nw->B, ctl->Bd, (size_t)nx * nu * sizeof(gpcgen_real));
    }
    memcpy(nw->e, ctl->Bd + (size_t)nx * nf, (size_t)nx * sizeof(gpcgen_real));
    stats->time_discretize += gpcgen_loop_now(ctl) - t1;
    if (!gpcgen_la_finite(nx * nx, nw->A) || !gpcgen_la_finite(nx * nu, nw->B)
        || !gpcgen_la_finite(nx, nw->e)) {
        return GPCGEN_ERR_MODEL_NONFINITE;
    }
    return GPCGEN_OK;
}

gpcgen_status gpcgen_loop_output_map(gpcgen_controller *ctl, const gpcgen_real *X, gpcgen_real *map,
                                     gpcgen_real *probe)
{
    const int nx = ctl->dims.nx, nu = ctl->dims.nu, np = ctl->dims.np;
    gpcgen_status st = GPCGEN_OK;
    int c;
    memset(map, 0, (size_t)nu * nx * sizeof(gpcgen_real));
    memcpy(probe, X, (size_t)np * sizeof(gpcgen_real));
    memset(probe + np, 0, (size_t)(nx - np) * sizeof(gpcgen_real));
    for (c = np; c < nx && st == GPCGEN_OK; ++c) {
        gpcgen_real *outs[1];
        int lens[1];
        outs[0] = map + (size_t)c * nu;
        lens[0] = nu;
        probe[c] = GG_R(1.0);
        st = gpcgen_loop_eval(ctl, &ctl->model.output_offset, probe, 1, outs, lens);
        probe[c] = GG_R(0.0);
    }
    return st;
}
