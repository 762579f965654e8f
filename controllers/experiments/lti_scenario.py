"""LTI scenario files (``kind = "lti"``): validated settings of the paper-000 experiments.

A scenario describes one experiment: the plant, the controller's model (for plant/model
mismatch), the reference, the Kalman design, the controllers to compare and the disturbance
cases. Every controller is run with every observer structure in every case.

File format (every key is checked; an unknown key, a wrong type or an inconsistent size is a
:class:`ScenarioError` naming the file, the key and the reason)::

    kind = "lti"                  # first line: the scenario kind (controllers.experiments.registry)

    [scenario]
    name = "siso-offset"          # required; used for the output folder
    title = "..."                 # optional, figure title
    description = "..."           # optional
    Ts = 0.1                      # sampling period (s), > 0
    duration = 40.0               # simulated time (s), a whole number of samples
    preview = true                # optional (default true): reference known over the horizon

    [plant]                       # the simulated system
    form = "continuous"           # "continuous" (ZOH-discretised with Ts) or "discrete"
    A = [[0.0, 1.0], [-1.0, -2.0]]
    B = [[0.0], [1.0]]
    C = [[1.0, 0.0]]
    x0 = [0.0, 0.0]               # optional, default zeros
    measurement_noise = 0.0       # optional std of white output noise, scalar or per output
    seed = 0                      # optional seed of the noise generator

    [model]                       # optional: the controllers' model; default the plant's
    form = "continuous"
    A = ...                       # same keys as the plant without x0, noise and seed
    B = ...
    C = ...

    [reference]
    initial = [0.0]               # optional, default zeros (ny)
    [[reference.step]]            # optional, any number, in time order
    time = 1.0                    # s
    value = [1.0]                 # new setpoint (ny), held until the next step

    [kalman]
    observers = ["predictor", "corrector-predictor"]   # eq 28, eqs 29-30
    state_noise = 0.01            # std of the model's process noise per state (Sq = diag), G = I
    input_noise = 0.1             # incremental algorithm: std of the random walk on u(k-1)
    measurement_noise = 0.01      # std of the design measurement noise per output (Sr = diag)
    tol = 1e-12                   # optional, stopping tolerance of the square-root iteration
    max_iter = 10000              # optional

    [[controller]]                # one or more
    name = "absolute"
    algorithm = "absolute"        # or "incremental"
    N = 10
    Nu = 10
    N0 = 0                        # optional, default 0
    lambda = 0.01                 # square-root input weight Qu = lambda (penalty lambda^2)
    Qy = 1.0                      # optional square-root output weight, scalar or per output
    solver = "condensed"          # optional (default "condensed"): "condensed", "riccati" or "auto"
    [controller.constraints]      # optional: the constrained GPC (controllers.experiments.constraints_table)
    u_min = -1.0                  # hard input bounds, one number or one per input; inf / -inf: none
    u_max = 1.0
    du_min = -0.1                 # hard increment bounds (du_min <= 0 <= du_max)
    du_max = 0.1
    Cz = [[1.0, 0.0]]             # soft-bounded outputs z = Cz X over the model state (default C)
    z_min = -2.0                  # soft bounds on z, one number or one per row of Cz
    z_max = 2.0
    soft_weight = 1e6             # exact-penalty weight of the slacks, one number or one per z
    max_iter = 1000               # cap on the active-set changes per sample
    max_active = 2                # optional cap on the bounds the active set holds (default: the unknowns)

    [[case]]                      # one or more disturbance cases
    name = "input"
    [[case.disturbance]]          # zero or more constant steps, switched on at `time`
    at = "input"                  # "input" (added to u) or "output" (added to y)
    time = 20.0
    value = [-0.5]                # nu entries (input) or ny entries (output)

Numbers that are sizes per state, input or output may be given as one number (the same for
all) or as a list of the right length.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from modelgen.tomltable import ScenarioError, TomlTable, typename

from controllers.experiments.constraints_table import Constraints, read_constraints
from controllers.experiments.scenario_file import (DEFAULT_SOLVER, check_horizon, check_kind, check_log_size,
                                                   check_samples, check_signal, read_c_int, read_name,
                                                   read_scenario_file, read_solver)

__all__ = [
    "ScenarioError",
    "Scenario",
    "LTISystem",
    "PlantSettings",
    "ReferenceSettings",
    "KalmanSettings",
    "ControllerSettings",
    "Disturbance",
    "Case",
    "OBSERVERS",
    "load_scenario",
    "parse_scenario",
    "KIND",
]

#: The scenario kind this module reads.
KIND = "lti"

#: Observer structures a scenario may ask for: eq 28 and eqs 29-30 of paper 000.
OBSERVERS = ("predictor", "corrector-predictor")
ALGORITHMS = ("absolute", "incremental")
FORMS = ("continuous", "discrete")

# ---------------------------------------------------------------------------------------------
# settings
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LTISystem:
    """``X' = A X + B u`` (continuous) or ``X(k+1) = A X(k) + B u(k)`` (discrete), ``y = C X``."""

    form: str
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray

    @property
    def nx(self) -> int:
        return self.A.shape[0]

    @property
    def nu(self) -> int:
        return self.B.shape[1]

    @property
    def ny(self) -> int:
        return self.C.shape[0]


