"""Square-root Kalman filter: the combined update, its steady state, and the two observers.

Paper 000, section 4 and the first part of section 5 (eqs 22-30); docs/conventions.md section 8.

Model and noise
---------------
``X(k+1) = A X(k) + B u(k) + G w(k)``, ``y(k) = C X(k) + v(k)``, ``E w w^T = Qw = Sq Sq^T``,
``E v v^T = Rv = Sr Sr^T``. Any factor is accepted: ``Sq`` and ``Sr`` may be rectangular, singular
or zero (a single disturbance column ``G`` with a scalar ``Sq`` is the usual case). Only the
factors are ever used; ``Qw`` and ``Rv`` are never formed.

What ``S`` means
----------------
``S`` is a square root of the *filtered* covariance, ``Sigma(k|k) = S S^T`` (the paper's
``Sigma_xx = S S^T`` in eq 25). From it, one combined update (measurement and time update at
once, eq 24) forms the *predicted* covariance of the next sample

    P = P(k+1|k) = A Sigma(k|k) A^T + G Qw G^T,

the innovation covariance ``Re Re^T = Rv + C P C^T`` of the measurement ``y(k+1)``, the gain that
measurement is corrected with, and the next filtered factor ``S_next S_next^T = Sigma(k+1|k+1) =
P - kfg C P``. In steady state ``P`` is the solution of the filtering DARE,
``scipy.linalg.solve_discrete_are(A.T, C.T, G Qw G.T, Rv)``.

Gains
-----
``filter_gain`` ``kfg = P C^T (C P C^T + Rv)^-1`` (nx x ny) corrects the prediction with the
current measurement, ``X(k|k) = X(k|k-1) + kfg (y(k) - C X(k|k-1))`` (eq 29); MATLAB's ``kalman``
calls it ``M``. ``predictor_gain`` ``A kfg`` is the gain of the one-step predictor (eq 28); it is
what python-control's ``dlqe`` returns as ``L``.

Observers and their calling convention
--------------------------------------
:class:`PredictorObserver` (eq 28) and :class:`CorrectorPredictorObserver` (eqs 29-30) are
stepped once per sample, before the controller::

    X_hat = observer.step(y(k), u(k-1))     # u = None on the first call
    u(k)  = controller(X_hat, ...)

``u(k-1)`` is the input applied over the interval from sample ``k-1`` to ``k`` (for the
incremental model, the increment ``du(k-1)``): it completes the time update of the previous
sample. Then ``y(k)`` is taken in and the estimate for ``u(k)`` returned: ``X(k|k-1)`` (eq 28,
independent of ``y(k)``) or ``X(k|k)`` (eq 29). Nothing that is not known at sample ``k`` is
used, so the loop is causal. ``step`` is the two halves ``predict(u(k-1))`` and
``correct(y(k))``, which may be called separately, alternating, starting with ``correct``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.estimation import estimability as _estimability
from controllers.numerics.arrays import finite_matrix, finite_vector
from controllers.numerics.linalg import LinalgError, householder_triangularise, solve_upper_triangular
from modelgen.errors import GpcgenError

__all__ = [
    "KalmanError",
    "KalmanGain",
    "sqrt_update",
    "steady_state",
    "PredictorObserver",
    "CorrectorPredictorObserver",
]


class KalmanError(GpcgenError, ValueError):
    """A Kalman-filter argument with the wrong shape or non-finite entries (the message names it)."""


# ---------------------------------------------------------------------------------------------
# argument checks
# ---------------------------------------------------------------------------------------------


def _matrix(name: str, value, rows: int | None = None, cols: int | None = None) -> np.ndarray:
    return finite_matrix(name, value, rows, cols, error=KalmanError)


def _vector(name: str, value, size: int) -> np.ndarray:
    return finite_vector(name, value, size, error=KalmanError)


def _model(A, C, G, Sq, Sr):
    """Check the model and noise factors of the filter; ``G=None`` is the identity."""
    A = _matrix("A", A)
    nx = A.shape[0]
    if A.shape != (nx, nx):
        raise KalmanError(f"A: expected a square matrix, got shape {A.shape}")
    C = _matrix("C", C, cols=nx)
    ny = C.shape[0]
    G = np.eye(nx) if G is None else _matrix("G", G, rows=nx)
    Sq = _matrix("Sq", Sq, rows=G.shape[1])
    Sr = _matrix("Sr", Sr, rows=ny)
    return A, C, G, Sq, Sr


def _frozen(arr: np.ndarray) -> np.ndarray:
    arr = np.array(arr, dtype=float)
    arr.setflags(write=False)
    return arr


# ---------------------------------------------------------------------------------------------
# the combined update (eqs 24-27)
# ---------------------------------------------------------------------------------------------


def _lower_factor(M: np.ndarray) -> np.ndarray:
    """Lower-triangular ``L`` (n x n, non-negative diagonal) with ``L L^T = M M^T``.

    The orthogonal transformation from the right of eq 26: Householder QR of ``M^T``
    (zero rows appended when ``M`` has fewer columns than rows, which leaves ``M M^T`` unchanged),
    ``M^T = Q [R; 0]``, ``L = R^T``.
    """
    n, m = M.shape
    W = np.zeros((max(m, n), n))
    W[:m, :] = M.T
    R = _triangularise(W)
    return R.T.copy()


def _triangularise(W: np.ndarray) -> np.ndarray:
    """Upper-triangular ``R`` (n x n) of ``W = Q [R; 0]`` (m x n, m >= n), non-negative diagonal.

    Householder QR as the C loop computes it (:mod:`controllers.numerics.linalg`); ``W`` is overwritten.
    """
    return householder_triangularise(W)


def _combined(A, C, G, Sq, Sr, S):
    """Pre-array of eq 25 triangularised (eq 26); returns the blocks ``Re, Kb, S_next`` and the
    Frobenius norm of the pre-array's first block row (the scale ``Re`` is measured on)."""
    ny = C.shape[0]
    AS = A @ S
    GQ = G @ Sq
    M = np.block(
        [
            [Sr, C @ AS, C @ GQ],
            [np.zeros((A.shape[0], Sr.shape[1])), AS, GQ],
        ]
    )
    scale = float(np.sqrt(np.sum(M[:ny] * M[:ny])))
    L = _lower_factor(M)
    return L[:ny, :ny], L[ny:, :ny], L[ny:, ny:], scale


