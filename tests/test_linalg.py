"""Householder QR with positive diagonal and triangular solves (controllers.numerics.linalg).

References are independent: numpy's LAPACK QR (sign-normalised), numpy.linalg.lstsq,
scipy.linalg.solve_triangular and the defining identities Q^T Q = I, Q R = A.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from hypothesis import assume, given
from hypothesis import strategies as st

from controllers.numerics.linalg import (
    RANK_RTOL,
    LinalgError,
    SingularMatrixError,
    householder_apply_qt,
    householder_factor,
    householder_qr,
    householder_triangularise,
    rank_deficient_columns,
    solve_lower_triangular,
    solve_upper_triangular,
)

EPS = np.finfo(float).eps


def backward_tol(m: int, n: int) -> float:
    """Relative backward error allowed for Householder QR: ||QR - A|| <= tol ||A||."""
    return 20.0 * max(m, n) * EPS


def orthogonality_tol(m: int) -> float:
    """Allowed ||Q^T Q - I||."""
    return 20.0 * m * EPS


# Forward comparison of R and Q against LAPACK on well-conditioned matrices (cond <= 1e4):
# |R - R_ref| <= R_FORWARD * cond(A) ||A|| and |Q - Q_ref| <= R_FORWARD * cond(A) elementwise, the
# first-order perturbation bound of the factors (measured at most 0.96 and 1.0 eps cond(A), on two
# CPUs and two BLAS kernels, the largest at cond near 1); ten times that, at cond = 1e4 2.2e-11.
R_FORWARD = 10 * EPS
# Least-squares solution against numpy.linalg.lstsq (cond < 1e6): measured at most 0.021 of these
# (3.3e-12 absolute, 6.4 eps cond(A) relative), within two orders; the former 1e-10 / 1e-12 were
# three orders above.
LSQ_RTOL = 1e-11
LSQ_ATOL = 1e-13
# Triangular solves against scipy on well-conditioned triangles (T + 4 I, n = 7, fixed seeds):
# measured at most 0.011 of these (3.3e-16 absolute), within two orders; was 1e-11 / 1e-13.
TRI_RTOL = 1e-13
TRI_ATOL = 1e-15


shapes = st.tuples(st.integers(1, 12), st.integers(1, 12))
seeds = st.integers(0, 2**32 - 1)


def check_qr(A: np.ndarray, Q: np.ndarray, R: np.ndarray) -> None:
    m, n = A.shape
    k = min(m, n)
    assert Q.shape == (m, k) and R.shape == (k, n)
    norm_a = np.linalg.norm(A)
    assert np.linalg.norm(Q @ R - A) <= backward_tol(m, n) * norm_a
    assert np.linalg.norm(Q.T @ Q - np.eye(k)) <= orthogonality_tol(m)
    assert np.array_equal(R, np.triu(R)), "R is not upper triangular"
    assert np.all(np.diagonal(R) >= 0.0), f"negative diagonal: {np.diagonal(R)}"


@given(shape=shapes, seed=seeds, exponent=st.integers(-150, 150))
def test_qr_random(shape, seed, exponent):
    m, n = shape
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((m, n)) * 10.0**exponent
    Q, R = householder_qr(A)
    check_qr(A, Q, R)
    if m >= n:
        assume(np.linalg.cond(A) < 1e4)
        assert np.all(np.diagonal(R) > 0.0)
        # With a positive diagonal the factor of a full-column-rank matrix is unique.
        Q_ref, R_ref = np.linalg.qr(A)
        s = np.sign(np.diagonal(R_ref))
        cond = np.linalg.cond(A)
        np.testing.assert_allclose(R, s[:, None] * R_ref, rtol=0, atol=R_FORWARD * cond * np.linalg.norm(A))
        np.testing.assert_allclose(Q, Q_ref * s[None, :], rtol=0, atol=R_FORWARD * cond)


@given(shape=shapes, seed=seeds, log_cond=st.floats(4.0, 14.0))
def test_qr_ill_conditioned(shape, seed, log_cond):
    m, n = shape
    k = min(m, n)
    rng = np.random.default_rng(seed)
    U, _ = np.linalg.qr(rng.standard_normal((m, k)))
    V, _ = np.linalg.qr(rng.standard_normal((n, k)))
    sv = np.logspace(0.0, -log_cond, k)
    A = (U * sv) @ V.T
    Q, R = householder_qr(A)
    check_qr(A, Q, R)
    if m >= n and 10.0**log_cond < 0.1 / RANK_RTOL:
        scale = np.linalg.norm(A, axis=0).max()
        assert rank_deficient_columns(R, scale).size == 0


@given(seed=seeds, m=st.integers(2, 30), data=st.data())
def test_rank_deficiency_detected(seed, m, data):
    n = data.draw(st.integers(2, min(m, 20)))
    r = data.draw(st.integers(1, n - 1))
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((m, r)) @ rng.standard_normal((r, n))
    _, R = householder_qr(A)
    scale = np.linalg.norm(A, axis=0).max()
    # Generic product: the first r columns are independent, the others depend on them.
    np.testing.assert_array_equal(rank_deficient_columns(R, scale), np.arange(r, n))


def test_rank_deficiency_structural():
    rng = np.random.default_rng(7)
    A = rng.standard_normal((8, 5))
    A[:, 2] = 0.0  # an input nothing sees
    A[:, 4] = A[:, 1]  # two identical actuators
    _, R = householder_qr(A)
    assert R[2, 2] == 0.0
    np.testing.assert_array_equal(rank_deficient_columns(R, np.linalg.norm(A, axis=0).max()), [2, 4])
    # wide matrices: columns beyond the diagonal are always deficient
    _, Rw = householder_qr(rng.standard_normal((3, 5)))
    np.testing.assert_array_equal(rank_deficient_columns(Rw, 1.0), [3, 4])


def test_sign_correction_without_reflection():
    # Columns already triangular with a negative diagonal: no reflector, only the row sign.
    A = np.array([[-1.0, 4.0, 5.0], [0.0, 2.0, 6.0], [0.0, 0.0, -3.0]])
    Q, R = householder_qr(A)
    np.testing.assert_array_equal(Q, np.diag([-1.0, 1.0, -1.0]))
    np.testing.assert_array_equal(R, np.array([[1.0, -4.0, -5.0], [0.0, 2.0, 6.0], [0.0, 0.0, 3.0]]))


def test_zero_matrix():
    Q, R = householder_qr(np.zeros((4, 3)))
    np.testing.assert_array_equal(R, np.zeros((3, 3)))
    np.testing.assert_array_equal(Q, np.eye(4)[:, :3])


@given(seed=seeds, m=st.integers(1, 15), data=st.data())
def test_triangularise_solves_least_squares(seed, m, data):
    n = data.draw(st.integers(1, m))
    p = data.draw(st.integers(1, 3))
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((m, n))
    assume(np.linalg.cond(A) < 1e6)
    b = rng.standard_normal((m, p))
    M = A.copy()
    rhs = b.copy()
    R = householder_triangularise(M, rhs)
    assert R.shape == (n, n) and np.shares_memory(R, M)
    assert np.all(M[n:, :] == 0.0) and np.all(np.tril(M[:n], -1) == 0.0)
    _, R_qr = householder_qr(A)
    np.testing.assert_array_equal(R, R_qr)  # one code path, so bit-identical
    x = solve_upper_triangular(R, rhs[:n])
    x_ref, *_ = np.linalg.lstsq(A, b, rcond=None)
    np.testing.assert_allclose(x, x_ref, rtol=LSQ_RTOL, atol=LSQ_ATOL)
    # the residual part c_z carries the optimal cost (paper 000, eq 14)
    res_ref = np.sum((A @ x_ref - b) ** 2, axis=0)
    np.testing.assert_allclose(np.sum(rhs[n:] ** 2, axis=0), res_ref, rtol=LSQ_RTOL, atol=LSQ_ATOL)


@given(shape=shapes, seed=seeds)
def test_factor_then_apply_matches_triangularise(shape, seed):
    m, n = shape
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((m, n))
    b1 = rng.standard_normal(m)
    b2 = rng.standard_normal((m, 2))
    k = min(m, n)
    M, tau, sign = A.copy(), np.empty(k), np.empty(k)
    householder_factor(M, tau, sign)
    c1, c2 = b1.copy(), b2.copy()
    householder_apply_qt(M, tau, sign, c1)
    householder_apply_qt(M, tau, sign, c2)
    T, d1 = A.copy(), b1.copy()
    R = householder_triangularise(T, d1)
    np.testing.assert_array_equal(np.triu(M[:k]), R)
    np.testing.assert_array_equal(c1, d1)
    Q, _ = householder_qr(A)
    # Q^T b from the explicit Q, for the first k rows; the orthogonal transform keeps the norm
    np.testing.assert_allclose(c2[:k], Q.T @ b2, rtol=0, atol=orthogonality_tol(m) * np.linalg.norm(b2))
    np.testing.assert_allclose(
        np.linalg.norm(c2, axis=0), np.linalg.norm(b2, axis=0), rtol=orthogonality_tol(m), atol=0
    )


def test_kalman_style_transpose_use():
    # Lower-triangular post-array from the transpose of a wide pre-array: R^T R = P P^T.
    rng = np.random.default_rng(3)
    P = rng.standard_normal((4, 9))
    Mt = P.T.copy()
    R = householder_triangularise(Mt)
    L = R.T
    np.testing.assert_allclose(L @ L.T, P @ P.T, rtol=0, atol=backward_tol(9, 4) * np.linalg.norm(P) ** 2)
    assert np.all(np.diagonal(L) > 0.0)


@pytest.mark.parametrize("p", [None, 1, 3])
@pytest.mark.parametrize("seed", range(4))
def test_triangular_solves_against_scipy(seed, p):
    rng = np.random.default_rng(seed)
    n = 7
    T = rng.standard_normal((n, n)) + 4.0 * np.eye(n)
    b = rng.standard_normal(n if p is None else (n, p))
    # the other triangle holds garbage that must not be read
    x_up = solve_upper_triangular(T, b)
    x_lo = solve_lower_triangular(T, b)
    up_ref = scipy.linalg.solve_triangular(np.triu(T), b, lower=False)
    lo_ref = scipy.linalg.solve_triangular(np.tril(T), b, lower=True)
    np.testing.assert_allclose(x_up, up_ref, rtol=TRI_RTOL, atol=TRI_ATOL)
    np.testing.assert_allclose(x_lo, lo_ref, rtol=TRI_RTOL, atol=TRI_ATOL)
    assert x_up.shape == b.shape


def test_triangular_solve_does_not_modify_arguments():
    R = np.triu(np.ones((3, 3))) + np.eye(3)
    b = np.array([1.0, 2.0, 3.0])
    R0, b0 = R.copy(), b.copy()
    solve_upper_triangular(R, b)
    np.testing.assert_array_equal(R, R0)
    np.testing.assert_array_equal(b, b0)


def test_qr_does_not_modify_argument():
    A = np.arange(12.0).reshape(4, 3) + 1.0
    A0 = A.copy()
    householder_qr(A)
    np.testing.assert_array_equal(A, A0)


def _work(m=4, n=3):
    return np.random.default_rng(0).standard_normal((m, n))


def _readonly(a):
    a = a.copy()
    a.flags.writeable = False
    return a


def _with_nan(a):
    a = a.copy()
    a.flat[1] = np.nan
    return a


BAD_CALLS = [
    ("qr 1-D", lambda: householder_qr(np.ones(3)), LinalgError, "A: expected a 2-D"),
    ("qr nan", lambda: householder_qr(_with_nan(_work())), LinalgError, "A: expected finite"),
    ("qr inf", lambda: householder_qr(np.full((2, 2), np.inf)), LinalgError, "A: expected finite"),
    ("tri list", lambda: householder_triangularise([[1.0, 2.0]]), LinalgError, "M: expected a 2-D float64"),
    (
        "tri int",
        lambda: householder_triangularise(np.ones((3, 2), dtype=int)),
        LinalgError,
        "M: expected a 2-D float64",
    ),
    (
        "tri readonly",
        lambda: householder_triangularise(_readonly(_work())),
        LinalgError,
        "M: expected a writeable",
    ),
    ("tri nan", lambda: householder_triangularise(_with_nan(_work())), LinalgError, "M: expected finite"),
    (
        "tri rhs rows",
        lambda: householder_triangularise(_work(), np.ones(3)),
        LinalgError,
        "rhs: expected 4 rows",
    ),
    (
        "tri rhs 3-D",
        lambda: householder_triangularise(_work(), np.ones((4, 1, 1))),
        LinalgError,
        "rhs: expected a 1-D or 2-D",
    ),
    (
        "tri rhs readonly",
        lambda: householder_triangularise(_work(), _readonly(np.ones(4))),
        LinalgError,
        "rhs: expected a writeable",
    ),
    (
        "tri rhs nan",
        lambda: householder_triangularise(_work(), _with_nan(np.ones(4))),
        LinalgError,
        "rhs: expected finite",
    ),
    (
        "factor tau",
        lambda: householder_factor(_work(), np.empty(2), np.empty(3)),
        LinalgError,
        r"tau: expected a float64 array of shape \(3,\)",
    ),
    (
        "factor sign",
        lambda: householder_factor(_work(), np.empty(3), np.empty(4)),
        LinalgError,
        r"sign: expected a float64 array of shape \(3,\)",
    ),
    (
        "apply b rows",
        lambda: householder_apply_qt(_work(), np.zeros(3), np.ones(3), np.ones(5)),
        LinalgError,
        "b: expected 4 rows",
    ),
    (
        "upper not square",
        lambda: solve_upper_triangular(np.ones((3, 2)), np.ones(3)),
        LinalgError,
        "R: expected a square",
    ),
    (
        "lower not square",
        lambda: solve_lower_triangular(np.ones((2, 3)), np.ones(2)),
        LinalgError,
        "L: expected a square",
    ),
    (
        "upper b shape",
        lambda: solve_upper_triangular(np.eye(3), np.ones(2)),
        LinalgError,
        r"b: expected shape \(3,\)",
    ),
    (
        "upper b nan",
        lambda: solve_upper_triangular(np.eye(2), [1.0, np.nan]),
        LinalgError,
        "b: expected finite",
    ),
    (
        "upper R nan",
        lambda: solve_upper_triangular(_with_nan(np.eye(2)), np.ones(2)),
        LinalgError,
        "R: expected finite",
    ),
    (
        "upper singular",
        lambda: solve_upper_triangular(np.diag([1.0, 0.0, 2.0]), np.ones(3)),
        SingularMatrixError,
        r"R: expected a non-zero diagonal, got zeros at positions \[1\]",
    ),
    (
        "lower singular",
        lambda: solve_lower_triangular(np.diag([0.0, 1.0]), np.ones(2)),
        SingularMatrixError,
        r"L: .*positions \[0\]",
    ),
    (
        "rank scale zero",
        lambda: rank_deficient_columns(np.eye(2), 0.0),
        LinalgError,
        "scale: expected a finite positive",
    ),
    (
        "rank scale nan",
        lambda: rank_deficient_columns(np.eye(2), np.nan),
        LinalgError,
        "scale: expected a finite positive",
    ),
    (
        "rank rtol negative",
        lambda: rank_deficient_columns(np.eye(2), 1.0, rtol=-1.0),
        LinalgError,
        "rtol: expected a finite non-negative",
    ),
]


@pytest.mark.parametrize("call, error, message", [c[1:] for c in BAD_CALLS], ids=[c[0] for c in BAD_CALLS])
def test_bad_arguments(call, error, message):
    with pytest.raises(error, match=message):
        call()


def test_errors_are_value_errors():
    assert issubclass(LinalgError, ValueError)
    assert issubclass(SingularMatrixError, LinalgError)
