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
 * scipy.linalg.expm and modelgen.discretize.expm (always degree 13) to rounding. When ||Ac Ts||_1
 * is at most the theta of the Taylor degree 10 (the common case at 1 kHz), the truncated Taylor
 * series takes their place (taylor_psi: no solve, products of nx x nx arrays only).
 *
 * Structure: every matrix of the computation (powers of Z, U, V, E) has the form
 * [[X1, X2], [0, c I]] with the bottom block rows zero or a multiple of the identity, so only
 * the top nx rows are stored ("top", nx x n, n = nx + nb) with the scalar c, and every product
 * is an nx x nx times nx x n one. Leading zero columns of Ac (the position columns of a robot's
 * exact linearisation, paper 001 eq 18) stay zero in every power of Z and in U, and are left out
 * of the products; this skips only exact zeros, so the result does not change.
 *
 * Drive states (zoh_drives): when the last m states are first-order lags, rows of Ac that are
 * zero but for a diagonal -p_k <= -DRIVE_POLE_MIN / Ts (a robot's armature currents, paper 001
 * eq 24: the pole R_a / L is what makes ||Z||_1 large), the exponential splits exactly. With the
 * mechanical block M (the first nm = nx - m states), its columns C on the drive states, the rows
 * Bm and Gd of Bc on the mechanical and the drive states, and d_k = -p_k:
 *   - expm(M Ts) and int_0^Ts expm(M r) dr [C, Bm]: one exponential of the mechanical block
 *     alone, whose norm is small (a low Pade degree, no squaring);
 *   - the drive rows: exp(d_k Ts) on the diagonal of A, Bd = (1 - exp(d_k Ts)) / p_k Gd;
 *   - A's coupling column e_k (mechanical rows, drive column k): Z and expm(Z) commute, so
 *     (M - d_k I) e_k = (expm(M Ts) - exp(d_k Ts) I) c_k, a linear system that is well
 *     conditioned when p_k Ts exceeds twice ||M Ts||_1 (cond(M - d_k I) <= 3);
 *   - the mechanical rows of Bd: int_0^Ts expm(M r) dr Bm plus, per drive, the response through
 *     the lag, (int_0^Ts expm(M r) dr c_k - e_k) / p_k times row k of Gd (with p_k Ts >= 1 the
 *     difference loses at most a factor 1 / (1 - (1 - e^-1)) of its relative accuracy).
 * Other models, or a work area too small for the split, take the general path.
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
/* Truncated Taylor series T_m, for Z of small norm (the common case: Ts ||Ac|| is small at 1 kHz).
 * theta_m is the largest ||Z||_1 at which T_m(Z) = expm(Z + dZ) with ||dZ||_1 <= 2^-53 ||Z||_1: the
 * root of sum_k |h_k| theta^(k-1) = 2^-53 for the series h(x) = log(e^-x T_m(x)) = sum_k h_k x^k (Al-Mohy
 * and Higham, "Computing the action of the matrix exponential", SIAM J. Sci. Comput. 33, 2011,
 * section 3, whose Table 3.1 gives them to three digits); computed again from the series in
 * tests/test_zoh_taylor.py. Each degree kept is the highest that 1, 2, 3, 4 or 5 products of
 * nx x nx arrays reach (Paterson-Stockmeyer of psi, of degree m - 1, with X^2 and X^3, and one
 * product for I + X psi): 2, 3, 5, 7 and 10. The Pade approximant of degree 3 takes two products
 * of nx x (nx + nb) arrays and a solve with nx + nb right-hand sides. */
static const int TAYLOR_DEGREES[5] = {2, 3, 5, 7, 10};
static const gpcgen_real TAYLOR_THETA[5] = {GG_R(2.580956802971767e-8), GG_R(1.386347866119121e-5),
                                            GG_R(2.400876357887273e-3), GG_R(2.384455532500273e-2),
                                            GG_R(1.441829761614377e-1)};
/* 1 / (k + 1)!, k = 0 .. 9: the coefficients of psi(X) = sum_k X^k / (k + 1)! */
static const gpcgen_real PSI[10] = {GG_R(1.0), GG_R(1.0) / GG_R(2.0), GG_R(1.0) / GG_R(6.0),
                                    GG_R(1.0) / GG_R(24.0), GG_R(1.0) / GG_R(120.0),
                                    GG_R(1.0) / GG_R(720.0), GG_R(1.0) / GG_R(5040.0),
                                    GG_R(1.0) / GG_R(40320.0), GG_R(1.0) / GG_R(362880.0),
                                    GG_R(1.0) / GG_R(3628800.0)};
