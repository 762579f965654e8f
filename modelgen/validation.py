"""The validation chain of a robot model, as figures (docs/conventions.md section 10).

:func:`validate` generates and compiles a robot's C, then measures the largest error of each check
over random reachable states near home: compiled C against the CasADi Functions, the reduced model
against the full-coordinate DAE, ``Ac X - f``, the global model's affine form, the ZOH against
scipy's ``expm`` (when scipy is installed), kinetic-energy drift in 1 s of free motion, and the
power balance ``dE/dt = tau . theta'`` (less the power of the drives' friction, in the model's smooth
form, which the DAE's joint torques include too; the energy drift runs without friction). ``gpcgen demo`` prints these per robot. The test suite
asserts the same properties with its own references; this module reports them.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

from modelgen import codegen
from modelgen.cbuild import compile_shared
from modelgen.description import load_description
from modelgen.friction import joint_torque
from modelgen.kinematics import constraints
from modelgen.lagrange import physical_model
from modelgen.model import FUNCTION_NAMES, PoseError, RobotModel, build

CHECKS = (
    ("c_vs_casadi", "generated C vs CasADi (rel)"),
    ("dae", "reduced model vs full DAE (rel)"),
    ("exact_linearization", "Ac X - f (rel)"),
    ("global_affine", "global Ac Xg + Bc u + c vs dynamics (rel)"),
    ("zoh_vs_expm", "ZOH vs scipy expm (rel)"),
    ("energy_drift", "kinetic energy drift, 1 s free motion (rel)"),
    ("power_balance", "dE/dt - tau.theta' (rel)"),
)

#: Tolerance of each check, with where it comes from. The figures measured on the shipped robots
#: (README, "largest error") are all rounding errors, at most 7.6e-15; each tolerance sits about two
#: orders above the largest figure measured for its check, so that a correct model of other
#: proportions passes and a wrong term (an error of the size of the term, 1e-3 .. 1) fails.
TOLERANCES = {
    # measured 0.0: the same expression graph evaluated twice; the compiler may contract a*b+c
    # into one fused multiply-add, which changes a result by a few ulp per operation of a
    # dependency chain a few hundred operations deep: 1e-13 is about 450 ulp.
    "c_vs_casadi": 1e-13,
    # measured 2.2e-15 (platform-4rrr, whose KKT system is the largest and worst conditioned)
    "dae": 3e-13,
    # measured 2.2e-16
    "exact_linearization": 3e-14,
    # measured 1.2e-16
    "global_affine": 2e-14,
    # measured 1.1e-15
    "zoh_vs_expm": 2e-13,
    # measured 7.6e-15: RK4 (modelgen.model.PLANT_SUBSTEPS substeps of 1 ms / 4) of an
    # unforced, gravity-free motion, 1000 steps
    "energy_drift": 1e-12,
    # measured 5.8e-16, relative to the largest term of dE/dt = grad E . X'
    "power_balance": 6e-14,
}


def verdicts(result: dict) -> dict[str, bool]:
    """``{check key: passed}`` for one robot's :func:`validate` result.

    A check passes when its figure is finite and at most its tolerance (:data:`TOLERANCES`); a NaN
    or an infinite figure fails. A check whose figure is missing (``None``: scipy not installed for
    the ZOH check) is left out.
    """
    out = {}
    for key, _ in CHECKS:
        value = result.get(key)
        if value is None:
            continue
        out[key] = bool(np.isfinite(value) and value <= TOLERANCES[key])
    return out


def failures(result: dict) -> list[str]:
    """Labels of the checks one robot's :func:`validate` result fails, in table order."""
    passed = verdicts(result)
    return [label for key, label in CHECKS if passed.get(key) is False]


def _worst(a: float, b: float) -> float:
    """The larger of two error figures; NaN if either is NaN (``max`` would drop it)."""
    if np.isnan(a) or np.isnan(b):
        return float("nan")
    return max(a, b)