def _gain(Re: np.ndarray, Kb: np.ndarray, scale: float) -> np.ndarray:
    """``kfg = Kb Re^-1`` (eq 27) by back substitution on ``Re^T kfg^T = Kb^T``."""
    ny = Re.shape[0]
    d = np.diagonal(Re)
    threshold = 10.0 * max(Re.shape[0] + Kb.shape[0], 1) * np.finfo(float).eps * scale
    bad = np.flatnonzero(d <= threshold)
    if bad.size or ny == 0:
        raise KalmanError(
            "Sr: the innovation covariance Rv + C P C^T is singular (diagonal of its factor Re = "
            f"{d.tolist()}, negligible at {bad.tolist()}); give the measurement noise factor full row rank "
            "or make C P C^T positive definite"
        )
    return solve_upper_triangular(Re.T, Kb.T).T


def sqrt_update(A, C, G, Sq, Sr, S):
    """One combined measurement and time update of the covariance factor (paper 000, eqs 24-27).

    The pre-array of eq 25,

        M = [[Sr, C A S, C G Sq],
             [0,  A S,   G Sq  ]]        ((ny + nx) x (r + s + q)),

    satisfies ``M M^T = [[Rv + C P C^T, C P], [P C^T, P]]`` with ``P = A S S^T A^T + G Qw G^T``
    (eq 24). It is triangularised by an orthogonal transformation from the right, i.e. by
    Householder QR of ``M^T`` (eq 26), into

        [[Re, 0,      0],
         [Kb, S_next, 0]]

    with the diagonal of the triangular factor non-negative (strictly positive when ``P`` and
    ``Rv + C P C^T`` are positive definite, and then the factor is unique). Reading the blocks of
    ``L L^T = M M^T``: ``Re Re^T = Rv + C P C^T``, ``Kb Re^T = P C^T`` and
    ``S_next S_next^T = P - Kb Kb^T = P - P C^T (C P C^T + Rv)^-1 C P``.

    Parameters
    ----------
    A : array_like, shape (nx, nx)
        State matrix of the discrete model.
    C : array_like, shape (ny, nx)
        Output matrix.
    G : array_like, shape (nx, nw), or None
        Noise input matrix; ``None`` means the identity (noise enters every state, ``nw = nx``).
    Sq : array_like, shape (nw, q)
        Any square root of the process-noise covariance, ``Qw = Sq Sq^T``; rectangular or singular
        factors are fine.
    Sr : array_like, shape (ny, r)
        Any square root of the measurement-noise covariance, ``Rv = Sr Sr^T``.
    S : array_like, shape (nx, s)
        Square root of the filtered covariance ``Sigma(k|k) = S S^T``; need not be square or
        triangular.

    Returns
    -------
    S_next : ndarray, shape (nx, nx)
        Lower-triangular square root of the next filtered covariance ``Sigma(k+1|k+1)``.
    Re : ndarray, shape (ny, ny)
        Lower-triangular square root of the innovation covariance of ``y(k+1)``,
        ``Re Re^T = Rv + C P C^T``.
    kfg : ndarray, shape (nx, ny)
        Filter gain ``kfg = Kb Re^-1 = P C^T (C P C^T + Rv)^-1`` for the measurement ``y(k+1)``
        (eq 27). The paper writes eq 27 as ``((inv)^-1 k)^T`` with scalar ``inv = Re`` (SISO);
        ``Kb Re^-1`` is its matrix form (the order matters when ``ny > 1``).

    Raises
    ------
    KalmanError
        Shapes that do not fit, non-finite entries, or a singular innovation covariance (then no
        gain exists; the message names ``Sr``).
    """
    A, C, G, Sq, Sr = _model(A, C, G, Sq, Sr)
    S = _matrix("S", S, rows=A.shape[0])
    Re, Kb, S_next, scale = _combined(A, C, G, Sq, Sr, S)
    return S_next, Re, _gain(Re, Kb, scale)


