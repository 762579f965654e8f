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
    for m in (2, 5, 9):
        h = _backward_series(m, terms=m + 3)
        assert all(c == 0 for c in h[:m + 1])
        assert h[m + 1] == Fraction(-1, math.factorial(m + 1))


def test_the_c_thetas_are_the_roots_of_the_bound():
    degrees, thetas = _c_table()
    assert degrees == [2, 3, 5, 7, 9]
    for m, theta in zip(degrees, thetas):
        exact = _theta(m)
        assert theta <= exact, (m, theta, exact)            # the bound holds at the C constant
        assert theta >= exact * (1 - 1e-12), (m, theta, exact)  # typed to its 16 digits
    # the degrees kept are those that cost fewer products than the next: Paterson-Stockmeyer of psi
    # (degree m - 1) and one product more for I + X psi
    products = {2: 1, 3: 2, 5: 3, 7: 4, 9: 5}
    assert [products[m] for m in degrees] == sorted(products[m] for m in degrees)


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
    # measured over these cases: at most 1.5 eps by the Taylor path, 1.6 to 11.2 eps by scipy's
    # Pade method; 8 eps is five times the first
    assert np.all(ours <= 8.0), (degrees[index], ours)
    assert np.all(ours <= 8.0 * np.maximum(pade, 1.0)), (degrees[index], ours, pade)
