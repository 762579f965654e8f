"""Recursive identification for the adaptive predictive controllers (paper 002): the core.

Three estimators (:mod:`controllers.adaptive.estimators`) share the recursive least-squares core of this
module:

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

from modelgen.errors import GpcgenError

__all__ = [
    "IdentificationError",
    "Robustness",
    "RecursiveLeastSquares",
    "StableRegionProjection",
    "BallProjection",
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
