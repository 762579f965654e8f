"""The compiled loop driven from Python through :mod:`ctypes`: :class:`CLibrary` and :class:`CLoop`.

A :class:`CLibrary` is a shared library built by :func:`controllers.loop.build.build_library` (the
loop and the generated model code); a :class:`CLoop` is one controller (``gpcgen_create``) in
memory owned by the Python object, stepped once per sample with :meth:`CLoop.step`. The structs
below mirror ``gpcgen.h`` field by field.
"""

from __future__ import annotations

import ctypes
import re
from pathlib import Path

import numpy as np

from controllers.loop.model import (LOOP_SOLVERS, OBSERVERS, LoopError, LoopSettings, ModelSpec,
                                    step_arguments)
from controllers.loop.soft import check_soft

__all__ = ["STATUS_NAMES", "WARN_QP_NOT_SOLVED", "CLibrary", "CLoop"]

def _status_names() -> tuple[str, ...]:
    """The status codes of ``gpcgen.h``, read from its enum in order (one list for C and Python)."""
    from controllers.loop.build import C_DIR

    header = (C_DIR / "gpcgen.h").read_text(encoding="utf-8")
    body = re.search(r"typedef enum\s*\{(.*?)\}\s*gpcgen_status\s*;", header, re.S).group(1)
    names = tuple(re.findall(r"^\s*(GPCGEN_[A-Z_]+)\b", body, re.M))
    return names[: names.index("GPCGEN_STATUS_COUNT")]


#: Status codes of ``gpcgen.h`` in enum order.
STATUS_NAMES = _status_names()
#: ``GPCGEN_WARN_QP_NOT_SOLVED``: the step is made, the constrained solver stopped early.
WARN_QP_NOT_SOLVED = STATUS_NAMES.index("GPCGEN_WARN_QP_NOT_SOLVED")
#: The bound settings of ``gpcgen_settings``, in order.
BOUNDS = ("u_min", "u_max", "du_min", "du_max", "u_out_min", "u_out_max")
#: The soft output bound settings, in order.
SOFT = ("Cz", "Dz", "z_min", "z_max", "soft_weight")


_c_double_p = ctypes.POINTER(ctypes.c_double)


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
                                             "nw", "nq", "nr", "constrained", "nz", "qp_cap", "solver")] + \
               [(n, ctypes.c_long) for n in ("sz_arg", "sz_res", "sz_iw", "sz_w")]


class _Settings(ctypes.Structure):
    _fields_ = [("Ts", ctypes.c_double), ("observer", ctypes.c_int)] + \
               [(n, _c_double_p) for n in ("Qy", "Qu", "G", "Sq", "Sr", "x0", "u0", "S0")] + \
               [("kalman_sweeps", ctypes.c_int), ("kalman_max_iter", ctypes.c_int),
                ("kalman_tol", ctypes.c_double), ("rank_rtol", ctypes.c_double),
                ("clock", ctypes.c_void_p), ("clock_data", ctypes.c_void_p)] + \
               [(n, _c_double_p) for n in BOUNDS] + [("qp_max_iter", ctypes.c_int)] + \
               [(n, _c_double_p) for n in SOFT] + [("z_applied", ctypes.c_int), ("z_output_offset", ctypes.c_int)]


class _Stats(ctypes.Structure):
    _fields_ = [("steps", ctypes.c_long), ("nxp", ctypes.c_int), ("kalman_iterations", ctypes.c_int),
                ("kalman_init_iterations", ctypes.c_int), ("kalman_converged", ctypes.c_int)] + \
               [(n, ctypes.c_double) for n in ("kalman_change", "cost")] + \
               [(n, ctypes.c_int) for n in ("qp_iterations", "qp_active", "qp_status", "qp_inverse")] + \
               [(n, ctypes.c_double) for n in ("time_model", "time_discretize",
                                                "time_kalman", "time_gpc", "time_feedback", "time_total")]