#define ZOH_MAX_SQUARINGS 64
/* at most this many halvings of an input column, so that 2^k and 2^-k are normal numbers (the
 * scaling by them exact); a column left larger only costs a degree or a squaring */
#ifdef GPCGEN_SINGLE
#define ZOH_MAX_SHIFT 120
#else
#define ZOH_MAX_SHIFT 1000
#endif

/* number of nx x n "top" matrices in the work area, plus the nx x nx LU factor */
#define ZOH_TOPS 9
/* the drive split needs p_k Ts at least this and at least twice ||M Ts||_1 (see above) */
#define DRIVE_POLE_MIN GG_R(1.0)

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

static gpcgen_status zoh_general(int nx, int nb, const gpcgen_real *Ac, const gpcgen_real *Bc,
                                 gpcgen_real Ts, gpcgen_real *A, gpcgen_real *Bd, void *work);

/* psi(X) = sum_(k < degree) X^k / (k + 1)! for X = Ac Ts (nx x nx, p leading zero columns), by
 * Paterson-Stockmeyer: top(T_m(Z)) = [I + X psi, psi Bc Ts], the Taylor polynomial of degree m of
 * the exponential of Z = [[X, Bc Ts], [0, 0]] (Z^k = [[X^k, X^(k-1) Bc Ts], [0, 0]]), so that the
 * input columns enter one product at the end. X2, X3, P, Q: nx x nx scratch. The first p columns
 * of psi are those of I, which X maps to zero (the products' condition in mulp). */
static void taylor_psi(int nx, int p, int degree, const gpcgen_real *X, gpcgen_real *X2, gpcgen_real *X3,
                       gpcgen_real *P, gpcgen_real *Q, gpcgen_real *Psi)
{
    const size_t len = (size_t)nx * (size_t)nx;
    if (degree == 2) {
        lincomb(len, Psi, PSI[1], X, 0.0, NULL, 0.0, NULL, 0.0, NULL);
    } else {
        mulp(nx, nx, p, X, X, X2);
        if (degree == 3) {
            lincomb(len, Psi, PSI[1], X, PSI[2], X2, 0.0, NULL, 0.0, NULL);
        } else if (degree == 5) { /* I + X/2 + X2 (I/6 + X/24 + X2/120) */
            lincomb(len, P, PSI[3], X, PSI[4], X2, 0.0, NULL, 0.0, NULL);
            add_eye(nx, PSI[2], P);
            mulp(nx, nx, p, X2, P, Psi);
            lincomb(len, Psi, GG_R(1.0), Psi, PSI[1], X, 0.0, NULL, 0.0, NULL);
        } else if (degree == 7) { /* I + X/2 + X2/6 + X3 (I/24 + X/120 + X2/720 + X3/5040) */
            mulp(nx, nx, p, X2, X, X3);
            lincomb(len, P, PSI[4], X, PSI[5], X2, PSI[6], X3, 0.0, NULL);
            add_eye(nx, PSI[3], P);
            mulp(nx, nx, p, X3, P, Psi);
            lincomb(len, Psi, GG_R(1.0), Psi, PSI[1], X, PSI[2], X2, 0.0, NULL);
        } else { /* 10: I + X/2 + X2/6 + X3 ((I/24 + X/120 + X2/720)
                  *     + X3 (I/5040 + X/40320 + X2/362880 + X3/3628800)) */
            mulp(nx, nx, p, X2, X, X3);
            lincomb(len, P, PSI[7], X, PSI[8], X2, PSI[9], X3, 0.0, NULL);
            add_eye(nx, PSI[6], P);
            mulp(nx, nx, p, X3, P, Q);
            lincomb(len, Q, GG_R(1.0), Q, PSI[4], X, PSI[5], X2, 0.0, NULL);
            add_eye(nx, PSI[3], Q);
            mulp(nx, nx, p, X3, Q, Psi);
            lincomb(len, Psi, GG_R(1.0), Psi, PSI[1], X, PSI[2], X2, 0.0, NULL);
        }
    }
    add_eye(nx, GG_R(1.0), Psi);
}

