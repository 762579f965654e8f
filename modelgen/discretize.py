"""Zero-order-hold discretisation (paper 001, eq 21; docs/conventions.md section 6).

``X' = Ac X + Bc u (+ c)`` held over one sample ``Ts`` gives ``X(k+1) = A X(k) + B u(k) (+ e)`` with
``A = expm(Ac Ts)``, ``B = int_0^Ts expm(Ac t) dt Bc``, both read off one exponential of the
augmented matrix ``[[Ac, Bc], [0, 0]] Ts``. An affine term ``c`` is one more, constant, input.

The exponential is the scaling-and-squaring Pade approximant of degree 13 (Higham, "The scaling and
squaring method for the matrix exponential revisited", SIAM J. Matrix Anal. Appl. 26, 2005): scale by
``2^-s`` so that the 1-norm is at most ``theta_13 = 5.37``, take the diagonal Pade approximant, and
square ``s`` times. The numpy implementation below and the CasADi one used for generated C follow
the same steps.
"""

from __future__ import annotations

import math
import numbers

import casadi as ca
import numpy as np

from modelgen.errors import GpcgenError

# Coefficients b_0..b_13 of the degree-13 diagonal Pade approximant of exp (Higham 2005, Table 10.4).
PADE13 = (
    64764752532480000.0, 32382376266240000.0, 7771770303897600.0, 1187353796428800.0,
    129060195264000.0, 10559470521600.0, 670442572800.0, 33522128640.0, 1323241920.0,
    40840800.0, 960960.0, 16380.0, 182.0, 1.0,
)
THETA13 = 5.371920351148152
MAX_SQUARINGS = 40


class DiscretizationError(GpcgenError, ValueError):
    """Bad input to :func:`discretize`: names the argument, what was expected and what was given."""


def _squarings(norm1: float) -> int:
    if norm1 <= THETA13:
        return 0
    return int(math.ceil(math.log2(norm1 / THETA13)))


def expm(M: np.ndarray) -> np.ndarray:
    """Matrix exponential of a square array by scaling and squaring with Pade 13 (numpy)."""
    M = np.asarray(M, dtype=float)
    s = _squarings(float(np.abs(M).sum(axis=0).max()) if M.size else 0.0)
    if s > MAX_SQUARINGS:
        raise DiscretizationError(f"matrix exponential: 1-norm {np.abs(M).sum(axis=0).max():g} is too large")
    A = M / 2.0**s
    n = A.shape[0]
    b = PADE13
    eye = np.eye(n)
    A2 = A @ A
    A4 = A2 @ A2
    A6 = A4 @ A2
    U = A @ (A6 @ (b[13] * A6 + b[11] * A4 + b[9] * A2) + b[7] * A6 + b[5] * A4 + b[3] * A2 + b[1] * eye)
    V = A6 @ (b[12] * A6 + b[10] * A4 + b[8] * A2) + b[6] * A6 + b[4] * A4 + b[2] * A2 + b[0] * eye
    E = np.linalg.solve(V - U, V + U)
    for _ in range(s):
        E = E @ E
    return E


