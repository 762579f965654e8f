"""Identification of a robot's base parameters from a log: filtered derivatives and weighted least squares.

The regression is the regressor's, ``Y_b(x, x', x'') theta_b = R^T T tau`` (docs/conventions.md
section 11), written at every kept sample of the log:

* ``x`` the measured platform pose smoothed, ``x'`` and ``x''`` its velocity and acceleration, all by
  the Gaussian-derivative filter of :mod:`controllers.robot.derivatives` (zero phase, ``sigma`` 10 ms;
  the first and last ``h`` = 60 samples dropped);
* ``tau = ratio eta k_t i`` the driven joints' torques from the measured currents ``i`` and the
  robot file's drive data, the currents smoothed by the same kernel (the same low pass on both sides
  of the equation: the closed loop's fast corrections are in the currents and in the acceleration
  alike, and must be filtered alike);
* ``R^T T`` at the smoothed pose, ``Y_b`` the regressor's base columns (:mod:`modelgen.base_parameters`);
* samples within ``2 h`` of a reversal of a driven joint's (filtered) speed are left out: there the
  smoothed Coulomb torque ``g * sgn(w)`` is not ``sgn(g * w)`` of the regressor, and a joint that
  sticks for a moment has a friction torque between ``-c`` and ``c`` that no column describes. On the
  excitation of :mod:`controllers.robot.excitation` this keeps about half the samples; the residual
  of the true parameters on noise-free data falls from 4 % to 5e-4 of the right-hand side.

The estimate (:func:`identify`) is weighted least squares in two passes: ordinary least squares, then
each degree of freedom's rows weighted by the inverse of their residual's standard deviation (N, N,
Nm differ in unit and in noise) and solved again (normal equations of the column-scaled rows). The standard deviations
are those of a heteroskedasticity- and autocorrelation-consistent covariance (Newey-West, Bartlett
weights, lag the kernel's width ``2 h``): the filtered residuals are correlated over the window, and
the plain ``sigma^2 (A^T A)^-1`` would understate the deviations by about the square root of the
window. The fit's residual is reported per degree of freedom, and relative to the right-hand side.

Refusals (:class:`IdentificationError`, one line each): a log without the columns the regression
needs (``t``, the pose, the currents), with unequal time steps, too short for the filter's window and
one kept sample per base parameter, or not exciting: the column-scaled regressor of the log has a singular
value below :data:`EXCITATION_RTOL` of its largest (the parameters of those directions are named).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.robot.derivatives import DEFAULT_SIGMA, gaussian_filter, half_width
from modelgen.errors import GpcgenError

__all__ = ["IdentificationError", "RegressionData", "BaseEstimate", "EXCITATION_RTOL", "read_log", "filtered_data",
           "exact_data", "identify", "hac_covariance"]

#: A direction of the column-scaled regressor with a singular value below this fraction of the largest
#: is not excited by the data: its parameters would be fitted to rounding and noise.
EXCITATION_RTOL = 1e-6


class IdentificationError(GpcgenError, ValueError):
    """A log or a robot that cannot be identified (the message names what is missing)."""


@dataclass(frozen=True)
class RegressionData:
    """The regression's inputs at the kept samples.

    Attributes
    ----------
    t : numpy.ndarray
        (n,) s.
    x, xd, xdd : numpy.ndarray
        (n, i): pose (m, rad), velocity, acceleration.
    tau : numpy.ndarray
        (n, m) Nm: the driven joints' torques.
    lag : int
        Samples over which the residuals are correlated (the filter's width; 0 for exact data).
    source : str
        What the data came from (a file's name), for messages.
    keep : numpy.ndarray or None
        (n,) bool: the samples the fit uses (None: all).
    """

    t: np.ndarray
    x: np.ndarray
    xd: np.ndarray
    xdd: np.ndarray
    tau: np.ndarray
    lag: int
    source: str
    keep: np.ndarray | None = None


def read_log(path, model) -> dict:
    """The columns of a log (CSV with a header row) that identification needs, checked.

    Returns
    -------
    dict
        ``t`` (n,), ``pose`` (n, i), ``current`` (n, m) as floats.

    Raises
    ------
    IdentificationError
        The file cannot be read, or lacks a column (all missing ones named), or a value is not a number.
    """
    from pathlib import Path

    path = Path(path)
    try:
        with open(path, encoding="utf-8") as f:
            header = f.readline().strip().split(",")
            body = f.read()
    except (OSError, UnicodeDecodeError) as exc:
        raise IdentificationError(f"{path}: cannot be read: {getattr(exc, 'strerror', None) or exc}") from None
    arms = [j.arm + 1 for j in model.description.driven_joints]
    need = {"t": "time (s)", **{c: "the measured pose" for c in model.coordinates["x"]},
            **{f"i{k}": "the drives' currents (A)" for k in arms}}
    missing = [c for c in need if c not in header]
    if missing:
        what = sorted(set(need[c] for c in missing))
        raise IdentificationError(f"{path}: missing the column{'s' if len(missing) > 1 else ''} "
                                  f"{', '.join(missing)} ({'; '.join(what)}) that identification needs")
    rows = [line for line in body.splitlines() if line.strip()]
    try:
        table = np.array([[float(v) for v in line.split(",")] for line in rows], dtype=float).reshape(len(rows), -1)
    except ValueError as exc:
        raise IdentificationError(f"{path}: a value is not a number ({exc})") from None
    if table.shape[1] != len(header):
        raise IdentificationError(f"{path}: expected {len(header)} values per row (the header's), got {table.shape[1]}")
    if not np.all(np.isfinite(table)):
        raise IdentificationError(f"{path}: a value is not finite (row {int(np.nonzero(~np.isfinite(table))[0][0]) + 2})")
    col = {c: j for j, c in enumerate(header)}
    return {"t": table[:, col["t"]], "pose": table[:, [col[c] for c in model.coordinates["x"]]],
            "current": table[:, [col[f"i{k}"] for k in arms]]}


def _torque_per_amp(model) -> np.ndarray:
    return np.array([j.drive.gear_ratio * j.drive.efficiency * j.drive.torque_constant
                     for j in model.description.driven_joints])


def filtered_data(log: dict, model, base, source: str = "log", sigma: float = DEFAULT_SIGMA) -> RegressionData:
    """The regression's inputs from a log of :func:`read_log` by the Gaussian filter (module docstring).

    Raises
    ------
    IdentificationError
        Unequal time steps, or fewer samples than the window ``2 h + 1`` plus one per base parameter.
    """
    t = np.asarray(log["t"], dtype=float)
    n, r = t.size, base.rank
    steps = np.diff(t)
    Ts = float(np.median(steps)) if n > 1 else 0.0
    if n > 1 and (not Ts > 0 or np.max(np.abs(steps - Ts)) > 1e-6 * Ts):
        raise IdentificationError(f"{source}: t: expected equal time steps, got steps from {steps.min():.6g} to "
                                  f"{steps.max():.6g} s")
    h = half_width(sigma, Ts) if Ts > 0 else 0
    least = 2 * h + 1 + r
    if n < least:
        raise IdentificationError(f"{source}: {n} samples; identification needs at least {least} (the filter's "
                                  f"window of {2 * h + 1} and one sample per base parameter, {r})")
    x, xd, xdd = gaussian_filter(log["pose"], Ts, sigma)
    current = gaussian_filter(log["current"], Ts, sigma)[0]
    k = x.shape[0]
    RtT = np.asarray(model.input_map.map(k)(x.T)).reshape(model.dof, k, model.n_drives).transpose(1, 0, 2)
    w = np.einsum("kim,ki->km", RtT, xd)                                 # the driven joints' speeds
    reversal = np.nonzero(np.any(np.diff(np.sign(w), axis=0) != 0, axis=1))[0]
    keep = np.ones(k, dtype=bool)
    for j in reversal:
        keep[max(0, j - 2 * h):j + 2 * h + 2] = False
    return RegressionData(t=t[h:n - h], x=x, xd=xd, xdd=xdd, tau=current * _torque_per_amp(model), lag=2 * h,
                          source=source, keep=keep)


def exact_data(t, X, current, model, source: str = "states") -> RegressionData:
    """The regression's inputs from the true states: ``X = [x; x'; x'']`` per sample (n, 3 i) and the currents."""
    i = model.dof
    X = np.asarray(X, dtype=float)
    return RegressionData(t=np.asarray(t, dtype=float), x=X[:, :i], xd=X[:, i:2 * i], xdd=X[:, 2 * i:3 * i],
                          tau=np.asarray(current, dtype=float) * _torque_per_amp(model), lag=0, source=source)


@dataclass(frozen=True)
class BaseEstimate:
    """The identified base parameters.

    Attributes
    ----------
    names : tuple of str
    values, std : numpy.ndarray
        (r,) in the base parameters' units.
    covariance : numpy.ndarray
        (r, r).
    residual_rms : numpy.ndarray
        (i,) per degree of freedom (N, N[, Nm]) of the unweighted fit.
    relative_residual : float
        ``||b - A theta_b|| / ||b||``.
    condition : float
        Of the column-scaled regressor of the data.
    samples : int
        Samples in the fit (each gives i rows; those near joint-speed reversals left out).
    """

    names: tuple
    values: np.ndarray
    std: np.ndarray
    covariance: np.ndarray
    residual_rms: np.ndarray
    relative_residual: float
    condition: float
    samples: int

    def as_dict(self) -> dict:
        return {"names": list(self.names), "values": self.values.tolist(), "std": self.std.tolist(),
                "residual_rms": self.residual_rms.tolist(), "relative_residual": self.relative_residual,
                "condition_number": self.condition, "samples": self.samples}


def _regression(model, base, data: RegressionData, chunk: int = 2000):
    """``A`` (n, i, r) and ``b`` (n, i) of ``A theta_b = b`` at the data's samples."""
    i, m, n = model.dof, model.n_drives, data.t.size
    A = np.empty((n, i, base.rank))
    b = np.empty((n, i))
    cols = list(base.columns)
    for s in range(0, n, chunk):
        e = min(n, s + chunk)
        k = e - s
        Y = np.asarray(model.regressor.map(k)(data.x[s:e].T, data.xd[s:e].T, data.xdd[s:e].T)).reshape(i, k, -1)
        A[s:e] = Y.transpose(1, 0, 2)[:, :, cols]
        RtT = np.asarray(model.input_map.map(k)(data.x[s:e].T)).reshape(i, k, m).transpose(1, 0, 2)
        b[s:e] = np.einsum("kim,km->ki", RtT, data.tau[s:e])
    return A, b


def hac_covariance(A, e, lag: int) -> np.ndarray:
    """Newey-West covariance of least squares ``A theta = b`` with residuals ``e``.

    Parameters
    ----------
    A : numpy.ndarray
        (n, i, r): the rows of sample ``k`` are ``A[k]``.
    e : numpy.ndarray
        (n, i).
    lag : int
        Samples over which the residuals may be correlated; Bartlett weights ``1 - l / (lag + 1)``.

    Returns
    -------
    numpy.ndarray
        (r, r): ``G^-1 S G^-1``, ``G = A^T A``, ``S = sum_l w_l sum_k s_k s_{k+l}^T`` (both signs of ``l``)
        with the scores ``s_k = A[k]^T e[k]``.
    """
    n, i, r = A.shape
    flat = A.reshape(n * i, r)
    G = flat.T @ flat
    s = np.einsum("kir,ki->kr", A, e)
    # Bartlett weights are the autocorrelation of a box of lag + 1 samples: with the box sums
    # B_m = s_m + ... + s_{m+lag} over the zero-padded scores, S = B^T B / (lag + 1) exactly
    L = max(0, int(lag))
    padded = np.vstack([np.zeros((L, r)), s, np.zeros((L, r))])
    c = np.vstack([np.zeros((1, r)), np.cumsum(padded, axis=0)])
    B = c[L + 1:] - c[:-L - 1]
    S = B.T @ B / (L + 1.0)
    Gi = np.linalg.inv(G)
    return Gi @ S @ Gi


def _solve(A, b) -> np.ndarray:
    """Least squares by the normal equations, the columns scaled to unit norm first.

    The Gram matrix squares the condition number: with the excitation's (about 130 for the scaled
    columns) the solution keeps ``eps cond^2`` ~ 4e-12 relative, far inside what the data determine,
    and the product takes milliseconds where a QR of the tall matrix took a second on 2 cores.
    """
    norms = np.linalg.norm(A, axis=0)
    As = A / norms
    return np.linalg.solve(As.T @ As, As.T @ b) / norms


def _check_excitation(flat, base, source):
    """Refuse data whose column-scaled regressor has a direction below :data:`EXCITATION_RTOL`; its condition."""
    norms = np.linalg.norm(flat, axis=0)
    if np.any(norms == 0):
        dead = [base.base[j].name for j in np.nonzero(norms == 0)[0]]
        raise IdentificationError(f"{source}: the data do not excite the base parameter{'s' if len(dead) > 1 else ''} "
                                  f"{', '.join(dead)} (their regressor columns are zero: no motion, or no "
                                  f"speed reversal for a Coulomb term)")
    scaled = flat / norms
    ev, V = np.linalg.eigh(scaled.T @ scaled)             # ascending; the squared singular values
    sv, Vt = np.sqrt(np.maximum(ev[::-1], 0.0)), V[:, ::-1].T
    weak = np.nonzero(sv < EXCITATION_RTOL * sv[0])[0]
    if weak.size:
        names = sorted({base.base[int(np.argmax(np.abs(Vt[j])))].name for j in weak})
        raise IdentificationError(f"{source}: the data do not excite every base parameter: the regressor has rank "
                                  f"{sv.size - weak.size} of {sv.size} (relative singular values "
                                  f"{', '.join(f'{sv[j] / sv[0]:.1e}' for j in weak)} below {EXCITATION_RTOL:g}); "
                                  f"not determined: {', '.join(names)}")
    return float(sv[0] / sv[-1])


def identify(model, data: RegressionData, base=None) -> BaseEstimate:
    """Weighted least squares of the base parameters with their deviations (module docstring).

    Parameters
    ----------
    model : modelgen.model.RobotModel
        The robot whose regressor and drive data are used.
    data : RegressionData
    base : modelgen.base_parameters.BaseParameters, optional
        Its base parameters (computed when not given).

    Raises
    ------
    IdentificationError
        Too few rows, or data that do not excite every base parameter.
    """
    from modelgen.base_parameters import base_parameters

    base = base_parameters(model) if base is None else base
    A, b = _regression(model, base, data)
    keep = np.ones(data.t.size, dtype=bool) if data.keep is None else np.asarray(data.keep, dtype=bool)
    A[~keep], b[~keep] = 0.0, 0.0                  # left out; kept in place so that lags stay in time
    n, i, r = A.shape
    used = int(np.count_nonzero(keep))
    if used * i < r:
        raise IdentificationError(f"{data.source}: {used} usable samples (away from joint-speed reversals) give "
                                  f"{used * i} equations for {r} base parameters")
    flat = A.reshape(n * i, r)
    condition = _check_excitation(flat[np.repeat(keep, i)], base, data.source)
    theta = _solve(flat, b.ravel())
    e = b - np.einsum("kir,r->ki", A, theta)
    scale = np.sqrt(np.sum(b * b, axis=0) / used)
    sigma = np.maximum(np.sqrt(np.sum(e * e, axis=0) / used), 1e-12 * np.maximum(scale, 1e-300))
    Aw, bw = A / sigma[None, :, None], b / sigma
    theta = _solve(Aw.reshape(n * i, r), bw.ravel())
    ew = bw - np.einsum("kir,r->ki", Aw, theta)
    cov = hac_covariance(Aw, ew, data.lag)
    e = b - np.einsum("kir,r->ki", A, theta)
    return BaseEstimate(names=tuple(p.name for p in base.base), values=theta, std=np.sqrt(np.diag(cov)),
                        covariance=cov, residual_rms=np.sqrt(np.sum(e * e, axis=0) / used),
                        relative_residual=float(np.linalg.norm(e) / np.linalg.norm(b)), condition=condition,
                        samples=used)