# ---------------------------------------------------------------------------------------------
# steady state
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class KalmanGain:
    """Result of :func:`steady_state` (arrays are read-only).

    Attributes
    ----------
    filter_gain : ndarray, shape (nx, ny)
        ``kfg = P C^T (C P C^T + Rv)^-1`` (eq 27): the corrector gain of eq 29. MATLAB's
        ``kalman`` returns this one (as ``M``).
    predictor_gain : ndarray, shape (nx, ny)
        ``A kfg``: the gain of the single-structure predictor of eq 28. python-control's ``dlqe``
        returns this one (as ``L``).
    P : ndarray, shape (nx, nx)
        Predicted (a priori) covariance ``P(k+1|k)`` the gain was computed from; at convergence
        the solution of ``solve_discrete_are(A.T, C.T, G Qw G.T, Rv)``. Symmetric by construction.
    S : ndarray, shape (nx, nx)
        Lower-triangular square root of the filtered covariance after the last update,
        ``S S^T = P - kfg C P``; pass it as ``S0`` to warm-start the next call.
    Re : ndarray, shape (ny, ny)
        Lower-triangular square root of the innovation covariance ``C P C^T + Rv``.
    iterations : int
        Combined updates performed.
    converged : bool
        Whether the stopping test of :func:`steady_state`, ``||K_j - K_(j-1)||_F <= tol ||K_j||_F``
        on the filter gains of the last two updates, was met.
    change : float
        ``||K_j - K_(j-1)||_F / ||K_j||_F`` of the last update (0 when both are zero; ``inf`` after a
        single update, which has no gain to compare with).
    """

    filter_gain: np.ndarray
    predictor_gain: np.ndarray
    P: np.ndarray
    S: np.ndarray
    Re: np.ndarray
    iterations: int
    converged: bool
    change: float


