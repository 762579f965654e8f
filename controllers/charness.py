"""The C test harness (``controllers/c/harness.c``): build it, write its configuration, run it.

The harness is a C ``main`` that closes the loop between a generated plant step function
``(X, u, Ts) -> X_next`` (a robot's nonlinear ``plant_step`` / ``plant_step_drives``, or an LTI
plant generated here) and the compiled GPC + Kalman loop, with constant input and output
disturbances and measurement noise, and writes the CSV log of :class:`controllers.simulate.SimulationLog`
(``t, w.., y.., u.., du.., xhat..``), optionally with the time of every step.

Measurement noise is either a table (for example the samples :class:`controllers.simulate.LTIPlant`
draws from ``numpy.random.default_rng(seed)``, so that both backends see the same noise) or drawn by
the harness's own seeded generator, whose Python twin is :class:`NoiseGenerator`.
"""

from __future__ import annotations

import math
import os
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from controllers.cloop import (
    C_DIR,
    LoopError,
    LoopSettings,
    ModelSpec,
    _codegen,
    _digest,
    compile_executable,
    compile_model_objects,
    default_build_dir,
    library_sources,
)

__all__ = ["NoiseGenerator", "HarnessResult", "FuzzResult", "lti_plant", "build_harness", "harness_config",
           "write_config", "run_harness", "run_fuzz", "first_sample_at", "RobotScenario", "ROBOT_SCENARIOS",
           "robot_setup", "run_robot_c", "run_robot_python", "run_scenario_c"]

_MASK = (1 << 64) - 1


class NoiseGenerator:
    """The harness's deterministic normal generator: splitmix64, 53-bit uniforms, Box-Muller.

    ``normal()`` returns ``sqrt(-2 ln(1 - u1)) cos(2 pi u2)`` for two consecutive uniforms
    ``u = (x >> 11) 2^-53``; the C code computes bit for bit the same numbers (the same libm).
    """

    def __init__(self, seed: int):
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**53:
            raise LoopError(f"seed: expected an integer in [0, 2^53), got {seed!r}")
        self.state = int(seed)

    def _next(self) -> int:
        self.state = (self.state + 0x9E3779B97F4A7C15) & _MASK
        z = self.state
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
        return z ^ (z >> 31)

    def uniform(self) -> float:
        return (self._next() >> 11) * (1.0 / 9007199254740992.0)

    def normal(self) -> float:
        u1 = self.uniform()
        u2 = self.uniform()
        return math.sqrt(-2.0 * math.log(1.0 - u1)) * math.cos(6.283185307179586 * u2)


def first_sample_at(time: float, Ts: float, samples: int) -> int:
    """First sample ``k`` with ``k Ts >= time - 1e-9 Ts`` (the switching rule of ``LTIPlant``); ``samples`` if none."""
    for k in range(samples + 1):
        if k * Ts >= time - 1e-9 * Ts:
            return k
    return samples


def lti_plant(name: str, A, B, out_dir: Path):
    """``<name>_plant_step(X, u, Ts) -> A X + B u`` (a discrete plant; ``Ts`` unused), generated as C.

    Returns the CasADi Function and the path of its C source.
    """
    import casadi as ca

    A = np.array(A, dtype=float)
    B = np.array(B, dtype=float)
    nx, nu = B.shape
    X = ca.SX.sym("X", nx)
    u = ca.SX.sym("u", nu)
    Ts = ca.SX.sym("Ts")
    f = ca.Function(f"{name}_plant_step", [X, u, Ts], [ca.mtimes(ca.DM(A), X) + ca.mtimes(ca.DM(B), u)],
                    ["X", "u", "Ts"], ["X_next"])
    return f, _codegen([f], name, out_dir)


