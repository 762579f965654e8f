"""The measurement behind ``GPC(..., solver="auto")``: condensed QR against the Riccati recursion.

For random stable systems over a grid of sizes ``(N, Nu, nx, nu, ny)`` (incremental, ``N0 = 1``),
the time of one sample with a new model, :meth:`controllers.gpc.controller.GPC.update` then
:meth:`~controllers.gpc.controller.GPC.solve` (the robot case: the model changes every sample), is taken for
both solvers (the least of ``repeats`` runs: other processes share the cores). The two time
models of :func:`controllers.gpc.riccati.model_times` are then fitted by least squares on the relative
error; :data:`controllers.gpc.riccati.CROSSOVER` holds the coefficients of a run (docs/solvers.md
section 4). Run it as ``python -m controllers.bench.solvers``.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass

import numpy as np

from controllers.gpc.controller import GPC
from controllers.gpc.riccati import model_times

__all__ = ["SolverTime", "measure", "fit", "GRID"]

#: (N, Nu, nx, nu, ny) of the measurement: horizons 5..80, control horizons short and full.
GRID = [(N, Nu, nx, nu, ny)
        for N, nx, nu, ny in itertools.product((5, 10, 20, 40, 80), (2, 6, 14), (1, 4), (1, 3))
        for Nu in sorted({min(5, N), N - 1 if N > 1 else 1})]


@dataclass(frozen=True)
class SolverTime:
    N: int
    Nu: int
    nx: int
    nu: int
    ny: int
    condensed_s: float
    riccati_s: float


def _time(g: GPC, A, B, C, X, W, repeats: int) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        g.update(A, B, C)
        g.solve(X, W)
        best = min(best, time.perf_counter() - t0)
    return best


def measure(grid=None, repeats: int = 3, seed: int = 0) -> list[SolverTime]:
    """Seconds per sample (update + solve) of both solvers at every grid point."""
    rng = np.random.default_rng(seed)
    rows = []
    for N, Nu, nx, nu, ny in grid or GRID:
        A = rng.standard_normal((nx, nx))
        A *= 0.9 / max(np.max(np.abs(np.linalg.eigvals(A))), 1e-3)
        B, C = rng.standard_normal((nx, nu)), rng.standard_normal((ny, nx))
        X, W = rng.standard_normal(nx + nu), rng.standard_normal((N, ny))
        t = {}
        for solver in ("condensed", "riccati"):
            g = GPC(A, B, C, N=N, Nu=Nu, N0=min(1, N - 1), Qy=1.0, Qu=0.1, incremental=True, solver=solver)
            t[solver] = _time(g, A, B, C, X, W, repeats)
        rows.append(SolverTime(N, Nu, nx, nu, ny, t["condensed"], t["riccati"]))
    return rows


def _features(r: SolverTime) -> tuple[np.ndarray, np.ndarray]:
    """The terms of the two time models (unit coefficients), from :func:`model_times`."""
    fc, fr = [], []
    for name in ("c0", "c1", "c2", "c3"):
        fc.append(model_times(r.N, r.Nu, r.nx, r.nu, r.ny, _unit(name))[0])
    for name in ("r0", "r1", "r2"):
        fr.append(model_times(r.N, r.Nu, r.nx, r.nu, r.ny, _unit(name))[1])
    return np.array(fc), np.array(fr)


def _unit(name: str) -> dict:
    k = dict.fromkeys(("c0", "c1", "c2", "c3", "r0", "r1", "r2"), 0.0)
    k[name] = 1.0
    return k


def _nonneg_fit(F: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Least squares of ``F k ~ t`` on the relative error, ``k >= 0`` (negative terms dropped)."""
    keep = np.ones(F.shape[1], dtype=bool)
    while True:
        k = np.zeros(F.shape[1])
        Fw = F[:, keep] / t[:, None]
        k[keep] = np.linalg.lstsq(Fw, np.ones_like(t), rcond=None)[0]
        if np.all(k >= 0.0):
            return k
        keep &= k > 0.0


def fit(rows: list[SolverTime]) -> dict:
    """Coefficients of :func:`controllers.gpc.riccati.model_times` fitted to the measured rows."""
    Fc = np.array([_features(r)[0] for r in rows])
    Fr = np.array([_features(r)[1] for r in rows])
    kc = _nonneg_fit(Fc, np.array([r.condensed_s for r in rows]))
    kr = _nonneg_fit(Fr, np.array([r.riccati_s for r in rows]))
    return dict(zip(("c0", "c1", "c2", "c3"), kc.tolist())) | dict(zip(("r0", "r1", "r2"), kr.tolist()))


def main() -> None:  # pragma: no cover - a measurement, printed
    rows = measure()
    coef = fit(rows)
    print(f"{'N':>4} {'Nu':>4} {'nx':>3} {'nu':>3} {'ny':>3} {'condensed':>11} {'riccati':>11}  fitted  choice")
    right = 0
    for r in rows:
        tc, tr = model_times(r.N, r.Nu, r.nx, r.nu, r.ny, coef)
        fastest = "riccati" if r.riccati_s < r.condensed_s else "condensed"
        choice = "riccati" if tr < tc else "condensed"
        right += fastest == choice
        print(f"{r.N:4d} {r.Nu:4d} {r.nx:3d} {r.nu:3d} {r.ny:3d} {r.condensed_s * 1e3:9.3f}ms {r.riccati_s * 1e3:9.3f}ms"
              f"  {tc * 1e3:.3f}/{tr * 1e3:.3f}  {choice}{'' if fastest == choice else ' (slower)'}")
    print(f"coefficients: {coef}")
    print(f"the rule picks the faster solver at {right} of {len(rows)} points")


if __name__ == "__main__":  # pragma: no cover
    main()
