/*
 * zoh.c - zero-order-hold discretisation by one matrix exponential (docs/conventions.md section 6).
 *
 * X' = Ac X + Bc u held over Ts gives A = expm(Ac Ts), Bd = int_0^Ts expm(Ac t) dt Bc, the
 * blocks of E = expm(Z), Z = [[Ac, Bc], [0, 0]] Ts. The exponential is the scaling and squaring
 * method of Higham ("The scaling and squaring method for the matrix exponential revisited",
 * SIAM J. Matrix Anal. Appl. 26, 2005, Algorithm 2.3): the diagonal Pade approximant
 * r_m = (V - U)^-1 (V + U) of degree m = 3, 5, 7 or 9 when ||Z||_1 <= theta_m, else degree 13
 * on Z / 2^s with ||Z / 2^s||_1 <= theta_13, squared s times. Each degree's approximant has a
 * backward error below the unit roundoff in its range, so the result agrees with
 * scipy.linalg.expm and modelgen.discretize.expm (always degree 13) to rounding.
 *
 * Structure: every matrix of the computation (powers of Z, U, V, E) has the form
 * [[X1, X2], [0, c I]] with the bottom block rows zero or a multiple of the identity, so only
 * the top nx rows are stored ("top", nx x n, n = nx + nb) with the scalar c, and every product
 * is an nx x nx times nx x n one. Leading zero columns of Ac (the position columns of a robot's
 * exact linearisation, paper 001 eq 18) stay zero in every power of Z and in U, and are left out
 * of the products; this skips only exact zeros, so the result does not change.
 */
#include <limits.h>
#include <math.h>
#include <string.h>

#include "gpcgen_internal.h"

/* Pade coefficients b_0..b_m (Higham 2005, and scipy.linalg.expm); in single precision the
 * nearest floats (the largest ones are not exact: a relative change of at most FLT_EPSILON / 2,
 * far below the approximant's own error at the degree it is used for). */
static const gpcgen_real PADE3[4] = {GG_R(120.0), GG_R(60.0), GG_R(12.0), GG_R(1.0)};
static const gpcgen_real PADE5[6] = {GG_R(30240.0), GG_R(15120.0), GG_R(3360.0), GG_R(420.0),
                                     GG_R(30.0), GG_R(1.0)};
static const gpcgen_real PADE7[8] = {GG_R(17297280.0), GG_R(8648640.0), GG_R(1995840.0),
                                     GG_R(277200.0), GG_R(25200.0), GG_R(1512.0), GG_R(56.0),
                                     GG_R(1.0)};
static const gpcgen_real PADE9[10] = {GG_R(17643225600.0), GG_R(8821612800.0),
                                      GG_R(2075673600.0), GG_R(302702400.0), GG_R(30270240.0),
                                      GG_R(2162160.0), GG_R(110880.0), GG_R(3960.0), GG_R(90.0),
                                      GG_R(1.0)};
static const gpcgen_real PADE13[14] = {GG_R(64764752532480000.0), GG_R(32382376266240000.0),
                                       GG_R(7771770303897600.0), GG_R(1187353796428800.0),
                                       GG_R(129060195264000.0), GG_R(10559470521600.0),
                                       GG_R(670442572800.0), GG_R(33522128640.0),
                                       GG_R(1323241920.0), GG_R(40840800.0), GG_R(960960.0),
                                       GG_R(16380.0), GG_R(182.0), GG_R(1.0)};
/* theta_m of Higham 2005, Table 2.3, for double precision: the largest ||Z||_1 at which the
 * degree-m approximant is exact to the unit roundoff of double. Single precision keeps them (its
 * own thetas are larger): the approximant is then exact far beyond float's rounding, at the cost
 * of a squaring or a degree more than float needs. */
static const gpcgen_real THETA3 = GG_R(1.495585217958292e-2);
static const gpcgen_real THETA5 = GG_R(2.539398330063230e-1);
static const gpcgen_real THETA7 = GG_R(9.504178996162932e-1);
static const gpcgen_real THETA9 = GG_R(2.097847961257068e0);
static const gpcgen_real THETA13 = GG_R(5.371920351148152e0);
#define ZOH_MAX_SQUARINGS 64

/* number of nx x n "top" matrices in the work area, plus the nx x nx LU factor */
#define ZOH_TOPS 9

size_t gpcgen_zoh_worksize(int nx, int nb)
{
    size_t n = (size_t)nx + (size_t)nb;
    return (ZOH_TOPS * (size_t)nx * n + (size_t)nx * (size_t)nx) * sizeof(gpcgen_real)
           + (size_t)nx * sizeof(int) + sizeof(gpcgen_real);
}

/* P = X Y for X with c = 0: top(P) = X1 top(Y), where the first p columns of X1 are zero and X1
 * maps the first p columns of top(Y) to zero (they are zero, or multiples of e_j): then the first
 * p columns of P are zero and P[:, p:] = X1[:, p:] top(Y)[p:, p:]. */