def build_harness(model: ModelSpec, plant, plant_sources: Sequence[Path] = (), out_dir: Path | None = None,
                  opt: str = "-O2", extra: Sequence[str] = (), main: str = "harness.c",
                  object_dir: Path | None = None, shared: bool = False) -> Path:
    """Compile the harness for ``model`` and the plant Function ``plant`` (cached by content).

    Parameters
    ----------
    model : ModelSpec
    plant : casadi.Function
        ``(X, u, Ts) -> X_next``; its C must be in ``plant_sources`` or the model's sources.
    plant_sources : sequence of Path
    out_dir : Path, optional
        Default: the build directory.
    opt, extra :
        Optimisation flag and extra compiler/linker arguments (e.g. ``-fsanitize=address,undefined``)
        of the loop and the main; the generated code is linked from :func:`controllers.cloop.compile_model_objects`.
    object_dir : Path, optional
        Cache of the compiled generated code (default ``build/cloop/obj``).
    shared : bool
        Link the loop, the model and the plant as a shared library (:func:`controllers.cloop.build_library`)
        instead of into the program, so that its functions can be interposed (``LD_PRELOAD``).
    """
    from controllers.cloop import build_library

    generated = []
    for s in (*model.sources, *plant_sources):
        if Path(s) not in generated:
            generated.append(Path(s))
    out_dir = Path(out_dir) if out_dir is not None else default_build_dir()
    if shared:
        lib = build_library([model], out_dir, opt=opt, extra=extra, object_dir=object_dir,
                            extra_sources=plant_sources)
        sources = [C_DIR / main, lib]
        extra = [*extra, f"-Wl,-rpath,{lib.parent}"]
    else:
        sources = library_sources() + [C_DIR / main] + compile_model_objects(generated, object_dir)
    defines = [f"GG_LINEARIZATION={model.linearization.name()}", f"GG_PLANT_STEP={plant.name()}"]
    for role, macro in (("input_map", "GG_INPUT_MAP"), ("force_offset", "GG_FORCE_OFFSET"),
                        ("output_offset", "GG_OUTPUT_OFFSET")):
        f = getattr(model, role)
        if f is not None:
            defines.append(f"{macro}={f.name()}")
    if model.time == "discrete":
        defines.append("GG_DISCRETE")
    if model.affine:
        defines.append("GG_AFFINE")
    exe = out_dir / f"{Path(main).stem}-{_digest(sources, (opt, *extra, *defines))}"
    if not exe.is_file():
        tmp = exe.with_name(exe.name + f".{os.getpid()}.tmp")
        compile_executable(sources, tmp, opt=opt, extra=extra, defines=defines)
        os.replace(tmp, exe)
    return exe


