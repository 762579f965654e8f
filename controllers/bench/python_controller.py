"""Timing of the numpy reference controllers against library references (``gpcgen bench controller``).

Figures printed, never asserted. For each problem:

* ``solve+observer``: one :meth:`controllers.gpc.controller.GPC.solve` and one observer step (eqs 29-30), the
  work of one sample with a fixed model; reference: ``numpy.linalg.lstsq`` on the same stacked
  system ``[Qy G; Qu] u = [Qy (w - f); 0]`` (eq 12), formed and solved every sample;
* ``update``: :meth:`controllers.gpc.controller.GPC.update` (prediction matrices and factorisation), the
  extra work of a sample with a time-varying model;
* ``steady_state``: the square-root Kalman iteration from zero (:func:`controllers.estimation.kalman.steady_state`);
  references: ``scipy.linalg.solve_discrete_are`` plus the gain formula, and python-control's
  ``dlqe`` (imported lazily; reported as missing if it is not installed);
* ``steady_state warm x3``: three combined updates warm-started from the converged factor, the
  per-sample cost of the iteration "spread in time" (paper 000, Fig 5 note).

Problems: the SISO plant of paper 000 (eq 31, Ts = 0.1 s, incremental, N = 10, N0 = 1, Nu = 9)
and random stable systems with nx = 14, nu = 4, ny = 3 (incremental, N0 = 1, Nu = N - 1) at
N = 10, 20, 40, Kalman noise as :func:`_disturbance_model` says, and one square system with
nx = 14, nu = ny = 3 at N = 20. The ratio is ours / reference (above 1: slower than the reference).

A peer is timed only on a problem it is meant to solve, and a peer that refuses one is a row with
its reason, not an error. With more inputs than outputs the augmented model has an input direction
the outputs never see (the null space of the DC gain), with an integrator on the unit circle that
no noise drives: the Riccati equation then has no unique stabilising solution, and
``solve_discrete_are`` (a symplectic-pencil method) refuses such a pencil on some CPUs and
accepts it, to rounding, on others. The square-root iteration is defined there (that direction
keeps its initial covariance). So the redundant rows compare the Kalman iteration with the peers
only where the peer accepts the problem, and the square problem gives a well-posed comparison on
every machine.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import asdict, dataclass

import numpy as np

from controllers.gpc.controller import GPC
from controllers.estimation.kalman import CorrectorPredictorObserver, steady_state

__all__ = ["BenchRow", "run_benchmarks", "format_rows"]


@dataclass
class BenchRow:
    problem: str
    operation: str
    median_s: float
    repeats: int
    reference: str | None = None
    reference_median_s: float | None = None
    ratio: float | None = None
    note: str | None = None


def _median_time(fn, repeats: int) -> float:
    fn()  # warm-up (imports, caches)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _siso():
    from modelgen.discretize import discretize

    A, B = discretize(np.array([[0.0, 1.0], [-1.0, -2.0]]), np.array([[0.0], [1.0]]), 0.1)
    return A, B, np.array([[1.0, 0.0]])


def _random_system(nx: int, nu: int, ny: int, seed: int):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(nx, nx))
    A *= 0.95 / np.max(np.abs(np.linalg.eigvals(A)))
    return A, rng.normal(size=(nx, nu)), rng.normal(size=(ny, nx))


def _disturbance_model(A, B, C):
    """Noise input ``G`` and factor ``Sq`` of the augmented model ``X_g = [X; u(k-1)]``.

    Process noise of std 0.01 on every state of ``X``, and a random walk of std 0.1 on the
    effective input. With ``nu <= ny`` it enters every ``u(k-1)`` state (``G = I``). With more
    inputs than outputs (``nu > ny``, the redundant case) ``nu - ny`` combinations of constant
    input disturbances do not show at the outputs in steady state (the null space of the DC gain
    ``K = C (I - A)^-1 B``) and a random walk on them would make the covariance grow without
    bound; the walk then enters through ``pinv(K)`` (``nu x ny``), whose range is the part of the
    input space the outputs see.
    """
    nx, nu, ny = A.shape[0], B.shape[1], C.shape[0]
    if nu <= ny:
        return np.eye(nx + nu), np.diag(np.r_[np.full(nx, 0.01), np.full(nu, 0.1)])
    K = C @ np.linalg.solve(np.eye(nx) - A, B)
    G = np.zeros((nx + nu, nx + ny))
    G[:nx, :nx] = np.eye(nx)
    G[nx:, nx:] = np.linalg.pinv(K)
    return G, np.diag(np.r_[np.full(nx, 0.01), np.full(ny, 0.1)])


def _peer_time(fn, repeats: int) -> tuple[float | None, str | None]:
    """Median time of a peer's call, or ``(None, reason)`` when the peer refuses the problem."""
    try:
        return _median_time(fn, repeats), None
    except (ValueError, np.linalg.LinAlgError, ArithmeticError) as exc:
        reason = " ".join(str(exc).split()) or type(exc).__name__
        return None, f"peer refused: {reason}"


def _peer_row(name: str, operation: str, ours: float, repeats: int, reference: str,
              timed: tuple[float | None, str | None], note: str) -> BenchRow:
    t_ref, refused = timed
    if t_ref is None:
        return BenchRow(name, operation, ours, repeats, reference, None, None, note=f"{note}; {refused}")
    return BenchRow(name, operation, ours, repeats, reference, t_ref, ours / t_ref, note=note)


