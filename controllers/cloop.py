"""The compiled C99 GPC + square-root Kalman loop (``controllers/c``), built and driven from Python.

The loop itself is hand-written C (``gpcgen.h``); what it controls is a *model*: a handful of
CasADi-generated C functions reached through function pointers (DESIGN.md section 6), so one
compiled loop serves every robot and every LTI plant. This module

* describes such a model (:class:`ModelSpec`): for a robot the generated functions of
  :mod:`modelgen.model` (mechanical model: ``exact_linearization`` with ``input_map`` and
  ``gravity_force``; global model: ``global_linearization`` with ``back_emf``), for an LTI plant
  a CasADi Function with constant outputs generated here;
* builds the library and the generated model code into one shared library with the system C
  compiler and the project's strict flags (:func:`build_library`), and
* drives it through :mod:`ctypes` (:class:`CLoop`), one :meth:`CLoop.step` per sample.

The numpy twin of one sample is :class:`controllers.loop.ReferenceLoop`; the C test harness (a
C ``main`` running a closed loop against the generated nonlinear plant) is
:mod:`controllers.charness`.

Conventions shared with the C code: matrices are passed column-major (Fortran order); the
reference over the horizon is an ``(N, ny)`` array, row ``i`` for step ``k+1+i``.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shlex
import subprocess
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

__all__ = [
    "LoopError",
    "CompileError",
    "C_DIR",
    "LIBRARY_SOURCES",
    "ModelSpec",
    "LoopSettings",
    "CLibrary",
    "CLoop",
    "STATUS_NAMES",
    "lti_model",
    "robot_model",
    "build_library",
    "compile_model_objects",
    "compile_executable",
    "library_sources",
    "default_build_dir",
]

#: The hand-written C of the loop.
C_DIR = Path(__file__).resolve().parent / "c"
#: Library sources, in link order (the harness and benchmark mains are separate).
LIBRARY_SOURCES = ("linalg.c", "zoh.c", "kalman.c", "gpc.c", "qp.c", "loop.c")
#: Status codes of ``gpcgen.h`` in enum order.
STATUS_NAMES = (
    "GPCGEN_OK",
    "GPCGEN_ERR_NULL_ARGUMENT",
    "GPCGEN_ERR_DIMENSIONS",
    "GPCGEN_ERR_SETTINGS",
    "GPCGEN_ERR_NONFINITE_INPUT",
    "GPCGEN_ERR_MODEL_FAILED",
    "GPCGEN_ERR_MODEL_NONFINITE",
    "GPCGEN_ERR_SINGULAR",
    "GPCGEN_ERR_KALMAN_NOT_CONVERGED",
    "GPCGEN_ERR_NONFINITE_RESULT",
    "GPCGEN_ERR_BOUNDS",
    "GPCGEN_ERR_INFEASIBLE_INPUT",
    "GPCGEN_WARN_QP_NOT_SOLVED",
)
OBSERVERS = ("predictor", "corrector-predictor")


class LoopError(ValueError):
    """A loop argument that cannot be used, or a C status other than ``GPCGEN_OK`` at create.

    The message names the argument (or the status), the expected and the actual.
    """


try:  # the project's compile errors, when modelgen is importable
    from modelgen.cbuild import CompileError
except ImportError:  # pragma: no cover
    class CompileError(RuntimeError):
        """The C compiler failed; the message carries its command line and output."""


def library_sources() -> list[Path]:
    """Paths of the library's C sources."""
    return [C_DIR / name for name in LIBRARY_SOURCES]


def default_build_dir() -> Path:
    """``build/cloop`` at the project's top (ignored by git)."""
    return Path(__file__).resolve().parent.parent / "build" / "cloop"


# ---------------------------------------------------------------------------------------------
# argument checks
# ---------------------------------------------------------------------------------------------


