"""What the compiled loop controls and how: a model of CasADi functions, and the loop's settings.

The loop (hand-written C in ``controllers/clib``, its numpy twin :class:`controllers.loop.reference.ReferenceLoop`)
controls a *model*: a handful of CasADi Functions, generated as C and reached through function
pointers (docs/embedding.md section 3), so one compiled loop serves every robot and every LTI
plant. This module describes such a model (:class:`ModelSpec`): for a robot the generated
functions of :mod:`modelgen.model` (mechanical model: ``exact_linearization`` with ``input_map``
and ``gravity_force``; global model: ``global_linearization`` with ``back_emf``), for an LTI plant
a CasADi Function with constant outputs generated here; and the loop's horizons, weights and noise
model (:class:`LoopSettings`), checked once for both implementations.

Conventions shared with the C code: matrices are passed column-major (Fortran order); the
reference over the horizon is an ``(N, ny)`` array, row ``i`` for step ``k+1+i``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from controllers.numerics.arrays import real_array
from modelgen.cbuild import build_root
from modelgen.codegen import CACHE_SUBDIR
from modelgen.errors import GpcgenError

__all__ = ["LoopError", "OBSERVERS", "MODEL_KINDS", "ModelSpec", "LoopSettings", "lti_model", "robot_model",
           "generate_functions", "default_generated_dir", "step_arguments", "initial_factor"]

OBSERVERS = ("predictor", "corrector-predictor")
#: The GPC solvers of the loop, in the order of ``gpcgen_solver`` (controllers/clib/gpcgen.h).
LOOP_SOLVERS = ("condensed", "riccati", "auto")
#: ``"auto"`` takes the Riccati recursion when ``(Nu nu)^2 (N ny + Nu nu) >= ratio N (c^2 (c + ny) +
#: RICCATI_STAGE)``, ``c = nx + 2 nu``, with ``ratio = RICCATI_RATIO`` without bounds and
#: ``RICCATI_RATIO_BOUNDED`` with hard bounds only (soft output bounds: the condensed solver);
#: ``GPCGEN_RICCATI_RATIO``, ``GPCGEN_RICCATI_RATIO_BOUNDED``, ``GPCGEN_RICCATI_STAGE`` of
#: controllers/clib/gpcgen.h, measured by ``python -m controllers.bench.solver_rule`` (docs/solvers.md section 6).
RICCATI_RATIO = 10
RICCATI_RATIO_BOUNDED = 223
RICCATI_STAGE = 200


class LoopError(GpcgenError, ValueError):
    """A loop argument that cannot be used, or a C status other than ``GPCGEN_OK`` at create.

    The message names the argument (or the status), the expected and the actual.
    """


def step_arguments(y, w, ny: int, N: int, error=None) -> tuple[np.ndarray, np.ndarray]:
    """``y`` (ny,) and ``w`` (N, ny) of one step, or a :class:`LoopError` naming the one of the wrong shape.

    ``w`` may be the rows ``k+1..k+N`` or one setpoint ``(ny,)`` held over the horizon; finiteness is
    the step's to judge (a non-finite measurement is a status, not an argument error).
    """
    y_arr = real_array("y", y, LoopError)
    if y_arr.size != ny or y_arr.ndim > 2:
        raise LoopError(f"y: expected {ny} measurements (ny), got shape {y_arr.shape}")
    w_arr = real_array("w", w, LoopError)
    if w_arr.shape not in ((N, ny), (ny,), (1, ny)) and not (ny == 1 and w_arr.shape in ((N,), ())):
        raise LoopError(f"w: expected the reference over the horizon, shape ({N}, {ny}) (N, ny), or one "
                        f"setpoint of {ny}, got shape {w_arr.shape}")
    return y_arr.reshape(ny), np.ascontiguousarray(np.broadcast_to(w_arr.reshape(-1, ny) if w_arr.size != 1 else
                                                                   w_arr.reshape(1, 1), (N, ny)))


def default_generated_dir() -> Path:
    """Where models generated for the loop go when no folder is given (``build/cloop/generated``)."""
    return build_root() / CACHE_SUBDIR


# ---------------------------------------------------------------------------------------------
# argument checks
# ---------------------------------------------------------------------------------------------


def initial_factor(S0, nxp: int) -> np.ndarray:
    """``S0`` checked as an initial covariance factor: finite, ``(nxp, nxp)``, zero above the diagonal.

    Raises
    ------
    LoopError
        Naming ``S0``, the expected and the actual.
    """
    S0 = _finite("S0", S0, (nxp, nxp))
    upper = np.triu(S0, 1)
    if np.any(upper != 0.0):
        i, j = np.argwhere(upper != 0.0)[0]
        raise LoopError(f"S0: expected a lower-triangular factor (zero above the diagonal), got S0[{i}, {j}] = "
                        f"{S0[i, j]!r}")
    return S0


def _finite(name: str, value, shape: tuple[int, ...] | None = None) -> np.ndarray:
    arr = real_array(name, value, LoopError)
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


#: The largest value of the loop's integer settings and dims: they are C ``int``s, which ctypes
#: would wrap without a word (2**32 becomes 0).
C_INT_MAX = 2**31 - 1


def _integer(name: str, value, minimum: int) -> int:
    """A horizon or a count: an ``int`` or a numpy integer in ``[minimum, C_INT_MAX]``, never a bool or a float."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise LoopError(f"{name}: expected an integer >= {minimum}, got {value!r} of type {type(value).__name__} "
                        "(a Python or numpy integer; a bool is no integer and a float is refused even when integral)")
    if value < minimum:
        raise LoopError(f"{name}: expected an integer >= {minimum}, got {value}")
    if value > C_INT_MAX:
        raise LoopError(f"{name}: expected an integer <= {C_INT_MAX} (a C int of the compiled loop), got {value}")
    return int(value)


