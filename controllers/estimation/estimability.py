"""Can a steady-state Kalman filter exist for a noise model? Checked before any iteration.

The Riccati recursion of :func:`controllers.estimation.kalman.steady_state` starts from ``S = 0``, i.e. from
``P(1|0) = G Qw G^T``. Its covariance stays bounded and its gain makes the estimate error decay
(paper 000, eqs 25-27; the classical conditions of the filtering DARE) unless one of the
following holds, which :func:`problem` reports in words naming the argument:

- ``Sr Sr^T`` is singular: the innovation covariance ``C P C^T + Sr Sr^T`` is then singular
  wherever ``P`` is, and a noise-free output cannot be weighed against the model;
- **not detectable**: a mode of ``A`` with ``|lambda| >= 1`` in the unobservable subspace of
  ``(A, C)`` that the process noise ``G Sq`` excites, directly or through the observable states
  that drive it: its covariance grows without bound (linearly on the unit circle, geometrically
  outside), and a relative stopping rule would call it converged. Decided on the Kalman
  decomposition: the part of the state that the noise reaches (the range of the reachability
  matrix of ``(A, G Sq)``) and that ``C`` does not see (the null space of the observability
  matrix) is A-invariant; ``A`` restricted to it must have every eigenvalue strictly inside the
  unit circle;
- **not stabilisable**: a mode with ``|lambda| > 1`` that ``G Sq`` does not excite: the
  recursion from ``S = 0`` keeps its covariance zero, its gain stays zero, and any error of the
  estimate in that mode grows as ``|lambda|^k``.

A mode on the unit circle that is neither seen nor excited (an integrator of the model that
nothing drives and nothing measures) keeps covariance zero and an estimate error constant: it is
allowed. The shipped robot experiments have one on the global model (a voltage in the null
space of ``R^T T N``, see :func:`controllers.experiments.robot.loop_settings`): strictly, that
``(A, C)`` is not detectable, and it is allowed for this reason.

The decomposition works on subspaces, not on single eigenvectors, so an eigenvalue of geometric
multiplicity above one (the shipped robot models have eigenvalue 1 many times) with a seen but
unexcited direction and an unseen but excited one (``A = I``, ``C = [1, 0]``, ``G Sq = [0; 1]``)
is refused, as it must be.

Tolerances (from the conditioning): eigenvalues of a Jordan block of size 2 at 1 (a position
and its velocity) are computed to about ``sqrt(eps ||A||)``, 1.5e-8 for ``||A|| = 1``; a modulus
within ``MODULUS_TOL = 1e-6`` (two orders above) of 1 counts as on the unit circle. The PBH
matrices are built with the rows of ``C`` and the columns of ``G Sq`` scaled to unit norm (the
test is about directions, not about the noise's size) and ``A - lambda I`` relative to
``max(1, ||A||)``; a smallest singular value below ``RANK_TOL = 1e-6`` (the eigenvalue's own
error, two orders above) means rank deficient.
"""

from __future__ import annotations

import numpy as np

__all__ = ["MODULUS_TOL", "RANK_TOL", "measurement_noise_problem", "problem"]

#: Distance of ``|lambda|`` from 1 within which a mode counts as marginal (see the module docstring).
MODULUS_TOL = 1e-6
#: Smallest singular value of a scaled PBH matrix below which it counts as rank deficient.
RANK_TOL = 1e-6


def _unit_rows(M: np.ndarray) -> np.ndarray:
    norms = np.linalg.norm(M, axis=1, keepdims=True)
    return np.divide(M, norms, out=np.zeros_like(M), where=norms > 0)


def _smallest_singular(M: np.ndarray) -> float:
    return float(np.linalg.svd(M, compute_uv=False)[-1]) if min(M.shape) else 0.0


def measurement_noise_problem(Sr) -> str | None:
    """Why ``Sr Sr^T`` (ny x ny) is not positive definite, or None.

    It is positive definite iff ``Sr`` (ny, r) has full row rank; rank threshold: the rounding of
    an SVD, ``max(ny, r) eps s_max``.
    """
    Sr = np.asarray(Sr, dtype=float)
    ny = Sr.shape[0]
    s = np.linalg.svd(Sr, compute_uv=False) if Sr.size else np.zeros(0)
    if len(s) < ny or s[-1] <= max(Sr.shape) * np.finfo(float).eps * max(s[0], np.finfo(float).tiny):
        smallest = s[-1] if len(s) == ny and ny else 0.0
        return (f"Sr: the measurement-noise covariance Sr Sr^T must be positive definite (every output "
                f"noisy); its smallest singular value is {smallest:.3g}")
    return None


