"""Polynomials in z^-1 against independent references (numpy sums, scipy.signal.lfilter)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.signal import lfilter

from controllers.numerics.polynomial import DELTA, ONE, Polynomial, PolynomialError, as_polynomial

# Tolerances, one per comparison kind: atol + rtol * |ref|, or a rounding bound built in the test.
EPS = np.finfo(float).eps
EXACT_RTOL, EXACT_ATOL = 1e-13, 1e-13  # exact binary fractions, a few roundings at most
# Rounding bounds: a sum of n products is off by at most n eps times the sum of the products'
# magnitudes (Higham, gamma_n); Horner's rule by 2 n eps sum |c_i| |q|^i; the references here add
# their own n eps. So K_SUM = 4 covers code and reference; measured at most 0.69 of n eps sum (over
# 20000 random cases), a factor 6 under the bound.
K_SUM = 4.0
# Rebuilding a polynomial from its computed roots (companion eigenvalues, then the product):
# |rebuilt - p| <= K_ROOTS * eps * degree * prod(1 + |r_i|); measured up to 1.9 (20000 cases).
K_ROOTS = 20.0
# Recursive filters against lfilter: measured 2.2e-16 at outputs of magnitude 4 (inverse filter),
# 5.6e-17 at magnitude 1 (series); 1e-14 of the largest output is within two orders of both.
RECURSIVE_RTOL = 1e-14


def magnitude(c, q):
    """sum |c_i| |q|^i: the condition of evaluating sum c_i q^i, times the value."""
    return float(sum(abs(ci) * abs(q) ** i for i, ci in enumerate(c)))


def within_rounding(x, ref, bound) -> bool:
    """|x - ref| <= bound elementwise (bound already holds the eps factor)."""
    x, ref = np.asarray(x), np.asarray(ref)
    return x.shape == ref.shape and bool(np.all(np.abs(x - ref) <= bound))

coeff = st.floats(min_value=-3.0, max_value=3.0, allow_nan=False, allow_infinity=False)
coeffs = st.lists(coeff, min_size=1, max_size=6)


def close(x, ref, rtol=EXACT_RTOL, atol=EXACT_ATOL):
    x, ref = np.asarray(x), np.asarray(ref)
    return x.shape == ref.shape and bool(np.all(np.abs(x - ref) <= atol + rtol * np.abs(ref)))


def test_construction_trims_trailing_zeros_and_keeps_leading_ones():
    p = Polynomial([0.0, 1.0, 0.5, 0.0, 0.0])
    assert p.degree == 2
    assert p.leading_zeros == 1
    assert p.coefficients.tolist() == [0.0, 1.0, 0.5]
    assert Polynomial([0.0, 0.0]).is_zero
    assert Polynomial(3.0).degree == 0
    assert Polynomial([1, -1]) == DELTA
    assert as_polynomial(DELTA) is DELTA


@pytest.mark.parametrize(
    "bad, match",
    [([], "at least one"), ([[1.0, 2.0]], "one-dimensional"), ([1.0, np.nan], "finite"), ([np.inf], "finite")],
)
def test_bad_coefficients_are_errors(bad, match):
    with pytest.raises(PolynomialError, match=match):
        Polynomial(bad)
    assert issubclass(PolynomialError, ValueError)


def test_coefficients_are_read_only():
    p = Polynomial([1.0, 2.0])
    with pytest.raises(ValueError):
        p.coefficients[0] = 5.0


@settings(max_examples=60, deadline=None)
@given(coeffs, coeffs)
def test_product_is_the_convolution_sum(a, b):
    p = Polynomial(a) * Polynomial(b)
    n = len(a) + len(b) - 1
    ref = np.zeros(n)
    for i, ai in enumerate(a):  # element by element: sum_i a_i b_(k-i)
        for j, bj in enumerate(b):
            ref[i + j] += ai * bj
    nz = np.flatnonzero(ref)
    bound = K_SUM * min(len(a), len(b)) * EPS * np.convolve(np.abs(a), np.abs(b))
    ref = ref[: nz[-1] + 1] if nz.size else ref[:1] * 0
    assert within_rounding(p.coefficients, ref, bound[: ref.size])


@settings(max_examples=60, deadline=None)
@given(coeffs, coeffs, st.floats(min_value=-1.5, max_value=1.5))
def test_sum_difference_and_evaluation(a, b, q):
    pa, pb = Polynomial(a), Polynomial(b)
    ref_a = sum(c * q**i for i, c in enumerate(a))
    ref_b = sum(c * q**i for i, c in enumerate(b))
    na, nb, ma, mb = len(a), len(b), magnitude(a, q), magnitude(b, q)
    assert within_rounding(pa(q), ref_a, K_SUM * na * EPS * ma)
    assert within_rounding((pa + pb)(q), ref_a + ref_b, K_SUM * max(na, nb) * EPS * (ma + mb))
    assert within_rounding((pa - pb)(q), ref_a - ref_b, K_SUM * max(na, nb) * EPS * (ma + mb))
    assert within_rounding((pa * pb)(q), ref_a * ref_b, K_SUM * (na + nb) * EPS * ma * mb)


def test_evaluation_in_the_z_plane():
    A = Polynomial([1.0, -1.5, 0.7])
    z = 0.3 + 0.8j
    assert close(A.at_z(z), 1.0 - 1.5 / z + 0.7 / z**2)


def test_shift_adds_a_delay():
    B = Polynomial([0.0, 1.0, 0.5]).shift(2)
    assert B.coefficients.tolist() == [0.0, 0.0, 0.0, 1.0, 0.5]
    assert B.leading_zeros == 3
    with pytest.raises(PolynomialError, match="non-negative integer"):
        B.shift(-1)


@pytest.mark.parametrize("seed", range(5))
def test_filter_and_inverse_filter_match_lfilter(seed):
    rng = np.random.default_rng(seed)
    x = rng.standard_normal(40)
    num = Polynomial(rng.standard_normal(4))
    den = Polynomial(np.concatenate([[1.0], 0.3 * rng.standard_normal(3)]))
    fir_bound = K_SUM * num.coefficients.size * EPS * np.convolve(np.abs(num.coefficients), np.abs(x))[: x.size]
    assert within_rounding(num.filter(x), lfilter(num.coefficients, [1.0], x), fir_bound)
    ref = lfilter([1.0], den.coefficients, x)
    assert within_rounding(den.inverse_filter(x), ref, RECURSIVE_RTOL * np.abs(ref).max())


@pytest.mark.parametrize("seed", range(5))
def test_series_is_the_impulse_response(seed):
    rng = np.random.default_rng(seed)
    num = Polynomial(rng.standard_normal(3))
    den = Polynomial(np.concatenate([[2.0], 0.4 * rng.standard_normal(2)]))
    impulse = np.zeros(25)
    impulse[0] = 1.0
    ref = lfilter(num.coefficients, den.coefficients, impulse)
    assert within_rounding(num.series(den, 25), ref, RECURSIVE_RTOL * np.abs(ref).max())


def test_series_needs_a_causal_divisor():
    with pytest.raises(PolynomialError, match="z\\^0 coefficient"):
        ONE.series(Polynomial([0.0, 1.0]), 3)


def test_roots_and_stability():
    load = Polynomial([1.0, -1.9, 0.9])  # (1 - z^-1)(1 - 0.9 z^-1)
    r = np.sort(load.roots().real)
    # a simple root moves by eps sum |c_k| |r|^(n-k) / |p'(r)| under a relative backward error eps
    # of the coefficients (np.roots: a backward-stable eigensolver, constant 4); measured 5.6e-16
    # against bounds of 3.4e-14 and 3.8e-14 (the roots are 0.1 apart, so |p'| = 0.1)
    exact = np.array([0.9, 1.0])
    cond = [sum(abs(c) * z ** (2 - k) for k, c in enumerate([1.0, -1.9, 0.9])) / abs(2 * z - 1.9) for z in exact]
    assert within_rounding(r, exact, 4.0 * EPS * np.array(cond))
    assert not load.is_stable()
    assert not DELTA.is_stable()
    assert Polynomial([1.0, -0.9]).is_stable()
    assert Polynomial([1.0, -1.5, 0.7]).is_stable()  # |z|^2 = 0.7
    assert not Polynomial([1.0, -1.5, 0.7]).is_stable(radius=0.8)
    assert ONE.is_stable() and ONE.roots().size == 0
    # a delay (leading zeros) is not a root
    assert Polynomial([0.0, 1.0, 0.5]).roots().size == 1


@settings(max_examples=40, deadline=None)
@given(st.lists(coeff, min_size=2, max_size=6))
def test_roots_rebuild_the_polynomial(c):
    # Vieta: P(z^-1) = p0 prod_i (1 - r_i z^-1); the product is formed by numpy.poly, not np.roots.
    p = Polynomial([1.0] + c)
    rebuilt = np.real(np.poly(p.roots())) if p.degree else np.ones(1)
    bound = K_ROOTS * EPS * max(p.degree, 1) * float(np.prod(1.0 + np.abs(p.roots())))
    assert np.all(np.abs(rebuilt - p.coefficients) <= bound), np.abs(rebuilt - p.coefficients).max() / bound