def _bound(name: str, value, n: int, wrong: float) -> np.ndarray | None:
    """A hard bound of ``n`` entries (one per input) from None, a scalar or a vector; ``wrong`` is the infinity refused."""
    if value is None:
        return None
    arr = real_array(name, value, LoopError, "numbers")  # refuses str, bool, None entries
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise LoopError(f"{name}: expected a scalar or shape ({n},) (one per input), got shape {arr.shape}")
    if np.any(np.isnan(arr)) or np.any(arr == wrong):
        raise LoopError(f"{name}: expected numbers or {-wrong:+} (no bound), got {arr.tolist()}")
    return arr


def _model_checks(model: "ModelSpec") -> None:
    """What ``gpcgen_create`` refuses of the model as ``GPCGEN_ERR_SETTINGS``: its time, ``affine``, a non-finite ``C``."""
    if model.time not in ("continuous", "discrete"):
        raise LoopError(f"model.time: expected 'continuous' or 'discrete', got {model.time!r}")
    if not isinstance(model.affine, (bool, np.bool_)):
        raise LoopError(f"model.affine: expected True or False, got {model.affine!r}")
    _finite("model.C", model.C, (model.ny, model.nx))


def _noise_products(G, Sq: np.ndarray, C: np.ndarray) -> None:
    """Refuse noise factors whose constant products ``G Sq`` and ``C G Sq`` overflow.

    ``gpcgen_create`` forms both once and refuses a non-finite one with ``GPCGEN_ERR_SETTINGS``
    (controllers/clib/loop.c), which finite entries alone do not rule out (1e200 * 1e200).
    """
    with np.errstate(over="ignore", invalid="ignore"):
        GQ = Sq if G is None else G @ Sq
        CGQ = C @ GQ[: C.shape[1]]   # C_g = [C, 0]: the u(k-1) rows of the incremental state drop out
    if not (np.all(np.isfinite(GQ)) and np.all(np.isfinite(CGQ))):
        which = "Sq" if G is None else "G, Sq"
        product = "C Sq" if G is None else "G Sq and C G Sq"
        raise LoopError(f"{which}: expected a process-noise factor whose products {product} are finite (the "
                        f"loop forms them at create), got an overflow to inf or NaN")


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