@dataclass(frozen=True)
class PlantSettings:
    system: LTISystem
    x0: np.ndarray  # (nx,)
    measurement_noise: np.ndarray  # (ny,) standard deviations
    seed: int


@dataclass(frozen=True)
class ReferenceSettings:
    initial: np.ndarray  # (ny,)
    steps: tuple[tuple[float, np.ndarray], ...]  # (time in s, value (ny,)), in time order

    def at(self, t: float, Ts: float) -> np.ndarray:
        """Setpoint at time ``t`` (a step at ``time`` holds from the first sample ``>= time``)."""
        value = self.initial
        for time, v in self.steps:
            if t >= time - 1e-9 * Ts:
                value = v
        return value


@dataclass(frozen=True)
class KalmanSettings:
    observers: tuple[str, ...]
    state_noise: np.ndarray  # (nx,) std, Sq = diag for the model states
    input_noise: np.ndarray  # (nu,) std of the random walk on u(k-1) (incremental only)
    measurement_noise: np.ndarray  # (ny,) std, Sr = diag
    tol: float
    max_iter: int


@dataclass(frozen=True)
class ControllerSettings:
    name: str
    algorithm: str
    N: int
    Nu: int
    N0: int
    lam: float
    Qy: np.ndarray  # (ny,)
    constraints: Constraints | None = None  # the [controller.constraints] table, None without one
    solver: str = DEFAULT_SOLVER  # "condensed", "riccati" or "auto" (controllers.experiments.scenario_file.SOLVERS)

    @property
    def incremental(self) -> bool:
        return self.algorithm == "incremental"


@dataclass(frozen=True)
class Disturbance:
    at: str  # "input" or "output"
    time: float  # s
    value: np.ndarray  # (nu,) or (ny,)


@dataclass(frozen=True)
class Case:
    name: str
    disturbances: tuple[Disturbance, ...]


@dataclass(frozen=True)
class Scenario:
    """A validated scenario; see the module docstring for the file format."""

    file: str
    name: str
    title: str
    description: str
    Ts: float
    duration: float
    preview: bool
    plant: PlantSettings
    model: LTISystem
    reference: ReferenceSettings
    kalman: KalmanSettings
    controllers: tuple[ControllerSettings, ...]
    cases: tuple[Case, ...]

    @property
    def samples(self) -> int:
        """Number of samples ``k = 0 .. n-1`` (``t = 0 .. duration``)."""
        return int(round(self.duration / self.Ts)) + 1

    def runs(self) -> list[tuple[ControllerSettings, str, Case]]:
        """Every (controller, observer, case) combination, in file order."""
        return [(c, o, case) for case in self.cases for c in self.controllers for o in self.kalman.observers]


# ---------------------------------------------------------------------------------------------
# reading
# ---------------------------------------------------------------------------------------------


