"""C code generation of a robot model, reproducible byte for byte.

``generated/<name>/`` holds ``<prefix>.c`` and ``<prefix>.h`` (CasADi's code generator, every
Function of :data:`modelgen.model.FUNCTION_NAMES`) and ``manifest.json``: the gpcgen and CasADi
versions, the sha256 of the robot file and of every generated file, and the work sizes of each
function. Nothing in the output depends on time, host or path, so regenerating from the same
robot file and versions gives identical bytes, which :func:`check` verifies.

:func:`generated_source` is the one way the rest of gpcgen finds a model's generated C: the
checked-in file of a shipped robot, else a generation kept in the build folder by the robot
file's hash.

Calling convention of every generated function (CasADi's): ``int f(const double **arg, double **res,
long long *iw, double *w, int mem)`` (``float`` for code rendered by :func:`render_functions` with
``real="float"``) with ``arg``/``res`` arrays of pointers, one per named input and
output, each a dense column-major array (all inputs and outputs are dense); work arrays of the
sizes ``f_work()`` reports (also in the manifest); a non-zero return is an evaluation error.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import os
import re
import shutil
import tempfile
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

import casadi as ca

from modelgen.cbuild import build_root
from modelgen.description import ROBOTS_DIR, RobotDescription, RobotFileError, shipped_robots
from modelgen.friction import without_friction
from modelgen.model import FUNCTION_NAMES, RobotModel, build
from modelgen.permissions import publish
from modelgen.trig_algebra import algebraic_angles

#: Where ``gpcgen generate`` writes by default: ``generated/`` at the project's top.
DEFAULT_OUT = Path(__file__).resolve().parent.parent / "generated"

CODEGEN_OPTIONS = {"with_header": True, "verbose": False}

#: Where :func:`generated_source` keeps the generations of robots that are not shipped, below
#: :func:`modelgen.cbuild.build_root` (the folder of the compiled loop's own generations).
CACHE_SUBDIR = Path("cloop") / "generated"


def tool_version() -> str:
    """Installed gpcgen version (``0+unknown`` when run from a source tree without metadata)."""
    try:
        return metadata.version("gpcgen")
    except metadata.PackageNotFoundError:  # pragma: no cover
        return "0+unknown"


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def robot_file_label(desc: RobotDescription) -> str:
    """How the manifest names the robot file: shipped robots by their place in the package."""
    if desc.name in shipped_robots() and desc.path is not None and desc.path.parent.name == "robots":
        return f"modelgen/robots/{desc.path.name}"
    return desc.path.name if desc.path is not None else "<string>"


_WORKER = re.compile(
    r"^(static int casadi_f\d+\(const casadi_real\*\* arg, casadi_real\*\* res, "
    r"casadi_int\* iw, casadi_real\* w, int mem\) \{)$", re.M)
_RELEASE = re.compile(r"^(CASADI_SYMBOL_EXPORT void \w+_release\(int mem\) \{)$", re.M)


def silence_unused_parameters(source: str) -> str:
    """Mark the parameters CasADi's generated workers may leave unused with ``(void)`` casts.

    CasADi emits every worker with the full ``(arg, res, iw, w, mem)`` signature whether or not the
    body uses each one, which ``-Wextra -Werror`` rejects. A cast per parameter is inserted
    after the opening brace: it changes no behaviour, keeps the warning on for everything else,
    and is deterministic, so the output stays reproducible.
    """
    source = _WORKER.sub(r"\1\n  (void)arg; (void)res; (void)iw; (void)w; (void)mem;", source)
    return _RELEASE.sub(r"\1\n  (void)mem;", source)


#: The real types :func:`render_functions` generates for (CasADi's ``casadi_real``).
REAL_TYPES = ("double", "float")

#: The C math functions CasADi's generated code calls; for ``float`` each becomes its ``f`` variant.
_MATH = ("sin", "cos", "tan", "asin", "acos", "atan", "atan2", "sinh", "cosh", "tanh", "asinh", "acosh",
         "atanh", "exp", "expm1", "log", "log1p", "log10", "pow", "sqrt", "cbrt", "fabs", "floor", "ceil",
         "fmin", "fmax", "fmod", "erf", "erfc", "copysign", "hypot", "round", "trunc")
_MATH_CALL = re.compile(r"(?<![\w.])(" + "|".join(_MATH) + r")\(")
_LITERAL = re.compile(r"(?<![\w.])(\d+\.\d*(?:[eE][-+]?\d+)?|\d+[eE][-+]?\d+)(?![\w.])")


def single_precision(source: str) -> str:
    """Make CasADi's code for ``casadi_real`` float compute in float only.

    CasADi's ``"casadi_real": "float"`` changes the type of the data, not the arithmetic of the
    bodies: their constants stay double literals (``1.0000000000000001e-01``) and their calls
    the double functions (``sin``), so every such term is computed in double, which a
    single-precision FPU does in software. Each floating literal gets the ``f`` suffix (the
    nearest float of the decimal) and each call of a C math function its ``f`` variant
    (``sinf``); CasADi's own helpers (``casadi_*``) are left alone. The rewrite is textual and
    deterministic, so the output stays reproducible byte for byte.
    """
    source = _LITERAL.sub(r"\1f", source)
    return _MATH_CALL.sub(lambda m: f"{m.group(1)}f(", source)


def written(f: ca.Function) -> ca.Function:
    """The form of ``f`` written to C: an SX Function with the sines and cosines of its inverse-
    trigonometric angles made algebraic (:mod:`modelgen.trig_algebra`), any other as it is."""
    return algebraic_angles(f) if f.is_a("SXFunction") else f


def render_functions(functions, prefix: str, real: str = "double") -> dict[str, bytes]:
    """C source and header of chosen CasADi Functions, for a chosen real type.

    Each Function is written in the form :func:`written` gives it.

    Parameters
    ----------
    functions : sequence of casadi.Function
        The Functions to generate, in this order (e.g. only those the loop calls).
    prefix : str
        File names ``<prefix>.c`` and ``<prefix>.h``.
    real : {"double", "float"}
        CasADi's ``casadi_real`` (``gpcgen_real`` of the loop, ``-DGPCGEN_SINGLE`` for float);
        for float the bodies are rewritten to compute in float (:func:`single_precision`).

    Returns
    -------
    dict
        File name -> bytes; no timestamp, host or path in them, so the same Functions and CasADi
        version give the same bytes.

    Raises
    ------
    ValueError
        ``real`` not one of :data:`REAL_TYPES`, or no Functions.
    """
    if real not in REAL_TYPES:
        raise ValueError(f"real: expected one of {REAL_TYPES}, got {real!r}")
    functions = list(functions)
    if not functions:
        raise ValueError("functions: expected at least one CasADi Function, got none")
    with tempfile.TemporaryDirectory() as tmp:
        gen = ca.CodeGenerator(f"{prefix}.c", {**CODEGEN_OPTIONS, "casadi_real": real})
        for f in functions:
            gen.add(written(f))
        gen.generate(tmp + "/")
        files = {p.name: p.read_bytes() for p in sorted(Path(tmp).iterdir())}
    source = f"{prefix}.c"
    text = silence_unused_parameters(files[source].decode())
    files[source] = (single_precision(text) if real == "float" else text).encode()
    return files


def render(model: RobotModel) -> dict[str, bytes]:
    """Generate the C source, header and manifest of a model; returns file name -> bytes."""
    prefix = model.prefix
    forms = {quantity: written(model.functions[quantity]) for quantity in FUNCTION_NAMES}
    files = render_functions([forms[quantity] for quantity in FUNCTION_NAMES], prefix)

    functions = {}
    for quantity in FUNCTION_NAMES:
        f = forms[quantity]
        sz_arg, sz_res, sz_iw, sz_w = f.sz_arg(), f.sz_res(), f.sz_iw(), f.sz_w()
        functions[quantity] = {
            "symbol": f.name(),
            "inputs": {f.name_in(k): list(f.size_in(k)) for k in range(f.n_in())},
            "outputs": {f.name_out(k): list(f.size_out(k)) for k in range(f.n_out())},
            "sz_arg": sz_arg, "sz_res": sz_res, "sz_iw": sz_iw, "sz_w": sz_w,
        }
    desc = model.description
    manifest = {
        "robot": desc.name,
        "prefix": prefix,
        "robot_file": robot_file_label(desc),
        "robot_sha256": desc.sha256,
        "gpcgen_version": tool_version(),
        "casadi_version": ca.__version__,
        "linearization_form": model.form,
        "dof": model.dof,
        "n_drives": model.n_drives,
        "coordinates": model.coordinates,
        "files": {name: _sha256(data) for name, data in files.items()},
        "functions": functions,
    }
    files["manifest.json"] = (json.dumps(manifest, indent=2, sort_keys=True) + "\n").encode()
    return files


@dataclass(frozen=True)
class CheckResult:
    """Outcome of :func:`check` for one robot: the files that differ, are missing or are extra."""

    robot: str
    directory: Path
    differing: tuple[str, ...]
    missing: tuple[str, ...]
    extra: tuple[str, ...]

    @property
    def ok(self) -> bool:
        return not (self.differing or self.missing or self.extra)


#: The gravity of the validation's dynamic checks for a robot whose file has none (m/s^2, in the
#: robot plane): a horizontal robot is also checked with gravity, so that its gravity terms are.
CHECK_GRAVITY = (0.0, -9.81)


def check_gravity(desc: RobotDescription, gravity=None) -> tuple[float, float]:
    """The gravity of the validation's dynamic checks: ``gravity`` when given, else the file's, else
    :data:`CHECK_GRAVITY` for a horizontal robot."""
    if gravity is not None:
        return tuple(float(g) for g in gravity)
    if any(g != 0.0 for g in desc.gravity):
        return tuple(desc.gravity)
    return CHECK_GRAVITY


def validation_models(model: RobotModel, gravity=None) -> tuple[RobotModel, RobotModel]:
    """The two models the validation builds beside ``model``: under :func:`check_gravity`, and without
    gravity and the drives' friction (for the energy drift of free motion).

    Each is built as ``model`` was, so each is refused as it would be (a model not finite at rest
    at home, :func:`modelgen.model.build`); where one equals ``model``'s description it is ``model``.
    Kept for the last few descriptions, so that generating after validating (or the reverse)
    builds them once.

    Raises
    ------
    RobotFileError
        Key ``(model)``: one of them is not finite at rest at home; the message says with which gravity.
    """
    heavy, free = _variant_models(model.description, model.form, check_gravity(model.description, gravity))
    return (model if heavy is None else heavy), (model if free is None else free)


@functools.lru_cache(maxsize=4)
def _variant_models(desc: RobotDescription, form: str, gravity: tuple[float, float]):
    def made(g, free=False):
        d = dataclasses.replace(desc, gravity=g)
        d = without_friction(d) if free else d
        if d == desc:
            return None
        try:
            return build(d, form)
        except RobotFileError as exc:
            raise RobotFileError(exc.file, exc.key, f"{exc.reason} (with the gravity ({g[0]:g}, {g[1]:g}) m/s^2 "
                                                    "of the validation's dynamic checks)") from None
    return made(gravity), made((0.0, 0.0), free=True)


def check_before_writing(model: RobotModel) -> None:
    """The checks of ``gpcgen generate`` before any code is written: those of ``gpcgen validate``.

    ``model`` was built from its file, so it is finite at rest at home; the models the validation
    builds beside it (:func:`validation_models`) must be too, or validate would refuse the robot
    that generate wrote the code of (a mass of 1e308 overflows under gravity).
    """
    validation_models(model)


def write(model: RobotModel, out: Path = DEFAULT_OUT) -> Path:
    """Write ``out/<name>/`` afresh (removing stale files) and return the directory.

    The files are written into a temporary folder beside it, which then replaces the old folder
    by renames: an interrupted generation leaves the old folder or the new one, never a mix or a
    truncated file, and two generations of the same robot at once do not write into each other.
    :func:`check_before_writing` runs first: a robot the validation refuses gets no code.
    """
    check_before_writing(model)
    files = render(model)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    target = out / model.name
    tmp = publish(Path(tempfile.mkdtemp(prefix=f".{model.name}.", dir=out)), folder=True)
    try:
        for name, data in files.items():
            (tmp / name).write_bytes(data)
        old = None
        if target.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{model.name}.old.", dir=out))
            os.replace(target, old / model.name)
        os.replace(tmp, target)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return target


def check(model: RobotModel, out: Path = DEFAULT_OUT) -> CheckResult:
    """Compare ``out/<name>/`` with a fresh generation, file by file, byte by byte (after
    :func:`check_before_writing`, as :func:`write`)."""
    check_before_writing(model)
    files = render(model)
    target = Path(out) / model.name
    present = {p.name for p in target.iterdir()} if target.is_dir() else set()
    differing = tuple(sorted(n for n in files if n in present and (target / n).read_bytes() != files[n]))
    missing = tuple(sorted(n for n in files if n not in present))
    extra = tuple(sorted(present - set(files)))
    return CheckResult(model.name, target, differing, missing, extra)


def generate_robot(name_or_path, out: Path = DEFAULT_OUT) -> Path:
    """Load, build and write one robot; convenience for scripts and tests."""
    from modelgen.description import load_description

    return write(build(load_description(name_or_path)), out)


def generated_source(model: RobotModel) -> Path:
    """The generated C file ``<prefix>.c`` of a model, generating it once when it is not at hand.

    A shipped robot (its file in ``modelgen/robots/``) uses the checked-in
    ``generated/<name>/<prefix>.c`` (:data:`DEFAULT_OUT`) when that exists. Any other robot, and a
    shipped one whose checked-in code is missing, is generated into the build folder
    (:func:`modelgen.cbuild.build_root`, then :data:`CACHE_SUBDIR`) under the first 16 hex digits
    of the robot file's sha256, so that a user's robot never picks up the code of a shipped robot of
    the same name and an edited file gets fresh code. The generation is written into a temporary
    folder and renamed into place whole; when another run got there first, its (identical) folder
    is kept.

    Parameters
    ----------
    model : RobotModel

    Returns
    -------
    pathlib.Path
        The ``.c`` file; its header ``<prefix>.h`` is beside it.
    """
    desc = model.description
    shipped = desc.path is not None and Path(desc.path).resolve().parent == ROBOTS_DIR.resolve()
    source = DEFAULT_OUT / model.name / f"{model.prefix}.c"
    if shipped and source.is_file():
        return source
    root = build_root() / CACHE_SUBDIR / desc.sha256[:16]
    source = root / model.name / f"{model.prefix}.c"
    if not source.is_file():
        root.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=".gen-", dir=root.parent))
        write(model, tmp)
        try:
            os.rename(tmp, root)
        except OSError:                         # another run wrote the same content first
            shutil.rmtree(tmp, ignore_errors=True)
    return source