def generate_functions(functions: Sequence, prefix: str, out_dir: Path) -> Path:
    """Generate C for CasADi Functions into ``out_dir/<prefix>.c`` and ``.h`` (no timestamps, strict-clean).

    The files are generated in a temporary folder and renamed into place, so a run that reads them
    while another writes them (the same content) never sees a half-written file.
    """
    import os
    import shutil
    import tempfile

    import casadi as ca

    from modelgen.codegen import silence_unused_parameters

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    # CasADi generates into a fresh folder of the system's (it takes a path holding ".c" for an
    # old-style file name, so not one derived from out_dir); each file is then copied next to its
    # destination under a temporary name and renamed over it
    with tempfile.TemporaryDirectory(prefix="gpcgen_gen_") as work:
        tmp = Path(work)
        gen = ca.CodeGenerator(f"{prefix}.c", {"with_header": True, "verbose": False})
        for f in functions:
            gen.add(f)
        gen.generate(str(tmp) + "/")
        src = tmp / f"{prefix}.c"
        src.write_text(silence_unused_parameters(src.read_text()))
        for name in (f"{prefix}.h", f"{prefix}.c"):   # the header first: the source includes it
            fd, part = tempfile.mkstemp(prefix=f"_{name}_", dir=out_dir)
            os.close(fd)
            shutil.copyfile(tmp / name, part)
            os.replace(part, out_dir / name)
    return out_dir / f"{prefix}.c"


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
    src = generate_functions([lin], name, out_dir)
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

        target = write(robot, Path(out_dir) if out_dir is not None else default_generated_dir())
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
        Combined updates per sample, the first included, at most (they stop early at ``kalman_tol``;
        0: keep the gain of ``S_init``).
    kalman_max_iter : int
        Budget of the iteration from ``S = 0`` that gives ``S_init`` at create and reset.
    kalman_tol : float
        Relative stopping tolerance ``||S_next - S||_F <= tol ||S_next||_F``.
    rank_rtol : float
        Pivot threshold of the GPC stack (``controllers.numerics.linalg.RANK_RTOL``).
    u_min, u_max, du_min, du_max : ndarray (nu,) or None
        Hard bounds on the inputs and increments over the control horizon (``+-inf`` entries: no
        bound; None: none), as :class:`controllers.gpc.controller.GPC` takes them; any of them makes the
        controller constrained (``gpcgen_dims.constrained``).
    u_out_min, u_out_max : ndarray (nu,) or None
        Hard bounds on the applied input ``u + v0``, ``v0`` the output offset at the estimate (a
        drive's terminal voltage), held over the horizon (``gpcgen_settings.u_out_min``).
    qp_max_iter : int
        Cap on the constrained solver's active-set changes per sample.
    qp_cap : int
        The most bounds in the condensed solver's active set (``gpcgen_dims.qp_cap``, it decides
        the memory; 0: the number of unknowns, ``Nu nu`` plus a slack per finite soft bound). A
        bound that would enter a full set ends the solve (status ``"cap"``).
    Cz : ndarray (nz, nx) or None; Dz : ndarray (nz, nu) or None; z_min, z_max, soft_weight : ndarray (nz,) or None
        Soft bounds on ``z = Cz X + Dz u`` (``Cz`` None: ``C``; ``Dz`` None: none) as
        :class:`controllers.gpc.controller.GPC` takes them (``soft_weight`` None: 1e6).
    z_output_offset : bool
        Add the output offset's state map at the prepared pose to the first ``nu`` rows of ``Cz``
        (``gpcgen_settings.z_output_offset``: with ``Cz`` rows 0 and ``Dz = I`` there, the terminal
        voltage of a drive model over the horizon).
    z_applied : bool
        Predict ``z`` from ``u(k-1)`` as applied, not the estimate's input part (``gpcgen_settings``).
    S0 : ndarray (nxp, nxp) or None
        The initial covariance factor ``S_init`` (lower triangular) the loop starts from at create
        and reset; None: the iteration from ``S = 0`` to convergence at ``x0``.
    solver : {"condensed", "riccati", "auto"}
        The GPC's solver (``gpcgen_dims.solver``, docs/solvers.md; it decides the controller's
        memory): the compiled loop's Riccati recursion takes hard and soft bounds (its
        interior-point method); ``"auto"`` resolves as :attr:`gpc_solver` says.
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
    u_out_min: np.ndarray | None = None
    u_out_max: np.ndarray | None = None
    qp_max_iter: int = 1000
    qp_cap: int = 0
    Cz: np.ndarray | None = None
    Dz: np.ndarray | None = None
    z_min: np.ndarray | None = None
    z_max: np.ndarray | None = None
    soft_weight: np.ndarray | None = None
    z_applied: bool = False
    z_output_offset: bool = False
    S0: np.ndarray | None = None
    solver: str = "condensed"

    @property
    def gpc_solver(self) -> str:
        """The solver the loop uses: ``"auto"`` resolved by the rule of :data:`RICCATI_RATIO` and :data:`RICCATI_RATIO_BOUNDED`."""
        if self.solver != "auto":
            return self.solver
        nu, ny = self.Qu.shape[0], self.Qy.shape[0]
        nx = self.x0.shape[0] - (nu if self.incremental else 0)
        n, c = self.Nu * nu, nx + 2 * nu
        condensed = n * n * (self.N * ny + n)
        riccati = self.N * (c * c * (c + ny) + RICCATI_STAGE)
        if self.soft:
            return "condensed"
        ratio = RICCATI_RATIO_BOUNDED if self.constrained else RICCATI_RATIO
        return "riccati" if condensed >= ratio * riccati else "condensed"

    @property
    def soft(self) -> bool:
        """Whether soft output bounds are given."""
        return self.z_min is not None or self.z_max is not None

    @property
    def constrained(self) -> bool:
        """Whether any bound is given."""
        return self.soft or any(b is not None for b in (self.u_min, self.u_max, self.du_min, self.du_max,
                                                        self.u_out_min, self.u_out_max))

    @classmethod
    def make(cls, model: ModelSpec, *, N, Nu, N0=0, incremental=False, Ts, observer="predictor", Qy=1.0,
             Qu=0.0, G=None, Sq, Sr, x0=None, u0=None, kalman_sweeps=1, kalman_max_iter=10_000,
             kalman_tol=1e-12, rank_rtol=1e-10, u_min=None, u_max=None, du_min=None, du_max=None,
             u_out_min=None, u_out_max=None, qp_max_iter=1000, qp_cap=0, S0=None, solver="condensed") -> "LoopSettings":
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
        if not isinstance(observer, str) or observer not in OBSERVERS:
            raise LoopError(f"observer: expected one of {OBSERVERS}, got {observer!r}")
        _model_checks(model)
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
        _noise_products(G, Sq, np.asarray(model.C, dtype=float))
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
        bounds = {name: _bound(name, value, model.nu, wrong)
                  for name, value, wrong in (("u_min", u_min, np.inf), ("u_max", u_max, -np.inf),
                                             ("du_min", du_min, np.inf), ("du_max", du_max, -np.inf),
                                             ("u_out_min", u_out_min, np.inf), ("u_out_max", u_out_max, -np.inf))}
        for lo, hi in (("u_min", "u_max"), ("du_min", "du_max"), ("u_out_min", "u_out_max")):
            if bounds[lo] is not None and bounds[hi] is not None and np.any(bounds[lo] > bounds[hi]):
                raise LoopError(f"{lo}, {hi}: expected {lo} <= {hi}, got {bounds[lo].tolist()} > {bounds[hi].tolist()}")
        if (bounds["du_min"] is not None and np.any(bounds["du_min"] > 0)) or \
                (bounds["du_max"] is not None and np.any(bounds["du_max"] < 0)):
            raise LoopError("du_min, du_max: expected du_min <= 0 <= du_max (a zero increment must be allowed)")
        qp_max_iter = _integer("qp_max_iter", qp_max_iter, 1)
        qp_cap = _integer("qp_cap", qp_cap, 0)  # at most the unknowns: gpcgen_memsize refuses more
        if not isinstance(solver, str) or solver not in LOOP_SOLVERS:
            raise LoopError(f"solver: expected one of {LOOP_SOLVERS}, got {solver!r}")
        if S0 is not None:
            S0 = initial_factor(S0, nxp)
        return cls(N=N, Nu=Nu, N0=N0, incremental=bool(incremental), Ts=Ts, observer=observer, Qy=Qy, Qu=Qu, G=G,
                   Sq=Sq, Sr=Sr, x0=x0, u0=u0, kalman_sweeps=kalman_sweeps, kalman_max_iter=kalman_max_iter,
                   kalman_tol=kalman_tol, rank_rtol=rank_rtol, qp_max_iter=qp_max_iter, qp_cap=qp_cap, S0=S0, solver=solver,
                   **bounds)
