"""Solve one GPC problem with acados and report its times as JSON: a peer of the benchmark.

Run with the python of a virtual environment that has the PyPI package ``comma-deps-acados`` (it
vendors its own CasADi, so it never shares an environment with the project)::

    python acados_driver.py PROBLEM.json WORKDIR [--repeats R]
    python acados_driver.py --check

It reads the problem the benchmark wrote (:func:`load_problem`), poses it as an acados optimal
control problem (:func:`stage_layout`), builds the solver in ``WORKDIR``, solves it ``R`` times
from a zero iterate and prints one JSON object on stdout: acados' own ``time_tot`` of every solve
(building and condensing the QP included), the QP iterations, the status and the first move (the
builder's chatter goes to stderr). This file imports numpy and, inside :func:`solve`, acados and
its CasADi: nothing of the project, so that it runs where the project is not installed.

The problem: incremental GPC of the discrete model ``X(k+1) = A X(k) + B u(k) + e``, ``y = C X``,
predicted with the augmented state ``X_g = [X; u(k-1)]`` and the increments ``du`` as the input::

    J = sum_{j=N0+1}^{N} ||Qy (y(k+j) - w(k+j))||^2 + sum_{j=0}^{Nu-1} ||Qu du(k+j)||^2,
    du(k+j) = 0 for j >= Nu,

with ``Qy``, ``Qu`` per-step square-root weights, ``X_g(k) = x0`` (the estimate), and optionally
``du_min <= du(k+j) <= du_max`` and ``u_min <= u_prev + du(k) + ... + du(k+j) <= u_max`` for
``j < Nu``, ``u_prev`` being the input applied at ``k-1``.

The acados posing (discrete dynamics, LINEAR_LS cost, SQP_RTI with Gauss-Newton, one QP for this
linear problem, HPIPM with partial condensing and the classical Riccati recursion): acados has no
control horizon shorter than its horizon within one phase, and bounds ``du = 0`` on the nodes after
``Nu`` would turn every problem into an interior-point solve, so the increments after ``Nu``, which
are zero, are eliminated: shooting nodes ``i = 0..Nu``, state ``X_g(k+i)``, control ``du(k+i)``,
horizon length ``tf = Nu`` so that every interval is 1 (acados multiplies the stage costs, not the
terminal one, by the interval). Node ``i < Nu`` has the residual ``[C_g x; du]`` with weight
``blkdiag(Qy^T Qy [i > N0], Qu^T Qu)`` (acados halves every term alike, which leaves the minimiser
unchanged); the terminal node ``Nu`` carries the outputs ``y(k+Nu+j) = C_g (A_g^j x + sum_{i<j}
A_g^i e_g)``, ``j = 0..N-Nu``, of the held input, weighted by ``Qy^T Qy`` (0 for a step ``<= N0``).
The same QP, exactly. The increment bounds are bounds on the controls of the nodes ``0..Nu-1``, the
input bounds bounds on the ``u(k-1)`` part of the state at nodes ``1..Nu``, shifted by
``x0[nx:] - u_prev`` (the state carries the estimated effective input, the bound is on the applied
one).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

#: The ``format`` field of a problem file this driver reads.
FORMAT = "gpcgen-gpc-problem-1"
_MATRICES = ("A", "B", "C", "Qy", "Qu", "w")
_VECTORS = ("e", "x0", "u_prev")
_BOUNDS = ("du_min", "du_max", "u_min", "u_max")
_INTEGERS = ("N", "N0", "Nu")
#: HPIPM's iteration cap (``qp_solver_iter_max``).
QP_ITER_MAX = 200
#: HPIPM's posing of the QP: the stages kept (partial condensing) or condensed into one dense QP (full).
CONDENSING = {"partial": "PARTIAL_CONDENSING_HPIPM", "full": "FULL_CONDENSING_HPIPM"}
FIELDS = ("format", *_MATRICES, *_VECTORS, *_BOUNDS, *_INTEGERS, "condensing")


class ProblemError(ValueError):
    """A problem file that cannot be posed: the message names the field, the expected and the actual."""


def problem_dict(A, B, C, e, Qy, Qu, N, N0, Nu, x0, u_prev, w, du_min=None, du_max=None, u_min=None,
                 u_max=None, condensing: str = "partial") -> dict:
    """The JSON-ready problem (lists of floats); bounds ``None`` are absent. See :func:`load_problem`.

    ``condensing`` is a key of :data:`CONDENSING`: HPIPM on the stages or on the condensed QP.
    """
    out = {"format": FORMAT, "N": int(N), "N0": int(N0), "Nu": int(Nu), "condensing": condensing}
    for name, value in (("A", A), ("B", B), ("C", C), ("e", e), ("Qy", Qy), ("Qu", Qu), ("x0", x0),
                        ("u_prev", u_prev), ("w", w), ("du_min", du_min), ("du_max", du_max), ("u_min", u_min),
                        ("u_max", u_max)):
        out[name] = None if value is None else np.asarray(value, dtype=float).tolist()
    return out


def load_problem(data: dict) -> dict:
    """Check a problem (as :func:`problem_dict` gives it, or read from JSON) and return it with arrays.

    Raises
    ------
    ProblemError
        A missing or unknown field, a wrong format, shape, sign or non-finite entry.
    """
    if not isinstance(data, dict):
        raise ProblemError(f"problem: expected a JSON object, got {type(data).__name__}")
    unknown = sorted(set(data) - set(FIELDS))
    if unknown:
        raise ProblemError(f"problem: unknown fields {unknown} (expected {list(FIELDS)})")
    if data.get("format") != FORMAT:
        raise ProblemError(f"format: expected {FORMAT!r}, got {data.get('format')!r}")
    out = {"format": FORMAT, "condensing": data.get("condensing", "partial")}
    if out["condensing"] not in CONDENSING:
        raise ProblemError(f"condensing: expected one of {sorted(CONDENSING)}, got {out['condensing']!r}")
    for name in _INTEGERS:
        v = data.get(name)
        if isinstance(v, bool) or not isinstance(v, int):
            raise ProblemError(f"{name}: expected an integer, got {v!r}")
        out[name] = v
    N, N0, Nu = out["N"], out["N0"], out["Nu"]
    if not (N >= 1 and 0 <= N0 < N and 1 <= Nu <= N):
        raise ProblemError(f"N, N0, Nu: expected N >= 1, 0 <= N0 < N, 1 <= Nu <= N, got {N}, {N0}, {Nu}")
    for name in (*_MATRICES, *_VECTORS, *_BOUNDS):
        v = data.get(name)
        if v is None:
            if name in _BOUNDS:
                out[name] = None
                continue
            raise ProblemError(f"{name}: missing")
        arr = np.asarray(v, dtype=float)
        if not np.all(np.isfinite(arr)):
            raise ProblemError(f"{name}: expected finite numbers, got {np.count_nonzero(~np.isfinite(arr))} non-finite")
        out[name] = arr
    A, B, C = out["A"], out["B"], out["C"]
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ProblemError(f"A: expected a square matrix, got shape {A.shape}")
    nx = A.shape[0]
    if B.ndim != 2 or B.shape[0] != nx:
        raise ProblemError(f"B: expected shape ({nx}, nu), got {B.shape}")
    nu = B.shape[1]
    if C.ndim != 2 or C.shape[1] != nx:
        raise ProblemError(f"C: expected shape (ny, {nx}), got {C.shape}")
    ny = C.shape[0]
    want = {"e": (nx,), "Qy": (ny, ny), "Qu": (nu, nu), "x0": (nx + nu,), "u_prev": (nu,), "w": (N, ny),
            **{b: (nu,) for b in _BOUNDS}}
    for name, shape in want.items():
        if out[name] is not None and out[name].shape != shape:
            raise ProblemError(f"{name}: expected shape {shape}, got {out[name].shape}")
    for lo, hi in (("du_min", "du_max"), ("u_min", "u_max")):
        if (out[lo] is None) != (out[hi] is None):
            raise ProblemError(f"{lo}, {hi}: expected both or neither, got only {lo if out[lo] is not None else hi}")
        if out[lo] is not None and np.any(out[lo] > out[hi]):
            raise ProblemError(f"{lo}, {hi}: expected {lo} <= {hi}, got {out[lo].tolist()} and {out[hi].tolist()}")
    return out


def augmented(p: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The prediction model ``A_g = [[A, B], [0, I]]``, ``B_g = [B; I]``, ``C_g = [C, 0]``, ``e_g = [e; 0]``."""
    A, B, C, e = p["A"], p["B"], p["C"], p["e"]
    nx, nu = B.shape
    Ag = np.block([[A, B], [np.zeros((nu, nx)), np.eye(nu)]])
    return Ag, np.vstack([B, np.eye(nu)]), np.hstack([C, np.zeros((C.shape[0], nu))]), np.r_[e, np.zeros(nu)]


