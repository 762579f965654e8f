"""Identification of a robot's base parameters from a log: filtered derivatives, instruments, weighted fits.

The regression is the regressor's, ``Y_b(x, x', x'') theta_b = R^T T tau`` (docs/conventions.md
section 11), written at every kept sample of the log:

* ``x`` the measured platform pose smoothed, ``x'`` and ``x''`` its velocity and acceleration, all by
  the Gaussian-derivative filter of :mod:`controllers.robot.derivatives` (zero phase; the first and
  last ``h = 6 sigma / Ts`` samples dropped);
* ``tau = ratio eta k_t i`` the driven joints' torques from the measured currents ``i`` and the
  robot file's drive data, the currents smoothed by the same kernel (the same low pass on both sides
  of the equation: the closed loop's fast corrections are in the currents and in the acceleration
  alike, and must be filtered alike);
* ``R^T T`` at the smoothed pose, ``Y_b`` the regressor's base columns (:mod:`modelgen.base_parameters`);
* samples within ``2 h`` of a reversal of a driven joint's (filtered) speed, or of a joint slower than
  :data:`STICK_SMOOTHINGS` of its drive's ``coulomb_smoothing``, are left out: there the smoothed
  Coulomb torque ``g * sgn(w)`` is not ``sgn(g * w)`` of the regressor, and a joint that sticks for a
  moment has a friction torque between ``-c`` and ``c`` that no column describes.

The estimator (:func:`identify`):

* **Instrumental variables** when the log has the commanded pose (``x_ref``, ...): ``theta_b =
  (Z^T A)^-1 Z^T b`` with ``Z`` the regressor at the commanded pose filtered by the same kernel. The
  regressor at the measured pose carries the measurement noise, and the closed loop puts the
  controller's answer to that noise into the currents, so least squares is biased; the command is
  free of the noise and close to the motion, so the instruments are correlated with the regressor and
  not with the noise. The kernel is then :data:`IV_SIGMA` (5 ms): the noise a narrow kernel lets into
  the acceleration costs variance only, and the nonlinear terms are less distorted.
* **Least squares** otherwise, with ``sigma`` = 10 ms (a narrower kernel would let the noise bias it).

Both are weighted in a second pass: each degree of freedom's rows by the inverse of the first fit's
residual standard deviation (N, N, Nm differ in unit and in noise). The standard deviations are those
of a heteroskedasticity- and autocorrelation-consistent covariance (Newey-West, Bartlett weights) of
the estimator: the filtered residuals are correlated over the window, and the plain
``sigma^2 (A^T A)^-1`` would understate the deviations. The lag is the kernel's width ``2 h`` for least
squares and :data:`IV_LAG_WINDOWS` widths with instruments, where the residual is mostly noise through
the kernel's second derivative: its autocorrelation's negative side lobes cancel its peak, and
Bartlett's weights, which cut the lobes by about ``2 h / L``, need ``L`` an order above ``2 h`` for the
cancellation to show. The fit's residual is reported per degree of freedom, and relative to the
right-hand side.

The pose may come from the driven joints' angles and the currents from the terminal voltages
(:mod:`controllers.robot.log_signals`) when the log lacks them.

Refusals (:class:`IdentificationError`, one line each): a log without the columns the regression
needs (``t``, the pose or the joint angles, the currents or the voltages; the commanded pose all or
none), joint angles that no pose gives, with unequal time steps, too
short for the filter's window and one kept sample per base parameter, with too few samples away from
reversals and stops, or not exciting: the column-scaled regressor (or instrument) of the log has a
singular value below :data:`EXCITATION_RTOL` of its largest (the parameters of those directions are named).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from controllers.robot.derivatives import DEFAULT_SIGMA, gaussian_filter, half_width
from controllers.robot.log_signals import SignalError, current_from_voltage, pose_from_joints
from modelgen.errors import GpcgenError

__all__ = ["IdentificationError", "RegressionData", "BaseEstimate", "EXCITATION_RTOL", "read_log", "filtered_data",
           "exact_data", "identify", "hac_covariance"]

#: The kernel's ``sigma`` (s) with instrumental variables: half the least-squares one, for less of the
#: filter's distortion of the nonlinear terms; the noise this lets into the acceleration is what the
#: instruments make harmless (module docstring).
IV_SIGMA = 0.005
#: The Newey-West lag with instrumental variables, in kernel widths ``2 h`` (module docstring).
IV_LAG_WINDOWS = 10
#: The Newey-West lag is at most the kept samples over this.
MAX_LAG_SHARE = 4
#: Fits after the first, each weighting every degree of freedom's rows by the inverse of the previous
#: fit's residual standard deviation.
WEIGHT_PASSES = 1
#: A sample within ``2 h`` of a driven joint slower than this many of its ``coulomb_smoothing`` is
#: left out: there the model's ``tanh`` is more than 0.5 % from the plant's sign, and the joint may stick.
STICK_SMOOTHINGS = 3.0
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
    reference : tuple of numpy.ndarray or None
        ``(x_r, x_r', x_r'')``, each (n, i): the commanded trajectory, filtered like the pose; the
        regressor there is the instruments of the fit (None: least squares, no instruments).
    sigma : float
        The kernel's standard deviation (s); 0 for exact data.
    signals : tuple of str
        Where the pose and the torques came from: ``"pose"`` or ``"joint angles"``, ``"currents"`` or
        ``"voltages"`` (:mod:`controllers.robot.log_signals`).
    """

    t: np.ndarray
    x: np.ndarray
    xd: np.ndarray
    xdd: np.ndarray
    tau: np.ndarray
    lag: int
    source: str
    keep: np.ndarray | None = None
    reference: tuple | None = None
    sigma: float = 0.0
    signals: tuple = ("pose", "currents")


