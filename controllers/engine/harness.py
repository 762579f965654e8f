"""The C test harness (``controllers/engine/harness.c``): build it, write its configuration, run it.

The harness is a C ``main`` that closes the loop between a generated plant step function
``(X, u, Ts) -> X_next`` (a robot's nonlinear ``plant_step`` / ``plant_step_drives``, or an LTI
plant generated here) and the compiled GPC + Kalman loop, with constant input and output
disturbances and measurement noise, and writes the CSV log of :class:`controllers.engine.log.SimulationLog`
(``t, w.., y.., u.., du.., xhat..``), optionally with the time of every step.

Measurement noise is either a table (for example the samples :class:`controllers.engine.plants.LTIPlant`
draws from ``numpy.random.default_rng(seed)``, so that both backends see the same noise) or drawn by
the harness's own seeded generator, whose Python twin is :class:`NoiseGenerator`.
"""

from __future__ import annotations

import math
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from controllers.loop.build import (
    build_library,
    compile_executable,
    compile_loop_objects,
    compile_model_objects,
    default_build_dir,
    digest,
)
from controllers.engine.log import SimulationLog
from controllers.engine.output import write_text
from controllers.loop.model import LOOP_SOLVERS, LoopError, LoopSettings, ModelSpec, generate_functions

#: The folder of the harness's C main (``harness.c``), beside this module.
ENGINE_DIR = Path(__file__).resolve().parent

__all__ = ["NoiseGenerator", "HarnessResult", "FuzzResult", "PRECISIONS", "lti_plant", "single_precision_sources",
           "build_harness", "harness_config",
           "write_config", "run_harness", "run_fuzz", "first_sample_at", "log_from_result"]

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
    return f, generate_functions([f], name, out_dir)


#: The precisions of the compiled loop :func:`build_harness` builds (``gpcgen_real``).
PRECISIONS = ("double", "single")


def single_precision_sources(model: ModelSpec, plant, out_dir: Path) -> list[Path]:
    """The C a single-precision harness links: the model's functions for ``casadi_real`` float, the plant's in double.

    The functions the loop calls (linearization, input map, force offset, output offset) are
    rendered by :func:`modelgen.codegen.render_functions` with ``real="float"``; the plant, the
    truth the harness simulates, stays double. Written under ``out_dir/single/<hash>/`` (the hash
    of the rendered bytes), never into ``generated/``.
    """
    import hashlib

    from modelgen.codegen import render_functions

    import re

    roles = ("linearization", "input_map", "force_offset", "output_offset")
    functions = [getattr(model, r) for r in roles if getattr(model, r) is not None]
    stem = re.sub(r"\W", "_", model.name)  # a C identifier (CasADi's file prefix must be one)
    rendered = {**render_functions(functions, f"{stem}_single", "float"),
                **render_functions([plant], f"{stem}_plant_double", "double")}
    h = hashlib.sha256()
    for name in sorted(rendered):
        h.update(name.encode())
        h.update(rendered[name])
    folder = Path(out_dir) / "single" / h.hexdigest()[:16]
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, data in sorted(rendered.items()):
        path = folder / name
        if not path.is_file() or path.read_bytes() != data:
            write_text(path, data.decode())
        if name.endswith(".c"):
            paths.append(path)
    return paths