class CLibrary:
    """A compiled loop library (:func:`controllers.loop.build.build_library`) loaded with :mod:`ctypes`."""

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
                     "gpcgen_covariance_factor", "gpcgen_initial_factor"):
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
                 settings_override: dict | None = None, check: bool = True):
        if check:  # the numpy twin's refusals, before any step (check=False leaves them to the C statuses)
            from controllers.loop.reference import check_estimable

            check_estimable(model, settings)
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
        dims.qp_cap = s.qp_cap  # gpcgen_dims.qp_cap: the active set's most bounds (0: the unknowns)
        dims.solver = LOOP_SOLVERS.index(s.solver)  # gpcgen_dims.solver: "auto" is resolved by the library
        check_soft(s, model)        # set after LoopSettings.make by scenarios: checked here, by key
        if s.soft:
            dims.nz = model.ny if s.Cz is None else np.atleast_2d(s.Cz).shape[0]
        for key, value in (dims_override or {}).items():
            setattr(dims, key, value)
        self._keep = {name: (None if getattr(s, name) is None else np.asfortranarray(getattr(s, name), dtype=float))
                      for name in ("Qy", "Qu", "G", "Sq", "Sr", "x0", "u0", "S0", *BOUNDS, *SOFT)}
        cs = _Settings(Ts=s.Ts, observer=OBSERVERS.index(s.observer), kalman_sweeps=s.kalman_sweeps,
                       kalman_max_iter=s.kalman_max_iter, kalman_tol=s.kalman_tol, rank_rtol=s.rank_rtol,
                       clock=None, clock_data=None, qp_max_iter=s.qp_max_iter, z_applied=int(s.z_applied),
                       z_output_offset=int(s.z_output_offset),
                       **{k: _ptr(v) for k, v in self._keep.items()})
        for key, value in (settings_override or {}).items():
            if key in self._keep:
                self._keep[key] = None if value is None else np.asfortranarray(value, dtype=float)
                setattr(cs, key, _ptr(self._keep[key]))
            elif key in ("Ts", "observer", "kalman_sweeps", "kalman_max_iter", "kalman_tol", "rank_rtol",
                         "qp_max_iter", "z_applied", "z_output_offset"):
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
        y, w = step_arguments(y, w, self.ny, self.N)
        y = np.ascontiguousarray(y)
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
        """Start again from ``x0`` (nxp) and ``u0`` (nu), default zeros: the preparation at ``x0`` again.

        Raises
        ------
        LoopError
            ``gpcgen_reset`` failed (the model at ``x0``, the Kalman iteration); the controller is unchanged.
        """
        x0 = None if x0 is None else np.ascontiguousarray(x0, dtype=float).reshape(self.nxp)
        u0 = None if u0 is None else np.ascontiguousarray(u0, dtype=float).reshape(self.nu)
        status = self.lib.lib.gpcgen_reset(self._ctl, _ptr(x0), _ptr(u0))
        if status != 0:
            raise LoopError(f"gpcgen_reset: expected GPCGEN_OK, got {self.lib.status_name(status)} "
                            f"({self.lib.status_message(status)})")

    # -- views -----------------------------------------------------------------------------

    def _view(self, name: str, n: int) -> np.ndarray:
        p = getattr(self.lib.lib, name)(self._ctl)
        return np.ctypeslib.as_array(p, shape=(n,)).copy()

    estimate = property(lambda self: self._view("gpcgen_estimate", self.nxp),
                        doc="The estimate used for control at the last step (nxp).")
    prior = property(lambda self: self._view("gpcgen_prior", self.nxp),
                     doc="``X(k+1|k)``, the prior of the next step (nxp).")
    move = property(lambda self: self._view("gpcgen_move", self.nu),
                    doc="First move of the last step: ``u(k)`` (absolute) or ``du(k)`` (incremental).")
    input = property(lambda self: self._view("gpcgen_input", self.nu),
                     doc="Model input ``u(k)`` of the last step (without the output offset).")

    @property
    def filter_gain(self) -> np.ndarray:
        """``kfg`` (nxp, ny) prepared for the next measurement (eq 27)."""
        return self._view("gpcgen_filter_gain", self.nxp * self.ny).reshape((self.nxp, self.ny), order="F")

    @property
    def covariance_factor(self) -> np.ndarray:
        """The prepared covariance factor ``S`` (nxp, nxp), lower triangular (after the next sample's sweeps)."""
        return self._view("gpcgen_covariance_factor", self.nxp ** 2).reshape((self.nxp, self.nxp), order="F")

    @property
    def initial_factor(self) -> np.ndarray:
        """``S_init`` (nxp, nxp), lower triangular: the initial factor of the last create or reset.

        The ``S0`` setting (:class:`controllers.loop.model.LoopSettings`) that makes another
        controller start exactly as this one did.
        """
        return self._view("gpcgen_initial_factor", self.nxp ** 2).reshape((self.nxp, self.nxp), order="F")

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