def harness_config(model: ModelSpec, settings: LoopSettings, *, samples: int, W, preview: bool, plant_x0, plant_C,
                   noise=None, noise_std=None, noise_seed: int | None = None, dist_input=(), dist_output=()) -> dict:
    """The harness's configuration entries (name -> 2-D array).

    Parameters
    ----------
    model : ModelSpec
    settings : LoopSettings
    samples : int
        Samples ``k = 0 .. samples-1``.
    W : array_like, shape (samples + N, ny)
        Setpoint at every sample (the horizon is rows ``k+1..k+N`` with ``preview``, else row ``k``).
    preview : bool
    plant_x0 : array_like (npx,)
        Initial plant state.
    plant_C : array_like (ny, npx)
        ``y = C_plant X_plant`` (+ disturbance + noise).
    noise : array_like (samples, ny), optional
        Measurement noise table; or ``noise_std`` (ny) and ``noise_seed`` for the harness's generator.
    dist_input, dist_output : sequence of (k_start, value)
        Constant disturbances on the plant input (nu) and the measurement (ny) from ``k_start`` on.
    """
    s = settings
    ny, nu = model.ny, model.nu
    W = np.array(W, dtype=float)
    if W.shape != (samples + s.N, ny):
        raise LoopError(f"W: expected shape ({samples + s.N}, {ny}) (samples + N, ny), got {W.shape}")
    e = {
        "samples": samples, "Ts": s.Ts, "N": s.N, "Nu": s.Nu, "N0": s.N0, "incremental": int(s.incremental),
        "observer": 1 if s.observer == "corrector-predictor" else 0, "kalman_sweeps": s.kalman_sweeps,
        "kalman_max_iter": s.kalman_max_iter, "kalman_tol": s.kalman_tol, "rank_rtol": s.rank_rtol,
        "preview": int(bool(preview)),
    }
    out = {k: np.array([[float(v)]]) for k, v in e.items()}
    out.update({"C": np.array(model.C, dtype=float), "Qy": s.Qy, "Qu": s.Qu, "Sq": s.Sq, "Sr": s.Sr,
                "x0": s.x0.reshape(-1, 1), "u0": s.u0.reshape(-1, 1), "w": W,
                "plant_x0": np.array(plant_x0, dtype=float).reshape(-1, 1),
                "plant_C": np.array(plant_C, dtype=float).reshape(ny, -1)})
    if s.G is not None:
        out["G"] = s.G
    bounds = {k: getattr(s, k) for k in ("u_min", "u_max", "du_min", "du_max") if getattr(s, k, None) is not None}
    for k, v in bounds.items():  # hard bounds (+-inf: none), written as %.17g reads back
        out[k] = np.array(v, dtype=float).reshape(-1, 1)
    if bounds or getattr(s, "soft", False):
        out["qp_max_iter"] = np.array([[float(s.qp_max_iter)]])
    if getattr(s, "soft", False):  # soft output bounds: z = Cz X (Cz absent: C)
        nz = ny if s.Cz is None else np.atleast_2d(s.Cz).shape[0]
        for k in ("z_min", "z_max", "soft_weight"):
            if getattr(s, k) is not None:
                out[k] = np.broadcast_to(np.asarray(getattr(s, k), dtype=float), (nz,)).reshape(-1, 1)
        if s.Cz is not None:
            out["Cz"] = np.array(s.Cz, dtype=float)
    if noise is not None:
        noise = np.array(noise, dtype=float)
        if noise.shape != (samples, ny):
            raise LoopError(f"noise: expected shape ({samples}, {ny}), got {noise.shape}")
        out["noise"] = noise
    if noise_std is not None:
        if noise is not None or noise_seed is None:
            raise LoopError("noise_std: expected together with noise_seed and without a noise table")
        out["noise_std"] = np.array(noise_std, dtype=float).reshape(ny, 1)
        out["noise_seed"] = np.array([[float(NoiseGenerator(noise_seed).state)]])
    for key, dists, size in (("dist_input", dist_input, nu), ("dist_output", dist_output, ny)):
        rows = [[float(k0), *np.broadcast_to(np.asarray(v, dtype=float), (size,))] for k0, v in dists]
        if rows:
            out[key] = np.array(rows)
    return out


def write_config(entries: dict, path: Path) -> Path:
    """Write entries as ``name rows cols values`` (column-major, ``%.17g``)."""
    path = Path(path)
    lines = []
    for name, value in entries.items():
        a = np.atleast_2d(np.array(value, dtype=float))
        body = " ".join(f"{x:.17g}" for x in a.ravel(order="F"))
        lines.append(f"{name} {a.shape[0]} {a.shape[1]} {body}")
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


@dataclass
class HarnessResult:
    """Outcome of :func:`run_harness`: exit status, stderr, the log columns and the step times."""

    returncode: int
    stderr: str
    columns: list
    table: np.ndarray | None
    times: np.ndarray | None

    def column_block(self, label: str) -> np.ndarray:
        """The columns ``<label>0, <label>1, ...`` as an (n, k) array."""
        idx = [i for i, c in enumerate(self.columns) if c.rstrip("0123456789") == label and c != label]
        return self.table[:, idx]