def build_harness(model: ModelSpec, plant, plant_sources: Sequence[Path] = (), out_dir: Path | None = None,
                  opt: str = "-O2", extra: Sequence[str] = (), main: str = "harness.c",
                  object_dir: Path | None = None, shared: bool = False, precision: str = "double") -> Path:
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
        of the loop and the main; the generated code is linked from :func:`controllers.loop.build.compile_model_objects`.
    object_dir : Path, optional
        Cache of the compiled generated code (default ``build/cloop/obj``).
    shared : bool
        Link the loop, the model and the plant as a shared library (:func:`controllers.loop.build.build_library`)
        instead of into the program, so that its functions can be interposed (``LD_PRELOAD``).
    precision : {"double", "single"}
        The loop's real type: ``"single"`` compiles it with ``-DGPCGEN_SINGLE`` and links the
        model's functions rendered for float (:func:`single_precision_sources`; the plant stays
        double, ``plant_sources`` and the model's own sources are not used). Not with ``shared``.

    Raises
    ------
    LoopError
        An unknown ``precision``, or ``"single"`` with ``shared``.
    """
    if precision not in PRECISIONS:
        raise LoopError(f"precision: expected one of {PRECISIONS}, got {precision!r}")
    if precision == "single" and shared:
        raise LoopError("precision: expected 'double' with shared=True (the shared library is the ctypes one)")
    out_dir = Path(out_dir) if out_dir is not None else default_build_dir()
    if precision == "single":
        generated = single_precision_sources(model, plant, out_dir)
    else:
        generated = []
        for s in (*model.sources, *plant_sources):
            if Path(s) not in generated:
                generated.append(Path(s))
    if shared:
        lib = build_library([model], out_dir, opt=opt, extra=extra, object_dir=object_dir,
                            extra_sources=plant_sources)
        sources = [ENGINE_DIR / main, lib]
        extra = [*extra, f"-Wl,-rpath,{lib.parent}"]
    else:
        loop_flags = [*extra, "-DGPCGEN_SINGLE"] if precision == "single" else list(extra)
        sources = [*compile_loop_objects(opt, loop_flags, object_dir), ENGINE_DIR / main,
                   *compile_model_objects(generated, object_dir)]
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
    if precision == "single":
        defines.append("GPCGEN_SINGLE")
    exe = out_dir / f"{Path(main).stem}-{digest(sources, (opt, *extra, *defines))}"
    if not exe.is_file():
        compile_executable(sources, exe, opt=opt, extra=extra, defines=defines)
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

    Raises
    ------
    LoopError
        Settings whose first Kalman iteration has no steady state (:func:`controllers.loop.reference.check_estimable`),
        refused here as the numpy twin refuses them, before the harness runs.
    """
    from controllers.loop.reference import check_estimable

    check_estimable(model, settings)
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
    if s.S0 is not None:  # the initial covariance factor (gpcgen_settings.S0)
        out["S0"] = s.S0
    bounds = {k: getattr(s, k) for k in ("u_min", "u_max", "du_min", "du_max", "u_out_min", "u_out_max")
              if getattr(s, k, None) is not None}
    for k, v in bounds.items():  # hard bounds (+-inf: none), written as %.17g reads back
        out[k] = np.array(v, dtype=float).reshape(-1, 1)
    if bounds or s.soft:
        out["qp_max_iter"] = np.array([[float(s.qp_max_iter)]])
    if s.qp_cap:  # gpcgen_dims.qp_cap (0, the default: the unknowns)
        out["qp_cap"] = np.array([[float(s.qp_cap)]])
    if s.solver != "condensed":  # gpcgen_dims.solver, in the order of gpcgen_solver
        out["solver"] = np.array([[float(LOOP_SOLVERS.index(s.solver))]])
    if s.soft:  # soft output bounds: z = Cz X (Cz absent: C)
        nz = ny if s.Cz is None else np.atleast_2d(s.Cz).shape[0]
        for k in ("z_min", "z_max", "soft_weight"):
            if getattr(s, k) is not None:
                out[k] = np.broadcast_to(np.asarray(getattr(s, k), dtype=float), (nz,)).reshape(-1, 1)
        for k in ("Cz", "Dz"):
            if getattr(s, k) is not None:
                out[k] = np.array(getattr(s, k), dtype=float)
        if s.z_applied:  # gpcgen_settings.z_applied
            out["z_applied"] = np.array([[1.0]])
        if s.z_output_offset:  # gpcgen_settings.z_output_offset
            out["z_output_offset"] = np.array([[1.0]])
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
    return write_text(path, "\n".join(lines) + "\n")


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


def log_from_result(result: HarnessResult, x=None) -> SimulationLog:
    """The harness's CSV as the engine's :class:`~controllers.engine.log.SimulationLog`.

    ``cost`` is not logged by the harness (NaN); ``x`` is the plant's true state when the caller
    has it (the harness logs the measurement, not the state), and the step times come along when
    the harness timed the run.
    """
    t = result.table[:, 0]
    step_time = None if result.times is None else np.array(result.times[:, -1], dtype=float)
    return SimulationLog(t=t, w=result.column_block("w"), y=result.column_block("y"), u=result.column_block("u"),
                         du=result.column_block("du"), xhat=result.column_block("xhat"), cost=np.full(t.shape, np.nan),
                         x=x, step_time=step_time)