/* The lowest Taylor degree whose theta bounds ||Z||_1 after the input columns' scaling, 0 for
 * none. The scaling of input_shift (a similarity by powers of two, exact) can take every input
 * column to at most ||X||_1, unless a column is more than 2^ZOH_MAX_SHIFT times larger: the norm
 * that decides is max(||X||_1, ||b_j Ts||_1 2^-ZOH_MAX_SHIFT). As for the Pade degrees, the scaled
 * problem's backward error maps back to at most twice the unit roundoff relative to each column
 * (the scaling leaves a column between half the target and the target). psi does not depend on
 * the input columns, so the scaling itself is never carried out. */
static int taylor_degree(int nx, int nb, const gpcgen_real *Bc, gpcgen_real Ts, gpcgen_real anorm)
{
    gpcgen_real norm = anorm;
    int i, j;
    for (j = 0; j < nb; ++j) {
        gpcgen_real colsum = 0.0;
        for (i = 0; i < nx; ++i) {
            colsum += GG_FABS(Bc[i + (size_t)j * nx] * Ts);
        }
        colsum = GG_LDEXP(colsum, -ZOH_MAX_SHIFT);
        norm = colsum > norm ? colsum : norm;
    }
    for (j = 0; j < (int)(sizeof TAYLOR_THETA / sizeof TAYLOR_THETA[0]); ++j) {
        if (norm <= TAYLOR_THETA[j]) {
            return TAYLOR_DEGREES[j];
        }
    }
    return 0;
}

/* The k >= 0 for which the input column b Ts 2^-k has a 1-norm of at most max(||Ac Ts||_1, theta_3)
 * (anorm: ||Ac Ts||_1). Scaling the input columns by powers of two is a similarity of Z,
 * diag(I, 2^k) Z diag(I, 2^-k), exact in floating point; expm commutes with it, so Bd is the
 * scaled result times 2^k. Z^j = [[Ac^j, Ac^(j-1) B], [0, 0]] Ts^j grows with B only linearly, and
 * without the scaling large input columns (a robot's torque-to-acceleration columns) would decide
 * the Pade degree and the squarings that the dynamics do not need. */
static int input_shift(int nx, const gpcgen_real *b, gpcgen_real Ts, gpcgen_real anorm)
{
    const gpcgen_real target = anorm > THETA3 ? anorm : THETA3;
    gpcgen_real colsum = 0.0;
    int i, k = 0;
    for (i = 0; i < nx; ++i) {
        colsum += GG_FABS(b[i] * Ts);
    }
    while (colsum > target && k < ZOH_MAX_SHIFT) {
        colsum = GG_R(0.5) * colsum;
        ++k;
    }
    return k;
}

/* The number m of trailing drive states of Ac (rows zero but for a diagonal entry <= 0), at most
 * nx - 1 (a mechanical block remains). */
static int drive_states(int nx, const gpcgen_real *Ac)
{
    int m = 0;
    while (m < nx - 1) {
        const int r = nx - 1 - m;
        int c;
        for (c = 0; c < nx && (c == r || Ac[r + (size_t)c * nx] == GG_R(0.0)); ++c) {
        }
        if (c < nx || !(Ac[r + (size_t)r * nx] <= GG_R(0.0))) {
            break;
        }
        ++m;
    }
    return m;
}

/* Bytes of work zoh_drives needs: its arrays, then the mechanical block's own gpcgen_zoh work. */
static size_t drives_worksize(int nm, int m, int nb)
{
    const size_t w = (size_t)m + (size_t)nb;
    return (3 * (size_t)nm * nm + 2 * (size_t)nm * w + ((size_t)nm + 1) * (size_t)m) * sizeof(gpcgen_real)
           + gpcgen_zoh_worksize(nm, (int)w) + (size_t)nm * sizeof(int);
}

/* 1 if the n entries of x are all zero */
static int zero_column(int n, const gpcgen_real *x)
{
    int i;
    for (i = 0; i < n && x[i] == GG_R(0.0); ++i) {
    }
    return i == n;
}