def _finite(name: str, value, shape: tuple[int, ...] | None = None) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise LoopError(f"{name}: expected an array of real numbers, got {value!r} ({exc})") from None
    if shape is not None and arr.shape != shape:
        raise LoopError(f"{name}: expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise LoopError(f"{name}: expected finite numbers, got {np.count_nonzero(~np.isfinite(arr))} non-finite")
    return arr


def _square_weight(name: str, value, n: int) -> np.ndarray:
    """A per-step square-root weight as an ``(n, n)`` matrix: scalar (``q I``), vector (diag) or matrix."""
    arr = _finite(name, value)
    if arr.ndim == 0 or arr.ndim == 1:
        if arr.ndim == 1 and arr.shape != (n,):
            raise LoopError(f"{name}: expected a scalar, a vector of shape ({n},) or a matrix ({n}, {n}), got {arr.shape}")
        if np.any(arr < 0):
            raise LoopError(f"{name}: expected non-negative weights, got {arr.tolist()}")
        return np.diag(np.broadcast_to(arr, (n,))).astype(float)
    if arr.shape != (n, n):
        raise LoopError(f"{name}: expected a scalar, a vector of shape ({n},) or a matrix ({n}, {n}), got {arr.shape}")
    return arr


def _integer(name: str, value, minimum: int) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise LoopError(f"{name}: expected an integer >= {minimum}, got {value!r}")
    if value < minimum:
        raise LoopError(f"{name}: expected an integer >= {minimum}, got {value}")
    return int(value)


# ---------------------------------------------------------------------------------------------
# models
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ModelSpec:
    """A model of the compiled loop (``gpcgen_model``) and the CasADi Functions behind it.

    Attributes
    ----------
    name : str
        A label (the robot and model kind, or the LTI plant's name).
    time : {"continuous", "discrete"}
        ``linearization`` gives ``Ac, Bc [, c]`` (the loop discretises with a zero-order hold) or
        the sampled ``A, B [, e]``.
    nx, nu, ny : int
        State, input and output sizes of the model.
    nf : int
        Columns of ``Bc``: ``nu``, or the generalised forces when an input map is given.
    np : int
        Leading state entries the input map and the force offset take (the pose; 0 if unused).
    affine : bool
        Whether ``linearization`` has the third output ``c`` (nx).
    C : ndarray, shape (ny, nx)
        Output matrix, ``y = C X``.
    linearization : casadi.Function
        ``X (nx) -> Ac (nx, nx), Bc (nx, nf) [, c (nx)]``.
    input_map : casadi.Function or None
        ``x (np) -> T (nf, nu)``: the input matrix is ``Bc T`` (robot: ``R^T T`` maps the joint
        torques to the generalised forces, paper 001 eq 10).
    force_offset : casadi.Function or None
        ``x (np) -> F0 (nf)``: ``Bc F0`` is added to the affine term (robot: gravity).
    output_offset : casadi.Function or None
        ``X (nx) -> v0 (nu)``: added to the applied input (global model: the back-EMF voltage
        ``u_e``, paper 001 eq 25, so that the plant gets ``v = u_r + u_e``).
    sources : tuple of Path
        Generated C files that define the Functions' symbols.
    """

    name: str
    time: str
    nx: int
    nu: int
    ny: int
    nf: int
    np: int
    affine: bool
    C: np.ndarray
    linearization: object
    input_map: object = None
    force_offset: object = None
    output_offset: object = None
    sources: tuple = field(default=())

    def functions(self) -> dict:
        """The given Functions by role (``linearization``, ``input_map``, ...)."""
        roles = ("linearization", "input_map", "force_offset", "output_offset")
        return {r: getattr(self, r) for r in roles if getattr(self, r) is not None}


def _codegen(functions: Sequence, prefix: str, out_dir: Path) -> Path:
    """Generate C for CasADi Functions into ``out_dir/<prefix>.c`` (no timestamps, strict-clean)."""
    import casadi as ca

    from modelgen.codegen import silence_unused_parameters

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    gen = ca.CodeGenerator(f"{prefix}.c", {"with_header": True, "verbose": False})
    for f in functions:
        gen.add(f)
    gen.generate(str(out_dir) + "/")
    src = out_dir / f"{prefix}.c"
    src.write_text(silence_unused_parameters(src.read_text()))
    return src


def lti_model(name: str, A, B, C, form: str, out_dir: Path) -> ModelSpec:
    """An LTI plant as a model of the compiled loop.

    ``X' = A X + B u`` (``form="continuous"``; the loop discretises with a zero-order hold over its
    ``Ts``) or ``X(k+1) = A X(k) + B u(k)`` (``form="discrete"``), ``y = C X``. The model function
    ``<name>_linearization`` returns the constant ``(A, B)`` and is generated as C into
    ``out_dir``.

    Parameters
    ----------
    name : str
        C identifier prefix of the generated function (letters, digits, underscores).
    A, B, C : array_like, shapes (nx, nx), (nx, nu), (ny, nx)
    form : {"continuous", "discrete"}
    out_dir : Path
        Where ``<name>.c`` and ``<name>.h`` are written.
    """
    import casadi as ca

    if not name.isidentifier():
        raise LoopError(f"name: expected a C identifier, got {name!r}")
    if form not in ("continuous", "discrete"):
        raise LoopError(f"form: expected 'continuous' or 'discrete', got {form!r}")
    A = _finite("A", A)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise LoopError(f"A: expected a square matrix, got shape {A.shape}")
    nx = A.shape[0]
    B = _finite("B", B)
    if B.ndim != 2 or B.shape[0] != nx:
        raise LoopError(f"B: expected shape ({nx}, nu), got {B.shape}")
    C = _finite("C", C)
    if C.ndim != 2 or C.shape[1] != nx:
        raise LoopError(f"C: expected shape (ny, {nx}), got {C.shape}")
    X = ca.SX.sym("X", nx)
    names = ["Ac", "Bc"] if form == "continuous" else ["A", "B"]
    lin = ca.Function(f"{name}_linearization", [X], [ca.densify(ca.SX(ca.DM(A))), ca.densify(ca.SX(ca.DM(B)))],
                      ["X"], names)
    src = _codegen([lin], name, out_dir)
    return ModelSpec(name=name, time=form, nx=nx, nu=B.shape[1], ny=C.shape[0], nf=B.shape[1], np=0,
                     affine=False, C=C, linearization=lin, sources=(src,))


MODEL_KINDS = ("mechanical", "global")


def robot_model(robot, kind: str, source: Path | None = None, out_dir: Path | None = None) -> ModelSpec:
    """A robot's model of the compiled loop; the output is the platform pose, ``y = x``.

    Parameters
    ----------
    robot : modelgen.model.RobotModel
    kind : {"mechanical", "global"}
        ``"mechanical"``: state ``X = [x; x']``, input the joint torques; the model functions are
        ``exact_linearization`` (``Ac, Bc``, eqs 13-20 of paper 001), ``input_map`` (``R^T T``)
        and ``gravity_force``. ``"global"``: state ``Xg = [x; x'; M_k]``, input the compensated
        drive voltages ``u_r``; ``global_linearization`` (``Ac, Bc, c``, eqs 22-27) and
        ``back_emf`` (``u_e``, added to the output so that the plant gets ``v = u_r + u_e``).
    source : Path, optional
        The generated ``<prefix>.c`` of the robot (``generated/<robot>/``). Default: generate it
        afresh into ``out_dir``.
    out_dir : Path, optional
        Where to generate when ``source`` is not given (default: the build directory).
    """
    if kind not in MODEL_KINDS:
        raise LoopError(f"kind: expected one of {MODEL_KINDS}, got {kind!r}")
    fn = robot.functions
    if source is None:
        from modelgen.codegen import write

        target = write(robot, Path(out_dir) if out_dir is not None else default_build_dir() / "generated")
        source = target / f"{robot.prefix}.c"
    source = Path(source)
    if not source.is_file():
        raise LoopError(f"source: expected the generated C file of {robot.name}, got a missing path {source}")
    i, m = robot.dof, robot.n_drives
    if kind == "mechanical":
        nx = 2 * i
        C = np.hstack([np.eye(i), np.zeros((i, i))])
        return ModelSpec(name=f"{robot.name}-mechanical", time="continuous", nx=nx, nu=m, ny=i, nf=i, np=i,
                         affine=False, C=C, linearization=fn["exact_linearization"], input_map=fn["input_map"],
                         force_offset=fn["gravity_force"], sources=(source,))
    nx = 2 * i + m
    C = np.hstack([np.eye(i), np.zeros((i, i + m))])
    return ModelSpec(name=f"{robot.name}-global", time="continuous", nx=nx, nu=m, ny=i, nf=m, np=i, affine=True,
                     C=C, linearization=fn["global_linearization"], output_offset=fn["back_emf"],
                     sources=(source,))


# ---------------------------------------------------------------------------------------------
# settings
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LoopSettings:
    """Horizons, weights, noise model and Kalman budget of the loop (``gpcgen_dims`` + ``gpcgen_settings``).

    Build with :meth:`make`, which checks and normalises every argument against the model.

    Attributes
    ----------
    N, Nu, N0 : int
        Prediction and control horizons, initial insensitivity (``1 <= Nu <= N``, ``0 <= N0 < N``).
    incremental : bool
        Incremental algorithm (paper 000, eqs 4-6, 16): the estimated state is ``X_g = [X; u(k-1)]``.
    Ts : float
        Sampling period (s).
    observer : {"predictor", "corrector-predictor"}
        Eq 28 (control uses ``X(k|k-1)``) or eqs 29-30 (``X(k|k)``).
    Qy : ndarray (ny, ny), Qu : ndarray (nu, nu)
        Per-step square-root weights (``Qu = lambda`` penalises ``lambda^2``).
    G : ndarray (nxp, nw) or None
        Process-noise input (None: identity).
    Sq : ndarray (nw, nq), Sr : ndarray (ny, nr)
        Square roots of the process and measurement noise covariances (any factor).
    x0 : ndarray (nxp,), u0 : ndarray (nu,)
        Initial estimate ``X(0|-1)`` and the model input before ``k = 0``.
    kalman_sweeps : int
        Combined updates per sample after the first (0: keep the first sample's gain).
    kalman_max_iter : int
        Budget of the first sample's iteration from ``S = 0``.
    kalman_tol : float
        Relative stopping tolerance ``||S_next - S||_F <= tol ||S_next||_F``.
    rank_rtol : float
        Pivot threshold of the GPC stack (``controllers.linalg.RANK_RTOL``).
    u_min, u_max, du_min, du_max : ndarray (nu,) or None
        Hard bounds on the inputs and increments over the control horizon (``+-inf`` entries: no
        bound; None: none), as :class:`controllers.gpc.GPC` takes them; any of them makes the
        controller constrained (``gpcgen_dims.constrained``).
    qp_max_iter : int
        Cap on the constrained solver's active-set changes per sample.
    Cz : ndarray (nz, nx) or None; z_min, z_max, soft_weight : ndarray (nz,) or None
        Soft bounds on ``z = Cz X`` (``Cz`` None: ``C``) as :class:`controllers.gpc.GPC` takes
        them (``soft_weight`` None: 1e6).
    """

    N: int
    Nu: int
    N0: int
    incremental: bool
    Ts: float
    observer: str
    Qy: np.ndarray
    Qu: np.ndarray
    G: np.ndarray | None
    Sq: np.ndarray
    Sr: np.ndarray
    x0: np.ndarray
    u0: np.ndarray
    kalman_sweeps: int
    kalman_max_iter: int
    kalman_tol: float
    rank_rtol: float
    u_min: np.ndarray | None = None
    u_max: np.ndarray | None = None
    du_min: np.ndarray | None = None
    du_max: np.ndarray | None = None
    qp_max_iter: int = 1000
    Cz: np.ndarray | None = None
    z_min: np.ndarray | None = None
    z_max: np.ndarray | None = None
    soft_weight: np.ndarray | None = None

    @property
    def soft(self) -> bool:
        """Whether soft output bounds are given."""
        return self.z_min is not None or self.z_max is not None

    @property
    def constrained(self) -> bool:
        """Whether any bound is given."""
        return self.soft or any(b is not None for b in (self.u_min, self.u_max, self.du_min, self.du_max))

    @classmethod
    def make(cls, model: ModelSpec, *, N, Nu, N0=0, incremental=False, Ts, observer="predictor", Qy=1.0,
             Qu=0.0, G=None, Sq, Sr, x0=None, u0=None, kalman_sweeps=1, kalman_max_iter=10_000,
             kalman_tol=1e-12, rank_rtol=1e-10, u_min=None, u_max=None, du_min=None, du_max=None,
             qp_max_iter=1000) -> "LoopSettings":
        """Checked settings for ``model``; arguments as the attributes (weights also as scalars or vectors).

        Raises
        ------
        LoopError
            A value of the wrong shape, range or type (the message names it).
        """
        N = _integer("N", N, 1)
        Nu = _integer("Nu", Nu, 1)
        N0 = _integer("N0", N0, 0)
        if Nu > N:
            raise LoopError(f"Nu: expected a control horizon 1 <= Nu <= N = {N}, got {Nu}")
        if N0 >= N:
            raise LoopError(f"N0: expected 0 <= N0 < N = {N}, got {N0}")
        if not isinstance(incremental, (bool, np.bool_)):
            raise LoopError(f"incremental: expected True or False, got {incremental!r}")
        if observer not in OBSERVERS:
            raise LoopError(f"observer: expected one of {OBSERVERS}, got {observer!r}")
        Ts = float(_finite("Ts", Ts, ()))
        if model.time == "continuous" and not Ts > 0:
            raise LoopError(f"Ts: expected a positive sampling period, got {Ts}")
        nxp = model.nx + (model.nu if incremental else 0)
        Qy = _square_weight("Qy", Qy, model.ny)
        Qu = _square_weight("Qu", Qu, model.nu)
        if G is not None:
            G = _finite("G", G)
            if G.ndim != 2 or G.shape[0] != nxp:
                raise LoopError(f"G: expected shape ({nxp}, nw) (nxp = {nxp} rows), got {G.shape}")
        nw = nxp if G is None else G.shape[1]
        Sq = _finite("Sq", Sq)
        if Sq.ndim != 2 or Sq.shape[0] != nw:
            raise LoopError(f"Sq: expected shape ({nw}, q) (one row per column of G), got {Sq.shape}")
        Sr = _finite("Sr", Sr)
        if Sr.ndim != 2 or Sr.shape[0] != model.ny:
            raise LoopError(f"Sr: expected shape ({model.ny}, r) (one row per output), got {Sr.shape}")
        x0 = np.zeros(nxp) if x0 is None else _finite("x0", x0, (nxp,))
        u0 = np.zeros(model.nu) if u0 is None else _finite("u0", u0, (model.nu,))
        kalman_sweeps = _integer("kalman_sweeps", kalman_sweeps, 0)
        kalman_max_iter = _integer("kalman_max_iter", kalman_max_iter, 1)
        kalman_tol = float(_finite("kalman_tol", kalman_tol, ()))
        if not kalman_tol > 0:
            raise LoopError(f"kalman_tol: expected a positive tolerance, got {kalman_tol}")
        rank_rtol = float(_finite("rank_rtol", rank_rtol, ()))
        if rank_rtol < 0:
            raise LoopError(f"rank_rtol: expected a non-negative threshold, got {rank_rtol}")
        bounds = {}
        for name, value, wrong in (("u_min", u_min, np.inf), ("u_max", u_max, -np.inf), ("du_min", du_min, np.inf),
                                   ("du_max", du_max, -np.inf)):
            if value is None:
                bounds[name] = None
                continue
            arr = np.array(np.broadcast_to(np.asarray(value, dtype=float), (model.nu,)))
            if np.any(np.isnan(arr)) or np.any(arr == wrong):
                raise LoopError(f"{name}: expected numbers or {-wrong:+} (no bound), got {arr.tolist()}")
            bounds[name] = arr
        for lo, hi in (("u_min", "u_max"), ("du_min", "du_max")):
            if bounds[lo] is not None and bounds[hi] is not None and np.any(bounds[lo] > bounds[hi]):
                raise LoopError(f"{lo}, {hi}: expected {lo} <= {hi}, got {bounds[lo].tolist()} > {bounds[hi].tolist()}")
        if (bounds["du_min"] is not None and np.any(bounds["du_min"] > 0)) or \
                (bounds["du_max"] is not None and np.any(bounds["du_max"] < 0)):
            raise LoopError("du_min, du_max: expected du_min <= 0 <= du_max (a zero increment must be allowed)")
        qp_max_iter = _integer("qp_max_iter", qp_max_iter, 1)
        return cls(N=N, Nu=Nu, N0=N0, incremental=bool(incremental), Ts=Ts, observer=observer, Qy=Qy, Qu=Qu, G=G,
                   Sq=Sq, Sr=Sr, x0=x0, u0=u0, kalman_sweeps=kalman_sweeps, kalman_max_iter=kalman_max_iter,
                   kalman_tol=kalman_tol, rank_rtol=rank_rtol, qp_max_iter=qp_max_iter, **bounds)


# ---------------------------------------------------------------------------------------------
# building
# ---------------------------------------------------------------------------------------------


def _strict_flags() -> tuple[str, ...]:
    try:
        from modelgen.cbuild import STRICT_FLAGS
    except ImportError:  # pragma: no cover
        STRICT_FLAGS = ("-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror")
    return tuple(STRICT_FLAGS)


def _compiler() -> list[str]:
    try:
        from modelgen.cbuild import compiler
    except ImportError:  # pragma: no cover
        return shlex.split(os.environ.get("CC", "cc"))
    return compiler()


def _digest(paths, flags) -> str:
    h = hashlib.sha256()
    for p in sorted(str(p) for p in paths):
        h.update(p.encode())
        h.update(Path(p).read_bytes())
    for path in sorted(C_DIR.glob("*.h")):
        h.update(path.read_bytes())
    h.update(repr(tuple(flags)).encode())
    h.update(repr(_compiler()).encode())
    return h.hexdigest()[:16]


def object_cache_dir() -> Path:
    """Where compiled model objects are kept between runs (``build/cloop/obj``, content-addressed)."""
    return default_build_dir() / "obj"


def compile_model_objects(sources: Sequence[Path], cache_dir: Path | None = None, opt: str = "-O2") -> list[Path]:
    """Compile generated model sources to position-independent objects, once per content.

    Generated robot code is large (a second to tens of seconds per file); its objects are named by
    the sha256 of the source, the flags and the compiler, so every build variant of the loop (the
    ctypes library, the harness, the sanitizer builds) links the same object, and a rebuild happens
    only when the generated code changes.
    """
    cache = Path(cache_dir) if cache_dir is not None else object_cache_dir()
    cache.mkdir(parents=True, exist_ok=True)
    flags = (*_strict_flags(), opt, "-fPIC")
    objs = []
    for src in sources:
        src = Path(src)
        h = hashlib.sha256(src.read_bytes())
        h.update(repr((flags, _compiler())).encode())
        obj = cache / f"{src.stem}-{h.hexdigest()[:16]}.o"
        if not obj.is_file():
            tmp = obj.with_name(obj.name + f".{os.getpid()}.tmp")
            cmd = [*_compiler(), *flags, "-c", str(src), "-o", str(tmp)]
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode != 0:
                raise CompileError(f"{' '.join(cmd)}\n{proc.stdout}{proc.stderr}")
            os.replace(tmp, obj)
        objs.append(obj)
    return objs


def model_sources(models: Sequence[ModelSpec]) -> list[Path]:
    """The generated sources of the models, each once, in order."""
    out: list[Path] = []
    for m in models:
        for src in m.sources:
            if Path(src) not in out:
                out.append(Path(src))
    return out


def build_library(models: Sequence[ModelSpec] = (), out_dir: Path | None = None, opt: str = "-O2",
                  extra: Sequence[str] = (), object_dir: Path | None = None,
                  extra_sources: Sequence[Path] = ()) -> Path:
    """Compile the loop and link it with the models' generated code into one shared library.

    Parameters
    ----------
    models : sequence of ModelSpec
        Their ``sources`` are compiled (once per content, :func:`compile_model_objects`) and linked in.
    out_dir : Path, optional
        Default :func:`default_build_dir`.
    opt, extra :
        Optimisation flag and extra compiler arguments of the loop's sources, after the strict flags
        of :mod:`modelgen.cbuild`.
    object_dir : Path, optional
        Cache of the model objects (default :func:`object_cache_dir`).
    extra_sources : sequence of Path
        More generated sources to link in (a plant's step function, for a harness linked with the
        shared library).

    Returns
    -------
    Path
        ``out_dir/libgpcgen-<hash>.so``; rebuilt only when a source, a header or a flag changed.
    """
    from modelgen.cbuild import compile_shared

    generated = model_sources(models)
    for src in extra_sources:
        if Path(src) not in generated:
            generated.append(Path(src))
    objs = compile_model_objects(generated, object_dir)
    sources = library_sources()
    out_dir = Path(out_dir) if out_dir is not None else default_build_dir()
    out = out_dir / f"libgpcgen-{_digest([*sources, *objs], (opt, *extra))}.so"
    if not out.is_file():
        tmp = out.with_name(out.name + f".{os.getpid()}.tmp")
        compile_shared([*sources, *objs], tmp, opt=opt, extra=[f"-I{C_DIR}", *extra])
        os.replace(tmp, out)
    return out


def compile_executable(sources: Sequence[Path], output: Path, opt: str = "-O2", extra: Sequence[str] = (),
                       defines: Sequence[str] = ()) -> Path:
    """Compile and link a C program with the strict flags (``-std=c99 -pedantic -Wall -Wextra -Werror``).

    Raises
    ------
    CompileError
        With the compiler's command line and output.
    """
    output = Path(output)
    output.parent.mkdir(parents=True, exist_ok=True)
    cmd = [*_compiler(), *_strict_flags(), opt, f"-I{C_DIR}", *[f"-D{d}" for d in defines], *map(str, sources),
           "-o", str(output), *extra, "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise CompileError(f"{' '.join(cmd)}\n{proc.stdout}{proc.stderr}")
    return output


# ---------------------------------------------------------------------------------------------
# ctypes mirror of gpcgen.h
# ---------------------------------------------------------------------------------------------

_c_double_p = ctypes.POINTER(ctypes.c_double)

#: ``GPCGEN_WARN_QP_NOT_SOLVED``: the step is made, the constrained solver stopped early.
WARN_QP_NOT_SOLVED = 12  # STATUS_NAMES.index("GPCGEN_WARN_QP_NOT_SOLVED"), checked by the tests


class _Function(ctypes.Structure):
    _fields_ = [("eval", ctypes.c_void_p), ("work", ctypes.c_void_p), ("sparsity_in", ctypes.c_void_p),
                ("sparsity_out", ctypes.c_void_p)]


class _Model(ctypes.Structure):
    _fields_ = [("time", ctypes.c_int), ("nx", ctypes.c_int), ("nu", ctypes.c_int), ("ny", ctypes.c_int),
                ("nf", ctypes.c_int), ("np", ctypes.c_int), ("affine", ctypes.c_int),
                ("linearization", _Function), ("input_map", _Function), ("force_offset", _Function),
                ("output_offset", _Function), ("C", _c_double_p)]


class _Dims(ctypes.Structure):
    _fields_ = [(n, ctypes.c_int) for n in ("nx", "nu", "ny", "nf", "np", "N", "Nu", "N0", "incremental",
                                             "nw", "nq", "nr", "constrained", "nz")] + \
               [(n, ctypes.c_long) for n in ("sz_arg", "sz_res", "sz_iw", "sz_w")]


#: The bound settings of ``gpcgen_settings``, in order.
BOUNDS = ("u_min", "u_max", "du_min", "du_max")
#: The soft output bound settings, in order.
SOFT = ("Cz", "z_min", "z_max", "soft_weight")


class _Settings(ctypes.Structure):
    _fields_ = [("Ts", ctypes.c_double), ("observer", ctypes.c_int)] + \
               [(n, _c_double_p) for n in ("Qy", "Qu", "G", "Sq", "Sr", "x0", "u0")] + \
               [("kalman_sweeps", ctypes.c_int), ("kalman_max_iter", ctypes.c_int),
                ("kalman_tol", ctypes.c_double), ("rank_rtol", ctypes.c_double),
                ("clock", ctypes.c_void_p), ("clock_data", ctypes.c_void_p)] + \
               [(n, _c_double_p) for n in BOUNDS] + [("qp_max_iter", ctypes.c_int)] + \
               [(n, _c_double_p) for n in SOFT]


class _Stats(ctypes.Structure):
    _fields_ = [("steps", ctypes.c_long), ("nxp", ctypes.c_int), ("kalman_iterations", ctypes.c_int),
                ("kalman_converged", ctypes.c_int)] + \
               [(n, ctypes.c_double) for n in ("kalman_change", "cost")] + \
               [(n, ctypes.c_int) for n in ("qp_iterations", "qp_active", "qp_status")] + \
               [(n, ctypes.c_double) for n in ("time_model", "time_discretize",
                                                "time_kalman", "time_gpc", "time_feedback", "time_total")]


class CLibrary:
    """A compiled loop library (:func:`build_library`) loaded with :mod:`ctypes`."""

    def __init__(self, path: Path):
        self.path = Path(path)
        lib = ctypes.CDLL(str(self.path))
        lib.gpcgen_status_name.restype = ctypes.c_char_p
        lib.gpcgen_status_name.argtypes = [ctypes.c_int]
        lib.gpcgen_status_message.restype = ctypes.c_char_p
        lib.gpcgen_status_message.argtypes = [ctypes.c_int]
        lib.gpcgen_memsize.restype = ctypes.c_size_t
        lib.gpcgen_memsize.argtypes = [ctypes.POINTER(_Dims)]
        lib.gpcgen_dims_from_model.restype = ctypes.c_int
        lib.gpcgen_dims_from_model.argtypes = [ctypes.POINTER(_Model), ctypes.POINTER(_Dims)]
        lib.gpcgen_create.restype = ctypes.c_int
        lib.gpcgen_create.argtypes = [ctypes.POINTER(_Dims), ctypes.POINTER(_Model), ctypes.POINTER(_Settings),
                                      ctypes.c_void_p, ctypes.POINTER(ctypes.c_void_p)]
        lib.gpcgen_step.restype = ctypes.c_int
        lib.gpcgen_step.argtypes = [ctypes.c_void_p, _c_double_p, _c_double_p, _c_double_p]
        lib.gpcgen_reset.restype = ctypes.c_int
        lib.gpcgen_reset.argtypes = [ctypes.c_void_p, _c_double_p, _c_double_p]
        lib.gpcgen_get_stats.restype = None
        lib.gpcgen_get_stats.argtypes = [ctypes.c_void_p, ctypes.POINTER(_Stats)]
        for name in ("gpcgen_estimate", "gpcgen_prior", "gpcgen_move", "gpcgen_input", "gpcgen_filter_gain",
                     "gpcgen_covariance_factor"):
            f = getattr(lib, name)
            f.restype = _c_double_p
            f.argtypes = [ctypes.c_void_p]
        lib.gpcgen_model_matrices.restype = _c_double_p
        lib.gpcgen_model_matrices.argtypes = [ctypes.c_void_p, ctypes.POINTER(_c_double_p),
                                              ctypes.POINTER(_c_double_p)]
        lib.gpcgen_zoh_worksize.restype = ctypes.c_size_t
        lib.gpcgen_zoh_worksize.argtypes = [ctypes.c_int, ctypes.c_int]
        lib.gpcgen_zoh.restype = ctypes.c_int
        lib.gpcgen_zoh.argtypes = [ctypes.c_int, ctypes.c_int, _c_double_p, _c_double_p, ctypes.c_double,
                                   _c_double_p, _c_double_p, ctypes.c_void_p]
        self.lib = lib

    def status_name(self, code: int) -> str:
        return self.lib.gpcgen_status_name(code).decode()

    def status_message(self, code: int) -> str:
        return self.lib.gpcgen_status_message(code).decode()

    def address(self, symbol: str) -> int:
        """Address of an exported function (a generated model function)."""
        try:
            return ctypes.cast(getattr(self.lib, symbol), ctypes.c_void_p).value
        except AttributeError:
            raise LoopError(f"symbol: expected a function exported by {self.path.name}, got {symbol!r}") from None

    def function(self, f) -> _Function:
        """The ``gpcgen_function`` of a generated CasADi Function (``None``: not given)."""
        if f is None:
            return _Function(None, None, None, None)
        name = f.name() if hasattr(f, "name") else str(f)
        return _Function(self.address(name), self.address(f"{name}_work"), self.address(f"{name}_sparsity_in"),
                         self.address(f"{name}_sparsity_out"))

    def zoh(self, Ac, Bc, Ts: float) -> tuple[int, np.ndarray, np.ndarray]:
        """``gpcgen_zoh``: status, ``A = expm(Ac Ts)`` and ``Bd``."""
        Ac = np.asfortranarray(Ac, dtype=float)
        Bc = np.asfortranarray(Bc, dtype=float)
        nx, nb = Ac.shape[0], Bc.shape[1]
        A = np.zeros((nx, nx), order="F")
        Bd = np.zeros((nx, nb), order="F")
        work = ctypes.create_string_buffer(self.lib.gpcgen_zoh_worksize(nx, nb) + 64)
        addr = ctypes.addressof(work)
        addr += (-addr) % 16
        st = self.lib.gpcgen_zoh(nx, nb, _ptr(Ac), _ptr(Bc), float(Ts), _ptr(A), _ptr(Bd), ctypes.c_void_p(addr))
        return st, A, Bd


def _ptr(arr: np.ndarray | None):
    if arr is None:
        return None
    return arr.ctypes.data_as(_c_double_p)


class CLoop:
    """One compiled controller (``gpcgen_create``) in memory owned by this object.

    Parameters
    ----------
    lib : CLibrary
        A library that contains the model's generated functions.
    model : ModelSpec
    settings : LoopSettings
    dims_override, settings_override : dict, optional
        Raw values put into ``gpcgen_dims`` / ``gpcgen_settings`` after they are filled from
        ``settings`` (for tests of ``gpcgen_create``'s checks: any value, checked by C only); a
        matrix setting is given as an array or ``None`` (a NULL pointer).

    Raises
    ------
    LoopError
        ``gpcgen_create`` refused (the message gives the status and its explanation).
    """

    def __init__(self, lib: CLibrary, model: ModelSpec, settings: LoopSettings, dims_override: dict | None = None,
                 settings_override: dict | None = None):
        self.lib = lib
        self.model = model
        self.settings = settings
        s = settings
        self.nx, self.nu, self.ny = model.nx, model.nu, model.ny
        self.nxp = model.nx + (model.nu if s.incremental else 0)
        self.N = s.N
        self._C = np.asfortranarray(model.C, dtype=float)
        cm = _Model(time=0 if model.time == "continuous" else 1, nx=model.nx, nu=model.nu, ny=model.ny, nf=model.nf,
                    np=model.np, affine=int(model.affine), linearization=lib.function(model.linearization),
                    input_map=lib.function(model.input_map), force_offset=lib.function(model.force_offset),
                    output_offset=lib.function(model.output_offset), C=_ptr(self._C))
        dims = _Dims()
        lib.lib.gpcgen_dims_from_model(ctypes.byref(cm), ctypes.byref(dims))
        dims.N, dims.Nu, dims.N0, dims.incremental = s.N, s.Nu, s.N0, int(s.incremental)
        dims.nw = self.nxp if s.G is None else s.G.shape[1]
        dims.nq, dims.nr = s.Sq.shape[1], s.Sr.shape[1]
        dims.constrained = int(s.constrained)
        if s.soft:
            dims.nz = model.ny if s.Cz is None else np.atleast_2d(s.Cz).shape[0]
        for key, value in (dims_override or {}).items():
            setattr(dims, key, value)
        self._keep = {name: (None if getattr(s, name) is None else np.asfortranarray(getattr(s, name), dtype=float))
                      for name in ("Qy", "Qu", "G", "Sq", "Sr", "x0", "u0", *BOUNDS, *SOFT)}
        cs = _Settings(Ts=s.Ts, observer=OBSERVERS.index(s.observer), kalman_sweeps=s.kalman_sweeps,
                       kalman_max_iter=s.kalman_max_iter, kalman_tol=s.kalman_tol, rank_rtol=s.rank_rtol,
                       clock=None, clock_data=None, qp_max_iter=s.qp_max_iter,
                       **{k: _ptr(v) for k, v in self._keep.items()})
        for key, value in (settings_override or {}).items():
            if key in self._keep:
                self._keep[key] = None if value is None else np.asfortranarray(value, dtype=float)
                setattr(cs, key, _ptr(self._keep[key]))
            elif key in ("Ts", "observer", "kalman_sweeps", "kalman_max_iter", "kalman_tol", "rank_rtol",
                         "qp_max_iter"):
                setattr(cs, key, value)
            else:
                raise LoopError(f"settings_override: expected keys of gpcgen_settings, got {key!r}")
        size = lib.lib.gpcgen_memsize(ctypes.byref(dims))
        self.memsize = int(size)
        self._mem = ctypes.create_string_buffer(max(self.memsize, 1))
        handle = ctypes.c_void_p()
        status = lib.lib.gpcgen_create(ctypes.byref(dims), ctypes.byref(cm), ctypes.byref(cs), self._mem,
                                       ctypes.byref(handle))
        self.create_status = status
        if status != 0:
            raise LoopError(f"gpcgen_create: expected GPCGEN_OK, got {lib.status_name(status)} "
                            f"({lib.status_message(status)})")
        self._ctl = handle
        self._cmodel, self._cdims, self._csettings = cm, dims, cs
        self._u = np.zeros(model.nu)
        self.last_status = 0

    # -- stepping --------------------------------------------------------------------------

    def step_status(self, y, w) -> tuple[int, np.ndarray]:
        """One sample; returns the status code and the input (held on failure). Never raises on data."""
        y = np.ascontiguousarray(y, dtype=float).reshape(self.ny)
        w = np.ascontiguousarray(w, dtype=float)
        if w.shape != (self.N, self.ny):
            w = np.ascontiguousarray(np.broadcast_to(w, (self.N, self.ny)))
        u = np.zeros(self.nu)
        status = self.lib.lib.gpcgen_step(self._ctl, _ptr(y), _ptr(w), _ptr(u))
        self.last_status = status
        return status, u

    def step(self, y, w) -> np.ndarray:
        """One sample: ``u(k)`` from ``y(k)`` and the reference ``w`` (``(N, ny)`` rows ``k+1..k+N``, or ``(ny,)``).

        ``GPCGEN_WARN_QP_NOT_SOLVED`` (the constrained solver's iteration cap) is not a failure:
        the step is made and ``last_status`` says so.

        Raises
        ------
        LoopError
            The step failed (the controller is unchanged); the message gives the status.
        """
        status, u = self.step_status(y, w)
        if status != 0 and status != WARN_QP_NOT_SOLVED:
            raise LoopError(f"gpcgen_step: expected GPCGEN_OK, got {self.lib.status_name(status)} "
                            f"({self.lib.status_message(status)})")
        return u

    def reset(self, x0=None, u0=None) -> None:
        """Start again from ``x0`` (nxp) and ``u0`` (nu), default zeros."""
        x0 = None if x0 is None else np.ascontiguousarray(x0, dtype=float).reshape(self.nxp)
        u0 = None if u0 is None else np.ascontiguousarray(u0, dtype=float).reshape(self.nu)
        status = self.lib.lib.gpcgen_reset(self._ctl, _ptr(x0), _ptr(u0))
        if status != 0:
            raise LoopError(f"gpcgen_reset: expected GPCGEN_OK, got {self.lib.status_name(status)}")

    # -- views -----------------------------------------------------------------------------

    def _view(self, name: str, n: int) -> np.ndarray:
        p = getattr(self.lib.lib, name)(self._ctl)
        return np.ctypeslib.as_array(p, shape=(n,)).copy()

    @property
    def estimate(self) -> np.ndarray:
        """The estimate used for control at the last step (nxp)."""
        return self._view("gpcgen_estimate", self.nxp)

    @property
    def prior(self) -> np.ndarray:
        """``X(k+1|k)``, the prior of the next step (nxp)."""
        return self._view("gpcgen_prior", self.nxp)

    @property
    def move(self) -> np.ndarray:
        """First move of the last step: ``u(k)`` (absolute) or ``du(k)`` (incremental)."""
        return self._view("gpcgen_move", self.nu)

    @property
    def input(self) -> np.ndarray:
        """Model input ``u(k)`` of the last step (without the output offset)."""
        return self._view("gpcgen_input", self.nu)

    @property
    def filter_gain(self) -> np.ndarray:
        """``kfg`` (nxp, ny) prepared for the next measurement (eq 27)."""
        return self._view("gpcgen_filter_gain", self.nxp * self.ny).reshape((self.nxp, self.ny), order="F")

    @property
    def covariance_factor(self) -> np.ndarray:
        """The prepared covariance factor ``S`` (nxp, nxp), lower triangular (after the next sample's sweeps)."""
        return self._view("gpcgen_covariance_factor", self.nxp ** 2).reshape((self.nxp, self.nxp), order="F")

    def model_matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The discrete ``A (nx, nx), B (nx, nu), e (nx)`` prepared for the next step (at the prior)."""
        Bp, ep = _c_double_p(), _c_double_p()
        Ap = self.lib.lib.gpcgen_model_matrices(self._ctl, ctypes.byref(Bp), ctypes.byref(ep))
        nx, nu = self.nx, self.nu
        A = np.ctypeslib.as_array(Ap, shape=(nx * nx,)).reshape((nx, nx), order="F").copy()
        B = np.ctypeslib.as_array(Bp, shape=(nx * nu,)).reshape((nx, nu), order="F").copy()
        e = np.ctypeslib.as_array(ep, shape=(nx,)).copy()
        return A, B, e

    def stats(self) -> dict:
        """``gpcgen_stats`` of the last successful step as a dict."""
        st = _Stats()
        self.lib.lib.gpcgen_get_stats(self._ctl, ctypes.byref(st))
        return {name: getattr(st, name) for name, _ in _Stats._fields_}