def steady_state(A, C, Sq, Sr, G=None, S0=None, tol: float = 1e-12, max_iter: int = 10_000) -> KalmanGain:
    """Steady-state Kalman gain by repeated square-root combined updates (paper 000, eqs 25-27).

    Iterates :func:`sqrt_update` with ``S <- S_next``, each update ``j`` giving the filter gain
    ``K_j`` of its predicted covariance, and stops at the first update ``j >= 2`` of this call with

        ||K_j - K_(j-1)||_F <= tol ||K_j||_F

    (the paper's ``S_{k+1} = S_k``, tested on the quantity the filter uses), or after ``max_iter``
    updates. The first update of a call has no gain to compare with and never stops it. Starting
    from ``S0 = 0`` this is the Riccati recursion from ``P(1|0) = G Qw G^T``, which converges to the
    stabilising DARE solution whenever ``(C, A)`` is detectable and ``(A, G Sq)`` has no
    uncontrollable mode on the unit circle.

    Error left at the stop: near the fixed point the gain's change shrinks by ``r = rho^2`` per
    update, ``rho`` the spectral radius of the estimator's closed loop ``A - A kfg C`` on the part
    of the state that ``C`` sees (the part that enters the gain), so the gain returned is within
    about ``tol r / (1 - r)`` of the steady-state gain, relative in the Frobenius norm.

    Why the test does not hang on rounding: the gain's own rounding stays at a few epsilons of
    it (3e-16 measured on the shipped robots), far below any usable ``tol``, while the factor also
    carries the covariance of modes ``C`` does not see and nothing damps, where rounding
    accumulates as a random walk (docs/conventions.md section 8).

    A small ``max_iter`` with ``S0`` the previous sample's ``S`` is the iteration "spread in time"
    (paper 000, Fig 5 note): a few sweeps per sample, reported as not converged rather than raised.

    Parameters
    ----------
    A : array_like, shape (nx, nx)
    C : array_like, shape (ny, nx)
    Sq : array_like, shape (nw, q)
        Square root of the process-noise covariance, ``Qw = Sq Sq^T`` (rectangular or singular).
    Sr : array_like, shape (ny, r)
        Square root of the measurement-noise covariance, ``Rv = Sr Sr^T``.
    G : array_like, shape (nx, nw), optional
        Noise input matrix; default the identity (``nw = nx``).
    S0 : array_like, shape (nx, s), optional
        Initial filtered covariance factor (warm start); default zero.
    tol : float, optional
        Relative stopping tolerance on the change of the filter gain between two updates, positive.
    max_iter : int, optional
        Maximum number of combined updates, at least 1 (at least 2 for the test to be made).

    Returns
    -------
    KalmanGain
        Gains, covariances, iteration count and convergence flag.

    Raises
    ------
    KalmanError
        Shapes that do not fit, non-finite entries, a bad ``tol`` or ``max_iter``, or a singular
        innovation covariance; without ``S0``, also a model for which no steady state exists
        (:func:`controllers.estimation.estimability.problem`: singular ``Sr Sr^T``, ``(A, C)`` not
        detectable, ``(A, G Sq)`` not stabilisable); a covariance that is not finite at the end.
    """
    A, C, G, Sq, Sr = _model(A, C, G, Sq, Sr)
    nx = A.shape[0]
    S = np.zeros((nx, nx)) if S0 is None else _matrix("S0", S0, rows=nx)
    if isinstance(tol, bool) or not isinstance(tol, (int, float)) or not (np.isfinite(tol) and tol > 0):
        raise KalmanError(f"tol: expected a positive finite number, got {tol!r}")
    if isinstance(max_iter, bool) or not isinstance(max_iter, (int, np.integer)) or max_iter < 1:
        raise KalmanError(f"max_iter: expected an integer >= 1, got {max_iter!r}")

    if S0 is None:   # a first solve; warm-started sweeps of a time-varying model are not re-checked
        reason = _estimability.problem(A, C, G, Sq, Sr)
        if reason is not None:
            raise KalmanError(reason)
    with np.errstate(all="ignore"):   # an overflow is reported below as a non-finite covariance
        iterations, converged, change, kfg, Re, Kb, S = _iterate(A, C, G, Sq, Sr, S, float(tol), int(max_iter))
        post = np.hstack([Kb, S])
        P = post @ post.T
        P = 0.5 * (P + P.T)
    if not (np.all(np.isfinite(S)) and np.all(np.isfinite(P)) and np.all(np.isfinite(kfg))):
        raise KalmanError(f"A: the covariance is not finite after {iterations} updates (the model is not "
                          "detectable from C, or its numbers overflow)")
    return KalmanGain(
        filter_gain=_frozen(kfg),
        predictor_gain=_frozen(A @ kfg),
        P=_frozen(P),
        S=_frozen(S),
        Re=_frozen(Re),
        iterations=iterations,
        converged=converged,
        change=float(change),
    )


