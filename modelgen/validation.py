"""The validation chain of a robot model, as figures (docs/conventions.md section 10).

:func:`validate` generates and compiles a robot's C, then measures the largest error of each check
over random reachable states near home: compiled C against the CasADi Functions, the reduced model
against the full-coordinate DAE, ``Ac X - f``, the global model's affine form, the ZOH against
scipy's ``expm`` (when scipy is installed), kinetic-energy drift in 1 s of free motion, and the
power balance ``dE/dt = tau . theta'``. ``gpcgen demo`` prints these per robot. The test suite
asserts the same properties with its own references; this module reports them.
"""

from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

from . import codegen
from .cbuild import compile_shared
from .description import load_description
from .kinematics import constraints
from .lagrange import physical_model
from .model import FUNCTION_NAMES, PoseError, RobotModel, build

CHECKS = (
    ("c_vs_casadi", "generated C vs CasADi (rel)"),
    ("dae", "reduced model vs full DAE (rel)"),
    ("exact_linearization", "Ac X - f (rel)"),
    ("global_affine", "global Ac Xg + Bc u + c vs dynamics (rel)"),
    ("zoh_vs_expm", "ZOH vs scipy expm (rel)"),
    ("energy_drift", "kinetic energy drift, 1 s free motion (rel)"),
    ("power_balance", "dE/dt - tau.theta' (rel)"),
)


def _rel(a, b) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.max(np.abs(a - b)) / max(1.0, float(np.max(np.abs(b)))))


def _states(model: RobotModel, rng, count: int):
    out = []
    while len(out) < count:
        x = model.home + rng.uniform(-0.03, 0.03, model.dof)
        try:
            model.check_pose(x)
        except PoseError:
            continue
        out.append(np.concatenate([x, rng.standard_normal(model.dof)]))
    return out


def _dae_xdd(model: RobotModel, x, xd, tau) -> np.ndarray:
    """Platform accelerations from the KKT system of the constrained physical model (eq 2)."""
    desc = model.description
    phys = physical_model(desc)
    s_sym, sd_sym = phys.s, phys.sd
    Phi = ca.jacobian(constraints(desc, s_sym), s_sym)
    terms = ca.Function("kkt_terms", [s_sym, sd_sym],
                        [phys.M, phys.g0 + phys.g_r, Phi, ca.jacobian(Phi @ sd_sym, s_sym) @ sd_sym])
    s = np.asarray(model.inverse_kinematics(x), dtype=float).ravel()
    sd = np.asarray(model.null_space(x), dtype=float) @ xd
    M, g, Ph, gamma = (np.asarray(v, dtype=float) for v in terms(s, sd))
    r = Ph.shape[0]
    kkt = np.block([[M, Ph.T], [Ph, np.zeros((r, r))]])
    sol = np.linalg.solve(kkt, np.concatenate([g.ravel() + np.asarray(phys.T) @ tau, -gamma.ravel()]))
    return sol[len(s) - model.dof:len(s)]


