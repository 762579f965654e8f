"""Primal-dual interior-point method for the bounded GPC, Newton systems by the Riccati recursion.

The constrained criterion of :class:`controllers.gpc.controller.GPC` (hard input and rate bounds over the
``Nu`` moves, soft output bounds with one slack per output and side shared over the horizon and
the exact penalty ``soft_weight * s + (soft_weight / s_ref) s^2``; see :mod:`controllers.gpc.bounds`)
for ``solver="riccati"``: long horizons in time linear in ``N`` (docs/solvers.md section 5).

Problem and iteration
---------------------
With ``x = (v, s)`` (the decisions and the slacks) the problem is
``min Phi(x) = sum_j ||L_j z_j - e_j||^2`` subject to ``G_j z_j <= h_j`` stage by stage, where
``z_j = [v_j; xs_j]`` (stage state ``xs_j = [x(k+j); u(k+j-1); s]`` of :mod:`controllers.gpc.riccati`),
``L_j, e_j`` are the criterion's rows plus, at stage 0, the slack penalty rows
``||rho s - c_s||^2``, and the rows of ``G_j`` are the finite sides of the bounds at stage ``j``:
``du(k+j)``, ``u(k+j)`` for ``j < Nu``, ``z(k+j) = Cz x(k+j) + Dz u(k+j-1)`` (the stage state
``xs_j`` alone) minus or plus its slack for
``N0 < j <= N``, and ``-s <= 0`` at stage 0.

Mehrotra's predictor-corrector (Nocedal and Wright, Numerical Optimization, 2nd ed., algorithm
16.4) on ``G x + t = h``, ``t, lambda >= 0``, ``t_i lambda_i = sigma mu``. Eliminating ``dt`` and
``dlambda`` leaves ``(H + G^T W G) dx = ...`` with ``W = diag(lambda / t)``; since ``Phi`` is a
least-squares criterion, the new point ``x + dx`` is the minimiser of the stage-wise
least-squares problem ``Phi(x) + 1/2 sum_i w_i (g_i x - tau_i)^2`` with
``tau = h - 2 t + r_c / lambda`` (``r_c`` the complementarity residual of the step): the
criterion's stage rows plus the rows ``sqrt(w_i / 2) g_i`` per constraint. That is one
factorisation by :func:`controllers.gpc.riccati.factor` per iteration, and two solves (predictor and
corrector) on it. The shared slacks couple all stages; they are carried as constant states and
eliminated last, a Schur complement of size ``ns`` (:mod:`controllers.gpc.riccati`).

Stopping, with ``d`` the larger of ``max |grad Phi|`` and ``max |G|^T lambda``: primal residual
``|G x + t - h| <= TOL (1 + |h|)`` row by row, dual residual ``|grad Phi + G^T lambda| <= TOL (1 +
d)`` (by an adjoint pass over the stages), and complementarity row by row, either
``t_i <= TOL (1 + |h_i|)`` (the bound holds with equality to that accuracy) or ``lambda_i <= TOL
(1 + d)`` (its force is negligible). When these measures stop falling after reaching
:data:`TOL_STALL` (the barrier weights ``lambda / t`` grow to where rounding dominates), the best
iterate is returned. When they stop falling above it while the primal residual and the
complementarity are below ``TOL`` (only the dual residual is left: over a long horizon the rounding
of the gradient's adjoint sum, docs/solvers.md section 5), or when they are not finite, the best
iterate is returned with the status ``"max_iter"``: further iterations would only grow the barrier
weights until they overflow. The iteration cap ``max_iter`` of the controller counts iterations here.

Statuses: ``"optimal"`` or ``"max_iter"``. ``"infeasible"`` cannot occur: the soft bounds always
have a feasible slack, and once the first step's input is reachable (checked before, as by the
condensed solver) holding it meets the input and the rate bounds over the whole control horizon
(``du_min <= 0 <= du_max``). Whatever the status, the first move is projected onto the first
step's hard bounds (:func:`controllers.gpc.bounds.project_first`), so ``u`` is finite and inside
them.
"""

from __future__ import annotations

import numpy as np

from controllers.gpc import bounds as _bounds
from controllers.gpc import riccati as _ric

__all__ = ["TOL", "TOL_STALL", "solve_stagewise", "solve_bounded"]