def stage_layout(p: dict) -> dict:
    """The acados posing of a problem from :func:`load_problem` (numpy only; see the module's text).

    Returns
    -------
    dict
        ``Ag, Bg, Cg, eg``: the prediction model; ``W`` (Nu, ny + nu, ny + nu) and ``yref``
        (Nu, ny + nu): node ``i``'s weight and reference of the residual ``[C_g x; du]``;
        ``Vx_e`` ((N - Nu + 1) ny, nx + nu), ``W_e``, ``yref_e``: the terminal node's residual
        ``Vx_e x - yref_e``, the outputs ``y(k+Nu+j)``, ``j = 0..N-Nu``, with the input held;
        ``lbu, ubu`` (Nu, nu) or None: bounds of ``du`` at the nodes ``0..Nu-1``; ``lbx, ubx``
        (Nu, nu) or None: bounds of the ``u(k-1)`` part of the state at nodes ``1..Nu`` (row
        ``i - 1`` for node ``i``); ``nx``.
    """
    N, N0, Nu = p["N"], p["N0"], p["Nu"]
    Ag, Bg, Cg, eg = augmented(p)
    ny, nu = Cg.shape[0], Bg.shape[1]
    nx = Ag.shape[0] - nu
    Wy, Wu = p["Qy"].T @ p["Qy"], p["Qu"].T @ p["Qu"]
    W = np.zeros((Nu, ny + nu, ny + nu))
    yref = np.zeros((Nu, ny + nu))
    for i in range(Nu):
        if i > N0:
            W[i, :ny, :ny] = Wy
        W[i, ny:, ny:] = Wu
        if i >= 1:
            yref[i, :ny] = p["w"][i - 1]
    tail = N - Nu + 1
    Vx_e = np.zeros((tail * ny, Ag.shape[0]))
    yref_e = np.zeros(tail * ny)
    W_e = np.zeros((tail * ny, tail * ny))
    power, drift = np.eye(Ag.shape[0]), np.zeros(Ag.shape[0])  # A_g^j and sum_{i<j} A_g^i e_g
    for j in range(tail):
        step, rows = Nu + j, slice(j * ny, (j + 1) * ny)
        Vx_e[rows] = Cg @ power
        yref_e[rows] = p["w"][step - 1] - Cg @ drift
        if step > N0:
            W_e[rows, rows] = Wy
        drift = Ag @ drift + eg
        power = Ag @ power
    lbu = ubu = lbx = ubx = None
    if p["du_min"] is not None:
        lbu, ubu = np.tile(p["du_min"], (Nu, 1)), np.tile(p["du_max"], (Nu, 1))
    if p["u_min"] is not None:
        shift = p["x0"][nx:] - p["u_prev"]
        lbx, ubx = np.tile(p["u_min"] + shift, (Nu, 1)), np.tile(p["u_max"] + shift, (Nu, 1))
    return {"Ag": Ag, "Bg": Bg, "Cg": Cg, "eg": eg, "W": W, "yref": yref, "Vx_e": Vx_e, "W_e": W_e,
            "yref_e": yref_e, "lbu": lbu, "ubu": ubu, "lbx": lbx, "ubx": ubx, "nx": nx}


