"""The estimators of paper 002 built on the recursive least-squares core of :mod:`controllers.adaptive.rls`.

* :class:`FilteredData` -- the data filter ``L`` (differencing, a known ``D``) with its memory;
* :class:`ProcessIdentifier` -- stage one: ``A`` and ``B`` of ``A y = B u(t-k) + r`` (eq 1) from
  filtered data;
* :class:`ResidualModel` -- stage two: an AR model of the filtered residual (case 3);
* :class:`ExtendedLeastSquares` -- recursive extended least squares for the noise polynomial
  ``C`` of the CARIMA model, the estimator of the classical GPC baseline.

Sign conventions and the regressor: :mod:`controllers.adaptive.rls`.
"""

from __future__ import annotations


import numpy as np

from controllers.adaptive.rls import (
    IdentificationError,
    RecursiveLeastSquares,
    StableRegionProjection,
    _count,
    _finite_float,
)
from controllers.numerics.polynomial import DELTA, Polynomial, as_polynomial

__all__ = ["FilteredData", "ProcessIdentifier", "ResidualModel", "ExtendedLeastSquares"]


class FilteredData:
    """Histories of the filtered output ``yf = L y`` and input ``uf = L u`` (``L``: data filter).

    ``push(y(t), u(t-1))`` is called once per sample with the new measurement and the input that
    was applied over the previous interval. Values before the first sample are zero.

    Parameters
    ----------
    data_filter : Polynomial or array_like
        ``L``; default ``Delta`` (differenced data, paper: identification "on differenced data").
    depth : int
        Number of past filtered samples kept (at least the longest regressor lag).
    """

    def __init__(self, data_filter: Polynomial | np.ndarray = DELTA, depth: int = 32) -> None:
        self.L = as_polynomial(data_filter, "data_filter")
        if self.L.coefficients[0] == 0.0:
            raise IdentificationError(f"data_filter: needs a non-zero z^0 coefficient, got {self.L!r}")
        if isinstance(depth, bool) or not isinstance(depth, (int, np.integer)) or depth < 1:
            raise IdentificationError(f"depth: expected a positive integer, got {depth!r}")
        self.depth = int(depth)
        m = self.L.degree + 1
        self._y_raw = np.zeros(m)  # y(t), y(t-1), ...
        self._u_raw = np.zeros(m)  # u(t-1), u(t-2), ...
        self._yf = np.zeros(self.depth + 1)  # yf(t), yf(t-1), ...
        self._uf = np.zeros(self.depth + 1)  # uf(t-1), uf(t-2), ...
        self.samples = 0

    def push(self, y: float, u_prev: float) -> None:
        """Append ``y(t)`` and ``u(t-1)``."""
        y = _finite_float(y, "y")
        u_prev = _finite_float(u_prev, "u_prev")
        self._y_raw = np.roll(self._y_raw, 1)
        self._y_raw[0] = y
        self._u_raw = np.roll(self._u_raw, 1)
        self._u_raw[0] = u_prev
        c = self.L.coefficients
        self._yf = np.roll(self._yf, 1)
        self._yf[0] = float(c @ self._y_raw)
        self._uf = np.roll(self._uf, 1)
        self._uf[0] = float(c @ self._u_raw)
        self.samples += 1

    def yf(self, lag: int) -> float:
        """``yf(t - lag)`` for ``0 <= lag <= depth``."""
        return float(self._yf[lag])

    def uf(self, lag: int) -> float:
        """``uf(t - lag)`` for ``1 <= lag <= depth + 1``."""
        return float(self._uf[lag - 1])

    def ready(self, max_y_lag: int, max_u_lag: int) -> bool:
        """True once the lags needed refer to real samples, filter memory included."""
        warm = self.L.degree
        return self.samples > max(max_y_lag, max_u_lag - 1) + warm

    def regressor(self, na: int, nb: int, delay: int) -> np.ndarray:
        """``[-yf(t-1) ... -yf(t-na), uf(t-k-1) ... uf(t-k-nb)]``, shape (na + nb,)."""
        ys = [-self._yf[i] for i in range(1, na + 1)]
        us = [self._uf[delay + j - 1] for j in range(1, nb + 1)]
        return np.array(ys + us, dtype=float)

    def equation_error(self, A: Polynomial, B: Polynomial) -> float:
        """``A yf(t) - B uf(t)`` with ``B`` strictly proper and carrying the delay: ``F r(t)``.

        With ``L = F`` this is the filtered residual of eq (1), ``F r = A F y - B F u(t-k)``.
        """
        a = A.coefficients
        b = B.coefficients
        if b[0] != 0.0:
            raise IdentificationError(f"B: must be strictly proper (b0 = 0), got {B!r}")
        if A.degree > self.depth or B.degree > self.depth + 1:
            raise IdentificationError(
                f"equation_error: polynomial degrees (A {A.degree}, B {B.degree}) exceed the "
                f"kept history depth {self.depth}"
            )
        return float(a @ self._yf[: a.size] - b[1:] @ self._uf[: b.size - 1])