def _system(t: TomlTable, Ts: float) -> LTISystem:
    form = t.string("form", choices=FORMS)
    A = t.matrix("A")
    nx = A.shape[0]
    if A.shape != (nx, nx):
        raise t.error("A", f"expected a square matrix, got {A.shape[0]} x {A.shape[1]}")
    B = t.matrix("B", rows=nx, what=" (as A)")
    C = t.matrix("C", cols=nx, what=" (as A)")
    _check_sampled(t, form, A, B, C, Ts)
    return LTISystem(form=form, A=A, B=B, C=C)


def _check_sampled(t: TomlTable, form: str, A, B, C, Ts: float) -> None:
    """Refuse a system whose sampled matrices are not finite (a value that overflows the hold)."""
    from controllers.engine.plants import discretise_system
    from modelgen.errors import GpcgenError

    try:
        with np.errstate(all="ignore"):
            sampled = discretise_system(form, A, B, C, Ts)
    except (GpcgenError, ArithmeticError) as exc:
        raise t.error("A", f"cannot be sampled with Ts = {Ts:g} s: {exc}") from None
    if not all(np.all(np.isfinite(m)) for m in sampled):
        raise t.error("A", f"its zero-order hold over Ts = {Ts:g} s overflows (entries too large for double "
                      f"precision: largest |A Ts| = {np.max(np.abs(A)) * Ts:.3g})")