#: Relative stopping tolerance of the scaled residuals (primal, dual, complementarity).
TOL = 1e-11
#: When the residuals stop falling (the rounding of ever larger barrier weights ``lambda / t``)
#: after reaching this, the best iterate is returned as optimal.
TOL_STALL = 1e-8
#: Fraction of the step to the boundary that is taken.
STEP_FRACTION = 0.995
#: Warm start: the previous solve's ``t`` and ``lambda`` raised to at least this share of
#: ``1 + |h|`` and of ``1 + max lambda`` (taken as they are, they sit on the boundary and the
#: iteration stalled on the robot; docs/solvers.md section 5 has the measurement).
WARM_SHIFT = 1e-1


class _StageConstraints:
    """Rows ``G_j``, bounds ``h_j`` and (con row, side) of every finite bound side, per stage.

    ``kinds[j]`` names stage ``j``'s rows in order, ``(kind, index, side)`` with the kinds ``"du"``,
    ``"u"`` (index: the input), ``"z"`` (the slack within its side) and ``"s"`` (``s >= 0``).
    """

    def __init__(self, p, arrays, model, X, base, z_offset) -> None:
        con, nu, nx, N, N0, Nu = p.constraints, p.nu, p.nx, p.N, p.N0, p.Nu
        n = model.Ad.shape[0]
        nxu = nx + nu
        inc = p.incremental
        self.G, self.h, self.row, self.side, self.kinds = [], [], [], [], []
        Cz = _bounds._cz_original(p, arrays)
        off_u = (base - X[nx:]) if inc else None  # the bounds' u(k-1) against the prediction's
        nlo = con.zlo.size
        for j in range(N + 1):
            width = n + (nu if j < Nu else 0)
            c0 = nu if j < Nu else 0
            Gs, hs, rs, ss, ks = [], [], [], [], []

            def add(a, lo, hi, r, kind):
                for l, (a_i, lo_i, hi_i, r_i) in enumerate(zip(a, lo, hi, r)):
                    if np.isfinite(hi_i):
                        Gs.append(a_i); hs.append(hi_i); rs.append(r_i); ss.append(1); ks.append((kind, l, 1))
                    if np.isfinite(lo_i):
                        Gs.append(-a_i); hs.append(-lo_i); rs.append(r_i); ss.append(-1); ks.append((kind, l, -1))

            if j < Nu and con.has_du:
                a = np.zeros((nu, width))
                a[:, :nu] = np.eye(nu)
                if not inc:  # du = u(k+j) - u(k+j-1)
                    a[:, c0 + nx : c0 + nxu] = -np.eye(nu)
                add(a, con.du_min, con.du_max, con.sl_du.start + j * nu + np.arange(nu), "du")
            if j < Nu and con.has_u:
                a = np.zeros((nu, width))
                a[:, :nu] = np.eye(nu)
                lo, hi = con.u_min, con.u_max
                if inc:  # u(k+j) = u(k+j-1) + du(k+j), shifted to the bounds' u(k-1)
                    a[:, c0 + nx : c0 + nxu] = np.eye(nu)
                    lo, hi = lo - off_u, hi - off_u
                add(a, lo, hi, con.sl_u.start + j * nu + np.arange(nu), "u")
            if j > N0 and con.ns:
                off = np.zeros(con.nz) if z_offset is None else z_offset[j - 1]
                Dz = np.zeros((con.nz, nu)) if con.Dz is None else con.Dz  # on u(k+j-1), xs_j's input part
                if inc:  # the bounds' u(k-1) against the prediction's
                    off = off + Dz @ off_u
                i = j - 1 - N0
                for a_idx, l in enumerate(con.zlo):  # z_min - s_lo <= z
                    a = np.zeros(width)
                    a[c0 : c0 + nx] = -Cz[l]
                    a[c0 + nx : c0 + nxu] = -Dz[l]
                    a[c0 + nxu + a_idx] = -1.0
                    Gs.append(a); hs.append(off[l] - con.z_min[l])
                    rs.append(con.sl_zlo.start + i * nlo + a_idx); ss.append(-1); ks.append(("z", a_idx, -1))
                for b_idx, l in enumerate(con.zhi):  # z <= z_max + s_hi
                    a = np.zeros(width)
                    a[c0 : c0 + nx] = Cz[l]
                    a[c0 + nx : c0 + nxu] = Dz[l]
                    a[c0 + nxu + nlo + b_idx] = -1.0
                    Gs.append(a); hs.append(con.z_max[l] - off[l])
                    rs.append(con.sl_zhi.start + i * con.zhi.size + b_idx); ss.append(1); ks.append(("z", b_idx, 1))
            if j == 0 and con.ns:  # s >= 0
                for k in range(con.ns):
                    a = np.zeros(width)
                    a[c0 + nxu + k] = -1.0
                    Gs.append(a); hs.append(0.0); rs.append(con.sl_s.start + k); ss.append(-1); ks.append(("s", k, -1))
            self.G.append(np.array(Gs).reshape(len(Gs), width))
            self.h.append(np.array(hs, dtype=float))
            self.row.append(np.array(rs, dtype=int))
            self.side.append(np.array(ss, dtype=int))
            self.kinds.append(tuple(ks))
        self.sizes = [h.size for h in self.h]
        self.m = sum(self.sizes)
        self.hv = np.concatenate(self.h)

    def values(self, v: np.ndarray, xs: np.ndarray) -> np.ndarray:
        """``G x`` over all stages, stacked (length ``m``)."""
        Nu = v.shape[0]
        out = [self.G[j] @ (np.concatenate([v[j], xs[j]]) if j < Nu else xs[j]) for j in range(len(self.G))]
        return np.concatenate(out)

    def split(self, a: np.ndarray) -> list:
        return np.split(a, np.cumsum(self.sizes)[:-1])

    def shifted(self, a: np.ndarray) -> np.ndarray:
        """``a`` (one entry per row, of the last solve) a stage on: stage ``j`` of this solve is the
        time step of the last solve's stage ``j + 1``, so its rows take that stage's entries where
        the two stages have the same rows (:attr:`kinds`), their own elsewhere (the last stage of
        each kind of bound)."""
        parts = self.split(a)
        last = len(parts) - 1
        return np.concatenate([parts[j + 1] if j < last and self.kinds[j] == self.kinds[j + 1] else parts[j]
                               for j in range(len(parts))])

    def shift_predicts(self, start, t: np.ndarray, lam: np.ndarray) -> bool:
        """Whether ``start`` (the ``t, lambda`` a solve started from) a stage on would have been
        nearer the point ``t, lam`` it ended at than as it is: it misses fewer rows' flag of whether
        the bound holds (``lambda > t``)."""
        on = lam > t
        held = start[1] > start[0]
        moved = self.shifted(start[1]) > self.shifted(start[0])
        return bool(np.count_nonzero(on != moved) < np.count_nonzero(on != held))