class ProcessIdentifier:
    """Stage one: recursive estimation of ``A`` and ``B`` in ``A y = B u(t-k) + r`` (eq 1).

    Parameters
    ----------
    na, nb : int
        Numbers of ``A`` and ``B`` parameters (paper examples: "2A and 2B parameters").
    delay : int
        Known pure delay ``k >= 0`` in samples (beyond the one sample of a strictly proper ``B``).
    data_filter : Polynomial or array_like
        Filter ``L`` applied to ``y`` and ``u`` before estimation; default ``Delta``. Pass
        ``Delta * D`` when ``D`` is known.
    theta0 : array_like, shape (na + nb,), optional
        Initial ``[a1 .. a_na, b1 .. b_nb]`` (paper: ``theta(0) = [0; 0; 1; 0]``).
    forgetting, P0, **robustness
        As in :class:`RecursiveLeastSquares` (paper: ``P(0) = I``).
    """

    def __init__(
        self,
        na: int,
        nb: int,
        delay: int = 0,
        *,
        data_filter: Polynomial | np.ndarray = DELTA,
        theta0: np.ndarray | None = None,
        forgetting: float = 1.0,
        P0: float | np.ndarray = 1.0,
        **robustness: object,
    ) -> None:
        self.na = _count(na, "na", minimum=0)
        self.nb = _count(nb, "nb", minimum=1)
        self.delay = _count(delay, "delay", minimum=0)
        self.data = FilteredData(data_filter, depth=max(self.na, self.delay + self.nb) + 1)
        self.rls = RecursiveLeastSquares(
            self.na + self.nb, forgetting, P0, theta0=theta0, **robustness
        )
        self.residual = 0.0

    @property
    def theta(self) -> np.ndarray:
        """``[a1 .. a_na, b1 .. b_nb]``, shape (na + nb,)."""
        return self.rls.theta

    @property
    def A(self) -> Polynomial:
        """Estimated ``A = 1 + a1 z^-1 + ...``."""
        return Polynomial(np.concatenate([[1.0], self.theta[: self.na]]), "A")

    @property
    def B(self) -> Polynomial:
        """Estimated ``B = b1 z^-1 + ...`` (without the extra delay ``k``)."""
        return Polynomial(np.concatenate([[0.0], self.theta[self.na :]]), "B")

    def update(self, y: float, u_prev: float) -> bool:
        """Take ``y(t)`` and ``u(t-1)``; update the estimate when the regressor is complete.

        After the call :attr:`residual` is the a-posteriori filtered residual
        ``A yf(t) - B uf(t-k)`` with the new estimate (the input of stage two).

        Returns
        -------
        bool
            Whether an estimator update was attempted this sample.
        """
        self.data.push(y, u_prev)
        updated = False
        if self.data.ready(self.na, self.delay + self.nb):
            phi = self.data.regressor(self.na, self.nb, self.delay)
            self.rls.update(phi, self.data.yf(0))
            updated = True
        self.residual = self.data.equation_error(self.A, self.B.shift(self.delay))
        return updated


class ResidualModel:
    """Stage two: AR model ``F_r(z^-1) w(t) = eps(t)`` of the filtered residual ``w = F r``.

    ``w(t) = -f1 w(t-1) - ... - f_nr w(t-nr) + eps(t)`` estimated by RLS with
    ``theta = [f1 .. f_nr]`` (paper's load example: "10 AR parameters", initial zero, ``P(0) = I``).

    Parameters
    ----------
    order : int
        ``nr >= 1``.
    theta0, forgetting, P0, **robustness
        As in :class:`RecursiveLeastSquares`.
    """

    def __init__(
        self,
        order: int,
        *,
        theta0: np.ndarray | None = None,
        forgetting: float = 1.0,
        P0: float | np.ndarray = 1.0,
        **robustness: object,
    ) -> None:
        self.order = _count(order, "order", minimum=1)
        self.rls = RecursiveLeastSquares(self.order, forgetting, P0, theta0=theta0, **robustness)
        self._w = np.zeros(self.order)  # w(t-1) ... w(t-nr)
        self.samples = 0

    # the estimate accessors of every estimator here have one shape (theta from the RLS core, a monic
    # polynomial built from it); each names its own polynomials, so they are written out, not shared
    @property
    def theta(self) -> np.ndarray:
        return self.rls.theta

    @property
    def Fr(self) -> Polynomial:
        """``F_r = 1 + f1 z^-1 + ... + f_nr z^-nr``."""
        return Polynomial(np.concatenate([[1.0], self.theta]), "F_r")

    def update(self, w: float) -> np.ndarray:
        """Take ``w(t)``; update once ``nr`` past values exist. Returns ``theta``."""
        w = _finite_float(w, "w")
        if self.samples >= self.order:
            self.rls.update(-self._w, w)
        self._w = np.roll(self._w, 1)
        self._w[0] = w
        self.samples += 1
        return self.theta