def run_harness(exe: Path, entries: dict, workdir: Path, name: str = "run", timing: bool = False,
                prefix: Sequence[str] = (), env: dict | None = None, timeout: float = 600.0) -> HarnessResult:
    """Run the harness on ``entries`` in ``workdir``; returns the log (and step times with ``timing``).

    ``prefix`` is put before the command (for example ``valgrind --error-exitcode=99``).
    """
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    cfg = write_config(entries, workdir / f"{name}.cfg")
    log = workdir / f"{name}.csv"
    cmd = [*prefix, str(exe), str(cfg), str(log)]
    times_path = workdir / f"{name}-times.csv"
    if timing:
        cmd.append(str(times_path))
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=timeout)
    columns, table, times = [], None, None
    if log.is_file() and log.stat().st_size > 0:
        with log.open() as fh:
            columns = fh.readline().strip().split(",")
        data = np.loadtxt(log, delimiter=",", skiprows=1, ndmin=2)
        table = data if data.size else np.zeros((0, len(columns)))
    if timing and times_path.is_file():
        times = np.loadtxt(times_path, delimiter=",", skiprows=1, ndmin=2)
    return HarnessResult(proc.returncode, proc.stderr, columns, table, times)


@dataclass
class FuzzResult:
    """Outcome of :func:`run_fuzz`: exit status, stderr, non-finite outputs seen and steps per status."""

    returncode: int
    stderr: str
    nonfinite: int | None
    counts: dict
    resets: int | None = None


def run_fuzz(exe: Path, entries: dict, workdir: Path, steps: int, seed: int, name: str = "fuzz",
             prefix: Sequence[str] = (), env: dict | None = None, timeout: float = 900.0) -> FuzzResult:
    """``harness --fuzz``: ``steps`` random measurements and references (finite, huge, NaN, Inf)."""
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    cfg = write_config(entries, workdir / f"{name}.cfg")
    proc = subprocess.run([*prefix, str(exe), "--fuzz", str(cfg), str(int(steps)), str(int(seed))],
                          capture_output=True, text=True, env=env, timeout=timeout)
    counts, nonfinite, resets = {}, None, None
    for line in proc.stdout.splitlines():
        parts = line.split()
        if line.startswith("fuzz steps") and len(parts) == 7:
            nonfinite, resets = int(parts[4]), int(parts[6])
        elif len(parts) == 2 and parts[0].startswith("GPCGEN_"):
            counts[parts[0]] = int(parts[1])
    return FuzzResult(proc.returncode, proc.stderr, nonfinite, counts, resets)


# ---------------------------------------------------------------------------------------------
# LTI scenario files (controllers.scenario) on the compiled loop
# ---------------------------------------------------------------------------------------------


def _c_name(text: str) -> str:
    """A C identifier from a scenario name (``siso-offset`` -> ``siso_offset``)."""
    out = "".join(ch if ch.isalnum() else "_" for ch in text)
    return out if out[:1].isalpha() else f"s_{out}"


def scenario_model(scenario, out_dir: Path) -> ModelSpec:
    """The controllers' model of an LTI scenario as a compiled-loop model (``<name>_model_linearization``)."""
    from controllers.cloop import lti_model

    m = scenario.model
    return lti_model(f"{_c_name(scenario.name)}_model", m.A, m.B, m.C, m.form, out_dir)


def scenario_settings(scenario, spec: ModelSpec, settings, observer: str, kalman_sweeps: int = 0) -> LoopSettings:
    """Loop settings of one controller entry of an LTI scenario, the design of :mod:`controllers.reproduce`.

    The GPC of ``settings`` (``Qy``, ``Qu = lambda``), the Kalman noise of ``scenario.kalman``
    (``Sq = diag(state_noise[, input_noise])``, ``G = I``, ``Sr = diag(measurement_noise)``), the
    first sample iterated from ``S = 0`` with the scenario's ``tol`` and ``max_iter`` (the
    steady-state gain of :func:`controllers.simulate.kalman_design`), and ``kalman_sweeps`` per
    sample after it (0: keep that gain, as the Python backend does for a fixed model).
    """
    k = scenario.kalman
    noise = np.concatenate([k.state_noise, k.input_noise]) if settings.incremental else k.state_noise
    return LoopSettings.make(spec, N=settings.N, Nu=settings.Nu, N0=settings.N0, incremental=settings.incremental,
                             Ts=scenario.Ts, observer=observer, Qy=settings.Qy, Qu=settings.lam, Sq=np.diag(noise),
                             Sr=np.diag(k.measurement_noise), kalman_sweeps=kalman_sweeps, kalman_max_iter=k.max_iter,
                             kalman_tol=k.tol)