def _objective(model, L, e, con):
    """The criterion's rows with the slack penalty rows ``rho s`` (target ``c_s``) at stage 0."""
    n = model.Ad.shape[0]
    ns = model.ns
    L = list(L)
    e = list(e)
    if ns:
        width = L[0].shape[1]
        S = np.zeros((ns, width))
        S[:, width - ns :] = np.diag(con.rho)
        L[0] = np.vstack([L[0], S])
        e[0] = np.concatenate([e[0], con.c_slack])
    return L, e


def _gradient(model, L, e, Gc, lam_parts, v, xs):
    """``grad Phi + G^T lambda`` over ``(v, s)`` by an adjoint pass (the dual residual), and its scale.

    The scale is the larger of ``max |grad Phi|`` and ``max |G|^T |lambda|``: the magnitudes whose
    rounding the residual cannot get below.
    """
    N, Nu, nu, ns = model.N, model.Nu, model.nu, model.ns
    n = model.Ad.shape[0]
    mu = np.zeros(n)
    mu_phi = np.zeros(n)
    gv = np.zeros((Nu, nu))
    gv_phi = np.zeros((Nu, nu))
    scale = 0.0
    for j in range(N, -1, -1):
        z = np.concatenate([v[j], xs[j]]) if j < Nu else xs[j]
        lphi = 2.0 * L[j].T @ (L[j] @ z - e[j])
        lcon = Gc.G[j].T @ lam_parts[j]
        if lam_parts[j].size:
            scale = max(scale, float(np.max(np.abs(Gc.G[j]).T @ np.abs(lam_parts[j]))))
        if j == N:
            nxt, nxt_phi = np.zeros(n), np.zeros(n)
        else:
            A = model.Ad if j < Nu else model.At
            nxt, nxt_phi = A.T @ mu, A.T @ mu_phi
            if j < Nu:
                gv[j] = lphi[:nu] + lcon[:nu] + model.Bs.T @ mu
                gv_phi[j] = lphi[:nu] + model.Bs.T @ mu_phi
        c0 = nu if j < Nu else 0
        mu = lphi[c0:] + lcon[c0:] + nxt
        mu_phi = lphi[c0:] + nxt_phi
    r = np.concatenate([gv.ravel(), mu[n - ns :]])
    r_phi = np.concatenate([gv_phi.ravel(), mu_phi[n - ns :]])
    return r, max(float(np.max(np.abs(r_phi))), scale)