static void mulp(int nx, int n, int p, const gpcgen_real *X, const gpcgen_real *Y, gpcgen_real *P)
{
    size_t i;
    for (i = 0; i < (size_t)nx * (size_t)p; ++i) {
        P[i] = 0.0;
    }
    gpcgen_la_gemm(nx, n - p, nx - p, X + (size_t)p * nx, nx, Y + p + (size_t)p * nx, nx,
                   P + (size_t)p * nx, nx, 0);
}

/* D += a * I (top rows: a on the diagonal of the left block) */
static void add_eye(int nx, gpcgen_real a, gpcgen_real *D)
{
    int i;
    for (i = 0; i < nx; ++i) {
        D[i + (size_t)i * nx] += a;
    }
}

/* D = sum of coefficient * matrix over up to four terms (NULL matrix: skipped) */
static void lincomb(size_t len, gpcgen_real *D, gpcgen_real a1, const gpcgen_real *X1,
                    gpcgen_real a2, const gpcgen_real *X2, gpcgen_real a3, const gpcgen_real *X3,
                    gpcgen_real a4, const gpcgen_real *X4)
{
    size_t i;
    for (i = 0; i < len; ++i) {
        gpcgen_real s = a1 * X1[i];
        if (X2 != NULL) {
            s += a2 * X2[i];
        }
        if (X3 != NULL) {
            s += a3 * X3[i];
        }
        if (X4 != NULL) {
            s += a4 * X4[i];
        }
        D[i] = s;
    }
}

/* The Pade polynomials of the degree for Z (nx x n, p leading zero columns): U_in without its
 * identity part (c = b1) into T, V (c = b0) into V, the powers of Z in Z2 .. Z8, U and Q scratch;
 * returns the coefficients b. */
static const gpcgen_real *pade(int nx, int n, int p, int degree, size_t len, const gpcgen_real *Z,
                               gpcgen_real *Z2, gpcgen_real *Z4, gpcgen_real *Z6, gpcgen_real *Z8,
                               gpcgen_real *U, gpcgen_real *T, gpcgen_real *V, gpcgen_real *Q)
{
    const gpcgen_real *b;
    /* powers with c = 0 */
    mulp(nx, n, p, Z, Z, Z2);
    if (degree == 3) {
        b = PADE3;
        lincomb(len, T, b[3], Z2, 0.0, NULL, 0.0, NULL, 0.0, NULL);
        lincomb(len, V, b[2], Z2, 0.0, NULL, 0.0, NULL, 0.0, NULL);
    } else if (degree == 5) {
        b = PADE5;
        mulp(nx, n, p, Z2, Z2, Z4);
        lincomb(len, T, b[5], Z4, b[3], Z2, 0.0, NULL, 0.0, NULL);
        lincomb(len, V, b[4], Z4, b[2], Z2, 0.0, NULL, 0.0, NULL);
    } else if (degree == 7) {
        b = PADE7;
        mulp(nx, n, p, Z2, Z2, Z4);
        mulp(nx, n, p, Z4, Z2, Z6);
        lincomb(len, T, b[7], Z6, b[5], Z4, b[3], Z2, 0.0, NULL);
        lincomb(len, V, b[6], Z6, b[4], Z4, b[2], Z2, 0.0, NULL);
    } else if (degree == 9) {
        b = PADE9;
        mulp(nx, n, p, Z2, Z2, Z4);
        mulp(nx, n, p, Z4, Z2, Z6);
        mulp(nx, n, p, Z4, Z4, Z8);
        lincomb(len, T, b[9], Z8, b[7], Z6, b[5], Z4, b[3], Z2);
        lincomb(len, V, b[8], Z8, b[6], Z6, b[4], Z4, b[2], Z2);
    } else {
        b = PADE13;
        mulp(nx, n, p, Z2, Z2, Z4);
        mulp(nx, n, p, Z4, Z2, Z6);
        /* U_in = Z6 (b13 Z6 + b11 Z4 + b9 Z2) + b7 Z6 + b5 Z4 + b3 Z2 + b1 I */
        lincomb(len, Q, b[13], Z6, b[11], Z4, b[9], Z2, 0.0, NULL);
        mulp(nx, n, p, Z6, Q, U);
        lincomb(len, T, 1.0, U, b[7], Z6, b[5], Z4, b[3], Z2);
        /* V = Z6 (b12 Z6 + b10 Z4 + b8 Z2) + b6 Z6 + b4 Z4 + b2 Z2 + b0 I */
        lincomb(len, Q, b[12], Z6, b[10], Z4, b[8], Z2, 0.0, NULL);
        mulp(nx, n, p, Z6, Q, U);
        lincomb(len, V, 1.0, U, b[6], Z6, b[4], Z4, b[2], Z2);
    }
    return b;
}