def scenario_reference(scenario, N: int) -> np.ndarray:
    """Setpoints ``w(k)``, ``k = 0 .. samples + N - 1`` (as :func:`controllers.simulate.simulate` tabulates them)."""
    return np.array([scenario.reference.at(k * scenario.Ts, scenario.Ts) for k in range(scenario.samples + N)])


def scenario_plant(scenario, out_dir: Path):
    """The scenario's plant, discretised as the Python backend does, as a generated step function."""
    from controllers.simulate import discretise_system

    p = scenario.plant
    A, B, C = discretise_system(p.system.form, p.system.A, p.system.B, p.system.C, scenario.Ts)
    f, src = lti_plant(f"{_c_name(scenario.name)}_plant", A, B, out_dir)
    return f, src, C


def scenario_noise(scenario) -> np.ndarray:
    """The measurement noise :class:`controllers.simulate.LTIPlant` draws, sample by sample (samples, ny)."""
    p = scenario.plant
    rng = np.random.default_rng(p.seed)
    ny = p.system.ny
    return np.array([p.measurement_noise * rng.standard_normal(ny) for _ in range(scenario.samples)])


def scenario_case_config(scenario, spec: ModelSpec, loop_settings: LoopSettings, case, plant_C) -> dict:
    """Harness configuration of one run: reference, noise table, disturbances of ``case``."""
    n, Ts = scenario.samples, scenario.Ts
    dist_in = [(first_sample_at(d.time, Ts, n), d.value) for d in case.disturbances if d.at == "input"]
    dist_out = [(first_sample_at(d.time, Ts, n), d.value) for d in case.disturbances if d.at == "output"]
    return harness_config(spec, loop_settings, samples=n, W=scenario_reference(scenario, loop_settings.N),
                          preview=scenario.preview, plant_x0=scenario.plant.x0, plant_C=plant_C,
                          noise=scenario_noise(scenario), dist_input=dist_in, dist_output=dist_out)


def log_from_result(result: HarnessResult):
    """The harness's CSV as a :class:`controllers.simulate.SimulationLog` (``cost`` is not logged: NaN)."""
    from controllers.simulate import SimulationLog

    t = result.table[:, 0]
    return SimulationLog(t=t, w=result.column_block("w"), y=result.column_block("y"), u=result.column_block("u"),
                         du=result.column_block("du"), xhat=result.column_block("xhat"), cost=np.full(t.shape, np.nan))