/* B (nm x nrhs) <- (M - d I)^-1 B for M whose first p columns are zero, with LU holding the factors
 * of gpcgen_la_lu of the trailing block M22 - d I (rows and columns p..nm - 1; piv its pivots).
 * M - d I = [[-d I, M12], [0, M22 - d I]] is block upper triangular: the trailing rows are that
 * block's solve, then the leading rows b1 = (b1 - M12 x2) / -d. These are the operations of
 * gpcgen_la_lu and gpcgen_la_lu_solve on the whole matrix less their terms with its exact zeros
 * (the first p columns' multipliers): the leading rows take the same updates in the same order,
 * column nm - 1 first, so the result is the same to the bit. */
static void shifted_solve(int nm, int p, int nrhs, gpcgen_real d, const gpcgen_real *M, const gpcgen_real *LU,
                          const int *piv, gpcgen_real *B)
{
    int r, c, i;
    gpcgen_la_lu_solve(nm - p, nrhs, LU + p + (size_t)p * nm, nm, piv, B + p, nm);
    for (r = 0; r < nrhs; ++r) {
        gpcgen_real *b = B + (size_t)r * nm;
        for (c = nm - 1; c >= p; --c) {
            gpcgen_la_axpy(p, -b[c], M + (size_t)c * nm, b);
        }
        for (i = 0; i < p; ++i) {
            b[i] /= -d;
        }
    }
}

/* The split of the file comment for a model with drive states; returns 0 when it does not apply
 * (no drive states, a pole too slow, mechanics too fast, too little work), else 1 with *st set. */
static int zoh_drives(int nx, int nb, const gpcgen_real *Ac, const gpcgen_real *Bc, gpcgen_real Ts,
                      gpcgen_real *A, gpcgen_real *Bd, void *work, gpcgen_status *st)
{
    const int m = drive_states(nx, Ac), nm = nx - m, w = m + nb;
    gpcgen_real *M, *CB, *Am, *Phi, *LU, *E, *ed, mnorm = 0.0;
    void *sub;
    int *piv;
    int i, j, k, p;

    if (m < 1 || drives_worksize(nm, m, nb) > gpcgen_zoh_worksize(nx, nb)) {
        return 0;
    }
    for (j = 0; j < nm; ++j) {
        gpcgen_real colsum = 0.0;
        for (i = 0; i < nm; ++i) {
            colsum += GG_FABS(Ac[i + (size_t)j * nx]) * Ts;
        }
        mnorm = colsum > mnorm ? colsum : mnorm;
    }
    for (k = 0; k < m; ++k) {
        const gpcgen_real p = -Ac[(nm + k) + (size_t)(nm + k) * nx] * Ts;
        if (!(p >= DRIVE_POLE_MIN && p >= GG_R(2.0) * mnorm)) {
            return 0;
        }
    }
    M = (gpcgen_real *)work;
    CB = M + (size_t)nm * nm;
    Am = CB + (size_t)nm * w;
    Phi = Am + (size_t)nm * nm;
    LU = Phi + (size_t)nm * w;
    E = LU + (size_t)nm * nm;
    ed = E + (size_t)nm * m;
    sub = (void *)(ed + m);
    piv = (int *)((char *)sub + gpcgen_zoh_worksize(nm, w));

    /* the mechanical block and its inputs [C, Bm] */
    for (j = 0; j < nm; ++j) {
        memcpy(M + (size_t)j * nm, Ac + (size_t)j * nx, (size_t)nm * sizeof(gpcgen_real));
    }
    for (j = 0; j < w; ++j) {
        const gpcgen_real *src = j < m ? Ac + (size_t)(nm + j) * nx : Bc + (size_t)(j - m) * nx;
        memcpy(CB + (size_t)j * nm, src, (size_t)nm * sizeof(gpcgen_real));
    }
    *st = zoh_general(nm, w, M, CB, Ts, Am, Phi, sub);
    if (*st != GPCGEN_OK) {
        return 1;
    }
    memset(A, 0, (size_t)nx * nx * sizeof(gpcgen_real));
    for (j = 0; j < nm; ++j) {
        memcpy(A + (size_t)j * nx, Am + (size_t)j * nm, (size_t)nm * sizeof(gpcgen_real));
    }
    for (j = 0; j < nb; ++j) {
        memcpy(Bd + (size_t)j * nx, Phi + (size_t)(m + j) * nm, (size_t)nm * sizeof(gpcgen_real));
    }
    /* the coupling columns: (M - d_k I) e_k = (expm(M Ts) - exp(d_k Ts) I) c_k, the right-hand
     * sides in one product, one factor and one solve for each run of drives with the same pole */
    gpcgen_la_gemm(nm, m, nm, Am, nm, CB, nm, E, nm, 0);
    for (k = 0; k < m; ++k) {
        const gpcgen_real *c = CB + (size_t)k * nm;
        ed[k] = GG_EXP(Ac[(nm + k) + (size_t)(nm + k) * nx] * Ts);
        for (i = 0; i < nm; ++i) {
            E[i + (size_t)k * nm] -= ed[k] * c[i];
        }
    }
    for (p = 0; p < nm && zero_column(nm, M + (size_t)p * nm); ++p) {
    }
    for (k = 0; k < m; k = j) {
        const gpcgen_real d = Ac[(nm + k) + (size_t)(nm + k) * nx];
        int c;
        for (j = k + 1; j < m && Ac[(nm + j) + (size_t)(nm + j) * nx] == d; ++j) {
        }
        for (c = p; c < nm; ++c) {
            for (i = p; i < nm; ++i) {
                LU[i + (size_t)c * nm] = M[i + (size_t)c * nm] - (i == c ? d : GG_R(0.0));
            }
        }
        if (gpcgen_la_lu(nm - p, LU + p + (size_t)p * nm, nm, piv)) {
            *st = GPCGEN_ERR_MODEL_NONFINITE;
            return 1;
        }
        shifted_solve(nm, p, j - k, d, M, LU, piv, E + (size_t)k * nm);
    }
    for (k = 0; k < m; ++k) {
        const int r = nm + k;
        const gpcgen_real d = Ac[r + (size_t)r * nx];
        const gpcgen_real lag = (GG_R(1.0) - ed[k]) / -d; /* int_0^Ts exp(d t) dt */
        gpcgen_real *e = E + (size_t)k * nm;
        memcpy(A + (size_t)r * nx, e, (size_t)nm * sizeof(gpcgen_real));
        A[r + (size_t)r * nx] = ed[k];
        /* the mechanical response through the lag, and the lag's own row */
        for (i = 0; i < nm; ++i) {
            e[i] = (Phi[i + (size_t)k * nm] - e[i]) / -d;
        }
        for (j = 0; j < nb; ++j) {
            const gpcgen_real g = Bc[r + (size_t)j * nx];
            gpcgen_real *col = Bd + (size_t)j * nx;
            if (g != GG_R(0.0)) {
                for (i = 0; i < nm; ++i) {
                    col[i] += e[i] * g;
                }
            }
            col[r] = lag * g;
        }
    }
    if (!gpcgen_la_finite(nx * nx, A) || !gpcgen_la_finite(nx * nb, Bd)) {
        *st = GPCGEN_ERR_MODEL_NONFINITE;
    }
    return 1;
}