def _gain_test(kfg: np.ndarray, previous: np.ndarray | None, tol: float) -> tuple[bool, float]:
    """The stopping test of :func:`steady_state` on one update: ``(met, change)``.

    ``kfg`` (nx, ny) is the update's gain, ``previous`` that of the update before it in the same
    call, or ``None`` for the first (not met, change ``inf``: nothing to compare with). ``met`` is
    ``||kfg - previous||_F <= tol ||kfg||_F``; ``change`` the ratio of the two norms (0 when both
    are zero).
    """
    if previous is None:
        return False, np.inf
    size = float(np.sqrt(np.sum(kfg * kfg)))
    d = kfg - previous
    diff = float(np.sqrt(np.sum(d * d)))
    change = diff / size if size > 0.0 else (0.0 if diff == 0.0 else np.inf)
    return diff <= tol * size, change


def _iterate(A, C, G, Sq, Sr, S, tol: float, max_iter: int):
    """The updates of :func:`steady_state` from ``S``: ``(iterations, converged, change, kfg, Re, Kb, S)``,
    in the order of ``controllers/clib/loop_kalman.c``: the factor's finiteness, the gain, the test."""
    converged, change, previous = False, np.inf, None
    for iterations in range(1, max_iter + 1):
        try:
            Re, Kb, S, scale = _combined(A, C, G, Sq, Sr, S)
        except LinalgError:   # the pre-array overflowed: reported by the caller as not finite
            S = np.full_like(S, np.nan)
        if not np.all(np.isfinite(S)):
            kfg = np.full((A.shape[0], C.shape[0]), np.nan)
            Re, Kb = np.full((C.shape[0],) * 2, np.nan), kfg
            break
        kfg = _gain(Re, Kb, scale)
        converged, change = _gain_test(kfg, previous, tol)
        if converged:
            break
        previous = kfg
    return iterations, converged, change, kfg, Re, Kb, S


# ---------------------------------------------------------------------------------------------
# observers (eqs 28-30)
# ---------------------------------------------------------------------------------------------


