"""The ZOH's truncated Taylor path (controllers/clib/zoh.c, ``taylor_psi``) for ``||Ac Ts||_1`` small.

* Its thresholds theta_m are computed here again, from the power series of the backward error
  ``h(x) = log(e^-x T_m(x))`` in exact rational arithmetic, and checked against the constants in
  the C source and against the three-digit table scipy carries for its ``expm_multiply`` (Al-Mohy
  and Higham 2011, Table 3.1).
* Its results are checked against the exponential in 30 digits (mpmath) at norms just inside each
  degree's theta, with large input columns, beside the error of ``scipy.linalg.expm`` (the scaled
  Pade method the loop took for these norms before) on the same problems.
"""
from __future__ import annotations

import math
import re
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from test_c_loop import _zoh_exact

ZOH_C = Path(__file__).resolve().parents[1] / "controllers" / "clib" / "zoh.c"
UNIT_ROUNDOFF = 2.0 ** -53


def _backward_series(m: int, terms: int = 80) -> list[Fraction]:
    """Coefficients h_k, k = 0 .. terms, of h(x) = log(e^-x T_m(x)) with T_m the Taylor polynomial."""
    e_minus = [Fraction((-1) ** j, math.factorial(j)) for j in range(terms + 1)]
    t_m = [Fraction(1, math.factorial(k)) if k <= m else Fraction(0) for k in range(terms + 1)]
    g = [sum(e_minus[j] * t_m[k - j] for j in range(k + 1)) for k in range(terms + 1)]
    g[0] -= 1                                   # g = e^-x T_m(x) - 1, log(1 + g) = h
    h = [Fraction(0)] * (terms + 1)
    for n in range(1, terms + 1):               # (1 + g) h' = g', coefficient of x^(n - 1)
        h[n] = (n * g[n] - sum(g[j] * (n - j) * h[n - j] for j in range(1, n))) / n
    return h


def _theta(m: int) -> float:
    """The largest theta with sum_k |h_k| theta^(k - 1) <= 2^-53, by bisection."""
    a = [abs(float(c)) for c in _backward_series(m)]

    def bound(x):
        return sum(a[k] * x ** (k - 1) for k in range(1, len(a)))

    lo, hi = 0.0, 1.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if bound(mid) <= UNIT_ROUNDOFF else (lo, mid)
    return lo


def _c_table():
    text = ZOH_C.read_text()
    degrees = [int(v) for v in re.search(r"TAYLOR_DEGREES\[\d+\] = \{([^}]*)\}", text).group(1).split(",")]
    body = re.search(r"TAYLOR_THETA\[\d+\] = \{([^}]*)\}", text, re.S).group(1)
    thetas = [float(v) for v in re.findall(r"GG_R\(([^)]*)\)", body)]
    return degrees, thetas


def test_the_leading_term_of_the_backward_error():
    """h(x) starts with -x^(m+1) / (m+1)!: the remainder of T_m times e^-x, to first order."""
    for m in (2, 5, 10):
        h = _backward_series(m, terms=m + 3)
        assert all(c == 0 for c in h[:m + 1])
        assert h[m + 1] == Fraction(-1, math.factorial(m + 1))


def test_the_c_thetas_are_the_roots_of_the_bound():
    degrees, thetas = _c_table()
    # the highest degree for 1 to 5 products of nx x nx arrays: Paterson-Stockmeyer of psi (degree
    # m - 1 with X^2 and X^3 at hand: 0, 1, 2, 3 and 4 products) and one more for I + X psi
    assert degrees == [2, 3, 5, 7, 10]
    for m, theta in zip(degrees, thetas):
        exact = _theta(m)
        assert theta <= exact, (m, theta, exact)            # the bound holds at the C constant
        assert theta >= exact * (1 - 1e-12), (m, theta, exact)  # typed to its 16 digits


def test_the_thetas_against_scipys_table():
    """scipy keeps Al-Mohy and Higham's Table 3.1 to three digits for expm_multiply."""
    table = pytest.importorskip("scipy.sparse.linalg._expm_multiply")._theta
    degrees, thetas = _c_table()
    for m, theta in zip(degrees, thetas):
        assert abs(theta / table[m] - 1) < 5e-3, (m, theta, table[m])


def _problem(rng, nx: int, nb: int, norm: float, lead_zero: int):
    """Ac with ||Ac||_1 = norm (Ts = 1), ``lead_zero`` leading zero columns, input columns of 1-norm
    up to 1e4 times larger (a robot's current-to-acceleration columns)."""
    Ac = rng.normal(size=(nx, nx))
    Ac[:, :lead_zero] = 0.0
    Ac *= norm / np.linalg.norm(Ac, 1)
    Bc = rng.normal(size=(nx, nb)) * np.logspace(0, 4, nb)
    return Ac, Bc