def _problem_rows(name: str, A, B, C, N: int, repeats: int, kalman_repeats: int, control_mod) -> list[BenchRow]:
    import scipy.linalg

    nx, nu, ny = A.shape[0], B.shape[1], C.shape[0]
    N0, Nu, lam = 1, N - 1, 0.1
    gpc = GPC(A, B, C, N=N, Nu=Nu, N0=N0, Qy=1.0, Qu=lam, incremental=True)
    Ag, Bg, Cg = gpc.A_pred, gpc.B_pred, gpc.C_pred
    nxg = nx + nu
    G, Sq = _disturbance_model(A, B, C)
    Sr = 0.01 * np.eye(ny)
    gain = steady_state(Ag, Cg, Sq, Sr, G=G)
    rng = np.random.default_rng(1)
    X = rng.normal(size=nxg)
    w = np.ones((N, ny))
    u_prev = np.zeros(nu)
    y = rng.normal(size=ny)
    obs = CorrectorPredictorObserver(Ag, Bg, Cg, gain, np.zeros(nxg))
    obs.step(y)

    def ours():
        sol = gpc.solve(X, w, u_prev=u_prev)
        obs.predict(sol.move)
        obs.correct(y)

    F_pred, G_pred = gpc.F, gpc.G
    rows_crit = slice(N0 * ny, N * ny)
    M = np.vstack([G_pred[rows_crit], lam * np.eye(Nu * nu)])

    def reference_move():
        f = F_pred @ X
        b = np.concatenate([(w.reshape(-1) - f)[rows_crit], np.zeros(Nu * nu)])
        np.linalg.lstsq(M, b, rcond=None)

    rows = []
    t_ours = _median_time(ours, repeats)
    t_ref = _median_time(reference_move, repeats)
    rows.append(BenchRow(name, "solve+observer", t_ours, repeats, "numpy.linalg.lstsq (move only)", t_ref, t_ours / t_ref))
    rows.append(BenchRow(name, "update", _median_time(lambda: gpc.update(A, B, C), max(3, repeats // 4)),
                         max(3, repeats // 4), note="prediction matrices + Householder factorisation"))

    t_kal = _median_time(lambda: steady_state(Ag, Cg, Sq, Sr, G=G), kalman_repeats)
    Qn = G @ Sq @ Sq.T @ G.T
    Rn = Sr @ Sr.T

    def dare():
        P = scipy.linalg.solve_discrete_are(Ag.T, Cg.T, Qn, Rn)
        np.linalg.solve(Cg @ P @ Cg.T + Rn, Cg @ P)

    timed_dare = _peer_time(dare, kalman_repeats * 4)
    iters = f"{gain.iterations} iterations"
    rows.append(_peer_row(name, "steady_state", t_kal, kalman_repeats, "scipy solve_discrete_are + gain",
                          timed_dare, iters))
    if control_mod is not None:
        timed = _peer_time(lambda: control_mod.dlqe(Ag, G, Cg, Sq @ Sq.T, Rn), kalman_repeats * 4)
        rows.append(_peer_row(name, "steady_state", t_kal, kalman_repeats, "control.dlqe", timed, iters))
    warm = _median_time(lambda: steady_state(Ag, Cg, Sq, Sr, G=G, S0=gain.S, max_iter=3), repeats)
    rows.append(_peer_row(name, "steady_state warm x3", warm, repeats, "scipy solve_discrete_are + gain",
                          timed_dare, "3 combined updates from the previous factor"))
    return rows


def run_benchmarks(quick: bool = False) -> tuple[list[BenchRow], str | None]:
    """Run all problems; returns the rows and a note when python-control is missing."""
    try:
        import control as control_mod
        note = None
    except ImportError as exc:
        control_mod = None
        note = f"python-control not installed ({exc}); control.dlqe comparison skipped"
    repeats = 5 if quick else 50
    kalman_repeats = 2 if quick else 7
    rows = []
    A, B, C = _siso()
    rows += _problem_rows("siso eq31 N=10", A, B, C, 10, repeats, kalman_repeats, control_mod)
    A, B, C = _random_system(14, 4, 3, seed=14)
    for N in (10, 20, 40):
        rows += _problem_rows(f"nx14 nu4 ny3 N={N}", A, B, C, N, repeats, kalman_repeats, control_mod)
    A, B, C = _random_system(14, 3, 3, seed=14)
    rows += _problem_rows("nx14 nu3 ny3 N=20", A, B, C, 20, repeats, kalman_repeats, control_mod)
    return rows, note


def format_rows(rows: list[BenchRow]) -> str:
    head = f"{'problem':<20} {'operation':<21} {'median':>11} {'reference':<32} {'ref median':>11} {'ratio':>8}  note"
    lines = [head, "-" * len(head)]
    for r in rows:
        ref = r.reference or "-"
        ref_t = f"{r.reference_median_s * 1e3:9.3f}ms" if r.reference_median_s is not None else f"{'-':>11}"
        ratio = f"{r.ratio:8.1f}" if r.ratio is not None else f"{'-':>8}"
        lines.append(f"{r.problem:<20} {r.operation:<21} {r.median_s * 1e3:9.3f}ms {ref:<32} {ref_t} {ratio}  {r.note or ''}")
    return "\n".join(lines)


def rows_as_dicts(rows: list[BenchRow]) -> list[dict]:
    return [asdict(r) for r in rows]