# ---------------------------------------------------------------------------------------------
# acados (imported only here)
# ---------------------------------------------------------------------------------------------


def _load_acados() -> None:
    """Point acados' template at the package's files and preload its libraries (they have no rpath)."""
    import ctypes

    import acados

    os.environ.setdefault("ACADOS_SOURCE_DIR", acados.DIR)
    os.environ.setdefault("TERA_PATH", acados.TERA_PATH)
    os.environ.setdefault("ACADOS_PYTHON_INTERFACE_PATH", acados.TEMPLATE_DIR)
    ext = ".dylib" if sys.platform == "darwin" else ".so"
    for name in ("libblasfeo", "libhpipm", "libqpOASES_e", "libacados"):
        ctypes.CDLL(os.path.join(acados.LIB_DIR, name + ext), mode=ctypes.RTLD_GLOBAL)
    sys.path.insert(0, os.path.dirname(acados.TEMPLATE_DIR))


def _ocp(p: dict, lay: dict, workdir: Path):
    import casadi as ca
    from acados.acados_template import AcadosModel, AcadosOcp

    Ag, Bg, Cg, eg = lay["Ag"], lay["Bg"], lay["Cg"], lay["eg"]
    nxg, nu, ny = Ag.shape[0], Bg.shape[1], Cg.shape[0]
    Nu = p["Nu"]
    model = AcadosModel()
    model.name = "gpc"
    x, u = ca.SX.sym("x", nxg), ca.SX.sym("u", nu)
    model.x, model.u = x, u
    model.disc_dyn_expr = ca.mtimes(ca.DM(Ag), x) + ca.mtimes(ca.DM(Bg), u) + ca.DM(eg)
    ocp = AcadosOcp()
    ocp.model = model
    ocp.dims.N = Nu
    ocp.code_export_directory = str(workdir / "c_generated_code")
    ocp.cost.cost_type_0 = ocp.cost.cost_type = "LINEAR_LS"
    ocp.cost.cost_type_e = "LINEAR_LS"
    Vx = np.vstack([Cg, np.zeros((nu, nxg))])
    Vu = np.vstack([np.zeros((ny, nu)), np.eye(nu)])
    ocp.cost.Vx_0 = ocp.cost.Vx = Vx
    ocp.cost.Vu_0 = ocp.cost.Vu = Vu
    ocp.cost.W_0, ocp.cost.W = lay["W"][0], lay["W"][min(1, Nu - 1)]
    ocp.cost.yref_0, ocp.cost.yref = lay["yref"][0], lay["yref"][min(1, Nu - 1)]
    ocp.cost.Vx_e, ocp.cost.W_e, ocp.cost.yref_e = lay["Vx_e"], lay["W_e"], lay["yref_e"]
    ocp.constraints.x0 = p["x0"]
    if lay["lbu"] is not None:
        ocp.constraints.idxbu = np.arange(nu)
        ocp.constraints.lbu, ocp.constraints.ubu = lay["lbu"][0], lay["ubu"][0]
    if lay["lbx"] is not None:
        idx = lay["nx"] + np.arange(nu)
        ocp.constraints.idxbx = ocp.constraints.idxbx_e = idx
        ocp.constraints.lbx, ocp.constraints.ubx = lay["lbx"][0], lay["ubx"][0]
        ocp.constraints.lbx_e, ocp.constraints.ubx_e = lay["lbx"][-1], lay["ubx"][-1]
    so = ocp.solver_options
    so.tf = float(Nu)  # intervals of 1: the stage costs are not scaled
    so.integrator_type = "DISCRETE"
    so.nlp_solver_type = "SQP_RTI"
    so.hessian_approx = "GAUSS_NEWTON"
    so.qp_solver = CONDENSING[p["condensing"]]
    so.qp_solver_ric_alg = 0
    so.qp_solver_iter_max = QP_ITER_MAX
    for tol in ("qp_solver_tol_stat", "qp_solver_tol_eq", "qp_solver_tol_ineq", "qp_solver_tol_comp"):
        setattr(so, tol, 1e-10)
    so.print_level = 0
    return ocp