def validate(name_or_path, samples: int = 5, seed: int = 0, gravity=(0.0, -9.81)) -> dict:
    """Largest error of each check for one robot.

    The dynamic checks (DAE, power balance, global affine form) run on the robot turned vertical
    (``gravity``), so that gravity terms are exercised even for horizontal robots; the energy drift
    runs with zero gravity and torque. Returns ``{check key: figure}`` plus ``robot``.
    """
    desc = load_description(name_or_path)
    model = build(desc)
    heavy = build(dataclasses.replace(desc, gravity=tuple(gravity)))
    rng = np.random.default_rng(seed)
    out = {"robot": desc.name}

    with tempfile.TemporaryDirectory() as tmp:
        directory = codegen.write(model, Path(tmp))
        lib = compile_shared([directory / f"{model.prefix}.c"], Path(tmp) / "model.so")
        worst = 0.0
        for X in _states(model, rng, samples):
            x = X[:model.dof]
            Xg = np.concatenate([X, 0.01 * rng.standard_normal(model.n_drives)])
            Ag, Bg, cg = (np.asarray(v) for v in model.global_linearization(Xg))
            Ac, Bc = (np.asarray(v) for v in model.exact_linearization(X))
            values = {"x": x, "xd": X[model.dof:], "X": X, "Xg": Xg,
                      "s": np.asarray(model.inverse_kinematics(x)).ravel(),
                      "tau": rng.standard_normal(model.n_drives), "u_r": rng.standard_normal(model.n_drives),
                      "v": rng.standard_normal(model.n_drives), "Ts": 1e-3}
            for quantity in FUNCTION_NAMES:
                f = model.functions[quantity]
                if quantity == "discretize":
                    args = [Ac, Bc, 1e-3]
                elif quantity == "discretize_global":
                    args = [Ag, Bg, cg, 1e-3]
                else:
                    args = [values[f.name_in(k)] for k in range(f.n_in())]
                ext = ca.external(f.name(), str(lib))
                for ref, got in zip(f.call(args), ext.call(args)):
                    worst = max(worst, _rel(got, ref))
        out["c_vs_casadi"] = worst

    dae = lin = aff = power = zoh = 0.0
    try:
        import scipy.linalg as sla
    except ImportError:  # pragma: no cover - scipy is in the test extra
        sla = None
    Xs = ca.SX.sym("X", model.nx)
    kin, pot = heavy.energy(Xs)
    grad = ca.Function("energy_gradient", [Xs], [ca.gradient(kin + pot, Xs)])
    driven = [2 * a for a in desc.driven]
    for X in _states(model, rng, samples):
        x, xd = X[:model.dof], X[model.dof:]
        tau = rng.standard_normal(model.n_drives)
        xdd = np.asarray(heavy.forward_dynamics(x, xd, tau), dtype=float).ravel()
        dae = max(dae, _rel(xdd, _dae_xdd(heavy, x, xd, tau)))
        for v in (xd, np.where(np.arange(model.dof) == 0, 0.0, xd), np.zeros(model.dof)):
            Xv = np.concatenate([x, v])
            Ac = np.asarray(model.exact_linearization(Xv)[0])
            lin = max(lin, _rel(Ac @ Xv, np.asarray(model.state_function(Xv)).ravel()))
        Xg = np.concatenate([X, 0.01 * rng.standard_normal(model.n_drives)])
        u_r = rng.standard_normal(model.n_drives)
        Ag, Bg, cg = (np.asarray(v) for v in heavy.global_linearization(Xg))
        aff = max(aff, _rel(Ag @ Xg + Bg @ u_r + cg.ravel(), np.asarray(heavy.global_dynamics(Xg, u_r)).ravel()))
        dE = float(np.asarray(grad(X)).ravel() @ np.concatenate([xd, xdd]))
        p = float(tau @ (np.asarray(model.null_space(x)) @ xd)[driven])
        power = max(power, abs(dE - p) / max(1.0, abs(p)))
        if sla is not None:
            nx, m = model.nxg, model.n_drives + 1
            aug = np.zeros((nx + m, nx + m))
            aug[:nx, :nx] = Ag * 1e-3
            aug[:nx, nx:] = np.hstack([Bg, cg.reshape(-1, 1)]) * 1e-3
            E = sla.expm(aug)
            A, B, e = (np.asarray(v) for v in model.discretize_global(Ag, Bg, cg, 1e-3))
            zoh = max(zoh, _rel(np.hstack([A, B, e.reshape(-1, 1)]), E[:nx, :]))
    out.update(dae=dae, exact_linearization=lin, global_affine=aff, power_balance=power,
               zoh_vs_expm=zoh if sla is not None else float("nan"))

    X = np.concatenate([model.home, 0.05 * rng.standard_normal(model.dof)])
    step = model.plant_step.expand()
    E0 = float(model.energy(X)[0])
    drift = 0.0
    zero = np.zeros(model.n_drives)
    for _ in range(1000):
        X = np.asarray(step(X, zero, 1e-3), dtype=float).ravel()
        drift = max(drift, abs(float(model.energy(X)[0]) - E0) / E0)
    out["energy_drift"] = drift
    return out


def format_table(results: list[dict]) -> list[str]:
    """Rows: checks; columns: robots."""
    robots = [r["robot"] for r in results]
    width = max(12, *(len(r) + 2 for r in robots))
    lines = [f"{'largest error':<44}" + "".join(f"{r:>{width}}" for r in robots)]
    for key, label in CHECKS:
        lines.append(f"{label:<44}" + "".join(f"{r[key]:>{width}.1e}" for r in results))
    return lines