def _rel(a, b) -> float:
    """Largest absolute difference relative to ``max(1, |b|)``; NaN when either side is not finite."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        return float("nan")
    scale = max(1.0, float(np.max(np.abs(b)))) if b.size else 1.0
    return float(np.max(np.abs(a - b)) / scale) if a.size else 0.0


def _states(model: RobotModel, rng, count: int, tries: int = 10000):
    """``count`` states ``(x, x')``: reachable poses within 3 cm of home, standard normal velocities."""
    out = []
    for _ in range(tries):
        if len(out) == count:
            break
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
    driven = list(desc.driven_joint_indices)
    tau = np.asarray(tau, dtype=float) + joint_torque(desc, sd[driven])     # the model's smooth friction
    rhs = np.concatenate([g.ravel() + np.asarray(phys.T) @ tau, -gamma.ravel()])
    if not (np.all(np.isfinite(kkt)) and np.all(np.isfinite(rhs))):
        return np.full(model.dof, np.nan)
    try:
        sol = np.linalg.solve(kkt, rhs)
    except np.linalg.LinAlgError:
        return np.full(model.dof, np.nan)
    return sol[len(s) - model.dof:len(s)]


def validate(name_or_path, samples: int = 5, seed: int = 0, gravity=None) -> dict:
    """Largest error of each check for one robot.

    Parameters
    ----------
    name_or_path : str or path
        A shipped robot's name or a robot file.
    samples : int
        Random reachable states near home per check.
    seed : int
        Seed of the states, torques and velocities.
    gravity : (2,) sequence of float or None
        Gravity (m/s^2, in the robot plane) of the dynamic checks (DAE, power balance, global
        affine form); ``None``: the file's gravity, or ``(0, -9.81)`` for a horizontal robot, so
        that gravity terms are exercised. The energy drift always runs without gravity and torque
        (kinetic energy is then conserved).

    Returns
    -------
    dict
        ``{check key: figure}`` (see :data:`CHECKS`) plus ``robot``. A figure is NaN when its
        check produced a non-finite number (see :func:`verdicts`); ``zoh_vs_expm`` is ``None``
        without scipy.
    """
    desc = load_description(name_or_path)
    model = build(desc)
    heavy, free = codegen.validation_models(model, gravity)   # the models generate checks too
    rng = np.random.default_rng(seed)
    out = {"robot": desc.name}
    with np.errstate(all="ignore"):   # a non-finite number becomes a NaN figure, not a warning
        out["c_vs_casadi"] = _c_vs_casadi(model, rng, samples)
        out.update(_dynamic_checks(model, heavy, rng, samples))
        out["energy_drift"] = _energy_drift(free, rng)
    return out


def _c_vs_casadi(model: RobotModel, rng, samples: int) -> float:
    """Largest relative difference of every generated C function from its CasADi Function."""
    with tempfile.TemporaryDirectory() as tmp:
        directory = codegen.write(model, Path(tmp))
        lib = compile_shared([directory / f"{model.prefix}.c"], Path(tmp) / "model.so")
        worst = 0.0
        states = _states(model, rng, samples)
        if not states:
            return float("nan")
        for X in states:
            x = X[:model.dof]
            Xg = np.concatenate([X, 0.01 * rng.standard_normal(model.n_drives)])
            Ag, Bg, cg = (np.asarray(v) for v in model.global_linearization(Xg))
            Ac, Bc = (np.asarray(v) for v in model.exact_linearization(X))
            values = {"x": x, "xd": X[model.dof:], "xdd": rng.standard_normal(model.dof), "X": X, "Xg": Xg,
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
                    worst = _worst(worst, _rel(got, ref))
        return worst


def _dynamic_checks(model: RobotModel, heavy: RobotModel, rng, samples: int) -> dict:
    """DAE, exact linearisation, global affine form, power balance (with gravity) and ZOH figures."""
    try:
        import scipy.linalg as sla
    except ImportError:  # pragma: no cover - scipy is in the test extra
        sla = None
    states = _states(model, rng, samples)
    nan = float("nan")
    if not states:
        return dict(dae=nan, exact_linearization=nan, global_affine=nan, power_balance=nan, zoh_vs_expm=nan)
    dae = lin = aff = power = zoh = 0.0
    desc = model.description
    Xs = ca.SX.sym("X", model.nx)
    kin, pot = heavy.energy(Xs)
    grad = ca.Function("energy_gradient", [Xs], [ca.gradient(kin + pot, Xs)])
    driven = list(desc.driven_joint_indices)
    for X in states:
        x, xd = X[:model.dof], X[model.dof:]
        tau = rng.standard_normal(model.n_drives)
        xdd = np.asarray(heavy.forward_dynamics(x, xd, tau), dtype=float).ravel()
        dae = _worst(dae, _rel(xdd, _dae_xdd(heavy, x, xd, tau)))
        for v in (xd, np.where(np.arange(model.dof) == 0, 0.0, xd), np.zeros(model.dof)):
            Xv = np.concatenate([x, v])
            Ac = np.asarray(model.exact_linearization(Xv)[0])
            lin = _worst(lin, _rel(Ac @ Xv, np.asarray(model.state_function(Xv)).ravel()))
        Xg = np.concatenate([X, 0.01 * rng.standard_normal(model.n_drives)])
        u_r = rng.standard_normal(model.n_drives)
        Ag, Bg, cg = (np.asarray(v) for v in heavy.global_linearization(Xg))
        aff = _worst(aff, _rel(Ag @ Xg + Bg @ u_r + cg.ravel(), np.asarray(heavy.global_dynamics(Xg, u_r)).ravel()))
        # dE/dt = grad E . X' against the power of the drive torques; relative to the largest
        # term of the sum, so that the figure is a rounding level whatever the robot's scale
        terms = np.asarray(grad(X), dtype=float).ravel() * np.concatenate([xd, xdd])
        w = (np.asarray(model.null_space(x), dtype=float) @ xd)[driven]
        p = float((tau + joint_torque(desc, w)) @ w)       # less the friction's power
        scale = max(1.0, abs(p), float(np.max(np.abs(terms))))
        power = _worst(power, abs(float(np.sum(terms)) - p) / scale if np.isfinite(scale) else nan)
        if sla is not None:
            nx, m = model.nxg, model.n_drives + 1
            aug = np.zeros((nx + m, nx + m))
            aug[:nx, :nx] = Ag * 1e-3
            aug[:nx, nx:] = np.hstack([Bg, cg.reshape(-1, 1)]) * 1e-3
            if np.all(np.isfinite(aug)):
                E = sla.expm(aug)
                A, B, e = (np.asarray(v) for v in model.discretize_global(Ag, Bg, cg, 1e-3))
                zoh = _worst(zoh, _rel(np.hstack([A, B, e.reshape(-1, 1)]), E[:nx, :]))
            else:
                zoh = nan
    return dict(dae=dae, exact_linearization=lin, global_affine=aff, power_balance=power,
                zoh_vs_expm=zoh if sla is not None else None)


def _energy_drift(free: RobotModel, rng) -> float:
    """Largest relative change of kinetic energy in 1 s of unforced motion without gravity."""
    X = np.concatenate([free.home, 0.05 * rng.standard_normal(free.dof)])
    step = free.plant_step.expand()
    E0 = float(free.energy(X)[0])
    if not (np.isfinite(E0) and E0 > 0.0):
        return float("nan")
    drift = 0.0
    zero = np.zeros(free.n_drives)
    for _ in range(1000):
        X = np.asarray(step(X, zero, 1e-3), dtype=float).ravel()
        drift = _worst(drift, abs(float(free.energy(X)[0]) - E0) / E0)
    return drift


def _cell(value, passed) -> str:
    if value is None:
        return "n/a"
    return f"{value:.1e} {'ok' if passed else 'FAIL'}"


def format_table(results: list[dict]) -> list[str]:
    """Rows: checks; columns: the tolerance, then each robot's figure and verdict (ok / FAIL)."""
    robots = [r["robot"] for r in results]
    width = max(15, *(len(r) + 2 for r in robots))
    lines = [f"{'largest error':<44}{'tolerance':>10}" + "".join(f"{r:>{width}}" for r in robots)]
    passed = [verdicts(r) for r in results]
    for key, label in CHECKS:
        lines.append(f"{label:<44}{TOLERANCES[key]:>10.0e}"
                     + "".join(f"{_cell(r[key], v.get(key)):>{width}}" for r, v in zip(results, passed)))
    return lines


def as_json(results: list[dict]) -> dict:
    """The figures, tolerances and verdicts as plain JSON (a NaN figure becomes ``null``, and fails).

    Returns
    -------
    dict
        ``{"tolerances": {key: tol}, "robots": [{"robot", "passed", "checks": {key: {"label",
        "error", "tolerance", "passed"}}}]}``.
    """
    robots = []
    for r in results:
        v = verdicts(r)
        checks = {}
        for key, label in CHECKS:
            value = r.get(key)
            finite = value is not None and bool(np.isfinite(value))
            checks[key] = {"label": label, "error": float(value) if finite else None,
                           "tolerance": TOLERANCES[key], "passed": v.get(key)}
        robots.append({"robot": r["robot"], "passed": all(v.values()), "checks": checks})
    return {"tolerances": dict(TOLERANCES), "robots": robots}