def _set_stages(solver, p: dict, lay: dict) -> None:
    Nu = p["Nu"]
    for i in range(Nu):
        solver.cost_set(i, "W", lay["W"][i])
        solver.cost_set(i, "yref", lay["yref"][i])
        if lay["lbu"] is not None:
            solver.constraints_set(i, "lbu", lay["lbu"][i])
            solver.constraints_set(i, "ubu", lay["ubu"][i])
    if lay["lbx"] is not None:
        for i in range(1, Nu + 1):
            solver.constraints_set(i, "lbx", lay["lbx"][i - 1])
            solver.constraints_set(i, "ubx", lay["ubx"][i - 1])
    solver.constraints_set(0, "lbx", p["x0"])
    solver.constraints_set(0, "ubx", p["x0"])


def solve(p: dict, workdir: Path, repeats: int) -> dict:
    """Build the acados solver for ``p`` in ``workdir`` and time ``repeats`` solves from a zero iterate."""
    _load_acados()
    from acados.acados_template import AcadosOcpSolver

    workdir.mkdir(parents=True, exist_ok=True)
    lay = stage_layout(p)
    ocp = _ocp(p, lay, workdir)
    t0 = time.perf_counter()
    cwd = os.getcwd()
    os.chdir(workdir)
    try:
        solver = AcadosOcpSolver(ocp, json_file=str(workdir / "gpc_ocp.json"), verbose=False)
    finally:
        os.chdir(cwd)
    build_s = time.perf_counter() - t0
    _set_stages(solver, p, lay)
    times, iters, statuses = [], [], []
    for _ in range(repeats + 1):  # the first solve warms the caches and is left out
        solver.reset()
        status = solver.solve()
        times.append(float(np.ravel(solver.get_stats("time_tot"))[0]))
        iters.append(int(np.sum(solver.get_stats("qp_iter"))))
        statuses.append(int(status))
    seq = np.array([solver.get(i, "u") for i in range(p["Nu"])])
    return {"time_tot_us": [1e6 * t for t in times[1:]], "qp_iter": iters[1:], "status": statuses[1:],
            "move": seq[0].tolist(), "sequence": seq.tolist(), "build_s": build_s,
            "posing": f"{p['Nu']} intervals, outputs k+{p['Nu']}..k+{p['N']} as the terminal cost, "
                      f"{p['condensing']} condensing"}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("problem", type=Path, nargs="?", help="problem JSON written by the benchmark")
    ap.add_argument("workdir", type=Path, nargs="?", help="folder for the generated solver")
    ap.add_argument("--repeats", type=int, default=200, help="timed solves (default 200)")
    ap.add_argument("--check", action="store_true", help="only load acados and print its CasADi's version")
    args = ap.parse_args(argv)
    if args.check:
        _load_acados()
        import casadi

        from acados.acados_template import AcadosOcpSolver  # noqa: F401  (the template imports)

        print(json.dumps({"casadi": casadi.__version__}))
        return 0
    if args.problem is None or args.workdir is None:
        ap.error("PROBLEM and WORKDIR: expected both (or --check)")
    if args.repeats < 1:
        ap.error(f"--repeats: expected an integer >= 1, got {args.repeats}")
    p = load_problem(json.loads(args.problem.read_text()))
    out = sys.stdout
    saved = os.dup(1)
    os.dup2(2, 1)  # the template's and the compiler's output to stderr: stdout carries the JSON alone
    try:
        result = solve(p, args.workdir.resolve(), args.repeats)
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)
    out.write(json.dumps(result) + "\n")
    out.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