def run_scenario_c(scenario, out_dir=None, figures: bool = True, build_dir: Path | None = None,
                   kalman_sweeps: int = 0):
    """Every (controller, observer, case) of an LTI scenario on the C harness, with the outputs of
    :func:`controllers.reproduce.run_scenario` (CSV logs, ``summary.json``, figures).

    The plant (the scenario's, discretised by :func:`controllers.simulate.discretise_system`), its
    noise (the draws of ``LTIPlant``) and disturbances are those of the Python backend, so the logs
    agree with it to rounding. The summary's Kalman section is the Python design, which the C loop
    repeats on its first sample; ``summary["backend"]`` is ``"c"``.

    Raises
    ------
    controllers.scenario.ScenarioError
        As for the Python backend (a rank-deficient criterion, a Kalman iteration that does not
        converge), or when the harness reports a failed step.
    """
    import json

    from controllers import reproduce
    from controllers.scenario import ScenarioError

    out = Path(out_dir) if out_dir is not None else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    build = Path(build_dir) if build_dir is not None else default_build_dir()
    designs = {c.name: reproduce.build_controller(scenario, c) for c in scenario.controllers}
    spec = scenario_model(scenario, build / "lti")
    plant, plant_src, plant_C = scenario_plant(scenario, build / "lti")
    exe = build_harness(spec, plant, [plant_src], out_dir=build)
    runs = []
    work = build / "runs" / _c_name(scenario.name)
    for settings, structure, case in scenario.runs():
        loop_settings = scenario_settings(scenario, spec, settings, structure, kalman_sweeps)
        cfg = scenario_case_config(scenario, spec, loop_settings, case, plant_C)
        name = f"{settings.name}-{structure}-{case.name}"
        res = run_harness(exe, cfg, work, name=name)
        if res.returncode != 0:
            raise ScenarioError(scenario.file, f"controller {settings.name!r}",
                                f"the C loop failed in run {name}: {res.stderr.strip()}")
        log = log_from_result(res)
        run = reproduce.RunResult(name=name, controller=settings.name, algorithm=settings.algorithm,
                                  observer=structure, case=case.name, log=log,
                                  metrics=reproduce._metrics(scenario, log, case))
        if out is not None:
            run.csv = log.write_csv(out / f"{name}.csv")
        runs.append(run)
    summary = reproduce._summary(scenario, designs, runs)
    summary["backend"] = "c"
    result = reproduce.ScenarioResult(scenario=scenario, runs=runs, summary=summary, out_dir=out)
    if out is not None:
        if figures:
            result.figures, result.figure_note = reproduce._figures(scenario, runs, out)
        else:
            result.figure_note = "figures not requested"
        summary["figures"] = [p.name for p in result.figures]
        if result.figure_note:
            summary["figure_note"] = result.figure_note
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    return result


# ---------------------------------------------------------------------------------------------
# robot scenarios: the generated nonlinear plant, on both backends
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RobotScenario:
    """A closed-loop experiment on a shipped robot: the nonlinear plant, its mismatch, the move, the design.

    The plant is the robot's RK4 ``plant_step`` (mechanical: torques in) or ``plant_step_drives``
    (global: terminal voltages in), built from the robot file with the platform mass multiplied by
    ``payload`` (the model's mismatch); the measurement is the platform pose with white noise of
    std ``plant_noise`` from the seeded generator (:class:`NoiseGenerator`); a constant
    disturbance ``disturbance`` (per drive: Nm, or V) is added to the plant input from
    ``disturbance_time`` on. The reference is a quintic point-to-point move of the pose by
    ``move`` from home, starting at ``move_start`` and lasting ``move_time``, known over the
    horizon (preview).

    The controller's model is :func:`controllers.cloop.robot_model` of ``kind``; the Kalman design
    has process noise stds ``state_noise`` (pose, velocity, motor torque of the global model) and,
    for the incremental algorithm, a random walk of std ``input_noise`` on the effective input,
    entering through ``pinv(R^T T)`` at home for a robot with more drives than degrees of freedom
    (the internal-force direction does not show at the pose, a random walk on it would not be
    detectable); ``measurement_noise`` is the design's output noise std.
    """

    name: str
    robot: str
    kind: str
    algorithm: str = "incremental"
    observer: str = "corrector-predictor"
    Ts: float = 1e-3
    duration: float = 2.0
    N: int = 20
    Nu: int | None = None
    N0: int | None = None
    Qy: float = 1e3
    Qu: float = 1e-2
    move: tuple = (0.02, -0.02, 0.05)
    move_start: float = 0.1
    move_time: float = 0.4
    state_noise: tuple = (1e-6, 1e-4, 1e-3)
    input_noise: float = 1e-2
    measurement_noise: float = 1e-5
    plant_noise: float = 1e-5
    seed: int = 1
    disturbance_time: float = 1.2
    disturbance: float = 0.05
    payload: float = 1.2
    kalman_sweeps: int = 1
    kalman_tol: float = 1e-10
    kalman_max_iter: int = 100_000

    @property
    def incremental(self) -> bool:
        return self.algorithm == "incremental"

    @property
    def samples(self) -> int:
        return int(round(self.duration / self.Ts)) + 1