gpcgen_status gpcgen_zoh(int nx, int nb, const gpcgen_real *Ac, const gpcgen_real *Bc,
                         gpcgen_real Ts, gpcgen_real *A, gpcgen_real *Bd, void *work)
{
    int n;
    size_t len, q;
    gpcgen_real *Z, *Z2, *Z4, *Z6, *Z8, *U, *V, *T, *Q, *D1;
    int *piv;
    const gpcgen_real *b;
    gpcgen_real norm = 0.0;
    int i, j, p, s = 0, degree;

    if (nx < 1 || nb < 0 || Ac == NULL || A == NULL || work == NULL
        || (nb > 0 && (Bc == NULL || Bd == NULL))) {
        return GPCGEN_ERR_NULL_ARGUMENT;
    }
    /* every count below (nx + nb, nx (nx + nb) and its parts) is passed on as an int */
    if (nb > INT_MAX - nx || (size_t)nx * ((size_t)nx + (size_t)nb) > (size_t)INT_MAX) {
        return GPCGEN_ERR_DIMENSIONS;
    }
    n = nx + nb;
    len = (size_t)nx * (size_t)n;
    if (!(isfinite(Ts) && Ts > GG_R(0.0)) || !gpcgen_la_finite(nx * nx, Ac)
        || !gpcgen_la_finite(nx * nb, Bc)) {
        return GPCGEN_ERR_MODEL_NONFINITE;
    }
    Z = (gpcgen_real *)work;
    Z2 = Z + len;
    Z4 = Z2 + len;
    Z6 = Z4 + len;
    Z8 = Z6 + len;
    U = Z8 + len;
    V = U + len;
    T = V + len;
    Q = T + len;
    D1 = Q + len;
    piv = (int *)(D1 + (size_t)nx * nx);

    /* Z = [Ac, Bc] Ts (top rows) and its 1-norm (the bottom rows are zero) */
    for (j = 0; j < n; ++j) {
        gpcgen_real colsum = 0.0;
        for (i = 0; i < nx; ++i) {
            gpcgen_real v = (j < nx ? Ac[i + (size_t)j * nx] : Bc[i + (size_t)(j - nx) * nx]) * Ts;
            Z[i + (size_t)j * nx] = v;
            colsum += GG_FABS(v);
        }
        if (colsum > norm) {
            norm = colsum;
        }
    }
    if (!isfinite(norm)) {
        return GPCGEN_ERR_MODEL_NONFINITE;
    }
    /* leading zero columns of Z: p */
    for (p = 0; p < nx; ++p) {
        for (i = 0; i < nx && Z[i + (size_t)p * nx] == GG_R(0.0); ++i) {
        }
        if (i < nx) {
            break;
        }
    }
    if (norm <= THETA3) {
        degree = 3;
    } else if (norm <= THETA5) {
        degree = 5;
    } else if (norm <= THETA7) {
        degree = 7;
    } else if (norm <= THETA9) {
        degree = 9;
    } else {
        degree = 13;
        s = (int)GG_CEIL(GG_LOG2(norm / THETA13));
        if (s < 0) {
            s = 0;
        }
        if (s > ZOH_MAX_SQUARINGS) {
            return GPCGEN_ERR_MODEL_NONFINITE;
        }
        if (s > 0) {
            for (q = 0; q < len; ++q) {
                Z[q] = GG_LDEXP(Z[q], -s);
            }
        }
    }

    b = pade(nx, n, p, degree, len, Z, Z2, Z4, Z6, Z8, U, T, V, Q);
    add_eye(nx, b[1], T);
    add_eye(nx, b[0], V);
    /* U = Z U_in: top = Z1 top(U_in) + b1 [0, Z_B] (Z_B: the input columns) (U_in has c = b1);
     * the first p columns of U_in are b1 e_j, which Z1 maps to its zero columns */
    mulp(nx, n, p, Z, T, U);
    for (q = (size_t)nx * nx; q < len; ++q) {
        U[q] += b[1] * Z[q];
    }
    /* D = V - U, N = V + U, both with c = b0: E1 = D1^-1 N1, E2 = D1^-1 (N2 - D2) */
    for (q = 0; q < (size_t)nx * nx; ++q) {
        D1[q] = V[q] - U[q];
        Q[q] = V[q] + U[q];
    }
    for (q = (size_t)nx * nx; q < len; ++q) {
        Q[q] = GG_R(2.0) * U[q]; /* N2 - D2, exactly */
    }
    if (gpcgen_la_lu(nx, D1, nx, piv)) {
        return GPCGEN_ERR_MODEL_NONFINITE;
    }
    gpcgen_la_lu_solve(nx, n, D1, nx, piv, Q, nx);
    /* s squarings: top(E E) = [E1 E1, E1 E2 + E2] */
    for (j = 0; j < s; ++j) {
        gpcgen_la_gemm(nx, n, nx, Q, nx, Q, nx, T, nx, 0);
        for (q = (size_t)nx * nx; q < len; ++q) {
            T[q] += Q[q];
        }
        memcpy(Q, T, len * sizeof(gpcgen_real));
    }
    if (!gpcgen_la_finite((int)len, Q)) {
        return GPCGEN_ERR_MODEL_NONFINITE;
    }
    memcpy(A, Q, (size_t)nx * nx * sizeof(gpcgen_real));
    if (nb > 0) {
        memcpy(Bd, Q + (size_t)nx * nx, (size_t)nx * nb * sizeof(gpcgen_real));
    }
    return GPCGEN_OK;
}