gpcgen_status gpcgen_zoh(int nx, int nb, const gpcgen_real *Ac, const gpcgen_real *Bc,
                         gpcgen_real Ts, gpcgen_real *A, gpcgen_real *Bd, void *work)
{
    gpcgen_status split = GPCGEN_OK;

    if (nx < 1 || nb < 0 || Ac == NULL || A == NULL || work == NULL
        || (nb > 0 && (Bc == NULL || Bd == NULL))) {
        return GPCGEN_ERR_NULL_ARGUMENT;
    }
    /* every count below (nx + nb, nx (nx + nb) and its parts) is passed on as an int */
    if (nb > INT_MAX - nx || (size_t)nx * ((size_t)nx + (size_t)nb) > (size_t)INT_MAX) {
        return GPCGEN_ERR_DIMENSIONS;
    }
    if (!(isfinite(Ts) && Ts > GG_R(0.0)) || !gpcgen_la_finite(nx * nx, Ac)
        || !gpcgen_la_finite(nx * nb, Bc)) {
        return GPCGEN_ERR_MODEL_NONFINITE;
    }
    if (zoh_drives(nx, nb, Ac, Bc, Ts, A, Bd, work, &split)) {
        return split;
    }
    return zoh_general(nx, nb, Ac, Bc, Ts, A, Bd, work);
}

/* A = I + X psi and Bd = psi (Bc Ts) from taylor_psi's psi (X: nx x nx, p leading zero columns),
 * Bc Ts in BT (nx x nb scratch): a product with Bc first could overflow where Bc Ts does not, and
 * Bd may be Bc. */