#: Shipped robot scenarios (2 s at 1 kHz each).
ROBOT_SCENARIOS = {
    sc.name: sc
    for sc in (
        RobotScenario("fivebar-mechanical", "fivebar", "mechanical", N=10),
        RobotScenario("fivebar-global", "fivebar", "global", N=10, disturbance=0.5),
        RobotScenario("fivebar-mechanical-absolute", "fivebar", "mechanical", algorithm="absolute", N=10),
        RobotScenario("platform-4rrr-global", "platform-4rrr", "global", disturbance=0.5),
        RobotScenario("platform-4rrr-mechanical", "platform-4rrr", "mechanical"),
    )
}


@dataclass
class RobotSetup:
    """Everything both backends of a :class:`RobotScenario` need."""

    scenario: RobotScenario
    robot: object            # modelgen RobotModel of the controller
    plant_robot: object      # modelgen RobotModel of the plant (the payload mismatch)
    spec: ModelSpec
    settings: LoopSettings
    plant: object            # casadi.Function (X, u, Ts) -> X_next
    plant_sources: tuple
    W: np.ndarray            # (samples + N, i) setpoints
    X0: np.ndarray           # plant's initial state
    dist_input: list


def _quintic(t, t0, T):
    tau = np.clip((np.asarray(t) - t0) / T, 0.0, 1.0)
    return 10 * tau**3 - 15 * tau**4 + 6 * tau**5


def robot_setup(sc: RobotScenario, build_dir: Path | None = None) -> RobotSetup:
    """Models, plant, settings and reference of a robot scenario (generating C into ``build_dir``)."""
    import dataclasses

    import modelgen.model as mm
    from modelgen.description import load_description

    from controllers.cloop import robot_model

    build = Path(build_dir) if build_dir is not None else default_build_dir()
    if sc.kind not in ("mechanical", "global"):
        raise LoopError(f"kind: expected 'mechanical' or 'global', got {sc.kind!r}")
    if sc.algorithm not in ("absolute", "incremental"):
        raise LoopError(f"algorithm: expected 'absolute' or 'incremental', got {sc.algorithm!r}")
    desc = load_description(sc.robot)
    robot = mm.build(desc)
    spec = robot_model(robot, sc.kind, out_dir=build / "generated")
    i, nx, nu = robot.dof, spec.nx, spec.nu
    quantity = "plant_step" if sc.kind == "mechanical" else "plant_step_drives"
    plant_desc = dataclasses.replace(desc, name=f"{desc.name}-plant",
                                     platform=dataclasses.replace(desc.platform, mass=desc.platform.mass * sc.payload))
    plant_robot = mm.build(plant_desc)
    plant = plant_robot.functions[quantity]
    plant_src = _codegen([plant], plant_robot.prefix, build / "generated" / plant_desc.name)

    incremental = sc.incremental
    nxp = nx + (nu if incremental else 0)
    pos, vel, mk = sc.state_noise
    sq = [*[pos] * i, *[vel] * i, *[mk] * (nx - 2 * i)]
    G = None
    if incremental:
        if nu > i:
            T = np.array(robot.input_map(robot.home))
            G = np.zeros((nxp, nx + i))
            G[:nx, :nx] = np.eye(nx)
            G[nx:, nx:] = np.linalg.pinv(T) if sc.kind == "mechanical" else np.linalg.pinv(T @ _torque_ratio(desc))
            sq += [sc.input_noise] * i
        else:
            sq += [sc.input_noise] * nu
    x0 = np.zeros(nxp)
    x0[:i] = robot.home
    Nu = sc.Nu if sc.Nu is not None else (sc.N - 1 if incremental else sc.N)
    N0 = sc.N0 if sc.N0 is not None else (1 if incremental else 0)
    settings = LoopSettings.make(spec, N=sc.N, Nu=Nu, N0=N0, incremental=incremental, Ts=sc.Ts, observer=sc.observer,
                                 Qy=sc.Qy, Qu=sc.Qu, G=G, Sq=np.diag(sq), Sr=sc.measurement_noise * np.eye(i), x0=x0,
                                 kalman_sweeps=sc.kalman_sweeps, kalman_tol=sc.kalman_tol,
                                 kalman_max_iter=sc.kalman_max_iter)
    t = np.arange(sc.samples + sc.N) * sc.Ts
    W = robot.home + np.outer(_quintic(t, sc.move_start, sc.move_time), np.array(sc.move[:i], dtype=float))
    X0 = np.zeros(nx)
    X0[:i] = robot.home
    k_d = first_sample_at(sc.disturbance_time, sc.Ts, sc.samples)
    return RobotSetup(scenario=sc, robot=robot, plant_robot=plant_robot, spec=spec, settings=settings, plant=plant,
                      plant_sources=(plant_src,), W=W, X0=X0, dist_input=[(k_d, np.full(nu, sc.disturbance))])