def _step_length(x: np.ndarray, dx: np.ndarray) -> float:
    """Largest ``a`` in (0, 1] with ``x + a dx >= 0``."""
    neg = dx < 0.0
    return min(1.0, float(np.min(-x[neg] / dx[neg]))) if np.any(neg) else 1.0


def _newton(model, L, e, Gc, w, v, xs):
    """Factor the Newton system's stage rows for the weights ``w`` at the point ``(v, xs)``.

    Returns a solver of the step: ``tau -> (dv, dxs)`` minimising the criterion's stage rows at
    ``x + dx`` plus ``1/2 sum_i w_i (g_i dx - tau_i)^2``, from ``dxs_0 = 0`` (the fixed part) with
    a free slack step. Solving for the step, not for the new point, keeps the rounding of ``dt``
    and ``dlambda`` proportional to the step, which vanishes at convergence.
    """
    sq = np.sqrt(w / 2.0)
    sqp = Gc.split(sq)
    rows = [np.vstack([L[j], sqp[j][:, None] * Gc.G[j]]) for j in range(len(L))]
    f = _ric.factor(model, rows, check=False)  # the criterion's own rows have full rank
    Nu = model.Nu
    res = [e[j] - L[j] @ (np.concatenate([v[j], xs[j]]) if j < Nu else xs[j]) for j in range(len(L))]
    zero = np.zeros(model.Ad.shape[0] - model.ns)

    def solve(tau):
        tp = Gc.split(sq * tau)
        dv, dxs, _ = _ric.solve(f, [np.concatenate([res[j], tp[j]]) for j in range(len(L))], zero)
        return dv, dxs
    return solve


def solve_stagewise(p, arrays, warm, X: np.ndarray, W: np.ndarray, base, given: bool, z_offset):
    """:meth:`controllers.gpc.controller.GPC.solve` for ``solver="riccati"``: the recursion, and with bounds this method.

    ``p``, ``arrays`` and ``warm`` are the controller's :class:`controllers.gpc.problem.PredictionProblem`,
    :class:`~controllers.gpc.problem.ModelArrays` and :class:`~controllers.gpc.problem.WarmStart`.
    Returns the decision vector ``(Nu*nu,)``, the criterion ``J`` at it (eq 9, without the slack
    penalty), the predicted outputs ``(N, ny)``, the projected first move (None without bounds)
    and the extra fields of :class:`controllers.gpc.controller.GPCSolution`.
    """
    model, L, f = arrays.stage
    x0 = X if p.incremental else np.concatenate([X, base if base is not None else np.zeros(p.nu)])
    e = _ric.criterion_targets(model, p.Qy, W, p.N0)
    v, xs, _ = _ric.solve(f, e, x0)
    move_fix, extra = None, {}
    if p.constraints is not None:
        v, xs, move_fix, extra = solve_bounded(p, arrays, warm, model, L, e, x0, X, base, given, z_offset, v, xs)
    cost, y = _ric.criterion(model, p.Qy, p.Qu, p.N0, W, v, xs)
    return v.ravel(), cost, y, move_fix, extra


