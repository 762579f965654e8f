/*
 * example_data.c - the example run's data and plant (written by gpcgen export; do not edit).
 * Each wrapper hands a generated function work arrays of the sizes it states (its _SZ_* macros).
 */
#include "example_data.h"
#include "@PLANT@.h"
@INCLUDES@
@DATA@
int example_plant_step(const double *X, const double *u, double Ts, double *X_next)
{
    static const casadi_real *arg[@PLANT@_SZ_ARG + 1];
    static casadi_real *res[@PLANT@_SZ_RES + 1];
    static casadi_int iw[@PLANT@_SZ_IW + 1];
    static casadi_real w[@PLANT@_SZ_W + 1];
    arg[0] = X;
    arg[1] = u;
    arg[2] = &Ts;
    res[0] = X_next;
    return @PLANT@(arg, res, iw, w, 0);
}
@FUNCTIONS@