def read_log(path, model) -> dict:
    """The columns of a log (CSV with a header row) that identification needs, checked.

    The pose is read from the pose columns or, without them, from the driven joints' angles
    ``th<k>p``; the torques from the currents ``i<k>`` or, without them, from the terminal voltages
    ``v<k>`` (:mod:`controllers.robot.log_signals`).

    Returns
    -------
    dict
        ``t`` (n,); ``pose`` (n, i) or None and ``joints`` (n, m) or None (one of them given);
        ``current`` (n, m) or None and ``voltage`` (n, m) or None (one given); ``reference`` (n, i),
        the commanded pose of the columns ``<coordinate>_ref``, or None when the log has none of them.

    Raises
    ------
    IdentificationError
        The file cannot be read, or lacks a column (all missing ones named; the reference's columns are
        all there or none), or a value is not a number.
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
    pose, joints = list(model.coordinates["x"]), [f"th{k}p" for k in arms]
    current, voltage = [f"i{k}" for k in arms], [f"v{k}" for k in arms]
    ref = [f"{c}_ref" for c in model.coordinates["x"]]
    have = set(header)
    use_pose = set(pose) <= have or not set(joints) <= have
    use_current = set(current) <= have or not set(voltage) <= have
    need = {"t": "time (s)", **{c: "the measured pose" for c in (pose if use_pose else joints)},
            **{c: "the drives' currents (A)" for c in (current if use_current else voltage)}}
    if any(c in header for c in ref):
        need.update({c: "the commanded pose" for c in ref})
    missing = [c for c in need if c not in have]
    if missing:
        what = sorted(set(need[c] for c in missing))
        other = [f"the columns {', '.join(alt)} ({text})" for cols, alt, text in
                 ((pose, joints, "the driven joints' angles"), (current, voltage, "the terminal voltages"))
                 if any(c in missing for c in cols)]
        raise IdentificationError(f"{path}: missing the column{'s' if len(missing) > 1 else ''} "
                                  f"{', '.join(missing)} ({'; '.join(what)}) that identification needs"
                                  + (f", or instead {' and '.join(other)}" if other else ""))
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

    def columns(names, use=True):
        return table[:, [col[c] for c in names]] if use else None

    return {"t": table[:, col["t"]], "pose": columns(pose, use_pose), "joints": columns(joints, not use_pose),
            "current": columns(current, use_current), "voltage": columns(voltage, not use_current),
            "reference": columns(ref, ref[0] in col)}


def _torque_per_amp(model) -> np.ndarray:
    return np.array([j.drive.gear_ratio * j.drive.efficiency * j.drive.torque_constant
                     for j in model.description.driven_joints])


def filtered_data(log: dict, model, base, source: str = "log", sigma: float | None = None) -> RegressionData:
    """The regression's inputs from a log of :func:`read_log` by the Gaussian filter (module docstring).

    ``sigma`` defaults to :data:`IV_SIGMA` when the log has the commanded pose (instrumental
    variables) and to :data:`~controllers.robot.derivatives.DEFAULT_SIGMA` when it has not.

    Raises
    ------
    IdentificationError
        Unequal time steps, or fewer samples than the window ``2 h + 1`` plus one per base parameter.
    """
    t = np.asarray(log["t"], dtype=float)
    reference = log.get("reference")
    if sigma is None:
        sigma = IV_SIGMA if reference is not None else DEFAULT_SIGMA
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
    pose = log.get("pose")
    if pose is None:
        try:
            pose = pose_from_joints(model, log["joints"])
        except SignalError as exc:
            raise IdentificationError(f"{source}: {exc}") from None
    x, xd, xdd = gaussian_filter(pose, Ts, sigma)
    k = x.shape[0]
    RtT = np.asarray(model.input_map.map(k)(x.T)).reshape(model.dof, k, model.n_drives).transpose(1, 0, 2)
    w = np.einsum("kim,ki->km", RtT, xd)                                 # the driven joints' speeds
    if log.get("current") is not None:
        current = gaussian_filter(log["current"], Ts, sigma)[0]
    else:                                   # the voltage of row j is applied over [t_j, t_j + Ts): row k's current is v_{k-1}'s
        held = np.vstack([log["voltage"][:1], log["voltage"][:-1]])
        current = current_from_voltage(model, gaussian_filter(held, Ts, sigma)[0], w, np.gradient(w, Ts, axis=0))
    slow = STICK_SMOOTHINGS * np.array([j.drive.coulomb_smoothing for j in model.description.driven_joints])
    stopped = np.any(np.abs(w) < slow, axis=1)
    # transitions j -> j + 1 with a reversal, and the one into each stopped sample (-1 for sample 0)
    near = np.union1d(np.nonzero(np.any(np.diff(np.sign(w), axis=0) != 0, axis=1))[0], np.nonzero(stopped)[0] - 1)
    keep = np.ones(k, dtype=bool)
    for j in near:
        keep[max(0, j - 2 * h):j + 2 * h + 2] = False
    if np.count_nonzero(keep) * model.dof < r:
        arms = [jt.arm + 1 for jt in model.description.driven_joints]
        still = [a for a, c in zip(arms, np.mean(np.abs(w) < slow, axis=0)) if c > 0.5]
        raise IdentificationError(f"{source}: {np.count_nonzero(keep)} usable samples of {k} (away from the driven "
                                  f"joints' speed reversals and stops) give {np.count_nonzero(keep) * model.dof} "
                                  f"equations for {r} base parameters"
                                  + (f"; slower than {STICK_SMOOTHINGS:g} coulomb_smoothing most of the time: arm"
                                     f"{'s' if len(still) > 1 else ''} {', '.join(map(str, still))}" if still else ""))
    instruments = None
    lag = 2 * h
    if reference is not None:
        instruments = gaussian_filter(reference, Ts, sigma)
        lag = IV_LAG_WINDOWS * 2 * h
    return RegressionData(t=t[h:n - h], x=x, xd=xd, xdd=xdd, tau=current * _torque_per_amp(model), lag=lag,
                          source=source, keep=keep, reference=instruments, sigma=float(sigma),
                          signals=("pose" if log.get("pose") is not None else "joint angles",
                                   "currents" if log.get("current") is not None else "voltages"))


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
    estimator : str
        ``"instrumental variables"`` (the log has the commanded pose) or ``"least squares"``.
    lag : int
        The Newey-West lag used (samples).
    """

    names: tuple
    values: np.ndarray
    std: np.ndarray
    covariance: np.ndarray
    residual_rms: np.ndarray
    relative_residual: float
    condition: float
    samples: int
    estimator: str = "least squares"
    lag: int = 0

    def as_dict(self) -> dict:
        return {"names": list(self.names), "values": self.values.tolist(), "std": self.std.tolist(),
                "residual_rms": self.residual_rms.tolist(), "relative_residual": self.relative_residual,
                "condition_number": self.condition, "samples": self.samples, "estimator": self.estimator,
                "newey_west_lag": self.lag}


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


