"""Recursive identification for the adaptive predictive controllers (paper 002).

Three estimators share one recursive least-squares core:

* :class:`RecursiveLeastSquares` -- RLS with the robustness measures of the "improved least
  squares" (ILS) family that paper 002 uses instead of plain RLS (its ref. 23; Shah & Cluett's
  review, ref. 20). Every measure is off by default and switched on by a keyword; with all of them
  off and ``forgetting = 1`` the estimate is the batch least-squares solution regularised by the
  prior ``P0``, and with ``forgetting < 1`` the exponentially weighted one.
* :class:`ProcessIdentifier` -- stage one: ``A`` and ``B`` of ``A y = B u(t-k) + r`` (eq 1) from
  filtered data, by default differenced (``F = Delta``, so that a constant or step-like residual
  does not bias the estimate), optionally filtered by a known ``D`` as well (paper: "If D is known
  then the data are filtered by D before passing to the ILS algorithm").
* :class:`ResidualModel` -- stage two: an AR model ``F_r (F r) = eps`` of the filtered residual
  (case 3, "residual modelling and two-stage identification").
* :class:`ExtendedLeastSquares` -- recursive extended least squares (RELS) for the noise polynomial
  ``C`` of the CARIMA model (with ``A``, ``B`` known or estimated alongside), the estimator of the
  classical GPC baseline.

Sign conventions: ``A = 1 + a1 z^-1 + ... + a_na z^-na``, ``B = b1 z^-1 + ... + b_nb z^-nb``
(``b0 = 0``), the delay ``k`` adds ``k`` more leading zeros, and the parameter vector of stage one is
``theta = [a1 ... a_na, b1 ... b_nb]`` with regressor
``phi(t) = [-yf(t-1) ... -yf(t-na), uf(t-k-1) ... uf(t-k-nb)]`` and target ``yf(t)``, where
``yf = L y``, ``uf = L u`` and ``L`` is the data filter. Past values before the first sample are
taken as zero (a plant at rest at the origin) and no update is made until every regressor entry
and the filter memory refer to real samples.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields

import numpy as np

from .polynomial import DELTA, Polynomial, as_polynomial
from modelgen.errors import GpcgenError

__all__ = [
    "IdentificationError",
    "Robustness",
    "RecursiveLeastSquares",
    "StableRegionProjection",
    "BallProjection",
    "FilteredData",
    "ProcessIdentifier",
    "ResidualModel",
    "ExtendedLeastSquares",
]


class IdentificationError(GpcgenError, ValueError):
    """An identification setting or a data sample is invalid."""


# ------------------------------------------------------------------------------------------------
# robustness measures
# ------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Robustness:
    """The switchable robustness measures of the improved least squares (ILS) family.

    All are off by default. Each is independent of the others.

    Attributes
    ----------
    normalise : bool
        Divide regressor and target by ``n(t) = max(1, ||phi(t)||_2)`` before the update, so that a
        large signal excursion cannot produce a large parameter jump; samples with
        ``||phi|| <= 1`` are used unchanged.
    dead_zone : float
        Skip the update (parameters and covariance) when the (normalised) a-priori prediction error
        satisfies ``|e| <= dead_zone``: small errors are attributed to noise, and no information is
        discounted while the loop is quiet. 0 switches it off.
    trace_max : float or None
        Bounded covariance for forgetting (no windup): the division by the forgetting factor is
        skipped whenever it would lift ``trace(P)`` above ``trace_max``. Under a non-exciting
        (e.g. constant) regressor plain forgetting makes ``P`` grow like ``forgetting^-t`` in the
        unexcited directions; with the bound, ``trace(P) <= max(trace_max, trace(P0))``.
    reset_below : float or None
        Covariance resetting: when ``trace(P)`` falls below this value, reset ``P`` to
        ``reset_to * I`` (keeps the estimator alert to parameter changes without forgetting).
    reset_every : int or None
        Periodic covariance resetting every ``reset_every`` updates.
    reset_to : float or None
        Diagonal value of the covariance after a reset; default: the initial ``P0``.
    projection : callable or None
        ``theta -> theta``: map the updated estimate onto an admissible region, e.g.
        :class:`StableRegionProjection` (the poles of ``A`` inside a circle) or
        :class:`BallProjection` (a ball around a nominal model, paper: "ensure that theta(t) stays
        in a stable region around theta0").
    """

    normalise: bool = False
    dead_zone: float = 0.0
    trace_max: float | None = None
    reset_below: float | None = None
    reset_every: int | None = None
    reset_to: float | None = None
    projection: Callable[[np.ndarray], np.ndarray] | None = None

    @classmethod
    def from_options(cls, options: Mapping[str, object]) -> "Robustness":
        """Build from keyword options; an unknown key is an error naming the known ones."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(options) - known)
        if unknown:
            raise IdentificationError(
                f"unknown robustness option(s) {unknown}; expected some of {sorted(known)}"
            )
        rob = cls(**options)  # type: ignore[arg-type]
        rob.validate()
        return rob

    def validate(self) -> None:
        if not isinstance(self.normalise, (bool, np.bool_)):
            raise IdentificationError(f"normalise: expected a bool, got {self.normalise!r}")
        _check_non_negative(self.dead_zone, "dead_zone")
        for name in ("trace_max", "reset_below", "reset_to"):
            v = getattr(self, name)
            if v is not None:
                _check_positive(v, name)
        if self.reset_every is not None and (
            isinstance(self.reset_every, bool)
            or not isinstance(self.reset_every, (int, np.integer))
            or self.reset_every < 1
        ):
            raise IdentificationError(
                f"reset_every: expected a positive integer or None, got {self.reset_every!r}"
            )
        if self.projection is not None and not callable(self.projection):
            raise IdentificationError(
                f"projection: expected a callable theta -> theta or None, got {self.projection!r}"
            )


class StableRegionProjection:
    """Project the ``A`` part of a parameter vector onto ``{A : all roots |z| <= radius}``.

    ``theta[indices]`` are ``a1 ... a_na`` of ``A = 1 + a1 z^-1 + ...``. When a root lies outside
    the circle, every such root is moved radially onto it (``z -> radius z / |z|``); conjugate
    pairs stay pairs, so the coefficients stay real. Other entries of ``theta`` are unchanged.

    Parameters
    ----------
    indices : slice or sequence of int
        Where ``a1 ... a_na`` sit in ``theta``.
    radius : float
        Circle radius, ``0 < radius``; below 1 for a stability margin.
    """

    def __init__(self, indices: slice | list[int], radius: float = 0.99) -> None:
        _check_positive(radius, "radius")
        self.indices = indices
        self.radius = float(radius)

    def __call__(self, theta: np.ndarray) -> np.ndarray:
        a = np.asarray(theta[self.indices], dtype=float)
        if a.size == 0:
            return theta
        roots = np.roots(np.concatenate([[1.0], a]))
        mod = np.abs(roots)
        if np.all(mod <= self.radius):
            return theta
        scale = np.where(mod > self.radius, self.radius / np.maximum(mod, 1e-300), 1.0)
        projected = np.real(np.poly(roots * scale))[1:]
        out = np.array(theta, dtype=float)
        out[self.indices] = projected
        return out


class BallProjection:
    """Project ``theta`` onto the ball ``||theta - center||_2 <= radius`` (a nominal-model region)."""

    def __init__(self, center: np.ndarray, radius: float) -> None:
        self.center = np.asarray(center, dtype=float)
        _check_positive(radius, "radius")
        self.radius = float(radius)

    def __call__(self, theta: np.ndarray) -> np.ndarray:
        d = theta - self.center
        nrm = float(np.linalg.norm(d))
        if nrm <= self.radius:
            return theta
        return self.center + d * (self.radius / nrm)


# ------------------------------------------------------------------------------------------------
# recursive least squares
# ------------------------------------------------------------------------------------------------


class RecursiveLeastSquares:
    """Recursive least squares with forgetting and the ILS robustness measures.

    Model ``y(t) = phi(t)^T theta + e(t)``. Update at each sample (plain form)::

        e     = y - phi^T theta                    (a-priori prediction error)
        K     = P phi / (forgetting + phi^T P phi)
        theta = theta + K e
        P     = (P - K phi^T P) / forgetting

    With ``forgetting = 1`` after ``t`` samples ``theta`` minimises
    ``sum_i (y_i - phi_i^T theta)^2 + (theta - theta0)^T P0^-1 (theta - theta0)``, i.e. batch least
    squares as ``P0 -> infinity``; with ``forgetting = lam < 1`` the ``i``-th residual is weighted
    by ``lam^(t-i)`` and the prior by ``lam^t`` (exponentially weighted least squares).

    Parameters
    ----------
    n : int
        Number of parameters.
    forgetting : float
        Forgetting factor in ``(0, 1]``.
    P0 : float or array_like
        Initial covariance: a scalar (times the identity), a diagonal (shape (n,)) or a symmetric
        positive definite matrix (shape (n, n)).
    theta0 : array_like, shape (n,), optional
        Initial estimate (default zeros).
    **robustness
        The measures of :class:`Robustness`: ``normalise``, ``dead_zone``, ``trace_max``,
        ``reset_below``, ``reset_every``, ``reset_to``, ``projection``. Unknown keys are errors.

    Attributes
    ----------
    theta : numpy.ndarray, shape (n,)
        Current estimate.
    P : numpy.ndarray, shape (n, n)
        Current covariance (the unscaled inverse information matrix).
    prediction_error : float
        The last a-priori prediction error ``y - phi^T theta`` (before the update, unnormalised).
    updates, skipped, resets, projections, suspended_forgetting : int
        Counts of updates made, updates skipped by the dead zone, covariance resets, estimates
        changed by the projection, and samples where forgetting was suspended by ``trace_max``.
    """

    def __init__(
        self,
        n: int,
        forgetting: float = 1.0,
        P0: float | np.ndarray = 1e6,
        *,
        theta0: np.ndarray | None = None,
        **robustness: object,
    ) -> None:
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise IdentificationError(f"n: expected a positive integer, got {n!r}")
        self.n = int(n)
        f = _finite_float(forgetting, "forgetting")
        if not 0.0 < f <= 1.0:
            raise IdentificationError(f"forgetting: expected a value in (0, 1], got {f}")
        self.forgetting = f
        self.robustness = Robustness.from_options(robustness)
        self.P0 = _covariance(P0, self.n, "P0")
        if theta0 is None:
            theta = np.zeros(self.n)
        else:
            theta = np.array(theta0, dtype=float).reshape(-1)
            if theta.shape != (self.n,) or not np.all(np.isfinite(theta)):
                raise IdentificationError(
                    f"theta0: expected {self.n} finite values, got {np.asarray(theta0).tolist()}"
                )
        self.theta = theta
        self.P = self.P0.copy()
        self.prediction_error = 0.0
        self.updates = 0
        self.skipped = 0
        self.resets = 0
        self.projections = 0
        self.suspended_forgetting = 0

    def predict(self, phi: np.ndarray) -> float:
        """``phi^T theta`` for a regressor of shape (n,)."""
        return float(self._regressor(phi) @ self.theta)

    def update(self, phi: np.ndarray, y: float) -> np.ndarray:
        """One recursive update with regressor ``phi`` (shape (n,)) and measurement ``y``.

        Returns
        -------
        numpy.ndarray, shape (n,)
            The updated estimate, i.e. the new value of :attr:`theta`.
        """
        phi = self._regressor(phi)
        y = _finite_float(y, "y")
        rob = self.robustness
        e = y - float(phi @ self.theta)
        self.prediction_error = e
        scale = max(1.0, float(np.linalg.norm(phi))) if rob.normalise else 1.0
        phi_n = phi / scale
        e_n = e / scale
        if rob.dead_zone > 0.0 and abs(e_n) <= rob.dead_zone:
            self.skipped += 1
            return self.theta
        lam = self.forgetting
        Pphi = self.P @ phi_n
        denom = lam + float(phi_n @ Pphi)
        K = Pphi / denom
        theta = self.theta + K * e_n
        P = self.P - np.outer(K, Pphi)
        P = 0.5 * (P + P.T)
        if lam < 1.0:
            if rob.trace_max is not None and np.trace(P) / lam > rob.trace_max:
                self.suspended_forgetting += 1
            else:
                P = P / lam
        self.updates += 1
        if (rob.reset_every is not None and self.updates % rob.reset_every == 0) or (
            rob.reset_below is not None and np.trace(P) < rob.reset_below
        ):
            P = self._reset_matrix()
            self.resets += 1
        if rob.projection is not None:
            projected = np.asarray(rob.projection(theta), dtype=float)
            if projected.shape != theta.shape or not np.all(np.isfinite(projected)):
                raise IdentificationError(
                    f"projection: returned {projected!r}, expected {self.n} finite values"
                )
            if not np.array_equal(projected, theta):
                self.projections += 1
            theta = projected
        self.theta = theta
        self.P = P
        return self.theta

    def _reset_matrix(self) -> np.ndarray:
        if self.robustness.reset_to is not None:
            return self.robustness.reset_to * np.eye(self.n)
        return self.P0.copy()

    def _regressor(self, phi: np.ndarray) -> np.ndarray:
        phi = np.asarray(phi, dtype=float).reshape(-1)
        if phi.shape != (self.n,):
            raise IdentificationError(f"phi: expected {self.n} values, got shape {phi.shape}")
        if not np.all(np.isfinite(phi)):
            raise IdentificationError(f"phi: regressor must be finite, got {phi.tolist()}")
        return phi


# ------------------------------------------------------------------------------------------------
# filtered data and the two identification stages
# ------------------------------------------------------------------------------------------------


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


# ------------------------------------------------------------------------------------------------
# validation helpers
# ------------------------------------------------------------------------------------------------


def _finite_float(value: object, name: str) -> float:
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise IdentificationError(f"{name}: expected a finite number, got {value!r}") from None
    if not np.isfinite(v):
        raise IdentificationError(f"{name}: expected a finite number, got {v}")
    return v


def _check_positive(value: object, name: str) -> None:
    v = _finite_float(value, name)
    if v <= 0.0:
        raise IdentificationError(f"{name}: expected a positive number, got {v}")


def _check_non_negative(value: object, name: str) -> None:
    v = _finite_float(value, name)
    if v < 0.0:
        raise IdentificationError(f"{name}: expected a non-negative number, got {v}")


def _count(value: object, name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise IdentificationError(f"{name}: expected an integer >= {minimum}, got {value!r}")
    return int(value)


def _covariance(P0: float | np.ndarray, n: int, name: str) -> np.ndarray:
    P = np.array(P0, dtype=float)
    if P.ndim == 0:
        _check_positive(P0, name)
        return float(P) * np.eye(n)
    if P.shape == (n,):
        if not np.all(np.isfinite(P)) or np.any(P <= 0):
            raise IdentificationError(f"{name}: diagonal must be positive and finite, got {P.tolist()}")
        return np.diag(P)
    if P.shape != (n, n):
        raise IdentificationError(f"{name}: expected a scalar, shape ({n},) or ({n}, {n}), got {P.shape}")
    if not np.all(np.isfinite(P)) or not np.allclose(P, P.T):
        raise IdentificationError(f"{name}: must be a finite symmetric matrix")
    try:
        np.linalg.cholesky(P)
    except np.linalg.LinAlgError:
        raise IdentificationError(f"{name}: must be positive definite") from None
    return P.copy()