def _torque_ratio(desc) -> np.ndarray:
    """diag(ratio * eta) of the driven arms (joint torque per motor torque)."""
    drives = [desc.arms[a].drive for a in desc.driven]
    return np.diag([d.gear_ratio * d.efficiency for d in drives])


def run_robot_c(setup: RobotSetup, workdir: Path, build_dir: Path | None = None, timing: bool = False,
                opt: str = "-O2", extra: Sequence[str] = (), prefix: Sequence[str] = (),
                profile: bool = True) -> HarnessResult:
    """The scenario on the C harness (generated plant, compiled loop).

    With ``timing`` the harness times every step (and, with ``profile``, its phases, at the cost of
    a dozen clock reads per step).
    """
    sc = setup.scenario
    exe = build_harness(setup.spec, setup.plant, setup.plant_sources, out_dir=build_dir, opt=opt, extra=extra)
    cfg = harness_config(setup.spec, setup.settings, samples=sc.samples, W=setup.W[:sc.samples + setup.settings.N],
                         preview=True, plant_x0=setup.X0, plant_C=setup.spec.C,
                         noise_std=np.full(setup.spec.ny, sc.plant_noise), noise_seed=sc.seed,
                         dist_input=setup.dist_input)
    if not profile:
        cfg["profile"] = np.array([[0.0]])
    return run_harness(exe, cfg, workdir, name=sc.name, timing=timing, prefix=prefix)


def run_robot_python(setup: RobotSetup, samples: int | None = None):
    """The scenario on the Python backend: the CasADi plant and the numpy twin of the loop.

    Returns a :class:`controllers.simulate.SimulationLog` with the harness's columns.
    """
    from controllers.loop import ReferenceLoop
    from controllers.simulate import SimulationLog

    sc = setup.scenario
    n = sc.samples if samples is None else samples
    spec, N = setup.spec, setup.settings.N
    loop = ReferenceLoop(spec, setup.settings)
    noise = NoiseGenerator(sc.seed)
    X = setup.X0.copy()
    nu, ny = spec.nu, spec.ny
    u = np.zeros(nu)
    u_prev = np.zeros(nu)
    rows = {"y": [], "u": [], "du": [], "xhat": []}
    for k in range(n):
        if k > 0:
            up = u.copy()
            for k0, value in setup.dist_input:
                if k - 1 >= k0:
                    up = up + value
            X = np.array(setup.plant(X, up, sc.Ts), dtype=float).ravel()
        y = np.array([sum(spec.C[j, i] * X[i] for i in range(X.size)) for j in range(ny)])
        y = y + np.array([sc.plant_noise * noise.normal() for _ in range(ny)])
        u = loop.step(y, setup.W[k + 1:k + 1 + N])
        rows["y"].append(y)
        rows["u"].append(u)
        rows["du"].append(loop.move if setup.settings.incremental else u - u_prev)
        rows["xhat"].append(loop.xhat)
        u_prev = u
    t = np.arange(n) * sc.Ts
    return SimulationLog(t=t, w=setup.W[:n].copy(), y=np.array(rows["y"]), u=np.array(rows["u"]),
                         du=np.array(rows["du"]), xhat=np.array(rows["xhat"]), cost=np.full(n, np.nan))