def hac_covariance(A, e, lag: int, Z=None) -> np.ndarray:
    """Newey-West covariance of least squares ``A theta = b`` (or of instrumental variables ``Z``) with residuals ``e``.

    Parameters
    ----------
    A : numpy.ndarray
        (n, i, r): the rows of sample ``k`` are ``A[k]``.
    e : numpy.ndarray
        (n, i).
    lag : int
        Samples over which the residuals may be correlated; Bartlett weights ``1 - l / (lag + 1)``.
    Z : numpy.ndarray, optional
        (n, i, r): the instruments of ``theta = (Z^T A)^-1 Z^T b`` (default ``A``: least squares).

    Returns
    -------
    numpy.ndarray
        (r, r): ``G^-1 S G^-T``, ``G = Z^T A``, ``S = sum_l w_l sum_k s_k s_{k+l}^T`` (both signs of ``l``)
        with the scores ``s_k = Z[k]^T e[k]``.
    """
    Z = A if Z is None else Z
    n, i, r = A.shape
    G = Z.reshape(n * i, r).T @ A.reshape(n * i, r)
    s = np.einsum("kir,ki->kr", Z, e)
    # Bartlett weights are the autocorrelation of a box of lag + 1 samples: with the box sums
    # B_m = s_m + ... + s_{m+lag} over the zero-padded scores, S = B^T B / (lag + 1) exactly
    L = max(0, int(lag))
    padded = np.vstack([np.zeros((L, r)), s, np.zeros((L, r))])
    c = np.vstack([np.zeros((1, r)), np.cumsum(padded, axis=0)])
    B = c[L + 1:] - c[:-L - 1]
    S = B.T @ B / (L + 1.0)
    Gi = np.linalg.inv(G)
    return Gi @ S @ Gi.T