def parse_scenario(data: dict, file: str | Path = "<scenario>") -> Scenario:
    """Validate a decoded TOML document and return the :class:`Scenario`.

    Raises
    ------
    ScenarioError
        Unknown or missing keys, wrong types, inconsistent sizes or times.
    """
    file = str(file)
    top = TomlTable(file, "", data)
    check_kind(top, KIND)

    s = top.table("scenario")
    name = read_name(s)
    title = s.string("title", default=name)
    description = s.string("description", default="")
    Ts = s.number("Ts", positive=True)
    duration = s.number("duration", positive=True)
    steps = duration / Ts
    check_samples(s, "duration", steps + 1)
    if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
        raise s.error("duration", f"expected a whole number of samples of Ts = {Ts:g} s, got {duration:g} s")
    if round(steps) < 1:
        raise s.error("duration", f"expected at least one sample of Ts = {Ts:g} s, got {duration:g} s")
    preview = s.boolean("preview", default=True)
    s.done()

    p = top.table("plant")
    system = _system(p, Ts)
    nx, nu, ny = system.nx, system.nu, system.ny
    x0 = p.vector("x0", nx, default=[0.0] * nx, what=" (one per plant state)", scalar=False)
    noise = p.vector("measurement_noise", ny, default=0.0, what=" (one per output)", nonnegative=True)
    seed = p.integer("seed", default=0, minimum=0)
    p.done()
    plant = PlantSettings(system=system, x0=x0, measurement_noise=noise, seed=seed)

    m = top.table("model", default=None)
    if m is None:
        model = system
    else:
        model = _system(m, Ts)
        m.done()
        if model.nu != nu:
            raise m.error("B", f"expected {nu} columns (the plant's inputs), got {model.nu}")
        if model.ny != ny:
            raise m.error("C", f"expected {ny} rows (the plant's outputs), got {model.ny}")

    r = top.table("reference")
    initial = check_signal(r, "initial", r.vector("initial", ny, default=[0.0] * ny, what=" (one per output)"))
    ref_steps = []
    last = -math.inf
    for st in r.tables("step", required=False):
        time = st.number("time", nonnegative=True)
        if time < last:
            raise st.error("time", f"expected steps in time order, got {time:g} s after {last:g} s")
        if time > duration:
            raise st.error("time", f"expected a time within the duration {duration:g} s, got {time:g} s")
        last = time
        ref_steps.append((time, check_signal(st, "value", st.vector("value", ny, what=" (one per output)"))))
        st.done()
    r.done()
    reference = ReferenceSettings(initial=initial, steps=tuple(ref_steps))

    k = top.table("kalman")
    observers = k.raw("observers")
    if not isinstance(observers, list) or not observers or not all(isinstance(o, str) for o in observers):
        raise k.error("observers", f"expected a non-empty list of names from {list(OBSERVERS)}, got {typename(observers)}")
    for o in observers:
        if o not in OBSERVERS:
            raise k.error("observers", f"expected names from {list(OBSERVERS)}, got {o!r}")
    if len(set(observers)) != len(observers):
        raise k.error("observers", f"expected each observer once, got {observers}")
    kalman = KalmanSettings(
        observers=tuple(observers),
        state_noise=k.vector("state_noise", model.nx, what=" (one per model state)", nonnegative=True),
        input_noise=k.vector("input_noise", nu, default=0.0, what=" (one per input)", nonnegative=True),
        measurement_noise=k.vector("measurement_noise", ny, what=" (one per output)", nonnegative=True),
        tol=k.number("tol", default=1e-12, positive=True),
        max_iter=read_c_int(k, "max_iter", "iterations", default=10_000),
    )
    k.done()

    controllers = []
    for c in top.tables("controller"):
        cname = read_name(c)
        algorithm = c.string("algorithm", choices=ALGORITHMS)
        N = check_horizon(c, "N", c.integer("N", minimum=1))
        Nu = c.integer("Nu", minimum=1)
        if Nu > N:
            raise c.error("Nu", f"expected a control horizon 1 <= Nu <= N = {N}, got {Nu}")
        N0 = c.integer("N0", default=0, minimum=0)
        if N0 >= N:
            raise c.error("N0", f"expected an initial insensitivity 0 <= N0 < N = {N}, got {N0}")
        lam = c.number("lambda", nonnegative=True)
        Qy = c.vector("Qy", ny, default=1.0, what=" (one per output)", nonnegative=True)
        solver = read_solver(c)
        ct = c.table("constraints", default=None)
        constraints = None if ct is None else read_constraints(ct, nu, model.nx, ny)
        c.done()
        if any(x.name == cname for x in controllers):
            raise c.error("name", f"expected a name not used by another controller, got {cname!r}")
        controllers.append(ControllerSettings(name=cname, algorithm=algorithm, N=N, Nu=Nu, N0=N0, lam=lam, Qy=Qy,
                                              constraints=constraints, solver=solver))
    if any(c.incremental for c in controllers) and not np.any(kalman.input_noise > 0):
        raise k.error(
            "input_noise",
            "expected a positive std for the incremental algorithm: the random walk on u(k-1) is the "
            "disturbance model that makes the loop offset-free (docs/conventions.md section 8)",
        )

    cases = []
    for c in top.tables("case"):
        cname = read_name(c)
        if any(x.name == cname for x in cases):
            raise c.error("name", f"expected a name not used by another case, got {cname!r}")
        dists = []
        for d in c.tables("disturbance", required=False):
            at = d.string("at", choices=("input", "output"))
            time = d.number("time", nonnegative=True)
            if time > duration:
                raise d.error("time", f"expected a time within the duration {duration:g} s, got {time:g} s")
            size = nu if at == "input" else ny
            value = check_signal(d, "value", d.vector("value", size, what=f" (one per {at})"), "a disturbance")
            d.done()
            dists.append(Disturbance(at=at, time=time, value=value))
        c.done()
        cases.append(Case(name=cname, disturbances=tuple(dists)))
    top.done()
    nxp = model.nx + nu
    runs = len(controllers) * len(kalman.observers) * len(cases)
    check_log_size(s, "duration", int(round(steps)) + 1, 1 + 2 * ny + 2 * nu + nxp, runs)

    return Scenario(
        file=file, name=name, title=title, description=description, Ts=Ts, duration=duration,
        preview=preview, plant=plant, model=model, reference=reference, kalman=kalman,
        controllers=tuple(controllers), cases=tuple(cases),
    )


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate an LTI scenario file (a path, or the name of a shipped scenario).

    Raises
    ------
    ScenarioError
        The file cannot be read, is not valid TOML, is not of kind ``"lti"``, or fails validation.
    """
    path, data = read_scenario_file(path, KIND)
    return parse_scenario(data, path)