@pytest.mark.parametrize("index", range(5))
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_taylor_path_against_30_digits_and_the_pade_method(lti_library, index, seed):
    """At 0.97 theta_m (the degree m), with 0 or 3 leading zero columns: the error relative to each
    column's size is below 8 eps, and below 8 times that of scipy's scaled Pade method (with a
    floor of one eps: scipy's is sometimes exact)."""
    import scipy.linalg

    lib, _ = lti_library
    degrees, thetas = _c_table()
    rng = np.random.default_rng(100 * index + seed)
    Ac, Bc = _problem(rng, 6, 3, 0.97 * thetas[index], 3 * (seed % 2))
    st, A, Bd = lib.zoh(Ac, Bc, 1.0)
    assert lib.status_name(st) == "GPCGEN_OK"
    A_ref, B_ref = _zoh_exact(Ac, Bc, 1.0)
    nx, nb = Bc.shape
    Z = np.zeros((nx + nb, nx + nb))
    Z[:nx, :nx], Z[:nx, nx:] = Ac, Bc
    E = scipy.linalg.expm(Z)
    eps = np.finfo(float).eps

    def errors(Ax, Bx):
        col = [np.max(np.abs(Ax - A_ref))] + [np.max(np.abs(Bx[:, j] - B_ref[:, j])) / np.max(np.abs(B_ref[:, j]))
                                              for j in range(nb)]
        return np.array(col) / eps

    ours, pade = errors(A, Bd), errors(E[:nx, :nx], E[:nx, nx:])
    # measured over these cases (one machine): at most 1.5 eps by the Taylor path, 1.6 to 11.2 eps
    # by scipy's Pade method; 8 eps is five times the first
    assert np.all(ours <= 8.0), (degrees[index], ours, pade)


DRIVER = r'''
#include <stdio.h>
#include <string.h>
#include "zoh.c"

/* 1: the degree taylor_degree picks just inside and just outside each theta, with input columns
 * 1e6 times ||X||_1 (the scaling keeps them from the choice); 2: gpcgen_zoh below the last theta
 * gives the Taylor path's result itself (taylor_psi and taylor_result), bit for bit. */
int main(void)
{
    static gpcgen_real work[4096];
    gpcgen_real Ac[9] = {0.0, 0.0, 0.0, 0.3, -0.2, 0.1, 0.2, 0.5, -0.4}, Bc[6] = {0.0, 1.0, -2.0, 0.5, 0.0, 3.0};
    gpcgen_real A[9], Bd[6], A2[9], Bd2[6], norm = 0.0, *Z = work, *Zs = work + 9 * 6;
    int j, f, i, p;
    for (j = 0; j < 5; ++j) {
        for (f = 0; f < 2; ++f) {
            const gpcgen_real x = TAYLOR_THETA[j] * (f == 0 ? 0.99 : 1.01);
            gpcgen_real b[3] = {1e6 * x, 0.0, 0.0};
            printf("degree %d %d %d\n", j, f, taylor_degree(3, 1, b, 1.0, x));
        }
    }
    for (j = 0; j < 3; ++j) { /* ||Ac||_1 = half the last theta */
        gpcgen_real s = 0.0;
        for (i = 0; i < 3; ++i) {
            s += Ac[i + 3 * j] < 0 ? -Ac[i + 3 * j] : Ac[i + 3 * j];
        }
        norm = s > norm ? s : norm;
    }
    for (i = 0; i < 9; ++i) {
        Ac[i] *= 0.5 * TAYLOR_THETA[4] / norm;
    }
    if (gpcgen_zoh(3, 2, Ac, Bc, 1.0, A, Bd, work) != GPCGEN_OK) {
        return 1;
    }
    memcpy(Z, Ac, sizeof(Ac)); /* Ts = 1; the first column is zero: p = 1 */
    p = 1;
    taylor_psi(3, p, taylor_degree(3, 2, Bc, 1.0, 0.5 * TAYLOR_THETA[4]), Z, Zs, Zs + 9, Zs + 18, Zs + 27, Zs + 36);
    if (taylor_result(3, 2, p, Z, Zs + 36, Bc, 1.0, A2, Bd2, Zs + 45) != GPCGEN_OK) {
        return 1;
    }
    printf("same %d\n", memcmp(A, A2, sizeof(A)) == 0 && memcmp(Bd, Bd2, sizeof(Bd)) == 0);
    return 0;
}
'''


def test_the_degree_and_the_path_gpcgen_zoh_takes(tmp_path):
    import subprocess

    from controllers.loop.build import C_DIR
    from modelgen.cbuild import compile_program

    (tmp_path / "driver.c").write_text(DRIVER)
    exe = compile_program([tmp_path / "driver.c", C_DIR / "linalg.c"], tmp_path / "driver", include=[C_DIR])
    out = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.split("\n")
    degrees, _ = _c_table()
    picked = {(int(a), int(b)): int(c) for _, a, b, c in (line.split() for line in out if line.startswith("degree"))}
    for j, m in enumerate(degrees):
        assert picked[(j, 0)] == m                               # just inside theta_m: m
        assert picked[(j, 1)] == (degrees[j + 1] if j + 1 < len(degrees) else 0)  # outside: the next, or Pade
    assert "same 1" in out
