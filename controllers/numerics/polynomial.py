"""Polynomials in the backward shift operator ``z^-1`` (paper 002, eqs 1-2).

A polynomial ``P(z^-1) = p0 + p1 z^-1 + ... + pn z^-n`` is stored as its coefficient sequence
``[p0, p1, ..., pn]``, lowest power of ``z^-1`` first. A pure delay of ``k`` samples is carried by
``k`` leading zeros: ``B = z^-1 + 0.5 z^-2`` is ``[0, 1, 0.5]``.

This is deliberately small: construction, degree, arithmetic (``+``, ``-``, ``*``), evaluation,
shifting, truncated power-series division, filtering of a signal, and the roots in the ``z``-plane
with a stability test. No symbolic algebra.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Union

import numpy as np

from modelgen.errors import GpcgenError

__all__ = ["PolynomialError", "Polynomial", "DELTA", "ONE", "ROOT_MARGIN", "as_polynomial"]


class PolynomialError(GpcgenError, ValueError):
    """A polynomial argument is malformed (empty, non-finite, not monic where it must be, ...)."""


ROOT_MARGIN = 1e-6
"""Roots closer than this to a stability circle count as on it (see :meth:`Polynomial.is_stable`)."""

PolynomialLike = Union["Polynomial", Sequence[float], np.ndarray, float, int]


class Polynomial:
    """A polynomial in ``z^-1`` with real coefficients.

    Parameters
    ----------
    coefficients : array_like, shape (n + 1,)
        ``[p0, p1, ..., pn]`` of ``p0 + p1 z^-1 + ... + pn z^-n``. A scalar is a constant. Trailing
        zeros are dropped (``[1, 2, 0]`` is ``1 + 2 z^-1``); at least one coefficient is kept, so
        the zero polynomial is ``[0]``.
    name : str, optional
        How the polynomial is called in error messages.

    Raises
    ------
    PolynomialError
        If the coefficients are empty, not one-dimensional, or not finite.

    Examples
    --------
    >>> A = Polynomial([1, -1.5, 0.7])
    >>> A.degree
    2
    >>> (A * Polynomial([1, -1])).coefficients
    array([ 1. , -2.5,  2.2, -0.7])
    """

    __slots__ = ("_c",)

    def __init__(self, coefficients: PolynomialLike, name: str = "polynomial") -> None:
        if isinstance(coefficients, Polynomial):
            c = coefficients._c.copy()
        else:
            c = np.array(coefficients, dtype=float, ndmin=1)
        if c.ndim != 1:
            raise PolynomialError(
                f"{name}: expected a one-dimensional coefficient sequence, got shape {c.shape}"
            )
        if c.size == 0:
            raise PolynomialError(f"{name}: expected at least one coefficient, got none")
        if not np.all(np.isfinite(c)):
            raise PolynomialError(f"{name}: coefficients must be finite, got {c.tolist()}")
        nz = np.flatnonzero(c)
        c = c[: nz[-1] + 1] if nz.size else c[:1] * 0.0
        c.setflags(write=False)
        self._c = c

    # -- basic properties -----------------------------------------------------------------------

    @property
    def coefficients(self) -> np.ndarray:
        """Coefficients ``[p0, ..., pn]``, shape (degree + 1,), read-only."""
        return self._c

    @property
    def degree(self) -> int:
        """Highest power of ``z^-1`` with a non-zero coefficient (0 for constants and for zero)."""
        return self._c.size - 1

    @property
    def is_zero(self) -> bool:
        """True for the zero polynomial."""
        return self._c.size == 1 and self._c[0] == 0.0

    @property
    def is_monic(self) -> bool:
        """True when ``p0 == 1`` (the form of ``A``, ``C``, ``D``, ``F`` in eqs 1-2)."""
        return self._c[0] == 1.0

    @property
    def leading_zeros(self) -> int:
        """Number of leading zero coefficients: the pure delay carried by the polynomial."""
        nz = np.flatnonzero(self._c)
        return int(nz[0]) if nz.size else self._c.size

    def padded(self, n: int) -> np.ndarray:
        """Coefficients zero-padded (never truncated) to length ``n + 1``, shape (n + 1,)."""
        if n < self.degree:
            raise PolynomialError(
                f"padded: n must be at least the degree {self.degree}, got {n}"
            )
        out = np.zeros(n + 1)
        out[: self._c.size] = self._c
        return out

    # -- arithmetic ------------------------------------------------------------------------------

    def __add__(self, other: PolynomialLike) -> "Polynomial":
        o = as_polynomial(other, "right operand")
        n = max(self.degree, o.degree)
        return Polynomial(self.padded(n) + o.padded(n))

    __radd__ = __add__

    def __neg__(self) -> "Polynomial":
        return Polynomial(-self._c)

    def __sub__(self, other: PolynomialLike) -> "Polynomial":
        return self + (-as_polynomial(other, "right operand"))

    def __rsub__(self, other: PolynomialLike) -> "Polynomial":
        return as_polynomial(other, "left operand") - self

    def __mul__(self, other: PolynomialLike) -> "Polynomial":
        o = as_polynomial(other, "right operand")
        return Polynomial(np.convolve(self._c, o._c))

    __rmul__ = __mul__

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Polynomial):
            return NotImplemented
        return self._c.shape == other._c.shape and bool(np.all(self._c == other._c))

    def __hash__(self) -> int:
        return hash(self._c.tobytes())

    def __repr__(self) -> str:
        return f"Polynomial({self._c.tolist()})"

    def shift(self, k: int) -> "Polynomial":
        """``z^-k P``: the polynomial delayed by ``k >= 0`` samples (``k`` leading zeros added)."""
        k = _non_negative_int(k, "shift")
        return Polynomial(np.concatenate([np.zeros(k), self._c]))

    def allclose(self, other: PolynomialLike, rtol: float = 1e-12, atol: float = 0.0) -> bool:
        """Coefficient-wise ``|p - q| <= atol + rtol |q|`` after padding to a common degree."""
        o = as_polynomial(other, "other")
        n = max(self.degree, o.degree)
        return bool(np.allclose(self.padded(n), o.padded(n), rtol=rtol, atol=atol))

    # -- evaluation and signals ------------------------------------------------------------------

    def __call__(self, q: complex | np.ndarray) -> complex | np.ndarray:
        """Evaluate ``P`` at ``z^-1 = q`` (scalar or array, real or complex): ``sum_i p_i q^i``."""
        q = np.asarray(q)
        return np.polyval(self._c[::-1], q)

    def at_z(self, z: complex | np.ndarray) -> complex | np.ndarray:
        """Evaluate ``P(z^-1)`` at a point ``z`` of the ``z``-plane (for frequency responses)."""
        return self(1.0 / np.asarray(z, dtype=complex))

    def series(self, divisor: PolynomialLike, n_terms: int) -> np.ndarray:
        """First ``n_terms`` coefficients of the power series ``P / Q`` in ``z^-1``.

        Parameters
        ----------
        divisor : Polynomial or array_like
            ``Q`` with ``q0 != 0``.
        n_terms : int
            Number of coefficients returned (powers ``z^0 ... z^-(n_terms-1)``).

        Returns
        -------
        numpy.ndarray, shape (n_terms,)
            ``h`` with ``P = Q * (h0 + h1 z^-1 + ...)`` up to ``z^-(n_terms-1)``: for ``P = B``,
            ``Q = A`` it is the impulse response of ``B / A``.
        """
        q = as_polynomial(divisor, "divisor")
        n_terms = _non_negative_int(n_terms, "n_terms")
        if q._c[0] == 0.0:
            raise PolynomialError(
                f"divisor: the z^0 coefficient must be non-zero for a causal series, got {q!r}"
            )
        p = self.padded(max(self.degree, n_terms))
        h = np.zeros(n_terms)
        qc = q._c
        for i in range(n_terms):
            m = min(i, qc.size - 1)
            acc = p[i] - np.dot(qc[1 : m + 1], h[i - 1 :: -1][:m]) if m else p[i]
            h[i] = acc / qc[0]
        return h

    def filter(self, x: Sequence[float] | np.ndarray) -> np.ndarray:
        """``P(z^-1) x``: ``out[t] = sum_i p_i x[t - i]``, with ``x`` zero before its first sample.

        Parameters
        ----------
        x : array_like, shape (T,)

        Returns
        -------
        numpy.ndarray, shape (T,)
        """
        x = np.asarray(x, dtype=float)
        if x.ndim != 1:
            raise PolynomialError(f"filter: expected a one-dimensional signal, got shape {x.shape}")
        return np.convolve(self._c, x)[: x.size]

    def inverse_filter(self, x: Sequence[float] | np.ndarray) -> np.ndarray:
        """``x / P(z^-1)``: solve ``P out = x`` forwards, ``out`` zero before its first sample.

        Requires ``p0 != 0``. Stable only when :meth:`is_stable` holds.
        """
        x = np.asarray(x, dtype=float)
        if x.ndim != 1:
            raise PolynomialError(
                f"inverse_filter: expected a one-dimensional signal, got shape {x.shape}"
            )
        if self._c[0] == 0.0:
            raise PolynomialError(f"inverse_filter: needs a non-zero z^0 coefficient, got {self!r}")
        c = self._c
        out = np.zeros_like(x)
        for t in range(x.size):
            m = min(t, c.size - 1)
            acc = x[t] - (np.dot(c[1 : m + 1], out[t - 1 :: -1][:m]) if m else 0.0)
            out[t] = acc / c[0]
        return out

    # -- roots and stability ---------------------------------------------------------------------

    def roots(self) -> np.ndarray:
        """Roots in the ``z``-plane: the zeros of ``z^n P(z^-1) = p0 z^n + p1 z^(n-1) + ... + pn``.

        Leading zero coefficients (delays) are ignored. Returns shape (number of roots,), complex.
        """
        c = self._c[self.leading_zeros :]
        if c.size <= 1:
            return np.zeros(0, dtype=complex)
        return np.roots(c).astype(complex)

    def spectral_radius(self) -> float:
        """Largest root modulus (0 for a constant)."""
        r = self.roots()
        return float(np.max(np.abs(r))) if r.size else 0.0

    def is_stable(self, radius: float = 1.0, margin: float = ROOT_MARGIN) -> bool:
        """True when every root lies strictly inside the circle: ``|z| < radius - margin``.

        For a denominator (``A``, ``C``, ``D``) this is asymptotic stability of ``1/P``. The margin
        keeps a root that is on the circle in exact arithmetic (``Delta``, ``1 - 1.9 z^-1 + 0.9 z^-2``)
        from being computed just inside it: a root of multiplicity ``m`` is only accurate to about
        ``eps^(1/m)``.
        """
        return bool(self.spectral_radius() < radius - margin)


DELTA = Polynomial([1.0, -1.0])
"""The differencing operator ``Delta = 1 - z^-1`` (the default load-disturbance model ``F``)."""

ONE = Polynomial([1.0])
"""The constant polynomial 1."""


def as_polynomial(value: PolynomialLike, name: str = "polynomial") -> Polynomial:
    """Return ``value`` as a :class:`Polynomial` (a no-op for a Polynomial), naming it in errors."""
    if isinstance(value, Polynomial):
        return value
    return Polynomial(value, name=name)


def _non_negative_int(value: object, name: str) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise PolynomialError(f"{name}: expected a non-negative integer, got {value!r}")
    if value < 0:
        raise PolynomialError(f"{name}: expected a non-negative integer, got {value}")
    return int(value)