class _Observer:
    """Common part of the two observer structures: model, gain, state and calling convention.

    Calling convention (causal closed loop)
    ---------------------------------------
    At sample ``k`` the controller needs the estimate before ``u(k)`` is known. One call per
    sample,

        X_hat = observer.step(y(k), u(k-1))

    first completes the time update with ``u(k-1)``, the input applied over the interval from
    sample ``k-1`` to ``k`` (the value handed to the plant one call earlier; for the incremental
    model, the increment ``du(k-1)``), then takes in the measurement ``y(k)`` and returns the
    estimate the controller uses to compute ``u(k)``. On the first call there is no previous
    interval: ``u`` must be ``None`` and the initial estimate ``x0 = X(0|-1)`` is the prior.

    ``step`` is the two halves ``predict(u(k-1))`` (skipped when ``u is None``) and
    ``correct(y(k))``; they may also be called separately, alternating, starting with
    ``correct``.

    Time-varying models: ``update(A, B, C, gain)`` after ``step`` at sample ``k`` replaces the
    model and gain; the next ``step`` propagates with the new ``A, B`` (the model the controller
    used for ``u(k)``) and corrects with the new ``C`` and gain. The correction ``kfg e(k)`` of a
    measurement always uses the gain in force when that measurement was taken in, so the two
    structures stay the same recursion for ``X(k+1|k)``.
    """

    def __init__(self, A, B, C, gain, x0):
        self._set_model(A, B, C, gain)
        self._x_prior = _vector("x0", x0, self.nx)
        self._x_filtered: np.ndarray | None = None
        self._innovation: np.ndarray | None = None
        self._correction: np.ndarray | None = None
        self._awaiting = "correct"

    # -- model -----------------------------------------------------------------------------

    def _set_model(self, A, B, C, gain, *, check_size: bool = False) -> None:
        A = _matrix("A", A)
        nx = A.shape[0]
        if A.shape != (nx, nx):
            raise KalmanError(f"A: expected a square matrix, got shape {A.shape}")
        if check_size and nx != self.nx:
            raise KalmanError(f"A: expected shape ({self.nx}, {self.nx}) (the state size), got {A.shape}")
        B = _matrix("B", B, rows=nx)
        C = _matrix("C", C, cols=nx)
        if check_size and B.shape[1] != self.nu:
            raise KalmanError(f"B: expected {self.nu} columns (the input size), got shape {B.shape}")
        if check_size and C.shape[0] != self.ny:
            raise KalmanError(f"C: expected {self.ny} rows (the output size), got shape {C.shape}")
        ny = C.shape[0]
        kfg = gain.filter_gain if isinstance(gain, KalmanGain) else gain
        kfg = _matrix("gain", kfg, rows=nx, cols=ny)
        self.A, self.B, self.C = A, B, C
        self.filter_gain = kfg
        self.predictor_gain = A @ kfg
        self.nx, self.nu, self.ny = nx, B.shape[1], ny

    def update(self, A, B, C, gain) -> None:
        """Replace model and gain (time-varying model, paper 000 Fig 5); sizes must not change.

        Parameters
        ----------
        A : array_like, shape (nx, nx)
        B : array_like, shape (nx, nu)
        C : array_like, shape (ny, nx)
        gain : KalmanGain or array_like, shape (nx, ny)
            A :class:`KalmanGain` (its ``filter_gain`` is used) or an explicit *filter* gain
            ``kfg``; the predictor structure forms ``A kfg`` itself.
        """
        self._set_model(A, B, C, gain, check_size=True)

    # -- state -----------------------------------------------------------------------------

    @property
    def x_prior(self) -> np.ndarray:
        """The current a priori estimate ``X(k|k-1)`` (after ``predict``, or ``x0`` at start)."""
        return self._x_prior.copy()

    @property
    def x_filtered(self) -> np.ndarray | None:
        """``X(k|k)`` of the last ``correct`` (eq 29), or ``None`` before the first one."""
        return None if self._x_filtered is None else self._x_filtered.copy()

    @property
    def innovation(self) -> np.ndarray | None:
        """``y(k) - C X(k|k-1)`` of the last ``correct``, or ``None`` before the first one."""
        return None if self._innovation is None else self._innovation.copy()

    # -- the two halves and the step -------------------------------------------------------

    def correct(self, y) -> np.ndarray:
        """Take in ``y(k)``; return the estimate the controller uses at sample ``k``."""
        if self._awaiting != "correct":
            raise KalmanError("y: correct() called twice without predict(u) in between (one measurement per sample)")
        y = _vector("y", y, self.ny)
        e = y - self.C @ self._x_prior
        self._innovation = e
        self._correction = self.filter_gain @ e
        self._x_filtered = self._x_prior + self._correction
        self._awaiting = "predict"
        return self._for_control()

    def predict(self, u) -> None:
        """Time update with ``u(k)``, the input applied from sample ``k`` to ``k+1``."""
        if self._awaiting != "predict":
            raise KalmanError("u: predict() before the measurement of this sample was taken in (call correct(y) first)")
        u = _vector("u", u, self.nu)
        self._x_prior = self._propagate(u)
        self._awaiting = "correct"

    def step(self, y, u=None) -> np.ndarray:
        """One sample: ``predict(u)`` with ``u = u(k-1)`` (``None`` on the first call), then ``correct(y(k))``.

        Parameters
        ----------
        y : array_like, shape (ny,)
            Measured output ``y(k)``.
        u : array_like, shape (nu,), or None
            Input applied over the previous interval, ``u(k-1)`` (for the incremental model the
            increment ``du(k-1)``); ``None`` on the first call only.

        Returns
        -------
        ndarray, shape (nx,)
            The estimate for computing ``u(k)``: ``X(k|k-1)`` for :class:`PredictorObserver`,
            ``X(k|k)`` for :class:`CorrectorPredictorObserver`.
        """
        if u is None:
            if self._awaiting == "predict":
                raise KalmanError("u: expected u(k-1), the input applied since the last step; None is only for the first step")
        else:
            if self._awaiting == "correct" and self._x_filtered is None:
                raise KalmanError("u: expected None on the first step (x0 is already the prior X(0|-1)); got an input")
            self.predict(u)
        return self.correct(y)

    def _for_control(self) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def _propagate(self, u: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError


class PredictorObserver(_Observer):
    """Single-structure predictor (paper 000, eq 28).

        X(k+1|k) = A X(k|k-1) + A kfg (y(k) - C X(k|k-1)) + B u(k)

    The controller uses the delayed estimate ``X(k|k-1)``: ``step(y(k), u(k-1))`` returns
    ``X(k|k-1)``, which does not depend on ``y(k)`` (the measurement enters the next prediction).

    Parameters
    ----------
    A : array_like, shape (nx, nx)
    B : array_like, shape (nx, nu)
    C : array_like, shape (ny, nx)
        The observer's model (for the incremental algorithm the augmented ``A_g, B_g, C_g`` of
        eq 5, state ``X_g = [X; u(k-1)]``, input ``du``).
    gain : KalmanGain or array_like, shape (nx, ny)
        A :class:`KalmanGain` or an explicit *filter* gain ``kfg``; the predictor gain ``A kfg``
        is formed here.
    x0 : array_like, shape (nx,)
        Initial estimate ``X(0|-1)``.

    The calling convention (``step(y(k), u(k-1))``) is in the module docstring.
    """

    def _for_control(self) -> np.ndarray:
        return self._x_prior.copy()

    def _propagate(self, u: np.ndarray) -> np.ndarray:
        # A kfg (y(k) - C X(k|k-1)) evaluated as A (kfg e): the measurement y(k) is weighted with
        # the gain in force when it was taken in, also after update() for a time-varying model.
        return self.A @ self._x_prior + self.A @ self._correction + self.B @ u


class CorrectorPredictorObserver(_Observer):
    """Two-part corrector-predictor (paper 000, eqs 29-30).

        X(k|k)   = X(k|k-1) + kfg (y(k) - C X(k|k-1))      (corrector, eq 29)
        X(k+1|k) = A X(k|k) + B u(k)                        (predictor, eq 30)

    The controller uses the corrected estimate ``X(k|k)``: ``step(y(k), u(k-1))`` returns it.

    Parameters
    ----------
    A, B, C, gain, x0
        As for :class:`PredictorObserver`.

    The calling convention (``step(y(k), u(k-1))``) is in the module docstring.
    """

    def _for_control(self) -> np.ndarray:
        return self._x_filtered.copy()

    def _propagate(self, u: np.ndarray) -> np.ndarray:
        return self.A @ self._x_filtered + self.B @ u