def _span(M: np.ndarray, tol: float) -> np.ndarray:
    """An orthonormal basis (columns) of the range of ``M``, singular values above ``tol`` of the largest."""
    if M.size == 0:
        return np.zeros((M.shape[0], 0))
    Uo, sv, _ = np.linalg.svd(M, full_matrices=False)
    if sv[0] == 0.0:
        return np.zeros((M.shape[0], 0))
    return Uo[:, sv > tol * sv[0]]


def _unseen_excited_mode(A: np.ndarray, Cu: np.ndarray, Gu: np.ndarray, scale: float):
    """An eigenvalue ``|lambda| >= 1 - MODULUS_TOL`` of the part of the state both reached by the noise
    and unseen by ``C`` (the intersection of the reachable and the unobservable subspaces), or None."""
    nx = A.shape[0]
    As = A / scale
    rows, P = [], Cu
    for _ in range(nx):                     # the observability matrix of (A / scale, C), rows unit-scaled
        rows.append(_unit_rows(P))
        P = P @ As
    O = np.vstack(rows)
    cols, P = [], Gu
    for _ in range(nx):                     # the reachability matrix of (A / scale, G Sq), columns unit-scaled
        cols.append(_unit_rows(P.T).T)
        P = As @ P
    R = _span(np.hstack(cols), RANK_TOL)    # reachable subspace (A-invariant)
    if R.shape[1] == 0:
        return None
    M = O @ R
    _, sv, Vt = np.linalg.svd(M)
    r = int(np.sum(sv > RANK_TOL * max(1.0, sv[0]))) if sv.size else 0
    if r == R.shape[1]:
        return None
    basis = _span(R @ Vt[r:].T, RANK_TOL)   # reachable and unobservable: A-invariant too
    for lam in np.linalg.eigvals(basis.T @ A @ basis):
        if abs(lam) >= 1.0 - MODULUS_TOL:
            return lam
    return None


def problem(A, C, G, Sq, Sr) -> str | None:
    """The reason no steady-state Kalman filter exists for this model, or None.

    Parameters
    ----------
    A : ndarray (nx, nx)
        Discrete state matrix (finite).
    C : ndarray (ny, nx)
    G : ndarray (nx, nw) or None
        Process-noise input (None: identity).
    Sq : ndarray (nw, q)
    Sr : ndarray (ny, r)

    Returns
    -------
    str or None
        A message naming the argument (``Sr``, ``C`` or ``Sq``) and the mode, or None.
    """
    A, C, Sq = (np.asarray(v, dtype=float) for v in (A, C, Sq))
    nx = A.shape[0]
    reason = measurement_noise_problem(Sr)
    if reason is not None:
        return reason
    GQ = Sq if G is None else np.asarray(G, dtype=float) @ Sq
    scale = max(1.0, float(np.linalg.norm(A, 2)))
    Cu = _unit_rows(C)
    Gu = _unit_rows(GQ.T).T
    lam = _unseen_excited_mode(A, Cu, Gu, scale)
    if lam is not None:
        where = f"lambda = {complex(lam):.6g}, |lambda| = {abs(lam):.6g}"
        return (f"C: (A, C) is not detectable: the mode {where} is not seen by C and is excited by "
                f"the process noise G Sq, so its covariance grows without bound")
    for lam in np.linalg.eigvals(A):
        modulus = abs(lam)
        if modulus < 1.0 - MODULUS_TOL:
            continue
        shifted = (A - lam * np.eye(nx)) / scale
        excited = _smallest_singular(np.hstack([shifted, Gu])) > RANK_TOL
        where = f"lambda = {complex(lam):.6g}, |lambda| = {modulus:.6g}"
        if not excited and modulus > 1.0 + MODULUS_TOL:
            return (f"Sq: (A, G Sq) is not stabilisable: the unstable mode {where} is not excited by the "
                    f"process noise G Sq, so its gain stays zero and its estimate error grows")
    return None