class ExtendedLeastSquares:
    """Recursive extended least squares for the CARIMA model ``A Delta y = B Delta u + C e``.

    Pseudo-linear regression (Clarke, Mohtadi & Tuffs 1987): the unmeasured ``e(t-i)`` in the
    regressor are replaced by the a-posteriori residuals ``eps(t-i) = yf(t-i) - phi^T theta(t-i)``.

    * ``A`` and ``B`` given: only ``C = 1 + c1 z^-1 + ... + c_nc z^-nc`` is estimated, from the
      equation error ``z(t) = A yf(t) - B uf(t)``, regressor ``[eps(t-1) .. eps(t-nc)]``.
    * ``A``, ``B`` not given: ``theta = [a, b, c]`` with regressor
      ``[-yf(t-1)..-yf(t-na), uf(t-k-1)..uf(t-k-nb), eps(t-1)..eps(t-nc)]``.

    The ``C`` estimate is kept inside ``|z| <= c_radius`` by :class:`StableRegionProjection` (it is
    used as the ``T`` filter of GPC, which must be stable).

    Parameters
    ----------
    nc : int
        Number of ``C`` parameters.
    A, B : Polynomial or array_like, optional
        Known process polynomials (``B`` strictly proper, carrying the delay). Give both or none.
    na, nb, delay : int
        Structure when ``A``, ``B`` are estimated.
    data_filter : Polynomial
        Default ``Delta`` (the CARIMA increment).
    c_radius : float
        Root radius bound of ``C``.
    theta0, forgetting, P0, **robustness
        As in :class:`RecursiveLeastSquares`; a user ``projection`` is applied after the ``C`` one.
    """

    def __init__(
        self,
        nc: int,
        *,
        A: Polynomial | np.ndarray | None = None,
        B: Polynomial | np.ndarray | None = None,
        na: int = 0,
        nb: int = 0,
        delay: int = 0,
        data_filter: Polynomial | np.ndarray = DELTA,
        c_radius: float = 0.99,
        theta0: np.ndarray | None = None,
        forgetting: float = 1.0,
        P0: float | np.ndarray = 1.0,
        **robustness: object,
    ) -> None:
        self.nc = _count(nc, "nc", minimum=1)
        if (A is None) != (B is None):
            raise IdentificationError("A, B: give both known polynomials or neither")
        self.known = A is not None
        if self.known:
            self.A_known = as_polynomial(A, "A")
            self.B_known = as_polynomial(B, "B")
            if not self.A_known.is_monic:
                raise IdentificationError(f"A: must be monic (a0 = 1), got {self.A_known!r}")
            if self.B_known.coefficients[0] != 0.0:
                raise IdentificationError(f"B: must be strictly proper (b0 = 0), got {self.B_known!r}")
            self.na, self.nb, self.delay = 0, 0, 0
            depth = max(self.A_known.degree, self.B_known.degree) + 1
        else:
            self.na = _count(na, "na", minimum=0)
            self.nb = _count(nb, "nb", minimum=1)
            self.delay = _count(delay, "delay", minimum=0)
            depth = max(self.na, self.delay + self.nb) + 1
        self.data = FilteredData(data_filter, depth=depth)
        n_ab = self.na + self.nb
        c_proj = StableRegionProjection(slice(n_ab, n_ab + self.nc), c_radius)
        user = robustness.pop("projection", None)
        if user is not None and not callable(user):
            raise IdentificationError(f"projection: expected a callable or None, got {user!r}")

        def projection(theta: np.ndarray) -> np.ndarray:
            theta = c_proj(theta)
            return user(theta) if user is not None else theta

        self.rls = RecursiveLeastSquares(
            n_ab + self.nc, forgetting, P0, theta0=theta0, projection=projection, **robustness
        )
        self._eps = np.zeros(self.nc)  # eps(t-1) ... eps(t-nc)
        self.residual = 0.0

    @property
    def theta(self) -> np.ndarray:
        return self.rls.theta

    @property
    def A(self) -> Polynomial:
        if self.known:
            return self.A_known
        return Polynomial(np.concatenate([[1.0], self.theta[: self.na]]), "A")

    @property
    def B(self) -> Polynomial:
        """``B`` including the delay (strictly proper)."""
        if self.known:
            return self.B_known
        return Polynomial(np.concatenate([[0.0], self.theta[self.na : self.na + self.nb]]), "B").shift(
            self.delay
        )

    @property
    def C(self) -> Polynomial:
        """Estimated ``C = 1 + c1 z^-1 + ...``."""
        return Polynomial(np.concatenate([[1.0], self.theta[self.na + self.nb :]]), "C")

    def update(self, y: float, u_prev: float) -> bool:
        """Take ``y(t)`` and ``u(t-1)``; update when the regressor is complete."""
        self.data.push(y, u_prev)
        if self.known:
            ready = self.data.ready(self.A_known.degree, self.B_known.degree)
        else:
            ready = self.data.ready(self.na, self.delay + self.nb)
        if not ready:
            return False
        if self.known:
            target = self.data.equation_error(self.A_known, self.B_known)
            phi = self._eps.copy()
        else:
            target = self.data.yf(0)
            phi = np.concatenate([self.data.regressor(self.na, self.nb, self.delay), self._eps])
        self.rls.update(phi, target)
        eps = target - float(phi @ self.rls.theta)  # a-posteriori residual
        self.residual = eps
        self._eps = np.roll(self._eps, 1)
        self._eps[0] = eps
        return True