static gpcgen_status taylor_result(int nx, int nb, int p, const gpcgen_real *X, const gpcgen_real *Psi,
                                   const gpcgen_real *Bc, gpcgen_real Ts, gpcgen_real *A, gpcgen_real *Bd,
                                   gpcgen_real *BT)
{
    size_t q;
    mulp(nx, nx, p, X, Psi, A);
    add_eye(nx, GG_R(1.0), A);
    if (!gpcgen_la_finite(nx * nx, A)) {
        return GPCGEN_ERR_MODEL_NONFINITE;
    }
    if (nb > 0) {
        for (q = 0; q < (size_t)nx * (size_t)nb; ++q) {
            BT[q] = Bc[q] * Ts;
        }
        gpcgen_la_gemm(nx, nb, nx, Psi, nx, BT, nx, Bd, nx, 0);
        if (!gpcgen_la_finite(nx * nb, Bd)) {
            return GPCGEN_ERR_MODEL_NONFINITE;
        }
    }
    return GPCGEN_OK;
}

/* The one exponential of the file comment, for arguments gpcgen_zoh has checked. */
static gpcgen_status zoh_general(int nx, int nb, const gpcgen_real *Ac, const gpcgen_real *Bc,
                                 gpcgen_real Ts, gpcgen_real *A, gpcgen_real *Bd, void *work)
{
    const int n = nx + nb;
    const size_t len = (size_t)nx * (size_t)n;
    size_t q;
    gpcgen_real *Z, *Z2, *Z4, *Z6, *Z8, *U, *V, *T, *Q, *D1;
    int *piv;
    const gpcgen_real *b;
    gpcgen_real norm = 0.0, anorm;
    int i, j, p, s = 0, degree;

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

    /* Z = [Ac, Bc 2^-k] Ts (top rows) and its 1-norm (the bottom rows are zero), the input
     * columns scaled (input_shift) */
    for (j = 0; j < nx; ++j) {
        gpcgen_real colsum = 0.0;
        for (i = 0; i < nx; ++i) {
            gpcgen_real v = Ac[i + (size_t)j * nx] * Ts;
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
    anorm = norm;
    /* leading zero columns of Z (and of X): p */
    for (p = 0; p < nx && zero_column(nx, Z + (size_t)p * nx); ++p) {
    }
    degree = taylor_degree(nx, nb, Bc, Ts, anorm);
    if (degree > 0) {
        taylor_psi(nx, p, degree, Z, Z2, Z4, Z6, Z8, U);
        return taylor_result(nx, nb, p, Z, U, Bc, Ts, A, Bd, Z + (size_t)nx * nx); /* Z's input columns */
    }
    for (j = 0; j < nb; ++j) {
        const gpcgen_real scale = GG_LDEXP(GG_R(1.0), -input_shift(nx, Bc + (size_t)j * nx, Ts, anorm));
        gpcgen_real colsum = 0.0;
        for (i = 0; i < nx; ++i) {
            gpcgen_real v = Bc[i + (size_t)j * nx] * Ts * scale;
            Z[i + (size_t)(nx + j) * nx] = v;
            colsum += GG_FABS(v);
        }
        if (colsum > norm) {
            norm = colsum;
        }
    }
    if (!isfinite(norm)) {
        return GPCGEN_ERR_MODEL_NONFINITE;
    }
    /* Pade: p, the leading zero columns, are those of X found above */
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
            const gpcgen_real half_s = GG_LDEXP(GG_R(1.0), -s); /* s <= 64: a normal number */
            for (q = 0; q < len; ++q) {
                Z[q] *= half_s;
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
    if (!gpcgen_la_finite(nx * nx, Q)) { /* A; Bd is checked once unscaled, below */
        return GPCGEN_ERR_MODEL_NONFINITE;
    }
    memcpy(A, Q, (size_t)nx * nx * sizeof(gpcgen_real));
    for (j = 0; j < nb; ++j) {
        const gpcgen_real scale = GG_LDEXP(GG_R(1.0), input_shift(nx, Bc + (size_t)j * nx, Ts, anorm));
        for (i = 0; i < nx; ++i) {
            Bd[i + (size_t)j * nx] = Q[i + (size_t)(nx + j) * nx] * scale;
        }
    }
    if (!gpcgen_la_finite(nx * nb, Bd)) {
        return GPCGEN_ERR_MODEL_NONFINITE;
    }
    return GPCGEN_OK;
}