def solve_bounded(p, arrays, warm, model, L, e, x0, X, base, given, z_offset, v_unc, xs_unc):
    """The bounded step by the interior-point method; returns ``v, xs, move_fix, extra`` (see :mod:`controllers.gpc.bounds`).

    Starts from the interior point ``warm.interior`` (``(t, lambda, shift)``, cold when None), a
    stage on when ``shift``, and leaves the final one there with the choice for the next solve
    (:meth:`_StageConstraints.shift_predicts`; docs/solvers.md section 5).
    """
    con = p.constraints
    _bounds.check_first_step(p, base, given)
    Gc = _StageConstraints(p, arrays, model, X, base, z_offset)
    h = Gc.hv
    gx = Gc.values(v_unc, xs_unc)
    if np.all(gx <= h):  # the unconstrained sequence (slacks at zero) meets every bound
        warm.interior = None
        zero = np.zeros(con.m)
        extra = dict(active=_bounds.layout(p, zero.astype(np.int8), np.int8),
                     multipliers=_bounds.layout(p, zero, float), iterations=0,
                     slack=_readonly(np.zeros(con.ns)), status="optimal")
        return v_unc, xs_unc, None, extra
    Lo, eo = _objective(model, L, e, con)
    m = Gc.m
    v, xs = v_unc, xs_unc
    # starting point (Nocedal and Wright, section 16.6): an affine step from t = lambda = 1,
    # shifted into the positive orthant; or the previous sample's t, lambda
    start = warm.interior
    if start is not None and start[0].shape == (m,):  # as it is or a stage on, moved into the interior
        t0, l0 = (Gc.shifted(start[0]), Gc.shifted(start[1])) if start[2] else start[:2]
        t = np.maximum(t0, WARM_SHIFT * (1.0 + np.abs(h)))
        lam = np.maximum(l0, WARM_SHIFT * (1.0 + float(np.max(start[1]))))
    else:
        start = None
        t, lam = np.ones(m), np.ones(m)
        rp = Gc.values(v, xs) + t - h
        dva, dxa = _newton(model, Lo, eo, Gc, lam / t, v, xs)(-rp)
        dt = -rp - Gc.values(dva, dxa)
        dl = -lam - lam * dt / t
        t, lam = np.maximum(1.0, np.abs(t + dt)), np.maximum(1.0, np.abs(lam + dl))
    status, it = "max_iter", 0
    best = (np.inf, v, xs, t, lam, 0)
    for it in range(1, con.max_iter + 1):
        gx = Gc.values(v, xs)
        rp = gx + t - h
        rd, dscale = _gradient(model, Lo, eo, Gc, Gc.split(lam), v, xs)
        pc = max(float(np.max(np.abs(rp) / (1.0 + np.abs(h)))),
                 float(np.max(np.minimum(t / (1.0 + np.abs(h)), lam / (1.0 + dscale)))))
        merit = max(pc, float(np.max(np.abs(rd))) / (1.0 + dscale))
        if not np.isfinite(merit):  # the barrier weights overflowed: the best iterate, if any
            if np.isfinite(best[0]):
                _, v, xs, t, lam, it = best
            break
        if merit <= TOL:
            status, it = "optimal", it - 1
            break
        if merit < best[0]:
            best = (merit, v, xs, t, lam, it - 1)
        elif best[0] <= TOL_STALL:  # rounding stops the progress: the best iterate is the answer
            _, v, xs, t, lam, it = best
            status = "optimal"
            break
        elif pc <= TOL:
            # only the dual residual is left, above TOL_STALL, and it stopped falling (the rounding
            # of the gradient over a long horizon): the iterations would only shrink t and grow the
            # weights lambda / t until they overflow. The best iterate, not solved to TOL_STALL.
            _, v, xs, t, lam, it = best
            break
        mu = float(t @ lam) / m
        newton = _newton(model, Lo, eo, Gc, lam / t, v, xs)
        # predictor (affine scaling, r_c = t lambda): tau = -r_p - t + r_c / lambda = -r_p
        dva, dxa = newton(-rp)
        dta = -rp - Gc.values(dva, dxa)
        dla = -lam - lam * dta / t
        a = min(_step_length(t, dta), _step_length(lam, dla))
        sigma = (float((t + a * dta) @ (lam + a * dla)) / m / mu) ** 3
        rc = t * lam + dta * dla - sigma * mu  # corrector
        dv, dx = newton(-rp - t + rc / lam)
        dt = -rp - Gc.values(dv, dx)
        dl = (-rc - lam * dt) / t
        a = min(1.0, STEP_FRACTION * min(_step_length(t, dt), _step_length(lam, dl)))
        v, xs = v + a * dv, xs + a * dx
        t, lam = t + a * dt, lam + a * dl
    # the next solve starts from this point a stage on when that would have started this one nearer
    warm.interior = (t.copy(), lam.copy(), start is not None and Gc.shift_predicts(start, t, lam))
    mult = np.zeros(con.m)
    active = np.zeros(con.m, dtype=np.int8)
    rows, sides = np.concatenate(Gc.row), np.concatenate(Gc.side)
    np.add.at(mult, rows, sides * lam)
    on = lam > t  # strictly complementary at the solution: the bound holds with equality
    active[rows[on]] = sides[on]
    s = xs[0, model.Ad.shape[0] - model.ns :].copy()
    move_fix = _bounds.project_first(p, v[0], base)
    extra = dict(active=_bounds.layout(p, active, np.int8), multipliers=_bounds.layout(p, mult, float),
                 iterations=int(it), slack=_readonly(s), status=status)
    return v, xs, move_fix, extra


def _readonly(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a