def _solve(A, b) -> np.ndarray:
    """Least squares by the normal equations, the columns scaled to unit norm first.

    The Gram matrix squares the condition number: with the excitation's (about 130 for the scaled
    columns) the solution keeps ``eps cond^2`` ~ 4e-12 relative, far inside what the data determine,
    and the product takes milliseconds where a QR of the tall matrix took a second on 2 cores.
    """
    norms = np.linalg.norm(A, axis=0)
    As = A / norms
    return np.linalg.solve(As.T @ As, As.T @ b) / norms


def _solve_iv(Z, A, b) -> np.ndarray:
    """``(Z^T A)^-1 Z^T b`` with ``A``'s columns scaled to unit norm and ``Z``'s to ``A``'s scale."""
    norms = np.linalg.norm(A, axis=0)
    As, Zs = A / norms, Z / norms
    return np.linalg.solve(Zs.T @ As, Zs.T @ b) / norms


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
        raise IdentificationError(f"{data.source}: {used} usable samples (away from the driven joints' "
                                  f"speed reversals and stops) give "
                                  f"{used * i} equations for {r} base parameters")
    flat = A.reshape(n * i, r)
    condition = _check_excitation(flat[np.repeat(keep, i)], base, data.source)
    Z = None
    if data.reference is not None:
        Z, _ = _regression(model, base, dataclasses.replace(data, x=data.reference[0], xd=data.reference[1],
                                                            xdd=data.reference[2]))
        Z[~keep] = 0.0
        _check_excitation(Z.reshape(n * i, r)[np.repeat(keep, i)], base, f"{data.source} (the commanded pose)")

    def fit(Aw, bw, Zw):
        if Zw is None:
            return _solve(Aw.reshape(n * i, r), bw.ravel())
        return _solve_iv(Zw.reshape(n * i, r), Aw.reshape(n * i, r), bw.ravel())

    theta = fit(A, b, Z)
    Aw, bw, Zw = A, b, Z
    scale = np.sqrt(np.sum(b * b, axis=0) / used)
    for _ in range(WEIGHT_PASSES):
        e = b - np.einsum("kir,r->ki", A, theta)
        sigma = np.maximum(np.sqrt(np.sum(e * e, axis=0) / used), 1e-12 * np.maximum(scale, 1e-300))
        Aw, bw = A / sigma[None, :, None], b / sigma
        Zw = None if Z is None else Z / sigma[None, :, None]
        theta = fit(Aw, bw, Zw)
    ew = bw - np.einsum("kir,r->ki", Aw, theta)
    # the scores sum to zero at the solution, so a lag near the record's length would cancel them
    # against each other: at most a quarter of the kept samples (every log of the tests has more)
    lag = min(int(data.lag), used // MAX_LAG_SHARE)
    cov = hac_covariance(Aw, ew, lag, Zw)
    e = b - np.einsum("kir,r->ki", A, theta)
    return BaseEstimate(names=tuple(p.name for p in base.base), values=theta, std=np.sqrt(np.diag(cov)),
                        covariance=cov, residual_rms=np.sqrt(np.sum(e * e, axis=0) / used),
                        relative_residual=float(np.linalg.norm(e) / np.linalg.norm(b)), condition=condition,
                        samples=used, estimator="least squares" if Z is None else "instrumental variables",
                        lag=lag)
