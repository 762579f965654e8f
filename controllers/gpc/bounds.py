"""Input, rate and soft output bounds of the state-space GPC (:class:`controllers.gpc.controller.GPC`).

The layout of the constrained problem (which rows, which slacks), its model-dependent rows and
least-distance matrix, and one constrained step: the bounds of the sample, the feasibility check
of the unconstrained sequence, the dual active-set solve of :mod:`controllers.gpc.qp` on the GPC's QR
factor, the projection of the first move onto the first step's hard bounds, and the per-bound
layout of the solver's working set and multipliers. The mathematics is documented on
:class:`controllers.gpc.controller.GPC`.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from controllers.numerics.arrays import real_array
from controllers.gpc import qp as _qp
from controllers.gpc.checks import GPCError, _finite_array, _integer, _matrix
from controllers.gpc.prediction import _forced, _markov

if TYPE_CHECKING:
    from controllers.gpc.problem import ModelArrays, PredictionProblem, WarmStart

__all__ = ["SLACK_REF", "ActiveBounds", "Constraints", "offset_bounds"]


# ---------------------------------------------------------------------------------------------
# constraints
# ---------------------------------------------------------------------------------------------

#: The soft bounds' slack ``s`` of output ``l`` costs ``soft_weight * s + (soft_weight / s_ref) s^2``
#: with ``s_ref = SLACK_REF * scale_l`` and ``scale_l`` the largest magnitude among the output's
#: finite bounds and their difference (1 if that is 0). The quadratic part is needed for strict
#: convexity (the dual method needs it); at a violation ``s`` it is ``s / s_ref`` of the linear one,
#: below 0.1 % up to violations of ``0.1 * scale_l``. It does not change the exactness: at ``s = 0``
#: its gradient vanishes.
SLACK_REF = 100.0


@dataclass(frozen=True)
class ActiveBounds:
    """Per-bound values in the layout of the constraints (activity flags or multipliers).

    Attributes
    ----------
    u : ndarray, shape (Nu, nu)
        Input bounds ``u_min <= u(k+j) <= u_max``, row ``j`` for step ``k+j``.
    du : ndarray, shape (Nu, nu)
        Rate bounds ``du_min <= du(k+j) <= du_max``.
    z : ndarray, shape (N - N0, nz)
        Soft output bounds on ``z(k+N0+1+i) = Cz X(k+N0+1+i) + Dz u(k+N0+i)``, row ``i``; the lower and upper
        values are summed (both are non-zero only when ``z_min = z_max``).

    Activity is ``+1`` (upper), ``-1`` (lower) or ``0``; multipliers carry the same sign.
    Groups without any finite bound are all zeros.
    """

    u: np.ndarray
    du: np.ndarray
    z: np.ndarray


def _bound(name: str, value, n: int, what: str, default: float) -> np.ndarray:
    """A bound vector of ``n`` entries from None (no bound), a scalar or an array; inf allowed."""
    if value is None:
        return np.full(n, default)
    arr = real_array(name, value, GPCError, "numbers")  # refuses str, bool, None entries
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise GPCError(f"{name}: expected a scalar or shape ({n},) (one per {what}), got shape {arr.shape}")
    if np.any(np.isnan(arr)):
        raise GPCError(f"{name}: expected numbers or +-inf (no bound), got NaN at {np.flatnonzero(np.isnan(arr)).tolist()}")
    if np.any(arr == -default):
        raise GPCError(
            f"{name}: expected a finite bound or {default:+} (no bound), got {-default:+} at "
            f"{np.flatnonzero(arr == -default).tolist()}, which no value satisfies"
        )
    return arr


def _bound_pair(lo_name: str, lo, hi_name: str, hi, n: int, what: str) -> tuple[np.ndarray, np.ndarray]:
    lo = _bound(lo_name, lo, n, what, -np.inf)
    hi = _bound(hi_name, hi, n, what, np.inf)
    if np.any(lo > hi):
        i = np.flatnonzero(lo > hi)
        raise GPCError(
            f"{lo_name}, {hi_name}: expected {lo_name} <= {hi_name}, got {lo[i].tolist()} > {hi[i].tolist()} "
            f"for {what}s {i.tolist()}"
        )
    return lo, hi


class Constraints:
    """The constant layout of the constrained problem (fixed at construction).

    Built from the validated bound arguments of :class:`controllers.gpc.controller.GPC` and the
    dimensions of its :class:`controllers.gpc.problem.PredictionProblem` ``p`` (its ``constraints``
    are not read).

    Decision ``x = [z; s]``: the ``Nu*nu`` decision entries of the unconstrained law, then one
    slack per finite ``z_min`` entry and one per finite ``z_max`` entry. Rows, in this order:
    rate bounds (``Nu*nu``, if any rate bound is finite), input bounds (``Nu*nu``, likewise), soft
    lower output rows (``(N-N0) * len(zlo)``), soft upper output rows (``(N-N0) * len(zhi)``), and
    the slacks' ``s >= 0``.

    ``ahead`` (shape ``(m,)``, int) reads a working set a step on: row ``r`` of the next solve takes
    the side of row ``ahead[r]`` of the last (used when :func:`shift_predicts` chose that start,
    ``WarmStart.shift``). A block of a kind (the ``nu`` rows of one move, the rows of one output
    step) is the time step of the last solve's next block; the last block of each kind (the held
    move, the last output step) and the slacks' rows keep their own.
    """

    def __init__(self, p: "PredictionProblem", u_min, u_max, du_min, du_max, Cz, z_min, z_max, soft_weight,
                 max_iter, u_out_min=None, u_out_max=None, Dz=None, max_active=None) -> None:
        nu, Nu, N, N0 = p.nu, p.Nu, p.N, p.N0
        self.u_min, self.u_max = _bound_pair("u_min", u_min, "u_max", u_max, nu, "input")
        self.uo_min, self.uo_max = _bound_pair("u_out_min", u_out_min, "u_out_max", u_out_max, nu, "input")
        self.has_uo = bool(np.any(np.isfinite(self.uo_min) | np.isfinite(self.uo_max)))
        self.du_min, self.du_max = _bound_pair("du_min", du_min, "du_max", du_max, nu, "input")
        if np.any(self.du_min > 0.0) or np.any(self.du_max < 0.0):
            raise GPCError(
                f"du_min, du_max: expected du_min <= 0 <= du_max (the input is held after the control "
                f"horizon, a zero increment must be allowed), got du_min = {self.du_min.tolist()}, "
                f"du_max = {self.du_max.tolist()}"
            )
        soft = z_min is not None or z_max is not None
        if Cz is None:
            self.Cz = None
            nz = p.ny
        else:
            self.Cz = _matrix("Cz", Cz, None, p.nx)
            nz = self.Cz.shape[0]
            if not soft:
                raise GPCError("Cz: expected z_min or z_max with it (Cz only selects the soft-bounded outputs)")
        self.nz = nz
        if Dz is None:
            self.Dz = None
        else:
            if not soft:
                raise GPCError("Dz: expected z_min or z_max with it (Dz is the input's part of the soft-bounded outputs)")
            self.Dz = _matrix("Dz", Dz, nz, nu)
        self.z_min, self.z_max = _bound_pair("z_min", z_min, "z_max", z_max, nz, "constrained output")
        self.zlo = np.flatnonzero(np.isfinite(self.z_min))
        self.zhi = np.flatnonzero(np.isfinite(self.z_max))
        self.ns = self.zlo.size + self.zhi.size
        w = _finite_array("soft_weight", soft_weight)
        if w.ndim == 0:
            w = np.full(nz, float(w))
        if w.shape != (nz,) or np.any(w <= 0.0):
            raise GPCError(f"soft_weight: expected a positive scalar or shape ({nz},), got {soft_weight!r}")
        self.soft_weight = w
        mi = _integer("max_iter", max_iter)
        if mi < 1:
            raise GPCError(f"max_iter: expected an iteration cap >= 1, got {mi}")
        self.max_iter = mi
        cap = 0 if max_active is None else _integer("max_active", max_active)
        if cap < 0:
            raise GPCError(f"max_active: expected None, 0 (the unknowns) or a positive cap, got {cap}")
        bounds = np.vstack([self.z_min, self.z_max, self.z_max - self.z_min])
        scale = np.max(np.where(np.isfinite(bounds), np.abs(bounds), 0.0), axis=0)
        scale[scale == 0.0] = 1.0
        s_ref = SLACK_REF * scale
        ws = np.concatenate([w[self.zlo], w[self.zhi]])
        self.rho = np.sqrt(ws / np.concatenate([s_ref[self.zlo], s_ref[self.zhi]]))
        self.c_slack = -ws / (2.0 * self.rho)  # ||rho s - c_s||^2 = ws s + rho^2 s^2 + const
        self.has_du = bool(np.any(np.isfinite(self.du_min) | np.isfinite(self.du_max)))
        self.has_u = bool(np.any(np.isfinite(self.u_min) | np.isfinite(self.u_max))) or self.has_uo
        self.any = self.has_du or self.has_u or self.ns > 0
        n = Nu * nu
        self.n = n
        self.max_active = n + self.ns if cap == 0 else min(cap, n + self.ns)  # more cannot be independent
        steps = N - N0
        r = 0
        self.sl_du = slice(r, r + (n if self.has_du else 0)); r = self.sl_du.stop
        self.sl_u = slice(r, r + (n if self.has_u else 0)); r = self.sl_u.stop
        self.sl_zlo = slice(r, r + steps * self.zlo.size); r = self.sl_zlo.stop
        self.sl_zhi = slice(r, r + steps * self.zhi.size); r = self.sl_zhi.stop
        self.sl_s = slice(r, r + self.ns); r = self.sl_s.stop
        self.m = r
        # the warm start a step on: row i of a block of moves or output steps takes the entry of
        # the next block's row i; the last block of each kind and the slacks' rows keep their own
        self.ahead = np.arange(r)
        kinds = ((self.sl_du, nu), (self.sl_u, nu), (self.sl_zlo, self.zlo.size), (self.sl_zhi, self.zhi.size))
        for sl, width in kinds:
            if sl.stop - sl.start > width:  # (an absent kind has no rows)
                self.ahead[sl.start : sl.stop - width] += width
        # the constant rows
        A = np.zeros((self.m, n + self.ns))
        eye = np.eye(n)
        if self.has_du:
            D = eye.copy()
            if not p.incremental:  # du(k+j) = u(k+j) - u(k+j-1)
                D[nu:, :-nu] -= eye[nu:, nu:]
            A[self.sl_du, :n] = D
        if self.has_u:
            # absolute: the input itself; incremental: u(k-1) + du(k) + ... + du(k+j)
            A[self.sl_u, :n] = eye if not p.incremental else np.kron(np.tril(np.ones((Nu, Nu))), np.eye(nu))
        nlo = self.zlo.size
        for i in range(steps):  # the slack columns of the soft rows
            for a, l in enumerate(self.zlo):
                A[self.sl_zlo.start + i * nlo + a, n + a] = 1.0
            for a, l in enumerate(self.zhi):
                A[self.sl_zhi.start + i * self.zhi.size + a, n + nlo + a] = -1.0
        A[self.sl_s, n:] = np.eye(self.ns)
        self.A_const = A
        self.cold = np.zeros(self.m, dtype=np.int8)
        self.cold[self.sl_s] = -1  # the slacks start at their bound s = 0 (dual feasible: soft_weight > 0)


def check_offsets(con: Constraints | None, N: int, nu: int, z_offset, u_offset) -> tuple:
    """``z_offset`` (N, nz) and ``u_offset`` (nu,) of :meth:`controllers.gpc.controller.GPC.solve` as
    arrays (None stays None), refused without the bounds they offset or in another shape."""
    if z_offset is not None:
        if con is None or not con.ns:
            raise GPCError("z_offset: expected None without soft output bounds (there is no z to offset)")
        z_offset = _finite_array("z_offset", z_offset)
        if z_offset.shape != (N, con.nz):
            raise GPCError(f"z_offset: expected shape ({N}, {con.nz}) (N, nz), got {z_offset.shape}")
    if u_offset is not None:
        if con is None or not con.has_uo:
            raise GPCError("u_offset: expected None without u_out_min or u_out_max (there is no applied input to offset)")
        u_offset = _finite_array("u_offset", u_offset)
        if u_offset.shape != (nu,):
            raise GPCError(f"u_offset: expected shape ({nu},) (nu: the output offset of this step), got {u_offset.shape}")
    return z_offset, u_offset


def offset_bounds(con: Constraints, v0) -> Constraints:
    """``con`` with the input bounds of one step: ``[u_min, u_max]`` joined with the applied-input
    bounds ``u_out_min - v0 <= u <= u_out_max - v0`` input by input (the tighter side holds; where
    the two intervals do not meet, the point of the ``u_out`` interval nearest ``[u_min, u_max]``),
    as ``gpcgen_bounds_offset`` of controllers/clib/bounds.c. ``con`` itself without ``u_out`` bounds.

    Parameters
    ----------
    con : Constraints
    v0 : ndarray, shape (nu,)
        The output offset at the step's estimate (the applied input is ``u + v0``).
    """
    if not con.has_uo:
        return con
    oa, ob = con.uo_min - v0, con.uo_max - v0
    lo, hi = np.maximum(con.u_min, oa), np.minimum(con.u_max, ob)
    apart = lo > hi
    near = np.where(con.u_min > ob, ob, oa)
    out = copy.copy(con)
    out.u_min, out.u_max = np.where(apart, near, lo), np.where(apart, near, hi)
    return out


def held_input_response(p: "PredictionProblem", arrays: "ModelArrays", delta: np.ndarray) -> np.ndarray:
    """``(N, nz)``: the response of ``z`` to the input ``delta`` (nu,) held from ``k`` on, from a zero
    state (the shift of the soft rows' free response for ``z_applied``)."""
    nx = p.nx
    A, B, Cz = arrays.A[:nx, :nx], arrays.B[:nx, :], _cz_original(p, arrays)
    out = np.empty((p.N, p.constraints.nz))
    x = np.zeros(nx)
    for i in range(p.N):
        x = A @ x + B @ delta
        out[i] = Cz @ x
    return out


class BoundRows:
    """The constraint rows of one model as the active set reads them (:func:`controllers.gpc.qp.solve_rows`).

    ``A`` the rows over ``[z; s]``, ``R`` the factor ``R_ext``; a least-distance row is made by a
    forward substitution when the solver asks for it (for a side it chooses or warm-starts, or for
    the norm of a row it finds violated).
    """

    def __init__(self, A: np.ndarray, R: np.ndarray) -> None:
        self.A, self.R = A, R
        self.m, self.n = A.shape

    def times(self, x: np.ndarray) -> np.ndarray:
        """``A x``."""
        return self.A @ x

    def ldrow(self, i: int) -> np.ndarray:
        """``M_i = R^-T a_i`` (``R^T M_i = a_i`` by forward substitution)."""
        return _qp.ldp_matrix(self.R, self.A[i : i + 1])[0]

    def ldrows(self, idx: np.ndarray) -> np.ndarray:
        """The rows ``M_i`` of ``idx`` at once, shape (len(idx), n)."""
        return _qp.ldp_matrix(self.R, self.A[idx])

    def solve(self, b: np.ndarray) -> np.ndarray:
        """``R^-1 b``."""
        return _qp._back(self.R, b)


def build_constraint_rows(p: "PredictionProblem", arrays: "ModelArrays") -> None:
    """Fill the model-dependent constraint rows of ``arrays`` (``con_A``, ``R_ext``, ``con_rows``, ``Fz``, ``Gz``)."""
    con = p.constraints
    n, N, N0, nu = con.n, p.N, p.N0, p.nu
    steps = N - N0
    A = con.A_const.copy()
    if con.ns:
        nz, nxp = con.nz, p.nx_pred
        Cp = np.zeros((nz, nxp))
        Cp[:, : p.nx] = _cz_original(p, arrays)
        Fz = np.empty((N * nz, nxp))
        Hz = np.empty((N, nz, nu))
        _markov(arrays.A, arrays.B, Cp, N, Fz, Hz)
        Gz = np.zeros((N * nz, n))
        _forced(Hz, Gz, N, p.Nu, not p.incremental)
        if con.Dz is not None:
            _input_part(Gz, con.Dz, N, p.Nu, p.incremental)
        arrays.Fz = Fz[N0 * nz :].copy()
        arrays.Gz = Gz[N0 * nz :].copy()
        Gzs = arrays.Gz.reshape(steps, nz, n)
        A[con.sl_zlo, :n] = Gzs[:, con.zlo, :].reshape(-1, n)
        A[con.sl_zhi, :n] = Gzs[:, con.zhi, :].reshape(-1, n)
    R_ext = np.zeros((n + con.ns, n + con.ns))
    R_ext[:n, :n] = np.triu(arrays.M[:n, :])
    R_ext[n:, n:] = np.diag(con.rho)
    arrays.con_A = A
    arrays.R_ext = R_ext
    arrays.con_rows = BoundRows(A, R_ext)

def _input_part(Gz: np.ndarray, Dz: np.ndarray, N: int, Nu: int, incremental: bool) -> None:
    """Add ``Dz u(k+i)`` to the rows of ``z(k+1+i)`` in ``Gz`` (N*nz, Nu*nu), ``i = 0..N-1``.

    Absolute: the decision block ``min(i, Nu - 1)`` (the last input held); incremental: the blocks
    ``0..min(i, Nu - 1)`` (``u(k+i) = u(k-1) + du(k) + ... + du(k+i)``; the constant ``Dz u(k-1)`` is
    added to the free response at the step).
    """
    nz, nu = Dz.shape
    for i in range(N):
        last = min(i, Nu - 1)
        for j in range(last if not incremental else 0, last + 1):
            Gz[i * nz : (i + 1) * nz, j * nu : (j + 1) * nu] += Dz


def _cz_original(p: "PredictionProblem", arrays: "ModelArrays") -> np.ndarray:
    """``Cz`` on the original state of the model in ``arrays``: the one given to its update, else the
    constructor's (``C`` when no ``Cz`` was given)."""
    if arrays.Cz is not None:
        return arrays.Cz
    return p.constraints.Cz if p.constraints.Cz is not None else arrays.C[:, : p.nx]


def solve_bounded(p: "PredictionProblem", arrays: "ModelArrays", warm: "WarmStart", X: np.ndarray, c: np.ndarray,
                  z_unc: np.ndarray, base: np.ndarray | None, given: bool, z_offset=None):
    """The constrained sequence, the projected first move if the solver stopped early, the extras.

    Starts from the working set ``warm.working`` (cold when None), a step on when ``warm.shift``
    (:attr:`Constraints.ahead`), and leaves the final one there with the choice for the next solve
    (:func:`shift_predicts`).
    """
    con, nu, n = p.constraints, p.nu, p.constraints.n
    Nu, steps = p.Nu, p.N - p.N0
    inc = p.incremental
    lo = np.full(con.m, -np.inf)
    hi = np.full(con.m, np.inf)
    check_first_step(p, base, given)
    if con.has_du:
        lo[con.sl_du] = np.tile(con.du_min, Nu)
        hi[con.sl_du] = np.tile(con.du_max, Nu)
        if not inc:  # du(k) = u(k) - u_prev
            lo[con.sl_du.start : con.sl_du.start + nu] += base
            hi[con.sl_du.start : con.sl_du.start + nu] += base
    if con.has_u:
        shift = np.tile(base, Nu) if inc else 0.0
        lo[con.sl_u] = np.tile(con.u_min, Nu) - shift
        hi[con.sl_u] = np.tile(con.u_max, Nu) - shift
    if con.ns:
        fz = (arrays.Fz @ X).reshape(steps, con.nz)
        if z_offset is not None:  # (N, nz), checked by GPC.solve
            fz = fz + z_offset[p.N0 :]
        if con.Dz is not None and inc:  # Dz u(k-1) of u(k+i) = u(k-1) + du(k) + ... + du(k+i)
            fz = fz + con.Dz @ base
        lo[con.sl_zlo] = (con.z_min[con.zlo] - fz[:, con.zlo]).reshape(-1)
        hi[con.sl_zhi] = (con.z_max[con.zhi] - fz[:, con.zhi]).reshape(-1)
        lo[con.sl_s] = 0.0
    # feasibility check of the unconstrained sequence (slacks at zero): no solve needed
    Az = arrays.con_A[:, :n] @ z_unc
    if np.all(Az >= lo) and np.all(Az <= hi):
        warm.working, warm.shift = None, False
        res_active = np.zeros(con.m, dtype=np.int8)
        res_mult = np.zeros(con.m)
        x = None
        iterations, status = 0, "optimal"
    else:
        c_ext = np.concatenate([c[:n], con.c_slack])
        kept = warm.working
        if kept is None:
            working = con.cold
        else:
            working = kept[con.ahead] if warm.shift else kept
        res = _qp.solve_rows(arrays.con_rows, c_ext, lo, hi, working=working, max_iter=con.max_iter,
                             max_active=con.max_active)
        warm.working = np.array(res.active)
        warm.shift = kept is not None and shift_predicts(con, kept, warm.working, warm.shift)
        x, res_active, res_mult = res.x, res.active, res.multipliers
        iterations, status = res.iterations, res.status.value
    z = z_unc if x is None else x[:n].copy()  # the unconstrained sequence itself when feasible
    move_fix = None
    if x is not None:
        # the first move into the first step's hard bounds: the iterate's when the solver
        # stopped early; after a solve, a change within the rounding its tolerance allows
        # (which grows with the data) so that u(k) always meets the bounds
        move_fix = project_first(p, z[:nu], base)
    slack = np.zeros(con.ns) if x is None else x[n:].copy()
    extra = dict(
        active=layout(p, res_active, np.int8),
        multipliers=layout(p, res_mult, float),
        iterations=int(iterations),
        slack=slack,
        status=status,
    )
    slack.flags.writeable = False
    return z, move_fix, extra


def shift_predicts(con: Constraints, kept: np.ndarray, final: np.ndarray, last: bool) -> bool:
    """Whether the next solve starts from ``final`` a step on: whether ``kept`` (the working set the
    last solve started from, taken as it was or a step on) read a step on misses fewer rows of
    ``final``, the set that solve ended at, than read as it is (a tie keeps the choice ``last``)."""
    on = int(np.count_nonzero(final != kept[con.ahead]))
    as_is = int(np.count_nonzero(final != kept))
    return on < as_is or (on == as_is and last)


def check_first_step(p: "PredictionProblem", base: np.ndarray | None, given: bool) -> None:
    """Refuse a ``u(k-1)`` from which no ``u(k)`` meets both the input and the rate bounds."""
    con = p.constraints
    if base is not None and con.has_du and con.has_u:
        first_lo = np.maximum(con.u_min, base + con.du_min)
        first_hi = np.minimum(con.u_max, base + con.du_max)
        if np.any(first_lo > first_hi):
            i = np.flatnonzero(first_lo > first_hi)
            name = "u_prev" if given else "X[nx:] (u(k-1); no u_prev given)"
            raise GPCError(
                f"{name}: expected u(k-1) within reach of [u_min, u_max] in one step of the rate "
                f"bounds, got u(k-1) = {base[i].tolist()} for inputs {i.tolist()} with u_min = "
                f"{con.u_min[i].tolist()}, u_max = {con.u_max[i].tolist()}, du_min = "
                f"{con.du_min[i].tolist()}, du_max = {con.du_max[i].tolist()}"
            )

def project_first(p: "PredictionProblem", move: np.ndarray, base: np.ndarray | None) -> np.ndarray:
    """The first move moved into the hard input and rate bounds of the first step (finite)."""
    con = p.constraints
    move = np.where(np.isfinite(move), move, 0.0)
    if p.incremental:
        du = np.clip(move, con.du_min, con.du_max)
        u = np.clip(base + du, con.u_min, con.u_max)
        if con.has_du:
            u = np.clip(u, base + con.du_min, base + con.du_max)
        return u - base
    u = np.clip(move, con.u_min, con.u_max)
    if con.has_du:
        u = np.clip(u, base + con.du_min, base + con.du_max)
    return u

def layout(p: "PredictionProblem", values: np.ndarray, dtype) -> ActiveBounds:
    """Per-constraint-row ``values`` (activity or multipliers) in the per-bound layout of :class:`ActiveBounds`."""
    con, Nu, nu, steps = p.constraints, p.Nu, p.nu, p.N - p.N0
    u = np.zeros((Nu, nu), dtype=dtype)
    du = np.zeros((Nu, nu), dtype=dtype)
    zz = np.zeros((steps, con.nz), dtype=dtype)
    if con.has_du:
        du[...] = values[con.sl_du].reshape(Nu, nu)
    if con.has_u:
        u[...] = values[con.sl_u].reshape(Nu, nu)
    if con.ns:
        zz[:, con.zlo] += values[con.sl_zlo].reshape(steps, con.zlo.size).astype(dtype)
        zz[:, con.zhi] += values[con.sl_zhi].reshape(steps, con.zhi.size).astype(dtype)
    for arr in (u, du, zz):
        arr.flags.writeable = False
    return ActiveBounds(u=u, du=du, z=zz)