def _check_matrix(name: str, value, shape=None) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 1 and name in ("Bc", "c"):
        arr = arr.reshape(-1, 1)
    if arr.ndim != 2:
        raise DiscretizationError(f"{name}: expected a 2-D array, got shape {arr.shape}")
    if shape is not None and arr.shape != shape:
        raise DiscretizationError(f"{name}: expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise DiscretizationError(f"{name}: contains non-finite numbers")
    return arr


def discretize(Ac, Bc, Ts: float, c=None):
    """Zero-order-hold discretisation of ``X' = Ac X + Bc u (+ c)`` over one sample.

    Parameters
    ----------
    Ac : array_like, shape (nx, nx)
        Continuous state matrix (1/s).
    Bc : array_like, shape (nx, nu)
        Continuous input matrix.
    Ts : float
        Sampling period (s), positive and finite.
    c : array_like, shape (nx,), optional
        Constant affine term (for example gravity in the global robot model).

    Returns
    -------
    A : ndarray, shape (nx, nx)
        ``expm(Ac Ts)``.
    B : ndarray, shape (nx, nu)
        ``int_0^Ts expm(Ac t) dt Bc``.
    e : ndarray, shape (nx,)
        Only when ``c`` is given: the discrete affine term ``int_0^Ts expm(Ac t) dt c``.
    """
    Ac = _check_matrix("Ac", Ac)
    nx = Ac.shape[0]
    if Ac.shape != (nx, nx):
        raise DiscretizationError(f"Ac: expected a square matrix, got shape {Ac.shape}")
    Bc = _check_matrix("Bc", Bc)
    if Bc.shape[0] != nx:
        raise DiscretizationError(f"Bc: expected {nx} rows (as Ac), got {Bc.shape[0]}")
    if isinstance(Ts, bool) or not (isinstance(Ts, numbers.Real) and math.isfinite(Ts) and Ts > 0):
        raise DiscretizationError(f"Ts: expected a positive finite sampling period, got {Ts!r}")
    cols = [Bc]
    if c is not None:
        cc = _check_matrix("c", c)
        if cc.shape != (nx, 1):
            raise DiscretizationError(f"c: expected shape ({nx},), got {np.shape(c)}")
        cols.append(cc)
    inputs = np.hstack(cols)
    m = inputs.shape[1]
    aug = np.zeros((nx + m, nx + m))
    aug[:nx, :nx] = Ac * Ts
    aug[:nx, nx:] = inputs * Ts
    E = expm(aug)
    A = E[:nx, :nx]
    B = E[:nx, nx:nx + Bc.shape[1]]
    if c is None:
        return A, B
    return A, B, E[:nx, -1].copy()


# ---------------------------------------------------------------------------------------------
# CasADi version, for generated C
# ---------------------------------------------------------------------------------------------


def _pade13_terms(A):
    """``(V - U, V + U)`` of the degree-13 Pade approximant ``(V - U)^-1 (V + U)``."""
    n = A.shape[0]
    b = PADE13
    eye = ca.DM.eye(n)
    A2 = A @ A
    A4 = A2 @ A2
    A6 = A4 @ A2
    U = A @ (A6 @ (b[13] * A6 + b[11] * A4 + b[9] * A2) + b[7] * A6 + b[5] * A4 + b[3] * A2 + b[1] * eye)
    V = A6 @ (b[12] * A6 + b[10] * A4 + b[8] * A2) + b[6] * A6 + b[4] * A4 + b[2] * A2 + b[0] * eye
    return V - U, V + U


def _pade13_block(F, G):
    """``(Phi, Gamma)`` of the Pade-13 exponential of ``[[F, G], [0, 0]]`` without forming it.

    Powers of the augmented matrix keep its zero bottom rows, ``[[F, G], [0, 0]]^k =
    [[F^k, F^(k-1) G], [0, 0]]``, so every product is ``(nx x nx) (nx x (nx + m))``; the bottom rows of
    ``V`` are ``[0, b0 I]`` and those of ``U`` zero, so ``(V - U)^-1 (V + U)`` needs only the
    ``nx x nx`` solve ``Phi = P^-1 P'``, ``Gamma = P^-1 (Q' - Q)`` with ``V -+ U = [[P, Q], [0, b0 I]]``
    and ``[[P', Q'], ...]``.
    """
    nx, m = G.shape
    b = PADE13
    top_eye = ca.horzcat(ca.SX.eye(nx), ca.SX.zeros(nx, m))
    W = ca.horzcat(F, G)
    A2 = F @ W
    A4 = A2[:, :nx] @ A2
    A6 = A4[:, :nx] @ A2
    Y = A6[:, :nx] @ (b[13] * A6 + b[11] * A4 + b[9] * A2) + b[7] * A6 + b[5] * A4 + b[3] * A2
    Z = Y + b[1] * top_eye
    U = F @ Z + ca.horzcat(ca.SX.zeros(nx, nx), b[1] * G)
    V = A6[:, :nx] @ (b[12] * A6 + b[10] * A4 + b[8] * A2) + b[6] * A6 + b[4] * A4 + b[2] * A2 + b[0] * top_eye
    den, num = V - U, V + U
    sol = ca.solve(den[:, :nx], ca.horzcat(num[:, :nx], num[:, nx:] - den[:, nx:]))
    return sol[:, :nx], sol[:, nx:]


def zoh_function(name: str, nx: int, nu: int, affine: bool = False, max_squarings: int = 16) -> ca.Function:
    """CasADi Function ``name(Ac, Bc[, c], Ts) -> (A, B[, e])``: the ZOH of :func:`discretize`.

    The same scaling and squaring with Pade 13 as :func:`expm`, on the augmented matrix
    ``[[Ac, Bc, c], [0, 0, 0]] Ts``, but arranged for its block structure (:func:`_pade13_block`):
    only ``nx``-row products and one ``nx x nx`` solve, unrolled as scalar C. The number of squarings
    is chosen at run time from the 1-norm; each squaring ``[[Phi, Gamma], [0, I]]^2 =
    [[Phi^2, Phi Gamma + Gamma], [0, I]]`` is a switch between "square" and "keep", so the generated
    C holds one copy of each and does only the squarings the norm requires. Norms that would need
    more than ``max_squarings``, a sampling period ``Ts <= 0`` and non-finite inputs give NaN
    outputs: the caller treats them as a failed discretisation.
    """
    Ac = ca.SX.sym("Ac", nx, nx)
    Bc = ca.SX.sym("Bc", nx, nu)
    Ts = ca.SX.sym("Ts")
    cols = [Bc]
    args, names = [Ac, Bc], ["Ac", "Bc"]
    if affine:
        c = ca.SX.sym("c", nx)
        cols.append(c)
        args.append(c)
        names.append("c")
    args.append(Ts)
    names.append("Ts")
    m = nu + (1 if affine else 0)
    top = ca.horzcat(Ac, *cols) * Ts
    norm1 = ca.mmax(ca.sum1(ca.fabs(top)))
    s = ca.fmax(0, ca.ceil(ca.log(norm1 / THETA13) / math.log(2.0)))
    scaled = top / 2**s
    Phi, Gamma = _pade13_block(scaled[:, :nx], scaled[:, nx:])
    total = ca.sum1(ca.sum2(top))
    finite = ca.fabs(total) < ca.inf     # false for any NaN or infinite entry (fmax in the norm hides NaN)
    pade = ca.Function(f"{name}_pade", args, [Phi, Gamma, s, finite], {"cse": True})

    P = ca.SX.sym("Phi", nx, nx)
    Q = ca.SX.sym("Gamma", nx, m)
    keep = ca.Function(f"{name}_keep", [P, Q], [P, Q])
    square = ca.Function(f"{name}_square", [P, Q], [P @ P, P @ Q + Q], {"cse": True})
    step = ca.Function.conditional(f"{name}_step", [keep, square], keep)

    mx_args = [ca.MX.sym(nm, a.shape[0], a.shape[1]) for nm, a in zip(names, args)]
    Phi_v, Gamma_v, s_v, finite_v = pade(*mx_args)
    for k in range(max_squarings):
        Phi_v, Gamma_v = step(s_v > k, Phi_v, Gamma_v)
    # written as negations so that NaN (which compares false) counts as a failure too
    overflow = ca.logic_or(ca.logic_or(ca.logic_not(s_v <= max_squarings), ca.logic_not(mx_args[-1] > 0)),
                           ca.logic_not(finite_v))
    Phi_v = ca.if_else(overflow, ca.DM.nan(nx, nx), Phi_v)
    Gamma_v = ca.if_else(overflow, ca.DM.nan(nx, m), Gamma_v)
    outs = [Phi_v, Gamma_v[:, :nu]]
    out_names = ["A", "B"]
    if affine:
        outs.append(Gamma_v[:, nu])
        out_names.append("e")
    return ca.Function(name, mx_args, [ca.densify(o) for o in outs], names, out_names)
